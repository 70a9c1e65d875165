"""The environment Q and its importance phi(q).

Q is a union of polygons (each may have holes) in the world ground plane
(x east, y north, metres). phi is the information per area of the paper's (1);
here a constant per polygon. Geometry is delegated to shapely: containment and
boundary handling of nonconvex, holed and disconnected Q are exactly what it is
built for, and hand-written point-in-polygon code is where such projects grow
bugs.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
import numpy.typing as npt
import shapely
from shapely.geometry import MultiPolygon, Polygon

from camnet.agents.coverage.footprints import band, sorted_by_y, window

# Points on one footprint circle, and on each of its arcs inside Q, at most: past it the arcs are sampled
# more coarsely than the spacing asks (only a footprint thousands of times Q's size gets there).
MAX_ARC_POINTS = 20_000
# How far past its ends a crossing may lie on an edge of Q and still cut the curve: where the curve passes a
# vertex, each of its two edges' parameters is rounded on its own and both may land just outside [0, 1]; an
# extra cut beside the vertex costs nothing, a lost one merges a piece inside Q with one outside.
EDGE_SLACK = 1e-9

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class Bump:
    """A Gaussian added to phi: peak * exp(-|q - center|^2 / (2 sigma^2))."""

    center_m: tuple[float, float]
    sigma_m: float
    peak: float


@dataclass(frozen=True)
class Raster:
    """phi values on a grid of square cells: values[row][col] covers
    x in origin_x + [col, col + 1) * cell, y in origin_y + [row, row + 1) * cell;
    added to phi where a point falls in a cell, nothing outside the grid."""

    values: FloatArray
    origin_m: tuple[float, float]
    cell_m: float

    def at(self, q: FloatArray) -> FloatArray:
        col = np.floor((q[:, 0] - self.origin_m[0]) / self.cell_m).astype(int)
        row = np.floor((q[:, 1] - self.origin_m[1]) / self.cell_m).astype(int)
        rows, cols = self.values.shape
        inside = (row >= 0) & (row < rows) & (col >= 0) & (col < cols)
        out = np.zeros(len(q))
        out[inside] = self.values[row[inside], col[inside]]
        return out


@dataclass(frozen=True)
class Environment:
    """Q as polygons (with holes), and its importance phi(q) of (1).

    `polygons[k]` is a (V, 2) array of vertices [m; world frame], `holes[k]` a
    list of such arrays, `phi[k]` the constant importance of polygon k (> 0);
    `bumps` and `raster` add to it inside Q (phi is 0 outside Q).
    """

    polygons: tuple[FloatArray, ...]
    phi: tuple[float, ...]
    holes: tuple[tuple[FloatArray, ...], ...] = ()
    bumps: tuple[Bump, ...] = ()
    raster: Raster | None = None
    _shapes: tuple[Polygon, ...] = field(init=False, repr=False, compare=False)
    _union: MultiPolygon | Polygon = field(init=False, repr=False, compare=False)
    # every ring's edges (exterior and holes, of every polygon): start points (E, 2), and end - start
    _edges: tuple[FloatArray, FloatArray] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not self.polygons:
            raise ValueError("environment needs at least one polygon")
        if len(self.phi) != len(self.polygons):
            raise ValueError("environment: one phi per polygon")
        holes = self.holes or tuple(() for _ in self.polygons)
        shapes = []
        for k, (verts, hs) in enumerate(zip(self.polygons, holes)):
            poly = Polygon(np.asarray(verts, float), [np.asarray(h, float) for h in hs])
            if not poly.is_valid or poly.area <= 0.0:
                raise ValueError(f"environment polygon {k} is not a valid simple polygon with area")
            if self.phi[k] <= 0.0 or not np.isfinite(self.phi[k]):
                raise ValueError(f"environment polygon {k}: phi must be finite and > 0")
            shapely.prepare(poly)
            shapes.append(poly)
        object.__setattr__(self, "_shapes", tuple(shapes))
        rings = [np.asarray(r.coords) for sh in shapes for r in (sh.exterior, *sh.interiors)]
        starts = np.concatenate([r[:-1] for r in rings])
        steps = np.concatenate([r[1:] for r in rings]) - starts
        real = np.any(steps != 0.0, axis=1)  # a repeated vertex is no edge
        object.__setattr__(self, "_edges", (starts[real], steps[real]))
        union = shapely.union_all(shapes)
        shapely.prepare(union)
        object.__setattr__(self, "_union", union)

    @property
    def union(self) -> MultiPolygon | Polygon:
        return self._union

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) of Q [m]."""
        return tuple(shapely.total_bounds(self._shapes).tolist())  # type: ignore[return-value]

    @property
    def area_m2(self) -> float:
        return float(self.union.area)

    def phi_at(self, q: FloatArray) -> FloatArray:
        """phi(q) for points q (m, 2); 0 outside Q. Overlapping polygons: the
        largest constant; bumps and raster are added inside Q."""
        q = np.asarray(q, float).reshape(-1, 2)
        base = self._polygon_phi(q)
        return np.where(base > 0.0, base + self._extra_phi(q), 0.0)

    def _polygon_phi(self, q: FloatArray) -> FloatArray:
        """The largest constant phi of the polygons holding each point (0 outside Q)."""
        out = np.zeros(len(q))
        for shape, phi in zip(self._shapes, self.phi):
            inside = shapely.contains_xy(shape, q[:, 0], q[:, 1])
            out = np.where(inside, np.maximum(out, phi), out)
        return out

    def _extra_phi(self, q: FloatArray) -> FloatArray | float:
        """What the bumps and the raster add at each point (inside Q)."""
        if not self.bumps and self.raster is None:
            return 0.0
        extra = np.zeros(len(q))
        for b in self.bumps:
            d2 = np.sum((q - np.asarray(b.center_m)) ** 2, axis=1)
            extra += b.peak * np.exp(-d2 / (2.0 * b.sigma_m**2))
        if self.raster is not None:
            extra += self.raster.at(q)
        return extra

    def _arcs(self, cuts: FloatArray, at: Callable[[FloatArray], FloatArray]) -> list[tuple[float, float, float]]:
        """The intervals of a circle's angle between the places it crosses a ring of Q (`cuts`, in
        [0, 2 pi)), each with the constant phi of the polygons holding it (tested at its middle, `at` giving
        the points of angles), those inside Q only; the interval across the angle 0 is one, running past
        2 pi."""
        cuts = np.sort(cuts)
        starts = cuts if len(cuts) else np.array([0.0])
        ends = np.append(cuts[1:], cuts[0] + 2.0 * math.pi) if len(cuts) else np.array([2.0 * math.pi])
        keep = ends - starts > 2e-12 * math.pi  # a tangent or a vertex crossed twice
        starts, ends = starts[keep], ends[keep]
        if not len(starts):
            return []
        phi = self._polygon_phi(at(0.5 * (starts + ends)))
        return [(float(a), float(b), float(f)) for a, b, f in zip(starts, ends, phi) if f > 0.0]

    def contains(self, q: FloatArray) -> npt.NDArray[np.bool_]:
        return self.phi_at(q) > 0.0

    def segment_samples(self, start: FloatArray, end: FloatArray, spacing_m: float) -> BoundarySamples:
        """Algorithm 1's points on Q ∩ [start, end]: the segment cut exactly where it crosses an edge
        of Q (of any polygon, so phi's constant is the same along each piece), each piece inside Q
        split into equal parts of at most `spacing_m`, a point at each part's middle with the part's
        length. A segment along Q's own boundary is not inside it."""
        return self.segments_samples(np.asarray(start, float)[None, :], np.asarray(end, float)[None, :],
                                     spacing_m)[0]

    def segments_samples(self, starts: FloatArray, ends: FloatArray, spacing_m: float) -> list[BoundarySamples]:
        """`segment_samples` of each segment [starts[k], ends[k]] (k, 2), all at once (a FoV's edges);
        each point's `along` is its fraction of the way from its start to its end."""
        starts, ends = np.asarray(starts, float).reshape(-1, 2), np.asarray(ends, float).reshape(-1, 2)
        if not len(starts):
            return []
        d = ends - starts
        e0, de = self._edges
        den = de[None, :, 0] * d[:, None, 1] - de[None, :, 1] * d[:, None, 0]  # (k, E); 0: parallel
        w = e0[None, :, :] - starts[:, None, :]
        safe = np.where(den == 0.0, 1.0, den)
        t = (de[None, :, 0] * w[..., 1] - de[None, :, 1] * w[..., 0]) / safe  # along the segment
        u = (d[:, None, 0] * w[..., 1] - d[:, None, 1] * w[..., 0]) / safe  # along the edge
        cross = (den != 0.0) & (u >= -EDGE_SLACK) & (u <= 1.0 + EDGE_SLACK) & (t > 0.0) & (t < 1.0)
        k = len(starts)
        bounds = np.empty((k, den.shape[1] + 2))
        bounds[:, 0], bounds[:, -1] = 0.0, 1.0
        bounds[:, 1:-1] = np.where(cross, t, 1.0)
        bounds[:, 1:-1].sort(axis=1)
        lo, hi = bounds[:, :-1], bounds[:, 1:]
        usable = np.isfinite(d).all(axis=1) & (np.abs(d) > 1e-8 + 1e-5 * np.abs(ends)).any(axis=1)  # finite ends
        # (d is finite exactly where both are, short of overflow), not one point (np.isclose's tolerance)
        keep = (hi - lo > 1e-12) & usable[:, None]  # a vertex crossed twice, a segment of no length
        seg, lo, hi = np.nonzero(keep)[0], lo[keep], hi[keep]
        mid = 0.5 * (lo + hi)
        phi = self._polygon_phi(starts[seg] + mid[:, None] * d[seg])
        inside = phi > 0.0
        seg, lo, hi, phi = seg[inside], lo[inside], hi[inside], phi[inside]
        length = np.hypot(d[:, 0], d[:, 1])
        m = np.maximum(1, np.ceil(length[seg] * (hi - lo) / spacing_m)).astype(np.int64)
        along, step = _parts(lo, hi, m)
        owner = np.repeat(seg, m)
        q = starts[owner] + along[:, None] * d[owner]
        phis = np.repeat(phi, m) + self._extra_phi(q)
        ds = np.repeat(length[seg] * step, m)
        cut = [0, *np.searchsorted(owner, np.arange(1, k)).tolist(), len(owner)]
        return [BoundarySamples(q[a:b], phis[a:b], ds[a:b], along[a:b]) for a, b in zip(cut[:-1], cut[1:])]

    def arc_samples(self, center: FloatArray, radius_m: float, spacing_m: float) -> BoundarySamples:
        """Algorithm 1's points on Q ∩ (circle of `radius_m` about `center`):
        the circle cut exactly where it crosses an edge of Q (of any polygon),
        each arc inside Q split into equal arcs of at most `spacing_m`, a point
        at each arc's middle, on the circle, with the arc's length. The points
        go round in increasing angle (`along`, from the first arc's start, so
        they run past 2 pi where an arc crosses the angle 0)."""
        c = np.asarray(center, float)
        if not radius_m > 0.0 or not np.all(np.isfinite(c)):
            return BoundarySamples.empty()
        e0, de = self._edges
        w = e0 - c
        qa = np.sum(de * de, axis=1)
        qb = np.sum(de * w, axis=1)
        disc = qb * qb - qa * (np.sum(w * w, axis=1) - radius_m * radius_m)
        ok = disc >= 0.0
        root = np.sqrt(np.where(ok, disc, 0.0))
        u = np.concatenate([(-qb - root) / qa, (-qb + root) / qa])[np.concatenate([ok, ok])]
        edge = np.concatenate([np.flatnonzero(ok), np.flatnonzero(ok)])
        hit = (u >= -EDGE_SLACK) & (u <= 1.0 + EDGE_SLACK)
        q = e0[edge[hit]] + u[hit, None] * de[edge[hit]]
        cuts = np.mod(np.arctan2(q[:, 1] - c[1], q[:, 0] - c[0]), 2.0 * math.pi)
        cuts[cuts >= 2.0 * math.pi] = 0.0  # a tiny negative angle's remainder rounds to 2 pi

        pieces = self._arcs(cuts, lambda t: np.column_stack([c[0] + radius_m * np.cos(t), c[1] + radius_m * np.sin(t)]))
        if not pieces:
            return BoundarySamples.empty()
        lo, hi, phi = (np.array(v) for v in zip(*pieces))
        m = np.minimum(MAX_ARC_POINTS, np.maximum(1, np.ceil(radius_m * (hi - lo) / spacing_m))).astype(np.int64)
        t, step = _parts(lo, hi, m)
        q = _on_circle(c, radius_m, lo, step, m)
        return BoundarySamples(q, np.repeat(phi, m) + self._extra_phi(q), np.repeat(radius_m * step, m), t)

    def outlines(self) -> list[FloatArray]:
        """Closed rings (exterior and holes) as (V+1, 2) arrays, for display."""
        rings: list[FloatArray] = []
        for shape in self._shapes:
            rings.append(np.asarray(shape.exterior.coords))
            rings.extend(np.asarray(r.coords) for r in shape.interiors)
        return rings


def _parts(lo: FloatArray, hi: FloatArray, m: npt.NDArray[np.int64]) -> tuple[FloatArray, FloatArray]:
    """Each interval [lo_p, hi_p] split into m_p equal parts: every part's middle, in order, and each
    interval's part length."""
    step = (hi - lo) / m
    if len(m) <= 16:  # a few pieces (the usual FoV boundary): one range each, not repeats of every part
        ks = [np.arange(0.5, m_p) for m_p in m.tolist()]
        return np.concatenate([k * s + a for k, s, a in zip(ks, step.tolist(), lo.tolist())] or [np.zeros(0)]), step
    first = np.repeat(np.cumsum(m) - m, m)  # each part's interval's first index
    return np.repeat(lo, m) + (np.arange(int(m.sum())) - first + 0.5) * np.repeat(step, m), step


def _on_circle(c: FloatArray, radius: float, lo: FloatArray, step: FloatArray,
               m: npt.NDArray[np.int64]) -> FloatArray:
    """The points c + radius (cos t, sin t) at `_parts`' middles t = lo_p + (k + 1/2) step_p, k < m_p, as
    complex numbers c + radius e^(i t) viewed as (x, y) pairs. Each piece's angles are split as a coarse
    part and a fine one, t = u + v, and e^(i t) = e^(i u) e^(i v): about 2 sqrt(m_p) evaluations of cos and
    sin a piece instead of m_p (numpy's take about 20 ns a point here, a complex product 2), within a few
    ulp of them."""
    out = np.empty(int(m.sum()), np.complex128)
    first = 0
    for lo_p, step_p, m_p in zip(lo.tolist(), step.tolist(), m.tolist()):
        width = math.isqrt(max(m_p - 1, 0)) + 1  # about sqrt(m_p), at least 1
        coarse = radius * np.exp(1j * (lo_p + step_p * (0.5 + width * np.arange(-(-m_p // width)))))
        fine = np.exp(1j * step_p * np.arange(width))
        out[first:first + m_p] = np.multiply.outer(coarse, fine).ravel()[:m_p]
        first += m_p
    out += complex(c[0], c[1])
    return out.view(np.float64).reshape(-1, 2)


@dataclass(frozen=True)
class BoundarySamples:
    """Points on Q ∩ (a FoV boundary) for Algorithm 1's line integrals:
    `points` (m, 2) [m], `phi` (m,) there, `ds` (m,) the boundary length
    each point stands for [m]."""

    points: FloatArray
    phi: FloatArray
    ds: FloatArray
    # where each point is along its curve, increasing: its angle on a circle, its fraction of a segment
    along: FloatArray | None = None

    @classmethod
    def empty(cls) -> BoundarySamples:
        return cls(np.zeros((0, 2)), np.zeros(0), np.zeros(0), np.zeros(0))

    def __len__(self) -> int:
        return len(self.phi)


@dataclass(frozen=True)
class SampledQ:
    """Midpoint grid over Q: the discretized set of Algorithm 1.

    `points` (m, 2) [m], `phi` (m,) importance at each point, `cell_area_m2` the
    area each point stands for.
    """

    points: FloatArray
    phi: FloatArray
    cell_area_m2: float
    # a grid's lattice, where the points are one (sample_grid): the first cell's centre (x, y) [m], the
    # spacing [m], and each lattice cell's point (rows of y, columns of x; -1 where the cell is not in Q)
    lattice: tuple[tuple[float, float], float, npt.NDArray[np.int64]] | None = None

    def block(self, lo: FloatArray, hi: FloatArray) -> npt.NDArray[np.int64] | None:
        """The points in the box [lo, hi] and perhaps a cell's width around it, as indices into `points`
        (a lattice's block of cells); None where the points are no lattice."""
        if self.lattice is None:
            return None
        cells = window(self.lattice, lo, hi).index.ravel()
        return cells[cells >= 0]

    @cached_property
    def _ys(self) -> FloatArray | None:
        """The points' y, where they are sorted by it (a grid's row order), else None."""
        ys = np.ascontiguousarray(self.points[:, 1])
        return ys if sorted_by_y(ys) else None

    def near(self, lo: FloatArray, hi: FloatArray) -> npt.NDArray[np.int64] | slice:
        """The points in the box [lo, hi] and perhaps others, in y order: a lattice's block, else a band."""
        cells = self.block(lo, hi)
        return self.band(float(lo[1]), float(hi[1])) if cells is None else cells

    def band(self, y0: float, y1: float) -> slice:
        """The points with y in [y0, y1] and perhaps others (all of them, where
        the points are not sorted by y): where a footprint's points are."""
        ys = self._ys
        return slice(None) if ys is None else band(ys, y0, y1)


def sample_grid(env: Environment, spacing_m: float) -> SampledQ:
    """Cell-centred grid of spacing `spacing_m` restricted to Q."""
    if not spacing_m > 0.0:
        raise ValueError("grid spacing must be > 0")
    xmin, ymin, xmax, ymax = env.bounds
    xs = np.arange(xmin + spacing_m / 2, xmax, spacing_m)
    ys = np.arange(ymin + spacing_m / 2, ymax, spacing_m)
    gx, gy = np.meshgrid(xs, ys)
    pts = np.column_stack([gx.ravel(), gy.ravel()])
    phi = env.phi_at(pts)
    keep = phi > 0.0
    index = np.full(len(pts), -1, np.int64)
    index[keep] = np.arange(int(keep.sum()))
    lattice = ((float(xs[0]), float(ys[0])), spacing_m, index.reshape(len(ys), len(xs))) if len(xs) and len(ys) \
        else None
    return SampledQ(points=pts[keep], phi=phi[keep], cell_area_m2=spacing_m**2, lattice=lattice)
