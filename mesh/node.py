"""A robot's mesh node: state table, selection policy, TDMA slot, and the link
emulator applied on receive. No sockets and no clock of its own: the shell
hands it bytes and world time, it hands back bytes to send. The same node runs
in `camnet up` (bytes over Zenoh) and `camnet sim` (bytes passed in process).
"""

from __future__ import annotations

import heapq
import math
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from camnet.mesh import wire
from camnet.mesh.links import Delivery, LinkEmulator, LinkParams
from camnet.mesh.selection import DeterministicSelector, Selector, importance, make_selector
from camnet.mesh.table import StateTable
from camnet.mesh.tdma import TdmaSchedule

FloatArray = npt.NDArray[np.float64]

MAX_FRAME_LAG = 40  # frames; older frames are dropped as out of time
MAX_FRAME_LEAD = 8  # frames a sender's clock may run ahead of the receiver's
MAX_CLOCK_LEAD_S = 5.0
MAX_AGES = 4096  # frame ages kept between two reports
# A robot of a larger team reports once a second, not every TDMA frame: at 100 robots and 4 Hz, 400 reports a
# second of 200 numbers each outran the monitor and the launcher, which fell a minute behind the world
PAIR_MAPS_MAX_ROBOTS = 24


@dataclass
class MeshStats:
    frames_sent: int = 0
    frames_heard: int = 0
    entries_accepted: int = 0
    missed_slots: int = 0
    link_drops: Counter[str] = field(default_factory=Counter)
    selected: Counter[str] = field(default_factory=Counter)
    wire_drops: wire.DropCounter = field(default_factory=wire.DropCounter)
    ages: list[float] = field(default_factory=list)  # [s; world] how old each frame was when taken in, lately


@dataclass
class MeshNode:
    own_id: str
    roster: list[str]  # owner per TDMA slot (mesh.roster.FREE where none)
    slot: int  # this node's TDMA slot: its index in the roster, -1 while it has none
    schedule: TdmaSchedule
    slot_len: int
    table: StateTable
    selector: Selector
    links: LinkEmulator
    selection: str
    seed: int
    roster_version: int = -1
    # [s; world] how long before its slot the robot may hand its frame to the radio (mesh.queue_ahead_s): the
    # frame's estimates are the ones it knows then, its air time the slot's start. 0: chosen in the slot itself
    queue_ahead_s: float = 0.0
    # whether next_wake_s names the next emulated delivery: a process that takes its frames in at each slot
    # and control step needs no wake for them (the table is only read there)
    wake_for_deliveries: bool = True
    stats: MeshStats = field(default_factory=MeshStats)
    last_frame_sent: int = -1
    heard_since_report: set[str] = field(default_factory=set)
    _queue: list[tuple[float, int, str, list[tuple[str, float, list[float]]]]] = field(
        default_factory=list
    )
    _seq: int = 0
    _last_frame_from: dict[str, int] = field(default_factory=dict)  # sender -> the newest frame number heard
    # told of every link decision (sender, frame, distance, the delivery): mesh.link_log's record
    on_decision: Callable[[str, int, float, Delivery], None] | None = None
    _members: set[str] = field(default_factory=set)  # the roster's robots (a receiver asks for every frame)
    _report_second: int = -1  # the world second of the last report (a team of more than PAIR_MAPS_MAX_ROBOTS)

    def __post_init__(self) -> None:
        self._take(self.roster)

    def _take(self, roster: list[str]) -> None:
        """The slot table to hold, with its robots as a set (asked for every frame heard)."""
        self.roster = list(roster)
        self._members = set(roster)

    @classmethod
    def create(
        cls,
        own_id: str,
        roster: list[str],
        *,
        selection: str,
        slot_len: int,
        frame_s: float,
        staleness_s: float,
        link: LinkParams,
        seed: int,
        queue_ahead_s: float = 0.0,
    ) -> MeshNode:
        """A node for `own_id` with the roster (owner per slot) it starts
        from; a robot not in it waits for a roster that gives it a slot.
        `queue_ahead_s` is held below a frame less a slot (a frame is queued
        after the robot's slot in the frame before)."""
        own = roster.index(own_id) if own_id in roster else -1
        schedule = TdmaSchedule(frame_s=frame_s, n_slots=len(roster))
        return cls(
            own_id=own_id,
            roster=list(roster),
            slot=own,
            queue_ahead_s=min(max(queue_ahead_s, 0.0), 0.9 * (frame_s - schedule.slot_s)),
            schedule=schedule,
            slot_len=slot_len,
            table=StateTable(own_id, staleness_s),
            selector=cls._selector(selection, len(roster), own, slot_len, seed),
            links=LinkEmulator(link, seed),
            selection=selection,
            seed=seed,
        )

    @staticmethod
    def _selector(selection: str, n: int, own: int, slot_len: int, seed: int) -> Selector:
        rng = np.random.default_rng([seed, 1, max(own, 0)])
        return make_selector(selection, n=n, own=max(own, 0), slot_len=slot_len, rng=rng)

    def leave_slot(self, min_version: int) -> None:
        """Start over without a slot, adopting only rosters of version
        `min_version` or later (a robot that joined at that version)."""
        self._take([""] * self.schedule.n_slots)
        self.slot = -1
        self.roster_version = min_version - 1
        self.last_frame_sent = -1

    def set_roster(self, version: int, roster: list[str]) -> bool:
        """Adopt the world's slot table (idempotent; older versions are
        ignored). A robot that left is forgotten at once; a slot that changed
        owner starts its Algorithm 2 counter afresh. Returns True if the
        table changed. A table of another size cannot be this run's."""
        if len(roster) != self.schedule.n_slots:
            self.stats.wire_drops.count("roster_size")
            return False
        if version <= self.roster_version:
            return False
        self.roster_version = version
        if roster == self.roster:
            return False
        changed = [k for k, (a, b) in enumerate(zip(self.roster, roster)) if a != b]
        for rid in set(self.roster) - set(roster):
            if rid != self.own_id:
                self.table.entries.pop(rid, None)
        self._take(roster)
        own = roster.index(self.own_id) if self.own_id in roster else -1
        if own != self.slot:
            self.slot = own
            self.last_frame_sent = -1
            self.selector = self._selector(self.selection, len(roster), own, self.slot_len, self.seed)
        elif isinstance(self.selector, DeterministicSelector):
            self.selector.counters[changed] = 1.0
        return True

    def own_state(self) -> FloatArray | None:
        e = self.table.entries.get(self.own_id)
        return None if e is None else e.state

    # --- receive ---------------------------------------------------------

    def receive(self, now_s: float, data: bytes, sender: str = "") -> None:
        """A frame arrived from the air (published under `sender`'s key, where
        known): validate, then let the link emulator decide whether (and
        when) this robot hears it. A frame that claims another sender than
        its key, or repeats a frame number already heard from its sender (a
        replay), is dropped and counted."""
        msg = wire.decode(data, self.stats.wire_drops, expect="air")
        if msg is None or msg.src == self.own_id or msg.src not in self._members:
            if msg is not None and msg.src not in self._members:
                self.stats.wire_drops.count("unknown_sender")
            return
        if sender and msg.src != sender:
            self.stats.wire_drops.count("sender_mismatch")
            return
        # Consistency with this node's clock: a frame from far in the past or
        # future, or carrying an estimate newer than the frame itself, is not
        # from a working peer (and an absurd frame number would make the
        # Gilbert-Elliott chain step for ever).
        entries = msg.body["entries"]
        frame = msg.body["frame"]
        now_frame = self.schedule.owner_at(now_s)[0]
        if not now_frame - MAX_FRAME_LAG <= frame <= now_frame + MAX_FRAME_LEAD or msg.t_s > now_s + MAX_CLOCK_LEAD_S:
            self.stats.wire_drops.count("out_of_time")
            return
        if any(stamp > msg.t_s + 1e-6 for _, stamp, _ in entries):
            self.stats.wire_drops.count("stamp_after_frame")
            return
        if frame <= self._last_frame_from.get(msg.src, -1):
            self.stats.wire_drops.count("replayed")
            return
        self._last_frame_from[msg.src] = frame
        if len(self.stats.ages) < MAX_AGES:
            self.stats.ages.append(now_s - msg.t_s)
        me = self.own_state()
        first = entries[0] if entries else None
        if me is not None and first is not None and first[0] == msg.src:
            distance = math.dist(first[2][:3], me[:3].tolist())
        else:
            distance = 0.0
        verdict = self.links.decide(msg.src, self.own_id, frame, distance)
        if self.on_decision is not None:
            self.on_decision(msg.src, frame, distance, verdict)
        if not verdict.delivered:
            self.stats.link_drops[verdict.reason] += 1
            return
        self._seq += 1
        heapq.heappush(self._queue, (msg.t_s + verdict.latency_s, self._seq, msg.src, entries))

    def deliver_due(self, now_s: float) -> None:
        """Frames whose emulated latency has passed reach the table."""
        while self._queue and self._queue[0][0] <= now_s:
            _, _, src, entries = heapq.heappop(self._queue)
            self.stats.frames_heard += 1
            self.heard_since_report.add(src)
            for rid, stamp, state in entries:
                if rid in self._members and self.table.offer(rid, stamp, state):
                    self.stats.entries_accepted += 1

    # --- transmit --------------------------------------------------------

    def maybe_transmit(self, now_s: float) -> bytes | None:
        """In this robot's slot, the frame it broadcasts (once per TDMA frame).
        A slot that passed unseen (the process fell behind) is counted missed:
        transmitting late would collide with the next slot's owner."""
        me = self.own_state()
        if me is None or self.slot < 0:
            return None
        frame = self.schedule.due_frame(now_s + self.queue_ahead_s, self.slot)
        if frame <= self.last_frame_sent or frame < 0:
            return None
        slot_start = self.schedule.slot_start_s(frame, self.slot)
        slot_end = slot_start + self.schedule.slot_s
        first = self.last_frame_sent < 0  # a slot that ended before the node had it is not missed
        self.stats.missed_slots += 0 if first else max(0, frame - self.last_frame_sent - 1)
        self.last_frame_sent = frame
        if now_s >= slot_end:
            self.stats.missed_slots += 0 if first else 1
            return None
        fresh = self.table.fresh(now_s)
        available = np.array([rid in fresh for rid in self.roster])
        est = np.array([fresh[rid].state[:3] if rid in fresh else me[:3] for rid in self.roster])
        chosen = self.selector.select(importance(me[:3], est), available)
        entries = []
        for k in chosen:
            rid = self.roster[int(k)]
            e = fresh[rid]
            entries.append([rid, e.stamp_s, [float(v) for v in e.state]])
            self.stats.selected[rid] += 1
        self.stats.frames_sent += 1
        return wire.encode("air", self.own_id, max(now_s, slot_start), frame=frame, entries=entries)

    def next_wake_s(self, now_s: float) -> float:
        """The next world time this node has something to do: its next slot
        start (once it knows its own state), or the next emulated delivery."""
        wake = float("inf")
        if self.own_state() is not None and self.slot >= 0:
            ahead = self.queue_ahead_s
            frame = max(self.schedule.due_frame(now_s + ahead, self.slot), self.last_frame_sent)
            if frame <= self.last_frame_sent:
                frame = self.last_frame_sent + 1
            wake = max(now_s, self.schedule.slot_start_s(frame, self.slot) - ahead)  # an unsent due frame: now
        if self._queue and self.wake_for_deliveries:
            wake = min(wake, self._queue[0][0])
        return wake

    # --- run-time link control --------------------------------------------

    def spread_s(self, period_s: float) -> float:
        """[s] Where in each period of `period_s` this robot's once-a-period work begins: the start of frame
        (slot mod F) of the F frames a period holds, so a team's work of that period is spread over its
        frames, each robot's in a frame of its own, not all in the first (issue 16: at 50 robots, 4 Hz
        frames and 1 Hz waypoints, every robot's control step and report in the second's first frame made
        its slots miss four to five times as often as the others). 0 where a frame is as long as the period,
        and in a team of PAIR_MAPS_MAX_ROBOTS slots or fewer, whose work of a period fits a frame (and whose
        runs, the papers' among them, keep the timing they were checked with)."""
        if self.schedule.n_slots <= PAIR_MAPS_MAX_ROBOTS:
            return 0.0
        frames = max(1, int(round(period_s / self.schedule.frame_s)))
        return (max(self.slot, 0) % frames) * self.schedule.frame_s

    def report_due(self, t_s: float) -> bool:
        """Whether the robot's frame at t_s goes with a report: every frame, or in a team of more than
        PAIR_MAPS_MAX_ROBOTS slots its first frame of each world second, counted from its `spread_s(1)`."""
        if self.schedule.n_slots <= PAIR_MAPS_MAX_ROBOTS:
            return True
        second = math.floor(t_s - self.spread_s(1.0) + 1e-9)
        if second == self._report_second:
            return False
        self._report_second = second
        return True

    def report(self, t_s: float) -> tuple[dict[str, object], list[str]]:
        """The node's part of a robot's telemetry (neighbours, frames, drops,
        the table's ages, selections) and the robots heard since the last
        report."""
        s = self.stats
        ages = self.table.ages(t_s)
        values: dict[str, object] = {
            "neighbours": float(len(ages)),
            "frames_sent": float(s.frames_sent),
            "frames_heard": float(s.frames_heard),
            "missed_slots": float(s.missed_slots),
            "link_drops": float(sum(s.link_drops.values())),
            "wire_drops": float(s.wire_drops.total),
            "age_max": float(max(ages.values(), default=0.0)),
            **self._frame_ages(),
        }
        values["age"] = {rid: float(a) for rid, a in ages.items()}
        values["selected"] = {rid: float(n) for rid, n in s.selected.items()}
        heard = sorted(self.heard_since_report)
        self.heard_since_report.clear()
        return values, heard

    def _frame_ages(self) -> dict[str, float]:
        """The median and 99th percentile of the frames' ages at take-in since the last report [ms; world]."""
        ages, self.stats.ages = self.stats.ages, []
        if not ages:
            return {}
        p50, p99 = np.percentile(ages, [50, 99])
        return {"air_age_p50_ms": 1e3 * float(p50), "air_age_p99_ms": 1e3 * float(p99)}

    def apply_ctl(self, action: str, robot: str, args: list[str]) -> bool:
        """cut/restore A B, partition 'a,b' 'c,d', heal. Returns True if handled."""
        if action in ("cut", "restore") and len(args) >= 1:
            self.links.set_link(robot, args[0], up=(action == "restore"))
        elif action == "partition":
            self.links.set_partition([g.split(",") for g in args])
        elif action == "heal":
            self.links.heal()
        else:
            return False
        return True
