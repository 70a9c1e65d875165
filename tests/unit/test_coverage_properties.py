"""Invariants of the coverage cost and controller (Schwager et al. (6), (12),
Theorem 2), as properties over random teams, for both camera models:
H > 0; a small enough step along -dH/dp_i never raises H; a robot whose
field of view misses Q has zero gradient (it stops, as in Theorem 2's proof);
removing a robot never lowers H."""

import itertools
import math

import numpy as np
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely import affinity
from shapely.geometry import Point, Polygon, box

from camnet.agents.coverage.circular import CircularCamera
from camnet.agents.coverage.environment import Environment, sample_grid
from camnet.agents.coverage.models import CoverageModel
from camnet.agents.coverage.rectangular import RectCamera

ENV = Environment(polygons=(np.array([[0, 0], [3, 0], [3, 1.2], [1.4, 1.2], [1.4, 2.4], [0, 2.4]], float),),
                  phi=(1.0,))
GRID = sample_grid(ENV, 0.02)
MODELS = {
    "circular": CoverageModel(CircularCamera(a=1e-5, b_m=0.1, half_angle_rad=math.radians(35), w_m2=1e-5)),
    "rectangular": CoverageModel(RectCamera(a=1e-5, b_m=0.1, half_angles_rad=(math.radians(35),
                                                                              math.radians(20)), w_m2=1e-5)),
}


@st.composite
def teams(draw):
    name = draw(st.sampled_from(sorted(MODELS)))
    n = draw(st.integers(1, 4))
    rows = []
    for _ in range(n):
        row = [draw(st.floats(0.0, 3.0)), draw(st.floats(0.0, 2.4)), draw(st.floats(0.4, 1.6))]
        if name == "rectangular":
            row.append(draw(st.floats(-math.pi, math.pi)))
        rows.append(row)
    return name, np.array(rows)


@given(teams())
def test_cost_is_positive_and_at_most_the_prior(team):
    name, states = team
    H = MODELS[name].cost(states, GRID)
    assert 0.0 < H <= MODELS[name].cam.w_m2 * len(GRID.points) * GRID.cell_area_m2 * (1 + 1e-12)


Q_SHAPE = Polygon(ENV.polygons[0])


def fov_shape(name, state):
    """The field of view as a shapely polygon, built from (2) and (14) alone."""
    x, y, z = state[:3]
    if name == "circular":
        return Point(x, y).buffer(z * math.tan(math.radians(35)), quad_segs=256)
    hx, hy = z * math.tan(math.radians(35)), z * math.tan(math.radians(20))
    return affinity.translate(affinity.rotate(box(-hx, -hy, hx, hy), state[3], origin=(0, 0), use_radians=True), x, y)


def exact_H(name, states):
    """H of (6) with phi = 1 from exact region areas: h is constant on each
    region of Q seen by exactly the cameras of a subset S."""
    cam = MODELS[name].cam
    shapes = [fov_shape(name, s) for s in states]
    inv_f = [1.0 / (cam.a * (cam.b_m - s[2]) ** 2) for s in states]
    total = 0.0
    for mask in itertools.product([False, True], repeat=len(states)):
        region = Q_SHAPE
        for inside, shape in zip(mask, shapes):
            region = region.intersection(shape) if inside else region.difference(shape)
        h = 1.0 / (sum(f for f, m in zip(inv_f, mask) if m) + 1.0 / cam.w_m2)
        total += h * shapely.area(region)
    return total


@settings(max_examples=40)
@given(teams(), st.integers(0, 3))
def test_small_gradient_step_never_raises_the_cost(team, pick):
    """(12): a 1 mm (or 1 mrad) step along -dH/dp_i does not raise H, nor
    does a step along any single component against the sign of its partial
    derivative (each is a descent direction too). H is computed exactly
    (region areas), so that grid quadrature cannot hide or fake a rise."""
    name, states = team
    model = MODELS[name]
    i = pick % len(states)
    g = model.gradient(states[i], np.delete(states, i, 0), env=ENV, grid=sample_grid(ENV, 0.005),
                       spacing_m=0.002).dH_dp
    if np.linalg.norm(g) == 0.0:
        return
    before = exact_H(name, states)
    moved = states.copy()
    moved[i] -= 1e-3 * g / np.linalg.norm(g)
    assert exact_H(name, moved) <= before + 1e-12 * before
    for k in range(len(g)):
        if abs(g[k]) > 0.05 * np.linalg.norm(g):
            moved = states.copy()
            moved[i, k] -= 1e-3 * np.sign(g[k])
            assert exact_H(name, moved) <= before + 1e-12 * before, f"component {k}"


@given(teams())
def test_fov_outside_Q_means_zero_gradient(team):
    name, states = team
    model = MODELS[name]
    away = states[0].copy()
    away[:2] = [10.0, 10.0]  # the FoV misses Q entirely
    g = model.gradient(away, states[1:], env=ENV, grid=GRID, spacing_m=0.01)
    assert g.n_interior == 0 and g.n_boundary == 0
    assert np.all(g.dH_dp == 0.0)


@given(teams())
def test_removing_a_robot_never_lowers_the_cost(team):
    name, states = team
    model = MODELS[name]
    for i in range(len(states)):
        assert model.cost(np.delete(states, i, 0), GRID) >= model.cost(states, GRID)
