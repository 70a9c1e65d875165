"""One tracking run of Wei et al. §V, in process: truth, sensing, the
robot's EKF and its controller, step by step. Deterministic for a seed.

Each step k: the controller picks u(k) from the EKF estimate and the
target's one-step prediction; the true robot moves by (2) (the workspace
W bounds it: a move that would leave W stops at its edge), the true target
by (7); the odometer reads u + v_r (4); the EKF predicts with that reading,
then updates with the range-bearing measurements of whatever lies in the
true FoV (5)-(6). beta counts the steps with a target measurement.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from agents.tracking.control import ControlBox, PotentialController, VisibilityController
from agents.tracking.ekf import JointEKF
from agents.tracking.models import Phi_t, Q_t, in_sector, propagate_robot, range_bearing
from agents.tracking.visibility import Fov

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class TrackingParams:
    """§V's parameters (what the paper leaves out is marked)."""

    alpha: float = math.pi / 6  # aperture [rad]
    gamma: float = 2.5  # radius [m]
    dt: float = 0.2
    steps: int = 300  # not printed; Fig. 3 shows a few hundred steps
    v_max: float = 3.0  # backward allowed: v in [-v_max, v_max]
    w_max: float = 0.5
    odo_sigma: tuple[float, float] = (0.02 * 3.0, math.pi / 180)  # 2 % of v_max; pi/180 rad/s
    range_sigma_frac: float = 0.03  # of gamma
    bearing_sigma: float = math.pi / 36
    target_sigma: float = 0.5  # (42) [m/s]
    half_width: float = 50.0  # W = [-50, 50]^2
    landmark_spacing: float = 5.0  # not printed: a grid of known landmarks over W
    robot_start: tuple[float, float, float] = (-1.5, 0.0, 0.0)  # not printed: the target ahead, in view
    eta: float = 1.0
    epsilon: float = 1e-3
    triangle: bool = False  # optimize over the paper's triangle instead of the sector

    def fov(self) -> Fov:
        return Fov(self.alpha, self.gamma, self.triangle)

    def box(self) -> ControlBox:
        return ControlBox(-self.v_max, self.v_max, -self.w_max, self.w_max)

    def landmarks(self) -> FloatArray:
        g = np.arange(-self.half_width, self.half_width + 1e-9, self.landmark_spacing)
        xs, ys = np.meshgrid(g, g)
        return np.column_stack([xs.ravel(), ys.ravel()])


@dataclass
class TrackingRun:
    method: str
    robot: list[FloatArray] = field(default_factory=list)
    target: list[FloatArray] = field(default_factory=list)
    estimate: list[FloatArray] = field(default_factory=list)
    detected: list[bool] = field(default_factory=list)
    rules: list[str] = field(default_factory=list)
    nees: list[float] = field(default_factory=list)

    @property
    def beta(self) -> float:
        """Detection percentage: steps with a target measurement / steps."""
        return 100.0 * float(np.mean(self.detected)) if self.detected else 0.0

    @property
    def first_loss(self) -> int | None:
        """The first step without a target measurement."""
        return next((k for k, d in enumerate(self.detected) if not d), None)

    def target_rmse(self) -> float:
        t, e = np.array(self.target), np.array(self.estimate)
        return float(np.sqrt(np.mean(np.sum((t[:, :2] - e[:, 3:5]) ** 2, axis=1))))


def run_tracking(p: TrackingParams, method: str, seed: int) -> TrackingRun:
    """One run: `method` is "visibility" (Alg. 1) or "potential" ((38)-(40)).
    The truth (target motion, all noise) depends only on the seed, so both
    methods face the same target."""
    rng_target = np.random.default_rng([seed, 1])
    rng_sense = np.random.default_rng([seed, 2])
    fov, box, lm = p.fov(), p.box(), p.landmarks()
    true_fov = Fov(p.alpha, p.gamma)  # the sensor sees the true sector, whatever the controller assumes
    ctrl = VisibilityController(fov, box, p.dt, p.eta, p.epsilon) if method == "visibility" else \
        PotentialController(fov, box)
    Q_r = np.diag(np.square(p.odo_sigma))
    R = np.diag([(p.range_sigma_frac * p.gamma) ** 2, p.bearing_sigma**2])
    q_r = np.array(p.robot_start, float)
    q_t = np.zeros(4)
    P0 = np.diag([1e-4, 1e-4, 1e-6, 1e-2, 1e-2, 1e-2, 1e-2])
    ekf = JointEKF(q=np.concatenate([q_r, q_t]), P=P0, Q_r=Q_r, R_t=R, R_l=R, sigma=p.target_sigma, landmarks=lm)
    Qt = Q_t(p.dt, p.target_sigma)
    Lt = np.linalg.cholesky(Qt)
    run = TrackingRun(method)
    u = np.zeros(2)
    for _ in range(p.steps):
        # the controller: the target's one-step prediction, from the estimate
        Pt = ekf.P[3:, 3:]
        mu = (Phi_t(p.dt) @ ekf.q[3:])[:2]
        Sigma = (Phi_t(p.dt) @ Pt @ Phi_t(p.dt).T + Qt)[:2, :2]
        u, rule = ctrl.control(ekf.q[:3], mu, Sigma, u)
        # truth
        q_r = propagate_robot(q_r, u, p.dt)
        q_r[:2] = np.clip(q_r[:2], -p.half_width, p.half_width)
        q_t = Phi_t(p.dt) @ q_t + Lt @ rng_target.standard_normal(4)
        q_t[:2] = np.clip(q_t[:2], -p.half_width, p.half_width)
        # sensing and estimation
        z_r = u + np.sqrt(np.diag(Q_r)) * rng_sense.standard_normal(2)
        ekf.predict(z_r, p.dt)
        z_t = None
        if in_sector(q_r, q_t[:2], true_fov.alpha, true_fov.gamma):
            z_t = range_bearing(q_r, q_t[:2]) + np.sqrt(np.diag(R)) * rng_sense.standard_normal(2)
        near = np.flatnonzero(np.sum((lm - q_r[:2]) ** 2, axis=1) <= p.gamma**2)
        z_l = {int(i): range_bearing(q_r, lm[i]) + np.sqrt(np.diag(R)) * rng_sense.standard_normal(2)
               for i in near if in_sector(q_r, lm[i], true_fov.alpha, true_fov.gamma)}
        ekf.update(z_t, z_l)
        run.robot.append(q_r.copy())
        run.target.append(q_t.copy())
        run.estimate.append(ekf.q.copy())
        run.detected.append(z_t is not None)
        run.rules.append(rule)
        run.nees.append(ekf.nees(np.concatenate([q_r, q_t])))
    return run
