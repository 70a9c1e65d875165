"""Several stereo cameras (the paper's future work, "using multiple
observers"): fusing a teammate's estimate of a target into the own filter
by covariance intersection.

The cameras' errors are correlated in ways neither knows (they image the
same targets, and estimates travel back and forth), so each fuses a
teammate's (z_b, U_b) into its own (z_a, U_a) by covariance intersection,
U^-1 = w U_a^-1 + (1 - w) U_b^-1, z = U (w U_a^-1 z_a + (1 - w) U_b^-1 z_b),
w minimizing tr U: consistent whatever the correlation, and an estimate
fused with itself comes back unchanged, so the same information arriving
twice (relayed, or echoed back after the teammate fused ours) is not counted
twice. With the static model the velocity and acceleration blocks are zero
(known, not estimated), so only the position block is fused.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from agents.stereo.kf import TargetKF
from agents.tracking.fusion import covariance_intersection

FloatArray = npt.NDArray[np.float64]


def fuse_teammate(kf: TargetKF, z_b: FloatArray, U_b: FloatArray) -> float:
    """Covariance intersection of a teammate's estimate into `kf`, over the
    blocks the filter estimates; returns the weight w of the own estimate."""
    n = 3 if not np.any(kf.U[3:, 3:]) else 9
    z, U, w = covariance_intersection(kf.z[:n], kf.U[:n, :n], np.asarray(z_b, float)[:n],
                                      np.asarray(U_b, float)[:n, :n])
    kf.z[:n], kf.U[:n, :n] = z, U
    return w
