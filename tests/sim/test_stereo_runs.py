"""Stereo cameras in `camnet sim` and whole one-camera runs: one camera on
the mesh takes the pure loop's images, a camera that sees nothing knows the
targets through the mesh, the barrier keeps every target in view for a
whole run, and the run folder."""


from __future__ import annotations

import json
import math
from functools import partial
from pathlib import Path

import numpy as np
import pytest
from helpers import load_as, sim_folder, simulate
from recorded_checks import F32_REL, recorded_ellipsoids, world_steps

from camnet.runtime.runfolder import read_metrics
from camnet.scenarios.stereo.config import StereoConfig
from camnet.scenarios.stereo.single import run_nbv
from camnet.world_sim.stereo import make_world

TEAM = "configs/stereo_team.toml"


team_cfg = partial(load_as, TEAM, StereoConfig)  # team_cfg(**overrides) -> StereoConfig


@pytest.fixture(scope="module")
def team_run(tmp_path_factory) -> tuple[StereoConfig, Path]:
    """camnet sim of the team config for 30 images after the first: its config and run folder."""
    cfg = team_cfg(**{"run.duration_s": 3.0})
    return cfg, sim_folder(cfg, tmp_path_factory.mktemp("stereo_team"))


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


@pytest.mark.long  # 8-15 s of one core: make test-long (make test's five minutes)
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


def test_team_run_writes_its_folder(team_run):
    """camnet sim of the team config: the run folder, the summary against
    the world's rows, the recording's entities; each camera's team estimate
    ends more accurate than its own (the others see the targets from other
    sides); and the headline figures recomputed from the recording
    (check_recorded_errors_and_traces)."""
    from helpers import recorded_entities

    _, run_dir = team_run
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
    check_recorded_errors_and_traces(team_run)  # here, not a test of its own: pytest-xdist's worksteal would
    # run the 12 s team run twice


def check_recorded_errors_and_traces(team_run) -> None:
    """The team run's headline figures, each camera's mean localization
    error and mean covariance trace over its own estimates of image k (the
    world's row of step k + 1), recomputed from what the recorder drew of
    those estimates: the 2-sigma ellipsoids of its telemetry, whose centres
    are the means and whose half sizes squared over 4 the covariance's
    eigenvalues (sum: the trace), against the recorded target truth. The
    telemetry of time t holds the estimates of the last image taken by
    then, k = floor(t / dt) (image k at k dt comes before that instant's
    slot); its own_trace and team_trace are the camera's own computations
    and must equal the world's. Rerun stores the ellipsoids in float32: a
    centre moves by at most 2^-24 of its norm, so the error by at most that
    of the largest; a half size by 2^-24, so the trace by 2^-23 of itself.
    The targets are static here, so the truth of image 0 (not recorded:
    the first world row is step 1's) is that of every step; the team
    estimates are not recorded (only their mean trace), so the team error
    is not checked."""
    cfg, run_dir = team_run
    dt_s, ids = cfg.stereo.dt, [r.id for r in cfg.robots]
    rows = read_metrics(run_dir)
    steps = world_steps(rows, dt_s)
    names = sorted(n.split("/")[1] for n in steps[1] if n.startswith("target_x/"))
    truth = {tid: np.array([steps[1][f"target_{a}/{tid}"] for a in "xyz"]) for tid in names}
    assert cfg.stereo.targets == "static" and len(names) == cfg.stereo.n_targets
    assert all(row[f"target_{a}/{tid}"] == truth[tid][i] for row in steps.values() for tid in names
               for i, a in enumerate("xyz"))
    told = {(src, round(t_s * 1e4), name): v for t_s, src, name, v in rows if name in ("own_trace", "team_trace")}
    checked: dict[str, set[int]] = {rid: set() for rid in ids}
    worst = {"error": 0.0, "trace": 0.0}  # the largest difference as a fraction of its bound
    for (rid, t_ns), drawn in sorted(recorded_ellipsoids(run_dir / "recording.rrd", "/world/estimates").items()):
        k = math.floor(t_ns / (dt_s * 1e9) + 1e-6)
        row = steps.get(k + 1, {})
        if f"own_error/{rid}" not in row:
            continue  # the last image's estimates: no step scores them
        centres = np.array([c for c, _ in drawn.values()])
        error = float(np.mean([np.linalg.norm(c - truth[tid]) for tid, (c, _) in drawn.items()]))
        trace = float(np.mean([np.sum(h**2) / 4.0 for _, h in drawn.values()]))
        error_bound = F32_REL * float(np.max(np.linalg.norm(centres, axis=1))) + 1e-15
        trace_bound = 2.0 * F32_REL * (1.0 + 1e-6) * trace
        where = f"{rid}, image {k}"
        assert row[f"estimated/{rid}"] == len(drawn), where
        assert abs(row[f"own_error/{rid}"] - error) <= error_bound, (where, row[f"own_error/{rid}"], error)
        assert abs(row[f"own_trace/{rid}"] - trace) <= trace_bound, (where, row[f"own_trace/{rid}"], trace)
        worst["error"] = max(worst["error"], abs(row[f"own_error/{rid}"] - error) / error_bound)
        worst["trace"] = max(worst["trace"], abs(row[f"own_trace/{rid}"] - trace) / trace_bound)
        for name in ("own_trace", "team_trace"):
            assert told[(rid, round(t_ns * 1e-5), name)] == pytest.approx(row[f"{name}/{rid}"], rel=1e-12), \
                (where, name)
        checked[rid].add(k)
    assert all(images == set(range(cfg.steps)) for images in checked.values()), checked
    summary = json.loads((run_dir / "summary.json").read_text())
    for rid in ids:
        last = steps[cfg.steps]
        r = summary["robots"][rid]
        assert (r["final_error"], r["final_trace"]) == (last[f"own_error/{rid}"], last[f"own_trace/{rid}"])
