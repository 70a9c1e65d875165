"""The launcher's judgement of whether a run keeps up (runtime/pace.py),
against world messages made up with known rates."""

from __future__ import annotations

import pytest

from camnet.runtime.pace import WINDOW_S, Pace


def feed(pace: Pace, seconds: float, rate: float, late_share: float, n: int = 3, dt: float = 0.1) -> list[str]:
    """World messages every dt of world time for `seconds` of wall, the world
    at `rate` of the time scale, `late_share` of each tick's controls late."""
    out, wall, t, late = [], 0.0, 0.0, 0.0
    while wall <= seconds:
        out += pace.observe(wall, t, {"n_robots": float(n), "late_controls": late})
        t += dt
        wall += dt / (rate * pace.time_scale)
        late += late_share * n
    return out


def test_a_run_that_keeps_up_is_not_warned_about():
    pace = Pace(time_scale=2.0, tick_s=0.1, lockstep_key="tracking.lockstep")
    assert feed(pace, 3 * WINDOW_S, rate=1.0, late_share=0.01) == [] and pace.verdict() == []


def test_a_slow_world_is_named_with_its_rate_and_remedy():
    pace = Pace(time_scale=4.0, tick_s=0.1)
    warnings = feed(pace, 2.5 * WINDOW_S, rate=0.8, late_share=0.0)
    assert len(warnings) == 2
    assert "the world ran at 0.80 of the time scale" in warnings[0] and "lower run.time_scale" in warnings[0]


@pytest.mark.parametrize(("key", "remedy"), [("tracking.lockstep", "set tracking.lockstep = true"),
                                             (None, "lower run.time_scale (now 2)")])
def test_late_controls_are_counted_against_the_controls_due(key, remedy):
    pace = Pace(time_scale=2.0, tick_s=0.1, lockstep_key=key)
    warnings = feed(pace, 1.5 * WINDOW_S, rate=1.0, late_share=0.6)
    assert len(warnings) == 1 and "controls came late (60 %)" in warnings[0] and remedy in warnings[0]
    (verdict,) = pace.verdict()
    assert "(60 % of" in verdict and remedy in verdict


def test_the_worlds_own_count_of_controls_due_is_what_late_ones_are_out_of():
    """A stepped world publishes the replies it was owed (controls_due); with
    every one late the share is 100 %, whatever the spacing of its messages
    (the estimate from n_robots x elapsed ticks misses the first interval)."""
    pace = Pace(time_scale=10.0, tick_s=0.1, lockstep_key="tracking.lockstep")
    for k in range(1, 200, 7):  # a message every 7 steps, steps 1 to 197
        pace.observe(k * 0.01, k * 0.1, {"n_robots": 3.0, "late_controls": 3.0 * k, "controls_due": 3.0 * k})
    (verdict,) = pace.verdict()
    assert "warning: 591 controls came late over the run (100 % of 591)" in verdict, verdict
