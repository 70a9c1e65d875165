"""Realizing the next best view in SE(3), Freundlich et al. §IV and §V-A:
the goal (21)-(23), the potential psi (22) with its gradients (25)-(26),
the FoV barriers (29)-(35), and the gradient flow (24) integrated on SO(3)
by the exponential map, so R stays a rotation (Lemma IV.1) to round-off.

Erratum (derived, and checked by `tests/unit/test_stereo.py`): p = R^T (x - r)
(30), so a change dp of the relative position at fixed R needs dr = -R dp;
(21) and (26) print +. The goal here is r* = r(t_{k-1}) - R(t_{k-1})
(p_k - p_{k-1}).

SO(3) gradients are the skew-symmetric matrices G with
d/de f(R expm(e Omega)) = tr(G^T Omega) for every skew Omega.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from camnet.agents.stereo.rig import StereoRig

FloatArray = npt.NDArray[np.float64]
E = np.eye(3)


def skew(a: FloatArray) -> FloatArray:
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


def expm_so3(Om: FloatArray) -> FloatArray:
    """exp of a skew-symmetric 3 x 3 (Rodrigues)."""
    w = np.array([Om[2, 1], Om[0, 2], Om[1, 0]])
    th = float(np.linalg.norm(w))
    if th < 1e-12:
        return E + Om + 0.5 * Om @ Om
    return E + (np.sin(th) / th) * Om + ((1.0 - np.cos(th)) / th**2) * Om @ Om


def goal(r_prev: FloatArray, R_prev: FloatArray, dp: FloatArray, x_o: FloatArray) -> tuple[FloatArray, FloatArray]:
    """(21) corrected, and (23): the goal position r* and the unit vector
    z_hat from it to the target estimate x_o."""
    r_star = np.asarray(r_prev, float) - np.asarray(R_prev, float) @ np.asarray(dp, float)
    d = np.asarray(x_o, float) - r_star
    return r_star, d / np.linalg.norm(d)


def psi(r: FloatArray, R: FloatArray, r_star: FloatArray, z_hat: FloatArray) -> float:
    """(22): ||r - r*||^2 + ||R^T z_hat - e3||^2."""
    return float(np.sum((r - r_star) ** 2) + np.sum((R.T @ z_hat - E[2]) ** 2))


def psi_gradients(r: FloatArray, R: FloatArray, r_star: FloatArray, z_hat: FloatArray) -> tuple[FloatArray, FloatArray]:
    """(26) (corrected goal) and (25): grad_r psi = 2 (r - r*), and
    grad_R psi = R^T z (R^T z - e3)^T - (R^T z - e3) z^T R."""
    v = R.T @ z_hat - E[2]
    return 2.0 * (r - r_star), np.outer(R.T @ z_hat, v) - np.outer(v, z_hat @ R)


PHI_UNITS = ("b2", "px2", "range")


def phi_scale(rig: StereoRig, units: str, z: FloatArray) -> tuple[FloatArray | float, FloatArray | float]:
    """The factor s(z) that puts (29)'s phi in `units`, and ds/dz: "b2" as
    printed (lengths squared, s = 1); "px2" the image's margins in pixels
    squared (s = (f / z)^2: phi_1 (f / z)^2 = (w/2 - f b / 2z)^2 - (f x / z)^2, the
    room left between the rig's outer image edge and the target's pixel);
    "range" divided by z^2 (dimensionless: the margins as tangents of angles)."""
    if units == "b2":
        return 1.0, 0.0
    if units == "px2":
        s = (rig.f / z) ** 2
    elif units == "range":
        s = 1.0 / z**2
    else:
        raise ValueError(f"unknown phi units {units!r}: one of {', '.join(PHI_UNITS)}")
    return s, -2.0 * s / z


@dataclass(frozen=True)
class Barriers:
    """(29)-(35): phi_i1 = ((w z - b f) / (2 f))^2 - x^2, phi_i2 = (w z / (2 f))^2 - y^2,
    phi_i3 = z^2 - (b f / w)^2 for each target estimate x_i at p_i = R^T (x_i - r),
    the penalty (rho / n) sum g(phi) with g(a) = 1 / a. `units`: phi as
    printed, in b^2 ("b2"), or scaled by `phi_scale` (not printed: which
    unit rho = 100 of §V is meant in)."""

    rig: StereoRig
    rho: float
    units: str = "b2"

    def _raw(self, p: FloatArray) -> FloatArray:
        """(29) as printed, in b^2, over the last axis of p."""
        x, y, z = p[..., 0], p[..., 1], p[..., 2]
        b, f, w = self.rig.b, self.rig.f, self.rig.w
        return np.stack([((w * z - b * f) / (2 * f)) ** 2 - x**2, (w * z / (2 * f)) ** 2 - y**2,
                         z**2 - (b * f / w) ** 2], axis=-1)

    def phis(self, p: FloatArray) -> FloatArray:
        """(29) at relative positions p (3,) or (n, 3), in `units`: the last axis is phi_1..3."""
        p = np.asarray(p, float)
        if self.units == "b2":
            return self._raw(p)
        return self._raw(p) * np.asarray(phi_scale(self.rig, self.units, p[..., 2])[0])[..., None]

    def dphi_dp(self, p: FloatArray) -> FloatArray:
        """(33): d phi_ij / d(x, y, z), shape (..., 3 phis, 3 coordinates)
        (scaled: s dphi/dp + phi ds/dp, s a function of z alone)."""
        p = np.asarray(p, float)
        x, y, z = p[..., 0], p[..., 1], p[..., 2]
        b, f, w = self.rig.b, self.rig.f, self.rig.w
        a = (w * z - b * f) / (2 * f)
        out = np.zeros(p.shape[:-1] + (3, 3))
        out[..., 0, 0], out[..., 0, 2] = -2 * x, a * w / f
        out[..., 1, 1], out[..., 1, 2] = -2 * y, w**2 * z / (2 * f**2)
        out[..., 2, 2] = 2 * z
        if self.units == "b2":
            return out
        s, ds = (np.asarray(v)[..., None] for v in phi_scale(self.rig, self.units, z))
        out = out * s[..., None]
        out[..., 2] += self._raw(p) * ds
        return out

    def value(self, r: FloatArray, R: FloatArray, xs: FloatArray) -> float:
        n = max(len(xs), 1)
        return float(self.rho / n * np.sum(1.0 / self.phis((np.asarray(xs) - r) @ R)))

    def gradients(self, r: FloatArray, R: FloatArray, xs: FloatArray) -> tuple[FloatArray, FloatArray]:
        """(32)-(35): the penalty's gradients in r and on SO(3). With p_i =
        R^T (x_i - r) and c_i = d penalty_i / d p_i: grad_r = -(rho / n) R
        sum c_i (35), grad_R = (rho / n) sum (p_i c_i^T - c_i p_i^T) / 2 (34)."""
        if len(xs) == 0:
            return np.zeros(3), np.zeros((3, 3))
        P = (np.asarray(xs, float) - r) @ R  # rows p_i
        return self._gradients(R, P, self.phis(P), len(xs))

    def _gradients(self, R: FloatArray, P: FloatArray, phis: FloatArray, n: int) -> tuple[FloatArray, FloatArray]:
        """`gradients` from the targets' relative positions P and their phis (as `realize` has them)."""
        gp = -1.0 / phis**2  # g'(phi) = -1 / phi^2
        C = np.einsum("ij,ijk->ik", gp, self.dphi_dp(P))  # rows c_i
        k = self.rho / n
        return -k * R @ C.sum(axis=0), 0.5 * k * (P.T @ C - C.T @ P)

    def feasible(self, r: FloatArray, R: FloatArray, xs: FloatArray) -> bool:
        """Every target strictly in S: all phi > 0 and in front (the squared
        (29c) also admits points behind the camera)."""
        P = (np.asarray(xs, float) - r) @ R
        return self._feasible(P, self.phis(P))

    def _feasible(self, P: FloatArray, phis: FloatArray) -> bool:
        return bool(np.all(phis > 0) and np.all(P[:, 2] > self.rig.b * self.rig.f / self.rig.w))


def planar(g_r: FloatArray, g_R: FloatArray, R: FloatArray) -> tuple[FloatArray, FloatArray]:
    """The gradients restricted to a ground robot with a camera turning about
    the world's vertical (§VI's rig; not printed how): the vertical part of
    grad_r dropped, grad_R projected onto rotations about R^T e3."""
    S = skew(R.T @ E[2])
    return np.array([g_r[0], g_r[1], 0.0]), (np.trace(g_R.T @ S) / np.trace(S.T @ S)) * S


def realize(r: FloatArray, R: FloatArray, r_star: FloatArray, z_hat: FloatArray, barriers: Barriers,
            xs: FloatArray, max_travel: float, *, dt: float = 0.01, max_steps: int = 2000,
            tol: float = 1e-10, on_ground: bool = False) -> tuple[FloatArray, FloatArray]:
    """(24) on psi_hat = psi + barriers (31): r' = -grad_r, R' = -R grad_R,
    by steps R <- R expm(-dt grad_R) (each exactly a rotation), until psi
    falls below `tol` or the camera has travelled `max_travel`. A step that
    would leave D (28) is halved until it does not. `on_ground`: the flow
    restricted by `planar`."""
    r, R = np.asarray(r, float).copy(), np.asarray(R, float).copy()
    xs = np.asarray(xs, float)
    travelled = 0.0
    # each pose's relative target positions and phis serve its feasibility check and the next step's
    # barrier gradients (computed once: the same numbers as computing them twice)
    P = (xs - r) @ R
    ph = barriers.phis(P)
    for _ in range(max_steps):
        a = R.T @ z_hat
        if float(np.sum((r - r_star) ** 2) + np.sum((a - E[2]) ** 2)) < tol or travelled >= max_travel - 1e-12:
            break  # psi (22) below tol
        v = a - E[2]
        g_r, g_R = 2.0 * (r - r_star), np.outer(a, v) - np.outer(v, z_hat @ R)  # psi_gradients
        b_r, b_R = barriers._gradients(R, P, ph, len(xs)) if len(xs) else (np.zeros(3), np.zeros((3, 3)))
        g_r, g_R = g_r + b_r, g_R + b_R
        if on_ground:
            g_r, g_R = planar(g_r, g_R, R)
        h = dt
        while True:
            step_r = -h * g_r
            n = float(np.linalg.norm(step_r))
            if travelled + n > max_travel:
                step_r *= (max_travel - travelled) / n
            r1, R1 = r + step_r, R @ expm_so3(-h * g_R)
            P1 = (xs - r1) @ R1
            ph1 = barriers.phis(P1)
            if barriers._feasible(P1, ph1):
                break
            h /= 2.0
            if h < 1e-12:
                return r, R  # no step keeps every target in view: stay
        travelled += float(np.linalg.norm(r1 - r))
        r, R, P, ph = r1, R1, P1, ph1
    return r, R
