"""One Kalman filter per target, Freundlich et al. §II-A and §II-B.

State z = (x, x', x'') in R^9 (position, velocity, acceleration), measured
through H = [I 0 0] by triangulation with covariance Sigma (13). Motion (5):
static (x' = 0: Phi keeps the position, drops the rest) or constant
acceleration, with the process noise (7) for the latter (the static model's
is not printed; 0). The update is (6a)-(6e) (the printed Phi^+, H^+ are
transposes lost in extraction).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
H = np.hstack([np.eye(3), np.zeros((3, 6))])
CHI2_3_95 = 7.815  # the 95 % point of chi-square with 3 degrees of freedom: a consistent filter's NEES is below it
TAIL = 0.25  # the last quarter of a run, over which a filter's NEES says whether it diverged


def tail_mean(values: list[float] | FloatArray) -> float:
    """The mean over the last `TAIL` of a run's per-image values (at least two)."""
    v = np.asarray(values, float)
    return float(np.nanmean(v[-max(2, int(len(v) * TAIL)):]))


def motion(model: str, dt: float) -> tuple[FloatArray, FloatArray]:
    """(Phi, W) of (5) and (7) for `model` "static" or "accel"."""
    if model == "static":
        return np.kron(np.diag([1.0, 0.0, 0.0]), np.eye(3)), np.zeros((9, 9))
    if model != "accel":
        raise ValueError(f"unknown target model {model!r}: static or accel")
    A = np.array([[1.0, dt, dt**2 / 2.0], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])
    W = np.array([[dt**5 / 20.0, dt**4 / 8.0, dt**3 / 6.0],
                  [dt**4 / 8.0, dt**3 / 3.0, dt**2 / 2.0],
                  [dt**3 / 6.0, dt**2 / 2.0, dt]])
    return np.kron(A, np.eye(3)), np.kron(W, np.eye(3))


@dataclass
class TargetKF:
    z: FloatArray  # (9,) estimate
    U: FloatArray  # (9, 9) covariance
    Phi: FloatArray
    W: FloatArray

    @classmethod
    def start(cls, x0: FloatArray, Sigma0: FloatArray, model: str, dt: float,
              sigma_v: float = 1.0, sigma_a: float = 1.0) -> TargetKF:
        """From a first triangulated position x0 with covariance Sigma0 (not
        printed: velocity and acceleration start at 0 with std sigma_v, sigma_a)."""
        Phi, W = motion(model, dt)
        U = np.zeros((9, 9))
        U[:3, :3] = Sigma0
        U[3:6, 3:6] = sigma_v**2 * np.eye(3)
        U[6:, 6:] = sigma_a**2 * np.eye(3)
        if model == "static":
            U[3:, 3:] = 0.0
        return cls(np.concatenate([np.asarray(x0, float), np.zeros(6)]), U, Phi, W)

    def predict(self) -> None:
        """(6a)-(6b)."""
        self.z = self.Phi @ self.z
        self.U = self.Phi @ self.U @ self.Phi.T + self.W
        self.U = 0.5 * (self.U + self.U.T)

    def update(self, x_meas: FloatArray, Sigma: FloatArray) -> None:
        """(6c)-(6e) with a triangulated position and its covariance (13)."""
        S = H @ self.U @ H.T + Sigma
        K = np.linalg.solve(S, H @ self.U).T  # U H^T S^-1
        self.z = self.z + K @ (np.asarray(x_meas, float) - H @ self.z)
        self.U = self.U - K @ H @ self.U
        self.U = 0.5 * (self.U + self.U.T)

    @property
    def position_cov(self) -> FloatArray:
        return H @ self.U @ H.T


def fused_covariance(prior_pos_cov: FloatArray, Sigma: FloatArray) -> FloatArray:
    """(8), Lemma II.1: Xi = [(H U_{k|k-1} H^T)^-1 + Sigma^-1]^-1, the
    position covariance after an update with Sigma."""
    Xi = np.linalg.inv(np.linalg.inv(prior_pos_cov) + np.linalg.inv(Sigma))
    return 0.5 * (Xi + Xi.T)
