"""Many independent stereo cameras at once: Freundlich et al. §V's
simulations side by side, each array with a leading axis of runs, so that
numpy's cost per call is paid once for all of them rather than once per run.

The equations are `agent`'s, `nbv`'s, `flow`'s and `kf`'s, step for step:
the KF (6a)-(6e) with (13) at the quantized pixels; the objective's target
(9) or centroid (10); the NBV step (15) by the same 50 Euler substeps of
(16)-(19); the goal (21) with its sign corrected and (23); the flow (24) on
psi (22) plus the barriers (29)-(35) by the same exponential-map steps, a
step that would leave D halved until it does not; the straight and circle
baselines of §V-C. `agent.StereoAgent` stays the reference: the tests hold
this to it run by run (the same poses and estimates to round-off).

A run's targets are a fixed number T of slots (the world's targets), each
with a flag for whether the run has a filter for it yet; where
`StereoAgent` keeps a list of the targets it has seen (in the order it saw
them), this keeps the slots in index order and masks the rest, which
changes sums only in their last bit.

Array names: N runs, T targets; r (N, 3) and R (N, 3, 3) the rig's pose
(world from camera), z (N, T, 9) and U (N, T, 9, 9) the filters.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from camnet.agents.stereo.agent import METHODS, StereoParams
from camnet.agents.stereo.flow import PHI_UNITS, phi_scale
from camnet.agents.stereo.kf import motion
from camnet.agents.stereo.rig import StereoRig

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]
E = np.eye(3)


def transpose(A: FloatArray) -> FloatArray:
    return np.swapaxes(A, -1, -2)


def relative(R: FloatArray, r: FloatArray, X: FloatArray) -> FloatArray:
    """p = R^T (x - r) (30) for every target: R (N, 3, 3), r (N, 3), X (N, T, 3) -> (N, T, 3)."""
    return np.einsum("nji,ntj->nti", R, X - r[:, None, :])


def in_view(rig: StereoRig, P: FloatArray) -> BoolArray:
    """p in S (§V-A), over the last axis of P (`StereoRig.in_view`)."""
    x, y, z = P[..., 0], P[..., 1], P[..., 2]
    return ((z > rig.b * rig.f / rig.w) & (np.abs(x) <= (rig.w * z - rig.b * rig.f) / (2.0 * rig.f))
            & (np.abs(y) <= rig.w * z / (2.0 * rig.f)))


def project(rig: StereoRig, P: FloatArray) -> FloatArray:
    """(20) over the last axis of P: the pixels (x_L, x_R, y)."""
    x, y, z = P[..., 0], P[..., 1], P[..., 2]
    s = rig.f / z
    return np.stack([s * (x + rig.b / 2.0), s * (x - rig.b / 2.0), s * y], axis=-1)


def triangulate(rig: StereoRig, px: FloatArray) -> FloatArray:
    """(1) over the last axis of px."""
    xl, xr, y = px[..., 0], px[..., 1], px[..., 2]
    s = rig.b / (xl - xr)
    return np.stack([s * ((xl + xr) / 2.0), s * y, s * rig.f], axis=-1)


def jacobian(rig: StereoRig, px: FloatArray) -> FloatArray:
    """(11) at pixels px (..., 3) -> (..., 3, 3)."""
    xl, xr, y = px[..., 0], px[..., 1], px[..., 2]
    d = xl - xr
    s = rig.b / d**2
    zero = np.zeros_like(d)
    return s[..., None, None] * np.stack([np.stack([-xr, xl, zero], -1), np.stack([-y, y, d], -1),
                                          np.stack([-rig.f + zero, rig.f + zero, zero], -1)], -2)


def covariance(R: FloatArray, J: FloatArray, Q: FloatArray) -> FloatArray:
    """(13): Sigma = R J Q J^T R^T, symmetrized (`StereoRig.covariance`)."""
    S = R @ J @ Q @ transpose(J) @ transpose(R)
    return 0.5 * (S + transpose(S))


def look_at(r: FloatArray, c: FloatArray) -> FloatArray:
    """`agent.look_at` for each row of r (N, 3) toward c (N, 3)."""
    z = c - r
    z = z / np.linalg.norm(z, axis=-1, keepdims=True)
    down = np.array([0.0, 0.0, -1.0])
    y = down - (z @ down)[:, None] * z
    up = np.linalg.norm(y, axis=-1) < 1e-9  # looking straight up or down
    if up.any():
        y[up] = np.array([1.0, 0.0, 0.0]) - z[up, :1] * z[up]
    y = y / np.linalg.norm(y, axis=-1, keepdims=True)
    return np.stack([np.cross(y, z), y, z], axis=-1)


_SKEW = np.zeros((3, 9))  # skew(w).ravel() = w @ _SKEW
_SKEW[0, [7, 5]], _SKEW[1, [2, 6]], _SKEW[2, [3, 1]] = (1.0, -1.0), (1.0, -1.0), (1.0, -1.0)


def skew(w: FloatArray) -> FloatArray:
    """The skew-symmetric matrices of vectors w (M, 3): skew(w) x = w x x."""
    return (w @ _SKEW).reshape(-1, 3, 3)


def _sq(v: FloatArray) -> FloatArray:
    """|v|^2 of each row of v (M, 3) (quicker than a reduction over an axis of 3)."""
    return v[:, 0] * v[:, 0] + v[:, 1] * v[:, 1] + v[:, 2] * v[:, 2]


def expm_skew(w: FloatArray) -> FloatArray:
    """exp(skew(w)) for vectors w (M, 3) (Rodrigues, as `flow.expm_so3`):
    I + (sin t / t) W + ((1 - cos t) / t^2) W^2, t = |w|, W^2 = w w^T - t^2 I."""
    t2 = _sq(w)
    t = np.sqrt(t2)
    small = t < 1e-12
    if small.any():  # exp ~ I + W + W^2 / 2
        ts = np.where(small, 1.0, t)
        a = np.where(small, 1.0, np.sin(ts) / ts)
        b = np.where(small, 0.5, (1.0 - np.cos(ts)) / (ts * ts))
    else:
        a, b = np.sin(t) / t, (1.0 - np.cos(t)) / t2
    return (E * (1.0 - b * t2)[:, None, None] + skew(w * a[:, None])
            + (b[:, None] * w)[:, :, None] * w[:, None, :])


class _Barrier:
    """(29)-(35) for M flows, each over its guarded targets xs (M, T, 3):
    the poses' relative target positions P = R^T (x - r) and phis, whether
    a pose is in D, and the penalty's gradients. In phi's form
    (alpha z + beta)^2 - gamma: alpha = (w / 2f, w / 2f, 1), beta = (-b / 2, 0, 0),
    gamma = (x^2, y^2, (b f / w)^2)."""

    def __init__(self, rig: StereoRig, rho: float, xs: FloatArray, guarded: BoolArray, units: str = "b2") -> None:
        b, f, w = rig.b, rig.f, rig.w
        if units not in PHI_UNITS:
            raise ValueError(f"unknown phi units {units!r}: one of {', '.join(PHI_UNITS)}")
        self.rig, self.units = rig, units
        self.xs, self.guarded, self.all_guarded = xs, guarded, bool(guarded.all())
        self.alpha, self.beta = np.array([w / (2 * f), w / (2 * f), 1.0]), np.array([-b / 2, 0.0, 0.0])
        self.gamma_mask, self.gamma_add = np.array([1.0, 1.0, 0.0]), np.array([0.0, 0.0, (b * f / w) ** 2])
        self.z_min = b * f / w
        k = rho / np.maximum(guarded.sum(axis=-1), 1)  # rho / n
        self.minus_k, self.half_k = -k[:, None], (0.5 * k)[:, None]
        # -2 g'(phi) = 2 / phi^2 where guarded, else no term
        self.two = np.where(guarded, 2.0, 0.0)[..., None]
        self.unguarded = ~guarded[..., None]

    def at(self, r: FloatArray, R: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, BoolArray]:
        """At poses (r, R): P, the phis (1 where not guarded), alpha z + beta,
        and whether every guarded target is strictly in S (`flow.Barriers.feasible`:
        the squared (29c) also admits points behind, hence z > b f / w)."""
        P = (self.xs - r[:, None, :]) @ R  # rows p_i = R^T (x_i - r)
        z = P[..., 2:3]
        lin = z * self.alpha + self.beta
        ph = lin * lin - (P * P * self.gamma_mask + self.gamma_add)
        if self.units != "b2":
            ph = ph * phi_scale(self.rig, self.units, z)[0]
        front = z[..., 0] > self.z_min
        if not self.all_guarded:
            ph = np.where(self.unguarded, 1.0, ph)
            front |= ~self.guarded
        return P, ph, lin, np.logical_and.reduce(ph > 0, (1, 2)) & np.logical_and.reduce(front, -1)

    def gradients(self, R: FloatArray, P: FloatArray, ph: FloatArray, lin: FloatArray
                  ) -> tuple[FloatArray, FloatArray]:
        """(32)-(35): with c_i = sum_j g'(phi_ij) d phi_ij / d p_i (33),
        g'(a) = -1 / a^2, d phi_1 / dx = -2x, d phi_2 / dy = -2y and
        d phi_j / dz = 2 alpha_j (alpha_j z + beta_j): grad_r = -(rho / n) R
        sum c_i, and grad_R = (rho / n) sum (p_i c_i^T - c_i p_i^T) / 2 =
        skew(w) with w = (rho / 2n) sum c_i x p_i, returned as w."""
        m = self.two / (ph * ph)  # -2 g'(phi)
        C = np.empty(P.shape)
        if self.units == "b2":
            C[..., :2] = m[..., :2] * P[..., :2]
            ml = m * lin
            C[..., 2] = -(ml[..., 0] * self.alpha[0] + ml[..., 1] * self.alpha[1] + ml[..., 2])  # alpha_3 = 1
        else:  # phi scaled by s(z), ds/dz = -2 s / z (flow.phi_scale): d(s phi)/dz = s dphi/dz - 2 s phi / z
            z = P[..., 2:3]
            sc = phi_scale(self.rig, self.units, z)[0]
            C[..., :2] = m[..., :2] * sc * P[..., :2]
            C[..., 2] = -np.add.reduce(m * (sc * self.alpha * lin - ph / z), -1)
        g_r = (R @ np.add.reduce(C, 1)[..., None])[..., 0] * self.minus_k
        PC = (P.transpose(0, 2, 1) @ C).reshape(-1, 9)  # sum p_i c_i^T: its skew part is skew(sum c_i x p_i)
        return g_r, (PC[:, [7, 2, 3]] - PC[:, [5, 6, 1]]) * self.half_k


def realize(rig: StereoRig, rho: float, r: FloatArray, R: FloatArray, r_star: FloatArray, z_hat: FloatArray,
            xs: FloatArray, guarded: BoolArray, max_travel: float, *, dt: float, max_steps: int,
            tol: float = 1e-10, on_ground: bool = False, phi_units: str = "b2") -> tuple[FloatArray, FloatArray]:
    """`flow.realize` for M flows at once: (24) on psi plus the barriers of
    each run's guarded targets xs (M, T, 3), each flow ending on its own
    (psi below tol, the travel used up, or no step that keeps its targets in view).
    The SO(3) gradients are skew-symmetric, kept as their vectors: (25) is
    a v^T - v a^T = skew(v x a) with a = R^T z_hat, v = a - e3, that is skew(a x e3)."""
    M = len(r)
    barrier = _Barrier(rig, rho, xs, guarded, phi_units)
    r, R = r.copy(), R.copy()
    P, ph, lin, _ = barrier.at(r, R)
    zc = z_hat[:, :, None]
    travelled = np.zeros(M)
    running = np.ones(M, bool)
    for _ in range(max_steps):
        a = (R.transpose(0, 2, 1) @ zc)[..., 0]  # R^T z_hat (= (z_hat^T R)^T)
        v = a - E[2]
        d = r - r_star
        running &= (_sq(d) + _sq(v) >= tol) & (travelled < max_travel - 1e-12)
        if not running.any():
            break
        b_r, b_w = barrier.gradients(R, P, ph, lin)
        g_r = 2.0 * d + b_r  # (26) corrected, plus (35)
        g_w = b_w  # (34), plus (25) as a x e3 = (a_y, -a_x, 0)
        g_w[:, 0] += a[:, 1]
        g_w[:, 1] -= a[:, 0]
        if on_ground:  # flow.planar: no vertical motion, turning about the world's vertical only
            u = R[:, 2, :]  # R^T e3
            g_r = g_r * np.array([1.0, 1.0, 0.0])
            g_w = u * (np.add.reduce(g_w * u, -1) / np.add.reduce(u * u, -1))[:, None]
        h: float | FloatArray = dt if running.all() else np.where(running, dt, 0.0)
        while True:  # a step that would leave D (28) is halved until it does not
            hv = h if isinstance(h, float) else h[:, None]
            step = g_r * -hv
            n = np.sqrt(_sq(step))
            over = (travelled + n > max_travel) & (n > 0)  # n = 0: a flow that has stopped
            if over.any():
                step[over] *= ((max_travel - travelled[over]) / n[over])[:, None]
                n = np.where(over, max_travel - travelled, n)
            r1 = r + step
            R1 = R @ expm_skew(g_w * -hv)
            P1, ph1, lin1, ok = barrier.at(r1, R1)
            bad = running & ~ok
            if not bad.any():
                break
            h = np.where(running, h, 0.0) if isinstance(h, float) else h
            h[bad] /= 2.0
            stuck = bad & (h < 1e-12)  # no step keeps every target in view: stay
            running &= ~stuck
            h[stuck] = 0.0
        if running.all():
            travelled += n  # the step's length
            r, R, P, ph, lin = r1, R1, P1, ph1, lin1
        else:
            m = running
            travelled[m] += n[m]
            r[m], R[m], P[m], ph[m], lin[m] = r1[m], R1[m], P1[m], ph1[m], lin1[m]
    return r, R


def nbv_step(rig: StereoRig, R: FloatArray, Q: FloatArray, prior: FloatArray, p0: FloatArray, K: FloatArray,
             max_travel: float, substeps: int = 50) -> FloatArray:
    """(15) for M potentials (`nbv.nbv_step`): equal Euler substeps along
    -K grad h, the gradient (16) with (18)-(19) as `nbv.NbvPotential.gradient`
    has it, worked in the camera frame. With S = J Q J^T (Sigma = R S R^T),
    P = R^T (H U H^T) R and Xi_c = R^T Xi R = (P^-1 + S^-1)^-1, the matrix
    G = S^-1 Xi_c^2 S^-1 (= R^T Sigma^-1 Xi^2 Sigma^-1 R) is A A^T with
    A = S^-1 Xi_c = (S + P)^-1 P; dh/d[p]_j = tr(G (N_j + N_j^T)) = 2 sum(G o N_j)
    with N_j = dJ_j Q J^T. J = c z B with c = 1 / (f b) and B = (-(x - b/2),
    x + b/2, 0; -y, y, b; -z, z, 0): dJ_x and dJ_y are c z (-1, 1, 0) in row
    0 and in row 1, so N_x and N_y are the row l = c z (-1, 1, 0) Q J^T in
    row 0 and row 1; dJ_z = J / z + c (0; 0; (-z, z, 0)), so N_z = S / z plus
    l in row 2."""
    b, c = rig.b, 1.0 / (rig.f * rig.b)
    p = p0.copy()
    ds = max_travel / substeps
    going = np.ones(len(p), bool)
    P = R.transpose(0, 2, 1) @ prior @ R
    B = np.zeros((len(p), 3, 3))
    B[:, 1, 2] = b
    for _ in range(substeps):
        x, y, z = p[:, 0], p[:, 1], p[:, 2]
        B[:, 0, 0], B[:, 0, 1] = -(x - b / 2.0), x + b / 2.0
        B[:, 1, 0], B[:, 1, 1] = -y, y
        B[:, 2, 0], B[:, 2, 1] = -z, z
        cz = (c * z)[:, None, None]
        J = cz * B
        L = Q @ J.transpose(0, 2, 1)  # Q J^T
        S = J @ L
        A = np.linalg.solve(S + P, P)
        G = A @ A.transpose(0, 2, 1)
        dL = cz[:, 0] * (L[:, 1, :] - L[:, 0, :])  # (-1, 1, 0) Q J^T, times c z
        g = (G @ dL[:, :, None])[..., 0]
        g[:, 2] += np.add.reduce((G * S).reshape(-1, 9), -1) / z
        v = g * (-2.0 * K)
        n = np.sqrt(v[:, 0] * v[:, 0] + v[:, 1] * v[:, 1] + v[:, 2] * v[:, 2])
        going &= n >= 1e-300
        if not going.all():
            if not going.any():
                break
            v[~going] = 0.0
            n[~going] = 1.0
        p = p + (ds / n)[:, None] * v
    return p


@dataclass
class Cameras:
    """N stereo cameras, each with its method (one of `agent.METHODS`), its
    pose and one filter slot per target; `schedule` (N, moves) the
    baselines' travel per move (§V-C), NaN where the bound applies."""

    p: StereoParams
    methods: npt.NDArray[np.str_]
    r: FloatArray
    R: FloatArray
    z: FloatArray
    U: FloatArray
    known: BoolArray
    schedule: FloatArray
    stopped: BoolArray
    moves: npt.NDArray[np.int64]
    rig: StereoRig = field(init=False)
    Q: FloatArray = field(init=False)  # the pixel covariance of (13)
    Phi: FloatArray = field(init=False)
    W: FloatArray = field(init=False)

    def __post_init__(self) -> None:
        self.rig, self.Q = self.p.rig(), self.p.q()
        self.Phi, self.W = motion(self.p.model, self.p.dt)  # (5), (7)

    @classmethod
    def create(cls, p: StereoParams, methods: list[str], looks: FloatArray, n_targets: int,
               schedules: list[list[float] | None] | None = None) -> Cameras:
        """At p.start, looking at `looks` (N, 3): `StereoAgent.create` for each."""
        bad = sorted(set(methods) - set(METHODS))
        if bad:
            raise ValueError(f"unknown method(s) {bad}: the batch runs {', '.join(METHODS)}")
        N = len(methods)
        r = np.tile(np.array(p.start, float), (N, 1))
        longest = max((len(s) for s in schedules or [] if s), default=0)
        schedule = np.full((N, longest), np.nan)
        for i, s in enumerate(schedules or []):
            if s:
                schedule[i, :len(s)] = s
        return cls(p, np.array(methods), r, look_at(r, np.asarray(looks, float)), np.zeros((N, n_targets, 9)),
                   np.zeros((N, n_targets, 9, 9)), np.zeros((N, n_targets), bool), schedule, np.zeros(N, bool),
                   np.zeros(N, np.int64))

    def observe(self, px: FloatArray, seen: BoolArray) -> None:
        """An image pair per camera: the pixels px (N, T, 3) of the targets
        `seen` triangulated (1) and fused (6c)-(6e), or a filter started;
        no disparity left after rounding: not fused (`StereoAgent.observe`)."""
        p = self.p
        rig, Q = self.rig, self.Q
        use = seen & (px[..., 0] - px[..., 1] > 0)
        if not use.any():
            return
        n_i, t_i = np.nonzero(use)
        pxu = px[n_i, t_i]
        Rn = self.R[n_i]
        x = np.einsum("mij,mj->mi", Rn, triangulate(rig, pxu)) + self.r[n_i]
        Sigma = covariance(Rn, jacobian(rig, pxu), Q)
        new = ~self.known[n_i, t_i]
        if new.any():  # TargetKF.start
            a, b = n_i[new], t_i[new]
            z0 = np.zeros((len(a), 9))
            z0[:, :3] = x[new]
            U0 = np.zeros((len(a), 9, 9))
            U0[:, :3, :3] = Sigma[new]
            if p.model != "static":
                U0[:, 3:6, 3:6] = p.sigma_v**2 * E
                U0[:, 6:, 6:] = p.sigma_a**2 * E
            self.z[a, b], self.U[a, b] = z0, U0
            self.known[a, b] = True
        old = ~new
        if old.any():  # TargetKF.update
            a, b = n_i[old], t_i[old]
            z, U = self.z[a, b], self.U[a, b]
            S = U[:, :3, :3] + Sigma[old]
            K = transpose(np.linalg.solve(S, U[:, :3, :]))  # U H^T S^-1
            z = z + np.einsum("mij,mj->mi", K, x[old] - z[:, :3])
            U = U - K @ U[:, :3, :]
            self.z[a, b], self.U[a, b] = z, 0.5 * (U + transpose(U))

    def predict(self) -> None:
        """(6a)-(6b) for every filter."""
        Phi = self.Phi
        self.z = np.einsum("ij,ntj->nti", Phi, self.z)
        U = Phi @ self.U @ Phi.T + self.W
        self.U = 0.5 * (U + transpose(U))

    def travel(self) -> FloatArray:
        """Each camera's length of this move (`StereoAgent.travel`)."""
        out = np.full(len(self.r), self.p.travel)
        has = self.moves < self.schedule.shape[1]
        if has.any():
            s = self.schedule[np.flatnonzero(has), self.moves[has]]
            out[np.flatnonzero(has)[~np.isnan(s)]] = s[~np.isnan(s)]
        return out

    def next_pose(self) -> None:
        """Predict every filter and move each camera by its method (`StereoAgent.next_pose`)."""
        self.predict()
        xs, covs = self.z[..., :3], self.U[..., :3, :3]
        some = self.known.any(axis=-1)  # a camera that has no filter yet does not move
        travel = self.travel()
        for methods, move in ((("supremum", "centroid"), self._nbv), (("straight",), self._straight),
                              (("circle",), self._circle)):
            i = np.flatnonzero(np.isin(self.methods, methods) & some)
            if len(i):
                move(i, xs[i], covs[i], travel[i])
        self.moves[some] += 1

    def _centroids(self, i: npt.NDArray[np.int64], xs: FloatArray, covs: FloatArray) -> tuple[FloatArray, FloatArray]:
        """(10): the mean of each camera's known targets' estimates and covariances."""
        w = self.known[i]
        return self._means(i, xs), (covs * w[..., None, None]).sum(axis=1) / w.sum(axis=-1)[:, None, None]

    def _means(self, i: npt.NDArray[np.int64], xs: FloatArray) -> FloatArray:
        """The mean of each camera's known targets' estimates (the baselines' centroid)."""
        w = self.known[i]
        return (xs * w[..., None]).sum(axis=1) / w.sum(axis=-1)[:, None]

    def _nbv(self, i: npt.NDArray[np.int64], xs: FloatArray, covs: FloatArray, travel: FloatArray) -> None:
        """Algorithm 1: the objective's target, the NBV step (15), the goal (21)-(23) and the flow (24)."""
        p, rig = self.p, self.rig
        r, R = self.r[i], self.R[i]
        x_o, prior = self._centroids(i, xs, covs)  # (10)
        sup = self.methods[i] == "supremum"
        if sup.any():  # (9): the known target whose predicted covariance has the largest trace
            tr = np.where(self.known[i[sup]], np.trace(covs[sup], axis1=-2, axis2=-1), -np.inf)
            o = np.argmax(tr, axis=-1)
            x_o[sup], prior[sup] = xs[sup][np.arange(len(o)), o], covs[sup][np.arange(len(o)), o]
        p0 = np.einsum("nji,nj->ni", R, x_o - r)
        dp = nbv_step(rig, R, self.Q, prior, p0, np.array(p.K, float), p.travel) - p0
        if p.on_ground:  # keep the camera's height: the world displacement -R dp made horizontal
            dr = -np.einsum("nij,nj->ni", R, dp)
            dr[:, 2] = 0.0
            dp = -np.einsum("nji,nj->ni", R, dr)
        r_star = r - np.einsum("nij,nj->ni", R, dp)  # (21), corrected
        d = x_o - r_star
        z_hat = d / np.linalg.norm(d, axis=-1, keepdims=True)  # (23)
        guarded = self.known[i] & in_view(rig, relative(R, r, xs))  # the estimates now in S
        self.r[i], self.R[i] = realize(rig, p.rho, r, R, r_star, z_hat, xs, guarded, p.travel, dt=p.flow_dt,
                                       max_steps=p.flow_steps, on_ground=p.on_ground, phi_units=p.phi_units)

    def _straight(self, i: npt.NDArray[np.int64], xs: FloatArray, covs: FloatArray, travel: FloatArray) -> None:
        """Toward the estimated centroid, looking at it, until a step would
        put an estimated target out of the image; then it stays."""
        going = ~self.stopped[i]
        i, xs, covs, travel = i[going], xs[going], covs[going], travel[going]
        if not len(i):
            return
        c = self._means(i, xs)
        d = c - self.r[i]
        r1 = self.r[i] + travel[:, None] * d / np.linalg.norm(d, axis=-1, keepdims=True)
        R1 = look_at(r1, c)
        ok = np.all(in_view(self.rig, relative(R1, r1, xs)) | ~self.known[i], axis=-1)
        self.r[i[ok]], self.R[i[ok]] = r1[ok], R1[ok]
        self.stopped[i[~ok]] = True

    def _circle(self, i: npt.NDArray[np.int64], xs: FloatArray, covs: FloatArray, travel: FloatArray) -> None:
        """Round the estimated centroid in the horizontal plane at the
        current distance, counter-clockwise, looking at it."""
        c = self._means(i, xs)
        d = self.r[i] - c
        rad = np.hypot(d[:, 0], d[:, 1])
        a = np.arctan2(d[:, 1], d[:, 0]) + travel / rad
        r = np.column_stack([c[:, 0] + rad * np.cos(a), c[:, 1] + rad * np.sin(a), self.r[i, 2]])
        self.r[i], self.R[i] = r, look_at(r, c)

