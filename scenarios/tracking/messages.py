"""The tracking scenario's messages: a robot's readings of step k from the
world (`track_sense`: odometry, the target's and the landmarks' range and
bearing), and its reply (`drive`: its control for step k + 1 and its target
estimate after step k)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import numpy.typing as npt

from camnet.mesh import wire
from camnet.world_sim.tracking import Sensed

FloatArray = npt.NDArray[np.float64]


def _reading(x: Any) -> list[float]:
    """A target reading: [] (not in view) or [range >= 0, bearing]."""
    v = wire.list_of(wire.finite, 2)(x)
    if len(v) not in (0, 2) or (v and v[0] < 0):
        raise wire.Invalid("size")
    return v


KINDS = {
    "track_sense": wire.Kind({"step": wire.count, "odometry": wire.vector(2, 2), "target": _reading,
                              "landmarks": wire.list_of(wire.indexed(3), wire.MAX_ENTRIES)}),
    "drive": wire.Kind({"step": wire.count, "u": wire.vector(2, 2), "estimate": wire.vector(0, 5)}),
}
CODEC = wire.Codec(KINDS)


def sense_body(step: int, s: Sensed) -> dict[str, Any]:
    """A robot's readings as the `track_sense` message carries them."""
    return {"step": step, "odometry": [float(v) for v in s.odometry],
            "target": [] if s.target is None else [float(v) for v in s.target],
            "landmarks": [[float(i), float(z[0]), float(z[1])] for i, z in sorted(s.landmarks.items())]}


def sensed_from(body: Mapping[str, Any]) -> tuple[int, FloatArray, FloatArray | None, dict[int, FloatArray]]:
    """(step, odometry, target reading or None, landmark index -> reading) of a `track_sense` body."""
    target = body["target"]
    return (int(body["step"]), np.asarray(body["odometry"], float), np.asarray(target, float) if target else None,
            {int(r[0]): np.array(r[1:], float) for r in body["landmarks"]})
