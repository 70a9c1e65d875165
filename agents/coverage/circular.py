"""Coverage with downward-facing cameras and a circular field of view.

Schwager et al., "Eyes in the sky": area per pixel (3), the multi-camera cost
H of (5)-(6), the gradient of Theorem 1, (8)-(9), and the discretized control
law of Algorithm 1. Everything here is a pure function of numpy arrays.

A camera state is p = (c_x, c_y, z) [m; world frame, z up from the ground plane
that holds Q]. The paper's symbols are used as-is: a (pixel area over squared
focal length), b (focal length) [m], theta (half angle of view) [rad], w
(prior area per pixel) [m^2], h (area per pixel at a point) [m^2], H (6).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from camnet.agents.coverage.environment import Environment, SampledQ
from camnet.agents.coverage.footprints import Column, footprint_sum, grid_sum, interval_sum, run_sum, window

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class CircularCamera:
    """Optics of (2)-(3) plus the prior w of (5)."""

    a: float
    b_m: float
    half_angle_rad: float
    w_m2: float

    @property
    def tan_theta(self) -> float:
        return math.tan(self.half_angle_rad)


def area_per_pixel(z_m: FloatArray | float, cam: CircularCamera) -> FloatArray:
    """f = a (b - z)^2 inside the field of view, (3)."""
    return cam.a * (cam.b_m - np.asarray(z_m, float)) ** 2


def _inverse_f(q: FloatArray, states: FloatArray, cam: CircularCamera) -> FloatArray:
    """(m, n) matrix of 1/f(p_j, q): 0 where q is outside B_j (f infinite), (2)-(3)."""
    if len(states) == 0:
        return np.zeros((len(q), 0))
    d = np.linalg.norm(q[:, None, :] - states[None, :, :2], axis=2)
    inside = d <= states[None, :, 2] * cam.tan_theta
    return np.where(inside, 1.0 / area_per_pixel(states[:, 2], cam)[None, :], 0.0)


def terms(states: FloatArray, cam: CircularCamera) -> tuple[FloatArray, FloatArray, Column]:
    """Each camera's disc (centre, radius) and its term 1/f at points, for footprints' sums."""
    states = np.asarray(states, float).reshape(-1, 3)
    radius = states[:, 2] * cam.tan_theta
    inv_f = 1.0 / area_per_pixel(states[:, 2], cam)

    def column(xs: FloatArray, ys: FloatArray, j: int) -> FloatArray:
        dx, dy = xs - states[j, 0], ys - states[j, 1]
        return np.where(np.sqrt(dx * dx + dy * dy) <= radius[j], inv_f[j], 0.0)

    return states[:, :2], radius, column


def inverse_f_sum(q: FloatArray, states: FloatArray, cam: CircularCamera) -> FloatArray:
    """(m,) sum over j of 1/f(p_j, q), the row sums of `_inverse_f`, camera by
    camera over the points each FoV can hold (footprints.footprint_sum)."""
    return footprint_sum(q, *terms(states, cam))


def coverage_cost(states: FloatArray, grid: SampledQ, cam: CircularCamera) -> float:
    """H of (6) by midpoint quadrature over the sampled Q."""
    h = 1.0 / (grid_sum(grid, *terms(states, cam)) + 1.0 / cam.w_m2)
    return float(np.sum(h * grid.phi) * grid.cell_area_m2)


@dataclass(frozen=True)
class Gradient:
    """dH/dp_i = (dH/dc_x, dH/dc_y, dH/dz), the part of H (6) over Q ∩ B_i as
    robot i sees it, and how many sample points it used."""

    dH_dp: FloatArray
    local_cost: float
    n_interior: int
    n_boundary: int


def boundary_weight(others_sum: FloatArray, inv_f_i: FloatArray | float, w_m2: float,
                    phi_ds: FloatArray) -> FloatArray:
    """(h_N - h_N\\i) phi ds at boundary points of B_i, with i included explicitly: h_N\\i = 1/A with A the
    others' sum of 1/f plus 1/w, h_N = 1/(A + g) with g = 1/f_i, so the difference is -g / (A (A + g)),
    formed as one expression (the two h's are close where the others see the point much better than i)."""
    A = others_sum + 1.0 / w_m2
    return -(inv_f_i * phi_ds) / (A * (A + inv_f_i))


def interior_sums(others_sum: FloatArray, inv_f_i: float, w_m2: float, phi: FloatArray) -> tuple[float, float]:
    """Over points of B_i where i's 1/f is the constant inv_f_i: the sums of h_N^2 phi and of h_N phi, with
    h_N = 1/(others' sum + 1/f_i + 1/w) (5)."""
    h = 1.0 / (others_sum + (inv_f_i + 1.0 / w_m2))
    h_phi = h * phi
    return float(h @ h_phi), float(h_phi.sum())


def coverage_gradient(
    own: FloatArray,
    others: FloatArray,
    *,
    env: Environment,
    grid: SampledQ,
    cam: CircularCamera,
    arc_spacing_m: float,
) -> Gradient:
    """Theorem 1, (8)-(9), discretized as in Algorithm 1.

    `own` is p_i (3,), `others` the states (n-1, 3) robot i knows of. The
    boundary difference h_N - h_{N\\i} is evaluated with i included explicitly
    (a point placed on ∂B_i tests inside B_i only half the time in floating
    point).
    """
    own = np.asarray(own, float)
    others = np.asarray(others, float).reshape(-1, 3)
    others = others[np.isfinite(others).all(axis=1)]  # a state with a NaN or infinite part has no FoV
    c, z = own[:2], own[2]
    radius = z * cam.tan_theta
    f_i = float(area_per_pixel(z, cam))
    r_j = others[:, 2] * cam.tan_theta
    inv_f_j = np.where(r_j >= 0.0, 1.0 / area_per_pixel(others[:, 2], cam), 0.0)  # below the ground: no FoV

    # Boundary integrals of (8) and the first term of (9), on the arcs of ∂B_i in Q; the others' sum by
    # each one's arc of the circle (a disc holds one arc of a circle: the angles whose point lies within
    # r_j of c_j, by the law of cosines).
    arc = env.arc_samples(c, radius, arc_spacing_m)
    if len(arc):
        S = interval_sum(arc.along, *_arcs_within(c, radius, others[:, :2], r_j, float(arc.along[0])),
                         np.tile(inv_f_j, 2))
        weight = boundary_weight(S, 1.0 / f_i, cam.w_m2, arc.phi * arc.ds)
        dH_dc = np.array([(arc.points[:, 0] - c[0]) @ weight, (arc.points[:, 1] - c[1]) @ weight]) / radius  # outward
    else:
        weight, dH_dc = np.zeros(0), np.zeros(2)
    dH_dz = weight.sum() * cam.tan_theta

    # Interior integral of (9) over Q ∩ B_i: the grid's cells in B_i and the others' sum over them by
    # rows (footprints.run_sum; a grid that is no lattice: camera by camera over the points).
    if grid.lattice is not None:
        win = window(grid.lattice, c - radius, c + radius)
        inside = ((win.xs[None, :] - c[0]) ** 2 + (win.ys[:, None] - c[1]) ** 2 <= radius**2) & (win.index >= 0)
        dy = win.ys[None, :] - others[:, 1:2]
        with np.errstate(invalid="ignore"):
            w = np.sqrt(r_j[:, None] ** 2 - dy * dy)  # NaN: the row misses the disc
            S = run_sum(others[:, :1] - w, others[:, :1] + w, inv_f_j, win.xs)[inside]
        phii = grid.phi[win.index[inside]]
    else:
        rows = grid.near(c - radius, c + radius)
        pts = grid.points[rows]
        keep = np.sum((pts - c) ** 2, axis=1) <= radius**2
        S, phii = inverse_f_sum(pts[keep], others, cam), grid.phi[rows][keep]
    h2_phi, h_phi = interior_sums(S, 1.0 / f_i, cam.w_m2, phii)
    dH_dz -= h2_phi * (2.0 / (cam.a * (cam.b_m - z) ** 3)) * grid.cell_area_m2

    return Gradient(
        dH_dp=np.array([dH_dc[0], dH_dc[1], dH_dz]),
        local_cost=h_phi * grid.cell_area_m2,
        n_interior=len(phii),
        n_boundary=len(arc),
    )


def _arcs_within(c: FloatArray, radius: float, centres: FloatArray, radii: FloatArray,
                 start: float) -> tuple[FloatArray, FloatArray]:
    """For each disc j (centres (k, 2), radii (k,)), the angles of the circle of `radius` about c that lie
    in it, as two intervals each (lo, hi of shape (2k,)) within [start, start + 2 pi): the arc and its
    part past 2 pi brought round (empty intervals have lo > hi)."""
    d_vec = centres - c
    d = np.hypot(d_vec[:, 0], d_vec[:, 1])
    with np.errstate(divide="ignore", invalid="ignore"):
        kappa = (radius**2 + d * d - radii**2) / (2.0 * radius * d)  # cos of the half arc
    kappa = np.where(d > 0.0, kappa, np.where(radius <= radii, -np.inf, np.inf))  # concentric: all or none
    half = np.arccos(np.clip(kappa, -1.0, 1.0))
    half = np.where(kappa > 1.0, -1.0, half)  # the circle misses the disc
    full = kappa <= -1.0  # the disc holds the whole circle
    lo = start + np.mod(np.arctan2(d_vec[:, 1], d_vec[:, 0]) - half - start, 2.0 * math.pi)
    hi = lo + 2.0 * half
    lo, hi = np.where(full, start, lo), np.where(full, start + 2.0 * math.pi, hi)
    period = 2.0 * math.pi
    lo2, hi2 = np.full_like(lo, start), np.where(full | (hi < start + period), start - 1.0, hi - period)
    return np.concatenate([lo, lo2]), np.concatenate([hi, hi2])


def control_step(
    own: FloatArray,
    grad: FloatArray,
    *,
    gain: float,
    max_step_m: float,
    z_limits_m: tuple[float, float],
) -> FloatArray:
    """Next waypoint of Algorithm 1: p_i - k dH/dp_i, the step clipped to
    `max_step_m` (the travel the vehicle can make before the next waypoint) and
    z kept inside the flyable band."""
    step = -gain * np.asarray(grad, float)
    norm = float(np.linalg.norm(step))
    if norm > max_step_m:
        step *= max_step_m / norm
    wp = np.asarray(own, float) + step
    wp[2] = min(max(wp[2], z_limits_m[0]), z_limits_m[1])
    return wp
