"""Wei et al.: P_d and its gradient against Monte Carlo and finite
differences, the range-bearing Jacobian against finite differences, EKF
consistency (NEES), and the controllers' one-run behaviour."""

import math

import numpy as np
import pytest
from scipy import stats

from camnet.agents.tracking.ekf import JointEKF
from camnet.agents.tracking.models import Phi_t, Q_t, in_sector, propagate_robot, range_bearing, range_bearing_jacobians
from camnet.agents.tracking.visibility import Fov, p_detect, p_detect_gradient

SECTOR = Fov(math.pi / 3, 2.5)
TRIANGLE = Fov(math.pi / 3, 2.5, triangle=True)
POSE = np.array([0.3, -0.2, 0.4])


def straddling(edge: str) -> tuple[np.ndarray, np.ndarray]:
    """A Gaussian centred on one edge of the FoV at POSE (so half of it
    lies outside), elongated across that edge."""
    x, y, th = POSE
    a, g = SECTOR.alpha / 2, SECTOR.gamma
    if edge == "left":
        ang, dist = th + a, 1.2
    elif edge == "right":
        ang, dist = th - a, 1.4
    else:  # the far edge (the arc, or BC of the triangle)
        ang, dist = th + 0.1, g * math.cos(a) if edge == "far_triangle" else g
    mu = np.array([x + dist * math.cos(ang), y + dist * math.sin(ang)])
    c, s = math.cos(ang), math.sin(ang)
    R = np.array([[c, -s], [s, c]])
    return mu, R @ np.diag([0.15, 0.05]) @ R.T


def inside(fov: Fov, pts: np.ndarray) -> np.ndarray:
    """Membership by an independent test: polar coordinates about the apex
    (sector), or half-planes (triangle)."""
    d = pts - POSE[:2]
    bearing = np.angle(np.exp(1j * (np.arctan2(d[:, 1], d[:, 0]) - POSE[2])))
    within = np.abs(bearing) <= fov.alpha / 2
    if fov.triangle:
        along = d @ np.array([math.cos(POSE[2]), math.sin(POSE[2])])
        return within & (along <= fov.gamma * math.cos(fov.alpha / 2))
    return within & (np.hypot(d[:, 0], d[:, 1]) <= fov.gamma)


@pytest.mark.parametrize("fov", [SECTOR, TRIANGLE], ids=["sector", "triangle"])
@pytest.mark.parametrize("edge", ["left", "right", "far"])
def test_p_detect_against_monte_carlo_and_its_gradient_against_finite_differences(fov, edge):
    mu, Sigma = straddling("far_triangle" if edge == "far" and fov.triangle else edge)
    rng = np.random.default_rng(5)
    n = 400_000
    hits = inside(fov, rng.multivariate_normal(mu, Sigma, n)).mean()
    p = p_detect(POSE, mu, Sigma, fov)
    assert 0.2 < p < 0.8, "the Gaussian straddles the edge"
    assert abs(p - hits) < 4 * math.sqrt(p * (1 - p) / n), (p, hits)  # within 4 standard errors
    g = p_detect_gradient(POSE, mu, Sigma, fov)
    h = 1e-5
    fd = np.array([(p_detect(POSE + e * h, mu, Sigma, fov) - p_detect(POSE - e * h, mu, Sigma, fov)) / (2 * h)
                   for e in np.eye(3)])
    np.testing.assert_allclose(g, fd, rtol=1e-5, atol=1e-7)
    assert np.linalg.norm(g) > 0.1


def test_arc_adds_nothing_to_the_heading_derivative_but_bc_does():
    """The INDEX erratum on (36): for a Gaussian on the far edge, turning the
    sector about its apex slides the arc along itself, while the triangle's
    edge BC sweeps area. Both Gaussians sit off the FoV's axis and are
    elongated obliquely, so a rotation about any other point than the apex
    (one on the axis included) would move the arc or BC along its normal and
    fail the test."""
    h = 1e-5
    turn = np.array([0.0, 0.0, h])
    c, s = math.cos(POSE[2] + 0.7), math.sin(POSE[2] + 0.7)
    R = np.array([[c, -s], [s, c]])
    Sigma = R @ np.diag([0.012, 0.004]) @ R.T  # about 0.1 m, far (>= 6 std devs) from the straight edges
    ray = POSE[2] + 0.25  # 0.25 rad off the axis, inside the aperture (half-aperture pi/6)
    mu_s = POSE[:2] + 2.5 * np.array([math.cos(ray), math.sin(ray)])  # on the arc
    g_sec = p_detect_gradient(POSE, mu_s, Sigma, SECTOR)
    fd_sec = (p_detect(POSE + turn, mu_s, Sigma, SECTOR) - p_detect(POSE - turn, mu_s, Sigma, SECTOR)) / (2 * h)
    assert abs(g_sec[2]) < 1e-6 and abs(fd_sec) < 1e-6, (g_sec, fd_sec)
    assert np.linalg.norm(g_sec[:2]) > 1.0  # the arc does move with the position
    far = 2.5 * math.cos(math.pi / 6)  # the far edge BC
    mu_t = POSE[:2] + far / math.cos(0.25) * np.array([math.cos(ray), math.sin(ray)])  # on BC, the same ray
    g_tri = p_detect_gradient(POSE, mu_t, Sigma, TRIANGLE)[2]
    fd = (p_detect(POSE + turn, mu_t, Sigma, TRIANGLE) - p_detect(POSE - turn, mu_t, Sigma, TRIANGLE)) / (2 * h)
    assert g_tri == pytest.approx(fd, rel=1e-5) and abs(g_tri) > 0.01


@pytest.mark.parametrize("fov", [SECTOR, TRIANGLE], ids=["sector", "triangle"])
@pytest.mark.parametrize("edge", ["left", "far"])
def test_p_detect_and_its_gradient_resolve_a_narrow_gaussian(fov, edge):
    """sigma = 0.02 m (a fixed 48 Gauss-Legendre points per edge was off by
    1e-2 in P_d and 40 % in the gradient here): P_d against the exact
    half-plane mass (the Gaussian sits on one straight edge, far from the
    corners) and against Monte Carlo, the gradient against finite
    differences and, for the position, against the half-plane's
    closed form."""
    x, y, th = POSE
    a = fov.alpha / 2
    if edge == "left":
        ang, dist = th + a, 1.3
        n = np.array([-math.sin(ang), math.cos(ang)])  # outward normal of the left edge
    else:
        ang = th + 0.1
        dist = 2.5 * math.cos(a) / math.cos(0.1) if fov.triangle else 2.5
        n = np.array([math.cos(th), math.sin(th)]) if fov.triangle else np.array([math.cos(ang), math.sin(ang)])
    c, s = math.cos(ang + 0.4), math.sin(ang + 0.4)
    R = np.array([[c, -s], [s, c]])
    Sigma = R @ np.diag([0.02**2, 0.03**2]) @ R.T
    mu = np.array([x + dist * math.cos(ang), y + dist * math.sin(ang)]) - 0.3 * 0.02 * n  # just inside
    p = p_detect(POSE, mu, Sigma, fov)
    sd_n = math.sqrt(n @ Sigma @ n)
    if fov.triangle or edge == "left":  # a straight edge: the half-plane's mass and flux are exact
        assert p == pytest.approx(stats.norm.cdf(0.3 * 0.02 / sd_n), abs=1e-9)
        g = p_detect_gradient(POSE, mu, Sigma, fov)
        np.testing.assert_allclose(g[:2], n * stats.norm.pdf(0.3 * 0.02 / sd_n) / sd_n, rtol=1e-7)
    rng = np.random.default_rng(11)
    m = 400_000
    hits = inside(fov, rng.multivariate_normal(mu, Sigma, m)).mean()
    assert abs(p - hits) < 4 * math.sqrt(p * (1 - p) / m), (p, hits)
    g = p_detect_gradient(POSE, mu, Sigma, fov)
    h = 1e-6
    fd = np.array([(p_detect(POSE + e * h, mu, Sigma, fov) - p_detect(POSE - e * h, mu, Sigma, fov)) / (2 * h)
                   for e in np.eye(3)])
    np.testing.assert_allclose(g, fd, rtol=1e-5, atol=1e-5)
    assert np.linalg.norm(g[:2]) > 10.0


def test_range_bearing_jacobians_against_finite_differences():
    rng = np.random.default_rng(1)
    for _ in range(20):
        q_r = np.array([*rng.uniform(-5, 5, 2), rng.uniform(-math.pi, math.pi)])
        x = q_r[:2] + rng.uniform(0.5, 3.0) * np.array([math.cos(a := rng.uniform(-3, 3)), math.sin(a)])
        H_r, H_x = range_bearing_jacobians(q_r, x)
        h = 1e-6
        for k in range(3):
            e = np.zeros(3)
            e[k] = h
            d = range_bearing(q_r + e, x) - range_bearing(q_r - e, x)
            d[1] = (d[1] + math.pi) % (2 * math.pi) - math.pi
            np.testing.assert_allclose(H_r[:, k], d / (2 * h), atol=1e-6)
        for k in range(2):
            e = np.zeros(2)
            e[k] = h
            d = range_bearing(q_r, x + e) - range_bearing(q_r, x - e)
            d[1] = (d[1] + math.pi) % (2 * math.pi) - math.pi
            np.testing.assert_allclose(H_x[:, k], d / (2 * h), atol=1e-6)
    assert in_sector(np.zeros(3), [2.0, 0.5], math.pi / 3, 2.5)
    assert not in_sector(np.zeros(3), [2.0, 1.5], math.pi / 3, 2.5)  # outside the aperture
    assert not in_sector(np.zeros(3), [2.6, 0.0], math.pi / 3, 2.5)  # beyond the radius


@pytest.mark.long  # 10,000 EKF steps, 17 s: make test-long (make test's five minutes)
def test_ekf_is_consistent_with_landmarks_in_view():
    """Bar-Shalom's NEES test on a long run (500 steps) circling among
    landmarks, the target in view all along (a sensor that sees nearly all
    round, 8 m): over N = 20 Monte Carlo runs the average NEES of the
    7-state estimate at each step lies in its 95 % chi-square interval
    chi2(N 7)/N at 90 % of the steps or more, and its mean over the run is
    within 15 % of 7 (about 10 % above is the linearization's share). (A
    target that leaves the view and is re-acquired with a prior of metres at
    a few metres' range breaks the linearization of the bearing: the EKF is
    then overconfident, as EKFs are.)"""
    dt, sigma, aperture, radius = 0.2, 0.05, 6.0, 8.0
    R = np.diag([0.075**2, (math.pi / 36) ** 2])
    Q_r = np.diag([0.06**2, (math.pi / 180) ** 2])
    landmarks = np.array([[x, y] for x in range(-6, 7, 3) for y in range(-6, 7, 3)], float)
    steps, runs = 500, 20
    nees = np.zeros((runs, steps))
    for seed in range(runs):
        rng = np.random.default_rng(seed)
        q_r, q_t = np.array([0.0, -3.0, 0.0]), np.zeros(4)
        P0 = np.diag([1e-4, 1e-4, 1e-4, 1e-2, 1e-2, 1e-2, 1e-2])
        est0 = np.concatenate([q_r, q_t]) + rng.multivariate_normal(np.zeros(7), P0)
        ekf = JointEKF(q=est0, P=P0, Q_r=Q_r, R_t=R, R_l=R, sigma=sigma, landmarks=landmarks)
        Lt = np.linalg.cholesky(Q_t(dt, sigma))
        sd = np.sqrt(np.diag(R))
        for k in range(steps):
            u = np.array([1.0, 1.0 / 3.0])  # a circle of 3 m radius about the origin
            q_r = propagate_robot(q_r, u, dt)
            q_t = Phi_t(dt) @ q_t + Lt @ rng.standard_normal(4)
            ekf.predict(u + np.sqrt(np.diag(Q_r)) * rng.standard_normal(2), dt)
            z_t = range_bearing(q_r, q_t[:2]) + sd * rng.standard_normal(2) \
                if in_sector(q_r, q_t[:2], aperture, radius) else None
            z_l = {i: range_bearing(q_r, lm) + sd * rng.standard_normal(2) for i, lm in enumerate(landmarks)
                   if in_sector(q_r, lm, aperture, radius)}
            ekf.update(z_t, z_l)
            nees[seed, k] = ekf.nees(np.concatenate([q_r, q_t]))
    avg = nees.mean(axis=0)
    lo, hi = stats.chi2.ppf([0.025, 0.975], df=7 * runs) / runs
    inside = np.mean((avg >= lo) & (avg <= hi))
    assert inside >= 0.9, (inside, lo, hi, avg.mean())
    assert 0.85 * 7 < avg.mean() < 1.15 * 7, avg.mean()


def test_covariance_intersection_counts_the_same_information_once_and_stays_consistent():
    """Fusing an estimate with itself changes nothing (a relayed or echoed
    estimate is not counted twice). With two estimates whose errors are
    correlated (they share half their error), naive fusion that assumes
    independence is overconfident (mean NEES well above the dimension)
    while CI is not (Monte Carlo, 4,000 draws)."""
    from camnet.agents.tracking.fusion import covariance_intersection

    A = np.array([[0.5, 0.1], [0.1, 0.3]])
    a = np.array([1.0, -2.0])
    x, P, _ = covariance_intersection(a, A, a, A)
    np.testing.assert_allclose(x, a, atol=1e-12)
    np.testing.assert_allclose(P, A, atol=1e-12)
    rng = np.random.default_rng(9)
    truth = np.zeros(2)
    ci, naive = [], []
    for _ in range(4000):
        shared = rng.multivariate_normal(np.zeros(2), A / 2)
        ea = shared + rng.multivariate_normal(np.zeros(2), A / 2)
        eb = shared + rng.multivariate_normal(np.zeros(2), A / 2)
        x, P, _ = covariance_intersection(truth + ea, A, truth + eb, A)
        ci.append(x @ np.linalg.solve(P, x))
        Pn = np.linalg.inv(2 * np.linalg.inv(A))
        xn = Pn @ (np.linalg.solve(A, truth + ea) + np.linalg.solve(A, truth + eb))
        naive.append(xn @ np.linalg.solve(Pn, xn))
    assert np.mean(ci) <= 2.0 * 1.05 and np.mean(naive) > 2.0 * 1.3, (np.mean(ci), np.mean(naive))
    # and not by keeping one input (issue 20, finding 4): correlated the same way, but each sharp where
    # the other is vague, the fused error is well below the better input's (a fusion that discards the
    # teammate, w = 1, has exactly the own input's)
    A, B = np.diag([0.05, 2.0]), np.diag([2.0, 0.05])
    fused, err_a, err_b = [], [], []
    for _ in range(400):  # the gap is tenfold: 400 draws put each mean within a few percent
        shared = rng.normal(size=2) * np.sqrt(0.025)  # half of the sharp axis's variance, in both
        ea = shared + rng.multivariate_normal(np.zeros(2), A - 0.025 * np.eye(2))
        eb = shared + rng.multivariate_normal(np.zeros(2), B - 0.025 * np.eye(2))
        x, P, _ = covariance_intersection(truth + ea, A, truth + eb, B)
        fused.append(x @ x)
        err_a.append(ea @ ea)
        err_b.append(eb @ eb)
    # each input's mean squared error is tr A = tr B = 2.05; CI's (w = 1/2) about tr P = 0.195
    assert np.mean(fused) < 0.25 * min(np.mean(err_a), np.mean(err_b)), (np.mean(fused), np.mean(err_a))


def test_covariance_intersection_beats_the_better_input_when_they_complement():
    """The other side (issue 20, finding 4): not needlessly conservative.
    Two estimates, each sharp where the other is vague: with w minimizing the
    trace, (w A^-1 + (1-w) B^-1)^-1 has its minimum at w = 1/2 by symmetry,
    P = diag(1 / (0.5/0.1 + 0.5/10)) * 2 = 0.198 I (closed form), far below
    either input's trace (10.1), and x the same weighted mean. Negative
    control: a fusion that discards the teammate (w = 1) keeps A and fails."""
    from camnet.agents.tracking.fusion import covariance_intersection

    A, B = np.diag([0.1, 10.0]), np.diag([10.0, 0.1])
    a, b = np.array([1.0, 5.0]), np.array([-3.0, 2.0])
    closed_P = np.eye(2) / (0.5 / 0.1 + 0.5 / 10.0)
    closed_x = closed_P @ (0.5 * np.linalg.solve(A, a) + 0.5 * np.linalg.solve(B, b))

    def beats_the_better_input(fuse) -> bool:
        x, P, _ = fuse(a, A, b, B)
        return np.trace(P) < 0.5 * min(np.trace(A), np.trace(B)) and np.allclose(x, closed_x, atol=1e-9)

    x, P, w = covariance_intersection(a, A, b, B)
    assert w == pytest.approx(0.5) and np.allclose(P, closed_P, atol=1e-12) and np.allclose(x, closed_x, atol=1e-12)
    assert beats_the_better_input(covariance_intersection)
    assert not beats_the_better_input(lambda a, A, b, B: (a, A, 1.0))  # discards the teammate


def test_tracking_experiment_parameters_are_checked(tmp_path):
    from camnet.experiments import run_experiment

    with pytest.raises(ValueError, match="not a tracking parameter"):
        run_experiment("visibility-single", quick=True, runs_root=tmp_path, params={"sigma": 0.2})
    with pytest.raises(ValueError, match="expected a float"):
        run_experiment("visibility-single", quick=True, runs_root=tmp_path, params={"target_sigma": "fast"})
    with pytest.raises(ValueError, match="coverage-corner-cameras takes none"):
        run_experiment("coverage-corner-cameras", quick=True, runs_root=tmp_path, params={"gain": 1.0})


def test_world_target_path_depends_only_on_the_seed_and_sensing_follows_the_fov():
    """Both methods face the same target: its path does not depend on what
    the robots do; a robot senses the target only when it is in its true
    sector, and the odometry reads the control plus noise of the stated size."""
    from camnet.agents.tracking.params import TrackingParams
    from camnet.world_sim.tracking import TrackingWorld

    p = TrackingParams()
    a = TrackingWorld(p, 4, {"r1": np.array([-1.5, 0.0, 0.0])})
    b = TrackingWorld(p, 4, {"r1": np.array([-1.5, 0.0, 0.0]), "r2": np.array([3.0, 3.0, 1.0])})
    odo = []
    for _ in range(200):
        sa = a.step({"r1": np.array([1.0, 0.2])})["r1"]
        b.step({"r1": np.array([-2.0, -0.5]), "r2": np.array([0.5, 0.0])})
        np.testing.assert_array_equal(a.target, b.target)
        assert (sa.target is not None) == in_sector(a.robots["r1"], a.target[:2], p.alpha, p.gamma)
        odo.append(sa.odometry - [1.0, 0.2])
    np.testing.assert_allclose(np.std(odo, axis=0), p.odo_sigma, rtol=0.25)


def test_alg1_projects_onto_U_instead_of_freezing_at_its_edge():
    """Warm-started on U's edge (full speed, full left turn) with the target
    ahead and to the right: the first printed step leaves U (turn past the
    full right rate), so the printed loop would return the previous control.
    Projected onto U, the steps reach a control with a much higher P_d, a
    fixed point of the projected step."""
    from camnet.agents.tracking.control import VisibilityController
    from camnet.agents.tracking.models import B_r
    from camnet.agents.tracking.params import TrackingParams

    p = TrackingParams()
    ctrl = VisibilityController(p.fov(), p.box(), p.dt)
    q, mu, Sigma, u0 = np.zeros(3), np.array([2.4, -0.3]), np.diag([0.04, 0.02]), np.array([3.0, 0.5])
    assert not p.box().contains(u0 + ctrl.eta * ctrl.dPd_du(q, u0, mu, Sigma))  # the printed rule stops here

    def pd(u):
        return p_detect(q + B_r(0.0, p.dt) @ u, mu, Sigma, p.fov())

    u, rule = ctrl.control(q, mu, Sigma, u0)
    assert rule == "gradient" and p.box().contains(u)
    assert pd(u) > pd(u0) + 0.4, (pd(u0), pd(u))
    # without the iteration bound the loop ends at a fixed point of the projected step
    unbounded = VisibilityController(p.fov(), p.box(), p.dt, max_iter=5000)
    u, _ = unbounded.control(q, mu, Sigma, u0)
    step = p.box().clip(u + ctrl.eta * ctrl.dPd_du(q, u, mu, Sigma)) - u
    assert np.linalg.norm(step) <= ctrl.epsilon


@pytest.mark.parametrize("distance", [1.0, 6.0, 15.0])
@pytest.mark.parametrize("bearing", [math.pi / 4, math.pi / 2, 3 * math.pi / 4, math.pi, -math.pi / 2,
                                     -3 * math.pi / 4])
def test_pursuit_from_a_lost_state_brings_a_static_target_into_view(distance, bearing):
    """A static target out of view at `distance` and relative `bearing`
    (a tight Gaussian on it, P_d below lost_p): the controller pursues, and
    the target is in the FoV within the steps a half turn at the full rate
    plus the straight drive at full speed take, with every control in U."""
    from camnet.agents.tracking.control import VisibilityController
    from camnet.agents.tracking.params import TrackingParams

    p = TrackingParams()
    ctrl = VisibilityController(p.fov(), p.box(), p.dt)
    target = distance * np.array([math.cos(bearing), math.sin(bearing)])
    Sigma = np.eye(2) * 0.05**2
    q, u = np.zeros(3), np.zeros(2)
    bound = math.ceil(math.pi / (p.w_max * p.dt)) + math.ceil(distance / (p.v_max * p.dt))
    rules = []
    for _ in range(bound):
        u, rule = ctrl.control(q, target, Sigma, u)
        rules.append(rule)
        assert p.box().contains(u)
        q = propagate_robot(q, u, p.dt)
        if in_sector(q, target, p.alpha, p.gamma):
            break
    else:
        pytest.fail(f"not in view after {bound} steps: robot {q}, rules {rules}")
    assert rules[0] == "pursue"


def test_pursuit_aims_the_incircle_centre_and_backs_up_from_a_close_target():
    """pursue alone, from several bearings: the target ends at the incircle
    centre (where the FoV is widest), not at the apex; a target just behind
    is reached by backing up (v < 0)."""
    from camnet.agents.tracking.control import incircle_center, pursue
    from camnet.agents.tracking.params import TrackingParams

    p = TrackingParams()
    fov, box = p.fov(), p.box()
    for bearing in np.linspace(-math.pi, math.pi, 9):
        target = 5.0 * np.array([math.cos(bearing), math.sin(bearing)])
        q = np.array([0.0, 0.0, 0.3])
        for _ in range(80):
            q = propagate_robot(q, pursue(q, target, box, fov, p.dt), p.dt)
        assert np.hypot(*(incircle_center(q, fov) - target)) < 0.05, (bearing, q)
    behind = np.array([-0.5, 0.0])
    assert pursue(np.zeros(3), behind, box, fov, p.dt)[0] < 0


def test_the_target_is_reflected_at_the_walls():
    """A target heading for a corner (process noise ~0) bounces: it stays in
    W, each wall negates its velocity component, its speed is kept; with
    noise (a small W, 3,000 steps) it never leaves W and is never pinned on
    a wall."""
    from camnet.agents.tracking.params import TrackingParams
    from camnet.world_sim.tracking import TrackingWorld

    hw = 5.0
    p = TrackingParams(half_width=hw, target_sigma=1e-9)
    w = TrackingWorld(p, 0, {"r1": np.zeros(3)}, target=np.array([hw - 0.1, -hw + 0.3, 2.0, -3.0]))
    w.step({"r1": np.zeros(2)})
    # past both walls by 0.3 m (x = hw + 0.3, y = -hw - 0.3): mirrored at x = hw and at y = -hw
    np.testing.assert_allclose(w.target, [hw - 0.3, -hw + 0.3, -2.0, 3.0], atol=1e-6)
    w.step({"r1": np.zeros(2)})
    np.testing.assert_allclose(w.target, [hw - 0.7, -hw + 0.9, -2.0, 3.0], atol=1e-6)  # moving inward
    for _ in range(500):
        w.step({"r1": np.zeros(2)})
        assert np.all(np.abs(w.target[:2]) <= hw)
        np.testing.assert_allclose(np.abs(w.target[2:]), [2.0, 3.0], atol=1e-6)
    p = TrackingParams(half_width=3.0, target_sigma=1.0)
    w = TrackingWorld(p, 1, {"r1": np.zeros(3)})
    flips = 0
    for _ in range(3000):
        v = w.target[2:].copy()
        w.step({"r1": np.zeros(2)})
        assert np.all(np.abs(w.target[:2]) < 3.0)
        flips += int(np.sum(np.sign(v) != np.sign(w.target[2:])))
    assert flips > 10


def test_a_robot_driven_into_a_wall_turns_in_place_and_its_odometry_says_so():
    """A move that would leave W is not made: the robot turns in place, and
    its odometry reads (0, omega) + noise; the free steps read the command."""
    from camnet.agents.tracking.params import TrackingParams
    from camnet.world_sim.tracking import TrackingWorld

    p = TrackingParams(half_width=3.0)  # smaller than the commanded circle (10 m radius): the walls come often
    hw, u = p.half_width, np.array([3.0, 0.3])
    w = TrackingWorld(p, 2, {"r1": np.array([hw - 0.2, 0.0, 0.0])})
    blocked, free = [], []
    for _ in range(600):
        before = w.robots["r1"].copy()
        s = w.step({"r1": u})["r1"]
        after = w.robots["r1"]
        assert np.all(np.abs(after[:2]) <= hw)
        if np.array_equal(after[:2], before[:2]):
            np.testing.assert_array_equal(w.applied["r1"], [0.0, 0.3])
            assert after[2] == pytest.approx(float(np.angle(np.exp(1j * (before[2] + 0.3 * p.dt)))))
            blocked.append(s.odometry)
        else:
            free.append(s.odometry)
    assert len(blocked) > 50 and len(free) > 50
    sd = np.asarray(p.odo_sigma)
    for readings, mean in ((blocked, [0.0, 0.3]), (free, [3.0, 0.3])):
        err = np.mean(readings, axis=0) - mean
        assert np.all(np.abs(err) < 4 * sd / math.sqrt(len(readings))), (mean, err)


def test_covariance_intersection_with_different_estimates():
    """A != B: the grid's w and tr P against an independent bounded scalar
    minimisation (within the grid's resolution, 0.01 in w); and consistency
    for two estimates whose errors are correlated with a known
    cross-covariance: P - E[e e^T] is positive semidefinite, both exactly
    (e is linear in the two errors) and by Monte Carlo within its error,
    where fusion that assumes independence is not."""
    from scipy.optimize import minimize_scalar

    from camnet.agents.tracking.fusion import covariance_intersection

    A = np.array([[0.5, 0.1], [0.1, 0.3]])
    B = np.array([[0.2, -0.05], [-0.05, 0.6]])
    a, b = np.array([1.0, -2.0]), np.array([1.3, -1.6])
    Ai, Bi = np.linalg.inv(A), np.linalg.inv(B)

    def trace(w):
        return float(np.trace(np.linalg.inv(w * Ai + (1 - w) * Bi)))

    x, P, w = covariance_intersection(a, A, b, B)
    best = minimize_scalar(trace, bounds=(0.0, 1.0), method="bounded", options={"xatol": 1e-10})
    assert 0.05 < best.x < 0.95  # an interior optimum, inside the grid
    assert abs(w - best.x) <= 0.01, (w, best.x)
    assert best.fun - 1e-12 <= np.trace(P) <= trace(best.x + 0.01) + trace(best.x - 0.01) - best.fun
    Pw = np.linalg.inv(best.x * Ai + (1 - best.x) * Bi)
    np.testing.assert_allclose(x, Pw @ (best.x * Ai @ a + (1 - best.x) * Bi @ b), atol=0.01)

    # errors (e_a, e_b) ~ N(0, [[A, C], [C^T, B]]), C = rho A^1/2 B^1/2 (rho < 1 keeps it positive definite)
    def sqrtm(M):
        lam, V = np.linalg.eigh(M)
        return V @ np.diag(np.sqrt(lam)) @ V.T

    C = 0.9 * sqrtm(A) @ sqrtm(B)
    joint = np.block([[A, C], [C.T, B]])
    K = np.hstack([P @ (w * Ai), P @ ((1 - w) * Bi)])  # e = K (e_a, e_b): the fused error
    exact = K @ joint @ K.T
    assert np.linalg.eigvalsh(P - exact).min() >= -1e-12
    rng = np.random.default_rng(3)
    n = 40_000
    errs = rng.multivariate_normal(np.zeros(4), joint, n)
    truth = np.array([0.4, 0.7])
    e = np.array([covariance_intersection(truth + ea, A, truth + eb, B)[0] for ea, eb in
                  zip(errs[:2000, :2], errs[:2000, 2:])]) - truth  # the fusion itself, on a subset
    np.testing.assert_allclose(e, errs[:2000] @ K.T, atol=1e-9)
    e = errs @ K.T
    E = e.T @ e / n
    # the entries' Monte Carlo standard deviation, sqrt((E_ii E_jj + E_ij^2) / n); eigenvalues move by at most
    # the Frobenius norm of the error
    tol = 4.0 * float(np.linalg.norm(np.sqrt((np.outer(np.diag(E), np.diag(E)) + E**2) / n)))
    assert np.linalg.eigvalsh(P - E).min() >= -tol, (np.linalg.eigvalsh(P - E), tol)
    Pn = np.linalg.inv(Ai + Bi)  # independence assumed
    en = errs @ np.hstack([Pn @ Ai, Pn @ Bi]).T
    assert np.linalg.eigvalsh(Pn - en.T @ en / n).min() < -10 * tol


def test_a_runs_loss_step_in_each_sense():
    """visibility-readings' three senses of losing the target, on detections
    written out by hand (k counts from 1, as the paper's k)."""
    from camnet.scenarios.tracking.readings import LOSSES, losses

    first, gap, never = LOSSES
    T, F = True, False
    assert losses([T] * 10) == {first: None, gap: None, never: None}
    assert losses([T, T, F, T, T, T]) == {first: 3, gap: None, never: None}
    assert losses([T, F, T, F, F, F, F, F, T, T]) == {first: 2, gap: 4, never: None}
    assert losses([T, T, T, F, F]) == {first: 4, gap: None, never: 4}
    assert losses([F, F, F, F, F, F]) == {first: 1, gap: 1, never: 1}
    assert losses([T, F, T, F, F, F, F, F]) == {first: 2, gap: 4, never: 4}
