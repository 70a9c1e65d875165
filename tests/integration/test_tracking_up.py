"""The tracking scenario over real processes: world, three tracker agents,
monitor and router on loopback; one tracker removed and one killed while
the run goes on."""

from __future__ import annotations

import json

import numpy as np
import pytest
from helpers import check_tables_drop, left_times, recorded_entities

from camnet.registry import load_config
from camnet.runtime.runfolder import read_metrics

pytestmark = [pytest.mark.integration, pytest.mark.realtime, pytest.mark.long]  # also in --mode up experiments
CONFIG = "configs/tracking_team.toml"
ENTITIES = {"/world/targets/t1", "/world/robots/r1", "/world/robots/r1/fov", "/world/estimates/r1/t1",
            "/world/landmarks", "/metrics/tracking/beta_pct/r1", "/metrics/tracking/p_detect/r2",
            "/mesh/age_s/r1/r2", "/events"}


def test_trackers_over_processes_share_estimates_and_survive_a_removal_and_a_kill(start):
    events = '[{t_s = 2.0, action = "remove", robot = "r3"}, {t_s = 3.6, action = "kill", robot = "r2"}]'
    # half real time: Alg. 1 on the team's P_d takes up to about 0.2 s here, a step's length in real time
    run = start("--duration", "6", "--set", "run.time_scale=0.5", "--set", f"events={events}", config=CONFIG)
    run.wait_for(lambda: run.started(), 30, "the world clock to start")
    refused = run.inject("add", "r9", "--at", "1,1,0")
    assert refused.returncode == 2 and "not available in a tracking run" in refused.stderr
    cut = run.inject("cut", "r1", "r2")
    assert cut.returncode == 0, cut.stderr
    rc = run.finish(timeout_s=60)
    assert rc == 0, run.output
    assert "tracking, 30 steps" in run.output
    cfg = load_config(run.run_dir / "config.toml")
    summary = json.loads((run.run_dir / "summary.json").read_text())
    assert summary["steps"] == 30 and set(summary["robots"]) == {"r1", "r2", "r3"}
    # the trackers answer nearly every step before the next (a late control
    # is held and counted: Alg. 1 on the team's P_d can take up to ~0.2 s)
    robot_steps = sum(r["steps"] for r in summary["robots"].values())
    assert summary["late_controls"] <= 0.25 * robot_steps, summary
    assert all(np.isfinite(r["target_rmse_m"]) for r in summary["robots"].values()), summary
    left = left_times(run.run_dir)
    assert set(left) == {"r2", "r3"} and 1.9 <= left["r3"] <= 2.3 and 3.6 <= left["r2"] <= 5.6, left
    # a robot that left is no longer sensed or scored
    steps = {rid: r["steps"] for rid, r in summary["robots"].items()}
    assert steps["r1"] == 30 and steps["r3"] <= 11 and steps["r2"] <= 29, steps
    check_tables_drop(run.run_dir, cfg.mesh.staleness_s, cfg.mesh.frame_s(cfg.n_slots))
    assert ENTITIES <= recorded_entities(run.run_dir / "recording.rrd")

    # The truth does not depend on the robots: the target's path is the one the
    # world model draws for the seed (its target noise has a stream of its own)
    from camnet.world_sim.tracking import TrackingWorld

    rows = read_metrics(run.run_dir)
    up_x = [v for _, src, name, v in sorted(rows) if src == "world" and name == "target_x_m/t1"]
    truth = TrackingWorld(cfg.params(), cfg.run.seed, {}, target=np.array(cfg.tracking.target_start, float))
    model_x = []
    for _ in range(cfg.steps):
        truth.step({})
        model_x.append(truth.target[0])
    assert len(up_x) == 30 and np.allclose(up_x, model_x, atol=1e-9)
    # the trackers heard each other: r1 held r2's and r3's estimates while they were there
    ages = {name for _, src, name, _ in rows if src == "r1" and name.startswith("age/")}
    assert {"age/r2", "age/r3"} <= ages
    events = [json.loads(line) for line in (run.run_dir / "events.jsonl").read_text().splitlines()]
    assert any(e["action"] == "cut" and e["robot"] == "r1" for e in events)
