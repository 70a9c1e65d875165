"""Whether a `camnet up` run keeps up, from what its processes publish: the
world's time against the wall, (stepped scenarios) the controls that came
too late to be used, and the TDMA slots the agents missed (their telemetry).
`Pace.observe` gives the warnings a person should see, each with its remedy;
`Pace.verdict` the run's, at its end.
"""

from __future__ import annotations

from dataclasses import dataclass, field

SLOW_RATE = 0.95  # world time below this share of run.time_scale is falling behind
LATE_SHARE = 0.05  # more than this share of the controls late is a degraded run
MISSED_SHARE = 0.01  # more than this share of the TDMA slots missed: the mesh runs below its design rate
WINDOW_S = 10.0  # [s wall] the span each judgement is made over


@dataclass
class Pace:
    time_scale: float
    tick_s: float  # the world's tick [s of world time]: one control per robot per tick (stepped scenarios)
    lockstep_key: str | None = None  # the config key that makes the world wait for late controls, if any
    slot_s: float | None = None  # a TDMA slot's length [s of world time], for the missed-slot remedy
    _mark: tuple[float, float, float, float, int, int] | None = None  # (wall, world t, late, controls, slots
    # sent, missed) at the window's start
    _controls: float = 0.0  # controls due so far (robots x ticks)
    _last_t: float | None = None
    warned: list[str] = field(default_factory=list)
    late_total: float = 0.0
    _slots: dict[str, tuple[int, int]] = field(default_factory=dict)  # robot -> (frames sent, slots missed)
    _slots_gone: tuple[int, int] = (0, 0)  # the totals of robots whose agent was replaced

    def slots(self, robot: str, sent: float, missed: float) -> None:
        """An agent's telemetry: its frames sent and slots missed so far. A
        robot's new process (added again) starts from zero: its old one's
        count is kept."""
        old = self._slots.get(robot, (0, 0))
        if sent < old[0] or missed < old[1]:
            self._slots_gone = (self._slots_gone[0] + old[0], self._slots_gone[1] + old[1])
        self._slots[robot] = (int(sent), int(missed))

    def slot_totals(self) -> tuple[int, int]:
        """(slots due, slots missed) over the run so far, every agent."""
        sent = self._slots_gone[0] + sum(s for s, _ in self._slots.values())
        missed = self._slots_gone[1] + sum(m for _, m in self._slots.values())
        return sent + missed, missed

    def observe(self, wall_s: float, t_s: float, metrics: dict[str, float]) -> list[str]:
        """A world message (its time and metrics) seen at `wall_s`: the
        warnings due now (at most one judgement per WINDOW_S)."""
        if "controls_due" in metrics:  # the world's own count (stepped scenarios)
            self._controls = metrics["controls_due"]
        elif self._last_t is not None and t_s > self._last_t:
            self._controls += metrics.get("n_robots", 0.0) * (t_s - self._last_t) / self.tick_s
        self._last_t = t_s
        self.late_total = metrics.get("late_controls", self.late_total)
        slots_due, missed = self.slot_totals()
        if self._mark is None:
            self._mark = (wall_s, t_s, self.late_total, self._controls, slots_due, missed)
            return []
        wall0, t0, late0, controls0, due0, missed0 = self._mark
        if wall_s - wall0 < WINDOW_S:
            return []
        self._mark = (wall_s, t_s, self.late_total, self._controls, slots_due, missed)
        out = []
        rate = (t_s - t0) / (wall_s - wall0) / self.time_scale
        if rate < SLOW_RATE:
            out.append(f"warning: the world ran at {rate:.2f} of the time scale over the last {wall_s - wall0:.0f} s "
                       f"(run.time_scale = {self.time_scale:g}): this machine cannot keep up; lower run.time_scale "
                       "or run fewer robots")
        late, due = self.late_total - late0, self._controls - controls0
        if due > 0 and late / due > LATE_SHARE:
            out.append(f"warning: {late:.0f} of the last {due:.0f} controls came late ({100 * late / due:.0f} %): "
                       "the results are degraded; " + self.remedy())
        if slots_due > due0 and (missed - missed0) / (slots_due - due0) > MISSED_SHARE:
            out.append(f"warning: the agents missed {missed - missed0} of their last {slots_due - due0} TDMA slots "
                       f"({100 * (missed - missed0) / (slots_due - due0):.1f} %): {self.slot_remedy()}")
        self.warned += out
        return out

    def remedy(self) -> str:
        lower = f"lower run.time_scale (now {self.time_scale:g})"
        return f"set {self.lockstep_key} = true (the world waits for every control), or {lower}" \
            if self.lockstep_key else lower

    def slot_remedy(self) -> str:
        wall = "" if self.slot_s is None else \
            f" (a slot is {1e3 * self.slot_s / self.time_scale:.1f} ms of wall time now)"
        return ("their processes wake too late for their slots" + wall + "; lower run.time_scale, run fewer robots, "
                "or lengthen the slots (mesh.entry_airtime_s)")

    def verdict(self) -> list[str]:
        """At the end: the whole run's late controls and missed slots, where they degrade it."""
        out = []
        if self._controls > 0 and self.late_total / self._controls > LATE_SHARE:
            out.append(f"warning: {self.late_total:.0f} controls came late over the run "
                       f"({100 * self.late_total / self._controls:.0f} % of {self._controls:.0f}); {self.remedy()}")
        due, missed = self.slot_totals()
        if due > 0 and missed / due > MISSED_SHARE:
            out.append(f"warning: the agents missed {missed} of {due} TDMA slots over the run "
                       f"({100 * missed / due:.1f} %); {self.slot_remedy()}")
        return out
