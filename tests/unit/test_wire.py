"""The wire format: bad input is dropped and counted, never raised."""

import copy
import math
import re

import msgpack
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from camnet.mesh import wire


def good_air():
    return wire.encode("air", "r1", 1.5, frame=6, entries=[["r1", 1.5, [0.0, 1.0, 2.0]], ["r2", 1.0, [1, 2, 3]]])


def test_round_trip():
    drops = wire.DropCounter()
    msg = wire.decode(good_air(), drops)
    assert msg is not None and drops.total == 0
    assert msg.kind == "air" and msg.src == "r1" and msg.t_s == 1.5
    assert msg.body["entries"][1] == ("r2", 1.0, [1.0, 2.0, 3.0])


@given(st.binary(max_size=2000))
def test_random_bytes_never_raise(data):
    drops = wire.DropCounter()
    msg = wire.decode(data, drops)
    assert msg is None or msg.kind in wire.BASE.kinds
    assert (msg is None) == (drops.total == 1)


def raw(**fields):
    base = {"v": 1, "k": "air", "src": "r1", "t": 1.0, "frame": 1, "entries": [["r1", 1.0, [0.0, 0.0, 1.0]]]}
    base.update(fields)
    return msgpack.packb(base, use_bin_type=True)


def reason_for(data):
    drops = wire.DropCounter()
    assert wire.decode(data, drops) is None
    assert drops.total == 1
    return next(iter(drops.by_reason))


def test_each_fault_is_counted_by_reason():
    assert reason_for(raw(v=2)) == "version"
    assert reason_for(raw(k="nope")) == "kind"
    assert reason_for(raw(t=math.nan)) == "nonfinite"
    assert reason_for(raw(t=math.inf)) == "nonfinite"
    assert reason_for(raw(entries=[["r1", 1.0, [0.0, math.nan, 1.0]]])) == "nonfinite"
    assert reason_for(raw(frame="one")) == "type"
    assert reason_for(raw(frame=True)) == "type"
    assert reason_for(raw(src=7)) == "type"
    assert reason_for(raw(entries=[["r1", 1.0, []]])) == "size"
    assert reason_for(raw(entries=[["r1", 1.0, [0.0] * (wire.MAX_STATE_DIM + 1)]])) == "size"
    assert reason_for(raw(entries=[["r1", 1.0, [0.0]]] * 1000)) == "size"
    assert reason_for(msgpack.packb({"v": 1, "k": "air", "src": "r1", "t": 1.0})) == "missing"
    assert reason_for(b"\x00" * (wire.MAX_MESSAGE_BYTES + 1)) == "oversized"
    assert reason_for(msgpack.packb([1, 2, 3])) == "malformed"


def test_truncated_messages_dropped():
    data = good_air()
    for cut in range(1, len(data)):
        drops = wire.DropCounter()
        assert wire.decode(data[:cut], drops) is None
        assert drops.total == 1


def test_expected_kind_enforced():
    drops = wire.DropCounter()
    assert wire.decode(wire.encode("clock", "world", 0.0, running=True), drops, expect="air") is None
    assert drops.by_reason["kind"] == 1


def test_a_scenario_kind_decodes_with_its_codec_only():
    """A scenario's message kinds extend the base ones in its Codec; the base
    codec drops them as an unknown kind, and no scenario may redefine a base kind."""
    codec = wire.Codec({"ping": wire.Kind({"n": wire.count})})
    data = codec.encode("ping", "r1", 0.5, n=3)
    assert codec.decode(data, wire.DropCounter()).body == {"n": 3}
    assert codec.decode(wire.encode("clock", "world", 0.0, running=True), wire.DropCounter()) is not None
    drops = wire.DropCounter()
    assert wire.decode(data, drops) is None and drops.by_reason["kind"] == 1
    assert reason_for(codec.encode("ping", "r1", 0.5, n=-1)) == "kind"  # the base codec never looks inside
    bad = wire.DropCounter()
    assert codec.decode(codec.encode("ping", "r1", 0.5, n=-1), bad) is None and bad.by_reason["range"] == 1
    try:
        wire.Codec({"air": wire.Kind({})})
    except ValueError as err:
        assert "camnet's own" in str(err)
    else:
        raise AssertionError("a scenario redefined a base kind")


def test_deeply_nested_telemetry_is_dropped_not_raised():
    nested: dict = {}
    node = nested
    for _ in range(300):
        node["x"] = {}
        node = node["x"]
    data = msgpack.packb({"v": 1, "k": "telemetry", "src": "r1", "t": 0.0, "values": nested, "heard": []})
    drops = wire.DropCounter()
    assert wire.decode(data, drops) is None and drops.by_reason["size"] == 1


def test_time_and_frame_bounds():
    assert reason_for(raw(t=-1.0)) == "range"
    assert reason_for(raw(t=1e12)) == "range"
    assert reason_for(raw(frame=-3)) == "range"
    assert reason_for(raw(frame=10**15)) == "range"
    assert reason_for(raw(entries=[["r1", 1e300, [0.0, 0.0, 1.0]]])) == "range"


def test_states_shorter_than_a_position_are_rejected():
    assert reason_for(raw(entries=[["r2", 0.0, [1.0, 2.0]]])) == "size"
    assert reason_for(raw(entries=[["r2", 0.0, [1.0]]])) == "size"


@given(st.lists(st.tuples(st.text(min_size=1, max_size=8), st.floats(allow_nan=True, allow_infinity=True),
                          st.lists(st.floats(allow_nan=True, allow_infinity=True), max_size=20)), max_size=5),
       st.integers(-(2**40), 2**40), st.floats(allow_nan=True, allow_infinity=True))
def test_well_formed_msgpack_of_any_shape_never_raises(entries, frame, t):
    data = msgpack.packb({"v": 1, "k": "air", "src": "r1", "t": t, "frame": frame,
                          "entries": [list(e) for e in entries]})
    drops = wire.DropCounter()
    msg = wire.decode(data, drops)
    if msg is not None:
        for _, stamp, state in msg.body["entries"]:
            assert 0 <= stamp <= wire.MAX_TIME_S and 3 <= len(state) <= wire.MAX_STATE_DIM


# --- structured fuzz: valid envelopes of every base kind, then broken -------
#
# Random bytes rarely get past msgpack's parser, so the fuzz below builds
# messages of the wire format itself (mesh/wire.py: the header v, k, src, t
# and each kind's fields) and breaks them: every node of the tree in turn,
# or two or three at random (a value replaced by one of the wrong type,
# NaN/inf, huge, negative, too long or deeply nested, or by its counterpart
# in another element; a key or an element removed, renamed or added). It
# checks decode against `expected`, an implementation of the format written
# here from wire.py's documented schema: decode returns the message the spec
# accepts, its body normalized as the spec says, or None with exactly one
# drop counted; it never raises.


class _Bad(Exception):
    pass


def _num(x):
    if type(x) not in (int, float) or not math.isfinite(x):
        raise _Bad
    return float(x)


def _int_in(x, lo, hi):
    if type(x) is not int or not lo <= x <= hi:
        raise _Bad
    return x


def _str_of(x, lo, hi):
    if type(x) is not str or not lo <= len(x) <= hi:
        raise _Bad
    return x


def _id(x):
    return _str_of(x, 1, wire.MAX_ID_CHARS)


def _txt(x):
    return _str_of(x, 0, wire.MAX_TEXT_CHARS)


def _t(x):
    t = _num(x)
    if not 0.0 <= t <= wire.MAX_TIME_S:
        raise _Bad
    return t


def _vec(x, lo, hi):
    if type(x) is not list or not lo <= len(x) <= hi:
        raise _Bad
    return [_num(v) for v in x]


def _list(x, item, hi=wire.MAX_ENTRIES):
    if type(x) is not list or len(x) > hi:
        raise _Bad
    return [item(v) for v in x]


def _map(x, value, hi=wire.MAX_ENTRIES):
    if type(x) is not dict or len(x) > hi:
        raise _Bad
    return {_id(k): value(v) for k, v in x.items()}


def _state(x):
    return _vec(x, wire.MIN_STATE_DIM, wire.MAX_STATE_DIM)


def _scalars(x, nested_ok=True):
    """Telemetry: numbers, or maps of numbers one level down."""
    return _map(x, lambda v: _scalars(v, False) if type(v) is dict and nested_ok else _num(v))


def _vehicle_entry(x):
    if type(x) is not dict or type(x.get("armed")) is not bool:
        raise _Bad
    return {"phase": _txt(x["phase"]), "mode": _txt(x["mode"]), "armed": x["armed"], "hb_age_s": _num(x["hb_age_s"]),
            "position": _vec(x["position"], 0, 3), "setpoint": _vec(x["setpoint"], 0, 3), "error": _txt(x["error"]),
            "battery_pct": _num(x["battery_pct"]), "sensors_healthy": bool(x["sensors_healthy"])}


def _fixed(x, n):
    if type(x) is not list or len(x) != n:
        raise _Bad
    return x


def _roster(body):
    slots, robots = [m[0] for m in body["members"]], [m[1] for m in body["members"]]
    if not 1 <= body["n_slots"] <= wire.MAX_ENTRIES or any(s >= body["n_slots"] for s in slots) \
            or len(set(slots)) < len(slots) or len(set(robots)) < len(robots):
        raise _Bad


def _member(x):
    slot, robot, joined, controls = _fixed(x, 4)
    if not re.fullmatch(r"[A-Za-z0-9_-]{1,32}", _id(robot)):
        raise _Bad
    return (_int_in(slot, 0, wire.MAX_FRAME), robot, _int_in(joined, 0, wire.MAX_FRAME), _txt(controls))


def _entry(x):
    robot, t, state = _fixed(x, 3)
    return (_id(robot), _t(t), _state(state))


def _count(x):
    return _int_in(x, 0, wire.MAX_FRAME)


# kind -> (required fields, optional fields with defaults, check across fields)
SPEC = {
    "air": ({"frame": _count, "entries": lambda x: _list(x, _entry)}, {}, None),
    "clock": ({"running": lambda x: x if type(x) is bool else _int_in(x, -math.inf, math.inf)},
              {"sent_mono_s": (_num, None)}, None),
    "telemetry": ({"values": _scalars, "heard": lambda x: _list(x, _id)}, {}, None),
    "world": ({"robots": lambda x: _map(x, _state), "metrics": _scalars},
              {"targets": (lambda x: _map(x, lambda v: _vec(v, 2, 4)), {})}, None),
    "event": ({"action": _id, "robot": _txt, "detail": _txt}, {"request": (_txt, "")}, None),
    "ctl": ({"action": _id, "robot": _txt, "args": lambda x: _list(x, _txt)}, {"request": (_txt, "")}, None),
    "vehicle": ({"vehicles": lambda x: _map(x, _vehicle_entry)}, {}, None),
    "roster": ({"version": _count, "n_slots": _count, "members": lambda x: _list(x, _member)},
               {"config": (_txt, "")}, _roster),
}


def expected(data: bytes):
    """(kind, src, t_s, body) the format accepts in `data`, or None."""
    if len(data) > wire.MAX_MESSAGE_BYTES:
        return None
    try:
        raw = msgpack.unpackb(data, raw=False, strict_map_key=True, max_bin_len=0, max_ext_len=0)
    except Exception:  # not msgpack (or bytes, ext types, int keys, past the parser's nesting limit)
        return None
    # the version is compared with ==, so True and 1.0 pass as version 1 (a quirk of wire.decode kept here)
    if type(raw) is not dict or raw.get("v") != wire.SCHEMA_VERSION or type(raw.get("k")) is not str \
            or raw["k"] not in SPEC:
        return None
    fields, optional, across = SPEC[raw["k"]]
    try:
        src, t = _id(raw.get("src")), _t(raw.get("t"))
        body = {name: check(raw[name]) for name, check in fields.items()}
        body.update({name: check(raw[name]) if name in raw else default
                     for name, (check, default) in optional.items()})
        if across is not None:
            across(body)
    except (_Bad, KeyError, TypeError, ValueError):
        return None
    return raw["k"], src, t, body


TEXT_CHARS = st.characters(blacklist_categories=("Cs",))  # msgpack cannot pack lone surrogates
IDS = st.text(TEXT_CHARS, min_size=1, max_size=8) | st.sampled_from(["r1", "x" * wire.MAX_ID_CHARS])
TEXTS = st.text(TEXT_CHARS, max_size=8) | st.sampled_from(["", "t" * wire.MAX_TEXT_CHARS])
NUMBERS = st.floats(-1e9, 1e9) | st.integers(-(2**63), 2**64 - 1) | st.sampled_from([0, -0.0, 1e308, 5e-324])
TIMES = st.floats(0.0, wire.MAX_TIME_S) | st.sampled_from([0, wire.MAX_TIME_S])
COUNTS = st.integers(0, wire.MAX_FRAME)
STATES = st.lists(NUMBERS, min_size=3, max_size=8) | st.just([0.0] * wire.MAX_STATE_DIM)
SCALAR_MAPS = st.dictionaries(IDS, NUMBERS | st.dictionaries(IDS, NUMBERS, max_size=3), max_size=4)
VEHICLES = st.fixed_dictionaries({
    "phase": TEXTS, "mode": TEXTS, "armed": st.booleans(), "hb_age_s": NUMBERS,
    "position": st.lists(NUMBERS, max_size=3), "setpoint": st.lists(NUMBERS, max_size=3), "error": TEXTS,
    "battery_pct": NUMBERS, "sensors_healthy": st.booleans() | st.integers(0, 1)})


@st.composite
def rosters(draw):
    n_slots = draw(st.integers(1, wire.MAX_ENTRIES))
    slots = draw(st.lists(st.integers(0, n_slots - 1), unique=True, max_size=min(n_slots, 5)))
    robots = draw(st.lists(st.from_regex(r"[A-Za-z0-9_-]{1,32}", fullmatch=True), unique=True,
                           min_size=len(slots), max_size=len(slots)))
    members = [[s, r, draw(COUNTS), draw(TEXTS)] for s, r in zip(slots, robots)]
    body = {"version": draw(COUNTS), "n_slots": n_slots, "members": members}
    return {**body, "config": draw(TEXTS)} if draw(st.booleans()) else body


def _with_optional(required, **optional):
    """A body with each optional field present or absent."""
    return st.tuples(st.fixed_dictionaries(required), *(st.none() | s.map(lambda v: [v]) for s in optional.values())
                     ).map(lambda t: {**t[0], **{k: v[0] for k, v in zip(optional, t[1:]) if v is not None}})


BODIES = {
    "air": st.fixed_dictionaries({"frame": COUNTS, "entries": st.lists(st.tuples(IDS, TIMES, STATES).map(list),
                                                                       max_size=3)}),
    "clock": _with_optional({"running": st.booleans() | st.integers(-(2**63), 2**64 - 1)}, sent_mono_s=NUMBERS),
    "telemetry": st.fixed_dictionaries({"values": SCALAR_MAPS, "heard": st.lists(IDS, max_size=3)}),
    "world": _with_optional({"robots": st.dictionaries(IDS, STATES, max_size=3), "metrics": SCALAR_MAPS},
                            targets=st.dictionaries(IDS, st.lists(NUMBERS, min_size=2, max_size=4), max_size=3)),
    "event": _with_optional({"action": IDS, "robot": TEXTS, "detail": TEXTS}, request=TEXTS),
    "ctl": _with_optional({"action": IDS, "robot": TEXTS, "args": st.lists(TEXTS, max_size=3)}, request=TEXTS),
    "vehicle": st.fixed_dictionaries({"vehicles": st.dictionaries(IDS, VEHICLES, min_size=1, max_size=2)}),
    "roster": rosters(),
}
assert set(BODIES) == set(SPEC) == set(wire.BASE.kinds)  # a new base kind needs its spec and bodies here


def _nest(depth, leaf, as_map):
    for _ in range(depth):
        leaf = {"x": leaf} if as_map else [leaf]
    return leaf


SCALARS = (st.none() | st.booleans() | st.integers(-(2**63), 2**64 - 1) | st.floats() | st.just(b"")
           | st.text(TEXT_CHARS, max_size=4))
NASTY = st.one_of(
    SCALARS,
    st.sampled_from([math.nan, math.inf, -math.inf, 0, 1, -1, -1.0, -(2**63), 2**64 - 1, 1e308, -1e-300,
                     wire.MAX_FRAME + 1, wire.MAX_TIME_S * (1 + 1e-15), True, False, 1.0, "",
                     "x" * (wire.MAX_ID_CHARS + 1), "t" * (wire.MAX_TEXT_CHARS + 1), "bad id!", [], {},
                     [0.0] * (wire.MAX_STATE_DIM + 1),
                     [0.0] * 2, ["r1"] * (wire.MAX_ENTRIES + 1), {f"k{i}": 1.0 for i in range(wire.MAX_ENTRIES + 1)}]),
    st.lists(SCALARS, max_size=4), st.dictionaries(st.text(TEXT_CHARS, max_size=3), SCALARS, max_size=3),
    st.builds(_nest, st.integers(1, 300), SCALARS, st.booleans()),
)
KEYS = st.sampled_from(sorted({"v", "k", "src", "t", "armed", "phase", "sent_mono_s", "targets", "request",
                               "x" * (wire.MAX_ID_CHARS + 1), ""}
                              | {f for fields, optional, _ in SPEC.values() for f in [*fields, *optional]})) \
    | st.text(TEXT_CHARS, max_size=4)


def _paths(x, at=()):
    """Where in a message tree to break it: every node down to six levels
    (of a list, its first four elements)."""
    yield at
    if len(at) < 6 and isinstance(x, dict):
        for key, value in x.items():
            yield from _paths(value, (*at, key))
    elif len(at) < 6 and isinstance(x, list):
        for i, value in enumerate(x[:4]):
            yield from _paths(value, (*at, i))


def _envelope(draw, kind):
    body = copy.deepcopy(draw(BODIES[kind]))
    return {"v": wire.SCHEMA_VERSION, "k": kind, "src": draw(IDS), "t": draw(TIMES), **body}


OPS = ("replace", "delete", "rename", "add", "copy")


def _broken(msg, path, op, value, key):
    """msg with the node at `path` replaced by `value`, deleted, renamed to
    `key`, or given an extra entry (`value`, or a copy of its first element)."""
    if not path:
        return value if op == "replace" else msg
    parent = msg
    for p in path[:-1]:
        parent = parent[p]
    node = parent[path[-1]]
    if op == "delete":
        del parent[path[-1]]
    elif op == "rename" and isinstance(parent, dict):
        parent[key] = parent.pop(path[-1])
    elif op in ("add", "copy") and isinstance(node, dict):
        node[key] = copy.deepcopy(next(iter(node.values()))) if op == "copy" and node else value
    elif op in ("add", "copy") and isinstance(node, list):
        node.append(copy.deepcopy(node[0]) if op == "copy" and node else value)
    else:
        parent[path[-1]] = value
    return msg


def check_against_spec(msg):
    """decode(msg) is what `expected` says, and never raises."""
    packed = msgpack.packb(msg, use_bin_type=True)
    drops = wire.DropCounter()
    got = wire.decode(packed, drops)
    want = expected(packed)
    if want is None:
        assert got is None and drops.total == 1, (msg, got, dict(drops.by_reason))
    else:
        assert got is not None, f"a valid message was dropped as {dict(drops.by_reason)}: {msg}"
        assert drops.total == 0 and (got.kind, got.src, got.t_s, dict(got.body)) == want, (msg, got, want)
    # an air frame's own decoder (what every receiver runs) against the schema's walk, expecting air
    slow, fast = wire.DropCounter(), wire.DropCounter()
    by_schema = wire.BASE.decode_generic(packed, slow, expect="air")
    by_air = wire.decode(packed, fast, expect="air")
    assert slow.by_reason == fast.by_reason, (msg, dict(slow.by_reason), dict(fast.by_reason))
    assert (by_schema is None) == (by_air is None)
    if by_schema is not None:
        assert (by_air.src, by_air.t_s, dict(by_air.body)) == (by_schema.src, by_schema.t_s, dict(by_schema.body))


@pytest.mark.parametrize("kind", sorted(BODIES))
@settings(max_examples=30)
@given(data=st.data())
def test_every_single_fault_in_a_valid_message_decodes_as_the_spec_says(kind, data):
    """A valid message of `kind`, and every message one fault away from it:
    each node of its tree (down to six levels, the first four elements of
    each list) replaced by one of three nasty values or by its counterpart
    in another element, deleted, renamed, or given an extra key or element."""
    msg = _envelope(data.draw, kind)
    check_against_spec(copy.deepcopy(msg))
    values = data.draw(st.lists(NASTY, min_size=8, max_size=8))
    keys = data.draw(st.lists(KEYS, min_size=4, max_size=4))
    paths = list(_paths(msg))
    for i, path in enumerate(paths):
        for j, op in enumerate(OPS):
            for value in values[(i + j) % 8:(i + j) % 8 + (3 if op == "replace" else 1)] or values[:1]:
                check_against_spec(_broken(copy.deepcopy(msg), path, op, copy.deepcopy(value), keys[(i + j) % 4]))
        # spliced: the node at the same place in another element (another member's slot, robot, ...), which
        # breaks what holds across elements (unique slots and robots) with values of the right type
        for other in paths:
            if len(other) == len(path) and sum(a != b for a, b in zip(path, other)) == 1:
                node = msg
                for p in other:
                    node = node[p]
                check_against_spec(_broken(copy.deepcopy(msg), path, "replace", copy.deepcopy(node), ""))


@pytest.mark.parametrize("kind", sorted(BODIES))
@given(data=st.data())
def test_several_faults_in_a_valid_message_decode_as_the_spec_says(kind, data):
    """Two or three faults at random places of a valid message."""
    msg = _envelope(data.draw, kind)
    for _ in range(data.draw(st.integers(2, 3))):
        paths = list(_paths(msg)) if isinstance(msg, (dict, list)) else [()]
        msg = _broken(msg, data.draw(st.sampled_from(paths)), data.draw(st.sampled_from(OPS)),
                      copy.deepcopy(data.draw(NASTY)), data.draw(KEYS))
    check_against_spec(msg)


@pytest.mark.parametrize("depth", [10, 1000, 1023, 1024, 1100, 5000])
def test_nesting_past_the_parsers_limit_is_dropped_not_raised(depth):
    """An extra key nested `depth` lists deep beside a valid message (wire
    ignores extra keys): msgpack's parser stops at 1024 levels (the envelope
    is one), which decode counts as malformed; below that the message passes."""
    body = {"v": 1, "k": "clock", "src": "world", "t": 0.0, "running": True}
    head = msgpack.packb(body)
    assert head[0] == 0x80 | len(body)  # a fixmap: one more entry is one more in its first byte
    data = bytes([head[0] + 1]) + head[1:] + msgpack.packb("deep") + b"\x91" * depth + b"\xc0"
    drops = wire.DropCounter()
    got = wire.decode(data, drops)
    assert (got is None) == (drops.total == 1) and (got is None) == (expected(data) is None)
    if depth >= 1024:
        assert got is None and drops.by_reason["malformed"] == 1
    else:
        assert got is not None and got.body == {"running": True, "sent_mono_s": None}


@pytest.mark.parametrize(("kind", "field", "item"), [
    ("air", "entries", ["r1", 0.0, [0.0, 0.0, 1.0]]),
    ("telemetry", "heard", "r1"),
    ("ctl", "args", "r1"),
])
def test_a_list_one_past_its_bound_is_dropped(kind, field, item):
    """Every list field has a length bound (MAX_ENTRIES): at the bound the
    message decodes, one past it is dropped and counted as `size`."""
    body = {"air": {"frame": 0}, "telemetry": {"values": {}}, "ctl": {"action": "heal", "robot": ""}}[kind]
    drops = wire.DropCounter()
    at = wire.encode(kind, "r1", 0.0, **body, **{field: [item] * wire.MAX_ENTRIES})
    past = wire.encode(kind, "r1", 0.0, **body, **{field: [item] * (wire.MAX_ENTRIES + 1)})
    assert wire.decode(at, drops, expect=kind) is not None
    assert wire.decode(past, drops, expect=kind) is None and drops.by_reason == {"size": 1}
