"""The two controllers compared in Wei et al. §V.

Optimized visibility, Alg. 1 (FindOptimalControl): gradient ascent in u on
P_d at the next pose, q_r(k+1) = q_r(k) + B_r u with B_r of (3) (one dt:
(29) and (37) print a second), the step eta dP_d/du, from the previous
control (clipped into U).

Deviation from the printed loop: Alg. 1 stops as soon as the next iterate
would leave the box U. Warm-started from the previous control, which often
lies on U's edge (a saturated turn or speed), that rule returns the previous
control unchanged whenever the gradient still points out of U, so the
control freezes for several steps. Here each step is projected onto U,
u' = clip_U(u + eta dP_d/du) (projected gradient ascent), and the loop stops
when ||u' - u|| <= epsilon or after `max_iter` iterations (the printed loop
has no bound). Over seeds 0-9 of §V's setting (300 steps) projection alone
raised the mean beta from 17.7 % to 29.8 %.

The bound matters for a robot in real time: with eta = 1 and epsilon = 1e-3
as printed, the projected iterate can slide along U's edge by a few 1e-3 per
iteration while P_d creeps up by 1e-5 (about one control in seven did in a
three-tracker run). 50 iterations bound a control to about 10 ms for one
robot and 60 ms on the team's P_d.

What the paper leaves open (Alg. 1 "does handle" a target out of view for
several steps only in name): when P_d at the best control found is below
`lost_p` the gradient carries no information (the Gaussian is far from the
FoV), so the robot pursues the predicted target mean instead (`pursue`):
it steers the centre of the FoV's inscribed circle, where the FoV is
widest, onto the mean; as it closes in, P_d rises and the gradient takes
over again.

Potential field (trailer) baseline, (38)-(40): a force c_p |x_p - mu| from
the centre x_p of the FoV's inscribed circle toward the target mean, split
along and across the heading: v = a_p f cos(theta_p), omega = b_p f sin(theta_p),
clipped to U. The constants are not printed; a_p = b_p = c_p = 1 by default.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from camnet.agents.tracking.models import B_r, wrap
from camnet.agents.tracking.visibility import Fov, p_detect, p_detect_gradient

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
    max_iter: int = 50
    lost_p: float = 1e-3

    def dPd_du(self, q_r: FloatArray, u: FloatArray, mu: FloatArray, Sigma: FloatArray,
               covering: Sequence[FloatArray] = ()) -> FloatArray:
        """(30): dP_d[q_r(k+1)]/du = dP_d/dq_r at q_r + B_r u, times B_r
        (of the team's P_d with teammates' FoVs `covering`)."""
        B = B_r(float(q_r[2]), self.dt)
        nxt = np.asarray(q_r, float) + B @ u
        return p_detect_gradient(nxt, mu, Sigma, self.fov, covering) @ B

    def control(self, q_r: FloatArray, mu: FloatArray, Sigma: FloatArray, u0: FloatArray, *,
                covering: Sequence[FloatArray] = ()) -> tuple[FloatArray, str]:
        """Alg. 1 from u0 (clipped into U), each step projected onto U (see
        the module text); the control and which rule gave it.

        `covering`: teammates' poses, whose FoVs already cover part of the
        Gaussian; the ascent is then on the team's P_d (the union of the
        FoVs), and the robot moves to cover what they do not. Whether the
        target is lost is judged on the robot's own P_d."""
        u = self.box.clip(np.asarray(u0, float))
        for _ in range(self.max_iter):
            nxt = self.box.clip(u + self.eta * self.dPd_du(q_r, u, mu, Sigma, covering))
            moved = float(np.linalg.norm(nxt - u))
            u = nxt
            if moved <= self.epsilon:
                break
        B = B_r(float(q_r[2]), self.dt)
        if p_detect(np.asarray(q_r, float) + B @ u, mu, Sigma, self.fov) < self.lost_p:
            return pursue(q_r, mu, self.box, self.fov, self.dt), "pursue"
        return u, "gradient"


def pursue(q_r: FloatArray, mu: FloatArray, box: ControlBox, fov: Fov, dt: float) -> FloatArray:
    """A control in U that steers the FoV's incircle centre onto the target
    mean mu [m, world frame] within one step of dt [s] as far as U allows.

    The robot turns toward mu (omega = heading error / dt, clipped) and moves
    along its heading so that mu ends the incircle-centre distance
    d_c = gamma / (1 + sin(alpha / 2)) ahead: v = (rho cos(e) - d_c) / dt,
    rho and e mu's range and bearing; v < 0 backs up when mu is closer than
    d_c or behind. |v| is capped at omega_max rho / (2 |sin e|), the speed at
    which the full turn rate still follows the circle through mu tangent to
    the heading (pure pursuit), so the robot does not circle a target beside it.
    """
    q = np.asarray(q_r, float)
    d = np.asarray(mu, float)[:2] - q[:2]
    rho = math.hypot(d[0], d[1])
    err = float(wrap(math.atan2(d[1], d[0]) - float(q[2]))) if rho > 0.0 else 0.0
    d_c = fov.gamma / (1.0 + math.sin(fov.alpha / 2.0))
    w = err / dt
    v = (rho * math.cos(err) - d_c) / dt
    s = abs(math.sin(err))
    if s > 0.0:
        v_turn = max(abs(box.w_min), abs(box.w_max)) * rho / (2.0 * s)
        v = math.copysign(min(abs(v), v_turn), v)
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

    def control(self, q_r: FloatArray, mu: FloatArray, Sigma: FloatArray, u0: FloatArray, *,
                covering: Sequence[FloatArray] = ()) -> tuple[FloatArray, str]:
        """(38)-(40); the trailer law has no P_d, so teammates' FoVs (`covering`) do not enter it."""
        xp = incircle_center(q_r, self.fov)
        d = np.asarray(mu, float)[:2] - xp
        f = self.c_p * float(np.hypot(d[0], d[1]))  # (38)
        theta_p = float(wrap(math.atan2(d[1], d[0]) - float(q_r[2])))
        u = np.array([self.a_p * f * math.cos(theta_p), self.b_p * f * math.sin(theta_p)])  # (39)-(40)
        return self.box.clip(u), "potential"
