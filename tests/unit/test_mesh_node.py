"""State table semantics and multi-hop propagation through MeshNodes."""

import numpy as np

from camnet.mesh import wire
from camnet.mesh.links import LinkParams
from camnet.mesh.node import MeshNode
from camnet.mesh.table import StateTable


def test_table_keeps_newest_entry_and_ages_out():
    table = StateTable("a", staleness_s=2.0)
    table.set_own(0.0, np.zeros(3))
    assert table.offer("b", 1.0, np.ones(3))
    assert not table.offer("b", 0.5, np.full(3, 9.0)), "an older estimate never replaces a newer one"
    assert not table.offer("a", 5.0, np.full(3, 9.0)), "nobody else writes my own entry"
    assert table.entries["b"].stamp_s == 1.0
    assert "b" in table.neighbours(3.0)
    assert "b" not in table.neighbours(3.01)
    assert "a" in table.fresh(100.0)


def make_nodes(roster, slot_len, link):
    return {
        rid: MeshNode.create(rid, roster, selection="deterministic", slot_len=slot_len, frame_s=0.3,
                             staleness_s=5.0, link=link, seed=4)
        for rid in roster
    }


def run_air(nodes, positions, t_end, dt=0.01):
    t = 0.0
    while t < t_end:
        for rid, node in nodes.items():
            node.table.set_own(t, positions[rid])
        for rid, node in nodes.items():
            node.deliver_due(t)
            data = node.maybe_transmit(t)
            if data is not None:
                for other, onode in nodes.items():
                    if other != rid:
                        onode.receive(t, data)
        t = round(t + dt, 6)


def test_states_propagate_over_multiple_hops():
    """A chain a - b - c - d with a 1.5 m radio range: a and d never hear
    each other directly, yet each learns the other's state through the relays."""
    roster = ["a", "b", "c", "d"]
    pos = {rid: np.array([float(k), 0.0, 1.0]) for k, rid in enumerate(roster)}
    nodes = make_nodes(roster, 2, LinkParams(model="range", loss=0.0, range_m=1.5))
    run_air(nodes, pos, 6.0)
    assert "d" in nodes["a"].table.neighbours(6.0) and "a" in nodes["d"].table.neighbours(6.0)
    assert nodes["a"].stats.link_drops["range"] > 0
    age = 6.0 - nodes["a"].table.entries["d"].stamp_s
    assert 0 < age < 8 * 0.3  # three relays choosing 1 of 3 others per slot by importance


def test_one_transmission_per_frame_own_state_first():
    roster = ["a", "b", "c"]
    nodes = make_nodes(roster, 2, LinkParams())
    pos = {rid: np.array([k, 0, 1.0]) for k, rid in enumerate(roster)}
    run_air(nodes, pos, 3.0)
    for node in nodes.values():
        assert node.stats.frames_sent == 10  # 3.0 s / 0.3 s frames
        assert node.stats.missed_slots == 0
    data = nodes["b"].maybe_transmit(3.0 + 1.5 * nodes["b"].schedule.slot_s)
    msg = wire.decode(data, wire.DropCounter())
    assert msg.body["entries"][0][0] == "b" and len(msg.body["entries"]) == 2


def test_late_slot_is_missed_not_sent():
    roster = ["a", "b"]
    node = make_nodes(roster, 2, LinkParams())["b"]
    node.table.set_own(0.0, np.zeros(3))
    assert node.maybe_transmit(0.16) is not None  # b's slot is [0.15, 0.3)
    assert node.maybe_transmit(0.65) is None  # frame 1's slot [0.45, 0.6) passed unseen
    assert node.stats.missed_slots == 1
    assert node.maybe_transmit(0.8) is not None  # frame 2's slot [0.75, 0.9)
    assert node.stats.missed_slots == 1
    # asleep through frames 3, 4 and 5 (slots [1.05, 1.2), [1.35, 1.5), [1.65, 1.8)), awake in frame 6's
    assert node.maybe_transmit(1.96) is not None
    assert node.stats.missed_slots == 4, "every slot that passed while the process slept is missed, one each"
    assert node.stats.frames_sent + node.stats.missed_slots == 7  # frames 0..6: each slot sent or missed


def test_bad_air_frames_counted_not_raised():
    node = make_nodes(["a", "b"], 2, LinkParams())["a"]
    node.table.set_own(0.0, np.zeros(3))
    node.receive(0.0, b"\xc1garbage")
    node.receive(0.0, wire.encode("air", "zz", 0.0, frame=0, entries=[["zz", 0.0, [0.0, 0.0, 0.0]]]))
    assert node.stats.wire_drops.total == 2
    assert node.table.neighbours(0.0) == {}


def test_frames_out_of_time_are_dropped():
    """A frame number far from the receiver's clock (which would also make a
    Gilbert-Elliott chain step for ever), a frame from the future, or an
    estimate stamped after its frame: dropped and counted."""
    params = LinkParams(model="gilbert_elliott")
    node = make_nodes(["a", "b"], 2, params)["a"]
    node.table.set_own(10.0, np.zeros(3))
    state = [0.0, 0.0, 1.0]
    node.receive(10.0, wire.encode("air", "b", 10.0, frame=10**8, entries=[["b", 10.0, state]]))
    node.receive(10.0, wire.encode("air", "b", 60.0, frame=33, entries=[["b", 10.0, state]]))
    node.receive(10.0, wire.encode("air", "b", 10.0, frame=33, entries=[["b", 11.0, state]]))
    assert node.stats.wire_drops.by_reason == {"out_of_time": 2, "stamp_after_frame": 1}
    node.receive(10.0, wire.encode("air", "b", 10.0, frame=33, entries=[["b", 10.0, state]]))
    node.deliver_due(10.0)
    assert "b" in node.table.neighbours(10.0) or node.stats.link_drops["burst"] == 1


def queued_node(ahead_s):
    """Robot b of three, 0.3 s frames (0.1 s slots): b's slot is [0.1, 0.2) of each frame."""
    node = MeshNode.create("b", ["a", "b", "c"], selection="deterministic", slot_len=2, frame_s=0.3,
                           staleness_s=5.0, link=LinkParams(), seed=4, queue_ahead_s=ahead_s)
    node.table.set_own(0.0, np.array([1.0, 0.0, 1.0]))
    return node


def test_a_queued_frame_goes_on_the_air_at_its_slot():
    """mesh.queue_ahead_s: the robot wakes that much before its slot, hands
    the radio its frame then (its estimates as they are then) and the frame's
    air time is the slot's start; a wake past the slot's end still misses."""
    node = queued_node(0.05)
    assert abs(node.next_wake_s(0.0) - 0.05) < 1e-9  # 0.05 s before the slot at 0.1
    assert node.maybe_transmit(0.04) is None  # not yet
    msg = wire.decode(node.maybe_transmit(0.06), wire.DropCounter(), expect="air")
    assert msg.body["frame"] == 0 and abs(msg.t_s - 0.1) < 1e-12
    assert all(stamp <= 0.06 for _, stamp, _ in msg.body["entries"])  # what it knew when it queued
    assert node.maybe_transmit(0.15) is None  # one frame per slot
    assert node.maybe_transmit(0.51) is None and node.stats.missed_slots == 1  # frame 1's slot ended at 0.5
    late = wire.decode(node.maybe_transmit(0.65), wire.DropCounter(), expect="air")
    assert late.body["frame"] == 2 and abs(late.t_s - 0.7) < 1e-12


def test_without_a_queue_the_frame_is_chosen_in_the_slot():
    node = queued_node(0.0)
    assert abs(node.next_wake_s(0.0) - 0.1) < 1e-9
    assert node.maybe_transmit(0.06) is None
    msg = wire.decode(node.maybe_transmit(0.13), wire.DropCounter(), expect="air")
    assert abs(msg.t_s - 0.13) < 1e-12


def test_the_queue_never_reaches_into_the_frame_before():
    """queue_ahead_s is held below a frame less a slot: after its slot in a frame, a robot queues the next
    frame's only after that slot is over."""
    node = queued_node(5.0)
    assert node.queue_ahead_s < 0.3 - 0.1
    assert node.maybe_transmit(0.0) is not None  # frame 0, queued at once
    assert node.maybe_transmit(0.19) is None  # still frame 0's slot: frame 1 not yet


def test_a_node_that_takes_frames_in_at_its_own_steps_needs_no_wake_for_deliveries():
    node = queued_node(0.0)
    other = MeshNode.create("a", ["a", "b", "c"], selection="deterministic", slot_len=2, frame_s=0.3,
                            staleness_s=5.0, link=LinkParams(latency_s=0.02), seed=4)
    other.table.set_own(0.0, np.array([0.0, 0.0, 1.0]))
    node.links = other.links  # b hears with a's 20 ms latency
    node.receive(0.0, other.maybe_transmit(0.0), "a")
    assert abs(node.next_wake_s(0.0) - 0.02) < 1e-9  # the delivery at 0.02 comes before b's slot
    node.wake_for_deliveries = False
    assert abs(node.next_wake_s(0.0) - 0.1) < 1e-9
    node.deliver_due(0.1)
    assert "a" in node.table.neighbours(0.1)
