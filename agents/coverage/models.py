"""One seam over the camera models of the coverage controller, so the agent,
the world's metric and the monitor need not know which field of view a team
flies: circular (§III, state (x, y, z)), rectangular with yaw (§IV-A,
state (x, y, z, psi)) or six degrees of freedom (§IV-B, state (x, y, z,
psi_r, psi_p, psi_t))."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import numpy.typing as npt

from camnet.agents.coverage import circular, rectangular, sixdof
from camnet.agents.coverage.circular import CircularCamera, Gradient
from camnet.agents.coverage.environment import Environment, SampledQ
from camnet.agents.coverage.rectangular import RectCamera
from camnet.agents.coverage.sixdof import PanTiltCamera

FloatArray = npt.NDArray[np.float64]


class Tie(Protocol):
    """A component held on a curve of another, y = g(x) (§IV-C)."""

    def g(self, x: float) -> float: ...

    def dg(self, x: float) -> float: ...


def constrained_gradient(dH_dp: FloatArray, ties: list[tuple[int, int, Tie]], state: FloatArray) -> FloatArray:
    """(32): dH_cnstr/dx = dH/dx + dH/dy dg/dx for each tie y = g(x); the
    tied y's own entry is dropped (it is not a free variable)."""
    out = np.asarray(dH_dp, float).copy()
    for y, x, tie in ties:
        out[x] += dH_dp[y] * tie.dg(float(state[x]))
    for y, _, _ in ties:
        out[y] = 0.0
    return out


@dataclass(frozen=True)
class CoverageModel:
    cam: CircularCamera | RectCamera | PanTiltCamera

    @property
    def state_dim(self) -> int:
        if isinstance(self.cam, CircularCamera):
            return 3
        return 4 if isinstance(self.cam, RectCamera) else 6

    def cost(self, states: FloatArray, grid: SampledQ) -> float:
        """H of (6) at the given states (n, state_dim)."""
        states = np.asarray(states, float).reshape(-1, self.state_dim)
        if isinstance(self.cam, CircularCamera):
            return circular.coverage_cost(states, grid, self.cam)
        if isinstance(self.cam, RectCamera):
            return rectangular.coverage_cost(states, grid, self.cam)
        return sixdof.coverage_cost(states, grid, self.cam)

    def gradient(
        self, own: FloatArray, others: FloatArray, *, env: Environment, grid: SampledQ, spacing_m: float
    ) -> Gradient:
        """Theorem 1, 3 (with the INDEX errata) or 4, Algorithm 1 sampling."""
        others = np.asarray(others, float).reshape(-1, self.state_dim)
        if isinstance(self.cam, CircularCamera):
            return circular.coverage_gradient(own, others, env=env, grid=grid, cam=self.cam,
                                              arc_spacing_m=spacing_m)
        if isinstance(self.cam, RectCamera):
            return rectangular.coverage_gradient(own, others, env=env, grid=grid, cam=self.cam,
                                                 edge_spacing_m=spacing_m)
        return sixdof.coverage_gradient(own, others, env=env, grid=grid, cam=self.cam, edge_spacing_m=spacing_m)

    def footprint(self, state: FloatArray, n: int = 64) -> FloatArray:
        """The field of view on the ground as a closed ring (k, 2) [m; world]."""
        c, z = np.asarray(state[:2], float), float(state[2])
        if isinstance(self.cam, CircularCamera):
            ang = np.linspace(0.0, 2.0 * math.pi, n + 1)
            r = z * self.cam.tan_theta
            return c[None, :] + r * np.column_stack([np.cos(ang), np.sin(ang)])
        if isinstance(self.cam, PanTiltCamera):
            v = sixdof.vertices(np.asarray(state, float), self.cam)
            return np.vstack([v, v[:1]])
        half = z * self.cam.tan_theta
        corners = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1], [1, 1]], float) * half
        return c[None, :] + corners @ rectangular.rotation(float(state[3]))


def control_step(
    own: FloatArray,
    grad: FloatArray,
    *,
    gain: float,
    yaw_gain: float,
    max_step_m: float,
    max_yaw_step_rad: float,
    z_limits_m: tuple[float, float],
    pan_tilt_gain: float = 0.0,
    pan_tilt_limits_rad: tuple[float, float] = (0.0, 0.0),
) -> FloatArray:
    """Next waypoint of Algorithm 1, p_i - k dH/dp_i, per component gains
    (the paper's gain vector: k for position, yaw_gain for psi_r,
    pan_tilt_gain for psi_p and psi_t); the position step is clipped to the
    travel possible before the next waypoint, each angle step to
    max_yaw_step_rad; z stays in the flyable band and pan/tilt inside the
    state space P (|pan|, |tilt| below their limits)."""
    own = np.asarray(own, float)
    wp = circular.control_step(own[:3], grad[:3], gain=gain, max_step_m=max_step_m, z_limits_m=z_limits_m)
    if len(own) == 3:
        return wp
    dpsi = float(np.clip(-yaw_gain * grad[3], -max_yaw_step_rad, max_yaw_step_rad))
    out = np.append(wp, math.remainder(own[3] + dpsi, 2.0 * math.pi))
    if len(own) == 4:
        return out
    for k, limit in ((4, pan_tilt_limits_rad[0]), (5, pan_tilt_limits_rad[1])):
        step = float(np.clip(-pan_tilt_gain * grad[k], -max_yaw_step_rad, max_yaw_step_rad))
        out = np.append(out, float(np.clip(own[k] + step, -limit, limit)))
    return out


def covered_fraction(model: CoverageModel, states: FloatArray, grid: SampledQ) -> float:
    """Fraction of Q (weighted by phi) inside at least one field of view."""
    states = np.asarray(states, float).reshape(-1, model.state_dim)
    module = circular if isinstance(model.cam, CircularCamera) else \
        rectangular if isinstance(model.cam, RectCamera) else sixdof
    seen = module.inverse_f_sum(grid.points, states, model.cam) > 0  # every term is positive inside its FoV
    weight = grid.phi
    return float(np.sum(weight * seen) / np.sum(weight)) if len(weight) else 0.0
