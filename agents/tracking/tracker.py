"""A tracker on the mesh: the robot of Wei et al. (`TrackingAgent`: joint
EKF and controller) plus a mesh node that shares its estimate with the team
(`team`), with no I/O. The agent process and `camnet sim` both drive it.

Each step the world's readings come in (`on_sense`): the EKF predicts and
updates, the own estimate goes into the mesh table, the team estimate is
fused from it and the teammates' entries, and the controller picks the next
control from the team estimate (Alg. 1 on the team's P_d when
`tracking.objective = "team"`: the FoVs of the teammates, at their shared
pose estimates, already cover part of the target's Gaussian). Between
readings `tick` runs the node's TDMA slot and deliveries.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from agents.coverage.agent import TickOutput
from agents.tracking.agent import TrackingAgent
from agents.tracking.team import Shared, adopt_if_better, team_estimate
from agents.tracking.visibility import p_detect
from camnet.tracking_config import TrackingConfig
from mesh.node import MeshNode

FloatArray = npt.NDArray[np.float64]


@dataclass
class TrackerAgent:
    robot_id: str
    cfg: TrackingConfig
    core: TrackingAgent
    node: MeshNode
    step: int = 0
    detections: int = 0
    adopted: int = 0
    p_detect: float = 0.0
    team_trace: float = 0.0

    @classmethod
    def create(cls, robot_id: str, cfg: TrackingConfig) -> TrackerAgent:
        m = cfg.mesh
        node = MeshNode.create(robot_id, cfg.initial_slots(), selection=m.selection,
                               slot_len=m.slot_entries(cfg.n_slots), frame_s=m.frame_s(cfg.n_slots),
                               staleness_s=m.staleness_s, link=m.link.params(), seed=cfg.run.seed)
        p = cfg.params(robot_id)
        core = TrackingAgent.create(p, cfg.method(robot_id), np.array(p.robot_start, float),
                                    target_prior=np.array(cfg.tracking.target_start, float))
        return cls(robot_id, cfg, core, node)

    def teammates(self, t_s: float) -> list[tuple[Shared, float]]:
        """Each teammate's shared estimate in the mesh table, and its age [s]."""
        out = []
        for e in self.node.table.neighbours(t_s).values():
            shared = Shared.unpack(e.state)
            if shared is None:
                self.node.stats.wire_drops.count("not_a_tracker_state")
            else:
                out.append((shared, t_s - e.stamp_s))
        return out

    def on_sense(self, t_s: float, step: int, odometry: FloatArray, target: FloatArray | None,
                 landmarks: dict[int, FloatArray]) -> FloatArray:
        """Step `step`'s readings; returns the control for the next step.
        Step 0 has none: the world asks for the first control before
        anything moves."""
        self.step = step
        ekf = self.core.ekf
        if step > 0:
            self.detections += self.core.on_sense(odometry, target, landmarks)
        others = self.teammates(t_s)
        mean, cov = team_estimate(Shared.of(ekf), others, self.cfg.tracking.target_sigma)
        if others and adopt_if_better(ekf, mean, cov):
            self.adopted += 1
        self.node.table.set_own(t_s, np.array(Shared.of(ekf).pack()))
        covering = [s.pose for s, _ in others] if self.cfg.tracking.objective == "team" else []
        u = self.core.control(target=(mean, cov), teammates=covering)
        self.team_trace = float(np.trace(cov[:2, :2]))
        mu, Sigma = self.core.target_prediction((mean, cov))
        self.p_detect = p_detect(self.core.ekf.q[:3], mu, Sigma, self.core.p.fov())
        return u

    def estimate(self) -> list[float]:
        """The own target position estimate and its covariance: x, y, pxx, pxy, pyy."""
        q, P = self.core.ekf.q, self.core.ekf.P
        return [float(q[3]), float(q[4]), float(P[3, 3]), float(P[3, 4]), float(P[4, 4])]

    def on_air(self, t_s: float, data: bytes) -> None:
        self.node.receive(t_s, data)

    def on_roster(self, version: int, slots: list[str]) -> None:
        self.node.set_roster(version, slots)

    def next_wake_s(self, t_s: float) -> float:
        return self.node.next_wake_s(t_s)

    def tick(self, t_s: float) -> TickOutput:
        """The TDMA slot and deliveries; a report once per frame, in the slot."""
        self.node.deliver_due(t_s)
        air = self.node.maybe_transmit(t_s)
        if air is None:
            return TickOutput()
        s = self.node.stats
        x, y, pxx, pxy, pyy = self.estimate()
        values: dict[str, object] = {
            "p_detect": self.p_detect,
            "beta_pct": 100.0 * self.detections / max(self.step, 1),
            "team_trace_m2": self.team_trace,
            "own_trace_m2": pxx + pyy,
            "adopted": float(self.adopted),
            "neighbours": float(len(self.node.table.neighbours(t_s))),
            "frames_sent": float(s.frames_sent),
            "frames_heard": float(s.frames_heard),
            "missed_slots": float(s.missed_slots),
            "link_drops": float(sum(s.link_drops.values())),
            "wire_drops": float(s.wire_drops.total),
            "estimate": {"x": x, "y": y, "pxx": pxx, "pxy": pxy, "pyy": pyy},
            "age": {rid: float(a) for rid, a in self.node.table.ages(t_s).items()},
        }
        heard = sorted(self.node.heard_since_report)
        self.node.heard_since_report.clear()
        return TickOutput(air=air, telemetry=values, heard=heard)
