"""camnet's coverage cost H (6) for rectangular-FoV cameras with yaw (§IV-A)
and six-DOF pan/tilt cameras (§IV-B), midpoint quadrature over the sampled
Q, against the independent computation of tests/exact_coverage.py (issue 20,
deliverable 2): its own footprints from (13)-(14) and (18)-(26), exact cell
areas for the rectangles (h constant on a cell), and a converged Gauss rule on
each cell for the trapezoids (h varies with the slant range of (27)). Teams
are random, in the shipped configs' Q and optics: footprints overlapping one
another and crossing Q's boundary."""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest
from exact_coverage import (
    SUBDIVISIONS,
    exact_H_sixdof,
    grid_error_sigma,
    pantilt_rotation,
    pyramid_footprint,
    rect_cells,
    rect_footprint,
    sixdof_cells,
)
from shapely.geometry import Polygon

from camnet.agents.coverage import rectangular, sixdof
from camnet.agents.coverage.environment import sample_grid
from camnet.registry import load_config

# The cameras' heights give footprints from about 1 % to a third of Q (the tilted six-DOF ones larger). The
# overview camera (centred, nearly level, above the controller's band where it must be: H is defined at any
# height) sees all of Q, in every six-DOF team and the odd-seed rectangular ones: with w >> f (2^16 m^2
# against ~1e-5 m^2), H over a Q with a gap is w times the gap's area, blind to f.
RECT = {
    "configs/nonconvex_flyers.toml": {"z": (1.0, 6.0), "overview_z": (18.0, 20.0), "overview_yaw": 0.0},
    "configs/outdoor_coverage.toml": {"z": (5.0, 25.0), "overview_z": (78.0, 80.0), "overview_yaw": math.pi / 2},
}
SIXDOF = {
    "configs/corner_cameras.toml": {"z": (1.0, 3.0), "overview_z": (10.0, 12.0)},
    "configs/heterogeneous_cameras.toml": {"z": (1.0, 3.0), "overview_z": (13.0, 15.0)},
}
PAN_MAX_RAD, TILT_MAX_RAD = 0.6, 0.7  # inside P of §IV-B (55 and 70 degrees), footprints up to 10 |Q|

# The tolerance, in standard deviations of the grid's error as exact_coverage.grid_error_sigma models it
# from each team's own cells (the grid errs only in the grid cells that the footprints' and Q's edges cut,
# each by up to the jump in h times s^2 / 2, modelled as uniform and independent: sigma ~ s^1.5). 6 sigma
# is a 2e-9 chance of a false failure under the model, and 1.5x the largest error seen over 400 random teams
# per config at s and s/2: 3.96 sigma, an edge within 0.02 deg of 45 deg, along which the cut cells err
# coherently (the model's tail; the bulk is at 0.35-0.47 sigma rms). 6 sigma is 0.4-1.5 % of H at the
# configs' metric grids and 0.1-0.5 % at half their spacing, against 4.0 % for the smallest change of H that
# f with z for the slant range r made (median 6.5 %, 800 six-DOF teams) and a factor |Q| for H as h's mean.
TOL_SIGMAS = 6.0


@functools.cache
def setup(path: str):
    cfg = load_config(path)
    (poly,) = cfg.world.environment.polygons
    env, s = cfg.environment(), cfg.world.metrics_grid_m
    return cfg, cfg.camera.optics(), poly, {s: sample_grid(env, s), s / 2: sample_grid(env, s / 2)}


def optics(cam) -> dict:
    return {"a": cam.a, "b": cam.b_m, "half_angles_rad": cam.half_angles_rad, "w": cam.w_m2}


def random_xy(rng: np.random.Generator, vertices, n: int) -> np.ndarray:
    """n points in a box 0.4 of Q's bounding box across (footprints overlapping), placed anywhere in that
    box widened by a tenth each side (footprints crossing Q's boundary)."""
    lo, hi = np.min(vertices, axis=0), np.max(vertices, axis=0)
    size, margin = 0.4 * (hi - lo), 0.1 * (hi - lo)
    corner = rng.uniform(lo - margin, hi + margin - size)
    return corner + size * rng.uniform(0.0, 1.0, (n, 2))


def overview(rng: np.random.Generator, vertices, z_range, n_angles: int, yaw: float = 0.0) -> np.ndarray:
    """A camera above Q's centre that sees all of it."""
    centre = (np.min(vertices, axis=0) + np.max(vertices, axis=0)) / 2 + rng.uniform(-0.1, 0.1, 2)
    return np.array([*centre, rng.uniform(*z_range), yaw + rng.uniform(-0.01, 0.01),
                     *rng.uniform(-0.01, 0.01, n_angles - 1)])


def rect_team(seed: int, path: str) -> np.ndarray:
    """1-5 cameras (x, y, z, yaw), yaw anywhere; odd seeds add the overview camera."""
    _, cam, poly, _ = setup(path)
    par, rng, n = RECT[path], np.random.default_rng(seed), 1 + seed % 5
    team = np.column_stack([random_xy(rng, poly.vertices, n), rng.uniform(*par["z"], n),
                            rng.uniform(-math.pi, math.pi, n)])
    if seed % 2:
        team = np.vstack([overview(rng, poly.vertices, par["overview_z"], 1, par["overview_yaw"]), team])
        assert Polygon(poly.vertices).within(rect_footprint(team[0], cam.half_angles_rad))
    return team


def sixdof_team(seed: int, path: str) -> np.ndarray:
    """The overview camera and 2-5 cameras (x, y, z, yaw, pan, tilt), yaw anywhere, pan and tilt
    up to PAN_MAX_RAD, TILT_MAX_RAD: every team sees all of Q, so that H is f's (27) integral, not w's."""
    _, cam, poly, _ = setup(path)
    par, rng, q = SIXDOF[path], np.random.default_rng(seed), Polygon(poly.vertices)
    team = [overview(rng, poly.vertices, par["overview_z"], 3)]
    assert q.within(pyramid_footprint(team[0], cam.half_angles_rad))
    while len(team) < 3 + seed % 4:
        s = [*random_xy(rng, poly.vertices, 1)[0], rng.uniform(*par["z"]), rng.uniform(-math.pi, math.pi),
             rng.uniform(-PAN_MAX_RAD, PAN_MAX_RAD), rng.uniform(-TILT_MAX_RAD, TILT_MAX_RAD)]
        try:
            if pyramid_footprint(s, cam.half_angles_rad).area < 10 * q.area:
                team.append(s)
        except ValueError:  # a corner ray above the horizon: no bounded footprint
            continue
    return np.array(team)


def check(H: float, exact: float, sigma: float, what: str) -> None:
    assert abs(H - exact) <= TOL_SIGMAS * sigma, (
        f"{what}: H {H:.6e}, exact {exact:.6e}: {H / exact - 1:+.2e} relative, "
        f"allowed {TOL_SIGMAS * sigma / exact:.1e} ({TOL_SIGMAS:g} sigma)")


@pytest.mark.parametrize("path", RECT)
@pytest.mark.parametrize("seed", range(8))
def test_rectangular_H_is_the_exact_integral_of_h_over_Q(seed, path):
    _, cam, poly, grids = setup(path)
    team = rect_team(seed, path)
    cells = rect_cells(team, poly.vertices, **optics(cam))
    exact = sum(cell.area * h * poly.phi for cell, h in cells)
    for s, grid in grids.items():  # the metric's grid, then a finer one: closer, as sigma ~ s^1.5
        check(rectangular.coverage_cost(team, grid, cam), exact, grid_error_sigma(cells, poly.phi, s),
              f"{len(team)} cameras, {s:g} m grid")


@pytest.mark.parametrize("path", SIXDOF)
@pytest.mark.parametrize("seed", range(6))
def test_sixdof_H_is_the_exact_integral_of_h_over_Q(seed, path):
    _, cam, poly, grids = setup(path)
    team = sixdof_team(seed, path)
    cells = sixdof_cells(team, poly.vertices, **optics(cam))
    exact = poly.phi * sum(integral for _, integral, _ in cells)
    for s, grid in grids.items():
        sigma = grid_error_sigma([(cell, h_max) for cell, _, h_max in cells], poly.phi, s)
        check(sixdof.coverage_cost(team, grid, cam), exact, sigma, f"{len(team)} cameras, {s:g} m grid")


@pytest.mark.parametrize("path", SIXDOF)
def test_the_sixdof_reference_has_converged(path):
    """h is smooth on each cell: splitting every triangle into 4 once more leaves H as it was, to rounding."""
    _, cam, poly, _ = setup(path)
    team = sixdof_team(3, path)
    H, finer = (exact_H_sixdof(team, poly.vertices, poly.phi, **optics(cam), subdivisions=k)
                for k in (SUBDIVISIONS, SUBDIVISIONS + 1))
    assert finer == pytest.approx(H, rel=1e-13)


def test_the_teams_overlap_and_cross_Qs_boundary():
    """The teams above are what they claim: footprints whose edges cross Q's, and pairs (besides the
    overview camera) that overlap inside Q."""
    for path, team_of, footprint, seeds in [*((p, rect_team, rect_footprint, range(8)) for p in RECT),
                                            *((p, sixdof_team, pyramid_footprint, range(6)) for p in SIXDOF)]:
        _, cam, poly, _ = setup(path)
        q = Polygon(poly.vertices)
        crossing = overlapping = 0
        for seed in seeds:
            fps = [footprint(s, cam.half_angles_rad) for s in team_of(seed, path)]
            fps = [fp for fp in fps if not q.within(fp)]
            crossing += sum(fp.boundary.intersects(q.boundary) for fp in fps)
            overlapping += sum(a.intersection(b).intersects(q) for i, a in enumerate(fps) for b in fps[i + 1:])
        assert crossing >= 5 and overlapping >= 5, (path, crossing, overlapping)


def test_the_reference_footprints_follow_the_paper():
    """The rectangle's corners are on the edges of (14) with R of (13); the trapezoid's vertices on two
    faces each of the pyramid (24) with the normals m_k of §IV-B; level, the two coincide (theta_1 along
    world x, as R^f of (20) takes world x to the camera's y), and yaw turns them opposite ways (§IV-B:
    psi_r > 0 spins the view clockwise)."""
    t = (math.radians(35.0), math.radians(20.0))
    x, y, z, psi = 1.0, -2.0, 3.0, 0.4
    R = np.array([[math.cos(psi), math.sin(psi)], [-math.sin(psi), math.cos(psi)]])
    corners = np.asarray(rect_footprint([x, y, z, psi], t).exterior.coords)[:4]
    assert np.allclose(np.abs((corners - [x, y]) @ R.T), z * np.tan(t))
    m = np.array([[0, math.cos(t[0]), -math.sin(t[0])], [math.cos(t[1]), 0, -math.sin(t[1])],
                  [0, -math.cos(t[0]), -math.sin(t[0])], [-math.cos(t[1]), 0, -math.sin(t[1])]])
    for state in ([x, y, z, psi, 0.5, -0.3], [x, y, z, -2.0, -0.4, 0.6]):
        verts = np.asarray(pyramid_footprint(state, t).exterior.coords)[:4]
        ray = (np.column_stack([verts, np.zeros(4)]) - state[:3]) @ pantilt_rotation(*state[3:]).T
        assert np.all(np.sum(np.abs(ray @ m.T) < 1e-9, axis=1) == 2), "each vertex on two faces (24)"
        assert np.all(ray @ m.T <= 1e-9), "inside the pyramid (25)"
    assert pyramid_footprint([x, y, z, 0, 0, 0], t).symmetric_difference(
        rect_footprint([x, y, z, 0], t)).area < 1e-12
    assert pyramid_footprint([x, y, z, psi, 0, 0], t).symmetric_difference(
        rect_footprint([x, y, z, -psi], t)).area < 1e-12


@pytest.mark.parametrize("path", [*RECT, *SIXDOF])
def test_no_camera_leaves_the_prior_over_all_of_Q(path):
    """h = w everywhere (5): H = w phi |Q|."""
    _, cam, poly, grids = setup(path)
    model, dim = (rectangular, 4) if path in RECT else (sixdof, 6)
    q = Polygon(poly.vertices)
    for s, grid in grids.items():
        check(model.coverage_cost(np.zeros((0, dim)), grid, cam), cam.w_m2 * poly.phi * q.area,
              grid_error_sigma([(q, cam.w_m2)], poly.phi, s), f"no camera, {s:g} m grid")
