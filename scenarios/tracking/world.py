"""The world side of a tracking run (stepped mode): `TrackingWorld`'s truth
and sensing stepped on the world clock, in the world process of `camnet up`
and in `camnet sim` alike (`Referee`: messages in, messages out, scores).

Step k (world time k dt): every robot moves by the control it last sent
(held when its control for this step is late: counted as `late_controls`),
the target moves, and each robot gets a `track_sense` message with step k's
odometry (of the control actually applied), target and landmark readings. It
replies with a `drive` message: its control for step k + 1 and its target
estimate after step k's update, which the world scores against the truth.
With `tracking.lockstep` the world waits for every robot's control before
it steps (at most `world_sim.process.LOCKSTEP_TIMEOUT_S`), so a run does not depend on the
machine's timing and gives camnet sim's result (the experiments use it).
The `world` message of step k carries the truth and the scores: detected per
robot and for the team (any robot measured the target), the running
detection percentages beta, and each robot's last target estimate and its
position error (both of the step before: the estimate of step k arrives
with the control for step k + 1).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import numpy.typing as npt

from camnet.scenarios.tracking.config import TrackingConfig
from camnet.scenarios.tracking.messages import sense_body
from camnet.world_sim.stepped import SteppedWorld
from camnet.world_sim.tracking import TrackingWorld

FloatArray = npt.NDArray[np.float64]
TARGET = "t1"
MAX_ESTIMATE_M = 1e6


class Referee(SteppedWorld):
    """A tracking run's world side."""

    def __init__(self, cfg: TrackingConfig) -> None:
        super().__init__(cfg)
        self.cfg = cfg
        p = cfg.params()
        self.world = TrackingWorld(p, cfg.run.seed, {r.id: np.array(r.start, float) for r in cfg.robots},
                                   target=np.array(cfg.tracking.target_start, float))
        self.controls: dict[str, FloatArray] = {rid: np.zeros(2) for rid in self.world.robots}
        self.errors: dict[str, float] = {}  # robot -> error of its last estimate [m]
        self.estimates: dict[str, tuple[float, float]] = {}  # robot -> its last estimate [m]
        self.detections: dict[str, int] = {rid: 0 for rid in self.world.robots}
        self.team_detections = 0
        self.truth: dict[int, FloatArray] = {0: self.world.target.copy()}  # step -> target truth

    @property
    def k(self) -> int:
        return self.world.k

    @property
    def robots(self) -> list[str]:
        return list(self.world.robots)

    def first_sense(self, robot: str) -> dict[str, Any]:
        """Step 0's readings: none yet; asks for the first control."""
        return {"step": 0, "odometry": [0.0, 0.0], "target": [], "landmarks": []}

    def on_reply(self, robot: str, body: Mapping[str, Any]) -> None:
        """A robot's control for the step after `step`, and its estimate at `step`."""
        if robot not in self.world.robots:
            return
        step = int(body["step"])
        if step < self.last_drive.get(robot, -1) or step > self.world.k:
            return  # an old control, or one from the future: not this run's
        self.last_drive[robot] = step
        self.controls[robot] = self.world.p.box().clip(np.asarray(body["u"], float))
        est = body["estimate"]
        if len(est) >= 2 and max(abs(est[0]), abs(est[1])) <= MAX_ESTIMATE_M:  # else not scored: not a position
            self.estimates[robot] = (float(est[0]), float(est[1]))
            if step in self.truth:
                self.errors[robot] = float(np.hypot(est[0] - self.truth[step][0], est[1] - self.truth[step][1]))

    def drop(self, robot: str) -> bool:
        if robot not in self.world.robots:
            return False
        for table in (self.world.robots, self.controls, self.last_drive, self.errors, self.estimates):
            table.pop(robot, None)
        return True

    def step(self) -> tuple[dict[str, dict[str, Any]], dict[str, Any]]:
        """One step: each robot's `track_sense` body and the `world` body."""
        self.count_late()
        sensed = self.world.step(self.controls)
        k = self.world.k
        self.truth[k] = self.world.target.copy()
        self.truth.pop(k - 50, None)
        detected = {rid: float(s.target is not None) for rid, s in sensed.items()}
        for rid, d in detected.items():
            self.detections[rid] += int(d)
        team = float(any(detected.values()))
        self.team_detections += int(team)
        metrics: dict[str, Any] = {
            "detected": detected,
            "beta_pct": {rid: 100.0 * self.detections[rid] / k for rid in self.world.robots},
            "error_m": dict(self.errors),
            "estimate_x_m": {rid: e[0] for rid, e in self.estimates.items()},
            "estimate_y_m": {rid: e[1] for rid, e in self.estimates.items()},
            "team_detected": team,
            "team_beta_pct": 100.0 * self.team_detections / k,
            "n_robots": float(len(self.world.robots)),
            "late_controls": float(self.late_controls),
            "controls_due": float(self.controls_due),
            "late": {rid: float(len(self.late.get(rid, []))) for rid in self.world.robots},
        }
        robots = {rid: [float(q[0]), float(q[1]), 0.0, float(q[2])] for rid, q in self.world.robots.items()}
        world = {"robots": robots, "metrics": metrics, "targets": {TARGET: [float(v) for v in self.world.target]}}
        return {rid: sense_body(k, s) for rid, s in sensed.items()}, world

