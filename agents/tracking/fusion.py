"""Fusing another tracker's estimate of the target: covariance intersection.

Trackers that share target estimates over the mesh cannot know how their
errors are correlated (they saw the same target, and each other's estimates
come back to them over several hops). Covariance intersection fuses two
estimates (a, A) and (b, B) of the same quantity as

    P^-1 = w A^-1 + (1 - w) B^-1,    x = P (w A^-1 a + (1 - w) B^-1 b),

with w in [0, 1] chosen to minimize tr P. The result is consistent whatever
the correlation, and fusing an estimate with itself returns it unchanged,
so the same information arriving twice (relayed, or echoed back) is not
counted twice. On the joint robot + target EKF state it is a Kalman update
of the target block with the prior covariance scaled by 1/w and the other
estimate's by 1/(1 - w) (the standard CI form of a partial update).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
OMEGAS = np.linspace(0.01, 0.99, 99)


def covariance_intersection(
    a: FloatArray, A: FloatArray, b: FloatArray, B: FloatArray
) -> tuple[FloatArray, FloatArray, float]:
    """(x, P, w) fusing (a, A) and (b, B) with w minimizing tr P."""
    Ai, Bi = np.linalg.inv(A), np.linalg.inv(B)
    best = None
    for w in OMEGAS:
        P = np.linalg.inv(w * Ai + (1.0 - w) * Bi)
        if best is None or np.trace(P) < best[0]:
            best = (float(np.trace(P)), w, P)
    assert best is not None
    _, w, P = best
    x = P @ (w * Ai @ a + (1.0 - w) * Bi @ b)
    return x, 0.5 * (P + P.T), float(w)


def fuse_target(
    q: FloatArray, P: FloatArray, b: FloatArray, B: FloatArray, block: slice
) -> tuple[FloatArray, FloatArray]:
    """CI of another estimate (b, B) of the state block `block` into a joint
    estimate (q, P): a Kalman update with H selecting the block, the prior
    covariance scaled by 1/w and R = B/(1 - w), w minimizing the fused
    block's trace (the same w as `covariance_intersection` on the block)."""
    _, _, w = covariance_intersection(q[block], P[block, block], b, B)
    n = len(q)
    H = np.zeros((len(b), n))
    H[:, block] = np.eye(len(b))
    Pw = P / w
    S = H @ Pw @ H.T + B / (1.0 - w)
    K = np.linalg.solve(S, H @ Pw).T
    q_new = q + K @ (b - q[block])
    I_KH = np.eye(n) - K @ H
    P_new = I_KH @ Pw @ I_KH.T + K @ (B / (1.0 - w)) @ K.T
    return q_new, 0.5 * (P_new + P_new.T)
