"""TDMA on the world clock: a frame of one slot per roster member.

Slot k of frame f spans [f*frame_s + k*slot_s, f*frame_s + (k+1)*slot_s) with
slot_s = frame_s / n. Pure arithmetic, so both run modes agree on who may
transmit when, and slots never collide by construction.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

EPS = 1e-9  # a time computed as a slot start counts as inside that slot


@dataclass(frozen=True)
class TdmaSchedule:
    frame_s: float
    n_slots: int

    @property
    def slot_s(self) -> float:
        return self.frame_s / self.n_slots

    def slot_start_s(self, frame: int, slot: int) -> float:
        return frame * self.frame_s + slot * self.slot_s

    def owner_at(self, t_s: float) -> tuple[int, int]:
        """(frame, slot) in force at world time t_s."""
        frame = math.floor(t_s / self.frame_s + EPS)
        slot = min(max(int((t_s - frame * self.frame_s) / self.slot_s + EPS), 0), self.n_slots - 1)
        return frame, slot

    def due_frame(self, t_s: float, slot: int) -> int:
        """The latest frame whose slot `slot` has started by t_s (-1 if none)."""
        return math.floor((t_s - slot * self.slot_s) / self.frame_s + EPS)
