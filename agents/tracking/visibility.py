"""P_d (24)-(25), the probability that the target lies in the FoV, and its
gradient with respect to the robot's pose (30)-(37), for the triangle ABC
the paper approximates the sector by and for the true circular sector.

Both are line integrals over the FoV's boundary, so one quadrature serves:

- P_d. With Sigma = L L^T and y = L^-1 (x - mu) the integral is the
  standard normal's mass over the mapped FoV, and by the divergence theorem
  that mass is the outward flux of F(y) = y (1 - exp(-|y|^2 / 2)) / (2 pi |y|^2)
  (div F = the standard normal density; F is smooth at 0) through the
  mapped boundary.
- dP_d/dp. Reynolds' transport theorem: dP_d/dp = the boundary integral of
  (v_p . n) f(x), f the normalized Gaussian (the printed (34)-(35) drop the
  normalization), v_p the velocity of a boundary point when p changes:
  e_x or e_y for the position, and R(pi/2) (x - x_r) for the heading (a
  rotation about the apex). On the true sector's arc that velocity is
  tangent, so the arc adds nothing to dP_d/dtheta; on the triangle's far
  edge BC it does not vanish (the printed (36) drops it).

Composite Gauss-Legendre on each edge (and on the arc, by angle): each
piece is split into panels no longer than PANEL_SIGMAS of the Gaussian's
smallest standard deviation (at least MIN_PANELS, at most MAX_PANELS), so
the quadrature resolves a narrow Gaussian: against a 16-point, 0.1-sigma
reference, P_d and its gradient agree to 1e-12 for sigma from 0.01 to 1 m,
where a fixed 48 points per edge was off by 1e-2 in P_d and 40 % in the
gradient at sigma = 0.02 m.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
NODES = 8  # Gauss-Legendre points per panel
PANEL_SIGMAS = 2.0  # a panel spans at most this many of the smallest standard deviations
MIN_PANELS, MAX_PANELS = 6, 1024  # per piece; the cap bounds the cost (resolves sigma >= length / 2048)


@lru_cache(maxsize=256)
def _rule(panels: int) -> tuple[FloatArray, FloatArray]:
    """Composite Gauss-Legendre on [0, 1]: `panels` panels of NODES points."""
    x, w = np.polynomial.legendre.leggauss(NODES)
    t = ((np.arange(panels)[:, None] + (x[None, :] + 1.0) / 2.0) / panels).ravel()
    wt = np.tile(w / (2.0 * panels), panels)
    t.flags.writeable = wt.flags.writeable = False  # shared by the cache
    return t, wt


def _panels(length: float, sigma_min: float) -> int:
    """Panels for a piece of `length` [m] and a Gaussian of smallest std dev `sigma_min` [m]."""
    return int(min(max(math.ceil(length / (PANEL_SIGMAS * sigma_min)), MIN_PANELS), MAX_PANELS))


@dataclass(frozen=True)
class Fov:
    """The sensor's sector: aperture alpha [rad] and radius gamma [m];
    `triangle` uses the paper's triangle ABC instead of the arc."""

    alpha: float
    gamma: float
    triangle: bool = False


Piece = tuple[float, Callable[[FloatArray], FloatArray], Callable[[FloatArray], FloatArray]]


def _boundary(q_r: FloatArray, fov: Fov) -> list[Piece]:
    """The boundary, counter-clockwise, as pieces (length [m], point(t),
    outward normal(t)) over t in [0, 1]."""
    xr, th = np.asarray(q_r, float)[:2], float(q_r[2])
    a, g = fov.alpha / 2.0, fov.gamma
    right = xr + g * np.array([math.cos(th - a), math.sin(th - a)])  # C
    left = xr + g * np.array([math.cos(th + a), math.sin(th + a)])  # B

    def segment(p0: FloatArray, p1: FloatArray) -> Piece:
        d = p1 - p0
        length = float(np.hypot(d[0], d[1]))
        n = np.array([d[1], -d[0]]) / length  # outward for a counter-clockwise boundary
        return (length, lambda t: p0[None, :] + np.asarray(t)[:, None] * d[None, :],
                lambda t: np.repeat(n[None, :], len(t), axis=0))

    def arc_dir(t: FloatArray) -> FloatArray:
        phi = th - a + np.asarray(t) * (2.0 * a)
        return np.column_stack([np.cos(phi), np.sin(phi)])

    pieces = [segment(xr, right)]  # A -> C: the right edge (normal n3)
    if fov.triangle:
        pieces.append(segment(right, left))  # C -> B: the far edge (normal n2)
    else:
        pieces.append((2.0 * a * g, lambda t: xr[None, :] + g * arc_dir(t), arc_dir))
    pieces.append(segment(left, xr))  # B -> A: the left edge (normal n1)
    return pieces


def _edges(q_r: FloatArray, fov: Fov, sigma_min: float) -> list[tuple[FloatArray, FloatArray, FloatArray]]:
    """The boundary as (points (m, 2), outward normals (m, 2), line-element
    weights (m,)) per piece, resolved for a Gaussian whose smallest standard
    deviation is `sigma_min` [m]."""
    out = []
    for length, point, normal in _boundary(q_r, fov):
        t, wt = _rule(_panels(length, sigma_min))
        out.append((point(t), normal(t), wt * length))
    return out


def in_fov(points: FloatArray, q_r: FloatArray, fov: Fov, margin: float = 0.0) -> npt.NDArray[np.bool_]:
    """Which of `points` (m, 2) lie in the FoV at pose q_r, deeper than
    `margin` (a fraction of gamma, and of alpha / 2 for the angle)."""
    d = np.asarray(points, float) - np.asarray(q_r, float)[None, :2]
    th, a = float(q_r[2]), fov.alpha / 2.0
    along = d[:, 0] * math.cos(th) + d[:, 1] * math.sin(th)
    across = -d[:, 0] * math.sin(th) + d[:, 1] * math.cos(th)
    a_in, g_in = a * (1.0 - margin), fov.gamma * (1.0 - margin)
    if fov.triangle:  # ABC: inside both edges from the apex, and short of BC
        return (np.abs(np.arctan2(across, along)) <= a_in) & (along <= g_in * math.cos(a))
    return (np.hypot(along, across) <= g_in) & (np.abs(np.arctan2(across, along)) <= a_in)


COVER_MARGIN = 1e-9
SWITCH_SAMPLES = 8  # mask samples per panel: a covered stretch shorter than 1/8 panel can be missed
SWITCH_BISECTIONS = 10  # locates a switch to 1/1024 of a sample interval (1/8192 panel)


def _uncovered_edges(q_r: FloatArray, fov: Fov, sigma_min: float,
                     covered: Callable[[FloatArray], npt.NDArray[np.bool_]]) -> list[tuple[FloatArray, FloatArray,
                                                                                         FloatArray]]:
    """As `_edges`, but only the parts of the boundary outside the covered
    set: where coverage switches along a piece the switch is found by
    bisection and the quadrature split there, so the rule integrates a
    smooth integrand on each side. All pieces are bisected together."""
    x, w = np.polynomial.legendre.leggauss(NODES)
    pieces = _boundary(q_r, fov)
    panels = [_panels(length, sigma_min) for length, _, _ in pieces]

    def covered_at(ts: list[FloatArray]) -> list[npt.NDArray[np.bool_]]:
        """The mask at parameters ts[i] of piece i, in one call of `covered`."""
        pts = np.concatenate([point(t) for (_, point, _), t in zip(pieces, ts)])
        flat = covered(pts)
        return np.split(flat, np.cumsum([len(t) for t in ts])[:-1])

    fine = [np.linspace(0.0, 1.0, n * SWITCH_SAMPLES + 1) for n in panels]
    masks = covered_at(fine)
    ks = [np.flatnonzero(m[1:] != m[:-1]) for m in masks]
    lo = [f[k] for f, k in zip(fine, ks)]
    hi = [f[k + 1] for f, k in zip(fine, ks)]
    lo_mask = [m[k] for m, k in zip(masks, ks)]
    if any(len(k) for k in ks):
        for _ in range(SWITCH_BISECTIONS):
            mid = [0.5 * (a + b) for a, b in zip(lo, hi)]
            same = [m == lm for m, lm in zip(covered_at(mid), lo_mask)]
            lo = [np.where(sm, md, a) for sm, md, a in zip(same, mid, lo)]
            hi = [np.where(sm, b, md) for sm, md, b in zip(same, mid, hi)]
    bounds = [np.unique(np.concatenate([np.linspace(0.0, 1.0, n + 1), 0.5 * (a + b)]))
              for n, a, b in zip(panels, lo, hi)]
    keep = covered_at([0.5 * (b[:-1] + b[1:]) for b in bounds])
    out = []
    for (length, point, normal), b, kept in zip(pieces, bounds, keep):
        a0, a1 = b[:-1][~kept], b[1:][~kept]
        t = (a0[:, None] + (a1 - a0)[:, None] * (x[None, :] + 1.0) / 2.0).ravel()
        wt = ((a1 - a0)[:, None] * w[None, :] / 2.0).ravel()
        out.append((point(t), normal(t), wt * length))
    return out


def _sigma_min(Sigma: FloatArray) -> float:
    """The Gaussian's smallest standard deviation [m]."""
    return math.sqrt(max(float(np.linalg.eigvalsh(np.asarray(Sigma, float))[0]), 1e-300))


def gaussian(x: FloatArray, mu: FloatArray, Sigma: FloatArray) -> FloatArray:
    """The normalized 2-D Gaussian density (25) at points x (m, 2)."""
    return _density(x, mu, np.linalg.inv(Sigma), 2.0 * math.pi * math.sqrt(np.linalg.det(Sigma)))


def _density(x: FloatArray, mu: FloatArray, Si: FloatArray, norm: float) -> FloatArray:
    """`gaussian` with Sigma's inverse and 2 pi sqrt(det Sigma) given (computed once per call of a caller)."""
    d = np.asarray(x, float) - np.asarray(mu, float)
    m = np.einsum("ij,jk,ik->i", d, Si, d)
    return np.exp(-0.5 * m) / norm


def p_detect(q_r: FloatArray, mu: FloatArray, Sigma: FloatArray, fov: Fov) -> float:
    """P_d (24): the mass of N(mu, Sigma) inside the FoV at pose q_r."""
    L = np.linalg.cholesky(np.asarray(Sigma, float))
    Li = np.linalg.inv(L)
    total = 0.0
    for pts, n, w in _edges(q_r, fov, _sigma_min(Sigma)):
        y = (pts - np.asarray(mu, float)) @ Li.T
        r2 = np.sum(y * y, axis=1)
        scale = np.where(r2 > 1e-12, -np.expm1(-0.5 * r2) / np.maximum(r2, 1e-300), 0.5) / (2.0 * math.pi)
        # n ds maps to det(Li) Li^-T n ds (the cofactor of the linear map)
        n_y = n @ (np.linalg.det(Li) * np.linalg.inv(Li))  # rows: (Li^-T n)^T det(Li) = n^T cof(Li)
        total += float(np.sum(scale * np.sum(y * n_y, axis=1) * w))
    return min(max(total, 0.0), 1.0)


def p_detect_gradient(q_r: FloatArray, mu: FloatArray, Sigma: FloatArray, fov: Fov,
                      covering: Sequence[FloatArray] = ()) -> FloatArray:
    """dP_d/d(x_r, y_r, theta_r) by the transport theorem (see the module text).

    With `covering` (teammates' poses, the same FoV), the gradient of the
    team's P_d, the mass over the union of this FoV and theirs: the parts of
    this FoV's boundary inside a teammate's FoV do not move the union's
    boundary, so they drop out of the integral."""
    xr = np.asarray(q_r, float)[:2]
    grad = np.zeros(3)
    reach = 2.0 * fov.gamma  # farther apart, two FoVs cannot overlap
    poses = [c for c in map(lambda c: np.asarray(c, float), covering) if np.hypot(*(c[:2] - xr)) <= reach]
    if poses:
        def covered(pts: FloatArray) -> npt.NDArray[np.bool_]:
            # strictly inside: where the boundaries coincide (a teammate at the
            # same pose) the own boundary still moves the union's
            return np.logical_or.reduce([in_fov(pts, c, fov, COVER_MARGIN) for c in poses])

        pieces = _uncovered_edges(q_r, fov, _sigma_min(Sigma), covered)
    else:
        pieces = _edges(q_r, fov, _sigma_min(Sigma))
    Si, norm = np.linalg.inv(Sigma), 2.0 * math.pi * math.sqrt(np.linalg.det(Sigma))
    for pts, n, w in pieces:
        fw = _density(pts, mu, Si, norm) * w
        grad[0] += float(np.sum(fw * n[:, 0]))
        grad[1] += float(np.sum(fw * n[:, 1]))
        rel = pts - xr
        v_theta = np.column_stack([-rel[:, 1], rel[:, 0]])  # R(pi/2) (x - x_r)
        grad[2] += float(np.sum(fw * np.sum(v_theta * n, axis=1)))
    return grad
