"""World-clock estimate between the world's clock messages.

The world publishes its clock every tick; a node keeps the last (world time,
local monotonic time) pair and extrapolates at the run's time scale, so it
can wake at the start of its TDMA slot however short the slot is compared
with the world tick — the way a radio keeps slots from a synchronized clock.
Extrapolation is capped so a stalled world does not run a node ahead.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class ClockSync:
    time_scale: float
    max_ahead_s: float
    t_world_s: float | None = None
    mono_s: float = 0.0

    def beacon(self, t_world_s: float, mono_s: float) -> None:
        if self.t_world_s is None or t_world_s >= self.t_world_s:
            self.t_world_s, self.mono_s = t_world_s, mono_s

    def now(self, mono_s: float) -> float | None:
        """Estimated world time [s], never before the last beacon."""
        if self.t_world_s is None:
            return None
        ahead = max(0.0, (mono_s - self.mono_s) * self.time_scale)
        return self.t_world_s + min(ahead, self.max_ahead_s)

    def wall_until(self, t_world_s: float, mono_s: float) -> float:
        """Wall seconds until the estimate reaches t_world_s (0 if passed)."""
        now = self.now(mono_s)
        if now is None:
            return float("inf")
        return max(0.0, (t_world_s - now) / self.time_scale)
