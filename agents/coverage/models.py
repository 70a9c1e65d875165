"""One seam over the camera models of the coverage controller, so the agent,
the world's metric and the monitor need not know which field of view a team
flies: circular (§III, state (x, y, z)) or rectangular with yaw (§IV-A,
state (x, y, z, psi))."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from agents.coverage import circular, rectangular
from agents.coverage.circular import CircularCamera, Gradient
from agents.coverage.rectangular import RectCamera
from world_sim.environment import Environment, SampledQ

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class CoverageModel:
    cam: CircularCamera | RectCamera

    @property
    def state_dim(self) -> int:
        return 3 if isinstance(self.cam, CircularCamera) else 4

    def cost(self, states: FloatArray, grid: SampledQ) -> float:
        """H of (6) at the given states (n, state_dim)."""
        states = np.asarray(states, float).reshape(-1, self.state_dim)
        if isinstance(self.cam, CircularCamera):
            return circular.coverage_cost(states, grid, self.cam)
        return rectangular.coverage_cost(states, grid, self.cam)

    def gradient(
        self, own: FloatArray, others: FloatArray, *, env: Environment, grid: SampledQ, spacing_m: float
    ) -> Gradient:
        """Theorem 1 or Theorem 3 (with the INDEX errata), Algorithm 1 sampling."""
        others = np.asarray(others, float).reshape(-1, self.state_dim)
        if isinstance(self.cam, CircularCamera):
            return circular.coverage_gradient(own, others, env=env, grid=grid, cam=self.cam,
                                              arc_spacing_m=spacing_m)
        return rectangular.coverage_gradient(own, others, env=env, grid=grid, cam=self.cam,
                                             edge_spacing_m=spacing_m)

    def footprint(self, state: FloatArray, n: int = 64) -> FloatArray:
        """The field of view on the ground as a closed ring (k, 2) [m; world]."""
        c, z = np.asarray(state[:2], float), float(state[2])
        if isinstance(self.cam, CircularCamera):
            ang = np.linspace(0.0, 2.0 * math.pi, n + 1)
            r = z * self.cam.tan_theta
            return c[None, :] + r * np.column_stack([np.cos(ang), np.sin(ang)])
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
) -> FloatArray:
    """Next waypoint of Algorithm 1, p_i - k dH/dp_i, per component gains
    (k for position, yaw_gain for psi, as the paper's gain vector); the
    position step is clipped to the travel possible before the next
    waypoint, the yaw step likewise; z stays in the flyable band."""
    own = np.asarray(own, float)
    wp = circular.control_step(own[:3], grad[:3], gain=gain, max_step_m=max_step_m, z_limits_m=z_limits_m)
    if len(own) == 3:
        return wp
    dpsi = float(np.clip(-yaw_gain * grad[3], -max_yaw_step_rad, max_yaw_step_rad))
    psi = math.remainder(own[3] + dpsi, 2.0 * math.pi)
    return np.append(wp, psi)


def covered_fraction(model: CoverageModel, states: FloatArray, grid: SampledQ) -> float:
    """Fraction of Q (weighted by phi) inside at least one field of view."""
    states = np.asarray(states, float).reshape(-1, model.state_dim)
    if isinstance(model.cam, CircularCamera):
        seen = circular._inverse_f(grid.points, states, model.cam) > 0
    else:
        seen = rectangular.in_fov(grid.points, states, model.cam)
    weight = grid.phi
    return float(np.sum(weight * seen.any(axis=1)) / np.sum(weight)) if len(weight) else 0.0
