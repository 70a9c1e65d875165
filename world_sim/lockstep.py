"""The world process of a stepped scenario (tracking, stereo): a referee
(`Referee`: the scenario's truth, sensing and scoring, messages in and out)
served on the world clock over Zenoh. `camnet sim` runs the same referees
in process (`camnet.lockstep_sim`).

Step k (world time k dt): the referee applies what each robot last sent
(holding a late one: counted per robot), steps the truth and sends each
robot its readings (the referee's `SENSE` kind); the robot replies with its
`DRIVE` message for step k + 1. With the config's `lockstep` the world
waits for every robot's reply before it steps (at most
`LOCKSTEP_TIMEOUT_S`), so a run does not depend on the machine's timing and
gives camnet sim's result (the experiments use it). Step 0 is the robots'
first reply, from their priors, before anything moves.
"""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Mapping
from typing import Any, Protocol

import zenoh
from camnet.mesh import wire

from camnet.config import SteppedTeam
from camnet.proc import Guard, log, subscribe_into, wait_for_team, watch_liveliness
from camnet.proc import drain as drain_queue
from camnet.zenoh_conf import Keys

NAME = "world"
LOCKSTEP_TIMEOUT_S = 5.0  # with lockstep, the longest the world waits for a robot's reply [s wall]


class Referee(Protocol):
    SENSE: str  # the kind of the readings the world sends each robot
    DRIVE: str  # the kind of a robot's reply
    last_drive: dict[str, int]  # robot -> step of its last reply
    late: dict[str, list[int]]  # robot -> steps that moved on a held reply

    @property
    def t_s(self) -> float: ...

    @property
    def k(self) -> int: ...

    @property
    def robots(self) -> list[str]: ...

    @property
    def late_controls(self) -> int: ...

    def first_sense(self, robot: str) -> bytes: ...

    def on_drive(self, robot: str, body: Mapping[str, Any]) -> None: ...

    def remove(self, robot: str) -> bool: ...

    def step(self) -> tuple[dict[str, bytes], bytes]: ...


def serve(cfg: SteppedTeam, session: zenoh.Session, run_id: str, stop: threading.Event,
          ref: Referee, what: str, *, start_timeout_s: float = 30.0) -> int:
    keys = Keys(run_id)
    inbox: queue.Queue[tuple[str, str, bytes]] = queue.Queue()
    drops = wire.DropCounter()
    pub = {name: session.declare_publisher(k) for name, k in
           [("clock", keys.clock), ("world", keys.world), ("event", keys.event), ("ctl", keys.ctl)]}
    sense = {rid: session.declare_publisher(keys.sense(rid)) for rid in ref.robots}
    token = session.liveliness().declare_token(keys.alive("world"))
    subs = [subscribe_into(session, keys.cmd_all, inbox, ref.DRIVE),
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
        if tag == ref.DRIVE and key.rsplit("/", 1)[-1] == msg.src:
            ref.on_drive(msg.src, dict(msg.body))
        elif tag == "ctl" and msg.body["action"] == "remove" and msg.src != "scenario":
            leave(msg.body["robot"], "removed")

    guard = Guard(NAME, drops)

    def drain() -> None:
        drain_queue(inbox, guard, handle)

    wait_for_team(NAME, cfg.roster, alive, lambda: monitor_up, drain, stop, start_timeout_s)
    dt, scale = cfg.dt, cfg.run.time_scale
    lockstep = cfg.section.lockstep
    event("start", "", f"seed {cfg.run.seed}, {len(cfg.roster)} {what}, {cfg.steps} steps, time x{scale}")
    log(NAME, f"clock started: {cfg.steps} steps of {dt} s at x{scale}")
    pending = sorted(cfg.events, key=lambda e: e.t_s)
    pub["clock"].put(wire.encode("clock", NAME, 0.0, running=True))
    for rid in list(sense):
        sense[rid].put(ref.first_sense(rid))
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
        if lockstep:  # wait for every robot's reply for this step, as camnet sim does
            deadline = time.monotonic() + LOCKSTEP_TIMEOUT_S
            while not stop.is_set() and time.monotonic() < deadline and any(
                    ref.last_drive.get(rid, -1) != ref.k for rid in ref.robots):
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
    time.sleep(min(0.5, 2 * dt / scale))  # the last replies and estimates
    drain()
    pub["clock"].put(wire.encode("clock", NAME, ref.t_s, running=False))
    event("end", "", f"{time.monotonic() - wall0:.1f} s wall, {overruns} overruns, {ref.late_controls} late "
                     f"replies, {drops.total} bad messages")
    log(NAME, f"clock stopped at step {ref.k} ({overruns} steps late, {dict(drops.by_reason)} dropped)")
    for rid, steps in sorted(ref.late.items()):
        log(NAME, f"{rid}: {len(steps)} late replies, at steps {steps[:20]}{' ...' if len(steps) > 20 else ''}")
    time.sleep(0.2)
    for s in subs:
        s.undeclare()
    token.undeclare()
    return 0
