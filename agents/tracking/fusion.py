"""Fusing another tracker's estimate of the target: covariance intersection.

Trackers that share target estimates over the mesh cannot know how their
errors are correlated (they saw the same target, and each other's estimates
come back to them over several hops). Covariance intersection fuses two
estimates (a, A) and (b, B) of the same quantity as

    P^-1 = w A^-1 + (1 - w) B^-1,    x = P (w A^-1 a + (1 - w) B^-1 b),

with w in [0, 1] chosen to minimize tr P. The result is consistent whatever
the correlation, and fusing an estimate with itself returns it unchanged,
so the same information arriving twice (relayed, or echoed back) is not
counted twice.

Not solved yet: how to fuse into the joint robot + target EKF. The textbook
partial CI update (the whole prior scaled by 1/w, the other estimate by
1/(1 - w)) inflates the robot block by 1/w at every fusion, which a tracker
fusing every step cannot afford (tried: the covariance blows up within a
few hundred steps). See docs/notes.md.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
OMEGAS = np.linspace(0.0, 1.0, 101)  # w = 1 keeps the own, w = 0 takes the other: never worse than both


def upper(c: FloatArray) -> list[float]:
    """A symmetric matrix's upper triangle, row by row (how estimates travel)."""
    return [float(v) for v in np.asarray(c)[np.triu_indices(len(c))]]


def from_upper(v: FloatArray, n: int) -> FloatArray:
    """The n x n symmetric matrix whose upper triangle, row by row, is v."""
    c = np.zeros((n, n))
    c[np.triu_indices(n)] = v
    return c + np.triu(c, 1).T


def covariance_intersection(
    a: FloatArray, A: FloatArray, b: FloatArray, B: FloatArray
) -> tuple[FloatArray, FloatArray, float]:
    """(x, P, w) fusing (a, A) and (b, B) with w minimizing tr P."""
    Ai, Bi = np.linalg.inv(A), np.linalg.inv(B)
    Ps = np.linalg.inv(OMEGAS[:, None, None] * Ai + (1.0 - OMEGAS)[:, None, None] * Bi)  # every w at once
    j = int(np.argmin(np.trace(Ps, axis1=1, axis2=2)))
    w, P = float(OMEGAS[j]), Ps[j]
    x = P @ (w * Ai @ a + (1.0 - w) * Bi @ b)
    return x, 0.5 * (P + P.T), w
