"""The coverage robot's side: mesh node + Algorithm 1 controller, with no I/O.

`tick(t)` is called when the robot next has work (`next_wake_s`: its TDMA
slot, a delivery, a control step) with everything that arrived since
already handed in; it returns what to publish, a waypoint among it (the
`cmd` reply). The agent knows only its own pose measurements (`on_sense`)
and what its mesh table holds.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from camnet.agents.coverage.environment import Environment, SampledQ, sample_grid
from camnet.agents.coverage.models import CoverageModel, constrained_gradient, control_step
from camnet.mesh.node import MeshNode
from camnet.runtime.sides import TickOutput
from camnet.scenarios.coverage.config import STATE_COMPONENTS, CoverageConfig, RobotCfg, TieCfg

FloatArray = npt.NDArray[np.float64]


@dataclass
class CoverageAgent:
    robot_id: str
    cfg: CoverageConfig
    env: Environment
    node: MeshNode
    grid: SampledQ
    model: CoverageModel
    control_mask: npt.NDArray[np.bool_]
    pan_tilt_limits_rad: tuple[float, float]
    ties: list[tuple[int, int, TieCfg]]  # (tied component y, the x it follows, g)
    next_control_s: float = 0.0
    grad_norm: float = 0.0
    local_cost: float = 0.0
    n_used: int = 0
    controls: int = 0  # waypoints computed so far (Algorithm 1 steps): the control rate, in the telemetry
    last_report_frame: int = -1

    @classmethod
    def create(cls, robot: RobotCfg, cfg: CoverageConfig, env: Environment) -> CoverageAgent:
        """The agent of `robot`; its mesh node starts from the config's slot
        table (a robot added later gets its slot from the world's roster)."""
        robot_id = robot.id
        node = cfg.mesh_node(robot_id)
        return cls(
            robot_id=robot_id,
            cfg=cfg,
            env=env,
            node=node,
            grid=sample_grid(env, cfg.controller.grid_m),
            model=cfg.camera.model_(),
            control_mask=np.array(cfg.control_mask(robot)),
            pan_tilt_limits_rad=cfg.pan_tilt_limits_rad(),
            ties=[(STATE_COMPONENTS.index(t.component), STATE_COMPONENTS.index(t.follows), t)
                  for t in robot.ties],
        )

    def on_pose(self, t_s: float, pose_m: FloatArray) -> None:
        pose_m = np.asarray(pose_m, float)
        if len(pose_m) >= self.model.state_dim and np.all(np.isfinite(pose_m)):
            self.node.table.set_own(t_s, pose_m[: self.model.state_dim])

    def on_sense(self, t_s: float, body: Mapping[str, Any]) -> None:
        """An own-pose reading (`sense`); the waypoint goes out with a tick."""
        self.on_pose(t_s, np.asarray(body["pose"]))

    def on_air(self, t_s: float, data: bytes, sender: str = "") -> None:
        self.node.receive(t_s, data, sender)

    def control(self, t_s: float) -> FloatArray | None:
        """Algorithm 1 at the controller rate, from the own pose and the mesh table."""
        own = self.node.own_state()
        if own is None:
            return None
        neighbours = self.node.table.neighbours(t_s)
        d = self.model.state_dim
        others = np.array([e.state[:d] for e in neighbours.values() if len(e.state) >= d]).reshape(-1, d)
        c = self.cfg.controller
        grad = self.model.gradient(own, others, env=self.env, grid=self.grid, spacing_m=c.boundary_spacing_m)
        # §IV-C: (10) on the controllable components only; the others stay
        # put, except a component y tied to x by y = g(x), whose slope enters
        # x's gradient by the chain rule (32) and which then follows x.
        dH_dp = constrained_gradient(grad.dH_dp, self.ties, own)
        dH_dp = np.where(self.control_mask, dH_dp, 0.0)
        self.grad_norm = float(np.linalg.norm(dH_dp))
        self.local_cost = grad.local_cost
        self.n_used = len(others)
        waypoint = control_step(
            own, dH_dp, gain=c.gain, yaw_gain=c.yaw_gain, max_step_m=c.max_step_m,
            max_yaw_step_rad=c.max_yaw_step_rad, z_limits_m=(c.z_min_m, c.z_max_m),
            pan_tilt_gain=c.pan_tilt_gain, pan_tilt_limits_rad=self.pan_tilt_limits_rad,
        )
        waypoint = np.where(self.control_mask, waypoint, own)  # fixed components hold exactly
        for y, x, tie in self.ties:
            waypoint[y] = tie.g(waypoint[x])
        return waypoint

    def on_roster(self, version: int, slots: list[str]) -> None:
        """The world's slot table (a robot joined or left)."""
        self.node.set_roster(version, slots)

    def next_wake_s(self, t_s: float) -> float:
        """When `tick` next has work: a slot, a delivery or a control step."""
        control = max(self.next_control_s, t_s) if self.node.own_state() is not None else float("inf")
        return min(self.node.next_wake_s(t_s), control)

    def tick(self, t_s: float) -> TickOutput:
        self.node.deliver_due(t_s)
        air = self.node.maybe_transmit(t_s)
        waypoint = None
        if t_s + 1e-9 >= self.next_control_s and self.node.own_state() is not None:
            waypoint = self.control(t_s)
            self.controls += waypoint is not None
            # The team's control steps are spread over the period, each in the middle of its robot's own
            # TDMA slot (its frame went out at the slot's start, at a turn of its own) in a frame of its own
            # (node.spread_s): all at once, a hundred robots' steps took both cores for tens of milliseconds
            # every period, and every slot in that time was missed.
            period = 1.0 / self.cfg.controller.rate_hz
            phase = math.fmod(self.node.spread_s(period) + (max(self.node.slot, 0) + 0.5) * self.node.schedule.slot_s,
                              period)
            self.next_control_s = (math.floor((t_s - phase) / period + 1e-9) + 1) * period + phase
        telemetry = None
        heard: list[str] = []
        if air is not None and self.node.report_due(t_s):  # report with the own frame (a large team: 1 Hz)
            telemetry, heard = self.report(t_s)
        cmd = None if waypoint is None else {"waypoint": [float(v) for v in waypoint]}
        return TickOutput(air=air, cmd=cmd, telemetry=telemetry, heard=heard)

    def report(self, t_s: float) -> tuple[dict[str, object], list[str]]:
        mesh, heard = self.node.report(t_s)
        return {"grad_norm": self.grad_norm, "local_cost": self.local_cost, "controls": float(self.controls),
                **mesh}, heard
