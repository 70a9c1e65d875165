"""The stereo scenario's messages: image k's pose and pixels from the world
(`stereo_sense`: position and R row-major; [target, x_L, x_R, y] per target
in view), and a camera's reply (`stereo_drive`: the pose of image k + 1 and
its estimates after image k, own and team: [target, x, y, z, the
covariance's upper triangle])."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import numpy.typing as npt

from camnet.agents.tracking.fusion import from_upper, upper
from camnet.mesh import wire

FloatArray = npt.NDArray[np.float64]
ROTATION_TOL = 1e-6
ESTIMATE_NAMES = ("x", "y", "z", "cxx", "cxy", "cxz", "cyy", "cyz", "czz")  # telemetry: mean, upper triangle

KINDS = {
    "stereo_sense": wire.Kind({"step": wire.count, "pose": wire.vector(12, 12),
                               "pixels": wire.list_of(wire.indexed(4), wire.MAX_ENTRIES)}),
    "stereo_drive": wire.Kind({"step": wire.count, "pose": wire.vector(12, 12),
                               "estimates": wire.list_of(wire.indexed(10), wire.MAX_ENTRIES),
                               "team": wire.list_of(wire.indexed(10), wire.MAX_ENTRIES)}),
}
CODEC = wire.Codec(KINDS)


def pose_body(r: FloatArray, R: FloatArray) -> list[float]:
    """A pose on the wire: position, then R row-major (12 numbers)."""
    return [*map(float, r), *map(float, np.asarray(R).ravel())]


def pose_from(v: list[float]) -> tuple[FloatArray, FloatArray] | None:
    """(r, R) of a wire pose; None unless R is a rotation (to `ROTATION_TOL`)."""
    a = np.asarray(v, float)
    r, R = a[:3], a[3:12].reshape(3, 3)
    if np.abs(R.T @ R - np.eye(3)).max() > ROTATION_TOL or np.linalg.det(R) < 0:
        return None
    return r, R


def estimate_rows(est: Mapping[int, tuple[FloatArray, FloatArray]]) -> list[list[float]]:
    """Estimates on the wire: [index, x, y, z, the covariance's upper triangle (6)] per target."""
    return [[float(i), *map(float, m), *upper(c)] for i, (m, c) in sorted(est.items())]


def estimates_from(rows: list[list[float]]) -> dict[int, tuple[FloatArray, FloatArray]]:
    return {int(row[0]): (np.array(row[1:4]), from_upper(row[4:10], 3)) for row in rows}
