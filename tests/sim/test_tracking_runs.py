"""Tracking teams in `camnet sim`: one tracker on the mesh runs exactly as
the pure loop, a far tracker follows the target through its teammates'
estimates, and the run folder."""


from __future__ import annotations

import json
from functools import partial

import numpy as np
import pytest
from helpers import load_as, simulate

from camnet.scenarios.tracking.config import TrackingConfig
from camnet.sim import run_sim

TEAM = "configs/tracking_team.toml"


team_cfg = partial(load_as, TEAM, TrackingConfig)  # team_cfg(**overrides) -> TrackingConfig


def test_a_tracker_far_from_the_target_follows_it_through_the_mesh():
    """r3 starts 45 m from the target and does not see it in the run; with
    the mesh its estimate follows the teammates' (it adopts theirs), without
    the mesh (every frame lost) its estimate stays at the prior while the
    target moves."""
    robots = [{"id": "r1", "start": [-1.5, 0.0, 0.0]}, {"id": "r2", "start": [0.0, -1.5, 1.5708]},
              {"id": "r3", "start": [-45.0, 0.0, 0.0]}]
    errs = {}
    for loss in (0.0, 1.0):
        cfg = team_cfg(**{"run.duration_s": 16.0, "robots": robots, "mesh.link.loss": loss,
                          "tracking.objective": "own"})
        sim = simulate(cfg)
        sim.start()
        e = []
        for _ in range(cfg.steps):
            sim.tick()
            est = sim.robots["r3"].estimate()
            e.append(np.hypot(est[0] - sim.world.world.target[0], est[1] - sim.world.world.target[1]))
        errs[loss] = (e, sim.robots["r3"].adopted, sim.robots["r3"].node.stats.frames_heard)
    shared, alone = errs[0.0], errs[1.0]
    assert shared[2] > 0 and alone[2] == 0 and shared[1] > 0 and alone[1] == 0
    assert np.mean(shared[0][-20:]) < 1.0 and np.mean(alone[0][-20:]) > 2.0


def test_team_run_writes_its_folder(tmp_path):
    """The run folder of camnet sim on the team config; the team's
    detections recomputed from the per-robot rows (any robot measured the
    target) agree with the world's."""
    from camnet.runtime.runfolder import read_metrics

    cfg = team_cfg(**{"run.duration_s": 5.0})
    summary = run_sim(cfg, runs_root=tmp_path, quiet=True)
    run_dir = tmp_path / summary["run_id"]
    on_disk = json.loads((run_dir / "summary.json").read_text())
    assert on_disk["steps"] == 25 and set(on_disk["robots"]) == {"r1", "r2", "r3"}
    assert on_disk["late_controls"] == 0
    rows = read_metrics(run_dir)
    by_step: dict[float, bool] = {}
    for t, src, name, v in rows:
        if src == "world" and name.startswith("detected/"):
            by_step[t] = by_step.get(t, False) or v > 0.5
    assert len(by_step) == 25
    assert on_disk["team_beta_pct"] == pytest.approx(100.0 * sum(by_step.values()) / 25)
    from helpers import recorded_entities

    entities = recorded_entities(run_dir / "recording.rrd")
    assert {"/world/targets/t1", "/world/robots/r1/fov", "/world/estimates/r2/t1", "/metrics/tracking/beta_pct/r3",
            "/mesh/age_s/r1/r2"} <= entities


def test_one_tracker_on_the_mesh_runs_exactly_as_the_pure_loop():
    """camnet sim of a one-tracker scenario (Referee, TrackerAgent with its
    mesh node, messages) against `run_tracking` (world and agent called
    directly): the same seed gives the same target path, estimates and
    detections, step for step."""
    from camnet.agents.tracking.params import TrackingParams
    from camnet.scenarios.tracking.experiments import single_config
    from camnet.scenarios.tracking.single import run_tracking

    p = TrackingParams(steps=120, target_sigma=0.3)
    for method in ("visibility", "potential"):
        pure = run_tracking(p, method, seed=4)
        sim = simulate(single_config(p, method, 4, "x"))
        sim.start()
        for k in range(p.steps):
            sim.tick()
            assert np.allclose(sim.world.world.target, pure.target[k], atol=1e-12)
            assert np.allclose(sim.robots["r1"].core.ekf.q, pure.estimate[k], atol=1e-9)
        assert sim.world.detections["r1"] == sum(pure.detected)
