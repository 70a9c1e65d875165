"""One tracking run of Wei et al. §V, in process: world_sim's truth and
sensing (`world_sim.tracking`) and the robot (`agents.tracking.agent`),
step by step. Deterministic for a seed.

Each step k: the agent picks u(k) from its estimate and the target's
one-step prediction; the world moves robot and target and senses; the
agent's EKF predicts with the odometry and updates with what was in the
true FoV. beta counts the steps with a target measurement.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from camnet.agents.tracking.agent import TrackingAgent
from camnet.agents.tracking.params import TrackingParams
from camnet.world_sim.tracking import TrackingWorld

__all__ = ["TrackingParams", "TrackingRun", "run_tracking"]

FloatArray = npt.NDArray[np.float64]


@dataclass
class TrackingRun:
    method: str
    robot: list[FloatArray] = field(default_factory=list)
    target: list[FloatArray] = field(default_factory=list)
    estimate: list[FloatArray] = field(default_factory=list)
    detected: list[bool] = field(default_factory=list)
    rules: list[str] = field(default_factory=list)
    nees: list[float] = field(default_factory=list)
    target_cov: list[FloatArray] = field(default_factory=list)  # the estimate's target position covariance

    @property
    def beta(self) -> float:
        """Detection percentage: steps with a target measurement / steps."""
        return 100.0 * float(np.mean(self.detected)) if self.detected else 0.0

    @property
    def first_loss(self) -> int | None:
        """The step number k at which the target is first not measured,
        counted from 1 as the paper's k (detected[k - 1] is step k's); None
        if it is measured at every step."""
        return next((k for k, d in enumerate(self.detected, start=1) if not d), None)

    def target_rmse(self) -> float:
        t, e = np.array(self.target), np.array(self.estimate)
        return float(np.sqrt(np.mean(np.sum((t[:, :2] - e[:, 3:5]) ** 2, axis=1))))


def run_tracking(p: TrackingParams, method: str, seed: int) -> TrackingRun:
    """One run: `method` is "visibility" (Alg. 1) or "potential" ((38)-(40)).
    The truth (target motion, all noise) depends only on the seed, so both
    methods face the same target."""
    world = TrackingWorld(p, seed, {"r1": np.array(p.robot_start, float)})
    agent = TrackingAgent.create(p, method, np.array(p.robot_start, float))
    run = TrackingRun(method)
    for _ in range(p.steps):
        u = agent.control()
        s = world.step({"r1": u})["r1"]
        detected = agent.on_sense(s.odometry, s.target, s.landmarks)
        q_r = world.robots["r1"]
        run.robot.append(q_r.copy())
        run.target.append(world.target.copy())
        run.estimate.append(agent.ekf.q.copy())
        run.detected.append(detected)
        run.rules.append(agent.rule)
        run.nees.append(agent.ekf.nees(np.concatenate([q_r, world.target])))
        run.target_cov.append(agent.ekf.P[3:5, 3:5].copy())
    return run
