"""Theorem 3, (15)-(17) with the INDEX errata, against central finite
differences of H by an independent quadrature of (6): its own rotation,
membership test and point-in-polygon (matplotlib Path), on a Q with a hole,
at random poses with yaw anywhere in (-pi, pi] (near ±pi included), FoVs
partly outside Q and overlapping neighbours."""

import math

import numpy as np
import pytest
from helpers import central_differences
from matplotlib.path import Path as MplPath

from camnet.agents.coverage.environment import Environment, sample_grid
from camnet.agents.coverage.rectangular import RectCamera, coverage_gradient

OUTER = np.array([[0, 0], [3.2, 0], [3.2, 2.6], [0, 2.6]], float)
HOLE = np.array([[1.3, 1.0], [2.0, 1.0], [2.0, 1.6], [1.3, 1.6]], float)
CAM = RectCamera(a=1e-5, b_m=0.1, half_angles_rad=(math.radians(35), math.radians(20)), w_m2=1e-5)
FINE_M = 0.0025
STEP = {"xy": 0.01, "z": 0.01, "psi": 0.01}


class ReferenceH:
    def __init__(self) -> None:
        xs = np.arange(FINE_M / 2, 3.2, FINE_M)
        ys = np.arange(FINE_M / 2, 2.6, FINE_M)
        gx, gy = np.meshgrid(xs, ys)
        pts = np.column_stack([gx.ravel(), gy.ravel()])
        keep = MplPath(OUTER).contains_points(pts) & ~MplPath(HOLE).contains_points(pts)
        self.q = pts[keep]

    def pixels(self, s: np.ndarray) -> np.ndarray:
        """One camera's pixels per area (3) at every point, 0 where it does not see."""
        cx, cy, z, psi = s
        t1, t2 = math.tan(CAM.half_angles_rad[0]), math.tan(CAM.half_angles_rad[1])
        dx, dy = self.q[:, 0] - cx, self.q[:, 1] - cy
        along = math.cos(psi) * dx + math.sin(psi) * dy  # the camera's first image axis
        across = -math.sin(psi) * dx + math.cos(psi) * dy
        seen = (np.abs(along) <= z * t1) & (np.abs(across) <= z * t2)
        return np.where(seen, 1.0 / (CAM.a * (CAM.b_m - z) ** 2), 0.0)

    def __call__(self, states: np.ndarray) -> float:
        pixels_per_area = 1.0 / CAM.w_m2 + sum(self.pixels(s) for s in states)
        return float(np.sum(1.0 / pixels_per_area) * FINE_M**2)

    def around(self, states: np.ndarray, i: int):
        """H as a function of the states when only robot i's differs from
        `states`: the others' pixels summed once."""
        others = 1.0 / CAM.w_m2 + sum(self.pixels(s) for j, s in enumerate(states) if j != i)

        def H(moved: np.ndarray) -> float:
            assert np.array_equal(np.delete(moved, i, axis=0), np.delete(states, i, axis=0))
            return float(np.sum(1.0 / (others + self.pixels(moved[i]))) * FINE_M**2)

        return H


@pytest.fixture(scope="module")
def setup():
    env = Environment(polygons=(OUTER,), phi=(1.0,), holes=((HOLE,),))
    return env, sample_grid(env, 0.004), ReferenceH()


def configurations():
    rng = np.random.default_rng(2011)
    configs = [
        np.array([[0.9, 0.8, 0.9, 3.1], [1.9, 1.2, 1.0, -3.05]]),  # yaw near ±pi, over the hole
        np.array([[0.2, 2.4, 0.8, 0.7], [2.9, 0.3, 0.7, -2.2], [1.6, 1.4, 1.2, 1.3]]),  # partly outside Q
    ]
    for _ in range(2):
        n = rng.integers(2, 4)
        configs.append(np.column_stack([rng.uniform(0.3, 2.9, n), rng.uniform(0.3, 2.3, n),
                                        rng.uniform(0.6, 1.3, n), rng.uniform(-math.pi, math.pi, n)]))
    return configs


@pytest.mark.parametrize("states", configurations(), ids=lambda s: f"n{len(s)}")
def test_theorem3_matches_finite_differences(setup, states):
    env, grid, H = setup
    for i in range(len(states)):
        g = coverage_gradient(states[i], np.delete(states, i, axis=0), env=env, grid=grid, cam=CAM,
                              edge_spacing_m=0.002).dH_dp
        fd = central_differences(H.around(states, i), states, i, [STEP["xy"], STEP["xy"], STEP["z"], STEP["psi"]])
        # Relative error, per block of like units: position (m) and yaw (rad).
        pos_err = np.linalg.norm(g[:3] - fd[:3]) / np.linalg.norm(fd[:3])
        yaw_err = abs(g[3] - fd[3]) / max(abs(fd[3]), 0.05 * np.linalg.norm(fd[:3]))
        assert pos_err < 0.05 and yaw_err < 0.05, (i, g, fd, pos_err, yaw_err)


def test_printed_17_has_the_wrong_sign(setup):
    """The erratum is real: with the printed sign the yaw derivative would
    disagree with the finite difference in sign."""
    env, grid, H = setup
    states = np.array([[0.9, 0.8, 0.9, 0.6], [1.7, 1.1, 1.0, 2.0]])
    g = coverage_gradient(states[0], states[1:], env=env, grid=grid, cam=CAM, edge_spacing_m=0.002).dH_dp
    plus, minus = states.copy(), states.copy()
    plus[0, 3] += 0.01
    minus[0, 3] -= 0.01
    fd = (H(plus) - H(minus)) / 0.02
    assert abs(fd) > 0 and np.sign(g[3]) == np.sign(fd)


@pytest.mark.parametrize("poly", [[0.3, 2.5, -0.4], [-2.0, 1.5]], ids=["quadratic", "affine"])
def test_chain_rule_32_for_a_tied_component(setup, poly):
    """§IV-C, (32): with yaw held on the curve psi = g(x), the derivative of
    H_cnstr(x) = H(x, y, z, g(x)) by central differences matches
    dH/dx + dH/dpsi g'(x) from Theorem 3; the tied yaw has no entry of its own."""
    from camnet.agents.coverage.models import constrained_gradient
    from camnet.scenarios.coverage.config import TieCfg

    env, grid, H = setup
    tie = TieCfg(component="yaw", follows="x", poly=poly)
    chain_terms = []
    # FoVs partly outside Q, over the hole and on the neighbour (else yaw does not change H)
    for x0, y0, z0 in [(0.3, 2.3, 0.9), (1.5, 1.2, 1.0), (2.4, 0.7, 1.1)]:
        states = np.array([[x0, y0, z0, tie.g(x0)], [1.7, 1.1, 1.0, 2.0]])

        def H_cnstr(x: float, states=states) -> float:
            s = states.copy()
            s[0, 0], s[0, 3] = x, tie.g(x)
            return H(s)

        h = STEP["xy"]
        fd = (H_cnstr(x0 + h) - H_cnstr(x0 - h)) / (2 * h)
        g = coverage_gradient(states[0], states[1:], env=env, grid=grid, cam=CAM, edge_spacing_m=0.002).dH_dp
        chained = constrained_gradient(g, [(3, 0, tie)], states[0])
        scale = np.linalg.norm(g[:3])  # relative to the position block, as in the Theorem 3 test
        assert chained[3] == 0.0
        assert abs(chained[0] - fd) < 0.05 * scale, (x0, y0, chained, fd)
        chain_terms.append(abs(chained[0] - g[0]) / scale)
    assert max(chain_terms) > 0.1  # twice the tolerance: without the slope term the check would fail
