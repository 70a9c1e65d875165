"""The tracking robot of Wei et al. without I/O: its EKF and its controller.

Each step it picks a control from its estimate (`control`), and then takes
what it sensed after moving (`on_sense`: the odometry reading drives the
EKF's prediction, the range-bearing measurements its update). The same
object serves an in-process run and, later, an agent process.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from camnet.agents.tracking.control import PotentialController, VisibilityController
from camnet.agents.tracking.ekf import JointEKF
from camnet.agents.tracking.models import Phi_t, Q_t
from camnet.agents.tracking.params import TrackingParams

FloatArray = npt.NDArray[np.float64]
P0 = np.diag([1e-4, 1e-4, 1e-6, 1e-2, 1e-2, 1e-2, 1e-2])  # known start pose; the target at rest near its start


@dataclass
class TrackingAgent:
    p: TrackingParams
    method: str  # "visibility" (Alg. 1) or "potential" ((38)-(40))
    ekf: JointEKF
    ctrl: VisibilityController | PotentialController
    u: FloatArray = field(default_factory=lambda: np.zeros(2))
    rule: str = ""

    @classmethod
    def create(cls, p: TrackingParams, method: str, start: FloatArray,
               target_prior: FloatArray | None = None) -> TrackingAgent:
        if method not in ("visibility", "potential"):
            raise ValueError(f"unknown tracking method {method!r}: visibility or potential")
        R = np.diag([p.range_sigma**2, p.bearing_sigma**2])
        q_t = np.zeros(4) if target_prior is None else np.asarray(target_prior, float)
        ekf = JointEKF(q=np.concatenate([np.asarray(start, float), q_t]), P=P0.copy(),
                       Q_r=np.diag(np.square(p.odo_sigma)), R_t=R, R_l=R, sigma=p.target_sigma,
                       landmarks=p.landmarks())
        ctrl = VisibilityController(p.fov(), p.box(), p.dt, p.eta, p.epsilon) if method == "visibility" \
            else PotentialController(p.fov(), p.box(), p.a_p, p.b_p, p.c_p)
        return cls(p, method, ekf, ctrl)

    def target_prediction(self, target: tuple[FloatArray, FloatArray] | None = None) -> tuple[FloatArray, FloatArray]:
        """(mu, Sigma) of (25): the target position one step ahead, from the
        own estimate or from `target`, a (mean, covariance) of (x, y, vx, vy)."""
        mean, cov = (self.ekf.q[3:], self.ekf.P[3:, 3:]) if target is None else target
        F, Qt = Phi_t(self.p.dt), Q_t(self.p.dt, self.p.target_sigma)
        return (F @ mean)[:2], (F @ cov @ F.T + Qt)[:2, :2]

    def control(self, target: tuple[FloatArray, FloatArray] | None = None,
                teammates: Sequence[FloatArray] = ()) -> FloatArray:
        """The next control from the own target estimate, or from `target`
        (the team's); `teammates`' poses: their FoVs already cover part of
        the target's Gaussian, so Alg. 1 works on the team's P_d."""
        mu, Sigma = self.target_prediction(target)
        self.u, self.rule = self.ctrl.control(self.ekf.q[:3], mu, Sigma, self.u, covering=teammates)
        return self.u

    def on_sense(self, odometry: FloatArray, target: FloatArray | None, landmarks: dict[int, FloatArray]) -> bool:
        """EKF predict with the odometry, update with what was in view;
        True if the target was measured."""
        self.ekf.predict(odometry, self.p.dt)
        self.ekf.update(target, landmarks)
        return target is not None
