"""The controller's sums by rows and by intervals (footprints.run_sum and
interval_sum, the circular and rectangular gradients' fast path; the pan/tilt
gradient's rows and legs cut by each trapezoid) against brute force: the dense
(points x cameras) matrices over every grid point and every boundary sample,
the gradient of Theorems 1, 3 and 4 written out here with them. Teams are
drawn so that other cameras miss B_i, cut it, hold it whole, or share its
centre."""

import math

import numpy as np
import pytest

from camnet.agents.coverage import circular, rectangular, sixdof
from camnet.agents.coverage.circular import CircularCamera
from camnet.agents.coverage.environment import Environment, sample_grid
from camnet.agents.coverage.footprints import interval_sum, run_sum
from camnet.agents.coverage.rectangular import EDGE_NORMALS, RectCamera
from camnet.agents.coverage.sixdof import PanTiltCamera

OPTICS = dict(a=1e-5, b_m=0.1, w_m2=1e-5)
CIRC = CircularCamera(half_angle_rad=math.radians(35), **OPTICS)
RECT = RectCamera(half_angles_rad=(math.radians(35), math.radians(20)), **OPTICS)
PANTILT = PanTiltCamera(half_angles_rad=(math.radians(35), math.radians(20)), **OPTICS)
ENV = Environment(polygons=(np.array([[0, 0], [3, 0], [3, 1.2], [1.4, 1.2], [1.4, 2.4], [0, 2.4]], float),),
                  phi=(1.0,))
GRID = sample_grid(ENV, 0.01)


def test_run_sum_is_the_brute_force_sum():
    rng = np.random.default_rng(3)
    xs = 0.05 + 0.1 * np.arange(40)
    lo = rng.uniform(-1.0, 4.0, (7, 12))
    hi = lo + rng.uniform(-0.5, 2.0, (7, 12))  # some empty
    hi[0, :3] = np.nan
    lo[1, 3:5], hi[1, 3:5] = -np.inf, np.inf
    lo[2, 5] = hi[2, 5] = xs[7]  # a cell's centre exactly at both ends
    values = rng.uniform(1.0, 1e6, 7)
    with np.errstate(invalid="ignore"):
        inside = (xs[None, None, :] >= lo[:, :, None]) & (xs[None, None, :] <= hi[:, :, None])
    want = np.einsum("krc,k->rc", inside, values)
    np.testing.assert_allclose(run_sum(lo, hi, values, xs), want, rtol=1e-12, atol=1e-9)
    assert run_sum(lo, hi, values, xs)[5, 7] == pytest.approx(want[5, 7])


def test_interval_sum_is_the_brute_force_sum():
    rng = np.random.default_rng(4)
    t = np.sort(rng.uniform(0.0, 10.0, 500))
    lo = rng.uniform(-2.0, 11.0, 30)
    hi = lo + rng.uniform(-1.0, 4.0, 30)
    lo[0], hi[0] = t[10], t[20]  # ends on samples: both held
    hi[1], lo[2] = np.nan, np.nan  # a NaN end is no interval (searchsorted puts NaN past the end)
    values = rng.uniform(1.0, 1e6, 30)
    with np.errstate(invalid="ignore"):
        want = (((t[:, None] >= lo) & (t[:, None] <= hi)) * values).sum(axis=1)
    np.testing.assert_allclose(interval_sum(t, lo, hi, values), want, rtol=1e-12, atol=1e-9)


def _team(kind: str, rng: np.random.Generator, own: np.ndarray, n: int) -> np.ndarray:
    xy = own[:2] + rng.uniform(-1.2, 1.2, (n, 2))
    z = rng.uniform(0.2, 2.0, (n, 1))
    xy[0] = own[:2]  # one camera above the same point
    z[1] = 3.0  # one holding B_i whole
    xy[2] += 20.0  # one far off
    z[3] = -0.1  # one below the ground (a vehicle's pose before it takes off): no FoV, as the dense test says
    if kind == "circular":
        return np.hstack([xy, z])
    if kind == "rectangular":
        return np.hstack([xy, z, rng.uniform(-math.pi, math.pi, (n, 1))])
    return np.hstack([xy, z, rng.uniform(-math.pi, math.pi, (n, 1)), rng.uniform(-0.5, 0.5, (n, 2))])


def _dense_circular(own, others, spacing):
    """Theorem 1, (8)-(9), with every grid point and the dense matrix."""
    cam = CIRC
    c, z = own[:2], own[2]
    radius, f_i = z * cam.tan_theta, cam.a * (cam.b_m - z) ** 2
    arc = ENV.arc_samples(c, radius, spacing)
    h_wo = 1.0 / (circular._inverse_f(arc.points, others, cam).sum(axis=1) + 1.0 / cam.w_m2)
    weight = (1.0 / (1.0 / h_wo + 1.0 / f_i) - h_wo) * arc.phi * arc.ds
    radial = (arc.points - c) / np.linalg.norm(arc.points - c, axis=1, keepdims=True)
    inside = np.linalg.norm(GRID.points - c, axis=1) <= radius
    h_n = 1.0 / (circular._inverse_f(GRID.points[inside], others, cam).sum(axis=1) + 1.0 / f_i + 1.0 / cam.w_m2)
    dz = weight.sum() * cam.tan_theta - np.sum(2.0 * h_n**2 / (cam.a * (cam.b_m - z) ** 3) * GRID.phi[inside]) \
        * GRID.cell_area_m2
    return np.array([*(weight @ radial), dz]), int(inside.sum())


def _dense_rectangular(own, others, spacing):
    """Theorem 3, (15)-(17) with the errata, with every grid point and the dense matrix."""
    cam = RECT
    c, z, psi = own[:2], own[2], own[3]
    f_i = cam.a * (cam.b_m - z) ** 2
    out = np.zeros(4)
    for n_k, (edge, _, _) in zip(EDGE_NORMALS, rectangular.edge_samples(own, cam, ENV, spacing)):
        if not len(edge):
            continue
        h_wo = 1.0 / (rectangular._inverse_f(edge.points, others, cam).sum(axis=1) + 1.0 / cam.w_m2)
        weight = (1.0 / (1.0 / h_wo + 1.0 / f_i) - h_wo) * edge.phi * edge.ds
        out[:2] += weight.sum() * (rectangular.rotation(psi).T @ n_k)
        out[2] += weight.sum() * float(cam.tan_theta @ np.abs(n_k))
        out[3] -= float(weight @ ((edge.points - c) @ (rectangular.rotation(psi + math.pi / 2).T @ n_k)))
    inside = rectangular.in_fov(GRID.points, own[None, :], cam)[:, 0]
    h_n = 1.0 / (rectangular._inverse_f(GRID.points[inside], others, cam).sum(axis=1) + 1.0 / f_i + 1.0 / cam.w_m2)
    out[2] -= np.sum(2.0 * h_n**2 / (cam.a * (cam.b_m - z) ** 3) * GRID.phi[inside]) * GRID.cell_area_m2
    return out, int(inside.sum())


def _dense_sixdof(own, others, spacing):
    """Theorem 4, (28)-(29), with every grid point, the dense matrix, and the vertices (26) by solving each
    2 x 2 system."""
    cam = PANTILT
    rho, R, M = own[:3], sixdof.rotation(*own[3:6]), cam.face_normals
    dR = sixdof.rotation_derivatives(*own[3:6])
    verts = np.array([np.linalg.solve((np.vstack([M[k - 1], M[k]]) @ R)[:, :2], np.vstack([M[k - 1], M[k]]) @ R @ rho)
                      for k in range(4)])
    out = np.zeros(6)
    for k, edge in enumerate(ENV.segments_samples(verts, np.roll(verts, -1, axis=0), spacing)):
        if not len(edge):
            continue
        q3 = np.column_stack([edge.points, np.zeros(len(edge))])
        f_i = cam.a * (cam.b_m - np.linalg.norm(q3 - rho, axis=1)) ** 2
        h_wo = 1.0 / (sixdof._inverse_f(edge.points, others, cam).sum(axis=1) + 1.0 / cam.w_m2)
        weight = (1.0 / (1.0 / h_wo + 1.0 / f_i) - h_wo) * edge.phi * edge.ds
        normal = R.T @ M[k]
        scale = np.linalg.norm(normal[:2])
        out[:3] += weight.sum() * normal / scale
        out[3:] += [weight @ ((rho - q3) @ (dRa.T @ M[k])) / scale for dRa in dR]
    inside = sixdof.in_fov(GRID.points, own[None, :], cam)[:, 0]
    d = np.column_stack([GRID.points[inside], np.zeros(inside.sum())]) - rho
    r = np.linalg.norm(d, axis=1)
    h_n = 1.0 / (sixdof._inverse_f(GRID.points[inside], others, cam).sum(axis=1)
                 + 1.0 / (cam.a * (cam.b_m - r) ** 2) + 1.0 / cam.w_m2)
    coeff = 2.0 * h_n**2 / (cam.a * (cam.b_m - r) ** 3) * GRID.phi[inside] * GRID.cell_area_m2
    out[:3] += (coeff / r) @ d
    return out, int(inside.sum())


@pytest.mark.parametrize("kind", ["circular", "rectangular", "pantilt"])
@pytest.mark.parametrize("seed", range(6))
def test_the_gradient_by_rows_is_the_dense_one(kind, seed):
    rng = np.random.default_rng(seed)
    own = np.array([rng.uniform(0.2, 2.8), rng.uniform(0.2, 1.1), rng.uniform(0.4, 1.5)])
    if kind != "circular":
        own = np.append(own, rng.uniform(-math.pi, math.pi))
    if kind == "pantilt":
        own = np.append(own, rng.uniform(-0.4, 0.4, 2))
    others = _team(kind, rng, own, 8)
    spacing = 0.004
    if kind == "circular":
        g = circular.coverage_gradient(own, others, env=ENV, grid=GRID, cam=CIRC, arc_spacing_m=spacing)
        want, n_in = _dense_circular(own, others, spacing)
    elif kind == "rectangular":
        g = rectangular.coverage_gradient(own, others, env=ENV, grid=GRID, cam=RECT, edge_spacing_m=spacing)
        want, n_in = _dense_rectangular(own, others, spacing)
    else:
        g = sixdof.coverage_gradient(own, others, env=ENV, grid=GRID, cam=PANTILT, edge_spacing_m=spacing)
        want, n_in = _dense_sixdof(own, others, spacing)
    assert g.n_interior == n_in and n_in > 0
    assert g.n_boundary > 0
    np.testing.assert_allclose(g.dH_dp, want, rtol=1e-9, atol=1e-12 * np.abs(want).max())


def test_a_segment_through_a_vertex_is_cut_there():
    """From inside a convex Q out through one of its corners: the part inside ends at the corner, however the
    two edges' parameters round there (each on its own; a crossing lost at both merged the outside in)."""
    rng = np.random.default_rng(7)
    for _ in range(300):
        centre = rng.uniform(-5.0, 5.0, 2)
        angles = np.sort(rng.uniform(0.0, 2 * math.pi, 5))
        corners = centre + rng.uniform(0.3, 3.0) * np.column_stack([np.cos(angles), np.sin(angles)])
        env = Environment(polygons=(corners,), phi=(1.0,))
        k = int(rng.integers(5))
        inside = corners.mean(axis=0)
        end = corners[k] + rng.uniform(0.1, 2.0) * (corners[k] - inside)
        s = env.segment_samples(inside, end, 0.01)
        assert s.ds.sum() == pytest.approx(np.linalg.norm(corners[k] - inside), rel=1e-9)


@pytest.mark.parametrize("case", ["level", "near the horizon", "team level"])
def test_pan_tilt_by_rows_is_the_dense_one_level_and_near_the_horizon(case):
    """A camera at zero yaw, pan and tilt has faces whose ground lines run along the lattice rows (the
    `_within` slope 0: a whole row or none of it); a pan near its limit gives a trapezoid reaching far
    beyond Q (its reach disc unbounded past the limit, the whole lattice its window)."""
    rng = np.random.default_rng(21)
    pmax, tmax = PANTILT.pan_tilt_limits_rad()
    own = np.array([1.1, 0.7, 0.9, 0.0, 0.0, 0.0])
    others = _team("pantilt", rng, own, 8)
    if case == "near the horizon":
        own[3:] = [0.4, 0.97 * pmax, 0.2]
        others[4, 3:] = [-0.3, 0.2, 0.98 * tmax]
    if case == "team level":
        others[:, 3:] = 0.0
    g = sixdof.coverage_gradient(own, others, env=ENV, grid=GRID, cam=PANTILT, edge_spacing_m=0.004)
    want, n_in = _dense_sixdof(own, others, 0.004)
    assert g.n_interior == n_in and n_in > 0
    np.testing.assert_allclose(g.dH_dp, want, rtol=1e-9, atol=1e-12 * np.abs(want).max())


@pytest.mark.parametrize("kind", ["circular", "rectangular", "pantilt"])
def test_a_camera_beyond_q_and_a_teammate_of_nan_add_nothing(kind):
    """Own FoV wholly north of Q (a window with no lattice row): no term, no error. A teammate whose state
    has a NaN or an infinite part has no FoV (the dense in_fov tests fail for it): the gradient is the one
    without it."""
    mod, cam, dim = {"circular": (circular, CIRC, 3), "rectangular": (rectangular, RECT, 4),
                     "pantilt": (sixdof, PANTILT, 6)}[kind]
    spacing = {"circular": "arc_spacing_m"}.get(kind, "edge_spacing_m")
    far = np.zeros(dim)
    far[:3] = [1.0, 9.0, 0.3]
    g = mod.coverage_gradient(far, np.zeros((0, dim)), env=ENV, grid=GRID, cam=cam, **{spacing: 0.01})
    assert g.n_interior == 0 and g.n_boundary == 0 and np.all(g.dH_dp == 0.0)
    own = np.zeros(dim)
    own[:3] = [1.1, 0.7, 0.9]
    rng = np.random.default_rng(5)
    others = _team(kind, rng, own, 6)[:, :dim]
    bad = others[:2].copy()
    bad[0, -1], bad[1, 0] = np.nan, np.inf
    if kind == "circular":
        bad[0, :], bad[1, :] = [np.nan, 0.7, 1.0], [1.1, 0.7, np.inf]
    with np.errstate(invalid="ignore"):
        g_bad = mod.coverage_gradient(own, np.vstack([others, bad]), env=ENV, grid=GRID, cam=cam, **{spacing: 0.01})
    g = mod.coverage_gradient(own, others, env=ENV, grid=GRID, cam=cam, **{spacing: 0.01})
    np.testing.assert_allclose(g_bad.dH_dp, g.dH_dp, rtol=1e-12, atol=0.0)
    assert g_bad.local_cost == pytest.approx(g.local_cost, rel=1e-12)
