"""Who owns each TDMA slot: the roster the world assigns and every node follows.

The frame has a fixed number of slots (`mesh.slots`), so its length does not
change when the team does. The world is the authority: a robot that joins
gets the lowest free slot; a robot that leaves frees its slot, which is
handed out again only after the staleness bound, when no node can still hold
a state from the old owner. The world republishes the whole roster on every
change and periodically, and nodes replace theirs with it, so a node that
missed a message, or joined late, catches up with the next one.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

FREE = ""  # the id of a free slot


@dataclass(frozen=True)
class Member:
    slot: int
    robot: str
    joined: int  # roster version at which this robot took the slot (0: at the start)
    controls: str  # comma-separated state components it moves ("" = all of them)


@dataclass
class Roster:
    """The slot table as the world keeps it."""

    n_slots: int
    hold_s: float
    members: dict[int, Member] = field(default_factory=dict)
    freed_at_s: dict[int, float] = field(default_factory=dict)
    version: int = 0

    @classmethod
    def initial(cls, robots: list[str], n_slots: int, hold_s: float) -> Roster:
        if len(robots) > n_slots:
            raise ValueError(f"{len(robots)} robots do not fit {n_slots} TDMA slots")
        return cls(n_slots, hold_s, {k: Member(k, rid, 0, "") for k, rid in enumerate(robots)})

    def member_of(self, robot: str) -> Member | None:
        """`robot`'s entry (None: it holds no slot)."""
        return next((m for m in self.members.values() if m.robot == robot), None)

    def joined_of(self, robot: str) -> int | None:
        """The roster version at which `robot` took its slot (None: no slot)."""
        m = self.member_of(robot)
        return None if m is None else m.joined

    def slot_of(self, robot: str) -> int | None:
        return next((m.slot for m in self.members.values() if m.robot == robot), None)

    def free_slot(self, now_s: float) -> int | None:
        """The lowest slot nobody holds whose last owner left >= hold_s ago."""
        for k in range(self.n_slots):
            if k not in self.members and now_s - self.freed_at_s.get(k, -float("inf")) >= self.hold_s:
                return k
        return None

    def full(self) -> bool:
        """Every slot has an owner: an add cannot be served by waiting."""
        return len(self.members) >= self.n_slots

    def assign(self, robot: str, now_s: float, controls: str = "") -> int | None:
        """Give `robot` the lowest free slot; None if none is free now."""
        if self.slot_of(robot) is not None:
            raise ValueError(f"robot {robot!r} already holds slot {self.slot_of(robot)}")
        k = self.free_slot(now_s)
        if k is None:
            return None
        self.version += 1
        self.members[k] = Member(k, robot, self.version, controls)
        return k

    def release(self, robot: str, now_s: float) -> int | None:
        k = self.slot_of(robot)
        if k is None:
            return None
        del self.members[k]
        self.freed_at_s[k] = now_s
        self.version += 1
        return k

    def slots(self) -> list[str]:
        """Owner per slot, FREE where there is none."""
        return [self.members[k].robot if k in self.members else FREE for k in range(self.n_slots)]

    def body(self) -> dict[str, Any]:
        """The wire form (`roster` message)."""
        return {
            "version": self.version,
            "n_slots": self.n_slots,
            "members": [[m.slot, m.robot, m.joined, m.controls] for m in sorted(self.members.values(),
                                                                                key=lambda m: m.slot)],
        }


def slots_from_body(body: dict[str, Any]) -> list[str]:
    """Owner per slot from a decoded `roster` message (wire-validated)."""
    slots = [FREE] * body["n_slots"]
    for slot, robot, _, _ in body["members"]:
        slots[slot] = robot
    return slots
