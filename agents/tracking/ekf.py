"""The EKF of Wei et al. §III over the joint state q = (q_r, q_t) (8):
x_r, y_r, theta_r, x_t, y_t, vx_t, vy_t, with the landmarks known.

Prediction (13)-(14) takes the odometry reading as the control (it is the
only knowledge of u the robot has), so the odometry noise enters through
B_r Q_r B_r^T. The update (16)-(20) stacks one range-bearing pair per target
or landmark in view, with the Jacobians of `models.range_bearing_jacobians`
(the printed (15) has typos) and R_t for the target, R_l for landmarks (the
printed (17) shows R_T and R_t); bearing innovations are wrapped, and the
covariance update uses the Joseph form, which stays symmetric positive
definite in floating point.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from camnet.agents.tracking.models import (
    B_r,
    Phi_r,
    Phi_t,
    Q_t,
    propagate_robot,
    range_bearing,
    range_bearing_jacobians,
    wrap,
)

FloatArray = npt.NDArray[np.float64]
N = 7  # joint state size


@dataclass
class JointEKF:
    q: FloatArray  # (7,) estimate
    P: FloatArray  # (7, 7) covariance
    Q_r: FloatArray  # odometry noise covariance (2, 2)
    R_t: FloatArray  # target range-bearing noise (2, 2)
    R_l: FloatArray  # landmark range-bearing noise (2, 2)
    sigma: float  # target process noise intensity of (42) [m/s]
    landmarks: FloatArray  # (L, 2)

    def predict(self, z_r: FloatArray, dt: float) -> None:
        """(13)-(14) with the odometry reading z_r = (v, omega) + noise."""
        q_r, q_t = self.q[:3], self.q[3:]
        Phi = np.zeros((N, N))
        Phi[:3, :3] = Phi_r(q_r, z_r, dt)
        Phi[3:, 3:] = Phi_t(dt)
        B = B_r(float(q_r[2]), dt)
        Qn = np.zeros((N, N))
        Qn[:3, :3] = B @ self.Q_r @ B.T
        Qn[3:, 3:] = Q_t(dt, self.sigma)
        self.q = np.concatenate([propagate_robot(q_r, z_r, dt), Phi_t(dt) @ q_t])
        self.P = Phi @ self.P @ Phi.T + Qn
        self.P = 0.5 * (self.P + self.P.T)

    def update(self, z_target: FloatArray | None, z_landmarks: dict[int, FloatArray]) -> bool:
        """(16)-(20) with the measurements in view: the target's (or None)
        and landmark index -> (range, bearing). Returns True if anything
        was measured."""
        rows, z, zhat, blocks = [], [], [], []
        q_r = self.q[:3]
        if z_target is not None:
            H_r, H_x = range_bearing_jacobians(q_r, self.q[3:5])
            H = np.zeros((2, N))
            H[:, :3], H[:, 3:5] = H_r, H_x
            rows.append(H)
            z.append(np.asarray(z_target, float))
            zhat.append(range_bearing(q_r, self.q[3:5]))
            blocks.append(self.R_t)
        for i, zl in sorted(z_landmarks.items()):
            H_r, _ = range_bearing_jacobians(q_r, self.landmarks[i])
            H = np.zeros((2, N))
            H[:, :3] = H_r
            rows.append(H)
            z.append(np.asarray(zl, float))
            zhat.append(range_bearing(q_r, self.landmarks[i]))
            blocks.append(self.R_l)
        if not rows:
            return False
        H = np.vstack(rows)
        innovation = np.concatenate(z) - np.concatenate(zhat)
        innovation[1::2] = wrap(innovation[1::2])
        R = np.zeros((len(innovation), len(innovation)))
        for k, block in enumerate(blocks):
            R[2 * k:2 * k + 2, 2 * k:2 * k + 2] = block
        S = H @ self.P @ H.T + R  # (17)
        K = np.linalg.solve(S, H @ self.P).T  # (18): P H^T S^-1, S symmetric
        self.q = self.q + K @ innovation  # (19)
        self.q[2] = wrap(self.q[2])
        I_KH = np.eye(N) - K @ H
        self.P = I_KH @ self.P @ I_KH.T + K @ R @ K.T  # (20), Joseph form
        self.P = 0.5 * (self.P + self.P.T)
        return True

    def nees(self, truth: FloatArray) -> float:
        """Normalized estimation error squared of the joint state."""
        e = np.asarray(truth, float) - self.q
        e[2] = wrap(e[2])
        return float(e @ np.linalg.solve(self.P, e))
