"""Coverage with a six degree of freedom camera: position, yaw, pan, tilt.

Schwager et al. §IV-B: the rotations (18)-(21), the field-of-view pyramid's
face normals m_k, the trapezoid (25) and its vertices (26), the slant-range
area per pixel (27), and the gradient of Theorem 4, (28)-(29). The printed
derivative matrices (30) are garbled by the text extraction; they are
differentiated here from (18)-(19) directly.

A state is p = (x, y, z, psi_r, psi_p, psi_t) [m, m, m, rad, rad, rad; world
frame]: rho = (x, y, z) is the focal point, psi_r the rotation (yaw), psi_p
the pan, psi_t the tilt. R = R^t R^p R^r R^f takes world vectors into the
camera frame, whose z axis points through the lens.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from camnet.agents.coverage.circular import Gradient
from camnet.agents.coverage.environment import Environment, SampledQ
from camnet.agents.coverage.footprints import Column, footprint_sum, grid_sum
from camnet.agents.coverage.rectangular import TwoAngleOptics

FloatArray = npt.NDArray[np.float64]

R_FLIP = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])  # R^f of (20)


@dataclass(frozen=True)
class PanTiltCamera(TwoAngleOptics):
    """A camera on pan/tilt gimbals: the pyramid's half angles are theta."""

    @property
    def face_normals(self) -> FloatArray:
        """m_1..m_4 (camera frame, outward), counter-clockwise from the right face."""
        t1, t2 = self.half_angles_rad
        return np.array([
            [0.0, math.cos(t1), -math.sin(t1)],
            [math.cos(t2), 0.0, -math.sin(t2)],
            [0.0, -math.cos(t1), -math.sin(t1)],
            [-math.cos(t2), 0.0, -math.sin(t2)],
        ])

    def pan_tilt_limits_rad(self) -> tuple[float, float]:
        """|psi_p| < pi/2 - theta_1 and |psi_t| < pi/2 - theta_2: the state space P."""
        t1, t2 = self.half_angles_rad
        return math.pi / 2 - t1, math.pi / 2 - t2


def _rot_r(a: float) -> FloatArray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])


def _rot_p(a: float) -> FloatArray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, s], [0.0, -s, c]])


def _rot_t(a: float) -> FloatArray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, -s], [0.0, 1.0, 0.0], [s, 0.0, c]])


def _d_rot_r(a: float) -> FloatArray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[-s, c, 0.0], [-c, -s, 0.0], [0.0, 0.0, 0.0]])


def _d_rot_p(a: float) -> FloatArray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[0.0, 0.0, 0.0], [0.0, -s, c], [0.0, -c, -s]])


def _d_rot_t(a: float) -> FloatArray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[-s, 0.0, -c], [0.0, 0.0, 0.0], [c, 0.0, -s]])


def rotation(psi_r: float, psi_p: float, psi_t: float) -> FloatArray:
    """R_i of (21)."""
    return _rot_t(psi_t) @ _rot_p(psi_p) @ _rot_r(psi_r) @ R_FLIP


def rotation_derivatives(psi_r: float, psi_p: float, psi_t: float) -> tuple[FloatArray, FloatArray, FloatArray]:
    """dR/dpsi_r, dR/dpsi_p, dR/dpsi_t, from (18)-(21) (what (30) prints)."""
    Rr, Rp, Rt = _rot_r(psi_r), _rot_p(psi_p), _rot_t(psi_t)
    return (
        Rt @ Rp @ _d_rot_r(psi_r) @ R_FLIP,
        Rt @ _d_rot_p(psi_p) @ Rr @ R_FLIP,
        _d_rot_t(psi_t) @ Rp @ Rr @ R_FLIP,
    )


def _lift(q: FloatArray) -> FloatArray:
    """I_{3,2} q: ground points as 3-vectors with z = 0."""
    return np.column_stack([q, np.zeros(len(q))])


def in_fov(q: FloatArray, states: FloatArray, cam: PanTiltCamera) -> npt.NDArray[np.bool_]:
    """(m, n) membership of points q in the trapezoids B_j of (25)."""
    out = np.zeros((len(q), len(states)), bool)
    Q3, M = _lift(q), cam.face_normals
    for j, s in enumerate(states):
        y = (Q3 - s[:3]) @ rotation(*s[3:6]).T  # camera-frame vectors to the points
        out[:, j] = np.all(y @ M.T <= 0.0, axis=1)
    return out


def _inverse_f(q: FloatArray, states: FloatArray, cam: PanTiltCamera) -> FloatArray:
    """(m, n) of 1/f with the slant range of (27); 0 outside each FoV."""
    if len(states) == 0:
        return np.zeros((len(q), 0))
    Q3 = _lift(q)
    r = np.linalg.norm(Q3[:, None, :] - states[None, :, :3], axis=2)
    return np.where(in_fov(q, states, cam), 1.0 / (cam.a * (cam.b_m - r) ** 2), 0.0)


def rotations(angles: FloatArray) -> FloatArray:
    """R of (21) for each row (psi_r, psi_p, psi_t) of `angles` (n, 3): (n, 3, 3)."""
    angles = np.asarray(angles, float).reshape(-1, 3)
    c, s = np.cos(angles), np.sin(angles)
    one, zero = np.ones(len(angles)), np.zeros(len(angles))
    Rr = np.stack([np.stack([c[:, 0], s[:, 0], zero], -1), np.stack([-s[:, 0], c[:, 0], zero], -1),
                   np.stack([zero, zero, one], -1)], 1)
    Rp = np.stack([np.stack([one, zero, zero], -1), np.stack([zero, c[:, 1], s[:, 1]], -1),
                   np.stack([zero, -s[:, 1], c[:, 1]], -1)], 1)
    Rt = np.stack([np.stack([c[:, 2], zero, -s[:, 2]], -1), np.stack([zero, one, zero], -1),
                   np.stack([s[:, 2], zero, c[:, 2]], -1)], 1)
    return Rt @ Rp @ Rr @ R_FLIP


def reach(states: FloatArray, cam: PanTiltCamera, R: FloatArray | None = None) -> tuple[FloatArray, FloatArray]:
    """A disc holding each camera's trapezoid B_j: about the point below
    the lens, of radius z tan(alpha + delta), where alpha is the optical
    axis's angle from the nadir and delta the pyramid's half diagonal (no
    ray of the pyramid is further than delta from its axis); an infinite
    radius where alpha + delta reaches the horizon (B_j is not bounded)."""
    R = rotations(states[:, 3:6]) if R is None else R
    t1, t2 = np.tan(np.asarray(cam.half_angles_rad, float))
    delta = math.atan(math.hypot(t1, t2))
    alpha = np.arccos(np.clip(-R[:, 2, 2], -1.0, 1.0))  # the lens axis in the world is R's last row
    tilt = alpha + delta
    bounded = (tilt < math.pi / 2 - 1e-6) & (states[:, 2] > 0.0)
    radii = np.full(len(states), np.inf)
    radii[bounded] = states[bounded, 2] * np.tan(tilt[bounded])
    return np.array(states[:, :2], float), radii


def terms(states: FloatArray, cam: PanTiltCamera) -> tuple[FloatArray, FloatArray, Column]:
    """Each camera's bounding disc (`reach`) and its term 1/f at points (slant range (27)), for footprints'
    sums."""
    states = np.asarray(states, float).reshape(-1, 6)
    R = rotations(states[:, 3:6])
    frames = np.swapaxes(R, 1, 2) @ cam.face_normals.T  # per camera: world vector -> the four faces' tests

    def column(xs: FloatArray, ys: FloatArray, j: int) -> FloatArray:
        dx, dy, dz = xs - states[j, 0], ys - states[j, 1], -states[j, 2]
        F = frames[j]
        inside = dx * F[0, 0] + dy * F[1, 0] <= -dz * F[2, 0]
        for k in (1, 2, 3):
            inside &= dx * F[0, k] + dy * F[1, k] <= -dz * F[2, k]
        r = np.sqrt(dx * dx + dy * dy + dz * dz)
        return np.where(inside, 1.0 / (cam.a * (cam.b_m - r) ** 2), 0.0)

    centres, radii = reach(states, cam, R)
    return centres, radii, column


def inverse_f_sum(q: FloatArray, states: FloatArray, cam: PanTiltCamera) -> FloatArray:
    """(m,) sum over j of 1/f(p_j, q), the row sums of `_inverse_f`, camera by
    camera over the points each FoV can hold (footprints.footprint_sum)."""
    return footprint_sum(q, *terms(states, cam))


def coverage_cost(states: FloatArray, grid: SampledQ, cam: PanTiltCamera) -> float:
    """H of (6) for 6-DOF cameras, by midpoint quadrature."""
    h = 1.0 / (grid_sum(grid, *terms(states, cam)) + 1.0 / cam.w_m2)
    return float(np.sum(h * grid.phi) * grid.cell_area_m2)


def vertices(state: FloatArray, cam: PanTiltCamera) -> FloatArray:
    """v_1..v_4 of (26): v_k lies on legs l_{k-1} and l_k (ground plane, world)."""
    R = rotation(*state[3:6])
    M = cam.face_normals
    rho = np.asarray(state[:3], float)
    out = np.zeros((4, 2))
    for k in range(4):
        A = np.vstack([M[k - 1], M[k]]) @ R  # [m_{k-1} m_k]^T R
        out[k] = np.linalg.solve(A[:, :2], A @ rho)  # A I_{3,2} v = A rho
    return out


def coverage_gradient(
    own: FloatArray,
    others: FloatArray,
    *,
    env: Environment,
    grid: SampledQ,
    cam: PanTiltCamera,
    edge_spacing_m: float,
) -> Gradient:
    """Theorem 4, (28)-(29), discretized as Algorithm 1:
    dH/dp_i = (dH/dx, dH/dy, dH/dz, dH/dpsi_r, dH/dpsi_p, dH/dpsi_t)."""
    own = np.asarray(own, float)
    others = np.asarray(others, float).reshape(-1, 6)
    rho = own[:3]
    R = rotation(*own[3:6])
    dR = rotation_derivatives(*own[3:6])
    M = cam.face_normals
    verts = vertices(own, cam)
    dH = np.zeros(6)
    n_boundary = 0
    legs = env.segments_samples(verts, np.roll(verts, -1, axis=0), edge_spacing_m)  # clipped to Q exactly
    for k, edge in enumerate(legs):  # leg l_k runs from v_k to v_{k+1}
        q, phi = edge.points, edge.phi
        if not len(q):
            continue
        n_boundary += len(q)
        Q3 = _lift(q)
        f_i = cam.a * (cam.b_m - np.linalg.norm(Q3 - rho, axis=1)) ** 2
        h_wo = 1.0 / (inverse_f_sum(q, others, cam) + 1.0 / cam.w_m2)
        h_with = 1.0 / (1.0 / h_wo + 1.0 / f_i)  # i included explicitly on its own boundary
        weight = (h_with - h_wo) * phi * edge.ds
        Rm = R.T @ M[k]  # the face normal in the world frame
        scale = float(np.linalg.norm(Rm[:2]))  # |I_{2,3} R^T m_k|
        dH[:3] += weight.sum() * Rm / scale  # (28), boundary term
        for a, dRa in enumerate(dR):
            dH[3 + a] += float(weight @ ((rho - Q3) @ (dRa.T @ M[k]))) / scale  # (29)

    centre, radius = reach(own[None, :], cam)
    rows = grid.near(centre[0] - radius[0], centre[0] + radius[0]) if np.isfinite(radius[0]) else slice(None)
    pts = grid.points[rows]
    inside = in_fov(pts, own[None, :], cam)[:, 0]
    qi, phii = pts[inside], grid.phi[rows][inside]
    d = _lift(qi) - rho
    r = np.linalg.norm(d, axis=1)
    f_i = cam.a * (cam.b_m - r) ** 2
    h_n = 1.0 / (inverse_f_sum(qi, others, cam) + 1.0 / f_i + 1.0 / cam.w_m2)
    coeff = 2.0 * h_n**2 / (cam.a * (cam.b_m - r) ** 3) * phii * grid.cell_area_m2
    dH[:3] += (coeff / r) @ d  # (28), interior term
    return Gradient(
        dH_dp=dH,
        local_cost=float(np.sum(h_n * phii) * grid.cell_area_m2),
        n_interior=int(inside.sum()),
        n_boundary=n_boundary,
    )
