"""Theorem 4, (28)-(29), against central finite differences of H by an
independent quadrature of (6) with (27): the reference decides membership by
the angles of each point's ray in the camera frame (|atan2| within the half
angles) rather than by the face normals m_k, on a Q with a hole, at poses with
pan/tilt near their limits, yaw anywhere, FoVs partly outside Q and
overlapping neighbours."""

import math

import numpy as np
import pytest
from helpers import central_differences
from matplotlib.path import Path as MplPath

from camnet.agents.coverage.environment import Environment, sample_grid
from camnet.agents.coverage.sixdof import PanTiltCamera, coverage_gradient, rotation, vertices

OUTER = np.array([[0, 0], [3.2, 0], [3.2, 2.6], [0, 2.6]], float)
HOLE = np.array([[1.3, 1.0], [2.0, 1.0], [2.0, 1.6], [1.3, 1.6]], float)
T1, T2 = math.radians(35), math.radians(20)
CAM = PanTiltCamera(a=1e-5, b_m=0.1, half_angles_rad=(T1, T2), w_m2=1e-5)
FINE_M = 0.0025


def reference_rotation(r, p, t):
    """R^t R^p R^r R^f of (18)-(21), written out again."""
    Rr = np.array([[math.cos(r), math.sin(r), 0], [-math.sin(r), math.cos(r), 0], [0, 0, 1]])
    Rp = np.array([[1, 0, 0], [0, math.cos(p), math.sin(p)], [0, -math.sin(p), math.cos(p)]])
    Rt = np.array([[math.cos(t), 0, -math.sin(t)], [0, 1, 0], [math.sin(t), 0, math.cos(t)]])
    Rf = np.array([[0, 1, 0], [1, 0, 0], [0, 0, -1]])
    return Rt @ Rp @ Rr @ Rf


class ReferenceH:
    def __init__(self) -> None:
        xs, ys = np.arange(FINE_M / 2, 3.2, FINE_M), np.arange(FINE_M / 2, 2.6, FINE_M)
        gx, gy = np.meshgrid(xs, ys)
        pts = np.column_stack([gx.ravel(), gy.ravel()])
        pts = pts[MplPath(OUTER).contains_points(pts) & ~MplPath(HOLE).contains_points(pts)]
        self.q3 = np.column_stack([pts, np.zeros(len(pts))])

    def pixels(self, s):
        """One camera's pixels per area (3) at every point, 0 where it does not see."""
        out = np.zeros(len(self.q3))
        ray = (self.q3 - s[:3]) @ reference_rotation(*s[3:6]).T
        seen = ((ray[:, 2] > 0) & (np.abs(np.arctan2(ray[:, 1], ray[:, 2])) <= T1)
                & (np.abs(np.arctan2(ray[:, 0], ray[:, 2])) <= T2))
        slant = np.linalg.norm(self.q3[seen] - s[:3], axis=1)
        out[seen] = 1.0 / (CAM.a * (CAM.b_m - slant) ** 2)
        return out

    def __call__(self, states):
        pixels_per_area = 1.0 / CAM.w_m2 + sum(self.pixels(s) for s in states)
        return float(np.sum(1.0 / pixels_per_area) * FINE_M**2)

    def around(self, states, i):
        """H as a function of the states when only robot i's differs from
        `states`: the others' pixels summed once."""
        others = 1.0 / CAM.w_m2 + sum(self.pixels(s) for j, s in enumerate(states) if j != i)

        def H(moved):
            assert np.array_equal(np.delete(moved, i, axis=0), np.delete(states, i, axis=0))
            return float(np.sum(1.0 / (others + self.pixels(moved[i]))) * FINE_M**2)

        return H


@pytest.fixture(scope="module")
def setup():
    env = Environment(polygons=(OUTER,), phi=(1.0,), holes=((HOLE,),))
    return env, sample_grid(env, 0.004), ReferenceH()


def test_rotation_and_vertices_match_the_definitions():
    a = (0.4, -0.3, 0.2)
    np.testing.assert_allclose(rotation(*a), reference_rotation(*a), atol=1e-15)
    R = rotation(*a)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-14)
    s = np.array([1.0, 1.2, 1.1, *a])
    for v in vertices(s, CAM):  # every vertex lies on the pyramid: two faces, zero margin
        ray = R @ (np.append(v, 0.0) - s[:3])
        margins = CAM.face_normals @ ray
        assert np.sum(np.abs(margins) < 1e-9) == 2 and np.all(margins < 1e-9)


def configurations():
    pmax, tmax = CAM.pan_tilt_limits_rad()
    return [
        np.array([[1.0, 0.9, 1.0, 0.3, pmax - 0.2, 0.1], [2.2, 1.4, 1.1, -2.9, -0.2, -(tmax - 0.25)]]),
        np.array([[0.4, 2.2, 0.9, 3.1, 0.3, 0.4], [2.8, 0.5, 0.8, -1.2, -(pmax - 0.3), 0.2],
                  [1.6, 1.3, 1.3, 1.0, 0.0, 0.0]]),
    ]


@pytest.mark.parametrize("states", [pytest.param(s, marks=[pytest.mark.long] if len(s) > 2 else [])  # n3: 7-10 s,
                                    for s in configurations()], ids=lambda s: f"n{len(s)}")  # make test-long
def test_theorem4_matches_finite_differences(setup, states):
    env, grid, H = setup
    for i in range(len(states)):
        g = coverage_gradient(states[i], np.delete(states, i, axis=0), env=env, grid=grid, cam=CAM,
                              edge_spacing_m=0.002).dH_dp
        fd = central_differences(H.around(states, i), states, i, [0.01] * 3 + [0.005] * 3)
        pos_err = np.linalg.norm(g[:3] - fd[:3]) / np.linalg.norm(fd[:3])
        ang_err = np.linalg.norm(g[3:] - fd[3:]) / max(np.linalg.norm(fd[3:]), 0.05 * np.linalg.norm(fd[:3]))
        assert pos_err < 0.05 and ang_err < 0.05, (i, g, fd, pos_err, ang_err)
