"""The next-best-view step of Freundlich et al. §III: the potential (14),
h(p) = tr Xi(p) with Xi = [(H U H^T)^-1 + Sigma(p)^-1]^-1 and
Sigma(p) = R J(p) Q J(p)^T R^T, its gradient (16)-(19), and the step (15)
p_k = p_{k-1} - K int grad h, bounded by the travel per frame.

The prior covariance H U H^T (of the target o the objective picks: the
supremum (9) or the centroid (10)) and R are held at their values at
t_{k-1}. J is evaluated at the unquantized pixels (20) of the predicted
relative position p.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from camnet.agents.stereo.kf import fused_covariance
from camnet.agents.stereo.rig import StereoRig

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class NbvPotential:
    rig: StereoRig
    R: FloatArray  # world-from-camera rotation at t_{k-1}
    Q: FloatArray  # pixel noise covariance
    prior: FloatArray  # H U_{o,k|k-1} H^T

    def sigma(self, p: FloatArray) -> FloatArray:
        return self.rig.covariance(self.R, self.rig.jacobian_at(p), self.Q)

    def xi(self, p: FloatArray) -> FloatArray:
        """(8) at relative position p."""
        return fused_covariance(self.prior, self.sigma(p))

    def h(self, p: FloatArray) -> float:
        """(14)."""
        return float(np.trace(self.xi(p)))

    def gradient(self, p: FloatArray) -> FloatArray:
        """(16) with (18) and (19): dh/d[p]_j = tr(Sigma^-1 Xi^2 Sigma^-1 dSigma/d[p]_j)."""
        J = self.rig.jacobian_at(p)
        S = self.rig.covariance(self.R, J, self.Q)
        Si = np.linalg.inv(S)
        X = np.linalg.inv(np.linalg.inv(self.prior) + Si)
        out = np.zeros(3)
        for j, dJ in enumerate(self.rig.jacobian_at_derivatives(p)):
            dS = self.R @ (dJ @ self.Q @ J.T + J @ self.Q @ dJ.T) @ self.R.T  # (18)
            out[j] = float(np.trace(Si @ X @ X @ Si @ dS))
        return out


def nbv_step(pot: NbvPotential, p0: FloatArray, K: FloatArray, max_travel: float,
             substeps: int = 50) -> FloatArray:
    """(15): follow p' = -K grad h(p) from p0 until the path has length
    `max_travel` (the travel per frame). Euler substeps of equal length
    along the flow's direction (the integrator is not printed; the
    potential's gradient is small, so the bound, not T, ends the step)."""
    p = np.asarray(p0, float).copy()
    ds = max_travel / substeps
    for _ in range(substeps):
        v = -np.asarray(K, float) @ pot.gradient(p)
        n = float(np.linalg.norm(v))
        if n < 1e-300:
            break
        p = p + ds * v / n
    return p


def supremum_target(prior_covs: list[FloatArray]) -> int:
    """(9): the target whose predicted position covariance has the largest trace."""
    return int(np.argmax([np.trace(c) for c in prior_covs]))


def centroid(prior_means: list[FloatArray], prior_covs: list[FloatArray]) -> tuple[FloatArray, FloatArray]:
    """(10): a virtual target at the mean predicted position with the mean
    predicted position covariance (Problem 1's single point o = c)."""
    return np.mean(prior_means, axis=0), np.mean(prior_covs, axis=0)
