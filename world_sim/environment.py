"""The environment Q and its importance phi(q).

Q is a union of polygons (each may have holes) in the world ground plane
(x east, y north, metres). phi is the information per area of the paper's (1);
here a constant per polygon. Geometry is delegated to shapely: containment and
boundary handling of nonconvex, holed and disconnected Q are exactly what it is
built for, and hand-written point-in-polygon code is where such projects grow
bugs.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt
import shapely
from shapely.geometry import MultiPolygon, Polygon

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

    @property
    def union(self) -> MultiPolygon | Polygon:
        return shapely.union_all(self._shapes)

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
        out = np.zeros(len(q))
        for shape, phi in zip(self._shapes, self.phi):
            inside = shapely.contains_xy(shape, q[:, 0], q[:, 1])
            out = np.where(inside, np.maximum(out, phi), out)
        in_Q = out > 0.0
        extra = np.zeros(len(q))
        for b in self.bumps:
            d2 = np.sum((q - np.asarray(b.center_m)) ** 2, axis=1)
            extra += b.peak * np.exp(-d2 / (2.0 * b.sigma_m**2))
        if self.raster is not None:
            extra += self.raster.at(q)
        return np.where(in_Q, out + extra, 0.0)

    def contains(self, q: FloatArray) -> npt.NDArray[np.bool_]:
        return self.phi_at(q) > 0.0

    def outlines(self) -> list[FloatArray]:
        """Closed rings (exterior and holes) as (V+1, 2) arrays, for display."""
        rings: list[FloatArray] = []
        for shape in self._shapes:
            rings.append(np.asarray(shape.exterior.coords))
            rings.extend(np.asarray(r.coords) for r in shape.interiors)
        return rings


@dataclass(frozen=True)
class SampledQ:
    """Midpoint grid over Q: the discretized set of Algorithm 1.

    `points` (m, 2) [m], `phi` (m,) importance at each point, `cell_area_m2` the
    area each point stands for.
    """

    points: FloatArray
    phi: FloatArray
    cell_area_m2: float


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
    return SampledQ(points=pts[keep], phi=phi[keep], cell_area_m2=spacing_m**2)
