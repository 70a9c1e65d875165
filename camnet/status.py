"""The `camnet up` terminal's status: one line of how the run goes, from
what its processes publish. On a terminal it is redrawn in place at the
bottom (`runtime.proc.StatusBar`, the log lines printed above it); in a pipe
or a file it is a plain line every `PLAIN_EVERY_S`.

    t   42.0 / 120 s  wall 21 s (2.00x of 2x)  robots 3 H = 4.0850e-05  slots missed 0.2 %  vehicles 3 flying
"""

from __future__ import annotations

from collections import Counter, deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from camnet.runtime.pace import Pace

RATE_WINDOW_S = 5.0  # [s wall] the world's rate on the line is measured over this span
REDRAW_S = 0.5  # [s wall] how often a terminal's line is redrawn
PLAIN_EVERY_S = 10.0  # [s wall] how often a pipe gets a line


@dataclass
class Status:
    duration_s: float  # the run's world time [s]
    time_scale: float
    progress: Callable[[Mapping[str, Any]], str]  # the scenario's figure ("robots 3   H = ..."), from metrics
    pace: Pace  # late controls and missed slots, counted where they are judged
    opened_wall: float | None = None  # the wall time the line was first asked for
    started_wall: float | None = None  # the wall time the world's clock was first seen
    t_s: float = 0.0
    metrics: Mapping[str, Any] = field(default_factory=dict)
    vehicles: dict[str, str] = field(default_factory=dict)  # robot -> its vehicle's phase
    _recent: deque[tuple[float, float]] = field(default_factory=deque)  # (wall, world t)

    def on_world(self, wall_s: float, t_s: float, metrics: Mapping[str, Any]) -> None:
        if self.started_wall is None:
            self.started_wall = wall_s
        self.t_s, self.metrics = t_s, metrics
        self._recent.append((wall_s, t_s))
        while self._recent and wall_s - self._recent[0][0] > RATE_WINDOW_S:
            self._recent.popleft()

    def on_vehicle(self, robot: str, detail: str) -> None:
        """A world `vehicle` notice: 'phase, mode, armed[: error]'."""
        self.vehicles[robot.removesuffix(" (left)")] = detail.split(",")[0]

    def rate(self) -> float | None:
        """World seconds per wall second over the last RATE_WINDOW_S (run.time_scale when it keeps up)."""
        if len(self._recent) < 2 or self._recent[-1][0] - self._recent[0][0] < 1.0:
            return None
        (w0, t0), (w1, t1) = self._recent[0], self._recent[-1]
        return (t1 - t0) / (w1 - w0)

    def line(self, wall_s: float) -> str:
        if self.opened_wall is None:
            self.opened_wall = wall_s
        if self.started_wall is None:
            return f"waiting for the world's clock ({wall_s - self.opened_wall:.0f} s)" + self._vehicles()
        rate = self.rate()
        parts = [f"t {self.t_s:6.1f} / {self.duration_s:.0f} s",
                 f"wall {wall_s - self.started_wall:.0f} s"
                 + ("" if rate is None else f" ({rate:.2f}x of {self.time_scale:g}x)")]
        figure = self.progress(self.metrics)
        if figure:
            parts.append(" ".join(figure.split()))
        due, missed = self.pace.slot_totals()
        if due:
            parts.append(f"slots missed {100 * missed / due:.1f} %")
        if "late_controls" in self.metrics:
            parts.append(f"late {self.pace.late_total:.0f}")
        return "  ".join(parts) + self._vehicles()

    def _vehicles(self) -> str:
        if not self.vehicles:
            return ""
        counts = Counter(self.vehicles.values())
        return "  vehicles " + ", ".join(f"{n} {phase}" for phase, n in sorted(counts.items()))
