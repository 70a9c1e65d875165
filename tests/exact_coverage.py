"""An independent computation of Schwager et al.'s coverage cost H (6) over a
polygon of constant importance phi, for the three fields of view, with shapely
polygon booleans instead of camnet's grid quadrature:

- circular (§III) and rectangular with yaw (§IV-A): each camera's area per
  pixel f (3) is constant inside its footprint, so h (5) is constant on every
  cell of the footprints' arrangement, and H is a finite sum of exact areas;
- six-DOF (§IV-B): f (27) grows with the slant range, so h is smooth (not
  constant) on each cell; each cell is triangulated and integrated by a
  high-order Gauss rule, which converges to rounding (see SUBDIVISIONS).

The footprints are built here from the paper, not from camnet's functions.

Also the equilibrium a stage should reach: a local minimum of this H from the
stage's start (L-BFGS-B within the flight band), and H with one camera taken
out (a removal's rise)."""

from __future__ import annotations

import math

import numpy as np
import shapely
from scipy.optimize import minimize
from shapely.geometry import MultiPolygon, Point, Polygon

DISC_SEGMENTS = 512  # per quarter circle: the polygonal disc's area is short by about 1.6e-6 of it
GAUSS_POINTS = 8  # per direction of the collapsed Gauss-Legendre rule on a triangle: exact to degree 14
SUBDIVISIONS = 1  # each triangle of a cell's triangulation split into 4^SUBDIVISIONS: H agrees with 2
# subdivisions to 6e-16 and with none to 3e-12 (relative) over 200 random teams, h being smooth on a cell


def arrangement(q: Polygon, footprints: list[Polygon]) -> list[tuple[tuple[bool, ...], Polygon | MultiPolygon]]:
    """The cells of the footprints' arrangement inside q, each with which footprints cover it
    (each footprint splits every cell into its parts inside and outside; empty parts dropped)."""
    cells: list[tuple[tuple[bool, ...], Polygon | MultiPolygon]] = [((), q)]
    for fp in footprints:
        cells = [(mask + (inside,), part) for mask, region in cells
                 for inside, part in ((True, _polygonal(region.intersection(fp))),
                                      (False, _polygonal(region.difference(fp))))
                 if part.area > 0.0]
    return cells


def _polygonal(g) -> Polygon | MultiPolygon:
    """The areal part of a boolean's result (a collection also holds the lines and points where the
    operands only touch)."""
    if isinstance(g, Polygon | MultiPolygon):
        return g
    return MultiPolygon([p for p in getattr(g, "geoms", []) if isinstance(p, Polygon) and p.area > 0.0])


def _h(inv_f: list[float], mask: tuple[bool, ...], w: float) -> float:
    """h of (5) where the cameras in mask see, each with its 1/f."""
    return 1.0 / (sum(f for f, m in zip(inv_f, mask, strict=True) if m) + 1.0 / w)


def exact_H(states: np.ndarray, vertices, phi: float, *, a: float, b: float, half_angle_rad: float,
            w: float) -> float:
    """H of (6) for circular-FoV cameras (n, 3) (§III): discs of radius z tan theta (2)."""
    states = np.asarray(states, float).reshape(-1, 3)
    tan = math.tan(half_angle_rad)
    discs = [Point(x, y).buffer(z * tan, quad_segs=DISC_SEGMENTS) for x, y, z in states]
    inv_f = [1.0 / (a * (b - z) ** 2) for z in states[:, 2]]
    return sum(cell.area * _h(inv_f, mask, w) * phi for mask, cell in arrangement(Polygon(vertices), discs))


# --- rectangular field of view with yaw (§IV-A) -----------------------------------------------------------------


def rect_footprint(state, half_angles_rad: tuple[float, float]) -> Polygon:
    """B_i of (14) for p_i = (c_x, c_y, z, psi): R(psi) of (13) takes world vectors into the FoV frame,
    so the corners are c + R(psi)^T (±z tan theta_1, ±z tan theta_2)."""
    x, y, z, psi = (float(v) for v in state)
    h1, h2 = z * math.tan(half_angles_rad[0]), z * math.tan(half_angles_rad[1])
    c, s = math.cos(psi), math.sin(psi)
    return Polygon([(x + c * u1 - s * u2, y + s * u1 + c * u2) for u1, u2 in ((h1, h2), (-h1, h2), (-h1, -h2),
                                                                             (h1, -h2))])


def rect_cells(states: np.ndarray, vertices, *, a: float, b: float, half_angles_rad: tuple[float, float],
               w: float) -> list[tuple[Polygon | MultiPolygon, float]]:
    """The arrangement's cells inside Q for rectangular-FoV cameras (n, 4), each with its (constant) h."""
    states = np.asarray(states, float).reshape(-1, 4)
    inv_f = [1.0 / (a * (b - z) ** 2) for z in states[:, 2]]  # f of (3) is constant on a footprint
    cells = arrangement(Polygon(vertices), [rect_footprint(s, half_angles_rad) for s in states])
    return [(cell, _h(inv_f, mask, w)) for mask, cell in cells]


# --- six degrees of freedom: pan, tilt, yaw (§IV-B) -------------------------------------------------------------


def pantilt_rotation(psi_r: float, psi_p: float, psi_t: float) -> np.ndarray:
    """R = R^t R^p R^r R^f of (18)-(21): world vectors into the camera frame (z through the lens)."""
    cr, sr, cp, sp, ct, st = (f(v) for v in (psi_r, psi_p, psi_t) for f in (math.cos, math.sin))
    Rr = np.array([[cr, sr, 0.0], [-sr, cr, 0.0], [0.0, 0.0, 1.0]])
    Rp = np.array([[1.0, 0.0, 0.0], [0.0, cp, sp], [0.0, -sp, cp]])
    Rt = np.array([[ct, 0.0, -st], [0.0, 1.0, 0.0], [st, 0.0, ct]])
    Rf = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
    return Rt @ Rp @ Rr @ Rf


def pyramid_footprint(state, half_angles_rad: tuple[float, float]) -> Polygon:
    """B_i of (25) for p_i = (x, y, z, psi_r, psi_p, psi_t): the faces m_k^T y <= 0 (normals of §IV-B) make the
    view pyramid |y_2| <= y_3 tan theta_1, |y_1| <= y_3 tan theta_2 in the camera frame, so its corner
    rays are (±tan theta_2, ±tan theta_1, 1); each, taken to the world by R^T, meets the ground z = 0
    at a vertex of the trapezoid."""
    state = np.asarray(state, float)
    t1, t2 = math.tan(half_angles_rad[0]), math.tan(half_angles_rad[1])
    rays = np.array([[t2, t1, 1.0], [-t2, t1, 1.0], [-t2, -t1, 1.0], [t2, -t1, 1.0]]) @ pantilt_rotation(*state[3:])
    if np.any(rays[:, 2] >= 0.0):
        raise ValueError(f"a corner ray of camera {state.tolist()} misses the ground: its footprint is unbounded")
    ground = state[:2] + (-state[2] / rays[:, 2])[:, None] * rays[:, :2]
    fp = Polygon(ground)
    assert fp.is_valid and fp.area > 0.0, ground
    return fp


def _triangle_rule(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Collapsed (Duffy) Gauss-Legendre rule on the reference triangle: points (n^2, 2), weights summing to 1/2."""
    x, wx = np.polynomial.legendre.leggauss(n)
    u, wu = (x + 1.0) / 2.0, wx / 2.0
    U, V = np.meshgrid(u, u, indexing="ij")
    return np.column_stack([U.ravel(), (V * (1.0 - U)).ravel()]), (np.outer(wu, wu) * (1.0 - U)).ravel()


def _subdivide(tri: np.ndarray) -> np.ndarray:
    """Each triangle (T, 3, 2) into its four midpoint triangles (4T, 3, 2)."""
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    ab, bc, ca = (a + b) / 2, (b + c) / 2, (c + a) / 2
    return np.concatenate([np.stack(t, axis=1) for t in ((a, ab, ca), (ab, b, bc), (ca, bc, c), (ab, bc, ca))])


def cell_quadrature(cell: Polygon | MultiPolygon, subdivisions: int = SUBDIVISIONS,
                    n: int = GAUSS_POINTS) -> tuple[np.ndarray, np.ndarray]:
    """Points (m, 2) and weights (m,) integrating smooth functions over a polygonal cell (holes and
    several parts allowed): its constrained Delaunay triangulation, refined, a Gauss rule on each triangle."""
    tris = np.array([np.asarray(t.exterior.coords)[:3] for t in shapely.constrained_delaunay_triangles(cell).geoms])
    for _ in range(subdivisions):
        tris = _subdivide(tris)
    e1, e2 = tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]
    jac = np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])  # twice each triangle's area
    assert math.isclose(jac.sum() / 2.0, cell.area, rel_tol=1e-9), "the triangulation does not tile the cell"
    ref, ref_w = _triangle_rule(n)
    pts = tris[:, None, 0] + ref[None, :, :1] * e1[:, None] + ref[None, :, 1:] * e2[:, None]
    return pts.reshape(-1, 2), (jac[:, None] * ref_w[None, :]).ravel()


def sixdof_cells(states: np.ndarray, vertices, *, a: float, b: float, half_angles_rad: tuple[float, float],
                 w: float, subdivisions: int = SUBDIVISIONS) -> list[tuple[Polygon | MultiPolygon, float, float]]:
    """The arrangement's cells inside Q for six-DOF cameras (n, 6), each with the integral of h over it
    and h's largest value on it (at the rule's points and the cell's vertices), h of (5) with the
    slant-range f of (27): a (b - |I_{3,2} q - rho_i|)^2 for every camera i that sees the cell."""
    states = np.asarray(states, float).reshape(-1, 6)
    out = []
    for mask, cell in arrangement(Polygon(vertices), [pyramid_footprint(s, half_angles_rad) for s in states]):
        pts, wts = cell_quadrature(cell, subdivisions)
        corners = np.vstack([np.asarray(r.coords) for p in getattr(cell, "geoms", [cell])
                             for r in (p.exterior, *p.interiors)])
        q3 = np.column_stack([np.vstack([pts, corners]), np.zeros(len(pts) + len(corners))])
        pixels = np.full(len(q3), 1.0 / w)
        for s in states[np.asarray(mask)]:
            pixels += 1.0 / (a * (b - np.linalg.norm(q3 - s[:3], axis=1)) ** 2)
        h = 1.0 / pixels
        out.append((cell, float(wts @ h[:len(pts)]), float(h.max())))
    return out


def exact_H_sixdof(states: np.ndarray, vertices, phi: float, *, a: float, b: float,
                   half_angles_rad: tuple[float, float], w: float, subdivisions: int = SUBDIVISIONS) -> float:
    """H of (6) for six-DOF cameras (n, 6): the cells' integrals of h, times phi."""
    cells = sixdof_cells(states, vertices, a=a, b=b, half_angles_rad=half_angles_rad, w=w,
                         subdivisions=subdivisions)
    return phi * sum(integral for _, integral, _ in cells)


def grid_error_sigma(cells: list[tuple[Polygon | MultiPolygon, float]], phi: float, spacing_m: float) -> float:
    """The standard deviation of a cell-centred grid's error in H (camnet's midpoint quadrature at spacing s),
    from the arrangement's cells, each with h's largest value on it, modelled:

    - the grid errs only in the grid cells an edge of the arrangement cuts: h is constant on a cell, or
      smooth (six-DOF), where the midpoint rule errs by (s^2 / 24) times the integral of h's Laplacian,
      under 1e-5 of H for the shipped six-DOF configs, against this one's 1e-3;
    - a cut grid cell errs by the jump dh across the edge times the area on the far side of the edge from
      its centre, which is at most s^2 / 2: modelled as uniform in ±dh s^2 / 2 (variance dh^2 s^4 / 12),
      independent between grid cells (an edge within s / length of 0, 45 or 90 degrees errs coherently
      instead, up to the worst case: the model's tail);
    - a segment of length l cuts at most sqrt(2) l / s + 2 grid cells, and across the interface of two
      cells A and B, dh^2 <= h_A^2 + h_B^2: each cell's boundary counted with its own h;

    so sigma^2 <= (s^4 / 12) sum over cells of (phi h)^2 (sqrt(2) perimeter / s + 2 segments): the
    O(s * perimeter / area) of a worst case becomes O(s^1.5 sqrt(perimeter) / area) with the cancellation."""
    s = spacing_m
    var = 0.0
    for cell, h in cells:
        segments = sum(len(r.coords) - 1 for p in getattr(cell, "geoms", [cell]) for r in (p.exterior, *p.interiors))
        var += (phi * h) ** 2 * (math.sqrt(2.0) * cell.length / s + 2 * segments)
    return math.sqrt(var * s**4 / 12.0)


def equilibrium(start: np.ndarray, cost, z_band: tuple[float, float]) -> tuple[np.ndarray, float]:
    """A local minimum of `cost` over the cameras' (x, y, z) from `start`, z within the band."""
    start = np.asarray(start, float).reshape(-1, 3)
    bounds = [(None, None), (None, None), z_band] * len(start)
    scale = cost(start)
    res = minimize(lambda p: cost(p.reshape(-1, 3)) / scale, start.ravel(), method="L-BFGS-B", bounds=bounds,
                   options={"eps": 1e-4, "maxiter": 500, "ftol": 1e-12})
    return res.x.reshape(-1, 3), float(res.fun * scale)
