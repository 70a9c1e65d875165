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

Gauss-Legendre on each edge (and on the arc, by angle).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
NODES = 48  # Gauss-Legendre points per edge
_X, _W = np.polynomial.legendre.leggauss(NODES)
_T, _WT = (_X + 1.0) / 2.0, _W / 2.0  # on [0, 1]


@dataclass(frozen=True)
class Fov:
    """The sensor's sector: aperture alpha [rad] and radius gamma [m];
    `triangle` uses the paper's triangle ABC instead of the arc."""

    alpha: float
    gamma: float
    triangle: bool = False


def _edges(q_r: FloatArray, fov: Fov) -> list[tuple[FloatArray, FloatArray, FloatArray]]:
    """The boundary, counter-clockwise, as (points (m, 2), outward normals
    (m, 2), line-element weights (m,)) per piece."""
    xr, th = np.asarray(q_r, float)[:2], float(q_r[2])
    a, g = fov.alpha / 2.0, fov.gamma
    right = xr + g * np.array([math.cos(th - a), math.sin(th - a)])  # C
    left = xr + g * np.array([math.cos(th + a), math.sin(th + a)])  # B
    pieces = []

    def segment(p0: FloatArray, p1: FloatArray) -> None:
        d = p1 - p0
        length = float(np.hypot(d[0], d[1]))
        n = np.array([d[1], -d[0]]) / length  # outward for a counter-clockwise boundary
        pts = p0[None, :] + _T[:, None] * d[None, :]
        pieces.append((pts, np.repeat(n[None, :], NODES, axis=0), _WT * length))

    segment(xr, right)  # A -> C: the right edge (normal n3)
    if fov.triangle:
        segment(right, left)  # C -> B: the far edge (normal n2)
    else:
        phi = th - a + _T * (2.0 * a)
        u = np.column_stack([np.cos(phi), np.sin(phi)])
        pieces.append((xr[None, :] + g * u, u, _WT * (2.0 * a) * g))
    segment(left, xr)  # B -> A: the left edge (normal n1)
    return pieces


def gaussian(x: FloatArray, mu: FloatArray, Sigma: FloatArray) -> FloatArray:
    """The normalized 2-D Gaussian density (25) at points x (m, 2)."""
    d = np.asarray(x, float) - np.asarray(mu, float)
    Si = np.linalg.inv(Sigma)
    m = np.einsum("ij,jk,ik->i", d, Si, d)
    return np.exp(-0.5 * m) / (2.0 * math.pi * math.sqrt(np.linalg.det(Sigma)))


def p_detect(q_r: FloatArray, mu: FloatArray, Sigma: FloatArray, fov: Fov) -> float:
    """P_d (24): the mass of N(mu, Sigma) inside the FoV at pose q_r."""
    L = np.linalg.cholesky(np.asarray(Sigma, float))
    Li = np.linalg.inv(L)
    total = 0.0
    for pts, n, w in _edges(q_r, fov):
        y = (pts - np.asarray(mu, float)) @ Li.T
        r2 = np.sum(y * y, axis=1)
        scale = np.where(r2 > 1e-12, -np.expm1(-0.5 * r2) / np.maximum(r2, 1e-300), 0.5) / (2.0 * math.pi)
        # n ds maps to det(Li) Li^-T n ds (the cofactor of the linear map)
        n_y = n @ (np.linalg.det(Li) * np.linalg.inv(Li))  # rows: (Li^-T n)^T det(Li) = n^T cof(Li)
        total += float(np.sum(scale * np.sum(y * n_y, axis=1) * w))
    return min(max(total, 0.0), 1.0)


def p_detect_gradient(q_r: FloatArray, mu: FloatArray, Sigma: FloatArray, fov: Fov) -> FloatArray:
    """dP_d/d(x_r, y_r, theta_r) by the transport theorem (see the module text)."""
    xr = np.asarray(q_r, float)[:2]
    grad = np.zeros(3)
    for pts, n, w in _edges(q_r, fov):
        fw = gaussian(pts, mu, Sigma) * w
        grad[0] += float(np.sum(fw * n[:, 0]))
        grad[1] += float(np.sum(fw * n[:, 1]))
        rel = pts - xr
        v_theta = np.column_stack([-rel[:, 1], rel[:, 0]])  # R(pi/2) (x - x_r)
        grad[2] += float(np.sum(fw * np.sum(v_theta * n, axis=1)))
    return grad
