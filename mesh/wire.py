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
from typing import Any, NamedTuple

import msgpack

SCHEMA_VERSION = 1
MAX_MESSAGE_BYTES = 64 * 1024
MAX_ID_CHARS = 64
MAX_ENTRIES = 256
MAX_STATE_DIM = 147  # the longest state a robot shares (a position, then what its scenario puts in)
MAX_TEXT_CHARS = 4096
MAX_TIME_S = 1e7  # world clock bound (about 115 days): later times are not real
MAX_FRAME = 10**9
MIN_STATE_DIM = 3  # every state starts with a position [m; world]


class Invalid(Exception):
    """Raised inside validation only; turned into a counted drop."""


class Message(NamedTuple):
    """A validated message (a named tuple: built for every frame a receiver hears, at a third of a frozen
    dataclass's cost)."""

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


def finite(x: Any) -> float:
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        raise Invalid("type")
    if not math.isfinite(x):
        raise Invalid("nonfinite")
    return float(x)


def integer(x: Any) -> int:
    if isinstance(x, bool) or not isinstance(x, int):
        raise Invalid("type")
    return x


def time_s(x: Any) -> float:
    t = finite(x)
    if not 0.0 <= t <= MAX_TIME_S:
        raise Invalid("range")
    return t


def frame(x: Any) -> int:
    f = integer(x)
    if not 0 <= f <= MAX_FRAME:
        raise Invalid("range")
    return f


def ident(x: Any) -> str:
    if not isinstance(x, str) or not 0 < len(x) <= MAX_ID_CHARS:
        raise Invalid("type")
    return x


def text(x: Any) -> str:
    if not isinstance(x, str) or len(x) > MAX_TEXT_CHARS:
        raise Invalid("type")
    return x


def vector(lo: int, hi: int) -> Callable[[Any], list[float]]:
    def check(x: Any) -> list[float]:
        if not isinstance(x, list) or not lo <= len(x) <= hi:
            raise Invalid("size")
        return [finite(v) for v in x]

    return check


def list_of(item: Callable[[Any], Any], hi: int) -> Callable[[Any], list[Any]]:
    def check(x: Any) -> list[Any]:
        if not isinstance(x, list) or len(x) > hi:
            raise Invalid("size")
        return [item(v) for v in x]

    return check


def map_of(value: Callable[[Any], Any], hi: int = MAX_ENTRIES) -> Callable[[Any], dict[str, Any]]:
    def check(x: Any) -> dict[str, Any]:
        if not isinstance(x, dict) or len(x) > hi:
            raise Invalid("size")
        return {ident(k): value(v) for k, v in x.items()}

    return check


def _entry(x: Any) -> tuple[str, float, list[float]]:
    if not isinstance(x, list) or len(x) != 3:
        raise Invalid("type")
    return ident(x[0]), time_s(x[1]), vector(MIN_STATE_DIM, MAX_STATE_DIM)(x[2])


def any_scalar_map(x: Any, depth: int = 0) -> dict[str, Any]:
    """Free-form numeric map (telemetry): str keys, finite numbers, or one
    level of nested maps of numbers."""
    if not isinstance(x, dict) or len(x) > MAX_ENTRIES or depth > 1:
        raise Invalid("size")
    out: dict[str, Any] = {}
    for k, v in x.items():
        out[ident(k)] = any_scalar_map(v, depth + 1) if isinstance(v, dict) else finite(v)
    return out


state = vector(MIN_STATE_DIM, MAX_STATE_DIM)


def count(x: Any) -> int:
    n = integer(x)
    if not 0 <= n <= MAX_FRAME:
        raise Invalid("range")
    return n


ROBOT_ID = re.compile(r"[A-Za-z0-9_-]{1,32}")  # as the config allows


def _member(x: Any) -> tuple[int, str, int, str]:
    """[slot, robot, joined, controls] of a roster message."""
    if not isinstance(x, list) or len(x) != 4:
        raise Invalid("type")
    robot = ident(x[1])
    if not ROBOT_ID.fullmatch(robot):
        raise Invalid("robot_id")
    return count(x[0]), robot, count(x[2]), text(x[3])


def _vehicle(x: Any) -> dict[str, Any]:
    """One vehicle's status in a `vehicle` message."""
    if not isinstance(x, dict):
        raise Invalid("type")
    armed = x.get("armed")
    if not isinstance(armed, bool):
        raise Invalid("type")
    return {"phase": text(x["phase"]), "mode": text(x["mode"]), "armed": armed,
            "hb_age_s": finite(x["hb_age_s"]), "position": vector(0, 3)(x["position"]),
            "setpoint": vector(0, 3)(x["setpoint"]), "error": text(x["error"]),
            "battery_pct": finite(x["battery_pct"]), "sensors_healthy": bool(x["sensors_healthy"])}


def _roster_consistent(body: dict[str, Any]) -> None:
    if not 1 <= body["n_slots"] <= MAX_ENTRIES:
        raise Invalid("range")
    slots = [m[0] for m in body["members"]]
    robots = [m[1] for m in body["members"]]
    if any(k >= body["n_slots"] for k in slots) or len(set(slots)) != len(slots) or len(set(robots)) != len(robots):
        raise Invalid("roster")


def indexed(n: int) -> Callable[[Any], list[float]]:
    """[index >= 0 (an integer), then n - 1 numbers]: a reading or an estimate of the item with that index."""
    check_vector = vector(n, n)

    def check(x: Any) -> list[float]:
        v = check_vector(x)
        if v[0] < 0 or v[0] != int(v[0]):
            raise Invalid("range")
        return v

    return check


Check = Callable[[Any], Any]


@dataclass(frozen=True)
class Kind:
    """A message kind's schema: each required field's check, the optional
    fields' checks with their defaults, and a check across the fields run
    after each passed its own."""

    fields: Mapping[str, Check]
    optional: Mapping[str, tuple[Check, Any]] = field(default_factory=dict)
    consistent: Callable[[dict[str, Any]], None] | None = None


# The kinds every run uses; a scenario adds its own (its world's readings and its robots' replies) in a Codec.
BASE_KINDS: dict[str, Kind] = {
    "air": Kind({"frame": frame, "entries": list_of(_entry, MAX_ENTRIES)}),
    # the world's monotonic time as it sent the beacon: how long it took to arrive (mesh.clock)
    "clock": Kind({"running": lambda x: bool(x) if isinstance(x, bool) else integer(x)},
                  optional={"sent_mono_s": (finite, None)}),
    "telemetry": Kind({"values": any_scalar_map, "heard": list_of(ident, MAX_ENTRIES)}),
    # truth and scores: each robot's state, the run's metrics, and targets' (x, y[, z][, ...]) where there are any
    "world": Kind({"robots": map_of(state), "metrics": any_scalar_map},
                  optional={"targets": (map_of(vector(2, 4)), {})}),
    # a request (ctl) from `camnet inject` carries an id; the world's or the launcher's answer (event) repeats it
    "event": Kind({"action": ident, "robot": text, "detail": text}, optional={"request": (text, "")}),
    "ctl": Kind({"action": ident, "robot": text, "args": list_of(text, MAX_ENTRIES)}, optional={"request": (text, "")}),
    "vehicle": Kind({"vehicles": map_of(_vehicle)}),
    # config: the digest of the world's config (runtime.config.Team.digest), which every host's must match
    "roster": Kind({"version": count, "n_slots": count, "members": list_of(_member, MAX_ENTRIES)},
                   optional={"config": (text, "")}, consistent=_roster_consistent),
}


FAULTS = (KeyError, Invalid, TypeError, ValueError, RecursionError)  # what a message's checks raise


def reason(err: Exception) -> str:
    """The drop reason of a fault a message's checks raised: a missing field, the check's own, or a type."""
    if isinstance(err, KeyError):
        return "missing"
    return str(err) if isinstance(err, Invalid) else "type"


def unpack(data: bytes, drops: DropCounter) -> dict[str, Any] | None:
    """A message's envelope: its bytes within the bound, valid msgpack, a
    map of this schema version; else None, the fault counted."""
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
    return raw


class Codec:
    """Encodes and validates the messages of one run: the base kinds and
    the scenario's own (`kinds`, by name)."""

    def __init__(self, kinds: Mapping[str, Kind] | None = None) -> None:
        clash = set(kinds or {}) & set(BASE_KINDS)
        if clash:
            raise ValueError(f"message kinds {sorted(clash)} are camnet's own")
        self.kinds: dict[str, Kind] = {**BASE_KINDS, **(kinds or {})}

    def encode(self, kind: str, src: str, t_s: float, **body: Any) -> bytes:
        """Pack a message. Raises ValueError on an unknown kind; the body is
        not validated here (`decode` does that at every receiver)."""
        if kind not in self.kinds:
            raise ValueError(f"unknown message kind {kind!r}")
        msg = {"v": SCHEMA_VERSION, "k": kind, "src": src, "t": float(t_s), **body}
        data: bytes = msgpack.packb(msg, use_bin_type=True)
        return data

    def decode(self, data: bytes, drops: DropCounter, *, expect: str | None = None) -> Message | None:
        """Unpack and validate; on any fault count the reason and return None.
        An air frame (expect="air"), which every robot decodes from every
        other many times a second, takes `decode_air`: the same checks in
        the same order, written out for that one kind."""
        if expect == "air":
            return decode_air(data, drops)
        return self.decode_generic(data, drops, expect=expect)

    def decode_generic(self, data: bytes, drops: DropCounter, *, expect: str | None = None) -> Message | None:
        """`decode` by the kinds' schemas (every kind; the reference `decode_air` is tested against)."""
        raw = unpack(data, drops)
        if raw is None:
            return None
        kind = raw.get("k")
        schema = self.kinds.get(kind) if isinstance(kind, str) else None
        if schema is None or (expect is not None and kind != expect):
            drops.count("kind")
            return None
        try:
            src = ident(raw.get("src"))
            t_s = time_s(raw.get("t"))
            body = {name: check(raw[name]) for name, check in schema.fields.items()}
            for name, (check, default) in schema.optional.items():
                body[name] = check(raw[name]) if name in raw else default
            if schema.consistent is not None:
                schema.consistent(body)
        except FAULTS as err:
            drops.count(reason(err))
            return None
        return Message(kind=kind, src=src, t_s=t_s, body=body)


BASE = Codec()


def _air_state(x: Any) -> list[float]:
    """`state` of an air entry, with a shortcut for the usual list of floats
    whose sum is finite (then every element is); anything else takes `state`."""
    if type(x) is list and MIN_STATE_DIM <= len(x) <= MAX_STATE_DIM and all(type(v) is float for v in x) \
            and math.isfinite(sum(x)):
        return x
    return state(x)


def decode_air(data: bytes, drops: DropCounter) -> Message | None:
    """`Codec.decode(data, drops, expect="air")`: the schema's checks of an
    air frame, in its order and with its drop reasons, without the generic
    walk over the schema (a third of the cost of a frame at a receiver)."""
    raw = unpack(data, drops)
    if raw is None:
        return None
    if raw.get("k") != "air":
        drops.count("kind")
        return None
    try:
        src = ident(raw.get("src"))
        t_s = time_s(raw.get("t"))
        number = frame(raw["frame"])
        items = raw["entries"]
        if not isinstance(items, list) or len(items) > MAX_ENTRIES:
            raise Invalid("size")
        entries = []
        for x in items:
            if not isinstance(x, list) or len(x) != 3:
                raise Invalid("type")
            entries.append((ident(x[0]), time_s(x[1]), _air_state(x[2])))
    except FAULTS as err:
        drops.count(reason(err))
        return None
    return Message(kind="air", src=src, t_s=t_s, body={"frame": number, "entries": entries})


def encode(kind: str, src: str, t_s: float, **body: Any) -> bytes:
    """A message of a base kind (`Codec.encode`)."""
    return BASE.encode(kind, src, t_s, **body)


def decode(data: bytes, drops: DropCounter, *, expect: str | None = None) -> Message | None:
    """A message of a base kind, validated (`Codec.decode`)."""
    return BASE.decode(data, drops, expect=expect)
