"""The stereo scenario (Freundlich et al. with several cameras): config,
wire, what a camera shares and how it fuses it, the one-camera run against
the pure loop, and the run folder."""

from __future__ import annotations

from functools import partial

import numpy as np
import pytest
from helpers import load_as, simulate

from camnet.agents.stereo.kf import TargetKF
from camnet.agents.stereo.team import MAX_SHARED_TARGETS, Shared, TargetShare, predict, team_estimates
from camnet.mesh import wire
from camnet.runtime.config import ConfigError
from camnet.scenarios.stereo.config import StereoConfig
from camnet.scenarios.stereo.messages import CODEC, pose_body
from camnet.scenarios.stereo.robot import StereoCamera

TEAM = "configs/stereo_team.toml"


team_cfg = partial(load_as, TEAM, StereoConfig)  # team_cfg(**overrides) -> StereoConfig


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
    ok = CODEC.decode(CODEC.encode("stereo_sense", "world", 1.0, step=3, pose=pose, pixels=[[0.0, 10.0, 2.0, -4.0]]),
                     drops)
    assert ok is not None and ok.body["pixels"] == [[0.0, 10.0, 2.0, -4.0]]
    for body in [{"step": 3, "pose": pose[:9], "pixels": []},  # not a pose
                 {"step": 3, "pose": pose, "pixels": [[-1.0, 1.0, 0.0, 0.0]]},  # no such target
                 {"step": 3, "pose": pose, "pixels": [[0.5, 1.0, 0.0, 0.0]]},
                 {"step": 3, "pose": pose, "pixels": [[0.0, float("nan"), 0.0, 0.0]]}]:
        assert CODEC.decode(CODEC.encode("stereo_sense", "world", 1.0, **body), drops) is None
    assert drops.total == 4
    assert CODEC.decode(CODEC.encode("stereo_drive", "c1", 1.0, step=1, pose=pose, estimates=[[0.0] * 9], team=[]),
                       drops) is None


def random_share(rng, vel_var: float = 0.0, acc_var: float = 0.0) -> TargetShare:
    A = rng.standard_normal((3, 3))
    return TargetShare(rng.standard_normal(3), A @ A.T + 0.1 * np.eye(3), rng.standard_normal(3), vel_var,
                       rng.standard_normal(3), acc_var)


def test_shared_state_round_trip_and_rejects():
    """A camera's state survives the wire; a state that is no camera's is
    dropped whole, a bad target row alone (counted), keeping the others."""
    rng = np.random.default_rng(3)
    s = Shared(np.array([1.0, 2.0, 3.0]), {0: random_share(rng), 4: random_share(rng, 0.5, 0.25)})
    packed = np.array(s.pack())
    assert len(packed) == 3 + 2 * 18 <= wire.MAX_STATE_DIM
    back, dropped = Shared.unpack(packed, 5)
    assert back is not None and dropped == 0 and set(back.targets) == {0, 4}
    b4, s4 = back.targets[4], s.targets[4]
    assert np.allclose(b4.cov, s4.cov) and np.allclose(b4.acc, s4.acc) and (b4.vel_var, b4.acc_var) == (0.5, 0.25)
    full = Shared(np.zeros(3), {i: random_share(rng) for i in range(MAX_SHARED_TARGETS)})
    assert len(full.pack()) <= wire.MAX_STATE_DIM
    for i, v in [(0, np.nan), (1, 1e7), (8, np.inf)]:  # a position beyond reach, anything non-finite
        x = packed.copy()
        x[i] = v
        assert Shared.unpack(x, 5) == (None, 0)
    assert Shared.unpack(packed[:-1], 5) == (None, 0)
    row0 = 3  # the first target row's index; then mean (3), covariance (6), v, l_v, acc, l_a
    for offset, v in [(0, -1.0), (0, 0.5), (4, -2.0), (13, -1.0), (17, -1.0), (2, 1e7)]:
        x = packed.copy()
        x[row0 + offset] = v
        got, dropped = Shared.unpack(x, 5)
        assert got is not None and set(got.targets) == {4} and dropped == 1, (offset, v)
    dup = packed.copy()
    dup[row0 + 18] = dup[row0]  # the same target twice: the second row dropped
    got, dropped = Shared.unpack(dup, 5)
    assert got is not None and set(got.targets) == {0} and dropped == 1
    got, dropped = Shared.unpack(packed, 4)  # target 4 does not exist in a run of 4
    assert got is not None and set(got.targets) == {0} and dropped == 1
    seen = TargetKF.start(np.zeros(3), np.eye(3), "accel", 0.1)
    lost = TargetKF.start(np.ones(3), np.eye(3), "accel", 0.1)
    lost.U = lost.U * 1e9  # long out of view: too uncertain to share
    assert set(Shared.of(np.zeros(3), {0: seen, 1: lost}).targets) == {0}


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
    assert np.trace(e.cov) <= min(np.trace(Ua), np.trace(Ub)) * (1 + 1e-12) and np.trace(e.cov) < np.trace(Ua)
    far = Shared(np.zeros(3), {0: TargetShare(b, 1e4 * Ub, np.zeros(3), 0.0)})  # much worse: never costs the own
    kept, _ = team_estimates({0: (a, Ua)}, [(far, 0.0), (far, 0.0)], "static")
    assert np.trace(kept[0].cov) <= np.trace(Ua) * (1 + 1e-12)
    echo = Shared(np.zeros(3), {0: TargetShare(a, Ua, np.zeros(3), 0.0)})
    own, _ = team_estimates({0: (a, Ua)}, [(echo, 0.0)], "static")
    assert np.allclose(own[0].mean, a) and np.allclose(own[0].cov, Ua)


def test_a_frame_heard_twice_changes_no_team_estimate():
    """The mesh table keeps one entry per camera, and the team estimate is
    recomputed from it: c2 hearing c1's frame a second time (relayed, or
    the same frame again) fuses c1's estimate once, not twice."""
    cfg = team_cfg(**{"mesh.link.loss": 0.0})
    sim = simulate(cfg)
    sim.start()
    for _ in range(3):
        sim.tick()
    c1, c2 = sim.robots["c1"], sim.robots["c2"]
    t = sim.world.t_s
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
    """A constant-acceleration filter (5b) after 60 images of a target 5 b
    away: its estimate shared (position marginal, velocity, acceleration and
    their variance bounds) and predicted over ages up to the mesh's
    staleness covers the error at the later time, by Monte Carlo over the
    filter's joint 9-state error moved by the model (5b) with its process
    noise (7): mean NEES at most 3, 95 % of the truths inside the 95 %
    ellipsoid. Without the acceleration terms it does not."""
    from camnet.agents.stereo.kf import CHI2_3_95, motion

    rng = np.random.default_rng(5)
    kf = TargetKF.start(np.zeros(3), 0.05 * np.eye(3), "accel", 0.1)
    Sigma = np.diag([0.002, 0.002, 0.05])  # a view's triangulation: poor in range
    for _ in range(60):
        kf.predict()
        kf.update(np.zeros(3), Sigma)
    L = np.linalg.cholesky(kf.U)
    share = TargetShare.of(kf)
    no_acc = TargetShare(share.mean, share.cov, share.vel, share.vel_var)
    for age in (0.2, 0.5, 1.0, 2.1):
        Phi, W = motion("accel", age)
        Lw = np.linalg.cholesky(W + 1e-15 * np.eye(9))
        errs = [(Phi @ (L @ rng.standard_normal(9)) + Lw @ rng.standard_normal(9))[:3] for _ in range(3000)]
        for s, consistent in ((share, True), (no_acc, False)):
            mean, cov = predict(s, age, "accel")
            assert np.allclose(mean, (Phi @ kf.z)[:3] if consistent else share.mean + age * share.vel)
            nees = np.array([e @ np.linalg.solve(cov, e) for e in errs])
            if consistent:  # conservative, but not by an order of magnitude (NEES 1.3 to 1.9 here)
                assert 1.0 <= nees.mean() <= 3.0 and np.mean(nees <= CHI2_3_95) >= 0.95, (age, nees.mean())
            elif age >= 1.0:
                assert nees.mean() > 3.5, (age, nees.mean())


def test_readings_that_cannot_be_this_runs_are_dropped():
    cfg = team_cfg()
    cam = StereoCamera.create("c1", cfg)
    good = {"step": 0, "pose": pose_body(np.array([-15.0, 0, 0]), np.eye(3)), "pixels": [[0.0, 30.0, 20.0, 1.0]]}
    assert cam.on_sense(0.0, good) is not None
    skew = np.eye(3)
    skew[0, 1] = 0.1
    for body, reason in [(good, "sense_step_not_new"),
                         ({**good, "step": 1, "pose": pose_body(np.zeros(3), skew)}, "sense_pose_not_a_rotation"),
                         ({**good, "step": 1, "pixels": [[7.0, 30.0, 20.0, 1.0]]}, "sense_target_index"),
                         ({**good, "step": 1, "pixels": [[0.0, 600.0, 20.0, 1.0]]}, "sense_pixels_off_image"),
                         ({**good, "step": 1, "pixels": [[0.0, 30.0, 20.0, 1.0], [0.0, 31.0, 20.0, 1.0]]},
                          "sense_duplicate_target")]:
        assert cam.on_sense(0.1, body) is None
        assert cam.node.stats.wire_drops.by_reason[reason] == 1
    assert set(cam.core.kfs) == {0}
    assert cam.on_sense(0.1, {**good, "step": 1, "pixels": [[1.0, 20.0, 20.0, 1.0]]}) is not None  # no disparity
    assert cam.no_disparity == 1 and set(cam.core.kfs) == {0}
    # the bounds are half the image plus rounding, and the run's calibration error
    assert cam.on_sense(0.2, {**good, "step": 2, "pixels": [[0.0, 30.0, 20.0, 520.0]]}) is None  # y off the image
    assert cam.node.stats.wire_drops.by_reason["sense_pixels_off_image"] == 2
    skewed = StereoCamera.create("c1", team_cfg(**{"stereo.distortion": [0.0, 1.0, 0.02]}))
    assert skewed.on_sense(0.0, {**good, "pixels": [[0.0, 30.0, 20.0, 520.0]]}) is not None  # within its skew


def test_the_world_scores_only_estimates_it_can_believe():
    """A reply whose pose is not a rotation is refused; an estimate with a
    covariance that is not positive definite (it would score as inside its
    ellipsoid) or a target listed twice is not scored; each is counted and
    published."""
    from camnet.scenarios.stereo.world import StereoReferee

    ref = StereoReferee(team_cfg())
    truth = ref.truth[0]
    pose = pose_body(np.array([-15.0, 0, 0]), np.eye(3))
    far = [0.0, *(truth[0] + 100.0), -1.0, 0.0, 0.0, -1.0, 0.0, -1.0]  # 173 b off, covariance -I
    good = [1.0, *truth[1], 1.0, 0.0, 0.0, 1.0, 0.0, 1.0]
    ref.on_reply("c1", {"step": 0, "pose": pose, "estimates": [far, good], "team": [good, good]})
    assert ref.rejected == {"drive_not_a_covariance": 1, "drive_duplicate_target": 1}
    own = ref.scores["c1"]["own"]
    assert own.targets == 1 and own.error == pytest.approx(0.0) and "team" not in ref.scores["c1"]
    skew = np.eye(3)
    skew[0, 1] = 0.1
    ref.on_reply("c2", {"step": 0, "pose": pose_body(np.zeros(3), skew), "estimates": [], "team": []})
    assert ref.rejected["drive_pose_not_a_rotation"] == 1 and "c2" not in ref.wanted
    _, world = ref.step()
    assert wire.decode(wire.encode("world", "world", ref.t_s, **world), wire.DropCounter()).body["metrics"][
        "rejected_drives"] == 3
