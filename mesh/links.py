"""The lossy-link emulator, applied where a mesh frame is received.

Pure and seeded: the run seed plus (sender, receiver, frame) decides whether a
frame is dropped and how late it arrives, so `camnet sim` and `camnet up` drop
the same frames. Models: perfect, Bernoulli loss, range-dependent loss with a
hard radio range, and Gilbert-Elliott bursts; every model adds latency and
jitter, and honours links taken down and partitions set at run time.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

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


def range_loss(params: LinkParams, distance_m: float) -> float:
    """Loss grows with (d / range)^2 up to `loss` at the edge; 1 beyond range."""
    if distance_m > params.range_m:
        return 1.0
    if not np.isfinite(params.range_m):
        return params.loss
    return params.loss * (distance_m / params.range_m) ** 2


@dataclass
class _GilbertElliott:
    rng: np.random.Generator
    frame: int = -1
    bad: bool = False

    def state_at(self, frame: int, params: LinkParams) -> bool:
        """Advance the chain one draw per frame up to `frame` (never backwards)."""
        while self.frame < frame:
            u = self.rng.random()
            self.bad = (u >= params.ge_p_bad_good) if self.bad else (u < params.ge_p_good_bad)
            self.frame += 1
        return self.bad


@dataclass
class LinkEmulator:
    params: LinkParams
    seed: int
    down: set[frozenset[str]] = field(default_factory=set)
    groups: list[frozenset[str]] = field(default_factory=list)
    _ge: dict[tuple[str, str], _GilbertElliott] = field(default_factory=dict)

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

    def decide(self, sender: str, receiver: str, frame: int, distance_m: float) -> Delivery:
        p = self.params
        rng = np.random.default_rng([self.seed, robot_key(sender), robot_key(receiver), max(frame, 0)])
        u_loss, u_jit = rng.random(2)
        latency = p.latency_s + p.jitter_s * u_jit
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
            chain = self._ge.get((sender, receiver))
            if chain is None:
                chain = _GilbertElliott(
                    np.random.default_rng([self.seed, robot_key(sender), robot_key(receiver), 7])
                )
                self._ge[(sender, receiver)] = chain
            bad = chain.state_at(frame, p)
            loss = p.ge_loss_bad if bad else p.ge_loss_good
            lost = u_loss < loss
            return Delivery(not lost, latency, "burst" if lost else "ok")
        raise ValueError(f"unknown link model {p.model!r}")
