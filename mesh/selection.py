"""Which state estimates a robot broadcasts in its TDMA slot.

Schwager et al. §VI: importance (33), the probabilistic selection (34), the
deterministic selection with persistent counters (Algorithm 2) and simple
flooding (gamma = n). Pure functions over arrays; the counters are the only
state and are passed in and returned.

Algorithm 2 as printed says `k <- arg max c_ik`; the text around it ("selecting
the index with the lowest counter value") and the requirement that the own
state, whose counter becomes 0, is chosen first both need arg min, which is
what is implemented.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

MIN_DISTANCE_M = 1e-6  # two robots at the same point: importance capped, not infinite


def importance(own_pos: FloatArray, est_pos: FloatArray) -> FloatArray:
    """g_ij = 1 / ||p_i(t) - p_j(t_ij)|| of (33) for each row of est_pos (n, d)."""
    diff = np.asarray(est_pos, float) - np.asarray(own_pos, float)
    d = np.sqrt((diff * diff).sum(axis=1))  # np.linalg.norm(diff, axis=1), without its checks
    return 1.0 / np.maximum(d, MIN_DISTANCE_M)


def selection_pmf(g: FloatArray, selectable: npt.NDArray[np.bool_], own: int) -> FloatArray:
    """P^{ij}_{M_i} of (34) over the selectable set M_i.

    g_ii is infinite, so while i is in M_i all mass is on i.
    """
    p = np.zeros(len(g))
    if selectable[own]:
        p[own] = 1.0
        return p
    gs = np.where(selectable, g, 0.0)
    total = gs.sum()
    if total > 0.0:
        p = gs / total
    return p


def select_deterministic(
    g: FloatArray,
    available: npt.NDArray[np.bool_],
    counters: FloatArray,
    *,
    own: int,
    slot_len: int,
) -> tuple[IntArray, FloatArray]:
    """Algorithm 2: up to `slot_len` indices, the own index first.

    `available[j]` says robot i holds an estimate of j; `counters` (n,) start at
    one and persist between frames. Returns the chosen indices in selection
    order and the updated counters.
    """
    c = np.asarray(counters, float).copy()
    M = np.asarray(available, bool).copy()
    chosen: list[int] = []
    for _ in range(min(slot_len, int(M.sum()))):
        p = selection_pmf(g, M, own)
        c[M] *= 1.0 - p[M]
        idx = np.flatnonzero(M)
        k = int(idx[np.argmin(c[idx])])  # lowest counter: longest wait for its importance
        M[k] = False
        c[k] = 1.0
        chosen.append(k)
    return np.array(chosen, dtype=np.int64), c


def select_deterministic_fast(
    g: FloatArray,
    available: npt.NDArray[np.bool_],
    counters: FloatArray,
    *,
    own: int,
    slot_len: int,
) -> tuple[IntArray, FloatArray]:
    """`select_deterministic` with the same arithmetic in fewer array passes
    (the mesh model's 1000-robot runs spend most of their time here). The
    counters work in one array where an index not (or no longer) selectable
    holds inf, so a pick is one argmin and an update one multiply, by
    1 - g/total with g zeroed off the selectable set (a factor of exactly 1
    there); (34)'s normaliser is summed over all n as `selection_pmf` sums
    it, so its rounding, every counter and every pick are the same."""
    M = np.asarray(available, bool)
    c = np.asarray(counters, float)
    geff = np.where(M, np.asarray(g, float), 0.0)
    w = np.where(M, c, np.inf)
    own_open = bool(M[own])
    chosen: list[int] = []
    for _ in range(min(slot_len, int(M.sum()))):
        if own_open:  # (34) puts all its mass on the own index: its counter becomes 0, the others stay
            w[own] *= 0.0
        else:
            total = geff.sum()
            if total > 0.0:
                w *= 1.0 - geff / total
        k = int(np.argmin(w))
        w[k], geff[k] = np.inf, 0.0
        own_open = own_open and k != own
        chosen.append(k)
    out = np.where(M, w, c)
    out[chosen] = 1.0
    return np.array(chosen, dtype=np.int64), out


def select_probabilistic(
    g: FloatArray,
    available: npt.NDArray[np.bool_],
    rng: np.random.Generator,
    *,
    own: int,
    slot_len: int,
) -> IntArray:
    """§VI-B: draw without replacement from (34), the own index first."""
    M = np.asarray(available, bool).copy()
    chosen: list[int] = []
    for _ in range(min(slot_len, int(M.sum()))):
        p = selection_pmf(g, M, own)
        k = int(rng.choice(len(p), p=p)) if p.sum() > 0 else int(np.flatnonzero(M)[0])
        M[k] = False
        chosen.append(k)
    return np.array(chosen, dtype=np.int64)


def select_flooding(available: npt.NDArray[np.bool_], *, own: int) -> IntArray:
    """Simple flooding: every held estimate, the own one first (slot length n)."""
    rest = [int(j) for j in np.flatnonzero(available) if j != own]
    return np.array(([own] if available[own] else []) + rest, dtype=np.int64)


class Selector(Protocol):
    """A selection policy: `select(g, available)` -> indices to broadcast."""

    def select(self, g: FloatArray, available: npt.NDArray[np.bool_]) -> IntArray: ...


@dataclass
class DeterministicSelector:
    own: int
    slot_len: int
    counters: FloatArray

    @classmethod
    def new(cls, n: int, *, own: int, slot_len: int) -> DeterministicSelector:
        return cls(own=own, slot_len=slot_len, counters=np.ones(n))

    def select(self, g: FloatArray, available: npt.NDArray[np.bool_]) -> IntArray:
        chosen, self.counters = select_deterministic_fast(
            g, available, self.counters, own=self.own, slot_len=self.slot_len
        )
        return chosen


@dataclass
class ProbabilisticSelector:
    own: int
    slot_len: int
    rng: np.random.Generator

    def select(self, g: FloatArray, available: npt.NDArray[np.bool_]) -> IntArray:
        return select_probabilistic(g, available, self.rng, own=self.own, slot_len=self.slot_len)


@dataclass
class FloodingSelector:
    own: int

    def select(self, g: FloatArray, available: npt.NDArray[np.bool_]) -> IntArray:
        return select_flooding(available, own=self.own)


def make_selector(
    name: str, *, n: int, own: int, slot_len: int, rng: np.random.Generator
) -> Selector:
    """Selection policy by config name: deterministic | probabilistic | flooding."""
    if name == "deterministic":
        return DeterministicSelector.new(n, own=own, slot_len=slot_len)
    if name == "probabilistic":
        return ProbabilisticSelector(own=own, slot_len=slot_len, rng=rng)
    if name == "flooding":
        return FloodingSelector(own=own)
    raise ValueError(f"unknown selection policy {name!r}")
