"""Q and phi(q): polygons with holes, constants, Gaussian bumps, raster."""

import numpy as np
import pytest

from camnet.agents.coverage.environment import Bump, Environment, Raster, sample_grid
from camnet.registry import load_config
from camnet.runtime.config import ConfigError

SQUARE = np.array([[0, 0], [4, 0], [4, 4], [0, 4]], float)
HOLE = np.array([[1, 1], [2, 1], [2, 2], [1, 2]], float)


def test_holes_are_outside_Q_and_area_counts_them():
    env = Environment(polygons=(SQUARE,), phi=(2.0,), holes=((HOLE,),))
    assert env.area_m2 == pytest.approx(15.0)
    assert env.phi_at(np.array([[1.5, 1.5], [3.0, 3.0], [5.0, 5.0]])).tolist() == [0.0, 2.0, 0.0]
    grid = sample_grid(env, 0.05)
    assert len(grid.points) * grid.cell_area_m2 == pytest.approx(15.0, rel=1e-3)


def test_bumps_and_raster_add_inside_Q_only():
    raster = Raster(values=np.array([[0.5, 0.0], [0.0, 7.0]]), origin_m=(0.0, 0.0), cell_m=2.0)
    env = Environment(polygons=(SQUARE,), phi=(1.0,), bumps=(Bump((3.0, 1.0), 0.5, 4.0),), raster=raster)
    q = np.array([[3.0, 1.0], [0.5, 0.5], [3.5, 3.5], [9.0, 9.0], [3.0, 3.0]])
    phi = env.phi_at(q)
    bump = lambda p: 4.0 * np.exp(-np.sum((np.array(p) - [3.0, 1.0]) ** 2) / 0.5)  # noqa: E731
    assert phi[0] == pytest.approx(1.0 + 4.0)
    assert phi[1] == pytest.approx(1.0 + 0.5 + bump([0.5, 0.5]))
    assert phi[2] == pytest.approx(1.0 + 7.0 + bump([3.5, 3.5]))
    assert phi[3] == 0.0


def test_importance_from_config(tmp_path):
    cfg = load_config("configs/indoor_coverage.toml", {
        "world.environment.bumps": [{"center": [1.5, 1.0], "sigma_m": 0.3, "peak": 5.0}],
        "world.environment.raster": {"values": [[1.0, 2.0]], "origin": [0.0, 0.0], "cell_m": 1.0},
    })
    env = cfg.environment()
    assert env.phi_at(np.array([[1.5, 0.5]]))[0] == pytest.approx(1.0 + 2.0 + 5.0 * np.exp(-0.25 / 0.18))
    with pytest.raises(ConfigError, match="rectangular"):
        load_config("configs/indoor_coverage.toml",
                    {"world.environment.raster": {"values": [[1.0, 2.0], [1.0]], "cell_m": 1.0}})


# Exact clipping of FoV boundaries (Algorithm 1's line integrals). The
# expected lengths are worked out by hand from the geometry.

TWO_ROOMS = Environment(polygons=(SQUARE, SQUARE + [6.0, 0.0]), phi=(1.0, 3.0), holes=((HOLE,), ()))


@pytest.mark.parametrize(
    "start, end, inside_m",
    [
        ((-1.0, 3.0), (5.0, 3.0), 4.0),  # through the first room, past the walls
        ((-1.0, 1.5), (5.0, 1.5), 3.0),  # through the hole: 4 m of room less 1 m of hole
        ((-1.0, 3.0), (11.0, 3.0), 8.0),  # across both rooms (disconnected Q)
        ((3.0, 3.0), (3.5, 3.5), np.hypot(0.5, 0.5)),  # wholly inside
        ((5.0, -1.0), (5.0, 5.0), 0.0),  # in the gap between the rooms
    ],
)
def test_segment_clipped_to_Q_exactly(start, end, inside_m):
    s = TWO_ROOMS.segment_samples(np.array(start), np.array(end), 0.07)
    assert s.ds.sum() == pytest.approx(inside_m, abs=1e-9)
    assert np.all(s.ds <= 0.07 + 1e-12)
    assert np.all(TWO_ROOMS.contains(s.points))
    if len(s):  # phi of the room each point lies in
        assert set(np.unique(s.phi)) <= {1.0, 3.0}


@pytest.mark.parametrize(
    "center, radius, fraction",
    [
        ((2.0, 3.0), 0.5, 1.0),  # inside the room, clear of the hole
        ((0.0, 3.0), 0.5, 0.5),  # centred on a wall: half the circle
        ((4.0, 4.0), 0.5, 0.25),  # centred on a corner: a quarter
        ((1.5, 1.5), 0.5, 0.0),  # inside the hole
        ((5.0, 2.5), 1.5, 2.0 * np.arccos(1.0 / 1.5) / np.pi),  # between the rooms: two arcs
    ],
)
def test_circle_clipped_to_Q(center, radius, fraction):
    s = TWO_ROOMS.arc_samples(np.array(center), radius, 0.01)
    # The circle is cut where it crosses Q's edges, exactly.
    assert s.ds.sum() == pytest.approx(fraction * 2 * np.pi * radius, rel=1e-12, abs=1e-9)
    assert np.allclose(np.linalg.norm(s.points - center, axis=1), radius)
    assert np.all(TWO_ROOMS.contains(s.points))
    assert np.all(np.diff(s.along) > 0) and (not len(s) or np.ptp(s.along) < 2 * np.pi)  # round once, in order
    assert np.allclose(s.points, np.array(center) + radius * np.column_stack([np.cos(s.along), np.sin(s.along)]))
    np.testing.assert_array_equal(s.phi, TWO_ROOMS.phi_at(s.points))


def test_a_circle_about_a_corner_keeps_its_quarter():
    """Centred a hair off Q's corner: the crossing at angle -0 must not wrap to 2 pi and be lost."""
    s = TWO_ROOMS.arc_samples(np.array([0.0, 0.0]), 0.5, 0.01)
    assert s.ds.sum() == pytest.approx(0.5 * np.pi * 0.5, rel=1e-12)
    s = TWO_ROOMS.arc_samples(np.array([0.0, 1e-300]), 0.5, 0.01)
    assert s.ds.sum() == pytest.approx(0.5 * np.pi * 0.5, rel=1e-12)


def test_overlapping_polygons_cut_the_boundary_where_phi_changes():
    """Two overlapping rooms of phi 1 and 3 (the larger wins where both hold a point): each sample's phi
    is phi_at's, on a circle and a segment crossing the overlap, and the lengths are Q's."""
    env = Environment(polygons=(np.array([[0, 0], [2, 0], [2, 2], [0, 2]], float),
                                np.array([[1, 0], [3, 0], [3, 2], [1, 2]], float)), phi=(1.0, 3.0))
    arc = env.arc_samples(np.array([1.5, 1.0]), 0.8, 0.005)
    np.testing.assert_array_equal(arc.phi, env.phi_at(arc.points))
    assert set(np.unique(arc.phi)) == {1.0, 3.0} and arc.ds.sum() == pytest.approx(2 * np.pi * 0.8, rel=1e-12)
    seg = env.segment_samples(np.array([-1.0, 1.0]), np.array([4.0, 1.0]), 0.01)
    np.testing.assert_array_equal(seg.phi, env.phi_at(seg.points))
    assert seg.ds.sum() == pytest.approx(3.0, rel=1e-12)
    assert seg.ds[seg.phi == 1.0].sum() == pytest.approx(1.0, rel=1e-12)


def test_arc_points_lie_at_their_own_angles_to_rounding():
    """The circle's points (formed piece by piece from a coarse and a fine angle by the sum formulas) are
    c + r (cos t, sin t) at their own `along` t, to a few ulp, one part's length apart along each arc: on
    a comb of 20 strips a circle crosses more than 16 times (the parts then laid out by repeats), on a
    room a few times."""
    comb = Environment(polygons=tuple(np.array([[x, -5.0], [x + 0.2, -5.0], [x + 0.2, 5.0], [x, 5.0]])
                                      for x in np.arange(-4.0, 4.0, 0.4)), phi=(1.0,) * 20)
    rng = np.random.default_rng(11)
    pieces = []
    for env in (comb, TWO_ROOMS):
        for _ in range(20):
            c, r = rng.uniform(-1.0, 5.0, 2), rng.uniform(0.3, 3.5)
            s = env.arc_samples(c, r, rng.uniform(0.0005, 0.02))
            if not len(s):
                continue
            want = c + r * np.column_stack([np.cos(s.along), np.sin(s.along)])
            np.testing.assert_allclose(s.points, want, rtol=0.0, atol=8e-16 * (abs(c).max() + r))
            # consecutive points of one arc lie their parts' mean length apart; a larger step is a gap
            gap = np.diff(s.along) - (s.ds[:-1] + s.ds[1:]) / (2.0 * r)
            assert np.all(gap > -1e-12)
            pieces.append(int(np.sum(gap > 1e-9)) + 1)
    assert max(pieces) > 16 and min(pieces) <= 4
