"""The learned pixel-noise model of Freundlich et al. §VI-A: a least-squares
correction of raw pixels from six features (36), and the pixel covariance Q
estimated from its residuals.

Features of raw pixels (x_L, x_R, y), with d = x_L - x_R:
X = [1, y, d, x_L + x_R, y d, (x_L + x_R) / d] (36). The model Y = X beta + e
maps them to the projections (20) of the true positions; beta (6 x 3) is the
least-squares (maximum likelihood under Gaussian e) fit, and Q the residuals'
covariance (normalized by n - 6; the paper does not say). Online the
corrected pixels X(raw) beta are triangulated, with Q in (13).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
N_FEATURES = 6


def features(px: FloatArray) -> FloatArray:
    """(36) for pixels (3,) or (n, 3)."""
    px = np.atleast_2d(np.asarray(px, float))
    xl, xr, y = px[:, 0], px[:, 1], px[:, 2]
    d, s = xl - xr, xl + xr
    return np.column_stack([np.ones(len(px)), y, d, s, y * d, s / d])


@dataclass(frozen=True)
class NoiseModel:
    beta: FloatArray  # (6, 3)
    Q: FloatArray  # (3, 3) covariance of the corrected pixels' error

    @classmethod
    def fit(cls, raw: FloatArray, truth: FloatArray) -> NoiseModel:
        """beta and Q from (raw pixel, projected ground truth) pairs, (n, 3) each."""
        X, Y = features(raw), np.asarray(truth, float)
        if len(X) <= N_FEATURES:
            raise ValueError(f"need more than {N_FEATURES} pairs to fit (36), got {len(X)}")
        beta, *_ = np.linalg.lstsq(X, Y, rcond=None)
        e = Y - X @ beta
        return cls(beta, e.T @ e / (len(X) - N_FEATURES))

    def correct(self, px: FloatArray) -> FloatArray:
        """The corrected pixels of raw ones, (3,) or (n, 3)."""
        out = features(px) @ self.beta
        return out[0] if np.ndim(px) == 1 else out


def raw_covariance(raw: FloatArray, truth: FloatArray) -> FloatArray:
    """Q_uc: the covariance of the raw pixels' error (Fig. 11, top)."""
    e = np.asarray(truth, float) - np.asarray(raw, float)
    e = e - e.mean(axis=0)
    return e.T @ e / (len(e) - 1)
