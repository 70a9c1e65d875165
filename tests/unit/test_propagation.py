"""The in-process mesh of `camnet experiment mesh-propagation`
(scenarios/coverage/propagation.py) against closed forms: flooding along a
line, where the TDMA order fixes when each state arrives, and one lossy link,
where the age is a renewal process with geometric gaps."""

from __future__ import annotations

import math

import numpy as np
import pytest

from camnet.mesh.links import LinkParams
from camnet.scenarios.coverage.propagation import layout, propagate

TAU = 1.0 / 60.0
RANGE = 40.0


def line_arrival(i: int, j: int, f: int, slot_s: float, frame_s: float) -> float:
    """When robot i first holds the state robot j stamped in frame f, flooding
    on a line whose robots own their slots in line order: downstream (i > j)
    it is relayed within the same frame, one slot a hop, and is held from the
    end of slot i - 1; upstream (i = j - m) each hop waits for the relay's slot
    of the next frame."""
    if i > j:
        return f * frame_s + i * slot_s
    m = j - i
    return (f + m - 1) * frame_s + (i + 2) * slot_s


def test_flooding_on_a_line_holds_each_state_exactly_when_the_tdma_order_delivers_it():
    n = 6
    team = layout("line", n, RANGE, seed=1)
    r = propagate(team, "flooding", slot_len=3, entry_airtime_s=TAU, link=LinkParams(range_m=RANGE),
                  duration_s=30 * n * n * TAU, seed=3, sample_s=0.37, warmup_s=0.0, keep_samples=True)
    slot_s, frame_s = n * TAU, n * n * TAU
    assert r.slot_s == pytest.approx(slot_s) and r.frame_s == pytest.approx(frame_s)
    checked = 0
    for t, ages in r.samples:
        for i in range(n):
            for j in range(n):
                if i == j:
                    continue
                held = [f * frame_s + j * slot_s for f in range(40) if line_arrival(i, j, f, slot_s, frame_s) <= t]
                expected = t - max(held) if held else math.inf
                assert ages[i, j] == pytest.approx(expected, abs=1e-9), (t, i, j)
                checked += 1
    assert checked > 1000


def test_flooding_on_a_line_reaches_everyone_when_the_farthest_end_hears_it():
    n = 6
    team = layout("line", n, RANGE, seed=1)
    duration, warmup = 40 * n * n * TAU, 5 * n * n * TAU
    r = propagate(team, "flooding", slot_len=3, entry_airtime_s=TAU, link=LinkParams(range_m=RANGE),
                  duration_s=duration, seed=3, sample_s=1.0, warmup_s=warmup)
    slot_s, frame_s = n * TAU, n * n * TAU
    expected = []
    for j in range(n):
        for f in range(60):
            t0 = f * frame_s + j * slot_s
            if warmup <= t0 <= 0.5 * (warmup + duration):
                expected.append(max(line_arrival(i, j, f, slot_s, frame_s) for i in range(n) if i != j) - t0)
    assert r.unreached == 0
    assert np.sort(r.reach_s) == pytest.approx(np.sort(expected), abs=1e-9)
    assert (r.reach_s >= r.reach_bound_s - 1e-9).all()  # never sooner than ecc(j) slots


def test_algorithm_2_with_a_slot_as_long_as_the_team_is_flooding():
    """gamma >= n: Algorithm 2 sends every entry it holds, as flooding does."""
    n = 5
    team = layout("rgg", n, RANGE, seed=2)
    kw = dict(entry_airtime_s=TAU, link=LinkParams(model="bernoulli", loss=0.2, range_m=RANGE),
              duration_s=20 * n * n * TAU, seed=4, sample_s=0.2, warmup_s=0.0, keep_samples=True)
    det = propagate(team, "deterministic", slot_len=n, **kw)
    flood = propagate(team, "flooding", slot_len=3, **kw)
    for (t1, a1), (t2, a2) in zip(det.samples, flood.samples, strict=True):
        assert t1 == t2 and np.array_equal(a1, a2)


def test_one_lossy_link_ages_as_a_renewal_process_with_geometric_gaps():
    """Two robots, Bernoulli loss p: j's state gets through in a frame with
    probability 1 - p, so the gaps between receptions are G frames, G
    geometric; the time-averaged age is one slot (stamp to reception) plus
    E[X^2] / (2 E[X]) = frame (1 + p) / (2 (1 - p)). Monte Carlo over
    4000 frames, the tolerance four standard errors of batch means."""
    p, n = 0.3, 2
    team = layout("line", n, RANGE, seed=1)
    frame_s = n * 3 * TAU
    r = propagate(team, "deterministic", slot_len=3, entry_airtime_s=TAU,
                  link=LinkParams(model="bernoulli", loss=p, range_m=RANGE), duration_s=4000 * frame_s, seed=11,
                  sample_s=frame_s / 1.7, warmup_s=20 * frame_s, keep_samples=True)
    ages = np.array([a[0, 1] for _, a in r.samples] + [a[1, 0] for _, a in r.samples])
    assert np.isfinite(ages).all()
    theory = 3 * TAU + frame_s * (1 + p) / (2 * (1 - p))
    batches = np.array([b.mean() for b in np.array_split(ages, 40)])
    se = batches.std(ddof=1) / math.sqrt(len(batches))
    assert abs(ages.mean() - theory) < 4 * se, (ages.mean(), theory, se)


def test_the_mean_age_never_beats_its_tdma_bound():
    """k hops need k slots and j speaks once a frame: averaged over time an
    entry k hops away is at least k slots plus half a frame old, whatever the
    selection (perfect links; sampling noise allowed: 2 %)."""
    team = layout("grid", 16, RANGE, seed=1)
    for method in ("deterministic", "probabilistic", "flooding"):
        frame_s = 16 * (16 if method == "flooding" else 3) * TAU
        r = propagate(team, method, slot_len=3, entry_airtime_s=TAU, link=LinkParams(range_m=RANGE),
                      duration_s=60 * frame_s, seed=5, sample_s=frame_s / 7.3, warmup_s=20 * frame_s)
        for k, ages in r.age_by_hop.items():
            assert ages.mean() >= 0.98 * (k * r.slot_s + r.frame_s / 2), (method, k)
