"""The camera-by-camera sums of 1/f (agents/coverage/footprints.py) against
the dense (points x cameras) matrices they replace, for every camera model:
the same sum wherever a team's cameras are (far off, overlapping, a 6-DOF
camera tilted until a leg of its pyramid misses the ground), whether the
points come sorted by y (a grid, banded) or not."""

import math

import numpy as np
import pytest

from camnet.agents.coverage import circular, rectangular, sixdof
from camnet.agents.coverage.circular import CircularCamera
from camnet.agents.coverage.environment import Environment, sample_grid
from camnet.agents.coverage.footprints import grid_sum
from camnet.agents.coverage.rectangular import RectCamera
from camnet.agents.coverage.sixdof import PanTiltCamera

OPTICS = dict(a=1e-5, b_m=0.1, w_m2=1e-5)
CAMS = {
    "circular": (circular, CircularCamera(half_angle_rad=math.radians(35), **OPTICS)),
    "rectangular": (rectangular, RectCamera(half_angles_rad=(math.radians(35), math.radians(20)), **OPTICS)),
    "pantilt": (sixdof, PanTiltCamera(half_angles_rad=(math.radians(35), math.radians(20)), **OPTICS)),
}
GRID = sample_grid(Environment(polygons=(np.array([[0, 0], [4, 0], [4, 3], [0, 3]], float),), phi=(1.0,)), 0.03)


def states(kind: str, rng: np.random.Generator, n: int) -> np.ndarray:
    xy = rng.uniform(-3.0, 7.0, (n, 2))  # some far outside the points' box
    z = rng.uniform(0.3, 2.0, (n, 1))
    if kind == "circular":
        return np.hstack([xy, z])
    yaw = rng.uniform(-math.pi, math.pi, (n, 1))
    if kind == "rectangular":
        return np.hstack([xy, z, yaw])
    return np.hstack([xy, z, yaw, rng.uniform(-1.2, 1.2, (n, 2))])  # wide enough for legs above the horizon


@pytest.mark.parametrize("kind", sorted(CAMS))
@pytest.mark.parametrize("order", ["grid", "shuffled", "patch"])
def test_sum_matches_the_dense_matrix(kind, order):
    """A patch: a small window of the grid, which most cameras reach only in part or miss."""
    module, cam = CAMS[kind]
    rng = np.random.default_rng(16)
    window = np.all((GRID.points >= [1.5, 1.0]) & (GRID.points <= [2.1, 1.4]), axis=1)
    q = {"grid": GRID.points, "shuffled": rng.permutation(GRID.points), "patch": GRID.points[window]}[order]
    for n in (0, 1, 7, 40, 200):
        s = states(kind, rng, n)
        dense = module._inverse_f(q, s, cam).sum(axis=1) if n else np.zeros(len(q))
        fast = module.inverse_f_sum(q, s, cam)
        np.testing.assert_allclose(fast, dense, rtol=1e-12, atol=0.0)
        np.testing.assert_array_equal(fast > 0, dense > 0)
        if n == 200:
            assert (dense > 0).mean() > 0.2  # the team covers a good part of the points: the test has teeth


def test_a_tilted_camera_whose_footprint_is_unbounded_is_not_culled():
    """A leg above the horizon: the vertices do not bound B_j, so no disc may
    stand for it (an infinite radius); its far points still count."""
    _, cam = CAMS["pantilt"]
    s = np.array([[2.0, 1.5, 1.0, 0.0, 0.0, 1.3]])
    _, radius = sixdof.reach(s, cam)
    dense = sixdof._inverse_f(GRID.points, s, cam).sum(axis=1)
    assert (dense > 0).any()
    if math.isfinite(radius[0]):  # where the legs all meet the ground, the disc holds every covered point
        centres, _ = sixdof.reach(s, cam)
        far = np.linalg.norm(GRID.points[dense > 0] - centres[0], axis=1)
        assert far.max() <= radius[0] + 1e-9
    np.testing.assert_allclose(sixdof.inverse_f_sum(GRID.points, s, cam), dense, rtol=1e-12, atol=0.0)


def test_every_bounded_disc_holds_its_footprint():
    _, cam = CAMS["pantilt"]
    rng = np.random.default_rng(7)
    s = states("pantilt", rng, 60)
    centres, radii = sixdof.reach(s, cam)
    inside = sixdof.in_fov(GRID.points, s, cam)
    bounded = np.isfinite(radii)
    assert bounded.sum() > 20 and (~bounded).sum() > 0
    for j in np.flatnonzero(bounded):
        pts = GRID.points[inside[:, j]]
        if len(pts):
            assert np.linalg.norm(pts - centres[j], axis=1).max() <= radii[j] + 1e-9


@pytest.mark.parametrize("kind", sorted(CAMS))
def test_a_grid_sums_over_its_lattice_blocks_as_the_dense_matrix_does(kind):
    """H's sum over a grid (each camera visits only its lattice block) against the dense matrix, on a Q
    with cells left out (an L), cameras in and around it."""
    module, cam = CAMS[kind]
    grid = sample_grid(Environment(polygons=(np.array([[0, 0], [4, 0], [4, 1.5], [2, 1.5], [2, 3], [0, 3]],
                                                      float),), phi=(1.0,)), 0.03)
    assert grid.lattice is not None and (grid.lattice[2] < 0).any()
    rng = np.random.default_rng(3)
    for n in (1, 9, 120):
        s = states(kind, rng, n)
        dense = module._inverse_f(grid.points, s, cam).sum(axis=1)
        np.testing.assert_allclose(grid_sum(grid, *module.terms(s, cam)), dense, rtol=1e-12, atol=0.0)
