"""The wire format: bad input is dropped and counted, never raised."""

import math

import msgpack
from hypothesis import given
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
