"""The link emulator: loss rates within binomial tolerance, seeded
determinism, partitions block exactly the cut pairs, range cutoff, bursts."""

import math

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from camnet.mesh.links import LinkEmulator, LinkParams


def drops(em, frames, sender="a", receiver="b", distance=1.0):
    return np.array([not em.decide(sender, receiver, f, distance).delivered for f in range(frames)])


def test_bernoulli_loss_within_binomial_tolerance():
    n, p = 20_000, 0.3
    lost = drops(LinkEmulator(LinkParams(model="bernoulli", loss=p), seed=11), n)
    sigma = math.sqrt(p * (1 - p) / n)
    assert abs(lost.mean() - p) < 4 * sigma


def test_same_seed_same_drops_other_seed_other_drops():
    params = LinkParams(model="bernoulli", loss=0.5)
    a = drops(LinkEmulator(params, seed=3), 2000)
    b = drops(LinkEmulator(params, seed=3), 2000)
    c = drops(LinkEmulator(params, seed=4), 2000)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


def test_decision_independent_of_query_order():
    """Both run modes must agree even when frames are seen in other orders."""
    params = LinkParams(model="gilbert_elliott", ge_p_good_bad=0.1, ge_p_bad_good=0.2, ge_loss_bad=0.9)
    forward = drops(LinkEmulator(params, seed=8), 500)
    em = LinkEmulator(params, seed=8)
    sparse = {f: not em.decide("a", "b", f, 1.0).delivered for f in range(0, 500, 7)}
    assert all(forward[f] == v for f, v in sparse.items())


def test_gilbert_elliott_mean_loss_and_burstiness():
    p_gb, p_bg, l_g, l_b = 0.05, 0.25, 0.01, 0.9
    params = LinkParams(model="gilbert_elliott", ge_p_good_bad=p_gb, ge_p_bad_good=p_bg,
                        ge_loss_good=l_g, ge_loss_bad=l_b)
    lost = drops(LinkEmulator(params, seed=1), 40_000)
    pi_bad = p_gb / (p_gb + p_bg)
    expected = (1 - pi_bad) * l_g + pi_bad * l_b
    assert abs(lost.mean() - expected) < 0.02
    after_loss = lost[1:][lost[:-1]].mean()
    assert after_loss > expected + 0.2, "losses come in bursts"


def test_range_cutoff_is_hard():
    em = LinkEmulator(LinkParams(model="range", loss=0.0, range_m=10.0), seed=0)
    assert all(em.decide("a", "b", f, 9.99).delivered for f in range(200))
    assert not any(em.decide("a", "b", f, 10.01).delivered for f in range(200))


def test_range_loss_grows_with_distance():
    em = LinkEmulator(LinkParams(model="range", loss=0.8, range_m=10.0), seed=0)
    near = drops(em, 4000, distance=2.0).mean()
    far = drops(em, 4000, distance=9.0).mean()
    assert near < far
    assert abs(far - 0.8 * 0.81) < 0.04


def test_latency_and_jitter_bounds():
    em = LinkEmulator(LinkParams(latency_s=0.05, jitter_s=0.02), seed=2)
    lat = np.array([em.decide("a", "b", f, 0.0).latency_s for f in range(2000)])
    assert lat.min() >= 0.05 and lat.max() <= 0.07
    assert lat.std() > 0.004


def test_links_down_and_restored_at_run_time():
    em = LinkEmulator(LinkParams(), seed=0)
    em.set_link("a", "b", up=False)
    assert not em.decide("a", "b", 0, 1.0).delivered and not em.decide("b", "a", 0, 1.0).delivered
    assert em.decide("a", "c", 0, 1.0).delivered
    em.set_link("a", "b", up=True)
    assert em.decide("a", "b", 1, 1.0).delivered


@given(st.lists(st.integers(0, 2), min_size=2, max_size=9))
def test_partitions_block_exactly_the_cut_pairs(assignment):
    robots = [f"r{k}" for k in range(len(assignment))]
    groups = [[r for r, g in zip(robots, assignment) if g == k] for k in range(3)]
    groups = [g for g in groups if g]
    em = LinkEmulator(LinkParams(), seed=0)
    em.set_partition(groups)
    for i, a in enumerate(robots):
        for j, b in enumerate(robots):
            if i != j:
                assert em.decide(a, b, 0, 1.0).delivered == (assignment[i] == assignment[j])
    em.heal()
    assert all(em.decide(a, b, 1, 1.0).delivered for a in robots for b in robots if a != b)


@given(st.lists(st.integers(-1, 2), min_size=2, max_size=9))
def test_robots_in_no_group_hear_and_are_heard_by_everyone(assignment):
    """A partition that names some robots only (-1: in no group): a robot in
    no group hears everyone, and everyone hears it; grouped robots hear
    their own group only (set_partition's rule)."""
    robots = [f"r{k}" for k in range(len(assignment))]
    groups = [[r for r, g in zip(robots, assignment) if g == k] for k in range(3)]
    em = LinkEmulator(LinkParams(), seed=0)
    em.set_partition([g for g in groups if g])
    for i, a in enumerate(robots):
        for j, b in enumerate(robots):
            if i != j:
                free = assignment[i] < 0 or assignment[j] < 0
                assert em.decide(a, b, 0, 1.0).delivered == (free or assignment[i] == assignment[j]), (a, b)


def test_the_vector_draws_are_the_scalar_draws():
    """uniforms (uint64 arrays, wrapping) against uniform (Python integers,
    masked), over keys that exercise every bit, large seeds and frames."""
    from camnet.mesh.links import uniform, uniforms

    rng = np.random.default_rng(0)
    keys = rng.integers(0, 2**32, 300, dtype=np.uint64)
    for seed, sender, frame, stream in [(0, 0, 0, 0), (1, 2, 4, 1), (2**63 + 5, 2**32 - 1, 10**9, 2), (-3, 7, 1, 0)]:
        vec = uniforms(seed, sender, keys, frame, stream)
        assert np.array_equal(vec, [uniform(seed, sender, int(k), frame, stream) for k in keys])
        assert ((vec >= 0) & (vec < 1)).all()


def test_a_frame_decided_at_once_is_every_link_decided_alone():
    """decide_frame (the in-process mesh model's) against decide per link, for
    every model, over 80 consecutive frames (Gilbert-Elliott chains included),
    with a link taken down and a partition set."""
    n = 10
    ids = [f"r{k}" for k in range(n)]
    pos = np.random.default_rng(1).uniform(0, 10, (n, 2))
    dist = np.linalg.norm(pos[:, None] - pos[None], axis=-1)
    senders, receivers = np.nonzero(~np.eye(n, dtype=bool))
    for params in (LinkParams(), LinkParams(model="bernoulli", loss=0.3, range_m=6.0),
                   LinkParams(model="range", loss=0.5, range_m=7.0),
                   LinkParams(model="gilbert_elliott", ge_p_good_bad=0.2, range_m=8.0)):
        one, many = LinkEmulator(params, seed=5), LinkEmulator(params, seed=5)
        for em in (one, many):
            em.set_link("r1", "r2", up=False)
            em.set_partition([["r3", "r4"], ["r5"]])
        for f in range(80):
            alone = [one.decide(ids[a], ids[b], f, dist[a, b]).delivered for a, b in zip(senders, receivers)]
            assert np.array_equal(many.decide_frame(ids, f, senders, receivers, dist[senders, receivers]), alone)
