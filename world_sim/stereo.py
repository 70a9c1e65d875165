"""The world of Freundlich et al. §V: targets and what a stereo rig at pose
(r, R) sees of them (the truth; agents get pixels only).

Targets: static, uniform in a cube (§V-C: the unit cube at the origin);
mobile on the "Olympic rings" (§V-D; the geometry is not printed: five
targets, one per ring of radius `ring_radius`, centres (0, 0), (+-2.2 a, 0),
(+-1.1 a, -a) in the plane x = 0 facing a camera on the -x axis, each going
round once per `ring_period`, starting at a phase drawn from the seed); or random constant acceleration (white jerk,
the model of (5b), (7)).

Sensing: a target is observed only if its position relative to the rig is
in S (§V-A); its pixels (20) are rounded to integers (quantization), after
an optional calibration error (`Distortion`) that the learned noise model of
§VI-A is fitted to remove.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from camnet.agents.stereo.rig import StereoRig, quantize

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class Distortion:
    """A calibration error in pixels (not in the paper, which has a real
    rig): a vertical misalignment `dy_right` of the right image (the rig
    model has one y, the mean of the two images', so y moves by half of
    it), a focal mismatch of the right camera `f_right_scale`, and a skew of
    y that grows with disparity, `y_per_disparity`."""

    dy_right: float = 0.0
    f_right_scale: float = 1.0
    y_per_disparity: float = 0.0

    def apply(self, px: FloatArray) -> FloatArray:
        xl, xr, y = px
        d = xl - xr
        return np.array([xl, xr * self.f_right_scale, y + 0.5 * self.dy_right + self.y_per_disparity * d])


@dataclass
class StereoWorld:
    rig: StereoRig
    targets: FloatArray  # (n, 3) true positions now
    kind: str = "static"  # static | rings | accel
    dt: float = 0.1
    ring_radius: float = 1.0
    ring_period: float = 60.0
    accel_sigma: float = 0.05
    distortion: Distortion = field(default_factory=Distortion)
    seed: int = 0
    t: float = 0.0
    phase: float = 0.0  # rings: where on its ring each target starts (drawn from the seed)

    def __post_init__(self) -> None:
        self._rng = np.random.default_rng([self.seed, 11])
        self.targets = np.asarray(self.targets, float).copy()
        self._vel = np.zeros_like(self.targets)
        self._acc = np.zeros_like(self.targets)

    @classmethod
    def static_cube(cls, rig: StereoRig, n: int, seed: int, side: float = 1.0, **kw: object) -> StereoWorld:
        rng = np.random.default_rng([seed, 10])
        return cls(rig, rng.uniform(-side / 2, side / 2, size=(n, 3)), "static", seed=seed, **kw)  # type: ignore[arg-type]

    @classmethod
    def rings(cls, rig: StereoRig, seed: int, radius: float = 1.0, period: float = 60.0, **kw: object) -> StereoWorld:
        w = cls(rig, np.zeros((5, 3)), "rings", ring_radius=radius, ring_period=period, seed=seed, **kw)  # type: ignore[arg-type]
        w.phase = float(np.random.default_rng([seed, 13]).uniform(0.0, 2.0 * math.pi))
        w.targets = w.ring_positions(0.0)
        return w

    def ring_centres(self) -> FloatArray:
        a = self.ring_radius
        return np.array([[0.0, 0.0, 0.0], [0.0, 2.2 * a, 0.0], [0.0, -2.2 * a, 0.0], [0.0, 1.1 * a, -a],
                         [0.0, -1.1 * a, -a]])

    def ring_positions(self, t: float) -> FloatArray:
        """Counter-clockwise as seen by a camera on the -x axis looking along +x."""
        ph = 2.0 * math.pi * t / self.ring_period + np.arange(5) * 2.0 * math.pi / 5 + self.phase
        offs = self.ring_radius * np.column_stack([np.zeros(5), -np.cos(ph), np.sin(ph)])
        return self.ring_centres() + offs

    def step(self) -> None:
        """The targets one dt on."""
        self.t += self.dt
        if self.kind == "rings":
            self.targets = self.ring_positions(self.t)
        elif self.kind == "accel":
            jerk = self.accel_sigma * self._rng.standard_normal(self.targets.shape) / math.sqrt(self.dt)
            self.targets = self.targets + self.dt * self._vel + 0.5 * self.dt**2 * self._acc
            self._vel = self._vel + self.dt * self._acc
            self._acc = self._acc + self.dt * jerk

    def sense(self, r: FloatArray, R: FloatArray) -> dict[int, FloatArray]:
        """Target index -> its quantized pixels (x_L, x_R, y), for the targets in S."""
        out = {}
        for i, x in enumerate(self.targets):
            p = np.asarray(R, float).T @ (x - np.asarray(r, float))
            if self.rig.in_view(p):
                out[i] = quantize(self.distortion.apply(self.rig.project(p)))
        return out


def training_set(rig: StereoRig, distortion: Distortion, n: int, seed: int, z_range: tuple[float, float] = (2.0, 40.0),
                 ) -> tuple[FloatArray, FloatArray]:
    """§VI-A's training data from the simulator: n points at random ranges
    and viewing angles inside S, their raw pixels (distorted, then rounded)
    and the projections (20) of their true positions."""
    rng = np.random.default_rng([seed, 12])
    raw, truth = [], []
    while len(raw) < n:
        z = rng.uniform(*z_range)
        p = np.array([rng.uniform(-0.5, 0.5) * rig.w * z / rig.f, rng.uniform(-0.5, 0.5) * rig.w * z / rig.f, z])
        if not rig.in_view(p):
            continue
        px = rig.project(p)
        raw.append(quantize(distortion.apply(px)))
        truth.append(px)
    return np.array(raw), np.array(truth)


TARGET_KINDS = ("static", "square", "rings", "accel")


def target_name(i: int) -> str:
    """Target i's name in messages and recordings."""
    return f"t{i + 1}"


def make_world(kind: str, rig: StereoRig, seed: int, *, n: int = 5, dt: float = 0.1, side: float = 1.0,
               ring_radius: float = 1.0, ring_period: float = 40.0, accel_sigma: float = 0.05) -> StereoWorld:
    """The targets of a run: `static` uniform in a cube of `side` at the
    origin; `square` uniform in the square of `side` on the ground (z = 0,
    the plane of a ground robot's camera, Figs. 3-4); `rings` the Olympic
    rings (§V-D); `accel` from the cube's positions, at random constant
    acceleration."""
    if kind == "square":
        xy = np.random.default_rng([seed, 10]).uniform(-side / 2, side / 2, size=(n, 2))
        return StereoWorld(rig, np.column_stack([xy, np.zeros(n)]), "static", dt=dt, seed=seed)
    if kind == "rings":
        return StereoWorld.rings(rig, seed, radius=ring_radius, period=ring_period, dt=dt)
    if kind not in ("static", "accel"):
        raise ValueError(f"unknown target kind {kind!r}: one of {', '.join(TARGET_KINDS)}")
    w = StereoWorld.static_cube(rig, n, seed, side=side, dt=dt, accel_sigma=accel_sigma)
    w.kind = kind
    return w
