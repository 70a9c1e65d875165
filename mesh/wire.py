"""camnet's wire format: msgpack maps with a schema version, a kind, the
sender and a world time, validated on decode.

`decode` never raises: a message that is not valid msgpack, has the wrong
version, kind, types or sizes, or carries NaN/inf, is dropped and counted by
reason in a `DropCounter`, so a bad peer cannot reach a control loop.
"""

from __future__ import annotations

import math
import re
from collections import Counter
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import msgpack

SCHEMA_VERSION = 1
MAX_MESSAGE_BYTES = 64 * 1024
MAX_ID_CHARS = 64
MAX_ENTRIES = 256
MAX_STATE_DIM = 147  # a stereo camera's: position + 8 targets x 18 (agents.stereo.team); a tracker's is 20
MAX_TEXT_CHARS = 4096
MAX_TIME_S = 1e7  # world clock bound (about 115 days): later times are not real
MAX_FRAME = 10**9
MIN_STATE_DIM = 3  # every state starts with a position [m; world]


class Invalid(Exception):
    """Raised inside validation only; turned into a counted drop."""


@dataclass(frozen=True)
class Message:
    kind: str
    src: str
    t_s: float
    body: Mapping[str, Any]


@dataclass
class DropCounter:
    by_reason: Counter[str] = field(default_factory=Counter)

    @property
    def total(self) -> int:
        return sum(self.by_reason.values())

    def count(self, reason: str) -> None:
        self.by_reason[reason] += 1


# --- validators: each returns the value or raises Invalid -------------------


def _finite(x: Any) -> float:
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        raise Invalid("type")
    if not math.isfinite(x):
        raise Invalid("nonfinite")
    return float(x)


def _int(x: Any) -> int:
    if isinstance(x, bool) or not isinstance(x, int):
        raise Invalid("type")
    return x


def _time(x: Any) -> float:
    t = _finite(x)
    if not 0.0 <= t <= MAX_TIME_S:
        raise Invalid("range")
    return t


def _frame(x: Any) -> int:
    f = _int(x)
    if not 0 <= f <= MAX_FRAME:
        raise Invalid("range")
    return f


def _ident(x: Any) -> str:
    if not isinstance(x, str) or not 0 < len(x) <= MAX_ID_CHARS:
        raise Invalid("type")
    return x


def _text(x: Any) -> str:
    if not isinstance(x, str) or len(x) > MAX_TEXT_CHARS:
        raise Invalid("type")
    return x


def _vector(lo: int, hi: int) -> Callable[[Any], list[float]]:
    def check(x: Any) -> list[float]:
        if not isinstance(x, list) or not lo <= len(x) <= hi:
            raise Invalid("size")
        return [_finite(v) for v in x]

    return check


def _list_of(item: Callable[[Any], Any], hi: int) -> Callable[[Any], list[Any]]:
    def check(x: Any) -> list[Any]:
        if not isinstance(x, list) or len(x) > hi:
            raise Invalid("size")
        return [item(v) for v in x]

    return check


def _map_of(value: Callable[[Any], Any], hi: int = MAX_ENTRIES) -> Callable[[Any], dict[str, Any]]:
    def check(x: Any) -> dict[str, Any]:
        if not isinstance(x, dict) or len(x) > hi:
            raise Invalid("size")
        return {_ident(k): value(v) for k, v in x.items()}

    return check


def _entry(x: Any) -> tuple[str, float, list[float]]:
    if not isinstance(x, list) or len(x) != 3:
        raise Invalid("type")
    return _ident(x[0]), _time(x[1]), _vector(MIN_STATE_DIM, MAX_STATE_DIM)(x[2])


def _any_scalar_map(x: Any, depth: int = 0) -> dict[str, Any]:
    """Free-form numeric map (telemetry): str keys, finite numbers, or one
    level of nested maps of numbers."""
    if not isinstance(x, dict) or len(x) > MAX_ENTRIES or depth > 1:
        raise Invalid("size")
    out: dict[str, Any] = {}
    for k, v in x.items():
        out[_ident(k)] = _any_scalar_map(v, depth + 1) if isinstance(v, dict) else _finite(v)
    return out


_pose = _vector(MIN_STATE_DIM, MAX_STATE_DIM)


def _count(x: Any) -> int:
    n = _int(x)
    if not 0 <= n <= MAX_FRAME:
        raise Invalid("range")
    return n


ROBOT_ID = re.compile(r"[A-Za-z0-9_-]{1,32}")  # as the config allows


def _member(x: Any) -> tuple[int, str, int, str]:
    """[slot, robot, joined, controls] of a roster message."""
    if not isinstance(x, list) or len(x) != 4:
        raise Invalid("type")
    robot = _ident(x[1])
    if not ROBOT_ID.fullmatch(robot):
        raise Invalid("robot_id")
    return _count(x[0]), robot, _count(x[2]), _text(x[3])


def _vehicle(x: Any) -> dict[str, Any]:
    """One vehicle's status in a `vehicle` message."""
    if not isinstance(x, dict):
        raise Invalid("type")
    armed = x.get("armed")
    if not isinstance(armed, bool):
        raise Invalid("type")
    return {"phase": _text(x["phase"]), "mode": _text(x["mode"]), "armed": armed,
            "hb_age_s": _finite(x["hb_age_s"]), "position": _vector(0, 3)(x["position"]),
            "setpoint": _vector(0, 3)(x["setpoint"]), "error": _text(x["error"]),
            "battery_pct": _finite(x["battery_pct"]), "sensors_healthy": bool(x["sensors_healthy"])}


def _roster_consistent(body: dict[str, Any]) -> None:
    if not 1 <= body["n_slots"] <= MAX_ENTRIES:
        raise Invalid("range")
    slots = [m[0] for m in body["members"]]
    robots = [m[1] for m in body["members"]]
    if any(k >= body["n_slots"] for k in slots) or len(set(slots)) != len(slots) or len(set(robots)) != len(robots):
        raise Invalid("roster")


def _reading(x: Any) -> list[float]:
    """A target reading: [] (not in view) or [range >= 0, bearing]."""
    v = _list_of(_finite, 2)(x)
    if len(v) not in (0, 2) or (v and v[0] < 0):
        raise Invalid("size")
    return v


def _indexed(n: int) -> Callable[[Any], list[float]]:
    """[index >= 0 (an integer), then n - 1 numbers]: a landmark's reading, a stereo target's pixels or
    estimate."""
    vector = _vector(n, n)

    def check(x: Any) -> list[float]:
        v = vector(x)
        if v[0] < 0 or v[0] != int(v[0]):
            raise Invalid("range")
        return v

    return check


# required fields per kind; optional ones (with their default) in OPTIONAL
SCHEMAS: dict[str, dict[str, Callable[[Any], Any]]] = {
    "air": {"frame": _frame, "entries": _list_of(_entry, MAX_ENTRIES)},
    "sense": {"pose": _pose},
    "cmd": {"waypoint": _pose},
    "clock": {"running": lambda x: bool(x) if isinstance(x, bool) else _int(x)},
    "telemetry": {"values": _any_scalar_map, "heard": _list_of(_ident, MAX_ENTRIES)},
    "world": {
        "robots": _map_of(_pose),
        "metrics": _any_scalar_map,
    },
    "event": {"action": _ident, "robot": _text, "detail": _text},
    "ctl": {"action": _ident, "robot": _text, "args": _list_of(_text, MAX_ENTRIES)},
    "vehicle": {"vehicles": _map_of(_vehicle)},
    "roster": {"version": _count, "n_slots": _count, "members": _list_of(_member, MAX_ENTRIES)},
    # tracking (Wei et al.): a robot's readings of step k, and its control for step k + 1
    "track_sense": {"step": _count, "odometry": _vector(2, 2), "target": _reading,
                    "landmarks": _list_of(_indexed(3), MAX_ENTRIES)},
    "drive": {"step": _count, "u": _vector(2, 2), "estimate": _vector(0, 5)},
    # stereo (Freundlich et al.): image k's pose (position, R row-major) and pixels [target, x_L, x_R, y];
    # the pose of image k + 1 and the estimates after image k [target, x, y, z, covariance upper triangle]
    "stereo_sense": {"step": _count, "pose": _vector(12, 12), "pixels": _list_of(_indexed(4), MAX_ENTRIES)},
    "stereo_drive": {"step": _count, "pose": _vector(12, 12), "estimates": _list_of(_indexed(10), MAX_ENTRIES),
                     "team": _list_of(_indexed(10), MAX_ENTRIES)},
}
OPTIONAL: dict[str, dict[str, tuple[Callable[[Any], Any], Any]]] = {
    "world": {"targets": (_map_of(_vector(2, 4)), {})},  # tracking (x, y, vx, vy); stereo (x, y, z)
}
# checks across the fields of a kind, after each field passed its own
CONSISTENT: dict[str, Callable[[dict[str, Any]], None]] = {"roster": _roster_consistent}


def encode(kind: str, src: str, t_s: float, **body: Any) -> bytes:
    """Pack a message. Raises ValueError on an unknown kind; the body is not
    validated here (`decode` does that at every receiver)."""
    if kind not in SCHEMAS:
        raise ValueError(f"unknown message kind {kind!r}")
    msg = {"v": SCHEMA_VERSION, "k": kind, "src": src, "t": float(t_s), **body}
    data: bytes = msgpack.packb(msg, use_bin_type=True)
    return data


def decode(data: bytes, drops: DropCounter, *, expect: str | None = None) -> Message | None:
    """Unpack and validate; on any fault count the reason and return None."""
    if len(data) > MAX_MESSAGE_BYTES:
        drops.count("oversized")
        return None
    try:
        raw = msgpack.unpackb(data, raw=False, strict_map_key=True, max_bin_len=0, max_ext_len=0)
    except Exception:  # msgpack raises a family of errors on malformed input
        drops.count("malformed")
        return None
    if not isinstance(raw, dict):
        drops.count("malformed")
        return None
    if raw.get("v") != SCHEMA_VERSION:
        drops.count("version")
        return None
    kind = raw.get("k")
    schema = SCHEMAS.get(kind) if isinstance(kind, str) else None
    if schema is None or (expect is not None and kind != expect):
        drops.count("kind")
        return None
    try:
        src = _ident(raw.get("src"))
        t_s = _time(raw.get("t"))
        body = {name: check(raw[name]) for name, check in schema.items()}
        for name, (check, default) in OPTIONAL.get(kind, {}).items():
            body[name] = check(raw[name]) if name in raw else default
        if kind in CONSISTENT:
            CONSISTENT[kind](body)
    except KeyError:
        drops.count("missing")
        return None
    except Invalid as err:
        drops.count(str(err))
        return None
    except (TypeError, ValueError, RecursionError):
        drops.count("type")
        return None
    return Message(kind=kind, src=src, t_s=t_s, body=body)
