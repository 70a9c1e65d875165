"""The world of Wei et al. §II and §V: truth and sensing for unicycle robots
tracking one target among known landmarks, in the bounded workspace W.

Each step: every robot moves by its control (2) (a move that would leave W
stops at its edge), the target by (7) with (41)-(42); then every robot gets
its odometry reading (4) and the range-bearing measurements (5)-(6) of the
target and of the landmarks in its true sector FoV. Seeded: the target's
path depends only on the seed, so methods can be compared on it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from agents.tracking.models import Phi_t, Q_t, in_sector, propagate_robot, range_bearing
from agents.tracking.params import TrackingParams

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class Sensed:
    """One robot's readings of one step."""

    odometry: FloatArray  # (v, omega) + noise
    target: FloatArray | None  # (range, bearing) + noise, if the target is in view
    landmarks: dict[int, FloatArray]  # landmark index -> (range, bearing) + noise, those in view


@dataclass
class TrackingWorld:
    p: TrackingParams
    seed: int
    robots: dict[str, FloatArray]  # true poses (x, y, theta), in step order
    target: FloatArray = field(default_factory=lambda: np.zeros(4))
    k: int = 0

    def __post_init__(self) -> None:
        self.robots = {rid: np.asarray(q, float).copy() for rid, q in self.robots.items()}
        self._rng_target = np.random.default_rng([self.seed, 1])
        self._rng_sense = np.random.default_rng([self.seed, 2])
        self.landmarks = self.p.landmarks()
        self._Lt = np.linalg.cholesky(Q_t(self.p.dt, self.p.target_sigma))
        self._odo_sd = np.asarray(self.p.odo_sigma, float)
        self._rb_sd = np.array([self.p.range_sigma_frac * self.p.gamma, self.p.bearing_sigma])

    def step(self, controls: dict[str, FloatArray]) -> dict[str, Sensed]:
        """Move everything by one dt and return what each robot senses."""
        p = self.p
        for rid, q in self.robots.items():
            q = propagate_robot(q, controls[rid], p.dt)
            q[:2] = np.clip(q[:2], -p.half_width, p.half_width)
            self.robots[rid] = q
        self.target = Phi_t(p.dt) @ self.target + self._Lt @ self._rng_target.standard_normal(4)
        self.target[:2] = np.clip(self.target[:2], -p.half_width, p.half_width)
        self.k += 1
        return {rid: self._sense(q, controls[rid]) for rid, q in self.robots.items()}

    def _sense(self, q: FloatArray, u: FloatArray) -> Sensed:
        p, rng = self.p, self._rng_sense
        odometry = np.asarray(u, float) + self._odo_sd * rng.standard_normal(2)
        z_t = None
        if in_sector(q, self.target[:2], p.alpha, p.gamma):
            z_t = range_bearing(q, self.target[:2]) + self._rb_sd * rng.standard_normal(2)
        near = np.flatnonzero(np.sum((self.landmarks - q[:2]) ** 2, axis=1) <= p.gamma**2)
        z_l = {int(i): range_bearing(q, self.landmarks[i]) + self._rb_sd * rng.standard_normal(2)
               for i in near if in_sector(q, self.landmarks[i], p.alpha, p.gamma)}
        return Sensed(odometry, z_t, z_l)
