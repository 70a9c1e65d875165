"""Stereo cameras in `camnet sim` and whole one-camera runs: one camera on
the mesh takes the pure loop's images, a camera that sees nothing knows the
targets through the mesh, the barrier keeps every target in view for a
whole run, and the run folder."""


from __future__ import annotations

import json
from functools import partial

import numpy as np
import pytest
from helpers import load_as, simulate

from camnet.scenarios.stereo.config import StereoConfig
from camnet.scenarios.stereo.single import run_nbv
from camnet.sim import run_sim
from camnet.world_sim.stereo import make_world

TEAM = "configs/stereo_team.toml"


team_cfg = partial(load_as, TEAM, StereoConfig)  # team_cfg(**overrides) -> StereoConfig


def test_one_camera_on_the_mesh_runs_exactly_as_the_pure_loop():
    """A one-camera stereo scenario in camnet sim (world, camera, mesh and
    wire in between) takes the same images at the same poses as the pure
    loop of the experiments (`agents.stereo.sim.run_nbv`)."""
    base = team_cfg()
    p = base.params("c1")
    world = make_world("static", p.rig(), 4, n=5, dt=p.dt)
    look = [float(v) for v in world.targets.mean(axis=0)]
    for method in ("supremum", "straight"):
        cfg = team_cfg(**{"run.seed": 4, "run.duration_s": 3.0, "stereo.method": method,
                          "robots": [{"id": "c1", "start": [-15.0, 0.0, 0.0], "look": look}]})
        pure = run_nbv(cfg.params("c1"), method, make_world("static", p.rig(), 4, n=5, dt=p.dt), cfg.steps + 1)
        sim = simulate(cfg)
        sim.start()
        poses = [sim.world.poses["c1"][0].copy()]
        for _ in range(cfg.steps):
            sim.tick()
            poses.append(sim.world.poses["c1"][0].copy())
        assert np.allclose(np.array(poses), np.array(pure.poses), atol=1e-12, rtol=0)
        own = sim.world.scores["c1"]["own"]  # of the last image: its estimates came with the reply
        assert own.error == pytest.approx(pure.error[-1], rel=1e-9)


def test_a_camera_that_sees_nothing_knows_the_targets_through_the_mesh():
    """c2 looks away from the targets. Over the mesh it has team estimates
    of all five from its first images on (it does not image them); with
    every frame lost it has none. With the team objective the estimates
    turn it toward the targets and it images them."""
    robots = [{"id": "c1", "start": [-15.0, 0.0, 0.0]}, {"id": "c2", "start": [0.0, -15.0, 0.0],
                                                          "look": [0.0, -30.0, 0.0]}]
    seen = {}
    for loss in (0.0, 1.0):
        cfg = team_cfg(**{"run.duration_s": 4.0, "robots": robots, "mesh.link.loss": loss})
        sim = simulate(cfg)
        sim.start()
        first_team, first_seen = None, None
        for k in range(cfg.steps):
            sim.tick()
            c2 = sim.robots["c2"]
            if first_team is None and c2.team and len(c2.team) == 5:
                first_team = k
                errs = [np.linalg.norm(e.mean - sim.world.world.targets[i]) for i, e in c2.team.items()]
                assert not c2.core.kfs and max(errs) < 1.0
            if first_seen is None and sim.world.seen["c2"] > 0:
                first_seen = k
        seen[loss] = (first_team, first_seen)
    assert seen[0.0][0] is not None and seen[0.0][0] < 5 and seen[0.0][1] is not None
    assert seen[1.0] == (None, None)


def test_team_run_writes_its_folder(tmp_path):
    """camnet sim of the team config: the run folder, the summary against
    the world's rows, the recording's entities; each camera's team estimate
    ends more accurate than its own (the others see the targets from other
    sides)."""
    from helpers import recorded_entities

    from camnet.runtime.runfolder import read_metrics

    cfg = team_cfg(**{"run.duration_s": 3.0})
    summary = run_sim(cfg, runs_root=tmp_path, quiet=True)
    run_dir = tmp_path / summary["run_id"]
    on_disk = json.loads((run_dir / "summary.json").read_text())
    assert set(on_disk["robots"]) == {"c1", "c2", "c3"} and on_disk["late_replies"] == 0
    rows = read_metrics(run_dir)
    for rid, r in on_disk["robots"].items():
        errs = [v for t, src, name, v in rows if src == "world" and name == f"own_error/{rid}"]
        assert len(errs) == 30  # images 0 to 29 scored; image 30's estimates come with a reply no step follows
        assert r["final_team_error"] < r["final_error"] and r["final_team_trace"] < r["final_trace"]
    entities = recorded_entities(run_dir / "recording.rrd")
    assert {"/world/targets/t1", "/world/robots/c1/view", "/world/estimates/c2/t3", "/metrics/stereo/own_error/c3",
            "/metrics/stereo/team_error/c1", "/mesh/age_s/c1/c2"} <= entities
