"""The parameters of Wei et al. §V (what the paper leaves out is marked)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from camnet.agents.tracking.control import ControlBox
from camnet.agents.tracking.visibility import Fov

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class TrackingParams:
    """§V's parameters (what the paper leaves out is marked)."""

    alpha: float = math.pi / 6  # aperture [rad]
    gamma: float = 2.5  # radius [m]
    dt: float = 0.2
    steps: int = 300  # not printed; Fig. 3 shows a few hundred steps
    v_max: float = 3.0  # backward allowed: v in [-v_max, v_max]
    w_max: float = 0.5
    odo_sigma: tuple[float, float] = (0.02 * 3.0, math.pi / 180)  # 2 % of v_max; pi/180 rad/s
    # §V prints both "3% of the maximum detection radius of the FoV for the range measurement" and
    # "R_t ~ diag([81 76]) x 10^-4": 81e-4 m^2 is sigma = 0.09 m (3 % of 3 m), not 3 % of gamma = 2.5 m
    # (0.075 m, 56e-4 m^2); the bearing's 76e-4 is (pi/36)^2. The printed covariance is used, a fixed
    # value [m] that does not scale with gamma in the radius sweep.
    range_sigma: float = 0.09
    bearing_sigma: float = math.pi / 36
    target_sigma: float = 0.5  # (42) [m/s]
    half_width: float = 50.0  # W = [-50, 50]^2
    landmark_spacing: float = 5.0  # not printed: a grid of known landmarks over W
    robot_start: tuple[float, float, float] = (-1.5, 0.0, 0.0)  # not printed: the target ahead, in view
    eta: float = 1.0
    # not printed: the potential method's constants of (38)-(40); only a_p c_p and b_p c_p enter the law.
    # 1, the reading under which the paper's rankings hold. Tuned for the best mean beta on seeds 100-119
    # (camnet experiment visibility-readings: a_p = 8, b_p = 4) the potential method ties optimized
    # visibility at most apertures and radii (docs/tracking.md, "Readings")
    a_p: float = 1.0
    b_p: float = 1.0
    c_p: float = 1.0
    epsilon: float = 1e-3
    triangle: bool = False  # optimize over the paper's triangle instead of the sector

    def fov(self) -> Fov:
        return Fov(self.alpha, self.gamma, self.triangle)

    def box(self) -> ControlBox:
        return ControlBox(-self.v_max, self.v_max, -self.w_max, self.w_max)

    def landmarks(self) -> FloatArray:
        g = np.arange(-self.half_width, self.half_width + 1e-9, self.landmark_spacing)
        xs, ys = np.meshgrid(g, g)
        return np.column_stack([xs.ravel(), ys.ravel()])
