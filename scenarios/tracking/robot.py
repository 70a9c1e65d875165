"""A tracker's robot side: the robot of Wei et al. (`TrackingAgent`: joint
EKF and controller) plus a mesh node that shares its estimate with the team
(`agents.tracking.team`), with no I/O. The agent process and `camnet sim`
both drive it.

Each step the world's readings come in (`on_sense`, then `on_readings`): the EKF predicts and
updates, the own estimate goes into the mesh table, the team estimate is
fused from it and the teammates' entries, and the controller picks the next
control from the team estimate (Alg. 1 on the team's P_d when
`tracking.objective = "team"`: the FoVs of the teammates, at their shared
pose estimates predicted to the next step with their controls, already
cover part of the target's Gaussian; a teammate heard last more than
`COVER_MAX_AGE_STEPS` steps ago, perhaps gone, does not). Between readings
`tick` runs the node's TDMA slot and deliveries. Readings that cannot be
this run's (an old step, odometry or ranges beyond what the robot can do, a
landmark that does not exist) are dropped and counted, and an update that
would leave the filter non-finite is undone.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from camnet.agents.meshed import Meshed
from camnet.agents.tracking.agent import TrackingAgent
from camnet.agents.tracking.models import B_r
from camnet.agents.tracking.team import Shared, adopt_if_better, team_estimate, teammate_pose
from camnet.agents.tracking.visibility import p_detect
from camnet.mesh.node import MeshNode
from camnet.runtime.sides import TickOutput
from camnet.scenarios.tracking.config import TrackingConfig
from camnet.scenarios.tracking.messages import sensed_from

FloatArray = npt.NDArray[np.float64]
COVER_MAX_AGE_STEPS = 5  # a teammate's FoV counts as covering only while its estimate is this fresh


@dataclass
class TrackerAgent(Meshed):
    robot_id: str
    cfg: TrackingConfig
    core: TrackingAgent
    node: MeshNode
    step: int = 0
    detections: int = 0
    adopted: int = 0
    gated: int = 0
    p_detect: float = 0.0
    p_detect_of: dict[str, float] = field(default_factory=dict)
    team_trace: float = 0.0

    @classmethod
    def create(cls, robot_id: str, cfg: TrackingConfig) -> TrackerAgent:
        node = cfg.mesh_node(robot_id)
        p = cfg.params(robot_id)
        core = TrackingAgent.create(p, cfg.method(robot_id), np.array(p.robot_start, float),
                                    target_prior=np.array(cfg.tracking.target_start, float))
        return cls(robot_id, cfg, core, node)

    def teammates(self, t_s: float) -> list[tuple[Shared, float]]:
        """Each teammate's shared estimate in the mesh table, and its age [s]."""
        out = []
        for e in self.node.table.neighbours(t_s).values():
            shared = Shared.unpack(e.state, self.cfg.tracking.half_width)
            if shared is None:
                self.node.stats.wire_drops.count("not_a_tracker_state")
            else:
                out.append((shared, t_s - e.stamp_s))
        return out

    def readings_fault(self, step: int, odometry: FloatArray, target: FloatArray | None,
                       landmarks: dict[int, FloatArray]) -> str | None:
        """Why a step's readings cannot be this run's, or None. (The wire
        checked types, sizes and finiteness; this checks them against the
        scenario.)"""
        p = self.core.p
        if step <= self.step and not (step == 0 == self.step):
            return "sense_step_not_new"
        if abs(odometry[0]) > 2 * p.v_max + 1.0 or abs(odometry[1]) > 2 * p.w_max + 1.0:
            return "sense_odometry_range"
        if any(not 0 <= i < len(self.core.ekf.landmarks) for i in landmarks):
            return "sense_landmark_index"
        if any(not 0.0 <= z[0] <= 2 * p.gamma + 1.0 for z in [*landmarks.values(), *([] if target is None else
                                                                                        [target])]):
            return "sense_range"
        return None

    def on_readings(self, t_s: float, step: int, odometry: FloatArray, target: FloatArray | None,
                    landmarks: dict[int, FloatArray]) -> FloatArray | None:
        """Step `step`'s readings; returns the control for the next step, or
        None for readings that are dropped (counted in the node's wire
        drops; the world then holds the last control). Step 0 has none: the
        world asks for the first control before anything moves."""
        fault = self.readings_fault(step, odometry, target, landmarks)
        if fault is not None:
            self.node.stats.wire_drops.count(fault)
            return None
        ekf = self.core.ekf
        if step > 0:
            q, P = ekf.q.copy(), ekf.P.copy()
            seen = self.core.on_sense(odometry, target, landmarks)
            if not (np.all(np.isfinite(ekf.q)) and np.all(np.isfinite(ekf.P))):
                ekf.q, ekf.P = q, P  # an update that broke the filter is not kept
                self.node.stats.wire_drops.count("sense_broke_filter")
                return None
            self.detections += seen
        self.step = step
        others = self.teammates(t_s)
        mean, cov, gated = team_estimate(Shared.of(ekf, self.core.u), others, self.cfg.tracking.target_sigma)
        self.gated += gated
        if others and adopt_if_better(ekf, mean, cov):
            self.adopted += 1
        dt = self.cfg.tracking.dt
        covering = [teammate_pose(s, age + dt) for s, age in others if age <= COVER_MAX_AGE_STEPS * dt] \
            if self.cfg.tracking.objective == "team" else []
        u = self.core.control(target=(mean, cov), teammates=covering)
        self.node.table.set_own(t_s, np.array(Shared.of(ekf, u).pack()))
        self.team_trace = float(np.trace(cov[:2, :2]))
        mu, Sigma = self.core.target_prediction((mean, cov))
        q = self.core.ekf.q[:3]
        at = q + B_r(float(q[2]), dt) @ u
        self.p_detect = p_detect(at, mu, Sigma, self.core.p.fov())
        self.p_detect_of = {"x": float(at[0]), "y": float(at[1]), "theta": float(at[2]), "mx": float(mu[0]),
                            "my": float(mu[1]), "sxx": float(Sigma[0, 0]), "sxy": float(Sigma[0, 1]),
                            "syy": float(Sigma[1, 1])}  # the pose and Gaussian p_detect is of
        return u

    def on_sense(self, t_s: float, body: Mapping[str, Any]) -> dict[str, Any] | None:
        """A `track_sense` body in, the `drive` body out (None: dropped)."""
        step, odometry, target, landmarks = sensed_from(body)
        u = self.on_readings(t_s, step, odometry, target, landmarks)
        if u is None:
            return None
        return {"step": step, "u": [float(v) for v in u], "estimate": self.estimate()}

    def estimate(self) -> list[float]:
        """The own target position estimate and its covariance: x, y, pxx, pxy, pyy."""
        q, P = self.core.ekf.q, self.core.ekf.P
        return [float(q[3]), float(q[4]), float(P[3, 3]), float(P[3, 4]), float(P[4, 4])]

    def tick(self, t_s: float) -> TickOutput:
        """The TDMA slot and deliveries; a report once per frame, in the slot."""
        return self.slot(t_s, self.report)

    def report(self) -> dict[str, object]:
        x, y, pxx, pxy, pyy = self.estimate()
        return {
            "p_detect": self.p_detect,
            "p_detect_of": dict(self.p_detect_of),
            "beta_pct": 100.0 * self.detections / max(self.step, 1),
            "team_trace_m2": self.team_trace,
            "own_trace_m2": pxx + pyy,
            "adopted": float(self.adopted),
            "gated": float(self.gated),
            "estimate": {"x": x, "y": y, "pxx": pxx, "pxy": pxy, "pyy": pyy},
        }
