"""Schwager et al. §VI measured: how fast the TDMA broadcaster carries robot
states over several hops under Algorithm 2, the probabilistic selection
(34) and simple flooding, at equal channel capacity.

Equal capacity: every method puts state entries on the air at the same
rate, one per `entry_airtime_s` (tau). A slot carries gamma entries
(flooding: n, its whole table), so a slot lasts gamma * tau and a frame
n * gamma * tau (`MeshCfg.frame_s`): the frame of Algorithm 2 and (34) grows
linearly with n, flooding's quadratically.

The model is the mesh's own parts at slot resolution: the selections of
`mesh/selection.py`, the link emulator of `mesh/links.py` deciding each
(sender, receiver, frame), and per robot a table keeping the newest stamp
of every robot with the position it carried (`mesh/table.py`'s rule;
importance (33) is computed from those positions). Robot k owns slot k. A
state is stamped at the start of its owner's slot and heard at the slot's
end, by every robot within radio range whose frame the emulator delivers;
what a robot heard by the end of a slot it relays from its next slot on.

Measured (`propagate`): the age of robot j's entry at robot i, sampled on a
fixed grid of times the same for every method, against the hop distance
from j to i; the time until a new state of a robot (or a newer one) is held
by every robot; the share of each robot's controller-relevant neighbours
(within `overlap_m`, where footprints can overlap) whose entry is younger
than one control period.

Lower bounds, for every method: robot j speaks once a frame and a k-hop
path needs k slots, so the stamp i holds at t is at most the last slot
start s of j with s + k * slot_s <= t. Averaged over time, the age is at
least k * slot_s + frame_s / 2 (a sawtooth from k slots to k slots plus a
frame); a new state reaches everyone no sooner than ecc(j) slots, ecc(j)
the hop eccentricity of j.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import numpy.typing as npt
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import shortest_path
from scipy.spatial import cKDTree

from camnet.mesh.links import LinkEmulator, LinkParams
from camnet.mesh.selection import importance, make_selector
from camnet.runtime.config import MeshCfg

Method = Literal["deterministic", "probabilistic", "flooding"]
Topology = Literal["line", "grid", "rgg"]
METHODS: tuple[Method, ...] = ("deterministic", "probabilistic", "flooding")
FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


@dataclass(frozen=True)
class Team:
    """Where n robots are, their radio range and how they move."""

    positions: FloatArray  # (n, 2) [m] at t = 0
    range_m: float
    box: tuple[float, float]  # the field's extent [m]: random waypoints are drawn in [0, w] x [0, h]
    speed_mps: float = 0.0  # random waypoint speed; 0: static


def layout(topology: Topology, n: int, range_m: float, seed: int, speed_mps: float = 0.0) -> Team:
    """A line or a grid at 0.75 of the radio range apart (a line's robots hear
    their two neighbours, a grid's its four), or a random geometric graph: n
    robots uniform in a square sized for a mean of about eight neighbours in
    range (well below the team's extent, so most pairs are several hops
    apart), drawn again from the seed until it is connected."""
    spacing = 0.75 * range_m
    if topology == "line":
        pos = np.column_stack([spacing * np.arange(n), np.zeros(n)])
        return Team(pos, range_m, (spacing * max(n - 1, 1), spacing), speed_mps)
    if topology == "grid":
        cols = int(np.ceil(np.sqrt(n)))
        k = np.arange(n)
        pos = spacing * np.column_stack([k % cols, k // cols]).astype(float)
        return Team(pos, range_m, (spacing * max(cols - 1, 1), spacing * max((n - 1) // cols, 1)), speed_mps)
    if topology == "rgg":
        side = range_m * np.sqrt(n * np.pi / 8.0)
        rng = np.random.default_rng([seed, n, 1])
        for _ in range(1000):
            pos = rng.uniform(0.0, side, (n, 2))
            if np.isfinite(hops(pos, range_m)).all():
                return Team(pos, range_m, (side, side), speed_mps)
        raise RuntimeError(f"no connected random geometric graph of {n} robots in 1000 draws")
    raise ValueError(f"unknown topology {topology!r}: line, grid or rgg")


def hops(pos: FloatArray, range_m: float, sources: IntArray | None = None) -> FloatArray:
    """Hop distances of the graph linking robots within range, (n, n) or
    (len(sources), n) from the given sources; inf where unreachable."""
    n = len(pos)
    pairs = cKDTree(pos).query_pairs(range_m, output_type="ndarray")  # the links, each once (a k-d tree: O(n log n))
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n)).tocsr()
    return np.asarray(shortest_path(graph, unweighted=True, directed=False, indices=sources))


@dataclass
class Mover:
    """The random waypoint model: each robot flies at `speed` to a waypoint
    uniform in the box, then draws the next."""

    team: Team
    rng: np.random.Generator
    pos: FloatArray = field(init=False)
    goal: FloatArray = field(init=False)

    def __post_init__(self) -> None:
        self.pos = self.team.positions.astype(float).copy()
        self.goal = self._draw(len(self.pos))

    def _draw(self, k: int) -> FloatArray:
        w, h = self.team.box
        return self.rng.uniform([0.0, 0.0], [w, h], (k, 2))

    def advance(self, dt_s: float) -> None:
        if self.team.speed_mps <= 0.0:
            return
        left = dt_s * self.team.speed_mps
        gap = self.goal - self.pos
        dist = np.linalg.norm(gap, axis=1)
        arrive = dist <= left
        step = np.where(arrive[:, None], gap, gap * (left / np.maximum(dist, 1e-12))[:, None])
        self.pos += step
        if arrive.any():
            self.goal[arrive] = self._draw(int(arrive.sum()))


@dataclass
class Result:
    """What one run of `propagate` measured."""

    method: Method
    n: int
    slot_s: float
    frame_s: float
    duration_s: float
    age_by_hop: dict[int, FloatArray]  # hop distance -> every sampled age [s] of an entry that far
    never_heard: int  # sampled (i, j) pairs where i held nothing of j yet
    reach_s: FloatArray  # per new state (given after the warm-up): until every robot held it or a newer one [s]
    reach_bound_s: FloatArray  # ecc(j) slots for each of those states [s] (nan for a moving team)
    unreached: int  # new states (of the same window) not held by everyone by the end of the run
    relevant_fresh: float  # share of controller-relevant pairs sampled whose entry was younger than control_s
    samples: list[tuple[float, FloatArray]] = field(default_factory=list)  # (t, ages (n, n)) with keep_samples
    # with own_slot_ages (a static team): hop -> the ages robot i held at the start of each of its own slots
    # after the warm-up, the instants at which `camnet up`'s agents report their tables' ages
    own_slot_age_by_hop: dict[int, FloatArray] = field(default_factory=dict)


MAX_PAIRS = 40_000  # sampled (i, j) pairs per sample time: every pair up to 200 robots, beyond that a subset


def pair_sample(n: int, seed: int, max_pairs: int = MAX_PAIRS) -> tuple[IntArray, IntArray]:
    """The (i, j) pairs whose ages are sampled: all n (n - 1) of them if that
    is at most `max_pairs`, otherwise every i against a set of sources j drawn
    from the seed (the same for every method), as many as fit in max_pairs."""
    if n * (n - 1) <= max_pairs:
        i, j = np.nonzero(~np.eye(n, dtype=bool))
        return i, j
    sources = np.sort(np.random.default_rng([seed, n, 3]).choice(n, size=max(1, max_pairs // (n - 1)),
                                                                    replace=False))
    i, j = np.meshgrid(np.arange(n), sources, indexing="ij")
    keep = i != j
    return i[keep], j[keep]


def _distances(pos: FloatArray) -> FloatArray:
    diff = pos[:, None, :] - pos[None, :, :]
    return np.sqrt(np.einsum("ijk,ijk->ij", diff, diff))


def propagate(team: Team, method: Method, *, slot_len: int, entry_airtime_s: float, link: LinkParams,
              duration_s: float, seed: int, sample_s: float, warmup_s: float, overlap_m: float = 0.0,
              control_s: float = 1.0, keep_samples: bool = False, max_pairs: int = MAX_PAIRS,
              own_slot_ages: bool = False) -> Result:
    """Run the mesh of `team` under `method` for `duration_s` of world time.

    Frame by frame: the link emulator decides a whole frame's (sender,
    receiver) pairs at once (`LinkEmulator.decide_frame`, the same decisions
    as `decide` per pair), a moving team's positions at every slot of the
    frame are laid out first, and the ages are sampled over `pair_sample`'s
    pairs (`keep_samples` keeps the whole (n, n) age matrix of every sample).
    """
    n = len(team.positions)
    gamma = MeshCfg(selection=method, slot_len=slot_len, entry_airtime_s=entry_airtime_s).slot_entries(n)
    slot_s = gamma * entry_airtime_s
    frame_s = n * slot_s
    emu = LinkEmulator(link, seed)
    ids = [f"r{k}" for k in range(n)]
    rng = np.random.default_rng([seed, 34])  # (34)'s draws, one stream for the team
    selectors = [make_selector(method, n=n, own=o, slot_len=gamma, rng=rng) for o in range(n)]
    mover = Mover(team, np.random.default_rng([seed, 7]))
    moving = team.speed_mps > 0.0
    S = np.full((n, n), -np.inf)  # S[i, j]: the stamp of j's newest state i holds [s]
    E = np.zeros((n, n, 2))  # E[i, j]: the position that state carried
    front: list[list[tuple[float, float]]] = [[] for _ in range(n)]  # per j: (t, min_i S[i, j]) as it rises
    stamps: list[list[float]] = [[] for _ in range(n)]  # per j: the stamps it gave its own state
    static_hops = hops(team.positions, team.range_m) if not moving else None
    PI, PJ = pair_sample(n, seed, max_pairs)  # the sampled pairs (i, j)
    sources = np.unique(PJ)
    # the pairs the emulator decides each frame: those in range of a static team, every pair of a moving one
    if moving:
        LS, LR = np.nonzero(~np.eye(n, dtype=bool))
    else:
        D_static = _distances(team.positions)
        LS, LR = np.nonzero((D_static <= team.range_m) & ~np.eye(n, dtype=bool))
    bounds = np.searchsorted(LS, np.arange(n + 1))  # sender o's pairs: [bounds[o], bounds[o + 1])
    ages: dict[int, list[FloatArray]] = {}
    own_ages: dict[int, list[float]] = {}
    never, fresh, relevant = 0, 0, 0
    samples: list[tuple[float, FloatArray]] = []
    # the sample times: uniform over the run after its warm-up, drawn from the seed alone, so every method is
    # sampled at the same times, at no fixed phase of any method's frame
    when = np.sort(np.random.default_rng([seed, 5]).uniform(warmup_s, duration_s,
                                                                max(1, int((duration_s - warmup_s) / sample_s))))
    due = iter(list(when) + [np.inf])
    t_next = next(due)
    n_slots = int(np.ceil(duration_s / slot_s))
    P = np.empty((0, n, 2))  # a moving team: its positions at each slot of the frame
    heard_by: list[IntArray] = []
    for s in range(n_slots + 1):
        t = s * slot_s
        f, o = divmod(s, n)
        if o == 0:  # a new frame: where everyone is at each of its slots, and who hears whom
            if moving:
                P = np.empty((n, n, 2))
                for k in range(n):
                    P[k] = mover.pos
                    mover.advance(slot_s)
                # the distance at the sender's slot matters to the decision only under the range model;
                # otherwise range is applied slot by slot below, over the sender's row alone
                d = np.linalg.norm(P[LS, LS] - P[LS, LR], axis=1) if link.model == "range" else np.zeros(LS.size)
            else:
                d = D_static[LS, LR]
            ok = emu.decide_frame(ids, f, LS, LR, d) & (d <= team.range_m)
            heard_by = [LR[bounds[k]:bounds[k + 1]][ok[bounds[k]:bounds[k + 1]]] for k in range(n)]
        pos = P[o] if moving else team.positions
        while t_next < t + slot_s:  # the samples in [t, t + slot): this slot's frames are heard only at its end
            A = t_next - S[PI, PJ]
            if static_hops is not None:
                H = static_hops[PI, PJ]
            else:
                H = hops(pos, team.range_m, sources)[np.searchsorted(sources, PJ), PI]
            heard = np.isfinite(A)
            never += int((~heard).sum())
            hopped = heard & np.isfinite(H)  # (a moving team's graph may be cut: no hop distance)
            order = np.argsort(H[hopped], kind="stable")  # by hop distance, each hop's pairs in their order
            Hh, Ah = H[hopped][order], A[hopped][order]
            cuts = np.flatnonzero(np.diff(Hh)) + 1
            for k, chunk in zip(Hh[np.r_[0, cuts]] if Hh.size else [], np.split(Ah, cuts), strict=False):
                ages.setdefault(int(k), []).append(chunk)
            if overlap_m > 0.0:
                near = np.linalg.norm(pos[PI] - pos[PJ], axis=1) <= overlap_m
                relevant += int(near.sum())
                fresh += int((near & (A <= control_s)).sum())
            if keep_samples:
                samples.append((t_next, t_next - S))
            t_next = next(due)
        if s == n_slots:
            break
        if own_slot_ages and static_hops is not None and t >= warmup_s:
            for j in np.flatnonzero(np.isfinite(S[o])):
                if j != o:
                    own_ages.setdefault(int(static_hops[o, j]), []).append(t - S[o, j])
        S[o, o], E[o, o] = t, pos[o]
        stamps[o].append(t)
        avail = np.isfinite(S[o])
        chosen = selectors[o].select(importance(pos[o], E[o]), avail)
        L = heard_by[o]
        if moving and L.size:
            gap = P[o, L] - pos[o]
            L = L[np.sqrt((gap * gap).sum(axis=1)) <= team.range_m]  # as np.linalg.norm(gap, axis=1)
        if L.size == 0:
            continue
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
                  fresh / relevant if relevant else float("nan"), samples,
                  {k: np.array(v) for k, v in sorted(own_ages.items())})
