"""The world of Wei et al. §II and §V: truth and sensing for unicycle robots
tracking one target among known landmarks, in the bounded workspace W.

Each step: every robot moves by its control (2), the target by (7) with
(41)-(42); then every robot gets its odometry reading (4) and the
range-bearing measurements (5)-(6) of the target and of the landmarks in its
true sector FoV. Seeded: the target's path depends only on the seed, so
methods can be compared on it.

The walls of W (the paper does not say what happens there):

- The target is reflected: a step that takes it past a wall mirrors its
  position back inside and negates that velocity component (the mirror
  image of the free motion), so its stored velocity stays the one it moves
  with, instead of growing while its position is pinned at the wall.
- A robot's move that would leave W is not made: the robot turns in place
  (v = 0, omega as commanded), and its odometry reports the control actually
  applied, (0, omega) + noise, so its EKF predicts the motion that happened.
  `applied` holds each robot's applied control of the last step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from camnet.agents.tracking.models import Phi_t, Q_t, in_sector, propagate_robot, range_bearing
from camnet.agents.tracking.params import TrackingParams

FloatArray = npt.NDArray[np.float64]


def reflect(q_t: FloatArray, half_width: float) -> FloatArray:
    """The target state (x, y, vx, vy) [m, m/s] mirrored back into
    W = [-half_width, half_width]^2: each coordinate past a wall is mirrored
    at it and its velocity component negated (repeated for an overshoot of
    more than W's width)."""
    q = np.asarray(q_t, float).copy()
    for i in (0, 1):
        while abs(q[i]) > half_width:
            wall = math.copysign(half_width, q[i])
            q[i] = 2.0 * wall - q[i]
            q[i + 2] = -q[i + 2]
    return q


@dataclass(frozen=True)
class Sensed:
    """One robot's readings of one step."""

    odometry: FloatArray  # the applied (v, omega) + noise [m/s, rad/s]
    target: FloatArray | None  # (range, bearing) + noise, if the target is in view
    landmarks: dict[int, FloatArray]  # landmark index -> (range, bearing) + noise, those in view


@dataclass
class TrackingWorld:
    p: TrackingParams
    seed: int
    robots: dict[str, FloatArray]  # true poses (x, y, theta), in step order
    target: FloatArray = field(default_factory=lambda: np.zeros(4))
    k: int = 0
    applied: dict[str, FloatArray] = field(default_factory=dict, init=False)  # last step's applied (v, omega) per robot

    def __post_init__(self) -> None:
        self.robots = {rid: np.asarray(q, float).copy() for rid, q in self.robots.items()}
        self._rng_target = np.random.default_rng([self.seed, 1])
        self._rng_sense = np.random.default_rng([self.seed, 2])
        self.landmarks = self.p.landmarks()
        self._Lt = np.linalg.cholesky(Q_t(self.p.dt, self.p.target_sigma))
        self._odo_sd = np.asarray(self.p.odo_sigma, float)
        self._rb_sd = np.array([self.p.range_sigma, self.p.bearing_sigma])

    def step(self, controls: dict[str, FloatArray]) -> dict[str, Sensed]:
        """Move everything by one dt and return what each robot senses."""
        p = self.p
        for rid, q in self.robots.items():
            u = np.asarray(controls[rid], float).copy()
            nxt = propagate_robot(q, u, p.dt)
            if np.any(np.abs(nxt[:2]) > p.half_width):  # the move would leave W: turn in place
                u[0] = 0.0
                nxt = propagate_robot(q, u, p.dt)
            self.robots[rid], self.applied[rid] = nxt, u
        self.target = reflect(Phi_t(p.dt) @ self.target + self._Lt @ self._rng_target.standard_normal(4),
                              p.half_width)
        self.k += 1
        return {rid: self._sense(q, self.applied[rid]) for rid, q in self.robots.items()}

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
