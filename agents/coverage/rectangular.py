"""Coverage with a downward-facing camera, rectangular field of view and yaw.

Schwager et al. §IV-A: R(psi) of (13), the field of view (14), and the
gradient of Theorem 3, (15)-(17), with two errata from papers/INDEX.md, both
checked against finite differences of H:

- (16): the boundary factor is tan(theta)^T |n_k| (the half-width of the
  edge's direction), not tan(theta)^T n_k, which is negative on edges 3, 4;
- (17): the sign is wrong. The transport theorem gives the normal velocity
  of an edge point under yaw as -(q - c)^T R(psi + pi/2)^T n_k, so
  dH/dpsi = -sum_k int (h_N - h_N\\i) (q - c)^T R(psi + pi/2)^T n_k phi dq.

A state is p = (c_x, c_y, z, psi) [m, m, m, rad; world frame, psi about +z].
f (3), h (5) and H (6) are those of the circular case.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from camnet.agents.coverage.circular import Gradient, boundary_weight, interior_sums
from camnet.agents.coverage.environment import BoundarySamples, Environment, SampledQ
from camnet.agents.coverage.footprints import Column, footprint_sum, grid_sum, interval_sum, run_sum, window

FloatArray = npt.NDArray[np.float64]

# Outward edge normals in the FoV frame, n_1..n_4 of §IV-A.
EDGE_NORMALS = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])


@dataclass(frozen=True)
class TwoAngleOptics:
    """Optics of (3)/(27) with two half angles theta = (theta_1, theta_2) and the prior w."""

    a: float
    b_m: float
    half_angles_rad: tuple[float, float]
    w_m2: float


@dataclass(frozen=True)
class RectCamera(TwoAngleOptics):
    """A downward camera with the rectangular field of view (14)."""

    @property
    def tan_theta(self) -> FloatArray:
        return np.tan(np.asarray(self.half_angles_rad, float))


def rotation(psi_rad: float) -> FloatArray:
    """R(psi) of (13): world vectors into the FoV frame."""
    c, s = math.cos(psi_rad), math.sin(psi_rad)
    return np.array([[c, s], [-s, c]])


def in_fov(q: FloatArray, states: FloatArray, cam: RectCamera) -> npt.NDArray[np.bool_]:
    """(m, n) membership of points q (m, 2) in B_j of (14) for states (n, 4)."""
    if len(states) == 0:
        return np.zeros((len(q), 0), bool)
    d = q[:, None, :] - states[None, :, :2]  # (m, n, 2)
    cos, sin = np.cos(states[:, 3]), np.sin(states[:, 3])
    u1 = cos * d[..., 0] + sin * d[..., 1]
    u2 = -sin * d[..., 0] + cos * d[..., 1]
    half = states[:, 2:3] * cam.tan_theta[None, :]  # (n, 2)
    return (np.abs(u1) <= half[:, 0]) & (np.abs(u2) <= half[:, 1])


def _inverse_f(q: FloatArray, states: FloatArray, cam: RectCamera) -> FloatArray:
    f = cam.a * (cam.b_m - states[:, 2]) ** 2
    return np.where(in_fov(q, states, cam), 1.0 / f[None, :], 0.0)


def terms(states: FloatArray, cam: RectCamera) -> tuple[FloatArray, FloatArray, Column]:
    """Each camera's bounding disc (centre, half diagonal) and its term 1/f at points, for footprints' sums."""
    states = np.asarray(states, float).reshape(-1, 4)
    half = states[:, 2:3] * cam.tan_theta[None, :]  # (n, 2)
    inv_f = 1.0 / (cam.a * (cam.b_m - states[:, 2]) ** 2)
    cos, sin = np.cos(states[:, 3]), np.sin(states[:, 3])

    def column(xs: FloatArray, ys: FloatArray, j: int) -> FloatArray:
        dx, dy = xs - states[j, 0], ys - states[j, 1]
        inside = (np.abs(cos[j] * dx + sin[j] * dy) <= half[j, 0]) & (np.abs(-sin[j] * dx + cos[j] * dy) <= half[j, 1])
        return np.where(inside, inv_f[j], 0.0)

    return states[:, :2], np.hypot(half[:, 0], half[:, 1]), column


def inverse_f_sum(q: FloatArray, states: FloatArray, cam: RectCamera) -> FloatArray:
    """(m,) sum over j of 1/f(p_j, q), the row sums of `_inverse_f`, camera by
    camera over the points each FoV can hold (footprints.footprint_sum)."""
    return footprint_sum(q, *terms(states, cam))


def coverage_cost(states: FloatArray, grid: SampledQ, cam: RectCamera) -> float:
    """H of (6) for rectangular-FoV cameras, by midpoint quadrature."""
    h = 1.0 / (grid_sum(grid, *terms(states, cam)) + 1.0 / cam.w_m2)
    return float(np.sum(h * grid.phi) * grid.cell_area_m2)


def edge_samples(own: FloatArray, cam: RectCamera, env: Environment,
                 spacing_m: float) -> list[tuple[BoundarySamples, FloatArray, FloatArray]]:
    """Points of Q ∩ l_k for each edge k, l_k clipped against Q exactly, with the edge's ends (a point's
    `along` is its fraction of the way from the first to the second)."""
    c, z, psi = own[:2], own[2], own[3]
    half = z * cam.tan_theta
    R_T = rotation(psi).T
    starts, ends = [], []
    for n in EDGE_NORMALS:
        along = np.array([-n[1], n[0]])  # the edge's direction in the FoV frame
        mid = (np.abs(n) @ half) * n
        reach = float(np.abs(along) @ half) * along
        e = c[None, :] + np.array([mid - reach, mid + reach]) @ R_T.T
        starts.append(e[0])
        ends.append(e[1])
    return list(zip(env.segments_samples(np.array(starts), np.array(ends), spacing_m), starts, ends))


def coverage_gradient(
    own: FloatArray,
    others: FloatArray,
    *,
    env: Environment,
    grid: SampledQ,
    cam: RectCamera,
    edge_spacing_m: float,
) -> Gradient:
    """Theorem 3, (15)-(17) with the errata above, discretized as Algorithm 1:
    dH/dp_i = (dH/dc_x, dH/dc_y, dH/dz, dH/dpsi)."""
    own = np.asarray(own, float)
    others = np.asarray(others, float).reshape(-1, 4)
    others = others[np.isfinite(others).all(axis=1)]  # a state with a NaN or infinite part has no FoV
    c, z, psi = own[:2], own[2], own[3]
    f_i = cam.a * (cam.b_m - z) ** 2
    R_T = rotation(psi).T
    R90_T = rotation(psi + math.pi / 2).T
    slabs = _slabs(others, cam)
    inv_f_j = np.where(others[:, 2] >= 0.0, 1.0 / (cam.a * (cam.b_m - others[:, 2]) ** 2), 0.0)  # below: no FoV
    dH_dc, dH_dz, dH_dpsi = np.zeros(2), 0.0, 0.0
    n_boundary = 0
    for n_k, (edge, start, end) in zip(EDGE_NORMALS, edge_samples(own, cam, env, edge_spacing_m)):
        q, phi, ds = edge.points, edge.phi, edge.ds
        if not len(q):
            continue
        n_boundary += len(q)
        # the others' sum along the edge, start + s (end - start): each rectangle holds one interval of s
        weight = boundary_weight(interval_sum(edge.along, *_within(slabs, start, end - start), inv_f_j), 1.0 / f_i,
                                 cam.w_m2, phi * ds)
        dH_dc += weight.sum() * (R_T @ n_k)  # (15)
        dH_dz += weight.sum() * float(cam.tan_theta @ np.abs(n_k))  # (16), erratum |n_k|
        dH_dpsi -= float(weight @ ((q - c) @ (R90_T @ n_k)))  # (17), erratum sign

    reach = float(np.hypot(*(z * cam.tan_theta)))
    if grid.lattice is not None:  # the cells in B_i, the others' sum over them by rows (footprints.run_sum)
        win = window(grid.lattice, c - reach, c + reach)
        dx, dy = win.xs[None, :] - c[0], win.ys[:, None] - c[1]
        half = z * cam.tan_theta
        cos, sin = math.cos(psi), math.sin(psi)
        inside = (np.abs(cos * dx + sin * dy) <= half[0]) & (np.abs(-sin * dx + cos * dy) <= half[1]) \
            & (win.index >= 0)
        lo, hi = _rows_within(slabs, win.ys)
        S = run_sum(lo, hi, inv_f_j, win.xs)[inside]
        phii = grid.phi[win.index[inside]]
    else:
        rows = grid.near(c - reach, c + reach)
        pts = grid.points[rows]
        keep = in_fov(pts, own[None, :], cam)[:, 0]
        S, phii = inverse_f_sum(pts[keep], others, cam), grid.phi[rows][keep]
    h2_phi, h_phi = interior_sums(S, 1.0 / f_i, cam.w_m2, phii)
    dH_dz -= h2_phi * (2.0 / (cam.a * (cam.b_m - z) ** 3)) * grid.cell_area_m2  # (16)
    return Gradient(
        dH_dp=np.array([dH_dc[0], dH_dc[1], dH_dz, dH_dpsi]),
        local_cost=h_phi * grid.cell_area_m2,
        n_interior=len(phii),
        n_boundary=n_boundary,
    )


def _slabs(states: FloatArray, cam: RectCamera) -> tuple[FloatArray, FloatArray, FloatArray]:
    """B_j of (14) as two slabs each, |u . (q - c_j)| <= h: the unit normals u (k, 2, 2), the centres
    (k, 2) and the half widths h (k, 2)."""
    cos, sin = np.cos(states[:, 3]), np.sin(states[:, 3])
    u = np.stack([np.column_stack([cos, sin]), np.column_stack([-sin, cos])], axis=1)
    return u, states[:, :2], states[:, 2:3] * cam.tan_theta[None, :]


def _interval(alpha: FloatArray, beta: FloatArray, h: FloatArray) -> tuple[FloatArray, FloatArray]:
    """The x with |alpha x + beta| <= h, elementwise, as (lo, hi); lo > hi where there is none."""
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):  # alpha 0 or tiny: infinite ends
        a, b = (-h - beta) / alpha, (h - beta) / alpha
    flat = alpha == 0.0
    lo = np.where(flat, np.where(np.abs(beta) <= h, -np.inf, np.inf), np.minimum(a, b))
    hi = np.where(flat, np.where(np.abs(beta) <= h, np.inf, -np.inf), np.maximum(a, b))
    return lo, hi


def _within(slabs: tuple[FloatArray, FloatArray, FloatArray], q0: FloatArray,
            d: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Each rectangle's interval of s on the line q0 + s d (lo > hi: it misses)."""
    u, centres, h = slabs
    alpha = u @ d  # (k, 2)
    beta = np.einsum("kij,kj->ki", u, q0[None, :] - centres)
    lo, hi = _interval(alpha, beta, h)
    return lo.max(axis=1), hi.min(axis=1)


def _rows_within(slabs: tuple[FloatArray, FloatArray, FloatArray], ys: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Each rectangle's interval of x on each row y (k, rows)."""
    u, centres, h = slabs
    dy = ys[None, :] - centres[:, 1:2]  # (k, rows)
    lo1, hi1 = _interval(u[:, 0, 0:1], u[:, 0, 1:2] * dy, h[:, 0:1])
    lo2, hi2 = _interval(u[:, 1, 0:1], u[:, 1, 1:2] * dy, h[:, 1:2])
    x = centres[:, 0:1]
    lo = np.maximum(np.broadcast_to(lo1, dy.shape), lo2)
    hi = np.minimum(np.broadcast_to(hi1, dy.shape), hi2)
    return x + lo, x + hi
