"""Several trackers (camnet's extension of Wei et al.): the tracking
scenario's config and messages, what a tracker shares and how the team's
estimate is fused, and the team in `camnet sim`."""

from __future__ import annotations

from functools import partial

import numpy as np
import pytest
from helpers import load_as

from camnet.agents.tracking.models import Phi_t, Q_t
from camnet.agents.tracking.team import Shared, adopt_if_better, predict, team_estimate, teammate_pose
from camnet.mesh import wire
from camnet.registry import load_config
from camnet.runtime.angles import wrap_pi
from camnet.runtime.config import ConfigError
from camnet.scenarios.tracking.config import TrackingConfig
from camnet.scenarios.tracking.messages import CODEC

TEAM = "configs/tracking_team.toml"


team_cfg = partial(load_as, TEAM, TrackingConfig)  # team_cfg(**overrides) -> TrackingConfig


def test_tracking_config_is_checked_key_by_key():
    cfg = team_cfg()
    with pytest.raises(ConfigError, match="finite"):
        load_config(TEAM, {"tracking.target_start": [float("nan"), 0.0, 0.0, 0.0]})
    with pytest.raises(ConfigError, match="below pi"):
        load_config(TEAM, {"tracking.triangle": True, "tracking.alpha": 3.5})
    assert cfg.steps == 300 and cfg.roster == ["r1", "r2", "r3"] and cfg.params("r2").robot_start[2] == 1.5708
    for key, value, words in [("tracking.gama", 2.0, "unknown key"), ("tracking.gamma", -1.0, "> 0"),
                              ("tracking.method", "greedy", "visibility"), ("scenario", "tracking2", "scenario"),
                              ("events", [{"t_s": 1.0, "action": "add", "robot": "r9"}], "not available"),
                              ("events", [{"t_s": 1.0, "action": "remove", "robot": "r9"}], "unknown robot"),
                              ("robots", [{"id": "r1", "start": [60.0, 0.0, 0.0]}], "inside W")]:
        with pytest.raises(ConfigError, match=words):
            load_config(TEAM, {key: value})


def test_tracking_messages_are_validated():
    drops = wire.DropCounter()
    ok = CODEC.encode("track_sense", "world", 1.0, step=5, odometry=[1.0, 0.1], target=[2.0, 0.3],
                     landmarks=[[3.0, 2.2, -0.1]])
    assert CODEC.decode(ok, drops).body["landmarks"] == [[3.0, 2.2, -0.1]]
    bad = [CODEC.encode("track_sense", "world", 1.0, step=5, odometry=[1.0], target=[], landmarks=[]),
           CODEC.encode("track_sense", "world", 1.0, step=5, odometry=[1.0, 0.0], target=[], landmarks=[[-1.0, 1, 1]]),
           CODEC.encode("drive", "r1", 1.0, step=-1, u=[0.0, 0.0], estimate=[]),
           CODEC.encode("drive", "r1", 1.0, step=1, u=[float("nan"), 0.0], estimate=[])]
    for data in bad:
        assert CODEC.decode(data, drops) is None
    assert drops.total == len(bad) and "kind" not in drops.by_reason
    for target in ([1.0], [-1.0, 0.2], [1.0, 2.0, 3.0]):  # one number, a negative range, three
        assert CODEC.decode(CODEC.encode("track_sense", "world", 1.0, step=5, odometry=[1.0, 0.0], target=target,
                                         landmarks=[]), wire.DropCounter()) is None
    world = wire.decode(wire.encode("world", "world", 0.0, robots={}, metrics={}), drops)
    assert world.body["targets"] == {}  # optional field, defaulted


def test_shared_state_round_trip_and_rejects():
    rng = np.random.default_rng(0)
    A = rng.standard_normal((4, 4))
    cov = A @ A.T + 0.1 * np.eye(4)
    s = Shared(np.array([1.0, 2.0, 0.5]), rng.standard_normal(4), cov, np.array([1.5, -0.2]))
    back = Shared.unpack(np.array(s.pack()), 50.0)
    assert back is not None and np.allclose(back.cov, cov) and np.allclose(back.pose, s.pose)
    assert np.allclose(back.u, s.u) and len(s.pack()) <= wire.MAX_STATE_DIM
    assert Shared.unpack(np.zeros(20), 50.0) is None  # not positive definite
    assert Shared.unpack(np.ones(7), 50.0) is None
    for bad in (dict(mean=np.array([1e10, 0.0, 0.0, 0.0])), dict(pose=np.array([0.0, 99.0, 0.0])),
                dict(mean=np.array([0.0, 0.0, 80.0, 0.0])), dict(cov=np.eye(4) * 1e-300),
                dict(cov=np.eye(4) * 1e12)):
        fields = {"pose": s.pose, "mean": s.mean, "cov": s.cov, "u": s.u, **bad}
        assert Shared.unpack(np.array(Shared(**fields).pack()), 50.0) is None, bad


def test_prediction_over_an_age_composes_the_per_step_model():
    """(41)-(42) over 3 dt at once equals three steps of dt."""
    dt, sigma = 0.2, 0.5
    m, P = np.array([1.0, -1.0, 0.3, 0.2]), np.diag([0.1, 0.2, 0.05, 0.05])
    m3, P3 = predict(m, P, 3 * dt, sigma)
    for _ in range(3):
        m, P = Phi_t(dt) @ m, Phi_t(dt) @ P @ Phi_t(dt).T + Q_t(dt, sigma)
    assert np.allclose(m3, m) and np.allclose(P3, P)


def test_the_same_estimate_arriving_twice_changes_nothing():
    """Fusing an estimate with itself returns it (CI with any w); and a
    tracker that hears a teammate's frame twice (relayed, or heard again)
    holds one table entry, so its team estimate and control are those of
    hearing it once (the node drops the second copy of a frame as a replay)."""
    rng = np.random.default_rng(1)
    A = rng.standard_normal((4, 4))
    own = Shared(np.zeros(3), rng.standard_normal(4), A @ A.T + np.eye(4), np.zeros(2))
    m, P, _ = team_estimate(own, [(own, 0.0)], 0.5)
    assert np.allclose(m, own.mean) and np.allclose(P, own.cov)

    from camnet.scenarios.tracking.robot import TrackerAgent

    cfg = team_cfg(**{"mesh.link.loss": 0.0})
    results = []
    for copies in (1, 2):
        a, b = TrackerAgent.create("r1", cfg), TrackerAgent.create("r2", cfg)
        b.on_readings(0.0, 0, np.zeros(2), None, {})
        b.core.ekf.q[3:5] += 0.7  # b holds a different estimate
        b.node.table.set_own(0.0, np.array(Shared.of(b.core.ekf, np.zeros(2)).pack()))
        frame = b.node.maybe_transmit(b.next_wake_s(0.0))
        assert frame is not None
        for _ in range(copies):
            a.on_air(0.1, frame)
            a.tick(0.2)
        u = a.on_readings(0.2, 1, np.zeros(2), None, {})
        results.append((u, a.core.ekf.q.copy(), a.team_trace, a.node.stats.frames_heard,
                        a.node.stats.wire_drops.by_reason.get("replayed", 0)))
    (u1, q1, t1, n1, r1), (u2, q2, t2, n2, r2) = results
    assert (n1, n2) == (1, 1) and (r1, r2) == (0, 1)  # the second copy is a replay: dropped and counted
    assert np.array_equal(u1, u2) and np.array_equal(q1, q2) and t1 == t2


def test_team_estimate_is_consistent_for_correlated_trackers():
    """Monte Carlo: two trackers whose errors share a common part (the same
    target's process noise); the fused covariance bounds the actual error
    covariance (NEES mean at most the dimension), where naive fusion that
    assumes independence does not."""
    rng = np.random.default_rng(2)
    C = np.diag([0.8, 0.8, 0.2, 0.2])  # common error
    Pa, Pb = C + np.diag([0.1, 0.5, 0.05, 0.1]), C + np.diag([0.5, 0.1, 0.1, 0.05])
    La, Lb, Lc = (np.linalg.cholesky(M) for M in (Pa - C, Pb - C, C))
    truth = np.zeros(4)
    nees_ci, nees_naive, sq_team, sq_a, sq_b = [], [], [], [], []
    for _ in range(2000):
        common = Lc @ rng.standard_normal(4)
        a = truth + common + La @ rng.standard_normal(4)
        b = truth + common + Lb @ rng.standard_normal(4)
        m, P, gated = team_estimate(Shared(np.zeros(3), a, Pa, np.zeros(2)),
                                    [(Shared(np.zeros(3), b, Pb, np.zeros(2)), 0.0)], 0.5)
        assert gated == 0
        nees_ci.append(m @ np.linalg.solve(P, m))
        sq_team.append(m @ m)
        sq_a.append(a @ a)
        sq_b.append(b @ b)
        Pn = np.linalg.inv(np.linalg.inv(Pa) + np.linalg.inv(Pb))
        mn = Pn @ (np.linalg.solve(Pa, a) + np.linalg.solve(Pb, b))
        nees_naive.append(mn @ np.linalg.solve(Pn, mn))
    assert np.mean(nees_ci) <= 4.0 * 1.05
    assert np.mean(nees_naive) > 4.0 * 1.3  # the check can tell the two apart
    # the other side (issue 20, finding 4): each tracker is sharp where the other is vague, so the team's
    # actual squared error must beat the better tracker's; the common error (trace 2.0 of their 2.75) cannot
    # be fused away, the rest can: the best linear fusion would reach 2.23 / 2.75 = 0.81, CI gets about 0.85
    # (Monte Carlo spread of the ratio about 0.02 with 2,000 draws). A fusion that discards the teammate (its
    # own estimate, ratio 1) would not.
    better = min(np.mean(sq_a), np.mean(sq_b))
    assert np.mean(sq_team) < 0.92 * better, (np.mean(sq_team), better)


def test_a_much_worse_tracker_adopts_the_team_estimate():
    from camnet.agents.tracking.agent import TrackingAgent
    from camnet.agents.tracking.params import TrackingParams

    agent = TrackingAgent.create(TrackingParams(), "visibility", np.zeros(3))
    ekf = agent.ekf
    ekf.P[3:, 3:] = np.eye(4) * 100.0
    ekf.P[:3, 3:] = 0.01
    ekf.P[3:, :3] = 0.01
    good = (np.array([3.0, 4.0, 0.0, 0.0]), np.eye(4) * 0.1)
    assert adopt_if_better(ekf, *good)
    assert np.allclose(ekf.q[3:], good[0]) and np.allclose(ekf.P[3:, 3:], good[1]) and not ekf.P[:3, 3:].any()
    np.linalg.cholesky(ekf.P)
    assert not adopt_if_better(ekf, good[0], good[1] * 2)  # not much better: keep the own


def _polygon(q: np.ndarray, fov, n_arc: int = 2000):
    """The FoV as a shapely polygon (the arc as n_arc segments)."""
    from shapely.geometry import Polygon

    a = fov.alpha / 2
    if fov.triangle:
        phis = np.array([q[2] - a, q[2] + a])
    else:
        phis = np.linspace(q[2] - a, q[2] + a, n_arc)
    return Polygon([(q[0], q[1])] + [(q[0] + fov.gamma * np.cos(p), q[1] + fov.gamma * np.sin(p)) for p in phis])


def _mass(poly, mu: np.ndarray, Sigma: np.ndarray, n: int = 40) -> float:
    """Gaussian mass over a convex polygon: a fan of triangles, each by a
    Duffy-collapsed tensor Gauss-Legendre rule (independent of the boundary
    quadrature under test); the triangles in blocks, as arrays."""
    if poly.is_empty:
        return 0.0
    x, w = np.polynomial.legendre.leggauss(n)
    s, ws = (x + 1) / 2, w / 2
    S, T = np.meshgrid(s, s, indexing="ij")
    W = np.outer(ws, ws) * S  # Jacobian of (s, t) -> (s, s t)
    pts = np.asarray(poly.exterior.coords)[:-1]
    Si, det = np.linalg.inv(Sigma), np.linalg.det(Sigma)
    total = 0.0
    for lo in range(1, len(pts) - 1, 256):
        p0, p1, p2 = pts[0], pts[lo:lo + 256], pts[lo + 1:lo + 257]
        p1 = p1[:len(p2)]
        area2 = np.abs((p1[:, 0] - p0[0]) * (p2[:, 1] - p0[1]) - (p2[:, 0] - p0[0]) * (p1[:, 1] - p0[1]))
        X = p0 + S[None, ..., None] * ((p1 - p0)[:, None, None, :] + T[None, ..., None] * (p2 - p1)[:, None, None, :])
        d = X - mu
        f = np.exp(-0.5 * np.sum((d @ Si) * d, axis=-1)) / (2 * np.pi * np.sqrt(det))
        total += float(np.sum(area2 * np.sum(W * f, axis=(1, 2))))
    return total


@pytest.mark.parametrize("triangle", [False, True])
@pytest.mark.parametrize("case", range(3))
def test_team_gradient_against_finite_differences_of_the_union(triangle, case):
    """dP(S(q) u C)/dq with C a teammate's FoV: the boundary integral with the
    covered parts dropped, against central differences of P(S) + P(C) -
    P(S n C) computed over shapely polygons by area quadrature."""
    from camnet.agents.tracking.visibility import Fov, p_detect_gradient

    fov = Fov(np.pi / 4, 2.5, triangle)
    a = np.array
    q, mate, mu, Sigma = [
        (a([0.0, 0.0, 0.1]), a([1.0, -1.2, 1.2]), a([1.6, 0.1]), a([[0.3, 0.1], [0.1, 0.2]])),
        (a([0.2, 0.3, -0.4]), a([2.8, -0.5, 2.9]), a([1.8, -0.4]), a([[0.5, -0.2], [-0.2, 0.4]])),
        (a([-1.0, 0.5, 0.0]), a([-0.5, 0.6, 0.05]), a([0.6, 0.8]), a([[0.2, 0.0], [0.0, 0.6]])),
    ][case]
    C = _polygon(mate, fov)
    mass_C = _mass(C, mu, Sigma)

    def union_mass(pose: np.ndarray) -> float:
        S = _polygon(pose, fov)
        return _mass(S, mu, Sigma) + mass_C - _mass(S.intersection(C), mu, Sigma)

    assert _polygon(q, fov).intersection(C).area > 0.05  # the case has an overlap to drop
    grad = p_detect_gradient(q, mu, Sigma, fov, covering=[mate])
    own = p_detect_gradient(q, mu, Sigma, fov)
    fd = np.zeros(3)
    for k, h in enumerate((1e-4, 1e-4, 1e-4)):
        e = np.zeros(3)
        e[k] = h
        fd[k] = (union_mass(q + e) - union_mass(q - e)) / (2 * h)
    assert np.allclose(grad, fd, atol=5e-4 * np.linalg.norm(fd) + 1e-6), (grad, fd)
    assert np.linalg.norm(own - fd) > 0.1 * np.linalg.norm(fd)  # dropping the covered parts matters here


def test_readings_that_cannot_be_this_runs_are_dropped_and_leave_the_filter_alone():
    from camnet.scenarios.tracking.robot import TrackerAgent

    cfg = team_cfg()
    a = TrackerAgent.create("r1", cfg)
    assert a.on_readings(0.0, 0, np.zeros(2), None, {}) is not None
    assert a.on_readings(0.2, 1, np.array([1.0, 0.1]), None, {}) is not None
    q, P = a.core.ekf.q.copy(), a.core.ekf.P.copy()
    for step, odo, target, lms, reason in [
            (1, np.array([1.0, 0.1]), None, {}, "sense_step_not_new"),
            (2, np.array([1e300, 0.0]), None, {}, "sense_odometry_range"),
            (2, np.array([1.0, 0.1]), None, {10_000: np.array([1.0, 0.0])}, "sense_landmark_index"),
            (2, np.array([1.0, 0.1]), np.array([40.0, 0.0]), {}, "sense_range")]:
        assert a.on_readings(0.4, step, odo, target, lms) is None
        assert a.node.stats.wire_drops.by_reason[reason] == 1
        assert np.array_equal(a.core.ekf.q, q) and np.array_equal(a.core.ekf.P, P)
    assert a.on_readings(0.4, 2, np.array([1.0, 0.1]), None, {}) is not None  # the next good step goes on


def test_a_contradicting_teammate_is_gated_out_of_the_team_estimate():
    own = Shared(np.zeros(3), np.array([1.0, 1.0, 0.0, 0.0]), np.eye(4) * 0.01, np.zeros(2))
    wrong = Shared(np.zeros(3), np.array([6.0, 1.0, 0.0, 0.0]), np.eye(4) * 0.01, np.zeros(2))
    near = Shared(np.zeros(3), np.array([1.05, 1.0, 0.0, 0.0]), np.eye(4) * 0.02, np.zeros(2))
    m, P, gated = team_estimate(own, [(wrong, 0.0), (near, 0.0)], 0.5)
    assert gated == 1 and abs(m[0] - 1.0) < 0.05
    lost = Shared(np.zeros(3), np.zeros(4), np.eye(4) * 400.0, np.zeros(2))  # a tracker that knows nothing
    m, _, gated = team_estimate(lost, [(wrong, 0.0)], 0.5)
    assert gated == 0 and abs(m[0] - 6.0) < 0.1


def test_a_teammate_at_the_same_pose_leaves_the_own_gradient():
    """Coincident boundaries do not count as covered: the union's boundary
    moves with the own one."""
    from camnet.agents.tracking.visibility import Fov, p_detect_gradient

    fov = Fov(np.pi / 6, 2.5)
    q, mu, Sigma = np.array([0.0, 0.0, 0.1]), np.array([1.4, 0.3]), np.diag([0.3, 0.2])
    assert np.allclose(p_detect_gradient(q, mu, Sigma, fov, covering=[q.copy()]),
                       p_detect_gradient(q, mu, Sigma, fov), rtol=1e-6, atol=1e-9)


def _arc(pose: np.ndarray, v: float, omega: float, t: float) -> np.ndarray:
    """The unicycle (1) under constant (v, omega) for t seconds, integrated
    exactly: heading theta0 + omega t, position along the circle of radius
    v / omega about p0 + (v / omega)(-sin theta0, cos theta0) (a straight
    line for omega = 0). Written from (1) alone, not from the code's (2)."""
    x, y, th = pose
    if omega == 0.0:
        return np.array([x + v * t * np.cos(th), y + v * t * np.sin(th), th])
    r = v / omega
    th1 = th + omega * t
    return np.array([x + r * (np.sin(th1) - np.sin(th)), y - r * (np.cos(th1) - np.cos(th)), th1])


@pytest.mark.parametrize(("v", "omega"), [(2.0, 0.4), (2.0, -0.4), (-1.5, 0.5), (1.0, 0.0), (3.0, 0.05)])
@pytest.mark.parametrize("ahead_s", [0.0, 0.05, 0.4, 1.3, 4.0])
def test_teammate_pose_follows_its_control(v, omega, ahead_s):
    """A teammate's predicted pose against the exact integral of (1) over the
    horizon. teammate_pose applies (2), which holds the heading over steps of
    at most h = 0.1 s: the heading is then exact, and the position is a left
    Riemann sum of v (cos, sin)(theta0 + omega t), off the integral by at
    most |v omega| h T / 2 (the integrand's derivative is |v omega|). A robot
    turning the wrong way is off by 2 |omega| T in heading and about
    |v omega| T^2 in position: 0.32 rad and 0.13 m at v = 2, omega = 0.4,
    T = 0.4 s, against a bound of 0.016 m."""
    s = Shared(np.array([1.0, 2.0, 0.3]), np.zeros(4), np.eye(4), np.array([v, omega]))
    got = teammate_pose(s, ahead_s)
    want = _arc(s.pose, v, omega, ahead_s)
    bound_m = abs(v * omega) * 0.1 * ahead_s / 2 + 1e-12
    assert abs(wrap_pi(got[2] - want[2])) < 1e-9, (got, want)
    assert np.hypot(*(got[:2] - want[:2])) <= bound_m, (got, want, bound_m)


def test_a_teammate_driven_round_a_full_circle_comes_back():
    """Geometry of (1): at constant (v, omega) the robot runs round a circle
    of radius |v / omega| centred to its left (omega > 0) and is back where
    it started, facing the same way, after 2 pi / |omega|; a quarter of the
    way round it is at centre + r (heading turned by pi / 2), i.e. displaced
    by r (1, 1) in the frame of the start heading, to the left."""
    v, omega, th = 1.0, 0.5, 0.3
    s = Shared(np.array([1.0, 2.0, th]), np.zeros(4), np.eye(4), np.array([v, omega]))
    period = 2 * np.pi / omega
    bound_m = v * omega * 0.1 * period / 2  # as above: (2)'s held heading over steps of at most 0.1 s
    back = teammate_pose(s, period)
    assert np.hypot(*(back[:2] - s.pose[:2])) <= bound_m and abs(wrap_pi(back[2] - th)) < 1e-9, back
    r = v / omega
    forward, left = np.array([np.cos(th), np.sin(th)]), np.array([-np.sin(th), np.cos(th)])
    quarter = teammate_pose(s, period / 4)
    assert np.hypot(*(quarter[:2] - (s.pose[:2] + r * forward + r * left))) <= bound_m / 4, quarter
    assert abs(wrap_pi(quarter[2] - (th + np.pi / 2))) < 1e-9
