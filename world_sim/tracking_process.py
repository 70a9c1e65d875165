"""The world of a tracking run (`scenario = "tracking"`): `TrackingWorld`'s
truth and sensing stepped on the world clock, in the world process of
`camnet up` and in `camnet sim` alike (`Referee` is the part both share:
messages in, messages out).

Step k (world time k dt): every robot moves by the control it last sent
(held when its control for this step is late: counted as `late_controls`),
the target moves, and each robot gets a `track_sense` message with step k's
odometry (of the control actually applied), target and landmark readings. It
replies with a `drive` message: its control for step k + 1 and its target
estimate after step k's update, which the world scores against the truth.
With `tracking.lockstep` the world waits for every robot's control before
it steps (at most `world_sim.lockstep.LOCKSTEP_TIMEOUT_S`), so a run does not depend on the
machine's timing and gives camnet sim's result (the experiments use it).
The `world` message of step k carries the truth and the scores: detected per
robot and for the team (any robot measured the target), the running
detection percentages beta, and each robot's last target estimate and its
position error (both of the step before: the estimate of step k arrives
with the control for step k + 1).
"""

from __future__ import annotations

import threading
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt
import zenoh
from camnet.mesh import wire
from camnet.world_sim.lockstep import serve
from camnet.world_sim.tracking import TrackingWorld, sense_body

from camnet.tracking_config import TrackingConfig

FloatArray = npt.NDArray[np.float64]
NAME = "world"
TARGET = "t1"
MAX_ESTIMATE_M = 1e6


@dataclass
class Referee:
    cfg: TrackingConfig
    world: TrackingWorld = field(init=False)
    controls: dict[str, FloatArray] = field(init=False)
    last_drive: dict[str, int] = field(default_factory=dict)  # robot -> step of its last control
    errors: dict[str, float] = field(default_factory=dict)  # robot -> error of its last estimate [m]
    estimates: dict[str, tuple[float, float]] = field(default_factory=dict)  # robot -> its last estimate [m]
    detections: dict[str, int] = field(default_factory=dict)
    team_detections: int = 0
    late: dict[str, list[int]] = field(default_factory=dict)  # robot -> steps whose control was late
    truth: dict[int, FloatArray] = field(default_factory=dict)  # step -> target truth

    def __post_init__(self) -> None:
        p = self.cfg.params()
        self.world = TrackingWorld(p, self.cfg.run.seed, {r.id: np.array(r.start, float) for r in self.cfg.robots},
                                   target=np.array(self.cfg.tracking.target_start, float))
        self.controls = {rid: np.zeros(2) for rid in self.world.robots}
        self.detections = {rid: 0 for rid in self.world.robots}
        self.truth[0] = self.world.target.copy()

    SENSE = "track_sense"
    DRIVE = "drive"

    @property
    def t_s(self) -> float:
        return self.world.k * self.cfg.tracking.dt

    @property
    def k(self) -> int:
        return self.world.k

    @property
    def robots(self) -> list[str]:
        return list(self.world.robots)

    def first_sense(self, robot: str) -> bytes:
        """Step 0's message: no readings yet; asks for the first control."""
        return wire.encode(self.SENSE, NAME, 0.0, step=0, odometry=[0.0, 0.0], target=[], landmarks=[])

    def on_drive(self, robot: str, body: Mapping[str, Any]) -> None:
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

    @property
    def late_controls(self) -> int:
        """Steps, over all robots, that moved on a held control (its new one was late)."""
        return sum(map(len, self.late.values()))

    def remove(self, robot: str) -> bool:
        if robot not in self.world.robots:
            return False
        for table in (self.world.robots, self.controls, self.last_drive, self.errors, self.estimates):
            table.pop(robot, None)
        return True

    def step(self) -> tuple[dict[str, bytes], bytes]:
        """One step: each robot's `track_sense` message and the `world` message."""
        k = self.world.k
        for rid in self.world.robots:
            if self.last_drive.get(rid, -1) != k:
                self.late.setdefault(rid, []).append(k + 1)
        sensed = self.world.step(self.controls)
        k = self.world.k
        self.truth[k] = self.world.target.copy()
        self.truth.pop(k - 50, None)
        t = self.t_s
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
            "late": {rid: float(len(self.late.get(rid, []))) for rid in self.world.robots},
        }
        robots = {rid: [float(q[0]), float(q[1]), 0.0, float(q[2])] for rid, q in self.world.robots.items()}
        world = wire.encode("world", NAME, t, robots=robots, metrics=metrics,
                            targets={TARGET: [float(v) for v in self.world.target]})
        return {rid: wire.encode("track_sense", NAME, t, **sense_body(k, s)) for rid, s in sensed.items()}, world


def run(cfg: TrackingConfig, session: zenoh.Session, run_id: str, stop: threading.Event, *,
        start_timeout_s: float = 30.0) -> int:
    return serve(cfg, session, run_id, stop, Referee(cfg), "trackers", start_timeout_s=start_timeout_s)
