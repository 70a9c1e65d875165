"""Invariants of the coverage cost and controller (Schwager et al. (6), (12),
Theorem 2), as properties over random teams, for both camera models:
H > 0; a small enough step along -dH/dp_i never raises H; a robot whose
field of view misses Q has zero gradient (it stops, as in Theorem 2's proof);
removing a robot never lowers H."""

import itertools
import math

import numpy as np
import pytest
import shapely
from helpers import central_differences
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


FINE_GRID = sample_grid(ENV, 0.005)

# FoVs that Q's boundary cuts, each (camera 0) with the fraction of it inside Q; the cut arcs and edges are
# where Theorem 1's boundary integral must stop at ∂Q. East edge: Q ∩ the circle is its west arc, through the
# angle pi (where atan2 wraps); the notch: the reflex corner (1.4, 1.2) inside the circle; west and south
# edges with a teammate overlapping; rectangles across the east edge and the notch.
PARTLY_OUTSIDE = [
    ("circular", [[3.2, 0.6, 0.8]]),
    ("circular", [[1.8, 1.5, 0.7]]),
    ("circular", [[-0.2, 2.0, 0.9], [0.6, 1.6, 1.0]]),
    ("circular", [[1.0, -0.3, 1.0], [1.5, 0.4, 0.9]]),
    ("rectangular", [[3.1, 0.5, 0.9, 0.4]]),
    ("rectangular", [[1.7, 1.6, 0.8, -0.6], [1.0, 1.0, 1.0, 0.2]]),
]


@pytest.mark.parametrize(("name", "states"), PARTLY_OUTSIDE, ids=lambda v: v if isinstance(v, str) else "")
def test_fov_partly_outside_Q_gradient_matches_finite_differences(name, states):
    """Theorem 1 / 3 where part of the FoV lies outside Q: the gradient counts
    only the boundary of Q ∩ B_i, and matches central differences of the
    exact H (region areas, shapely) to 2 % of its norm (it agrees to 0.3 % on
    a 5 mm grid with 2 mm boundary points)."""
    states = np.array(states, float)
    fov = fov_shape(name, states[0])
    inside = fov.intersection(Q_SHAPE).area / fov.area
    assert 0.1 < inside < 0.9, inside  # the case does cut the FoV
    g = MODELS[name].gradient(states[0], states[1:], env=ENV, grid=FINE_GRID, spacing_m=0.002).dH_dp
    fd = central_differences(lambda s: exact_H(name, s), states, 0, [1e-3] * states.shape[1])
    assert np.linalg.norm(fd) > 0
    np.testing.assert_allclose(g, fd, atol=0.02 * np.linalg.norm(fd), err_msg=f"{name} {states.tolist()}")


@st.composite
def fovs_outside_Q(draw):
    """A team, and a camera 0 whose FoV lies outside Q by `gap` [m] at least:
    beyond the east or south edge, or inside the L's notch (in Q's bounding
    box, not in Q)."""
    name, states = draw(teams())
    z = draw(st.floats(0.4, 1.6))
    r = z * math.hypot(math.tan(math.radians(35)), math.tan(math.radians(20)))  # encloses either FoV
    gap = draw(st.floats(0.01, 0.5))
    where = draw(st.sampled_from(["east", "south", "notch"]))
    if where == "east":
        c = (3.0 + r + gap, draw(st.floats(-1.0, 3.4)))
    elif where == "south":
        c = (draw(st.floats(-1.0, 4.0)), -(r + gap))
    else:
        z = draw(st.floats(0.4, 0.55 / math.hypot(math.tan(math.radians(35)), math.tan(math.radians(20)))))
        c = (2.2, 1.8)  # the notch is 1.6 x 1.2 m; the FoV's enclosing circle, r <= 0.55, stays 0.05 m inside it
    away = states[0].copy()
    away[:3] = [c[0], c[1], z]
    return name, np.vstack([away, states[1:]])


@given(fovs_outside_Q())
def test_fov_outside_Q_means_zero_gradient(team):
    """A FoV that misses Q: the gradient is zero, and so are the central
    differences of the exact H (a small move of that camera leaves H as it
    is: Theorem 2's stopping robots)."""
    name, states = team
    assert fov_shape(name, states[0]).intersection(Q_SHAPE).area == 0.0
    g = MODELS[name].gradient(states[0], states[1:], env=ENV, grid=GRID, spacing_m=0.01)
    fd = central_differences(lambda s: exact_H(name, s), states, 0, [1e-3] * states.shape[1])
    H = exact_H(name, states)
    assert np.all(np.abs(fd) * 2e-3 <= 1e-12 * H), fd  # H unchanged to rounding by a 1 mm (1 mrad) move
    assert np.all(g.dH_dp == 0.0), g.dH_dp
    assert g.n_interior == 0 and g.n_boundary == 0


@given(teams())
def test_removing_a_robot_never_lowers_the_cost(team):
    name, states = team
    model = MODELS[name]
    for i in range(len(states)):
        assert model.cost(np.delete(states, i, 0), GRID) >= model.cost(states, GRID)


@settings(max_examples=200)
@given(st.lists(st.floats(-10.0, 10.0), min_size=3, max_size=3), st.lists(st.floats(-1e3, 1e3), min_size=3,
                                                                          max_size=3),
       st.floats(0.01, 1.0), st.floats(1e-4, 10.0))
def test_algorithm_1_waypoint_is_the_step_clipped_to_the_travel_and_the_band(own, grad, max_step, gain):
    """Algorithm 1's waypoint p_i - k dH/dp_i, the step's length at most
    the travel before the next waypoint, z inside the flyable band: an
    independent statement of the rule, against circular.control_step."""
    from camnet.agents.coverage.circular import control_step

    own, grad = np.array(own), np.array(grad)
    band = (0.4, 2.5)
    own[2] = np.clip(abs(own[2]), *band)
    wp = control_step(own, grad, gain=gain, max_step_m=max_step, z_limits_m=band)
    step = -gain * grad
    if np.linalg.norm(step) > max_step:
        step = step / np.linalg.norm(step) * max_step
    expected = own + step
    expected[2] = min(max(expected[2], band[0]), band[1])
    np.testing.assert_allclose(wp, expected, rtol=1e-12, atol=1e-12)
    assert band[0] <= wp[2] <= band[1]
    assert np.linalg.norm(wp[:2] - own[:2]) <= max_step * (1 + 1e-12)
