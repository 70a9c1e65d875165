"""Sums over fields of view, camera by camera: the sum over j of 1/f(p_j, q)
of (5) at points q, as every coverage model needs it, without the (m, n)
matrix of every point against every camera.

A camera contributes only where its field of view B_j is, so the sum visits
only the cameras whose footprint's bounding disc reaches the points' bounding
box, and of each only the points in its band of y (where the points are sorted
by y, as a `SampledQ` and its subsets are). The result is the dense sum's, up
to the order of the additions: a camera or a point left out is one whose term
is exactly zero. This is what makes a controller step and the world's H cost
O(points in each FoV) instead of O(points x cameras) (issue 16: at 100
robots each controller would otherwise test every point of its own FoV
against 99 others, and the world every cell of Q against 100).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]

# A camera's term at the points (xs, ys) given, as an array of their length: (xs, ys, j) -> values
Column = Callable[[FloatArray, FloatArray, int], FloatArray]

class Grid(Protocol):
    """A grid's points and its lattice blocks (environment.SampledQ)."""

    points: FloatArray
    lattice: object | None  # None: the points are no lattice

    def block(self, lo: FloatArray, hi: FloatArray) -> npt.NDArray[np.int64] | None: ...


MARGIN_M = 1e-9  # the bounding tests' slack: a camera exactly at the reach of a point is kept


def sorted_by_y(ys: FloatArray) -> bool:
    return len(ys) < 2 or bool(np.all(ys[1:] >= ys[:-1]))


def footprint_sum(q: FloatArray, centres: FloatArray, radii: FloatArray, column: Column) -> FloatArray:
    """Sum over cameras j of column(x, y, j) at the points q (m, 2), where
    column is zero outside the disc of centre centres[j] (2,) and radius
    radii[j] (inf: no bound). Cameras whose disc misses the points' bounding
    box are not visited; where q is sorted by y each camera sees only the
    points of its band of y."""
    q = np.asarray(q, float).reshape(-1, 2)
    out = np.zeros(len(q))
    if not len(q) or not len(centres):
        return out
    lo, hi = q.min(axis=0), q.max(axis=0)
    reach = radii[:, None] + MARGIN_M
    near = np.all((centres + reach >= lo) & (centres - reach <= hi), axis=1)
    if not near.any():
        return out
    xs, ys = np.ascontiguousarray(q[:, 0]), np.ascontiguousarray(q[:, 1])
    banded = sorted_by_y(ys)
    for j in np.flatnonzero(near):
        if banded and np.isfinite(radii[j]):
            rows = band(ys, centres[j, 1] - radii[j], centres[j, 1] + radii[j])
            if rows.start < rows.stop:
                out[rows] += column(xs[rows], ys[rows], int(j))
        else:
            out += column(xs, ys, int(j))
    return out


def grid_sum(grid: Grid, centres: FloatArray, radii: FloatArray, column: Column) -> FloatArray:
    """`footprint_sum` over a grid's points: each camera visits only the
    lattice block of cells under its disc (where the grid is a lattice;
    cameras without a bound, and grids that are no lattice, visit them all)."""
    if grid.lattice is None:
        return footprint_sum(grid.points, centres, radii, column)
    out = np.zeros(len(grid.points))
    for j in range(len(centres)):
        reach = radii[j] + MARGIN_M
        if not np.isfinite(reach):
            out += column(np.ascontiguousarray(grid.points[:, 0]), np.ascontiguousarray(grid.points[:, 1]), j)
            continue
        cells = grid.block(centres[j] - reach, centres[j] + reach)
        if cells is not None and len(cells):
            pts = grid.points[cells]
            out[cells] += column(np.ascontiguousarray(pts[:, 0]), np.ascontiguousarray(pts[:, 1]), j)
    return out


def band(ys: FloatArray, y0: float, y1: float) -> slice:
    """The points of sorted `ys` in [y0, y1] (with the margin), as a slice."""
    a = int(np.searchsorted(ys, y0 - MARGIN_M, side="left"))
    b = int(np.searchsorted(ys, y1 + MARGIN_M, side="right"))
    return slice(a, b)
