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
it steps (at most `LOCKSTEP_TIMEOUT_S`), so a run does not depend on the
machine's timing and gives camnet sim's result (the experiments use it).
The `world` message of step k carries the truth and the scores: detected per
robot and for the team (any robot measured the target), the running
detection percentages beta, and each robot's last target estimate and its
position error (both of the step before: the estimate of step k arrives
with the control for step k + 1).
"""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt
import zenoh

from camnet.proc import Guard, log, subscribe_into, wait_for_team, watch_liveliness
from camnet.proc import drain as drain_queue
from camnet.tracking_config import TrackingConfig
from camnet.zenoh_conf import Keys
from mesh import wire
from world_sim.tracking import Sensed, TrackingWorld

FloatArray = npt.NDArray[np.float64]
NAME = "world"
TARGET = "t1"
MAX_ESTIMATE_M = 1e6
LOCKSTEP_TIMEOUT_S = 5.0  # with tracking.lockstep, the longest the world waits for a control [s wall]


def sense_body(step: int, s: Sensed) -> dict[str, Any]:
    """A robot's readings as the `track_sense` message carries them."""
    return {"step": step, "odometry": [float(v) for v in s.odometry],
            "target": [] if s.target is None else [float(v) for v in s.target],
            "landmarks": [[float(i), float(z[0]), float(z[1])] for i, z in sorted(s.landmarks.items())]}


def sensed_from(body: Mapping[str, Any]) -> tuple[int, FloatArray, FloatArray | None, dict[int, FloatArray]]:
    """(step, odometry, target reading or None, landmark index -> reading) of a `track_sense` body."""
    target = body["target"]
    return (int(body["step"]), np.asarray(body["odometry"], float), np.asarray(target, float) if target else None,
            {int(r[0]): np.array(r[1:], float) for r in body["landmarks"]})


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

    @property
    def t_s(self) -> float:
        return self.world.k * self.cfg.tracking.dt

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
    keys = Keys(run_id)
    inbox: queue.Queue[tuple[str, str, bytes]] = queue.Queue()
    ref = Referee(cfg)
    drops = wire.DropCounter()
    pub = {name: session.declare_publisher(k) for name, k in
           [("clock", keys.clock), ("world", keys.world), ("event", keys.event), ("ctl", keys.ctl)]}
    sense = {rid: session.declare_publisher(keys.sense(rid)) for rid in ref.world.robots}
    token = session.liveliness().declare_token(keys.alive("world"))
    subs = [subscribe_into(session, keys.cmd_all, inbox, "drive"),
            subscribe_into(session, keys.ctl, inbox, "ctl"),
            watch_liveliness(session, keys.alive_all, inbox)]
    alive: set[str] = set()
    monitor_up = False

    def event(action: str, robot: str = "", detail: str = "") -> None:
        pub["event"].put(wire.encode("event", NAME, ref.t_s, action=action, robot=robot, detail=detail))

    def leave(robot: str, why: str) -> None:
        if ref.remove(robot):
            sense.pop(robot, None)
            event("left", robot, why)
            log(NAME, f"t={ref.t_s:.2f}s {robot} left the world ({why})")

    def handle(tag: str, key: str, data: bytes) -> None:
        nonlocal monitor_up
        if tag == "alive":
            role, name, _ = Keys.parse_alive(key)
            if role == "agent":
                if data == b"+":
                    alive.add(name)
                else:
                    alive.discard(name)
                    leave(name, "lost")
            elif role == "monitor":
                monitor_up = data == b"+"
            return
        msg = wire.decode(data, drops, expect=tag)
        if msg is None:
            return
        if tag == "drive" and key.rsplit("/", 1)[-1] == msg.src:
            ref.on_drive(msg.src, dict(msg.body))
        elif tag == "ctl" and msg.body["action"] == "remove" and msg.src != "scenario":
            leave(msg.body["robot"], "removed")

    guard = Guard(NAME, drops)

    def drain() -> None:
        drain_queue(inbox, guard, handle)

    wait_for_team(NAME, cfg.roster, alive, lambda: monitor_up, drain, stop, start_timeout_s)
    dt, scale = cfg.tracking.dt, cfg.run.time_scale
    event("start", "", f"seed {cfg.run.seed}, {len(cfg.roster)} trackers, {cfg.steps} steps, time x{scale}")
    log(NAME, f"clock started: {cfg.steps} steps of {dt} s at x{scale}")
    pending = sorted(cfg.events, key=lambda e: e.t_s)
    # Step 0: the robots' first control, from their priors, before anything moves.
    pub["clock"].put(wire.encode("clock", NAME, 0.0, running=True))
    for rid in list(sense):
        sense[rid].put(wire.encode("track_sense", NAME, 0.0, step=0, odometry=[0.0, 0.0], target=[], landmarks=[]))
    wall0 = time.monotonic()
    overruns = 0
    for k in range(1, cfg.steps + 1):
        if stop.is_set():
            break
        lag = wall0 + k * dt / scale - time.monotonic()
        if lag > 0:
            stop.wait(lag)
        elif lag < -dt / scale:
            overruns += 1
            wall0 -= lag
        drain()
        if cfg.tracking.lockstep:  # wait for every robot's control for this step, as camnet sim does
            deadline = time.monotonic() + LOCKSTEP_TIMEOUT_S
            while not stop.is_set() and time.monotonic() < deadline and any(
                    ref.last_drive.get(rid, -1) != ref.world.k for rid in ref.world.robots):
                time.sleep(0.001)
                drain()
        while pending and pending[0].t_s <= ref.t_s + 1e-9:
            ev = pending.pop(0)
            pub["ctl"].put(wire.encode("ctl", "scenario", ref.t_s, action=ev.action, robot=ev.robot,
                                       args=ev.ctl_args()))
            if ev.action == "remove":
                leave(ev.robot, "removed")
        senses, world_msg = ref.step()
        for rid, data in senses.items():
            sense[rid].put(data)
        pub["clock"].put(wire.encode("clock", NAME, ref.t_s, running=True))
        pub["world"].put(world_msg)
    time.sleep(min(0.5, 2 * dt / scale))  # the last controls and estimates
    drain()
    pub["clock"].put(wire.encode("clock", NAME, ref.t_s, running=False))
    event("end", "", f"{time.monotonic() - wall0:.1f} s wall, {overruns} overruns, {ref.late_controls} late "
                     f"controls, {drops.total} bad messages")
    log(NAME, f"clock stopped at step {ref.world.k} ({overruns} steps late, {dict(drops.by_reason)} dropped)")
    for rid, steps in sorted(ref.late.items()):
        log(NAME, f"{rid}: {len(steps)} late controls, at steps {steps[:20]}{' ...' if len(steps) > 20 else ''}")
    time.sleep(0.2)
    for s in subs:
        s.undeclare()
    token.undeclare()
    return 0
