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

from camnet.agents.coverage.circular import Gradient, boundary_weight
from camnet.agents.coverage.environment import Environment, SampledQ
from camnet.agents.coverage.footprints import Column, footprint_sum, grid_sum, window
from camnet.agents.coverage.rectangular import TwoAngleOptics

FloatArray = npt.NDArray[np.float64]

R_FLIP = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])  # R^f of (20)
PREVIOUS, NEXT = np.array([3, 0, 1, 2]), np.array([1, 2, 3, 0])  # the faces (and vertices) k - 1 and k + 1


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
    (cr, cp, ct), (sr, sp, st) = np.cos(angles).T, np.sin(angles).T
    zero, one = np.zeros(len(angles)), np.ones(len(angles))
    Rr = np.array([[cr, sr, zero], [-sr, cr, zero], [zero, zero, one]])  # (3, 3, n): _rot_r's entries
    Rp = np.array([[one, zero, zero], [zero, cp, sp], [zero, -sp, cp]])
    Rt = np.array([[ct, zero, -st], [zero, one, zero], [st, zero, ct]])
    return Rt.transpose(2, 0, 1) @ Rp.transpose(2, 0, 1) @ Rr.transpose(2, 0, 1) @ R_FLIP


def reach(states: FloatArray, cam: PanTiltCamera, R: FloatArray | None = None) -> tuple[FloatArray, FloatArray]:
    """A disc holding each camera's trapezoid B_j: about the point below
    the lens, of radius z tan(alpha + delta), where alpha is the optical
    axis's angle from the nadir and delta the pyramid's half diagonal (no
    ray of the pyramid is further than delta from its axis); an infinite
    radius where alpha + delta reaches the horizon (B_j is not bounded)."""
    R = rotations(states[:, 3:6]) if R is None else R
    delta = math.atan(math.hypot(*(math.tan(t) for t in cam.half_angles_rad)))
    alpha = np.arccos(np.clip(-R[:, 2, 2], -1.0, 1.0))  # the lens axis in the world is R's last row
    tilt = alpha + delta
    bounded = (tilt < math.pi / 2 - 1e-6) & (states[:, 2] > 0.0)
    radii = np.full(len(states), np.inf)
    radii[bounded] = states[bounded, 2] * np.tan(tilt[bounded])
    return np.array(states[:, :2], float), radii


def _inverse_f_at(dx: FloatArray, dy: FloatArray, z: float, cam: PanTiltCamera) -> FloatArray:
    """1/f of (27) at ground offsets (dx, dy) from the point below a lens at height z: 1/(a (b - r)^2) with r
    the slant range."""
    r = np.sqrt(dx * dx + dy * dy + z * z)
    return 1.0 / (cam.a * (cam.b_m - r) ** 2)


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
        return np.where(inside, _inverse_f_at(dx, dy, dz, cam), 0.0)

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


def vertices(state: FloatArray, cam: PanTiltCamera, R: FloatArray | None = None) -> FloatArray:
    """v_1..v_4 of (26): v_k lies on legs l_{k-1} and l_k (ground plane, world): the 2 x 2 system
    [m_{k-1} m_k]^T R I_{3,2} v = [m_{k-1} m_k]^T R rho solved by Cramer's rule (no finite vertex where the
    two legs are parallel on the ground: the FoV reaches the horizon)."""
    rho = np.asarray(state[:3], float)
    A = cam.face_normals @ (rotation(*state[3:6]) if R is None else R)  # row k: m_k^T R
    b = A @ rho
    P, bp = A[PREVIOUS], b[PREVIOUS]  # row k: m_{k-1}^T R
    with np.errstate(divide="ignore", invalid="ignore"):
        det = P[:, 0] * A[:, 1] - P[:, 1] * A[:, 0]
        return np.column_stack([(bp * A[:, 1] - b * P[:, 1]) / det, (P[:, 0] * b - A[:, 0] * bp) / det])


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
    others = others[np.isfinite(others).all(axis=1)]  # a state with a NaN or infinite part has no FoV (in_fov)
    rho = own[:3]
    states = np.vstack([own, others])
    R_all = rotations(states[:, 3:6])
    frames = np.swapaxes(R_all, 1, 2) @ cam.face_normals.T  # per camera, the faces' normals in the world
    R, dR, M = R_all[0], rotation_derivatives(*own[3:6]), cam.face_normals
    verts = vertices(own, cam, R)
    dH = np.zeros(6)
    n_boundary = 0
    legs = env.segments_samples(verts, verts[NEXT], edge_spacing_m)  # clipped to Q exactly
    for k, edge in enumerate(legs):  # leg l_k runs from v_k to v_{k+1}
        q, phi = edge.points, edge.phi
        if not len(q):
            continue
        n_boundary += len(q)
        d = _lift(q) - rho
        br = np.sqrt(np.einsum("ij,ij->i", d, d)) - cam.b_m
        lo, hi = _within(others, frames[1:], verts[k][None, :], verts[NEXT[k]] - verts[k])
        S = _sum_along(q, edge.along, lo[:, 0], hi[:, 0], others, cam)
        weight = boundary_weight(S, 1.0 / (cam.a * br * br), cam.w_m2, phi * edge.ds)  # i's own f by (27)
        Rm = R.T @ M[k]  # the face normal in the world frame
        scale = float(np.linalg.norm(Rm[:2]))  # |I_{2,3} R^T m_k|
        dH[:3] += weight.sum() * Rm / scale  # (28), boundary term
        for a, dRa in enumerate(dR):
            dH[3 + a] -= float(weight @ (d @ (dRa.T @ M[k]))) / scale  # (29): (rho - q)^T dR^T m_k

    centre, radius = reach(own[None, :], cam, R_all[:1])
    if grid.lattice is not None:  # the cells in B_i, each other camera's term over its rows in B_i
        if np.isfinite(radius[0]):
            win = window(grid.lattice, centre[0] - radius[0], centre[0] + radius[0])
        else:  # B_i not bounded: the whole lattice
            (x0, y0), step, index = grid.lattice
            win = window(grid.lattice, np.array([x0, y0]), np.array([x0, y0]) + step * np.array(index.shape[::-1]))
        lo, hi = _within(states, frames, np.column_stack([np.zeros(len(win.ys)), win.ys]), np.array([1.0, 0.0]))
        inside = (win.xs[None, :] >= lo[0][:, None]) & (win.xs[None, :] <= hi[0][:, None]) & (win.index >= 0)
        S = _sum_by_rows(win.xs, win.ys, lo, hi, states, cam)[inside]
        row, col = np.nonzero(inside)
        dx, dy = win.xs[col] - rho[0], win.ys[row] - rho[1]
        phii = grid.phi[win.index[inside]]
    else:
        rows = grid.near(centre[0] - radius[0], centre[0] + radius[0]) if np.isfinite(radius[0]) else slice(None)
        pts = grid.points[rows]
        keep = in_fov(pts, own[None, :], cam)[:, 0]
        qi, phii = pts[keep], grid.phi[rows][keep]
        S = inverse_f_sum(qi, others, cam)
        dx, dy = qi[:, 0] - rho[0], qi[:, 1] - rho[1]
    r = np.sqrt(dx * dx + dy * dy + rho[2] * rho[2])
    br = r - cam.b_m
    inv_f = 1.0 / (cam.a * br * br)  # 1/f_i, slant range (27)
    h_n = 1.0 / (S + inv_f + 1.0 / cam.w_m2)
    # 2 h^2 phi / (a (b - r)^3) over r, times the cell: the interior term's weight of (q - rho) in (28)
    h_phi = h_n * phii
    w = (-2.0 * grid.cell_area_m2) * h_n * h_phi * inv_f / (br * r)
    dH[:3] += np.array([w @ dx, w @ dy, -rho[2] * w.sum()])
    return Gradient(
        dH_dp=dH,
        local_cost=float(h_phi.sum() * grid.cell_area_m2),
        n_interior=len(phii),
        n_boundary=n_boundary,
    )


def _within(states: FloatArray, frames: FloatArray, p0: FloatArray, d: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Each camera's interval of t in its trapezoid B_j on the lines p0[l] + t d (p0 (L, 2), d (2,)): (lo,
    hi), each (n, L), lo > hi where a line misses it. `in_fov`'s four face tests on the ground, (q - rho_j)
    . R_j^T m_k <= 0 with the point's z = 0, are (q - xy_j) . F_k <= z_j F_2k (F = R_j^T M^T, F_k its
    first two rows' column k), so along a line each is t (d . F_k) <= z_j F_2k - (p0 - xy_j) . F_k: a
    bound on t on the side of d . F_k's sign, or the whole line or none of it where d . F_k = 0."""
    F = frames.transpose(2, 0, 1)  # (4, n, 3): the faces first, so the bounds reduce over the first axis
    slope = (F[:, :, 0] * d[0] + F[:, :, 1] * d[1])[:, :, None]  # (4, n, 1)
    rel = p0[None, :, :] - states[:, None, :2]  # (n, L, 2)
    rhs = (states[:, 2] * F[:, :, 2])[:, :, None] - F[:, :, 0, None] * rel[..., 0] - F[:, :, 1, None] * rel[..., 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        bound = rhs / slope  # (4, n, L)
    hi = np.where(slope > 0.0, bound, np.where((slope == 0.0) & (rhs < 0.0), -np.inf, np.inf)).min(axis=0)
    lo = np.where(slope < 0.0, bound, -np.inf).max(axis=0)
    return lo, hi


def _sum_along(q: FloatArray, along: FloatArray, lo: FloatArray, hi: FloatArray, others: FloatArray,
               cam: PanTiltCamera) -> FloatArray:
    """(len(q),) sum over the cameras j of 1/f(p_j, q) (27) at points q of a line at `along` (increasing),
    camera j's trapezoid holding those with lo[j] <= along <= hi[j] (`_within`)."""
    out = np.zeros(len(q))
    a = np.searchsorted(along, lo, side="left")
    b = np.searchsorted(along, hi, side="right")
    for j in np.flatnonzero((a < b) & ~np.isnan(lo) & ~np.isnan(hi)):  # searchsorted puts NaN past the end
        x, y, z = others[j, :3]
        part = q[a[j]:b[j]]
        out[a[j]:b[j]] += _inverse_f_at(part[:, 0] - x, part[:, 1] - y, z, cam)
    return out


def _sum_by_rows(xs: FloatArray, ys: FloatArray, lo: FloatArray, hi: FloatArray, states: FloatArray,
                 cam: PanTiltCamera) -> FloatArray:
    """(rows, cols) sum over the cameras j >= 1 of 1/f(p_j, q) (27) at the lattice cells (xs, ys), where
    cells outside camera 0's rows (lo[0], hi[0]) may hold anything: each camera evaluated only over the
    block of cells its rows share with camera 0's, its slant range from the x and y parts of the block."""
    out = np.zeros((len(ys), len(xs)))
    if not out.size:  # the window holds no cell (B_i beyond the lattice's rows or columns)
        return out
    both_lo, both_hi = np.maximum(lo[1:], lo[0]), np.minimum(hi[1:], hi[0])
    live = both_lo <= both_hi  # (n - 1, rows): the rows a camera shares with camera 0
    first_row, end_row = np.argmax(live, axis=1), live.shape[1] - np.argmax(live[:, ::-1], axis=1)
    first_col = np.searchsorted(xs, np.where(live, both_lo, np.inf).min(axis=1), side="left")
    end_col = np.searchsorted(xs, np.where(live, both_hi, -np.inf).max(axis=1), side="right")
    root_a_b = math.sqrt(cam.a) * cam.b_m
    for j, r0, r1, c0, c1 in zip(range(1, len(states)), first_row.tolist(), end_row.tolist(), first_col.tolist(),
                                 end_col.tolist()):
        if c0 >= c1:  # no row shared (c0 = len(xs), c1 = 0), or none holds a cell's centre
            continue
        bx, rows_lo, rows_hi = xs[c0:c1], lo[j, r0:r1, None], hi[j, r0:r1, None]
        x, y, z = states[j, :3]
        r = np.sqrt(np.add.outer(cam.a * ((ys[r0:r1] - y) ** 2 + z * z), cam.a * (bx - x) ** 2))  # sqrt(a) r
        r -= root_a_b
        r *= r  # a (r - b)^2 = f (27)
        np.divide(1.0, r, out=r)
        block = out[r0:r1, c0:c1]
        np.add(block, r, out=block, where=(bx >= rows_lo) & (bx <= rows_hi))
    return out
