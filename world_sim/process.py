"""The world process of `camnet up`: a scenario's world side served on the
world clock over Zenoh.

It owns the clock and the TDMA roster. It waits until every robot's agent
and the monitor are up (and the world side is ready: its vehicles fly),
then ticks: the config's [[events]] at their times, the world side's
observations out (readings to each robot on `sense/<id>`, truth and scores
on `world`, vehicles on `vehicle`, a `clock` beacon), robots' replies in
(`cmd/<id>`). Agents that join and leave are seen through their liveliness
tokens (a robot whose token stays gone LOSS_GRACE_S while the world reaches
its router leaves the world: a stall of the world or the router takes every
token away for a moment, not the robots); `remove` and
`add` requests come on `ctl`. The world side's mode (`camnet.runtime.sides`)
decides when a tick publishes: a clock-driven world publishes what it
observes at t and then moves; a stepped one moves when its step is due
(waiting for every reply in lockstep) and publishes the new readings.
"""

from __future__ import annotations

import logging
import math
import threading
import time

import zenoh

from camnet.mesh import wire
from camnet.mesh.clock import beacon_due
from camnet.runtime.bus import LOSS_GRACE_S, Keys
from camnet.runtime.config import EventCfg, Team
from camnet.runtime.proc import Guard, Inbox, drain, log, subscribe_into, watch_liveliness
from camnet.runtime.scenario import Scenario
from camnet.runtime.sides import Notice, Observation, WorldSide

NAME = "world"
ROSTER_RATE_HZ = 1.0  # the slot table is republished this often, and on every change
LOCKSTEP_TIMEOUT_S = 5.0  # with lockstep, the longest the world waits for a robot's reply [s wall]
VEHICLE_NOTE_S = 5.0  # while waiting for vehicles, how often the log says so [s wall]
LINK_CHECK_S = 0.05  # how often the world asks its session whether it reaches the router [s wall]
STALLED_S = 0.5  # a gap this long between the world's own checks: it was held up itself [s wall]


class WorldProcess:
    """One run's world: `run()` it in the process that holds the session."""

    def __init__(self, cfg: Team, scenario: Scenario, side: WorldSide, session: zenoh.Session, run_id: str,
                 stop: threading.Event, *, start_timeout_s: float = 30.0) -> None:
        self.cfg, self.side, self.session, self.stop = cfg, side, session, stop
        self.codec = scenario.codec()
        self.sense_kind, self.reply_kind = scenario.SENSE, scenario.REPLY
        self.keys = Keys(run_id)
        self.start_timeout_s = start_timeout_s
        self.drops = wire.DropCounter()
        self.inbox = Inbox(self.drops)
        self.guard = Guard(NAME, self.drops)
        self.pub = {name: session.declare_publisher(k) for name, k in [
            ("clock", self.keys.clock), ("world", self.keys.world), ("event", self.keys.event),
            ("ctl", self.keys.ctl), ("roster", self.keys.roster), ("vehicle", self.keys.vehicle)]}
        self.sense: dict[str, zenoh.Publisher] = {}
        self.token = session.liveliness().declare_token(self.keys.alive("world"))
        self.subs = [subscribe_into(session, self.keys.cmd_all, self.inbox, self.reply_kind),
                     subscribe_into(session, self.keys.ctl, self.inbox, "ctl"),
                     watch_liveliness(session, self.keys.alive_all, self.inbox)]
        self.alive: set[str] = set()  # robots whose agent process is up
        self.gone: dict[str, tuple[int, float]] = {}  # robot -> (incarnation, wall time its token went)
        self.connected_since: float | None = time.monotonic()  # the router reached without a break since
        self.link_checked = 0.0
        self.monitor_up = False
        self.digest = cfg.digest()
        self.lost: dict[str, int] = {}  # robots taken out as lost -> the incarnation whose token went
        self.heard: dict[str, tuple[float, float, int]] = {}  # robot -> its last reply [s monotonic], longest gap
        # [s], replies so far
        self.last_check = time.monotonic()
        self.roster_sent = -1
        self.overruns = 0

    # --- messages in, one method per kind -----------------------------------

    def handle(self, tag: str, key: str, data: bytes) -> None:
        if tag == "alive":
            self.on_alive(key, data == b"+")
            return
        msg = self.codec.decode(data, self.drops, expect=tag)
        if msg is None:
            return
        if tag == self.reply_kind:
            self.on_reply(key, msg)
        elif tag == "ctl":
            self.on_ctl(msg)

    def on_alive(self, key: str, up: bool) -> None:
        role, name, incarnation = Keys.parse_alive(key)
        if role == "monitor":
            self.monitor_up = up
        elif role == "agent" and up:
            self.alive.add(name)
            back = self.gone.get(name)
            if back is not None and back[0] == incarnation:
                del self.gone[name]
                log(NAME, f"t={self.side.t_s:.2f}s {name}'s agent is back after "
                          f"{time.monotonic() - back[1]:.1f} s (its token came back): it stays")
            elif self.lost.get(name) == incarnation:
                self.heard_again(name)
            self.publish_roster(force=True)  # a joining agent learns its slot at once
        elif role == "agent":
            self.alive.discard(name)
            # only the process of the robot's current incarnation can take it out
            joined = self.side.roster.joined_of(name) if self.side.roster is not None else 0
            if joined in (None, incarnation):
                self.gone[name] = (incarnation, time.monotonic())

    def check_losses(self) -> None:
        """Take out each robot whose token has stayed gone LOSS_GRACE_S while
        the world reached its router (the time it could not does not count:
        a break of its own link takes every token away, not the robots)."""
        now = time.monotonic()
        if now - self.link_checked >= LINK_CHECK_S:
            self.link_checked = now
            if not any(True for _ in self.session.info.routers_zid()):
                if self.connected_since is not None:
                    log(NAME, f"t={self.side.t_s:.2f}s the router is out of reach: robots are not judged lost "
                              "until it is back", logging.WARNING)
                self.connected_since = None
            elif self.connected_since is None:
                self.connected_since = now
                log(NAME, f"t={self.side.t_s:.2f}s the router is back")
        if now - self.last_check > STALLED_S + self.side.dt_s / self.cfg.run.time_scale:  # held up itself (more
            # than a tick's sleep): nobody's silence counts
            self.connected_since = now if self.connected_since is not None else None
        self.last_check = now
        if self.connected_since is None:
            return
        if self.side.mode == "clock":  # a stepped world's robots reply to its readings: their silence is its own
            self.check_silence(now)
        for name, (incarnation, since) in list(self.gone.items()):
            joined = self.side.roster.joined_of(name) if self.side.roster is not None else 0
            if name in self.alive or joined not in (None, incarnation):
                del self.gone[name]  # back, or added again meanwhile (a new incarnation): not this loss
            elif now - max(since, self.connected_since) >= LOSS_GRACE_S:
                del self.gone[name]
                self.lost[name] = incarnation
                self.leave(name, "lost")

    def check_silence(self, now: float) -> None:
        """Take out each robot whose agent has sent no reply for the lease,
        the grace and a second (or three of its longest gaps between
        replies, where longer) while the world reached its router and ran,
        though its token stays: a router that
        lost the link to another host's router does not always take that
        host's tokens away (Zenoh 1.10, docs/notes.md), and a robot that
        cannot be heard must not stay in the world as if it were there."""
        assert self.connected_since is not None
        bound_base = self.cfg.zenoh.lease_ms / 1000 + LOSS_GRACE_S + 1.0
        for name, (last, longest, replies) in list(self.heard.items()):
            if name not in self.side.robots:
                del self.heard[name]
                continue
            if replies < 3:  # its pace is not known yet (a slow time scale spaces waypoints seconds apart)
                continue
            silent = now - max(last, self.connected_since)
            if silent >= max(bound_base, 3 * longest):
                del self.heard[name]
                self.gone.pop(name, None)
                joined = self.side.roster.joined_of(name) if self.side.roster is not None else None
                self.lost[name] = joined or 0
                log(NAME, f"t={self.side.t_s:.2f}s {name}'s agent has sent nothing for {silent:.1f} s, though its "
                          "token stays: taking it out as lost", logging.WARNING)
                self.leave(name, "lost")

    def out_of_world(self, robot: str) -> bool:
        return robot not in self.side.robots and robot not in self.side.joining

    def heard_again(self, robot: str) -> None:
        """A lost robot's agent heard again (its token, or a waypoint): back in
        (run.readmit_lost), or (refused) told to go, so it does not wait for ever."""
        if not self.cfg.run.readmit_lost or not self.out_of_world(robot):
            return
        del self.lost[robot]
        log(NAME, f"t={self.side.t_s:.2f}s {robot}'s agent is heard again after it was taken out as lost: "
                  "taking it back (run.readmit_lost)")
        notices = self.side.readmit(robot)
        self.notify(notices)
        if notices and notices[0].action == "refused" and self.out_of_world(robot):
            self.tell_to_go(robot)

    def tell_to_go(self, robot: str) -> None:
        """A robot out of the world for good: its agent exits on this (it would wait to be taken back)."""
        self.pub["ctl"].put(wire.encode("ctl", NAME, self.side.t_s, action="remove", robot=robot, args=[]))

    def on_reply(self, key: str, msg: wire.Message) -> None:
        if key.rsplit("/", 1)[-1] != msg.src:  # a robot answers for itself only
            return
        now = time.monotonic()
        last, longest, replies = self.heard.get(msg.src, (now, 0.0, 0))
        if msg.src in self.side.robots:
            self.heard[msg.src] = (now, max(longest, now - last), replies + 1)
            self.side.on_reply(msg.src, msg.body)
        elif msg.src in self.lost:  # a robot taken out for its silence, heard again
            self.heard_again(msg.src)

    def on_ctl(self, msg: wire.Message) -> None:
        """A request from outside (`camnet inject`): checked against the
        world as it is now, carried out (remove, add) or left to the agents
        (link changes), and answered with an event that repeats the
        request's id; kill and freeze are the launcher's to answer."""
        if msg.src in ("scenario", NAME):
            return  # the world's own [[events]] (done in `execute`), and the link changes it passed on
        b = msg.body
        action, robot, args, request = b["action"], b["robot"], b["args"], b["request"]
        if action in ("kill", "freeze"):
            return
        try:
            self.cfg.check_request(action, robot, args)
            if action != "add":
                known = self.side.robots + (self.side.joining + list(self.lost) if action == "remove" else [])
                self.cfg.check_request_robots(action, robot, args, known)
        except ValueError as err:
            self.answer(request, "refused", robot, str(err))
            return
        if action == "remove" and robot in self.lost and self.out_of_world(robot):
            del self.lost[robot]  # out already: it is not taken back when heard again
            self.answer(request, "accepted", robot, f"{robot} is out already (lost): it will not be taken back")
        elif action == "remove":
            self.notify(self.side.remove(robot, "removed"), request)
        elif action == "add":
            self.notify(self.side.add(robot, args), request)
        else:  # a link change: the agents carry out the world's copy, so a refused one is never done
            self.pub["ctl"].put(wire.encode("ctl", NAME, self.side.t_s, action=action, robot=robot, args=args,
                                            request=request))
            what = " ".join(part for part in (action, robot, *args) if part)
            self.answer(request, "accepted", robot, f"{what}: done by every agent's link emulator")

    def answer(self, request: str, action: str, robot: str, detail: str) -> None:
        self.event(action, robot, detail, request)
        log(NAME, f"t={self.side.t_s:.2f}s request {request or '-'}: {action} {robot} {detail}", logging.DEBUG)

    def drain(self) -> None:
        drain(self.inbox, self.guard, self.handle)
        self.check_losses()

    # --- what the world does ------------------------------------------------

    def event(self, action: str, robot: str = "", detail: str = "", request: str = "") -> None:
        self.pub["event"].put(wire.encode("event", NAME, self.side.t_s, action=action, robot=robot, detail=detail,
                                          request=request))

    def notify(self, notices: list[Notice], request: str = "") -> None:
        """Publish and log the world's notices (the first answers `request`)."""
        for n in notices:
            self.event(n.action, n.robot, n.detail, request)
            request = ""
            log(NAME, f"t={self.side.t_s:.2f}s {n.robot} {n.action}" + (f": {n.detail}" if n.detail else ""))
            if n.action in ("added", "left"):
                self.heard.pop(n.robot, None)  # a robot back in is judged from its new agent's first waypoint
                if n.action == "added" or n.detail != "lost":
                    self.lost.pop(n.robot, None)  # back in, or out for another reason: no readmission of it
                self.publish_roster()
                if self.side.roster is not None:
                    log(NAME, f"roster v{self.side.roster.version}: {self.side.roster.slots()}", logging.DEBUG)
            if n.action == "left":
                self.sense.pop(n.robot, None)

    def leave(self, robot: str, why: str) -> None:
        self.notify(self.side.remove(robot, why))
        if why not in ("lost", "removed"):  # a vehicle that failed, one not ready (a removal's ctl says it already)
            self.tell_to_go(robot)

    def add(self, robot: str, args: list[str]) -> None:
        self.notify(self.side.add(robot, args))

    def execute(self, ev: EventCfg) -> None:
        """A scripted event at its time: the world acts on removals and adds
        itself; the launcher acts on kill/freeze, the agents on link changes
        (via ctl)."""
        self.pub["ctl"].put(wire.encode("ctl", "scenario", self.side.t_s, action=ev.action, robot=ev.robot,
                                        args=ev.ctl_args()))
        if ev.action == "remove":
            self.leave(ev.robot, "removed")
        elif ev.action == "add":
            self.add(ev.robot, ev.ctl_args())

    def watch(self) -> None:
        notices, leaving = self.side.watch()
        self.notify(notices)
        for robot, why in leaving:
            self.leave(robot, why)

    def publish_roster(self, force: bool = False) -> None:
        """The slot table: on every change, and when `force`d (periodically,
        so a node that missed one, or joined late, catches up)."""
        roster = self.side.roster
        if roster is not None and (force or roster.version != self.roster_sent):
            self.roster_sent = roster.version
            self.pub["roster"].put(wire.encode("roster", NAME, self.side.t_s, **roster.body(), config=self.digest))

    def roster_due(self) -> bool:
        """True on the tick where the once-a-second republication (keyed to t = 0) falls."""
        t, dt = self.side.t_s, self.side.dt_s
        return t < dt / 2 or math.floor(t * ROSTER_RATE_HZ + 1e-9) > math.floor((t - dt) * ROSTER_RATE_HZ + 1e-9)

    def publish(self, obs: Observation) -> None:
        """An observation out: roster, readings, the clock beacon, then the monitor's messages."""
        self.notify(obs.notices)
        self.publish_roster(force=self.roster_due())
        for robot, body in obs.senses.items():
            if robot not in self.sense:
                self.sense[robot] = self.session.declare_publisher(self.keys.sense(robot))
            self.sense[robot].put(self.codec.encode(self.sense_kind, NAME, obs.t_s, **body))
        if beacon_due(obs.t_s, self.side.dt_s):
            self.pub["clock"].put(wire.encode("clock", NAME, obs.t_s, running=True, sent_mono_s=time.monotonic()))
        if obs.vehicles:
            self.pub["vehicle"].put(wire.encode("vehicle", NAME, obs.t_s, vehicles=obs.vehicles))
        if obs.world is not None:
            world = {**obs.world, "metrics": {**obs.world["metrics"], "overruns": float(self.overruns)}}
            t_s = obs.t_s if obs.world_t_s is None else obs.world_t_s
            self.pub["world"].put(wire.encode("world", NAME, t_s, **world))

    # --- the run ------------------------------------------------------------

    def wait_for_team(self) -> None:
        """Until every start-roster robot's agent and the monitor are alive,
        so the clock starts with everyone listening (at most `start_timeout_s`)."""
        deadline = time.monotonic() + self.start_timeout_s
        sent = 0.0
        while not self.stop.is_set() and time.monotonic() < deadline:
            self.drain()
            if self.alive >= set(self.cfg.roster) and self.monitor_up:
                break
            if time.monotonic() - sent >= 1 / ROSTER_RATE_HZ:  # for a host that joins before the clock runs
                sent = time.monotonic()
                self.publish_roster(force=True)
            time.sleep(0.02)
        missing = set(self.cfg.roster) - self.alive
        if missing:
            log(NAME, f"starting without {sorted(missing)} (not alive after {self.start_timeout_s:.0f} s)",
                logging.WARNING)
            for robot in sorted(missing):  # the terminal's too: a host that starts late is a common cause
                self.event("absent", robot, f"its agent is not up after {self.start_timeout_s:.0f} s: the clock "
                                            "starts without it, and it takes its slot when it comes")

    def wait_until_ready(self) -> None:
        """Until the world side may start its clock (its vehicles fly), at
        most the side's `ready_bound_s`; then a robot still not ready leaves
        with the reason (its vehicle is landed), so the clock never runs with
        a robot whose vehicle is not flying."""
        start = time.monotonic()
        deadline = start + self.side.ready_bound_s()
        last_note = 0.0
        while not self.stop.is_set():
            self.drain()
            self.watch()
            ready, waiting_for = self.side.ready()
            if ready:
                break
            if time.monotonic() >= deadline:
                for robot, why in self.side.unready():
                    log(NAME, f"{robot}: {why}; taken out before the clock starts", logging.WARNING)
                    self.leave(robot, why)
                break
            if time.monotonic() - last_note > VEHICLE_NOTE_S:
                last_note = time.monotonic()
                log(NAME, f"{waiting_for} ({time.monotonic() - start:.0f} s of at most "
                          f"{deadline - start:.0f} s)")
            time.sleep(0.1)
        self.watch()

    def pace(self, t_s: float, wall0: float) -> float:
        """Sleep until world time t_s is due; a tick late by more than one
        tick lets world time slip against the wall rather than catch up in
        a burst, which would jump every agent's clock over its TDMA slot.
        Returns the (moved) wall time of world time 0."""
        scale = self.cfg.run.time_scale
        lag = wall0 + t_s / scale - time.monotonic()
        if lag > 0:
            self.stop.wait(lag)
        elif lag < -self.side.dt_s / scale:
            self.overruns += 1
            wall0 -= lag
        return wall0

    def wait_for_replies(self) -> None:
        deadline = time.monotonic() + LOCKSTEP_TIMEOUT_S
        while not self.stop.is_set() and time.monotonic() < deadline and self.side.awaiting():
            time.sleep(0.001)
            self.drain()

    def run(self) -> int:
        side, scale = self.side, self.cfg.run.time_scale
        try:
            self.wait_for_team()
            self.wait_until_ready()
            self.event("start", "", f"seed {self.cfg.run.seed}, {len(self.cfg.roster)} robots, time x{scale}")
            log(NAME, f"clock started: {side.ticks} ticks of {side.dt_s} s ({self.cfg.run.duration_s:.0f} s of "
                      f"world time) at x{scale}")
            pending = sorted(self.cfg.events, key=lambda e: e.t_s)
            start = side.start()
            if start.senses or start.world is not None:
                self.publish(start)
            wall0 = clock0 = time.monotonic()
            for _ in range(side.ticks):
                if self.stop.is_set():
                    break
                # a clock-driven world publishes at t, a stepped one at its next step
                wall0 = self.pace(side.t_s + (side.dt_s if side.mode == "stepped" else 0.0), wall0)
                self.drain()
                if side.lockstep:
                    self.wait_for_replies()
                while pending and pending[0].t_s <= side.t_s + 1e-9:
                    self.execute(pending.pop(0))
                self.watch()
                if side.mode == "clock":
                    self.publish(side.observe())
                    side.advance()
                else:
                    self.publish(side.advance())
            if side.mode == "stepped":  # the last replies and estimates
                time.sleep(min(0.5, 2 * side.dt_s / scale))
                self.drain()
            self.finish(clock0)
        finally:
            for s in self.subs:
                s.undeclare()
            self.token.undeclare()
        return 0

    def finish(self, clock0: float) -> None:
        """The clock's end: `clock0` is when it started [s monotonic], so the end event's wall time is the whole
        run's (the ticks it let slip included)."""
        self.pub["clock"].put(wire.encode("clock", NAME, self.side.t_s, running=False, sent_mono_s=time.monotonic()))
        note, lines = self.side.end_notes()
        self.event("end", "", f"{time.monotonic() - clock0:.1f} s wall, {self.overruns} overruns, "
                              + (f"{note}, " if note else "") + f"{self.drops.total} bad messages")
        log(NAME, f"clock stopped at t={self.side.t_s:.2f}s ({self.overruns} ticks late, "
                  f"{dict(self.drops.by_reason)} dropped)")
        for line in lines:
            log(NAME, line)
        time.sleep(0.2)  # let the last messages leave before the session closes

