"""Independent recounts of a run's headline figures from what its run folder
recorded: the world's rows of metrics.csv by step, a sector-FoV test of
one's own (not `agents.tracking.models.in_sector`), and the estimate
ellipsoids the recorder drew into recording.rrd, read back as Rerun stored
them."""

from __future__ import annotations

import math
from collections import defaultdict
from pathlib import Path

import numpy as np
import pyarrow as pa
from rerun.chunk import RrdReader

from camnet.runtime.recorder import TIMELINE

F32_REL = 2.0**-24  # a float64 rounded to float32 (Rerun's positions and sizes) moves by at most this, relatively


def world_steps(rows: list[tuple[float, str, str, float]], dt_s: float) -> dict[int, dict[str, float]]:
    """The world's rows of metrics.csv by step k (world time k dt_s): metric -> value."""
    steps: dict[int, dict[str, float]] = defaultdict(dict)
    for t_s, source, name, value in rows:
        if source == "world":
            steps[round(t_s / dt_s)][name] = value
    return dict(sorted(steps.items()))


def sector_margins(pose: tuple[float, float, float], point: tuple[float, float], *, alpha_rad: float,
                   gamma_m: float) -> tuple[float, float]:
    """How far inside the sector FoV of a robot at pose (x, y, theta) [m, m,
    rad] the point (x, y) [m] lies: gamma_m minus its range [m], and
    alpha_rad / 2 minus its angle off the heading [rad] (the angle between
    the heading and the line of sight, by atan2 of their cross and dot
    products: no bearing to wrap). Inside: both >= 0, at a positive range."""
    dx, dy = point[0] - pose[0], point[1] - pose[1]
    hx, hy = math.cos(pose[2]), math.sin(pose[2])
    off_rad = math.atan2(abs(hx * dy - hy * dx), hx * dx + hy * dy)
    return gamma_m - math.hypot(dx, dy), alpha_rad / 2.0 - off_rad


def recorded_ellipsoids(rrd: Path, prefix: str) -> dict[tuple[str, int], dict[str, tuple[np.ndarray, np.ndarray]]]:
    """The ellipsoids logged at `prefix`/<robot>/<target>: (robot, time on
    the run's timeline [ns]) -> target -> (centre, half sizes), float32 as
    stored, in float64 arrays."""
    out: dict[tuple[str, int], dict[str, tuple[np.ndarray, np.ndarray]]] = defaultdict(dict)
    for chunk in RrdReader(rrd).stream():
        parts = chunk.entity_path.removeprefix(prefix + "/").split("/")
        if not chunk.entity_path.startswith(prefix + "/") or len(parts) != 2 or chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        if "Ellipsoids3D:centers" not in batch.schema.names:
            continue
        times = batch.column(TIMELINE).cast(pa.int64()).to_pylist()
        centres = batch.column("Ellipsoids3D:centers").to_pylist()
        halves = batch.column("Ellipsoids3D:half_sizes").to_pylist()
        for t_ns, c, h in zip(times, centres, halves):
            if c and h:  # one ellipsoid per row; a row without (a clear) draws none
                out[(parts[0], t_ns)][parts[1]] = (np.array(c[0], float), np.array(h[0], float))
    return dict(out)
