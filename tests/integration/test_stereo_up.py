"""The stereo scenario over real processes: world, three camera agents,
monitor and router on loopback; one camera removed and one killed while the
run goes on; and the stereo experiments' --mode up against --mode sim."""

from __future__ import annotations

import json

import numpy as np
import pytest
from helpers import check_tables_drop, left_times, recorded_entities

from camnet.registry import load_config
from camnet.runtime.runfolder import read_metrics

pytestmark = [pytest.mark.integration, pytest.mark.realtime, pytest.mark.long]  # also in --mode up experiments
CONFIG = "configs/stereo_team.toml"
ENTITIES = {"/world/targets/t1", "/world/robots/c1", "/world/robots/c1/view", "/world/estimates/c1/t2",
            "/metrics/stereo/own_error/c1", "/metrics/stereo/team_error/c2", "/mesh/age_s/c1/c2", "/events"}


def test_cameras_over_processes_share_estimates_and_survive_a_removal_and_a_kill(start):
    events = '[{t_s = 3.0, action = "remove", robot = "c3"}, {t_s = 5.0, action = "kill", robot = "c2"}]'
    # the straight baseline at half real time: the runtime is under test, not Algorithm 1's cost (three NBV
    # cameras need about 0.3 s of CPU per 0.1 s image here, more than two cores give in real time)
    run = start("--duration", "8", "--set", 'stereo.method="straight"', "--set", "run.time_scale=0.5",
                "--set", f"events={events}", config=CONFIG)
    run.wait_for(lambda: run.started(), 30, "the world clock to start")
    refused = run.inject("add", "c9", "--at", "1,1,0")
    assert refused.returncode == 2 and "not available in a stereo run" in refused.stderr
    cut = run.inject("cut", "c1", "c2")
    assert cut.returncode == 0, cut.stderr
    rc = run.finish(timeout_s=60)
    assert rc == 0, run.output
    assert "stereo, 81 images" in run.output
    cfg = load_config(run.run_dir / "config.toml")
    summary = json.loads((run.run_dir / "summary.json").read_text())
    assert set(summary["robots"]) == {"c1", "c2", "c3"}
    # the cameras answer nearly every image before the next (a late one is held where it is, and counted)
    assert summary["late_replies"] <= 0.25 * sum(r["images"] for r in summary["robots"].values()), summary
    left = left_times(run.run_dir)
    assert set(left) == {"c2", "c3"} and 2.9 <= left["c3"] <= 3.3 and 5.0 <= left["c2"] <= 7.0, left
    images = {rid: r["images"] for rid, r in summary["robots"].items()}
    assert images["c1"] == 81 and images["c3"] <= 34 and images["c2"] <= 72, images
    check_tables_drop(run.run_dir, cfg.mesh.staleness_s, cfg.mesh.frame_s(cfg.n_slots))
    assert ENTITIES <= recorded_entities(run.run_dir / "recording.rrd")
    # while all three were there, c1's team estimate (its own fused with the
    # others' by CI) was better than its own, and consistent
    rows = read_metrics(run.run_dir)

    def series(name: str) -> np.ndarray:
        return np.array(sorted((t, v) for t, src, n, v in rows if src == "world" and n == name))

    own, team = series("own_error/c1"), series("team_error/c1")
    early = (own[:, 0] > 1.0) & (own[:, 0] < 3.0)
    assert np.mean(team[early, 1]) < 0.5 * np.mean(own[early, 1])
    team_in95 = series("team_in95/c1")
    assert np.mean(team_in95[team_in95[:, 0] > 1.0, 1]) >= 0.95  # the truth inside the team's 95 % ellipsoid
    assert not summary["robots"]["c1"]["diverged"]
    ages = {name for _, src, name, _ in rows if src == "c1" and name.startswith("age/")}
    assert {"age/c2", "age/c3"} <= ages
    events_seen = [json.loads(line) for line in (run.run_dir / "events.jsonl").read_text().splitlines()]
    assert any(e["action"] == "cut" and e["robot"] == "c1" for e in events_seen)
