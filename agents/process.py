"""The agent process: one robot's side (controller, estimator, mesh node)
over Zenoh.

A thin shell: Zenoh callbacks only enqueue; this loop hands the world's
readings, air frames, rosters and link requests to the robot, keeps a
world-clock estimate from the world's clock beacons, and calls `tick` when
the robot next has work (its TDMA slot, a delivery, a control step),
publishing what comes back. In a stepped scenario the robot answers each
reading at once, and a reading is a clock beacon too. It ends when the
world clock stops, when the robot is removed from the world, or on
SIGINT/SIGTERM.
"""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Callable
from pathlib import Path

import zenoh

from camnet.mesh import wire
from camnet.mesh.clock import ClockSync, beacon_period_s
from camnet.mesh.links import Delivery
from camnet.mesh.node import MAX_FRAME_LAG, MAX_FRAME_LEAD
from camnet.mesh.roster import slots_from_body
from camnet.runtime.bus import Keys
from camnet.runtime.config import Team
from camnet.runtime.proc import Guard, Inbox, drain, log, subscribe_into, subscribe_stamped
from camnet.runtime.scenario import Scenario
from camnet.runtime.sides import RobotSide

POLL_S = 0.5  # the longest the loop sleeps without looking at its clock (and how late a stop can be seen)
WAKE = ("wake", "", b"")  # an inbox item that only wakes the loop (a beacon came while it had no clock)
LINKS_LOG_HEADER = "t_s,frame,sender,distance_m,delivered,reason,latency_s\n"  # logs/links-<robot>.csv


class AgentProcess:
    """One robot's process: `run()` it in the process that holds the session."""

    def __init__(self, cfg: Team, scenario: Scenario, robot: RobotSide, robot_id: str, session: zenoh.Session,
                 run_id: str, stop: threading.Event, *, joined: int = 0, links_log: Path | None = None) -> None:
        """`joined` > 0: the robot joined the run at that roster version; it
        starts without a slot and takes the one a roster of that version or
        later gives it (a re-added robot's old slot may belong to another).
        `links_log`: where to append every link decision (mesh.link_log)."""
        self.cfg, self.robot, self.robot_id, self.stop = cfg, robot, robot_id, stop
        self.codec = scenario.codec()
        self.stepped = scenario.mode == "stepped"
        self.sense_kind, self.reply_kind = scenario.SENSE, scenario.REPLY
        self.name = f"agent {robot_id}"
        if joined > 0:
            robot.node.leave_slot(min_version=joined)
        self.drops = robot.node.stats.wire_drops
        self.guard = Guard(self.name, self.drops)
        keys = Keys(run_id)
        self.inbox = Inbox(self.drops)
        self.air_pub = session.declare_publisher(keys.air(robot_id), congestion_control=zenoh.CongestionControl.DROP)
        self.cmd_pub = session.declare_publisher(keys.cmd(robot_id))
        self.tel_pub = session.declare_publisher(keys.telemetry(robot_id))
        self.event_pub = session.declare_publisher(keys.exit(robot_id))
        # Air frames, every robot's several times a second, wait in Zenoh's own queue (no Python callback, no
        # wake of this loop for each) and are taken in at the loop's next turn: the robot reads its table only
        # at its slot and control steps, and the frames due by then are in it (the node needs no wake for
        # deliveries). The ring keeps the last MAX_FRAME_LAG + MAX_FRAME_LEAD frames of every slot: what it
        # lets go when this process falls that far behind is what the node would drop as out of time.
        robot.node.wake_for_deliveries = False
        self.air = session.declare_subscriber(
            keys.air_all, zenoh.handlers.RingChannel((MAX_FRAME_LAG + MAX_FRAME_LEAD) * max(1, cfg.n_slots)))
        self.own_air = keys.air(robot_id)
        # A clock-driven robot acts on its readings at its own steps: they wait in a ring of their own too (the
        # newest matter), where a stepped robot, which answers each at once, is woken by each.
        self.senses = session.declare_subscriber(keys.sense(robot_id), zenoh.handlers.RingChannel(16)) \
            if not self.stepped else subscribe_into(session, keys.sense(robot_id), self.inbox, self.sense_kind)
        # Beacons (stamped as they arrive) and the world's roster wait in a queue of their own, in the order
        # they came, to be taken in at the loop's next turn. They wake it only while it needs them at once: a
        # beacon while it has no clock to go by (before the first, or held), a roster while the robot holds no
        # slot (a joiner waiting for one). A beacon a fifth of a second would otherwise double a large team's
        # turns, and the roster's republication each second woke the whole team at once (issue 16: at 50
        # robots and 4 Hz the slots of the second's first 50 ms missed 64 % where it fell, 29 % where not).
        self.beacons: queue.SimpleQueue[tuple[str, str, bytes]] = queue.SimpleQueue()
        self.wake_for_beacons = True
        self.subs = [
            subscribe_stamped(session, keys.clock, _Route(self, lambda: self.wake_for_beacons), "clock"),
            self.senses,
            self.air,
            subscribe_into(session, keys.ctl, self.inbox, "ctl"),
            subscribe_into(session, keys.roster,
                           _Route(self, lambda: self.wake_for_beacons or self.robot.node.slot < 0), "roster"),
        ]
        self.token = session.liveliness().declare_token(keys.alive("agent", f"{robot_id}/{joined}"))  # per incarnation
        # Clock messages are sync beacons; between them the loop extrapolates the
        # world clock (at most two beacon periods past the last beacon, then it waits
        # for the world) and wakes at the robot's next slot, delivery or control step.
        # A beacon held up longer than that cap on its way is dropped (mesh.clock).
        ahead_s = 2 * beacon_period_s(cfg.tick_s)
        self.clock = ClockSync(time_scale=cfg.run.time_scale, max_ahead_s=ahead_s,
                               stale_after_s=ahead_s / cfg.run.time_scale)
        self.now_s = 0.0  # world time of the last tick; never goes back
        self.digest = cfg.digest()
        self.links_log = None
        if links_log is not None:
            self.links_log = links_log.open("a", buffering=1)  # a line at a time: a killed agent loses none
            if self.links_log.tell() == 0:
                self.links_log.write(LINKS_LOG_HEADER)
            robot.node.on_decision = self.log_decision

    # --- messages in, one method per kind; each returns why to exit, if it should

    def handle(self, tag: str, key: str, data: bytes) -> str | None:
        if tag == "wake":
            return self.take_beacons()
        msg = self.codec.decode(data, self.drops, expect=tag)
        if msg is None:
            return None
        if tag == self.sense_kind:
            return self.on_sense(msg)
        if tag == "clock":
            return self.on_clock(msg, float(key))
        return {"roster": self.on_roster, "ctl": self.on_ctl}[tag](msg)

    def take_beacons(self) -> str | None:
        """The beacons and rosters that arrived since the last turn, in order (a beacon's arrival stamped as
        it came)."""
        return drain(self.beacons, self.guard, self.handle)

    def take_in(self) -> None:
        """The readings (clock-driven robots) and air frames queued since the last turn, to the robot (its link
        emulator decides which frames it hears)."""
        if not self.stepped:
            while (sample := self.senses.try_recv()) is not None:
                msg = self.codec.decode(sample.payload.to_bytes(), self.drops, expect=self.sense_kind)
                if msg is not None:
                    self.guard(self.on_sense, msg)
        est = self.clock.now(time.monotonic())
        t_s = None if est is None else max(est, self.now_s)
        while (sample := self.air.try_recv()) is not None:
            key = str(sample.key_expr)
            if key == self.own_air:
                continue
            if t_s is None:
                self.drops.count("before_clock")  # no world time yet to judge the frame by
            else:
                self.guard(self.robot.on_air, t_s, sample.payload.to_bytes(), key.rsplit("/", 1)[-1])

    def on_sense(self, msg: wire.Message) -> str | None:
        if msg.src != "world":
            self.drops.count("sense_not_from_world")
            return None
        if self.stepped:  # it reads its teammates' estimates as it answers: the frames due by now first
            self.take_in()
            est = self.clock.now(time.monotonic())
            self.robot.node.deliver_due(max(self.now_s, est if est is not None else 0.0, msg.t_s))
            # the world applies the reply at its next step: answer at once. The
            # readings are stamped with world time as they leave the world, so
            # they are a clock beacon too (the own estimate is stamped with it,
            # and a frame must not be older than what it carries).
            self.clock.beacon(msg.t_s, time.monotonic())
        reply = self.robot.on_sense(msg.t_s, msg.body)
        if reply is not None:
            self.cmd_pub.put(self.codec.encode(self.reply_kind, self.robot_id, msg.t_s, **reply))
        return None

    def on_roster(self, msg: wire.Message) -> str | None:
        if msg.src != "world":
            self.drops.count("roster_not_from_world")
            return None
        if msg.body["config"] and msg.body["config"] != self.digest:
            return (f"the world's config differs from this agent's (digest {msg.body['config']} against "
                    f"{self.digest}): every host needs the same config")
        before = self.robot.node.slot
        self.robot.on_roster(msg.body["version"], slots_from_body(msg.body))
        if self.robot.node.slot != before:
            if before >= 0 and self.robot.node.slot < 0:  # the world took it out (lost, say after a long stall)
                if not self.cfg.run.readmit_lost:
                    return "no longer in the world's roster"
                # its next waypoint tells the world it is heard again; the world takes it back (its launcher
                # then starts a new process for it) or says remove
                log(self.name, f"t={msg.t_s:.2f}s taken out of the world's roster: waiting to be taken back "
                               "(run.readmit_lost)")
                return None
            log(self.name, f"t={msg.t_s:.2f}s slot {self.robot.node.slot} of {self.cfg.n_slots}")
        return None

    def on_ctl(self, msg: wire.Message) -> str | None:
        """A removal of this robot ends the process; a link change is
        carried out when it comes from the world (which checked it) or its
        [[events]], never straight from `camnet inject`."""
        b = msg.body
        if b["action"] == "remove" and b["robot"] == self.robot_id:
            return "removed from the world"
        if msg.src in ("world", "scenario"):
            self.robot.node.apply_ctl(b["action"], b["robot"], b["args"])
        return None

    def on_clock(self, msg: wire.Message, arrived: float) -> str | None:
        if not msg.body["running"]:
            return "world clock stopped"
        if not self.clock.beacon(msg.t_s, arrived, msg.body["sent_mono_s"]):
            self.drops.count("stale_beacon")  # held up on its way (this process was stopped): not the time now
        return None

    def log_decision(self, sender: str, frame: int, distance_m: float, verdict: Delivery) -> None:
        assert self.links_log is not None
        self.links_log.write(f"{self.now_s:.3f},{frame},{sender},{distance_m!r},{int(verdict.delivered)},"
                             f"{verdict.reason},{verdict.latency_s!r}\n")

    # --- the robot's own time -------------------------------------------------

    def tick(self, t_s: float) -> None:
        out = self.robot.tick(t_s)
        if out.air is not None:
            self.air_pub.put(out.air)
        if out.cmd is not None:
            self.cmd_pub.put(self.codec.encode(self.reply_kind, self.robot_id, t_s, **out.cmd))
        if out.telemetry is not None:
            self.tel_pub.put(wire.encode("telemetry", self.robot_id, t_s, values=out.telemetry, heard=out.heard))

    def run(self) -> int:
        slot = self.robot.node.slot
        log(self.name, f"up, slot {slot} of {self.cfg.n_slots}" if slot >= 0
            else "up, waiting for the world's roster to give a slot")
        reason = "stopped"
        due = time.monotonic()  # when the loop meant to turn next
        turns = 0
        try:
            while not self.stop.is_set():
                turns += 1
                mono = time.monotonic()
                why = self.take_beacons()  # those that came before a stop too, so none of them lifts its hold
                if why is not None:
                    reason = why
                    break
                if mono - due > self.clock.stale_after_s:  # overslept: stopped or starved, wait for a beacon
                    self.clock.hold()
                est = self.clock.now(mono)
                self.wake_for_beacons = est is None
                # Sleep until the next wake, measured from the later of the estimate
                # and the last tick: when a beacon moves the estimate back, wait for
                # it to catch up instead of spinning.
                wake = None if est is None else self.robot.next_wake_s(max(est, self.now_s))
                timeout = POLL_S if wake is None else min(POLL_S, self.clock.wall_until(wake, mono))
                due = mono + max(0.0, timeout)
                try:
                    item = self.inbox.get(timeout=timeout) if timeout > 0 else self.inbox.get_nowait()
                except queue.Empty:
                    item = None
                if item is not None:
                    why = self.guard(self.handle, *item)
                    if why is not None:
                        reason = why
                        break
                self.take_in()
                est = self.clock.now(time.monotonic())
                if est is None or est < self.now_s or est < self.robot.next_wake_s(est):
                    continue
                self.now_s = est
                self.guard(self.tick, self.now_s)
            s = self.robot.node.stats
            log(self.name, f"exiting ({reason}): sent {s.frames_sent} frames, heard {s.frames_heard}, missed "
                           f"{s.missed_slots} slots, dropped {dict(s.link_drops)} by link, "
                           f"{dict(self.drops.by_reason)} bad; {turns} turns of its loop")
            self.event_pub.put(wire.encode("event", self.robot_id, self.now_s, action="exit", robot=self.robot_id,
                                           detail=reason))
        finally:
            for sub in self.subs:
                sub.undeclare()
            self.token.undeclare()
            if self.links_log is not None:
                self.links_log.close()
        return 0


class _Route:
    """A beacon or a roster as it arrives: into the agent's queue of them (in order), taken in at the loop's
    next turn; a wake in its inbox too while `wakes()` (the loop needs it at once)."""

    def __init__(self, agent: AgentProcess, wakes: Callable[[], bool]) -> None:
        self.agent = agent
        self.wakes = wakes

    def put(self, item: tuple[str, str, bytes]) -> None:
        self.agent.beacons.put(item)
        if self.wakes():
            self.agent.inbox.offer(WAKE)
