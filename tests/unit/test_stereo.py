"""Freundlich et al.'s stereo next-best-view core against the paper's
equations: finite differences, invariants, and the Kalman filter's own
recursion."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.linalg import expm

from camnet.agents.stereo.flow import Barriers, expm_so3, goal, psi, psi_gradients, realize, skew
from camnet.agents.stereo.kf import H, TargetKF, fused_covariance, motion
from camnet.agents.stereo.nbv import NbvPotential, nbv_step
from camnet.agents.stereo.rig import StereoRig, quantize

RIG = StereoRig.from_fov(1.0, 1024.0, 70.0)  # §V: b = 1, 1024 px, 70 deg
LEARNED_Q = np.array([[0.1297, 0.1267, -0.0882], [0.1267, 0.1355, -0.0819], [-0.0882, -0.0819, 0.6988]])  # §VI-A


def random_rotation(rng) -> np.ndarray:
    return expm(skew(rng.normal(size=3)))


def spd(rng, scale: float = 1.0) -> np.ndarray:
    A = rng.normal(size=(3, 3))
    return scale * (A @ A.T + 0.5 * np.eye(3))


def test_focal_length_projection_and_triangulation():
    assert RIG.f == pytest.approx(731.21, abs=0.01)  # w / (2 tan 35 deg)
    rng = np.random.default_rng(0)
    for _ in range(50):
        p = np.array([rng.uniform(-2, 2), rng.uniform(-2, 2), rng.uniform(3, 60)])
        px = RIG.project(p)
        assert np.allclose(RIG.triangulate(px), p, rtol=1e-12)
        assert px[0] - px[1] == pytest.approx(RIG.f * RIG.b / p[2])  # disparity f b / z
        assert np.allclose(RIG.jacobian_at(p), RIG.jacobian(px), rtol=1e-10, atol=1e-14)


def test_jacobian_11_against_finite_differences_of_triangulation():
    rng = np.random.default_rng(1)
    for _ in range(20):
        px = quantize(RIG.project(np.array([rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(2, 30)])))
        h = 1e-6
        fd = np.column_stack([(RIG.triangulate(px + h * e) - RIG.triangulate(px - h * e)) / (2 * h)
                              for e in np.eye(3)])
        assert np.allclose(RIG.jacobian(px), fd, rtol=1e-6, atol=1e-9)


def test_jacobian_derivatives_against_finite_differences():
    p, h = np.array([0.3, -0.4, 7.0]), 1e-6
    for j, dJ in enumerate(RIG.jacobian_at_derivatives(p)):
        e = np.eye(3)[j] * h
        assert np.allclose(dJ, (RIG.jacobian_at(p + e) - RIG.jacobian_at(p - e)) / (2 * h), atol=1e-10)


@pytest.mark.parametrize("Q", [np.eye(3), LEARNED_Q], ids=["Q=I", "learned Q"])
def test_nbv_gradient_16_to_19_against_finite_differences(Q):
    rng = np.random.default_rng(2)
    for _ in range(10):
        pot = NbvPotential(RIG, random_rotation(rng), Q, spd(rng, rng.uniform(0.01, 5.0)))
        p = np.array([rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(3, 40)])
        h = 1e-5 * p[2]
        fd = np.array([(pot.h(p + h * e) - pot.h(p - h * e)) / (2 * h) for e in np.eye(3)])
        assert np.allclose(pot.gradient(p), fd, rtol=1e-5, atol=1e-12 * np.abs(fd).max())


def test_nbv_step_moves_the_bounded_distance_and_lowers_the_potential():
    rng = np.random.default_rng(3)
    pot = NbvPotential(RIG, np.eye(3), np.eye(3), spd(rng, 2.0))
    p0 = np.array([0.2, 0.1, 20.0])
    p1 = nbv_step(pot, p0, np.diag([1.0, 1.0, 7.0]), 0.1)
    assert np.linalg.norm(p1 - p0) <= 0.1 + 1e-12 and np.linalg.norm(p1 - p0) > 0.09
    assert pot.h(p1) < pot.h(p0)
    assert p1[2] < p0[2]  # closer: the range term dominates at 20 baselines


def test_goal_21_with_the_sign_corrected():
    """Moving the camera to r* at fixed R changes the target's relative
    position by exactly dp (the printed + sign gives -dp)."""
    rng = np.random.default_rng(4)
    R, r, x = random_rotation(rng), rng.normal(size=3), rng.normal(size=3) * 5
    p_prev = R.T @ (x - r)
    dp = np.array([0.03, -0.02, -0.1])
    r_star, z_hat = goal(r, R, dp, x)
    assert np.allclose(R.T @ (x - r_star) - p_prev, dp, atol=1e-12)
    assert np.linalg.norm(z_hat) == pytest.approx(1.0)


def _skew_fd(fun, R, Om, h=1e-6):
    return (fun(R @ expm(h * Om)) - fun(R @ expm(-h * Om))) / (2 * h)


def test_so3_gradients_25_and_34_along_skew_directions():
    rng = np.random.default_rng(5)
    for _ in range(10):
        R, r = random_rotation(rng), rng.normal(size=3)
        r_star, z_hat = goal(r, R, rng.normal(size=3) * 0.1, rng.normal(size=3) * 4 + 6)
        g_r, g_R = psi_gradients(r, R, r_star, z_hat)
        assert np.allclose(g_R, -g_R.T)
        Om = skew(rng.normal(size=3))
        def psi_of(Q, r=r, r_star=r_star, z_hat=z_hat):
            return psi(r, Q, r_star, z_hat)

        assert _skew_fd(psi_of, R, Om) == pytest.approx(np.trace(g_R.T @ Om), rel=1e-6)
        fd_r = np.array([(psi(r + 1e-6 * e, R, r_star, z_hat) - psi(r - 1e-6 * e, R, r_star, z_hat)) / 2e-6
                         for e in np.eye(3)])
        assert np.allclose(g_r, fd_r, atol=1e-6)


@pytest.mark.parametrize("units", ["b2", "px2", "range"])
def test_barrier_gradients_32_to_35_against_finite_differences(units):
    """(32)-(35) with phi as printed and in the other units the docs weigh
    (flow.phi_scale), against central differences of the penalty (31)."""
    rng = np.random.default_rng(6)
    bar = Barriers(RIG, rho=100.0, units=units)
    R = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])  # camera z along world +x
    r = np.array([-20.0, 0.0, 0.0])
    xs = rng.uniform(-0.5, 0.5, size=(4, 3))
    assert bar.feasible(r, R, xs)
    g_r, g_R = bar.gradients(r, R, xs)
    assert np.allclose(g_R, -g_R.T)
    for _ in range(5):
        Om = skew(rng.normal(size=3))
        assert _skew_fd(lambda Q: bar.value(r, Q, xs), R, Om) == pytest.approx(np.trace(g_R.T @ Om), rel=1e-5)
    fd_r = np.array([(bar.value(r + 1e-5 * e, R, xs) - bar.value(r - 1e-5 * e, R, xs)) / 2e-5 for e in np.eye(3)])
    assert np.allclose(g_r, fd_r, rtol=1e-5, atol=1e-9)


def test_rotation_stays_a_rotation_over_long_flows():
    rng = np.random.default_rng(7)
    R = random_rotation(rng)
    for _ in range(100_000):
        R = R @ expm_so3(skew(rng.normal(size=3) * 0.05))
    assert np.linalg.norm(R.T @ R - np.eye(3)) < 1e-12 and abs(np.linalg.det(R) - 1.0) < 1e-12


def test_flow_24_lowers_psi_reaches_the_goal_and_keeps_targets_in_view():
    """Theorem IV.4: psi does not increase along the flow; with a small
    barrier weight the camera reaches r* looking at the target, and every
    target stays in S (D of (28)) on the way."""
    R = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    r = np.array([-20.0, 0.0, 0.0])
    xs = np.array([[0.2, 0.1, -0.1], [-0.3, 0.2, 0.3], [0.1, -0.4, 0.0]])
    r_star, z_hat = goal(r, R, np.array([0.5, -0.3, -1.0]), xs.mean(axis=0))
    bar = Barriers(RIG, rho=1e-6)
    values, pos, rot = [], r, R
    for _ in range(60):
        pos, rot = realize(pos, rot, r_star, z_hat, bar, xs, max_travel=10.0, dt=0.02, max_steps=20)
        values.append(psi(pos, rot, r_star, z_hat))
        assert bar.feasible(pos, rot, xs)
    assert all(b <= a + 1e-12 for a, b in zip(values, values[1:]))
    assert values[-1] < 1e-6


def test_fused_covariance_8_equals_the_kalman_update():
    rng = np.random.default_rng(8)
    for model in ("static", "accel"):
        kf = TargetKF.start(rng.normal(size=3), spd(rng, 0.5), model, 0.1)
        for _ in range(3):
            kf.predict()
            prior = kf.position_cov.copy()
            Sigma = spd(rng, 0.2)
            kf.update(rng.normal(size=3), Sigma)
            assert np.allclose(kf.position_cov, fused_covariance(prior, Sigma), rtol=1e-9, atol=1e-12)


def test_kf_converges_with_noise_free_pixels_from_many_views():
    """A static target seen from 30 poses around it, pixels not quantized:
    the estimate reaches the truth and the trace shrinks toward 0."""
    rng = np.random.default_rng(9)
    x_true = np.array([0.3, -0.2, 0.1])
    kf = None
    for k in range(30):
        a = 2 * np.pi * k / 30
        r = x_true + 10.0 * np.array([np.cos(a), np.sin(a), 0.2])
        zc = (x_true - r) / np.linalg.norm(x_true - r)
        xc = np.cross([0.0, 0.0, 1.0], zc)
        xc /= np.linalg.norm(xc)
        R = np.column_stack([xc, np.cross(zc, xc), zc])
        p = R.T @ (x_true - r)
        px = RIG.project(p)
        x_meas = R @ RIG.triangulate(px) + r
        Sigma = RIG.covariance(R, RIG.jacobian(px), np.eye(3))
        if kf is None:
            kf = TargetKF.start(x_meas + rng.normal(size=3) * 0.3, Sigma * 100, "static", 0.1)
            first = np.trace(kf.position_cov)
            continue
        kf.predict()
        kf.update(x_meas, Sigma)
    assert np.linalg.norm(H @ kf.z - x_true) < 1e-3
    assert np.trace(kf.position_cov) < 0.1 * first


def test_a_camera_that_stays_put_trusts_the_same_quantized_view():
    """The mechanism of straight's divergence (§V-C): the same pose, the
    same rounded pixels every image; the trace falls toward 0 but the error
    (the rounding's bias) stays, so the filter becomes inconsistent."""
    R = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    r, x_true = np.array([-20.0, 0.0, 0.0]), np.array([0.13, 0.27, -0.31])
    px = quantize(RIG.project(R.T @ (x_true - r)))
    x_meas = R @ RIG.triangulate(px) + r
    Sigma = RIG.covariance(R, RIG.jacobian(px), np.eye(3))
    kf = TargetKF.start(x_meas, Sigma, "static", 0.1)
    e0 = np.linalg.norm(x_meas - x_true)
    nees = []
    for _ in range(100):
        kf.predict()
        kf.update(x_meas, Sigma)
        e = H @ kf.z - x_true
        nees.append(e @ np.linalg.solve(kf.position_cov, e))
    assert np.trace(kf.position_cov) < 0.02 * np.trace(Sigma)
    assert np.linalg.norm(H @ kf.z - x_true) > 0.9 * e0 > 0
    assert nees[-1] > 50 * max(nees[0], 1e-3) and nees[-1] > 7.815


def test_motion_models_5_and_7():
    Phi, W = motion("accel", 0.1)
    z = np.concatenate([[1.0, 2.0, 3.0], [0.5, 0.0, -1.0], [0.2, 0.0, 0.0]])
    nxt = Phi @ z
    assert np.allclose(nxt[:3], z[:3] + 0.1 * z[3:6] + 0.005 * z[6:])
    np.linalg.cholesky(W + 1e-18 * np.eye(9))  # positive semidefinite
    Phi, W = motion("static", 0.1)
    assert np.allclose(Phi @ z, np.concatenate([z[:3], np.zeros(6)])) and not W.any()
    with pytest.raises(ValueError):
        motion("jerk", 0.1)


def test_process_noise_7_is_the_white_jerk_integral():
    """(7) is [34]'s closed form of the discrete process noise of a
    constant-acceleration model driven by white jerk of unit intensity:
    W = int_0^dt e^{F s} G G^T e^{F^T s} ds with F the chain position <-
    velocity <- acceleration and G the jerk input. Computed here by
    quadrature of that integral (scipy), not from the printed entries."""
    from scipy.integrate import quad_vec

    F = np.kron(np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 0.0]]), np.eye(3))
    G = np.kron(np.array([[0.0], [0.0], [1.0]]), np.eye(3))
    for dt in (0.1, 0.5, 2.0):
        Phi, W = motion("accel", dt)
        np.testing.assert_allclose(Phi, expm(F * dt), rtol=1e-12, atol=1e-14)  # (5) is e^{F dt}
        integral, _ = quad_vec(lambda s: expm(F * s) @ G @ G.T @ expm(F * s).T, 0.0, dt, epsabs=1e-14)
        np.testing.assert_allclose(W, integral, rtol=1e-9, atol=1e-14)


def test_supremum_9_aims_at_the_target_least_known():
    """(9): of the predicted position covariances, the one of largest trace
    (the worst-localized target); the centroid (10) is the mean position
    with the mean covariance. Traces drawn so that the order is known."""
    from camnet.agents.stereo.nbv import centroid, supremum_target

    rng = np.random.default_rng(3)
    for _ in range(50):
        k = int(rng.integers(2, 7))
        scales = rng.permutation(np.arange(1, k + 1)) * 10.0 ** rng.uniform(-3, 1)
        covs = [np.diag(rng.dirichlet(np.ones(3)) * s) for s in scales]  # trace = scale exactly
        assert supremum_target(covs) == int(np.argmax(scales))
        means = [rng.normal(size=3) for _ in range(k)]
        c, C = centroid(means, covs)
        np.testing.assert_allclose(c, sum(means) / k)
        np.testing.assert_allclose(np.trace(C), scales.mean())


def test_quantized_pixels_are_the_nearest_centres_with_the_uniform_error_of_36():
    """§V rounds pixels to integers: each within half a pixel of the true
    value, and over many the error is uniform on [-1/2, 1/2] (mean 0,
    variance 1/12), which is the quantization noise (36) models; a floor
    (or any biased rounding) shifts the mean by about a half pixel."""
    rng = np.random.default_rng(11)
    px = rng.uniform(-500.0, 500.0, size=(200_000, 3))
    err = quantize(px) - px
    assert np.all(np.abs(err) <= 0.5 + 1e-12)
    n = err.size
    assert abs(err.mean()) < 5 * math.sqrt(1 / 12 / n)  # five standard errors of the mean
    assert err.var() == pytest.approx(1 / 12, rel=0.01)  # the variance's own relative std is about 0.2 % here
    assert np.all(quantize(np.array([0.49, 0.51, -0.51])) == np.array([0.0, 1.0, -1.0]))


def test_noise_model_36_recovers_a_linear_correction_and_the_residual_covariance():
    from camnet.agents.stereo.noise import NoiseModel, features

    rng = np.random.default_rng(10)
    raw = np.column_stack([rng.uniform(50, 400, 20000), rng.uniform(-400, 40, 20000), rng.uniform(-300, 300, 20000)])
    raw[:, 1] = np.minimum(raw[:, 1], raw[:, 0] - 5.0)  # positive disparity
    beta = rng.normal(size=(6, 3)) * np.array([[1.0], [0.01], [0.01], [0.01], [1e-4], [0.1]])
    exact = NoiseModel.fit(raw, features(raw) @ beta)  # noise-free: beta exactly
    assert np.allclose(exact.beta, beta, rtol=1e-8, atol=1e-10)
    Q_true = np.array([[0.13, 0.12, -0.09], [0.12, 0.14, -0.08], [-0.09, -0.08, 0.7]])  # §VI-A's, rounded
    noisy = NoiseModel.fit(raw, features(raw) @ beta + rng.multivariate_normal(np.zeros(3), Q_true, 20000))
    assert np.allclose(noisy.Q, Q_true, atol=0.02)
    with pytest.raises(ValueError):
        NoiseModel.fit(raw[:6], raw[:6])


def test_world_targets_and_sensing():
    """Rings: five targets on circles of the ring radius about their
    centres, each seed its own phase; sensing returns rounded pixels of
    exactly the targets in S."""
    from camnet.world_sim.stereo import StereoWorld

    w = StereoWorld.rings(RIG, seed=1, radius=1.0, period=40.0, dt=0.1)
    w2 = StereoWorld.rings(RIG, seed=2, radius=1.0, period=40.0, dt=0.1)
    assert not np.allclose(w.targets, w2.targets)
    for _ in range(50):
        w.step()
        assert np.allclose(np.linalg.norm(w.targets - w.ring_centres(), axis=1), 1.0)
    R = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])  # looking along +x
    seen = w.sense(np.array([-20.0, 0.0, 0.0]), R)
    assert set(seen) == set(range(5)) and all(np.array_equal(px, np.round(px)) for px in seen.values())
    assert w.sense(np.array([20.0, 0.0, 0.0]), R) == {}  # all behind the camera


def test_on_the_ground_the_flow_keeps_height_and_turns_about_the_vertical():
    """§VI's ground robot: with targets 1 b above the camera the free flow
    climbs and tilts toward them; the restricted one (the r-gradient's
    vertical part dropped, the SO(3) gradient projected onto rotations
    about world z) keeps the camera's height and tilt and still lowers psi."""
    from camnet.agents.stereo.agent import look_at

    r = np.array([-3.0, 0.5, 0.0])
    xs = np.array([[0.2, 0.1, 1.0], [-0.2, -0.3, 1.0], [0.1, 0.3, 1.0]])
    R = look_at(r, np.array([0.0, 0.0, 0.0]))  # level
    up = R.T @ np.array([0.0, 0.0, 1.0])
    r_star, z_hat = goal(r, R, np.array([0.3, 0.5, -0.2]), xs.mean(axis=0))  # asks to climb 0.5 b
    bar = Barriers(RIG, 1e-6)
    free = realize(r, R, r_star, z_hat, bar, xs, 1.0, dt=0.05, max_steps=200)
    ground = realize(r, R, r_star, z_hat, bar, xs, 1.0, dt=0.05, max_steps=200, on_ground=True)
    assert abs(free[0][2]) > 0.05 and not np.allclose(free[1].T @ np.array([0.0, 0.0, 1.0]), up, atol=1e-3)
    assert ground[0][2] == pytest.approx(0.0, abs=1e-12)
    assert np.allclose(ground[1].T @ np.array([0.0, 0.0, 1.0]), up, atol=1e-9)
    assert psi(*ground, r_star, z_hat) < psi(r, R, r_star, z_hat)
