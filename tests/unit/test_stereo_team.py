"""The stereo scenario (Freundlich et al. with several cameras): config,
wire, what a camera shares and how it fuses it, the one-camera run against
the pure loop, and the run folder."""

from __future__ import annotations

import json

import numpy as np
import pytest

from agents.stereo.camera import StereoCamera, pose_body
from agents.stereo.sim import run_nbv
from agents.stereo.team import MAX_SHARED_TARGETS, Shared, TargetShare, predict, team_estimates
from camnet.config import ConfigError, load_config
from camnet.lockstep_sim import LockstepSim, run_lockstep_sim
from camnet.stereo_config import StereoConfig
from mesh import wire
from world_sim.stereo import make_world

TEAM = "configs/stereo_team.toml"


def team_cfg(**overrides) -> StereoConfig:
    cfg = load_config(TEAM, overrides)
    assert isinstance(cfg, StereoConfig)
    return cfg


def test_stereo_config_is_checked_key_by_key():
    cfg = team_cfg()
    assert cfg.steps == 200 and cfg.params("c2").start == (0.0, -15.0, 2.0) and cfg.method("c1") == "supremum"
    for overrides, match in [
        ({"stereo.rhoo": 1.0}, "rhoo"),
        ({"stereo.targets": "rings"}, "model must be 'accel'"),
        ({"stereo.n_targets": MAX_SHARED_TARGETS + 1}, "n_targets"),
        ({"stereo.Q": [1.0, 2.0, 0.0, 2.0, 1.0, 0.0, 0.0, 0.0, 1.0]}, "positive definite"),
        ({"stereo.travel": -0.1}, "travel"),
        ({"stereo.method": "zigzag"}, "method"),
        ({"robots": [{"id": "c1", "start": [1.0, 0.0, 0.0], "look": [1.0, 0.0, 0.0]}]}, "look must differ"),
        ({"events": [{"t_s": 1.0, "action": "add", "robot": "c9"}]}, "not available in a stereo scenario"),
        ({"run.duration_s": 0.01}, "shorter than one image"),
    ]:
        with pytest.raises(ConfigError, match=match):
            team_cfg(**overrides)


def test_stereo_messages_are_validated():
    drops = wire.DropCounter()
    pose = pose_body(np.zeros(3), np.eye(3))
    ok = wire.decode(wire.encode("stereo_sense", "world", 1.0, step=3, pose=pose, pixels=[[0.0, 10.0, 2.0, -4.0]]),
                     drops)
    assert ok is not None and ok.body["pixels"] == [[0.0, 10.0, 2.0, -4.0]]
    for body in [{"step": 3, "pose": pose[:9], "pixels": []},  # not a pose
                 {"step": 3, "pose": pose, "pixels": [[-1.0, 1.0, 0.0, 0.0]]},  # no such target
                 {"step": 3, "pose": pose, "pixels": [[0.5, 1.0, 0.0, 0.0]]},
                 {"step": 3, "pose": pose, "pixels": [[0.0, float("nan"), 0.0, 0.0]]}]:
        assert wire.decode(wire.encode("stereo_sense", "world", 1.0, **body), drops) is None
    assert drops.total == 4
    assert wire.decode(wire.encode("stereo_drive", "c1", 1.0, step=1, pose=pose, estimates=[[0.0] * 9], team=[]),
                       drops) is None


def random_share(rng, vel_var: float = 0.0) -> TargetShare:
    A = rng.standard_normal((3, 3))
    return TargetShare(rng.standard_normal(3), A @ A.T + 0.1 * np.eye(3), rng.standard_normal(3), vel_var)


def test_shared_state_round_trip_and_rejects():
    rng = np.random.default_rng(3)
    s = Shared(np.array([1.0, 2.0, 3.0]), {0: random_share(rng), 4: random_share(rng, 0.5)})
    packed = np.array(s.pack())
    assert len(packed) == 3 + 2 * 14 <= wire.MAX_STATE_DIM
    back = Shared.unpack(packed)
    assert back is not None and set(back.targets) == {0, 4}
    assert np.allclose(back.targets[4].cov, s.targets[4].cov) and back.targets[4].vel_var == 0.5
    full = Shared(np.zeros(3), {i: random_share(rng) for i in range(MAX_SHARED_TARGETS)})
    assert len(full.pack()) <= wire.MAX_STATE_DIM
    bad = []
    for i, v in [(3, -1.0), (3, 0.5), (7, -2.0), (0, np.nan), (1, 1e7)]:  # index, a variance, NaN, too far
        x = packed.copy()
        x[i] = v
        bad.append(x)
    dup = packed.copy()
    dup[17] = dup[3]  # the same target twice
    bad += [dup, packed[:-1]]
    assert all(Shared.unpack(x) is None for x in bad)


def test_the_team_estimate_is_consistent_for_correlated_cameras_and_counts_nothing_twice():
    """Two cameras with correlated errors about one target (a shared part,
    as from the same quantization at similar views): the team estimate's
    covariance bounds the actual error (Monte Carlo), naive fusion's does
    not; the same estimate heard twice, or the own echoed back, changes
    nothing."""
    rng = np.random.default_rng(12)
    C = np.diag([0.04, 0.04, 0.2])
    Ua, Ub = C + np.diag([0.01, 0.05, 0.3]), C + np.diag([0.05, 0.01, 0.1])
    La, Lb, Lc = (np.linalg.cholesky(M) for M in (Ua - C, Ub - C, C))
    Pn = np.linalg.inv(np.linalg.inv(Ua) + np.linalg.inv(Ub))
    nees, naive = [], []
    for _ in range(2000):
        common = Lc @ rng.standard_normal(3)
        a, b = common + La @ rng.standard_normal(3), common + Lb @ rng.standard_normal(3)
        teammate = Shared(np.zeros(3), {0: TargetShare(b, Ub, np.zeros(3), 0.0)})
        team, gated = team_estimates({0: (a, Ua)}, [(teammate, 0.3)], "static")
        e = team[0]
        assert gated == 0 and e.sources == 2
        nees.append(e.mean @ np.linalg.solve(e.cov, e.mean))
        mn = Pn @ (np.linalg.solve(Ua, a) + np.linalg.solve(Ub, b))
        naive.append(mn @ np.linalg.solve(Pn, mn))
    assert np.mean(nees) <= 3.0 * 1.05 and np.mean(naive) > 3.0 * 1.2
    assert np.trace(e.cov) <= 1.01 * min(np.trace(Ua), np.trace(Ub)) < np.trace(Ua)
    echo = Shared(np.zeros(3), {0: TargetShare(a, Ua, np.zeros(3), 0.0)})
    own, _ = team_estimates({0: (a, Ua)}, [(echo, 0.0)], "static")
    assert np.allclose(own[0].mean, a) and np.allclose(own[0].cov, Ua)


def test_a_frame_heard_twice_changes_no_team_estimate():
    """The mesh table keeps one entry per camera, and the team estimate is
    recomputed from it: c2 hearing c1's frame a second time (relayed, or
    the same frame again) fuses c1's estimate once, not twice."""
    cfg = team_cfg(**{"mesh.link.loss": 0.0})
    sim = LockstepSim(cfg)
    sim.start()
    for _ in range(3):
        sim.step()
    c1, c2 = sim.agents["c1"], sim.agents["c2"]
    t = sim.ref.t_s
    frame = None
    tau = t
    while frame is None:
        frame = c1.tick(tau).air
        tau = c1.next_wake_s(tau + 1e-9)
    c2.on_air(tau, frame)
    once, _ = team_estimates(c2.own(), c2.teammates(tau), "static")
    c2.on_air(tau, frame)
    twice, _ = team_estimates(c2.own(), c2.teammates(tau), "static")
    assert set(once) == set(twice) == set(range(5))
    for i in once:
        assert np.array_equal(once[i].mean, twice[i].mean) and np.array_equal(once[i].cov, twice[i].cov)


def test_a_teammates_moving_target_predicted_over_its_age_stays_consistent():
    """A target whose position and velocity errors are correlated: the
    prediction (mean + age v, the bounded covariance) covers the error at
    the later time (Monte Carlo, the chi-square mean 3), where the mean
    moved with the covariance left as it was does not."""
    rng = np.random.default_rng(5)
    A = rng.standard_normal((6, 6))
    U = A @ A.T * 0.02 + 0.001 * np.eye(6)  # joint position-velocity covariance
    U[:3, 3:] = U[3:, :3] = 0.9 * np.sqrt(np.outer(np.diag(U[:3, :3]), np.diag(U[3:, 3:])))  # strongly correlated
    w = np.linalg.eigvalsh(U)
    U = U - min(w[0] - 1e-6, 0.0) * np.eye(6)
    L = np.linalg.cholesky(U)
    share = TargetShare(np.zeros(3), U[:3, :3], np.zeros(3), float(np.linalg.eigvalsh(U[3:, 3:]).max()))
    age = 0.8
    mean, cov = predict(share, age, "accel")
    nees, stale = [], []
    for _ in range(4000):
        err = L @ rng.standard_normal(6)  # the estimate's error in (position, velocity)
        e = err[:3] + age * err[3:]  # the position error `age` later (no process noise drawn: it only adds)
        nees.append(e @ np.linalg.solve(cov, e))
        stale.append(e @ np.linalg.solve(share.cov, e))
    assert np.allclose(mean, 0.0)
    assert np.mean(nees) <= 3.0 and np.mean(stale) > 3.5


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
        sim = LockstepSim(cfg)
        sim.start()
        poses = [sim.ref.poses["c1"][0].copy()]
        for _ in range(cfg.steps):
            sim.step()
            poses.append(sim.ref.poses["c1"][0].copy())
        assert np.allclose(np.array(poses), np.array(pure.poses), atol=1e-12, rtol=0)
        own = sim.ref.scores["c1"]["own"]  # of the last image: its estimates came with the reply
        assert own.error == pytest.approx(pure.error[-1], rel=1e-9)


def test_readings_that_cannot_be_this_runs_are_dropped():
    cfg = team_cfg()
    cam = StereoCamera.create("c1", cfg)
    good = {"step": 0, "pose": pose_body(np.array([-15.0, 0, 0]), np.eye(3)), "pixels": [[0.0, 30.0, 20.0, 1.0]]}
    assert cam.answer(0.0, good) is not None
    skew = np.eye(3)
    skew[0, 1] = 0.1
    for body, reason in [(good, "sense_step_not_new"),
                         ({**good, "step": 1, "pose": pose_body(np.zeros(3), skew)}, "sense_pose_not_a_rotation"),
                         ({**good, "step": 1, "pixels": [[7.0, 30.0, 20.0, 1.0]]}, "sense_target_index"),
                         ({**good, "step": 1, "pixels": [[0.0, 3000.0, 20.0, 1.0]]}, "sense_pixels_off_image")]:
        assert cam.answer(0.1, body) is None
        assert cam.node.stats.wire_drops.by_reason[reason] == 1
    assert set(cam.core.kfs) == {0}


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
        sim = LockstepSim(cfg)
        sim.start()
        first_team, first_seen = None, None
        for k in range(cfg.steps):
            sim.step()
            c2 = sim.agents["c2"]
            if first_team is None and c2.team and len(c2.team) == 5:
                first_team = k
                errs = [np.linalg.norm(e.mean - sim.ref.world.targets[i]) for i, e in c2.team.items()]
                assert not c2.core.kfs and max(errs) < 1.0
            if first_seen is None and sim.ref.seen["c2"] > 0:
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

    from camnet.runfolder import read_metrics

    cfg = team_cfg(**{"run.duration_s": 3.0})
    summary = run_lockstep_sim(cfg, runs_root=tmp_path, quiet=True)
    run_dir = tmp_path / summary["run_id"]
    on_disk = json.loads((run_dir / "summary.json").read_text())
    assert set(on_disk["robots"]) == {"c1", "c2", "c3"} and on_disk["late_replies"] == 0
    rows = read_metrics(run_dir)
    for rid, r in on_disk["robots"].items():
        errs = sorted((t, v) for t, src, name, v in rows if src == "world" and name == f"own_error/{rid}")
        assert r["final_error"] == errs[-1][1] and r["images"] == 31
        assert r["final_team_error"] < r["final_error"] and r["final_team_trace"] < r["final_trace"]
    entities = recorded_entities(run_dir / "recording.rrd")
    assert {"/world/targets/t1", "/world/robots/c1/view", "/world/estimates/c2/t3", "/metrics/stereo/own_error/c3",
            "/metrics/stereo/team_error/c1", "/mesh/age_s/c1/c2"} <= entities
