"""The coverage scenario's messages: a robot's own pose from the world
(`sense`), and its waypoint to the world (`cmd`)."""

from __future__ import annotations

from camnet.mesh import wire

KINDS = {
    "sense": wire.Kind({"pose": wire.state}),  # own pose (x, y, z[, yaw, pan, tilt]) [m, rad; world]
    "cmd": wire.Kind({"waypoint": wire.state}),  # the next waypoint, same components
}
CODEC = wire.Codec(KINDS)
