"""The world-clock estimate (mesh/clock.py) against a made-up world whose
true time is known: beacons held up on the way (a process stopped, then
handed its backlog at once) must not set the clock in the past."""

from __future__ import annotations

import numpy as np
import pytest

from camnet.mesh.clock import DELAY_WINDOW_S, ClockSync

SCALE = 2.0  # world s per wall s
OFFSET = 1234.5  # the world's monotonic clock minus ours (another host)
TICK = 0.1  # [world s] one beacon per tick, every TICK / SCALE wall s


def world_time(mono: float) -> float:
    """The made-up world: world time 0 at our monotonic time 100, then real time at SCALE."""
    return (mono - 100.0) * SCALE


def clock() -> ClockSync:
    return ClockSync(time_scale=SCALE, max_ahead_s=2 * TICK, stale_after_s=2 * TICK / SCALE)


def send(c: ClockSync, sent: float, arrived: float) -> bool:
    """A beacon the world sent at our `sent` (its own clock: sent + OFFSET) that arrived at `arrived`."""
    return c.beacon(world_time(sent), arrived, sent + OFFSET)


def test_beacons_with_jitter_and_a_clock_offset_are_taken_and_the_estimate_is_true():
    rng = np.random.default_rng(1)
    c = clock()
    for k in range(200):
        sent = 100.0 + k * TICK / SCALE
        assert send(c, sent, sent + 0.0005 + rng.uniform(0, 0.01))
    now = 100.0 + 200 * TICK / SCALE
    assert c.now(now) == pytest.approx(world_time(now), abs=0.011 * SCALE)
    assert c.stale == 0


def test_a_backlog_after_a_stop_is_dropped_but_its_freshest_beacon_sets_the_true_time():
    c = clock()
    sent = 100.0
    while sent < 105.0:  # five seconds of normal beacons, 1 ms on the way
        assert send(c, sent, sent + 0.001)
        sent += TICK / SCALE
    stopped, resumed = sent, sent + 1.2  # this process stopped 1.2 s; the world went on
    backlog = np.arange(stopped, resumed, TICK / SCALE)
    taken = [send(c, s, resumed + 0.001) for s in backlog]  # all handed over at once
    fresh = backlog > resumed - 2 * TICK / SCALE  # waited less than the cap: taken, counted from its would-be arrival
    assert taken == list(fresh) and c.stale == int((~fresh).sum())
    assert c.now(resumed + 0.002) == pytest.approx(world_time(resumed + 0.002), abs=0.005)


def test_a_reading_without_a_send_time_is_taken_only_where_it_agrees_with_the_clock():
    c = clock()
    assert send(c, 100.0, 100.001)
    assert c.beacon(world_time(100.5), 100.5)  # on time
    assert not c.beacon(world_time(100.6), 101.8)  # 1.2 s late: a held-up reading
    assert c.now(101.8) == pytest.approx(world_time(100.5) + 2 * TICK)  # capped, from the last good beacon


def test_a_world_that_stalled_and_resumed_is_followed_at_once():
    c = clock()
    for k in range(40):
        send(c, 100.0 + k * 0.05, 100.001 + k * 0.05)
    # the world stopped 2 s: its time did not move; then fresh beacons again, 1 ms on the way
    resumed = 102.0 + 2.0
    assert c.beacon(world_time(102.0), resumed + 0.001, resumed + OFFSET)
    assert c.now(resumed + 0.001) == pytest.approx(world_time(102.0), abs=1e-9)


def test_a_lasting_rise_in_delay_is_followed_after_the_window():
    c = clock()
    sent, dropped_late = 100.0, 0
    while sent < 100.0 + 3 * DELAY_WINDOW_S:
        delay = 0.001 if sent < 102.0 else 0.3  # the machine gets loaded: 0.3 s on the way from then on
        ok = send(c, sent, sent + delay)
        dropped_late += (not ok) and sent > 102.0 + DELAY_WINDOW_S + 0.1
        sent += TICK / SCALE
    assert c.stale > 0 and dropped_late == 0


def test_a_lasting_jump_in_delay_is_taken_after_a_second_but_a_backlog_never():
    """A backlog (beacons held up, handed over at once) is dropped however
    long, and the next current beacon is taken; a path whose delay jumps for
    good is followed after SHIFT_S of arrivals, so the clock never freezes
    under a lasting load."""
    from camnet.mesh.clock import SHIFT_S

    def warm() -> tuple[ClockSync, float]:
        c, sent = clock(), 100.0
        while sent < 103.0:
            assert send(c, sent, sent + 0.001)
            sent += TICK / SCALE
        return c, sent

    c, sent = warm()
    backlog = np.arange(sent, sent + 3.0, TICK / SCALE)  # 3 s held, then handed over at once
    assert not any(send(c, s, sent + 3.0 + 0.001) for s in backlog[:-4])
    assert send(c, sent + 3.0, sent + 3.0 + 0.001)  # the next current one

    c, sent = warm()
    start, jumped = sent, []
    while sent < start + 2 * SHIFT_S:  # from now on every beacon takes 0.5 s
        jumped.append((sent, send(c, sent, sent + 0.5)))
        sent += TICK / SCALE
    first = next(s for s, ok in jumped if ok)
    assert SHIFT_S - 0.1 <= first - start <= SHIFT_S + 0.1 and all(ok for s, ok in jumped if s >= first), jumped
