"""Wei et al.: P_d and its gradient against Monte Carlo and finite
differences, the range-bearing Jacobian against finite differences, EKF
consistency (NEES), and the controllers' one-run behaviour."""

import math
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from agents.tracking.ekf import JointEKF
from agents.tracking.models import Phi_t, Q_t, in_sector, propagate_robot, range_bearing, range_bearing_jacobians
from agents.tracking.visibility import Fov, p_detect, p_detect_gradient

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
    edge BC sweeps area."""
    mu, Sigma = straddling("far")
    mu = POSE[:2] + 2.5 * np.array([math.cos(POSE[2]), math.sin(POSE[2])])  # centred on the arc, on the axis
    Sigma = np.diag([0.01, 0.01])
    assert abs(p_detect_gradient(POSE, mu, Sigma, SECTOR)[2]) < 1e-6  # symmetric: turning either way loses as much
    far = 2.5 * math.cos(math.pi / 6)  # the far edge BC, on a ray 0.3 rad off the axis
    mu_t = POSE[:2] + far * np.array([math.cos(POSE[2] + 0.3), math.sin(POSE[2] + 0.3)])
    g_tri = p_detect_gradient(POSE, mu_t, Sigma, TRIANGLE)[2]
    h = 1e-5
    turn = np.array([0.0, 0.0, h])
    fd = (p_detect(POSE + turn, mu_t, Sigma, TRIANGLE) - p_detect(POSE - turn, mu_t, Sigma, TRIANGLE)) / (2 * h)
    assert g_tri == pytest.approx(fd, rel=1e-5) and abs(g_tri) > 0.01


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


@pytest.mark.parametrize("name", ["visibility-single", "visibility-aperture", "visibility-radius"])
def test_tracking_experiments_quick(tmp_path, name):
    """The quick forms of Figs. 3-6 (the same target paths for both methods):
    optimized visibility detects the target in more of the steps than the
    potential method at every setting (the paper's claim), by 5 percentage
    points or more on average over a sweep's settings; each writes its
    summary, table and plot."""
    import json

    from camnet.experiments import run_experiment

    s = run_experiment(name, quick=True, runs_root=tmp_path, say=lambda _: None)
    out = Path(s["experiment_dir"])
    assert {"summary.json", "metrics.csv", f"{name}.png"} <= {p.name for p in out.iterdir()}
    saved = json.loads((out / "summary.json").read_text())
    gains = [row["visibility"]["beta_pct"]["mean"] - row["potential"]["beta_pct"]["mean"] for row in saved["settings"]]
    assert min(gains) > 0.0, gains
    if saved["swept"]:
        assert np.mean(gains) >= 5.0, gains
    assert saved["visibility_beats_potential_everywhere"]
    if not saved["swept"]:  # the single run is also a recording `camnet view` opens
        from helpers import recorded_entities

        assert (out / "run.json").exists()
        assert {"/world/targets/t1", "/world/robots/visibility/fov", "/world/estimates/potential/t1",
                "/metrics/tracking/detected/visibility"} <= recorded_entities(out / "recording.rrd")
    with pytest.raises(ValueError, match="sim only"):
        run_experiment(name, mode="up", quick=True, runs_root=tmp_path)


def test_covariance_intersection_counts_the_same_information_once_and_stays_consistent():
    """Fusing an estimate with itself changes nothing (a relayed or echoed
    estimate is not counted twice). With two estimates whose errors are
    correlated (they share half their error), naive fusion that assumes
    independence is overconfident (mean NEES well above the dimension)
    while CI is not (Monte Carlo, 4,000 draws)."""
    from agents.tracking.fusion import covariance_intersection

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


def test_tracking_experiment_parameters_are_checked(tmp_path):
    from camnet.experiments import run_experiment

    with pytest.raises(ValueError, match="not a tracking parameter"):
        run_experiment("visibility-single", quick=True, runs_root=tmp_path, params={"sigma": 0.2})
    with pytest.raises(ValueError, match="expected a float"):
        run_experiment("visibility-single", quick=True, runs_root=tmp_path, params={"target_sigma": "fast"})
    with pytest.raises(ValueError, match="for the visibility"):
        run_experiment("coverage-corner-cameras", quick=True, runs_root=tmp_path, params={"gain": 1.0})


def test_world_target_path_depends_only_on_the_seed_and_sensing_follows_the_fov():
    """Both methods face the same target: its path does not depend on what
    the robots do; a robot senses the target only when it is in its true
    sector, and the odometry reads the control plus noise of the stated size."""
    from agents.tracking.params import TrackingParams
    from world_sim.tracking import TrackingWorld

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
