"""World-clock estimate between the world's clock messages.

The world publishes its clock every tick, or five times a second where it
ticks faster (`beacon_due`: a hundred agents woken twenty times a second by
it spent a quarter of both cores on it); a node keeps the last (world time,
local monotonic time) pair and extrapolates at the run's time scale, so it
can wake at the start of its TDMA slot however short the slot is compared
with the world tick — the way a radio keeps slots from a synchronized clock.
Extrapolation is capped so a stalled world does not run a node ahead.

A beacon that was held up on its way is stale: read as current, it would put
the node's clock in the past, and the node would send the frames of slots
that are over (they collide with the slots' owners now). That is what a
process stopped for a while (SIGSTOP, a swap storm, a long GC) sees when it
resumes: every beacon queued meanwhile, delivered at once. Each beacon
carries the world's monotonic time when it left (`sent_mono_s`); its delay
(arrival minus that, so a constant offset between two hosts' clocks cancels)
against the least delay of the beacons sent in the last DELAY_WINDOW_S is
how long it waited on the way. One that waited more than `stale_after_s`
(at most the extrapolation cap: past it the estimate would be pinned in the
past) is dropped, and the node waits for a current one; one that waited
less counts from when it would have arrived without the wait. A backlog
arrives at once; beacons that keep arriving stale for SHIFT_S are a path
whose delay grew, and the least delay starts again from them. A reading
used as a beacon (stepped scenarios) carries no send time: it is taken only
where it agrees with the clock so far.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

BEACON_RATE_HZ = 5.0  # a world that ticks faster sends its clock at this rate (every agent wakes for each)
DELAY_WINDOW_S = 3.0  # [s of the sender's clock] the least delay is taken over the beacons sent this recently
SHIFT_S = 1.0  # [s] beacons stale this long by their arrivals (not a backlog, which comes at once): the path's
# delay itself grew (a loaded host, a new route), and the least delay starts again from now


def beacon_period_s(tick_s: float) -> float:
    """[s; world] how often a world of tick `tick_s` sends its clock: every tick, or at BEACON_RATE_HZ."""
    return max(tick_s, 1.0 / BEACON_RATE_HZ)


def beacon_due(t_s: float, tick_s: float) -> bool:
    """Whether the world's tick at t_s sends the clock: the first, then the ticks where t crosses a beacon
    period (keyed to t = 0)."""
    period = beacon_period_s(tick_s)
    return t_s < tick_s / 2 or math.floor(t_s / period + 1e-9) > math.floor((t_s - tick_s) / period + 1e-9)


@dataclass
class ClockSync:
    time_scale: float
    max_ahead_s: float
    stale_after_s: float = 0.05  # [s wall] a beacon delayed this much more than the least delay is stale
    t_world_s: float | None = None
    mono_s: float = 0.0
    stale: int = 0  # beacons dropped as stale
    held: bool = False  # no estimate until the next beacon taken (`hold`)
    _delays: deque[tuple[float, float]] = field(default_factory=deque)  # (sent, delay), sent in order
    _stale_since: float | None = None  # arrival of the first of the stale beacons in a row

    def beacon(self, t_world_s: float, mono_s: float, sent_mono_s: float | None = None) -> bool:
        """Take a beacon of world time `t_world_s` that arrived at `mono_s`
        (sent at the world's `sent_mono_s`, when it says); False when it is
        stale and was dropped."""
        if sent_mono_s is not None:
            delay = mono_s - sent_mono_s
            while self._delays and self._delays[0][0] < sent_mono_s - DELAY_WINDOW_S:
                self._delays.popleft()
            self._delays.append((sent_mono_s, delay))
            waited = delay - min(d for _, d in self._delays)
            if waited > self.stale_after_s:
                if self._stale_since is None:
                    self._stale_since = mono_s
                if mono_s - self._stale_since < SHIFT_S:
                    self.stale += 1
                    return False
                self._delays.clear()  # a lasting shift, not a held-up backlog: take this delay as the new least
                self._delays.append((sent_mono_s, delay))
                waited = 0.0
            self._stale_since = None
            mono_s -= waited  # when it would have arrived, had it not waited
        elif self.t_world_s is not None:
            expected = self.t_world_s + (mono_s - self.mono_s) * self.time_scale  # uncapped: the world went on
            if t_world_s < expected - self.stale_after_s * self.time_scale:
                self.stale += 1
                return False
        if self.t_world_s is None or t_world_s >= self.t_world_s:
            self.t_world_s, self.mono_s = t_world_s, mono_s
        self.held = False
        return True

    def hold(self) -> None:
        """No estimate until the next beacon taken: the process was stopped (or starved) longer than a
        beacon may be late, so extrapolating from the last one would run the node through slots that are
        over; the beacons queued meanwhile come stale and are dropped, and the next current one resumes it."""
        self.held = True

    def now(self, mono_s: float) -> float | None:
        """Estimated world time [s], never before the last beacon."""
        if self.t_world_s is None or self.held:
            return None
        ahead = max(0.0, (mono_s - self.mono_s) * self.time_scale)
        return self.t_world_s + min(ahead, self.max_ahead_s)

    def wall_until(self, t_world_s: float, mono_s: float) -> float:
        """Wall seconds until the estimate reaches t_world_s (0 if passed)."""
        now = self.now(mono_s)
        if now is None:
            return float("inf")
        return max(0.0, (t_world_s - now) / self.time_scale)
