"""`propagate` (frame by frame, a frame's links decided at once, ages over
a sample of pairs beyond 200 robots: what makes 1000 robots practical)
against the per-slot code it replaced, kept here as the reference: the same
tables, ages, reach times and fresh shares, bit for bit, for every method,
link model and motion; and the pair sample is the reference's ages at those
pairs."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.sparse.csgraph import shortest_path

from camnet.mesh.links import LinkEmulator, LinkParams
from camnet.mesh.selection import importance, make_selector
from camnet.runtime.config import MeshCfg
from camnet.scenarios.coverage.propagation import METHODS, Mover, Result, layout, pair_sample, propagate


def dense_hops(pos, range_m):
    d = np.linalg.norm(pos[:, None, :] - pos[None, :, :], axis=-1)
    return np.asarray(shortest_path((d <= range_m) & (d > 0), unweighted=True, directed=False))


def per_slot_reference(team, method, *, slot_len, entry_airtime_s, link, duration_s, seed, sample_s, warmup_s,
                       overlap_m=0.0, control_s=1.0, keep_samples=False):
    """propagate as it was first written: slot by slot, every link decided
    alone (LinkEmulator.decide), every pair's age sampled, the hop distances
    from a dense distance matrix."""
    n = len(team.positions)
    gamma = MeshCfg(selection=method, slot_len=slot_len, entry_airtime_s=entry_airtime_s).slot_entries(n)
    slot_s = gamma * entry_airtime_s
    frame_s = n * slot_s
    emu = LinkEmulator(link, seed)
    ids = [f"r{k}" for k in range(n)]
    rng = np.random.default_rng([seed, 34])  # (34)'s draws, one stream for the team
    selectors = [make_selector(method, n=n, own=o, slot_len=gamma, rng=rng) for o in range(n)]
    mover = Mover(team, np.random.default_rng([seed, 7]))
    S = np.full((n, n), -np.inf)  # S[i, j]: the stamp of j's newest state i holds [s]
    E = np.zeros((n, n, 2))  # E[i, j]: the position that state carried
    front: list[list[tuple[float, float]]] = [[] for _ in range(n)]  # per j: (t, min_i S[i, j]) as it rises
    stamps: list[list[float]] = [[] for _ in range(n)]  # per j: the stamps it gave its own state
    static_hops = dense_hops(team.positions, team.range_m) if team.speed_mps <= 0.0 else None
    ages: dict[int, list[np.ndarray]] = {}
    never, fresh, relevant = 0, 0, 0
    samples: list[tuple[float, np.ndarray]] = []
    # the sample times: uniform over the run after its warm-up, drawn from the seed alone, so every method is
    # sampled at the same times, at no fixed phase of any method's frame
    when = np.sort(np.random.default_rng([seed, 5]).uniform(warmup_s, duration_s,
                                                                max(1, int((duration_s - warmup_s) / sample_s))))
    due = iter(list(when) + [np.inf])
    off = ~np.eye(n, dtype=bool)  # the pairs (i, j), j not i
    t_next = next(due)
    n_slots = int(np.ceil(duration_s / slot_s))
    for s in range(n_slots + 1):
        t = s * slot_s
        f, o = divmod(s, n)
        while t_next < t + slot_s:  # the samples in [t, t + slot): this slot's frames are heard only at its end
            H = static_hops if static_hops is not None else dense_hops(mover.pos, team.range_m)
            A = t_next - S
            heard = off & np.isfinite(A)
            never += int((off & ~np.isfinite(A)).sum())
            for k in np.unique(H[heard]):
                if np.isfinite(k):
                    ages.setdefault(int(k), []).append(A[heard & (H == k)])
            if overlap_m > 0.0:
                d = np.linalg.norm(mover.pos[:, None] - mover.pos[None, :], axis=-1)
                near = off & (d <= overlap_m)
                relevant += int(near.sum())
                fresh += int((near & (A <= control_s)).sum())
            if keep_samples:
                samples.append((t_next, A.copy()))
            t_next = next(due)
        if s == n_slots:
            break
        S[o, o], E[o, o] = t, mover.pos[o]
        stamps[o].append(t)
        avail = np.isfinite(S[o])
        chosen = selectors[o].select(importance(mover.pos[o], E[o]), avail)
        dist = np.linalg.norm(mover.pos - mover.pos[o], axis=1)
        listeners = [r for r in np.flatnonzero(dist <= team.range_m) if r != o
                     and emu.decide(ids[o], ids[r], f, float(dist[r])).delivered]
        mover.advance(slot_s)
        if not listeners:
            continue
        L = np.array(listeners)
        newer = S[o, chosen][None, :] > S[np.ix_(L, chosen)]
        rows, cols = np.nonzero(newer)
        if rows.size == 0:
            continue
        S[L[rows], chosen[cols]] = S[o, chosen[cols]]
        E[L[rows], chosen[cols]] = E[o, chosen[cols]]
        touched = np.unique(chosen[cols])
        for j, low in zip(touched, S[:, touched].min(axis=0)):
            if not front[j] or low > front[j][-1][1]:
                front[j].append((t + slot_s, float(low)))
    # the states given between the warm-up and the middle of what is left: the rest of the run is theirs to
    # spread in, so one not held by everyone at the end took longer than that (or never got there)
    last_s = 0.5 * (warmup_s + duration_s)
    reach, bound, unreached = [], [], 0
    ecc = np.max(static_hops, axis=1) if static_hops is not None else np.full(n, np.nan)  # moving: no bound
    for j in range(n):
        times = np.array([p[0] for p in front[j]])
        lows = np.array([p[1] for p in front[j]])
        for t0 in stamps[j]:
            if not warmup_s <= t0 <= last_s:
                continue
            k = int(np.searchsorted(lows, t0 - 1e-12))
            if k < lows.size:
                reach.append(times[k] - t0)
                bound.append(ecc[j] * slot_s)
            else:
                unreached += 1
    return Result(method, n, slot_s, frame_s, duration_s,
                  {k: np.concatenate(v) for k, v in sorted(ages.items())}, never,
                  np.array(reach), np.array(bound), unreached,
                  fresh / relevant if relevant else float("nan"), samples)


LINKS = [LinkParams(range_m=40.0), LinkParams(model="bernoulli", loss=0.3, range_m=40.0),
         LinkParams(model="range", loss=0.4, range_m=40.0), LinkParams(model="gilbert_elliott", range_m=40.0)]


def same(a: Result, b: Result) -> bool:
    return (a.never_heard == b.never_heard and np.array_equal(a.reach_s, b.reach_s) and a.unreached == b.unreached
            and a.relevant_fresh == b.relevant_fresh and a.age_by_hop.keys() == b.age_by_hop.keys()
            and all(np.array_equal(a.age_by_hop[k], b.age_by_hop[k]) for k in a.age_by_hop)
            and len(a.samples) == len(b.samples)
            and all(s == t and np.array_equal(x, y) for (s, x), (t, y) in zip(a.samples, b.samples, strict=True)))


@pytest.mark.parametrize("topology,speed,link", [("line", 0.0, 0), ("line", 0.0, 2), ("rgg", 0.0, 1), ("rgg", 0.0, 3),
                                                 ("rgg", 3.0, 1), ("rgg", 3.0, 2), ("rgg", 3.0, 3)])
def test_frame_at_a_time_is_the_per_slot_reference(topology, speed, link):
    team = layout(topology, 9, 40.0, seed=1, speed_mps=speed)
    for method in METHODS:
        kw = dict(slot_len=3, entry_airtime_s=1 / 60, link=LINKS[link], duration_s=30.0, seed=2, sample_s=0.6,
                  warmup_s=3.0, overlap_m=35.0, keep_samples=True)
        assert same(propagate(team, method, **kw), per_slot_reference(team, method, **kw)), method


def test_the_pair_sample_is_the_reference_at_those_pairs():
    """With fewer pairs than n (n - 1) (as beyond 200 robots), each hop's ages
    are the reference's ages at the sampled pairs, in order."""
    n = 12
    team = layout("rgg", n, 40.0, seed=3)
    kw = dict(slot_len=3, entry_airtime_s=1 / 60, link=LINKS[1], duration_s=40.0, seed=4, sample_s=0.7,
              warmup_s=4.0, keep_samples=True)
    ref = per_slot_reference(team, "deterministic", **kw)
    got = propagate(team, "deterministic", max_pairs=40, **kw)
    PI, PJ = pair_sample(n, 4, 40)
    assert len(set(PJ.tolist())) == 40 // (n - 1) and (PI != PJ).all()
    h = dense_hops(team.positions, 40.0)
    expected: dict[int, list[float]] = {}
    for _, ages in ref.samples:
        for i, j in zip(PI, PJ, strict=True):
            if np.isfinite(ages[i, j]):
                expected.setdefault(int(h[i, j]), []).append(ages[i, j])
    assert got.age_by_hop.keys() == expected.keys()
    for k, v in expected.items():
        assert np.array_equal(got.age_by_hop[k], v)
