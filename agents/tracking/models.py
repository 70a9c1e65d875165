"""The models of Wei et al. §II and §V: unicycle (1)-(3) and its Jacobian
(12), odometry (4), the sector FoV and range-bearing measurements (5)-(6)
with their Jacobians (derived here: the printed (15) has typos), and the
constant-velocity target (7), (41), (42).

States: robot q_r = (x, y, theta) [m, m, rad]; target q_t = (x, y, vx, vy)
[m, m/s]; world frame x east, y north. Bearings are measured from the
robot's heading, counter-clockwise, in (-pi, pi].
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from camnet.runtime.angles import wrap_pi

FloatArray = npt.NDArray[np.float64]
wrap = wrap_pi  # angles in (-pi, pi]


def B_r(theta: float, dt: float) -> FloatArray:
    """(3): q_r(k+1) = q_r(k) + B_r u, u = (v, omega)."""
    return np.array([[math.cos(theta) * dt, 0.0], [math.sin(theta) * dt, 0.0], [0.0, dt]])


def propagate_robot(q_r: FloatArray, u: FloatArray, dt: float) -> FloatArray:
    """(2), the heading kept in (-pi, pi]."""
    q = np.asarray(q_r, float) + B_r(float(q_r[2]), dt) @ np.asarray(u, float)
    q[2] = wrap(q[2])
    return q


def Phi_r(q_r: FloatArray, u: FloatArray, dt: float) -> FloatArray:
    """(12): d f_r / d q_r."""
    th, v = float(q_r[2]), float(u[0])
    return np.array([[1.0, 0.0, -math.sin(th) * v * dt], [0.0, 1.0, math.cos(th) * v * dt], [0.0, 0.0, 1.0]])


def Phi_t(dt: float) -> FloatArray:
    """(41): constant velocity."""
    return np.array([[1.0, 0.0, dt, 0.0], [0.0, 1.0, 0.0, dt], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]])


def Q_t(dt: float, sigma: float) -> FloatArray:
    """(42): white-acceleration noise of intensity sigma^2, position and
    velocity correlated (G = I)."""
    a, b, c = dt**3 * sigma**2 / 3.0, dt**2 * sigma**2 / 2.0, dt * sigma**2
    return np.array([[a, 0.0, b, 0.0], [0.0, a, 0.0, b], [b, 0.0, c, 0.0], [0.0, b, 0.0, c]])


def range_bearing(q_r: FloatArray, x: FloatArray) -> FloatArray:
    """(5)-(6) without noise: distance and bearing of point x from the robot."""
    dx, dy = float(x[0]) - float(q_r[0]), float(x[1]) - float(q_r[1])  # scalars: this is called per landmark
    return np.array([math.hypot(dx, dy), wrap(math.atan2(dy, dx) - float(q_r[2]))])


def range_bearing_jacobians(q_r: FloatArray, x: FloatArray) -> tuple[FloatArray, FloatArray]:
    """d(rho, bearing)/d q_r (2x3) and d(rho, bearing)/d x (2x2).

    With d = x - x_r and rho = |d|: d rho/d x_r = -d^T/rho, d rho/d x = d^T/rho;
    bearing = atan2(d_y, d_x) - theta: d/d x_r = (d_y, -d_x)/rho^2,
    d/d x = (-d_y, d_x)/rho^2, d/d theta = -1."""
    dx, dy = np.asarray(x, float)[:2] - np.asarray(q_r, float)[:2]
    r2 = dx * dx + dy * dy
    r = math.sqrt(r2)
    H_r = np.array([[-dx / r, -dy / r, 0.0], [dy / r2, -dx / r2, -1.0]])
    H_x = np.array([[dx / r, dy / r], [-dy / r2, dx / r2]])
    return H_r, H_x


def in_sector(q_r: FloatArray, x: FloatArray, alpha: float, gamma: float) -> bool:
    """x in S(q_r): within `gamma` of the robot and `alpha`/2 of its heading."""
    rho, bearing = range_bearing(q_r, x)
    return bool(0.0 < rho <= gamma and abs(bearing) <= alpha / 2.0)
