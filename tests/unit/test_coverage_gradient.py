"""Theorem 1, (8)-(9), against central finite differences of H, where H is an
independent fine-grid quadrature of (6) (its own point-in-polygon test via
matplotlib's Path, its own h), at random configurations including overlapping
FoVs and FoVs crossing the boundary of a nonconvex Q."""

import math

import numpy as np
import pytest
from helpers import central_differences
from matplotlib.path import Path as MplPath

from camnet.agents.coverage.circular import CircularCamera, control_step, coverage_gradient
from camnet.agents.coverage.environment import Environment, sample_grid

# An L-shaped (nonconvex) Q [m].
L_SHAPE = np.array([[0, 0], [3, 0], [3, 1.2], [1.4, 1.2], [1.4, 2.4], [0, 2.4]], float)
CAM = CircularCamera(a=1e-5, b_m=0.1, half_angle_rad=math.radians(35), w_m2=1e-5)
FINE_M = 0.0025


class ReferenceH:
    """H of (6) by midpoint quadrature, written from the equations alone."""

    def __init__(self, polygon: np.ndarray, spacing: float) -> None:
        xs = np.arange(polygon[:, 0].min() + spacing / 2, polygon[:, 0].max(), spacing)
        ys = np.arange(polygon[:, 1].min() + spacing / 2, polygon[:, 1].max(), spacing)
        gx, gy = np.meshgrid(xs, ys)
        pts = np.column_stack([gx.ravel(), gy.ravel()])
        self.q = pts[MplPath(polygon).contains_points(pts)]
        self.dA = spacing**2

    def __call__(self, states: np.ndarray) -> float:
        pixels_per_area = np.full(len(self.q), 1.0 / CAM.w_m2)  # the prior w, as a camera
        for c_x, c_y, z in states:
            in_B = np.hypot(self.q[:, 0] - c_x, self.q[:, 1] - c_y) <= z * math.tan(CAM.half_angle_rad)
            pixels_per_area[in_B] += 1.0 / (CAM.a * (CAM.b_m - z) ** 2)
        return float(np.sum(1.0 / pixels_per_area) * self.dA)  # phi = 1


@pytest.fixture(scope="module")
def setup():
    env = Environment(polygons=(L_SHAPE,), phi=(1.0,))
    return env, sample_grid(env, 0.005), ReferenceH(L_SHAPE, FINE_M)


STEP_M = 0.02
CLEARANCE_M = 4 * STEP_M


def _segment_distance(p, a, b):
    t = np.clip(np.dot(p - a, b - a) / np.dot(b - a, b - a), 0.0, 1.0)
    return float(np.linalg.norm(p - (a + t * (b - a))))


def well_posed(states):
    """Keep every FoV circle clear of tangency with another circle, an edge or
    a vertex of Q by more than the finite-difference stencil: at a tangency H
    is C1 but its curvature is unbounded, and a central difference straddling
    it measures the stencil, not the derivative."""
    r = states[:, 2] * math.tan(CAM.half_angle_rad)
    c = states[:, :2]
    for i in range(len(states)):
        for j in range(i + 1, len(states)):
            d = np.linalg.norm(c[i] - c[j])
            if min(abs(d - (r[i] + r[j])), abs(d - abs(r[i] - r[j]))) < CLEARANCE_M:
                return False
        for k in range(len(L_SHAPE)):
            a, b = L_SHAPE[k], L_SHAPE[(k + 1) % len(L_SHAPE)]
            if abs(np.linalg.norm(c[i] - a) - r[i]) < CLEARANCE_M:
                return False
            if abs(_segment_distance(c[i], a, b) - r[i]) < CLEARANCE_M:
                return False
    return True


def overlapping(states):
    r = states[:, 2] * math.tan(CAM.half_angle_rad)
    d = np.linalg.norm(states[:, None, :2] - states[None, :, :2], axis=2)
    return bool(np.any((d < r[:, None] + r[None, :]) & ~np.eye(len(states), dtype=bool)))


def holds_reflex_corner(states):
    r = states[:, 2] * math.tan(CAM.half_angle_rad)
    return bool(np.any(np.linalg.norm(states[:, :2] - L_SHAPE[3], axis=1) < r))


def configurations():
    """Random, well-posed; every one has overlapping FoVs, and the first
    holds the reflex corner of the L (so its FoV crosses ∂Q on two edges)."""
    rng = np.random.default_rng(20140601)
    found = []
    while len(found) < 4:
        n = rng.integers(2, 4)
        c = rng.uniform([0.2, 0.2], [2.8, 2.2], size=(n, 2))
        z = rng.uniform(0.5, 1.4, size=(n, 1))
        states = np.hstack([c, z])
        if well_posed(states) and overlapping(states) and (found or holds_reflex_corner(states)):
            found.append(states)
    return found


@pytest.mark.parametrize("states", configurations(), ids=lambda s: f"n{len(s)}")
def test_gradient_matches_finite_differences(setup, states):
    env, grid, H = setup
    assert well_posed(states)
    step = STEP_M
    for i in range(len(states)):
        g = coverage_gradient(
            states[i], np.delete(states, i, axis=0), env=env, grid=grid, cam=CAM, arc_spacing_m=0.002
        ).dH_dp
        fd = central_differences(H, states, i, [step] * 3)
        scale = np.linalg.norm(fd)
        assert scale > 0
        np.testing.assert_allclose(g, fd, atol=0.03 * scale, err_msg=f"robot {i} of\n{states}")


@pytest.mark.parametrize("states", configurations()[:2], ids=lambda s: f"n{len(s)}")
def test_gradient_step_lowers_cost(setup, states):
    """(12): a step along -dH/dp_i lowers the reference H, by what the
    gradient predicts. Along the line p(t) = p_i - t g, H(p(k)) - H(p_i) =
    -k dH/dp_i . g + S + O(k^3), S the second-order term, measured as
    (H(p(k)) + H(p(-k)) - 2 H(p_i)) / 2; so with g the true gradient the
    decrease is k |g|^2 + S up to the third-order remainder and the
    reference's quadrature error: 2 % of k |g|^2 (it is within 0.5 % on
    these configurations with 5 cm steps). A gradient with one component
    wrong (scaled, or of the wrong sign) predicts a decrease that H does not
    make; it also points away from the central differences of H, which the
    step's direction must follow to 2 degrees (the 3 % of
    test_gradient_matches_finite_differences; it is within 0.2 degrees)."""
    env, grid, H = setup
    H0 = H(states)
    for i in range(len(states)):
        g = coverage_gradient(states[i], np.delete(states, i, 0), env=env, grid=grid, cam=CAM,
                              arc_spacing_m=0.002).dH_dp
        k = 0.05 / np.linalg.norm(g)  # a 5 cm step
        moved, back = states.copy(), states.copy()
        moved[i] = control_step(states[i], g, gain=k, max_step_m=1.0, z_limits_m=(0.2, 5.0))
        step = moved[i] - states[i]
        np.testing.assert_allclose(step, -k * g, rtol=1e-12)  # neither clipped nor held in z
        back[i] = states[i] - step
        drop, rise = H(moved) - H0, H(back) - H0
        assert drop < 0, f"robot {i}: the step raised H by {drop:.3e}"
        second = (drop + rise) / 2
        predicted = -k * (g @ g)
        assert abs(drop - predicted - second) <= 0.02 * abs(predicted), (
            f"robot {i}: H changed by {drop:.4e}, the gradient predicts {predicted:.4e} + {second:.2e} (2nd order)")
        fd = central_differences(H, states, i, [STEP_M] * 3)
        angle = np.degrees(np.arccos(np.clip(-step @ fd / (np.linalg.norm(step) * np.linalg.norm(fd)), -1, 1)))
        assert angle <= 2.0, f"robot {i}: the step is {angle:.2f} deg off -dH/dp by central differences ({fd})"


def test_robot_whose_fov_misses_Q_gets_zero_gradient(setup):
    env, grid, _ = setup
    g = coverage_gradient(np.array([2.6, 2.0, 0.4]), np.zeros((0, 3)), env=env, grid=grid, cam=CAM,
                          arc_spacing_m=0.01)
    assert g.n_interior == 0 and g.n_boundary == 0
    np.testing.assert_array_equal(g.dH_dp, 0.0)


def test_local_cost_is_H_over_the_own_fov(setup):
    """For one robot, H = (its local cost over Q ∩ B_i) + w |Q \\ B_i|."""
    env, grid, H = setup
    own = np.array([1.0, 1.0, 1.0])
    g = coverage_gradient(own, np.zeros((0, 3)), env=env, grid=grid, cam=CAM, arc_spacing_m=0.01)
    area_in_fov = g.n_interior * grid.cell_area_m2
    outside = CAM.w_m2 * (env.area_m2 - area_in_fov)
    assert g.local_cost + outside == pytest.approx(H(own[None, :]), rel=2e-3)


BUMP = dict(center=(1.0, 0.8), sigma=0.4, peak=3.0)


def test_gradient_with_a_gaussian_importance_bump():
    """Theorem 1 holds for any phi(q): with a Gaussian bump (and phi = 1
    under it), against finite differences of the reference H weighted by its
    own phi."""
    from camnet.agents.coverage.environment import Bump

    env = Environment(polygons=(L_SHAPE,), phi=(1.0,),
                      bumps=(Bump(center_m=BUMP["center"], sigma_m=BUMP["sigma"], peak=BUMP["peak"]),))
    grid = sample_grid(env, 0.005)
    ref = ReferenceH(L_SHAPE, FINE_M)
    d2 = np.sum((ref.q - np.array(BUMP["center"])) ** 2, axis=1)
    phi = 1.0 + BUMP["peak"] * np.exp(-d2 / (2 * BUMP["sigma"] ** 2))

    def H(states):
        pixels_per_area = np.full(len(ref.q), 1.0 / CAM.w_m2)
        for c_x, c_y, z in states:
            in_B = np.hypot(ref.q[:, 0] - c_x, ref.q[:, 1] - c_y) <= z * math.tan(CAM.half_angle_rad)
            pixels_per_area[in_B] += 1.0 / (CAM.a * (CAM.b_m - z) ** 2)
        return float(np.sum(phi / pixels_per_area) * ref.dA)

    states = configurations()[0]
    for i in range(len(states)):
        g = coverage_gradient(states[i], np.delete(states, i, axis=0), env=env, grid=grid, cam=CAM,
                              arc_spacing_m=0.002).dH_dp
        fd = central_differences(H, states, i, [STEP_M] * 3)
        np.testing.assert_allclose(g, fd, atol=0.03 * np.linalg.norm(fd))
