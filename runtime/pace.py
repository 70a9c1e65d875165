"""Whether a `camnet up` run keeps up, from what the world publishes: its
world time against the wall, and (stepped scenarios) the controls that came
too late to be used. `Pace.observe` gives the warnings a person should see,
each with its remedy; `Pace.verdict` the run's, at its end.
"""

from __future__ import annotations

from dataclasses import dataclass, field

SLOW_RATE = 0.95  # world time below this share of run.time_scale is falling behind
LATE_SHARE = 0.05  # more than this share of the controls late is a degraded run
WINDOW_S = 10.0  # [s wall] the span each judgement is made over


@dataclass
class Pace:
    time_scale: float
    tick_s: float  # the world's tick [s of world time]: one control per robot per tick (stepped scenarios)
    lockstep_key: str | None = None  # the config key that makes the world wait for late controls, if any
    _mark: tuple[float, float, float, float] | None = None  # (wall, world t, late controls, controls)
    _controls: float = 0.0  # controls due so far (robots x ticks)
    _last_t: float | None = None
    warned: list[str] = field(default_factory=list)
    late_total: float = 0.0

    def observe(self, wall_s: float, t_s: float, metrics: dict[str, float]) -> list[str]:
        """A world message (its time and metrics) seen at `wall_s`: the
        warnings due now (at most one judgement per WINDOW_S)."""
        if self._last_t is not None and t_s > self._last_t:
            self._controls += metrics.get("n_robots", 0.0) * (t_s - self._last_t) / self.tick_s
        self._last_t = t_s
        self.late_total = metrics.get("late_controls", self.late_total)
        if self._mark is None:
            self._mark = (wall_s, t_s, self.late_total, self._controls)
            return []
        wall0, t0, late0, controls0 = self._mark
        if wall_s - wall0 < WINDOW_S:
            return []
        self._mark = (wall_s, t_s, self.late_total, self._controls)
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
        self.warned += out
        return out

    def remedy(self) -> str:
        lower = f"lower run.time_scale (now {self.time_scale:g})"
        return f"set {self.lockstep_key} = true (the world waits for every control), or {lower}" \
            if self.lockstep_key else lower

    def verdict(self) -> str | None:
        """At the end: the whole run's late controls, when they degrade it."""
        if self._controls > 0 and self.late_total / self._controls > LATE_SHARE:
            return (f"warning: {self.late_total:.0f} controls came late over the run "
                    f"({100 * self.late_total / self._controls:.0f} % of {self._controls:.0f}); {self.remedy()}")
        return None
