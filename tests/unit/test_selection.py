"""Algorithm 2 (deterministic), (34) (probabilistic), flooding, and TDMA slots."""

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from camnet.mesh.selection import (
    importance,
    select_deterministic,
    select_deterministic_fast,
    select_flooding,
    select_probabilistic,
    selection_pmf,
)
from camnet.mesh.tdma import TdmaSchedule


def line_of_robots(n):
    """Robot 0 at the origin, the others at distances 1..n-1 along x."""
    return np.column_stack([np.arange(n, dtype=float), np.zeros(n), np.zeros(n)])


def run_frames(n, slot_len, frames, own=0):
    pos = line_of_robots(n)
    g = importance(pos[own], pos)
    counters = np.ones(n)
    picks = []
    for _ in range(frames):
        chosen, counters = select_deterministic(g, np.ones(n, bool), counters, own=own, slot_len=slot_len)
        picks.append(chosen)
    return picks


def test_own_state_first_every_frame():
    for chosen in run_frames(8, 3, 200):
        assert chosen[0] == 0
        assert len(chosen) == 3 and len(set(chosen.tolist())) == 3


def test_deterministic_same_inputs_same_outputs():
    a, b = run_frames(7, 3, 100), run_frames(7, 3, 100)
    assert all(np.array_equal(x, y) for x, y in zip(a, b))


def test_frequency_ordered_by_importance_and_everyone_selected():
    n, frames = 8, 2000
    counts = np.zeros(n)
    first_seen = np.full(n, -1)
    for f, chosen in enumerate(run_frames(n, 3, frames)):
        counts[chosen] += 1
        for k in chosen:
            if first_seen[k] < 0:
                first_seen[k] = f
    others = counts[1:]  # importance falls with distance 1..7
    assert np.all(np.diff(others) < 0), others  # strictly falls with distance
    assert others[0] > others[-1]
    assert np.all(first_seen >= 0), "every robot's entry is eventually selected"
    assert first_seen.max() < 50


def longest_wait(picks, robot):
    frames = [f for f, chosen in enumerate(picks) if robot in chosen]
    return max(np.diff([-1, *frames, len(picks)]))


def test_deterministic_bounds_the_wait_probabilistic_does_not():
    """§VI-C: with (34) consecutive selections of a distant robot can be far
    apart; Algorithm 2 bounds the gap."""
    n, slot, frames = 10, 3, 3000
    pos = line_of_robots(n)
    g = importance(pos[0], pos)
    det = run_frames(n, slot, frames)
    rng = np.random.default_rng(5)
    prob = [select_probabilistic(g, np.ones(n, bool), rng, own=0, slot_len=slot) for _ in range(frames)]
    far = n - 1
    assert longest_wait(det, far) < longest_wait(prob, far)
    assert longest_wait(det, far) <= 3 * n


def test_counters_persist_between_frames():
    """Reset every frame, the counters would send only the nearest robot
    forever; persisted, every robot gets through within a few frames."""
    n = 5
    pos = line_of_robots(n)
    g = importance(pos[0], pos)
    reset = {int(k) for _ in range(20)
             for k in select_deterministic(g, np.ones(n, bool), np.ones(n), own=0, slot_len=2)[0]}
    assert reset == {0, 1}
    persisted = {int(k) for chosen in run_frames(n, 2, 12) for k in chosen}
    assert persisted == set(range(n))


def test_unavailable_entries_never_sent():
    n = 6
    pos = line_of_robots(n)
    avail = np.array([True, False, True, False, True, True])
    chosen, _ = select_deterministic(importance(pos[0], pos), avail, np.ones(n), own=0, slot_len=6)
    assert set(chosen.tolist()) == {0, 2, 4, 5}
    assert select_flooding(avail, own=0).tolist() == [0, 2, 4, 5]


@given(st.lists(st.floats(0.1, 100.0), min_size=2, max_size=12), st.integers(0, 11))
def test_pmf_is_a_distribution(dists, own):
    own = own % len(dists)
    g = 1.0 / np.asarray(dists)
    sel = np.ones(len(g), bool)
    p = selection_pmf(g, sel, own)
    assert p[own] == 1.0 and p.sum() == 1.0
    sel[own] = False
    p = selection_pmf(g, sel, own)
    assert abs(p.sum() - 1.0) < 1e-12 and p[own] == 0.0 and np.all(p >= 0)


@given(st.floats(0.05, 5.0), st.integers(1, 50), st.lists(st.floats(0, 1000), min_size=1, max_size=50))
def test_tdma_slots_never_collide(frame_s, n, times):
    """At any time exactly one slot is in force, and it is the one whose
    interval holds t."""
    sched = TdmaSchedule(frame_s=frame_s, n_slots=n)
    for t in times:
        frame, slot = sched.owner_at(t)
        start = sched.slot_start_s(frame, slot)
        assert 0 <= slot < n
        assert start - 1e-9 <= t < start + sched.slot_s + 1e-9
        owners = [k for k in range(n) if sched.due_frame(t, k) == frame]
        assert slot in owners and all(k <= slot for k in owners)


@given(st.lists(st.floats(0.1, 100.0), min_size=3, max_size=12), st.integers(0, 11), st.data())
def test_pmf_is_34_closer_robots_more_likely(dists, own, data):
    """(34) itself (issue 20, finding 5: with the probabilities proportional to
    1 / importance the distribution tests still passed): over the selectable
    set without i, P_j = g_ij / sum_k g_ik with g_ij = 1 / ||p_i - p_j|| (33),
    computed here from the distances; a closer robot is more likely."""
    own = own % len(dists)
    d = np.asarray(dists)
    sel = np.array(data.draw(st.lists(st.booleans(), min_size=len(d), max_size=len(d))))
    sel[own] = False
    if not sel.any():
        return
    p = selection_pmf(importance(np.zeros(2), np.column_stack([d, np.zeros(len(d))])), sel, own)
    expected = np.where(sel, 1.0 / d, 0.0) / np.sum(1.0 / d[sel])
    np.testing.assert_allclose(p, expected, rtol=1e-12, atol=1e-15)
    idx = np.flatnonzero(sel)
    for j in idx:
        for k in idx:
            if d[j] < d[k] * (1 - 1e-9):
                assert p[j] > p[k]


def test_probabilistic_draws_follow_34():
    """Monte Carlo of select_probabilistic's second pick (the first is the own
    index): its frequencies match (34) within 4 binomial standard deviations."""
    rng = np.random.default_rng(5)
    d = np.array([1.0, 0.5, 2.0, 4.0, 1.0])  # own is index 0 (its distance unused)
    g = 1.0 / d
    g[0] = np.inf
    n = 8_000
    counts = np.zeros(len(d))
    for _ in range(n):
        chosen = select_probabilistic(g, np.ones(len(d), bool), rng, own=0, slot_len=2)
        assert chosen[0] == 0
        counts[chosen[1]] += 1
    expected = np.r_[0.0, (1.0 / d[1:]) / np.sum(1.0 / d[1:])]
    sd = np.sqrt(n * expected * (1 - expected))
    assert np.all(np.abs(counts - n * expected) <= 4 * sd + 1e-9), (counts / n, expected)


@given(st.integers(1, 30), st.data())
def test_the_fast_deterministic_selection_picks_and_counts_exactly_as_algorithm_2(n, data):
    """select_deterministic_fast (the mesh's, and the 1000-robot model's)
    against the per-index reference select_deterministic, over several frames
    of persisting counters: the same picks in the same order and bit-equal
    counters, for any held set, zero and tied importances and zero counters."""
    floats = st.floats(0.0, 1e3, allow_nan=False)
    own = data.draw(st.integers(0, n - 1))
    slot_len = data.draw(st.integers(1, n + 1))
    g = np.array(data.draw(st.lists(st.sampled_from([0.0, 1.0, 0.5]) | floats, min_size=n, max_size=n)))
    g[own] = 1e6  # importance's own entry: 1 / MIN_DISTANCE_M
    counters = np.array(data.draw(st.lists(st.sampled_from([0.0, 1.0]) | st.floats(0.0, 1.0), min_size=n,
                                           max_size=n)))
    fast_counters = counters.copy()
    for _ in range(3):
        held = np.array(data.draw(st.lists(st.booleans(), min_size=n, max_size=n)))
        chosen, counters = select_deterministic(g, held, counters, own=own, slot_len=slot_len)
        fast, fast_counters = select_deterministic_fast(g, held, fast_counters, own=own, slot_len=slot_len)
        assert np.array_equal(chosen, fast)
        assert np.array_equal(counters, fast_counters)
