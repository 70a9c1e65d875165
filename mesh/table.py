"""The state-estimate table [p_1(t_i1), ..., p_n(t_in)] of Schwager et al. §VI-A.

Keeps the newest entry per robot (by the time stamp the estimate was valid,
world clock [s]); an entry older than the staleness bound leaves the neighbour
set, which is how the team notices that a robot is gone.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class Entry:
    stamp_s: float
    state: FloatArray


@dataclass
class StateTable:
    own_id: str
    staleness_s: float
    entries: dict[str, Entry] = field(default_factory=dict)

    def set_own(self, stamp_s: float, state: FloatArray) -> None:
        self.entries[self.own_id] = Entry(stamp_s, np.asarray(state, float))

    def offer(self, robot: str, stamp_s: float, state: FloatArray) -> bool:
        """Keep (robot, stamp, state) if it is newer than what is held. The
        robot's own entry comes only from its own sensing."""
        if robot == self.own_id:
            return False
        held = self.entries.get(robot)
        if held is not None and held.stamp_s >= stamp_s:
            return False
        self.entries[robot] = Entry(stamp_s, np.asarray(state, float))
        return True

    def fresh(self, now_s: float) -> dict[str, Entry]:
        """Entries within the staleness bound (the own entry always)."""
        return {
            rid: e
            for rid, e in self.entries.items()
            if rid == self.own_id or now_s - e.stamp_s <= self.staleness_s
        }

    def neighbours(self, now_s: float) -> dict[str, Entry]:
        """Fresh entries of the other robots: what the controller may use."""
        return {rid: e for rid, e in self.fresh(now_s).items() if rid != self.own_id}

    def ages(self, now_s: float) -> dict[str, float]:
        return {rid: now_s - e.stamp_s for rid, e in self.neighbours(now_s).items()}
