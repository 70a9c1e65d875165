"""The lossy-link emulator, applied where a mesh frame is received.

Pure and seeded: the run seed plus (sender, receiver, frame) decides whether a
frame is dropped and how late it arrives, so `camnet sim` and `camnet up` drop
the same frames. Models: perfect, Bernoulli loss, range-dependent loss with a
hard radio range, and Gilbert-Elliott bursts; every model adds latency and
jitter, and honours links taken down and partitions set at run time.

The draws are counter-based (`uniforms`: SplitMix64's finalizer over the
seed, the two robots' keys, the frame and a stream number), so one decision
costs a hash instead of a generator, and `decide_many` makes a sender's
decisions for many receivers at once, exactly as `decide` makes each.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

LinkModelName = Literal["perfect", "bernoulli", "range", "gilbert_elliott"]


@dataclass(frozen=True)
class LinkParams:
    """Link model parameters; unused fields are ignored by the other models.

    loss: drop probability (bernoulli), or loss at the edge of range (range).
    range_m: hard radio range [m]; frames from farther away are always lost.
    ge_p_good_bad / ge_p_bad_good: per-frame transition probabilities of the
    Gilbert-Elliott chain; ge_loss_good / ge_loss_bad: loss in each state.
    latency_s + U(0, jitter_s): delivery delay [s; world clock].
    """

    model: LinkModelName = "perfect"
    loss: float = 0.0
    range_m: float = float("inf")
    ge_p_good_bad: float = 0.05
    ge_p_bad_good: float = 0.3
    ge_loss_good: float = 0.0
    ge_loss_bad: float = 0.8
    latency_s: float = 0.0
    jitter_s: float = 0.0


@dataclass(frozen=True)
class Delivery:
    delivered: bool
    latency_s: float
    reason: str  # "ok", "loss", "range", "burst", "down", "partition"


def robot_key(robot: str) -> int:
    """A stable integer for a robot id (the same in every process)."""
    return zlib.crc32(robot.encode())


_KEYS: dict[str, int] = {}


def _key(robot: str) -> int:
    """`robot_key`, remembered (a receiver asks it for every frame); a run's ids are a few hundred at most."""
    k = _KEYS.get(robot)
    if k is None:
        if len(_KEYS) > 4096:
            _KEYS.clear()
        k = _KEYS[robot] = robot_key(robot)
    return k


_GOLDEN = 0x9E3779B97F4A7C15  # SplitMix64's increment
_M64 = 2**64 - 1
STREAM_LOSS, STREAM_JITTER, STREAM_BURST = 0, 1, 2


def _mix_int(h: int) -> int:
    """SplitMix64's finalizer (a bijection of 64-bit words that mixes every bit)."""
    h = ((h ^ (h >> 30)) * 0xBF58476D1CE4E5B9) & _M64
    h = ((h ^ (h >> 27)) * 0x94D049BB133111EB) & _M64
    return h ^ (h >> 31)


def uniform(seed: int, sender: int, receiver: int, frame: int, stream: int) -> float:
    """One U[0, 1) draw of (seed, sender, receiver, frame, stream): the
    finalizer over each word in turn, in Python integers (a few microseconds;
    the reference the array form, `uniforms`, is tested against)."""
    h = seed % 2**64
    for word in (sender, receiver, frame, stream):
        h = _mix_int((h + _GOLDEN + word) & _M64)
    return (h >> 11) * 2.0**-53


_C1, _C2 = np.uint64(0xBF58476D1CE4E5B9), np.uint64(0x94D049BB133111EB)
_S11, _S27, _S30, _S31 = np.uint64(11), np.uint64(27), np.uint64(30), np.uint64(31)


def _mix_into(h: npt.NDArray[np.uint64], word: npt.ArrayLike) -> None:
    """h <- finalizer(h + golden + word), in place; uint64 sums and products wrap modulo 2^64 as the
    reference's masked integers do."""
    h += np.uint64(_GOLDEN)
    h += np.asarray(word, dtype=np.uint64)
    h ^= h >> _S30
    h *= _C1
    h ^= h >> _S27
    h *= _C2
    h ^= h >> _S31


def uniforms(seed: int, senders: npt.ArrayLike, receivers: npt.ArrayLike, frame: int,
             stream: int) -> npt.NDArray[np.float64]:
    """`uniform(seed, s, r, frame, stream)` for every (s, r) of the broadcast key arrays."""
    s, r = np.asarray(senders, dtype=np.uint64), np.asarray(receivers, dtype=np.uint64)
    h = np.full(np.broadcast_shapes(s.shape, r.shape), seed % 2**64, dtype=np.uint64)
    for word in (s, r, frame, stream):
        _mix_into(h, word)
    return (h >> _S11).astype(np.float64) * 2.0**-53


def range_loss(params: LinkParams, distance_m: float) -> float:
    """Loss grows with (d / range)^2 up to `loss` at the edge; 1 beyond range."""
    if distance_m > params.range_m:
        return 1.0
    if not np.isfinite(params.range_m):
        return params.loss
    return params.loss * (distance_m / params.range_m) ** 2


@dataclass
class _GilbertElliott:
    """One link's good/bad chain: a transition per frame, drawn from the
    link's burst stream at that frame, so it needs no generator state."""

    seed: int
    sender: int
    receiver: int
    frame: int = -1
    bad: bool = False

    def state_at(self, frame: int, params: LinkParams) -> bool:
        """Advance the chain one transition per frame up to `frame` (never backwards)."""
        while self.frame < frame:
            self.frame += 1
            u = uniform(self.seed, self.sender, self.receiver, self.frame, STREAM_BURST)
            self.bad = (u >= params.ge_p_bad_good) if self.bad else (u < params.ge_p_good_bad)
        return self.bad


@dataclass
class LinkEmulator:
    params: LinkParams
    seed: int
    down: set[frozenset[str]] = field(default_factory=set)
    groups: list[frozenset[str]] = field(default_factory=list)
    _ge: dict[tuple[str, str], _GilbertElliott] = field(default_factory=dict)
    _ge_frame: tuple[Any, ...] | None = None  # decide_frame's chains: (sender keys, receiver keys, frame, bad)

    def set_link(self, a: str, b: str, *, up: bool) -> None:
        pair = frozenset((a, b))
        if up:
            self.down.discard(pair)
        else:
            self.down.add(pair)

    def set_partition(self, groups: list[list[str]]) -> None:
        """Robots in different groups cannot hear each other; robots in no
        group hear everyone not cut by a group. An empty list heals."""
        self.groups = [frozenset(g) for g in groups]

    def heal(self) -> None:
        self.down.clear()
        self.groups = []

    def is_cut(self, a: str, b: str) -> bool:
        ga = next((g for g in self.groups if a in g), None)
        gb = next((g for g in self.groups if b in g), None)
        return ga is not None and gb is not None and ga != gb

    def _chain(self, sender: str, receiver: str) -> _GilbertElliott:
        chain = self._ge.get((sender, receiver))
        if chain is None:
            chain = self._ge[(sender, receiver)] = _GilbertElliott(self.seed, robot_key(sender), robot_key(receiver))
        return chain

    def decide(self, sender: str, receiver: str, frame: int, distance_m: float) -> Delivery:
        """Whether `receiver` hears `sender`'s frame `frame` from `distance_m` away, and how late.
        A draw a decision does not use is not made (the draws are counter-based: leaving one out
        changes no other): the perfect model's loss draw, the jitter draw where there is no jitter."""
        p = self.params
        a, b, f = _key(sender), _key(receiver), max(frame, 0)
        u_loss = 0.0 if p.model == "perfect" else uniform(self.seed, a, b, f, STREAM_LOSS)
        latency = p.latency_s + (p.jitter_s * uniform(self.seed, a, b, f, STREAM_JITTER) if p.jitter_s else 0.0)
        if frozenset((sender, receiver)) in self.down:
            return Delivery(False, latency, "down")
        if self.is_cut(sender, receiver):
            return Delivery(False, latency, "partition")
        if distance_m > p.range_m:
            return Delivery(False, latency, "range")
        if p.model == "perfect":
            return Delivery(True, latency, "ok")
        if p.model == "bernoulli":
            return Delivery(bool(u_loss >= p.loss), latency, "ok" if u_loss >= p.loss else "loss")
        if p.model == "range":
            lost = u_loss < range_loss(p, distance_m)
            return Delivery(not lost, latency, "range" if lost else "ok")
        if p.model == "gilbert_elliott":
            bad = self._chain(sender, receiver).state_at(frame, p)
            loss = p.ge_loss_bad if bad else p.ge_loss_good
            lost = u_loss < loss
            return Delivery(not lost, latency, "burst" if lost else "ok")
        raise ValueError(f"unknown link model {p.model!r}")

    def decide_frame(self, robots: list[str], frame: int, senders: npt.NDArray[np.int64],
                     receivers: npt.NDArray[np.int64], distances_m: npt.NDArray[np.float64]) -> npt.NDArray[np.bool_]:
        """Many decisions of one frame at once: element k is
        `decide(robots[senders[k]], robots[receivers[k]], frame, distances_m[k]).delivered`.
        Gilbert-Elliott chains advance a frame at a time for all the pairs
        together, so the frames must come in order and the pairs stay the same
        from call to call (as the in-process mesh model asks them); they are
        kept apart from `decide`'s."""
        p = self.params
        d = np.asarray(distances_m, dtype=float)
        keys = np.array([robot_key(r) for r in robots], dtype=np.uint64)
        ks, kr = keys[senders], keys[receivers]
        f = max(frame, 0)
        u = uniforms(self.seed, ks, kr, f, STREAM_LOSS)
        if p.model == "perfect":
            ok = np.ones(u.shape, dtype=bool)
        elif p.model == "bernoulli":
            ok = u >= p.loss
        elif p.model == "range":
            ok = ~(u < (p.loss if not np.isfinite(p.range_m) else p.loss * (d / p.range_m) ** 2))
        elif p.model == "gilbert_elliott":
            ok = ~(u < np.where(self._burst_states(ks, kr, f), p.ge_loss_bad, p.ge_loss_good))
        else:
            raise ValueError(f"unknown link model {p.model!r}")
        ok &= ~(d > p.range_m)
        if self.down or self.groups:
            ok &= np.array([frozenset((robots[a], robots[b])) not in self.down and not self.is_cut(robots[a], robots[b])
                            for a, b in zip(senders, receivers, strict=True)], dtype=bool)
        return ok

    def _burst_states(self, ks: npt.NDArray[np.uint64], kr: npt.NDArray[np.uint64],
                      frame: int) -> npt.NDArray[np.bool_]:
        """decide_frame's Gilbert-Elliott chains, the pairs (ks, kr) at `frame`."""
        p, held = self.params, self._ge_frame
        if held is None or not (np.array_equal(held[0], ks) and np.array_equal(held[1], kr)):
            held = (ks, kr, -1, np.zeros(ks.shape, dtype=bool))
        last, bad = held[2], held[3]
        if frame < last:
            raise ValueError(f"decide_frame: frame {frame} after frame {last} (the chains only go forward)")
        for k in range(last + 1, frame + 1):
            v = uniforms(self.seed, ks, kr, k, STREAM_BURST)
            bad = np.where(bad, v >= p.ge_p_bad_good, v < p.ge_p_good_bad)
        self._ge_frame = (ks, kr, frame, bad)
        return bad
