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

import math
from collections.abc import Callable
from dataclasses import dataclass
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


# Row spans on a lattice: where every camera's term is one constant over its footprint (the circular and
# the rectangular model's 1/f = 1/(a (b - z)^2)), and each footprint is convex, a camera's cells in a
# lattice row are one run of columns, so the sum over cameras is a running sum along each row of +v at a
# run's start and -v past its end: O(rows) a camera instead of O(cells). A cell is counted where its
# centre's x lies in the camera's interval of that row's y, which is the model's own inside test up to
# rounding at the footprint's edge (a centre within an ulp of it).


@dataclass(frozen=True)
class Window:
    """A lattice's block of cells: rows of y `ys`, columns of x `xs`, and each cell's point in the grid
    (`index`, -1 where the cell is not in Q)."""

    xs: FloatArray
    ys: FloatArray
    index: npt.NDArray[np.int64]


def window(lattice: tuple[tuple[float, float], float, npt.NDArray[np.int64]], lo: FloatArray,
           hi: FloatArray) -> Window:
    """The lattice's cells whose centres may lie in the box [lo, hi] (a cell's width around it)."""
    (x0, y0), step, index = lattice
    rows, cols = index.shape
    c0 = max(0, int(math.floor((lo[0] - x0) / step)))
    c1 = min(cols, int(math.ceil((hi[0] - x0) / step)) + 1)
    r0 = max(0, int(math.floor((lo[1] - y0) / step)))
    r1 = min(rows, int(math.ceil((hi[1] - y0) / step)) + 1)
    c1, r1 = max(c0, c1), max(r0, r1)
    return Window(x0 + step * np.arange(c0, c1), y0 + step * np.arange(r0, r1), index[r0:r1, c0:c1])


def run_sum(x_lo: FloatArray, x_hi: FloatArray, values: FloatArray, xs: FloatArray) -> FloatArray:
    """(rows, len(xs)) sums over cameras k of values[k] where x_lo[k, r] <= xs <= x_hi[k, r] (xs evenly
    spaced, increasing; an empty interval, lo > hi or NaN, adds nothing)."""
    k, rows = x_lo.shape
    cols = len(xs)
    if not k or not rows or not cols:
        return np.zeros((rows, cols))
    step = float(xs[1] - xs[0]) if cols > 1 else 1.0
    with np.errstate(invalid="ignore", over="ignore"):  # NaN and infinite ends are clipped below
        a = np.ceil((x_lo - xs[0]) / step - 1e-9)  # the first column inside (the slack: rounding in xs)
        b = np.floor((x_hi - xs[0]) / step + 1e-9) + 1.0  # one past the last
    a = np.clip(np.where(np.isnan(a), cols, a), 0, cols).astype(np.int64)
    b = np.clip(np.where(np.isnan(b), 0, b), 0, cols).astype(np.int64)
    # the slack may take in a column whose centre lies just outside: test both ends exactly
    a += (a < cols) & (xs[np.minimum(a, cols - 1)] < x_lo)
    b -= (b > 0) & (xs[np.maximum(b - 1, 0)] > x_hi)
    live = a < b
    base = np.broadcast_to(np.arange(rows) * (cols + 1), (k, rows))[live]
    v = np.broadcast_to(values[:, None], (k, rows))[live]
    size = rows * (cols + 1)
    out = np.bincount(base + a[live], v, size) - np.bincount(base + b[live], v, size)
    return np.cumsum(out.reshape(rows, cols + 1), axis=1)[:, :cols]


def interval_sum(t: FloatArray, lo: FloatArray, hi: FloatArray, values: FloatArray) -> FloatArray:
    """(len(t),) sums over k of values[k] where lo[k] <= t <= hi[k] (t increasing; lo > hi or NaN: nothing)."""
    a = np.searchsorted(t, lo, side="left")
    b = np.searchsorted(t, hi, side="right")
    live = (a < b) & ~np.isnan(lo) & ~np.isnan(hi)  # searchsorted puts NaN past the end
    v = values[live]
    out = np.bincount(a[live], v, len(t) + 1) - np.bincount(b[live], v, len(t) + 1)
    return np.cumsum(out)[:-1]
