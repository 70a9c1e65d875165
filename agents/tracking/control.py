"""The two controllers compared in Wei et al. §V.

Optimized visibility, Alg. 1 (FindOptimalControl): gradient ascent in u on
P_d at the next pose, q_r(k+1) = q_r(k) + B_r u with B_r of (3) (one dt:
(29) and (37) print a second), the step eta dP_d/du, stopping when the next
iterate would leave the box U or moves less than epsilon. The printed loop
has no iteration bound; `max_iter` gives it one.

What the paper leaves open (Alg. 1 "does handle" a target out of view for
several steps only in name): when P_d at the best control found is below
`lost_p` the gradient carries no information (the Gaussian is far from the
FoV), so the robot pursues the predicted target mean instead: it turns
toward it at full rate and drives toward it, slowing as the heading error
grows; as it closes in, P_d rises and the gradient takes over again.

Potential field (trailer) baseline, (38)-(40): a force c_p |x_p - mu| from
the centre x_p of the FoV's inscribed circle toward the target mean, split
along and across the heading: v = a_p f cos(theta_p), omega = b_p f sin(theta_p),
clipped to U. The constants are not printed; a_p = b_p = c_p = 1 by default.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from agents.tracking.models import B_r, wrap
from agents.tracking.visibility import Fov, p_detect, p_detect_gradient

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class ControlBox:
    """U = [v_min, v_max] x [omega_min, omega_max] [m/s, rad/s]."""

    v_min: float
    v_max: float
    w_min: float
    w_max: float

    def contains(self, u: FloatArray) -> bool:
        return bool(self.v_min <= u[0] <= self.v_max and self.w_min <= u[1] <= self.w_max)

    def clip(self, u: FloatArray) -> FloatArray:
        return np.array([min(max(u[0], self.v_min), self.v_max), min(max(u[1], self.w_min), self.w_max)])


@dataclass(frozen=True)
class VisibilityController:
    fov: Fov
    box: ControlBox
    dt: float
    eta: float = 1.0
    epsilon: float = 1e-3
    max_iter: int = 200
    lost_p: float = 1e-3

    def dPd_du(self, q_r: FloatArray, u: FloatArray, mu: FloatArray, Sigma: FloatArray) -> FloatArray:
        """(30): dP_d[q_r(k+1)]/du = dP_d/dq_r at q_r + B_r u, times B_r."""
        B = B_r(float(q_r[2]), self.dt)
        nxt = np.asarray(q_r, float) + B @ u
        return p_detect_gradient(nxt, mu, Sigma, self.fov) @ B

    def control(self, q_r: FloatArray, mu: FloatArray, Sigma: FloatArray, u0: FloatArray) -> tuple[FloatArray, str]:
        """Alg. 1 from u0 (clipped into U); the control and which rule gave it."""
        u = self.box.clip(np.asarray(u0, float))
        for _ in range(self.max_iter):
            step = self.eta * self.dPd_du(q_r, u, mu, Sigma)
            nxt = u + step
            if not self.box.contains(nxt) or np.linalg.norm(nxt - u) <= self.epsilon:
                break
            u = nxt
        B = B_r(float(q_r[2]), self.dt)
        if p_detect(np.asarray(q_r, float) + B @ u, mu, Sigma, self.fov) < self.lost_p:
            return pursue(q_r, mu, self.box), "pursue"
        return u, "gradient"


def pursue(q_r: FloatArray, mu: FloatArray, box: ControlBox) -> FloatArray:
    """Turn toward the target mean at full rate and drive toward it."""
    d = np.asarray(mu, float)[:2] - np.asarray(q_r, float)[:2]
    err = float(wrap(math.atan2(d[1], d[0]) - float(q_r[2])))
    w = box.w_max if err > 0 else box.w_min
    if abs(err) < abs(w) * 0.2:  # close to aligned: a proportional turn
        w = err / 0.2
    v = box.v_max * max(0.0, math.cos(err)) * min(1.0, math.hypot(d[0], d[1]) / 1.0)
    return box.clip(np.array([v, w]))


def incircle_center(q_r: FloatArray, fov: Fov) -> FloatArray:
    """Centre of the circle inscribed in the sector: on the heading at
    gamma / (1 + sin(alpha / 2)) from the apex."""
    d = fov.gamma / (1.0 + math.sin(fov.alpha / 2.0))
    return np.asarray(q_r, float)[:2] + d * np.array([math.cos(q_r[2]), math.sin(q_r[2])])


@dataclass(frozen=True)
class PotentialController:
    fov: Fov
    box: ControlBox
    a_p: float = 1.0
    b_p: float = 1.0
    c_p: float = 1.0

    def control(self, q_r: FloatArray, mu: FloatArray, Sigma: FloatArray, u0: FloatArray) -> tuple[FloatArray, str]:
        xp = incircle_center(q_r, self.fov)
        d = np.asarray(mu, float)[:2] - xp
        f = self.c_p * float(np.hypot(d[0], d[1]))  # (38)
        theta_p = float(wrap(math.atan2(d[1], d[0]) - float(q_r[2])))
        u = np.array([self.a_p * f * math.cos(theta_p), self.b_p * f * math.sin(theta_p)])  # (39)-(40)
        return self.box.clip(u), "potential"
