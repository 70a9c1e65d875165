"""The slot table robots join and leave by: the world's assignment, its wire
form, and how a mesh node adopts it."""

import numpy as np
import pytest

from camnet.mesh import wire
from camnet.mesh.links import LinkParams
from camnet.mesh.node import MeshNode
from camnet.mesh.roster import FREE, Roster, slots_from_body


def test_lowest_free_slot_and_hold_after_leaving():
    r = Roster.initial(["a", "b", "c"], n_slots=4, hold_s=2.0)
    assert r.slots() == ["a", "b", "c", FREE] and r.version == 0
    assert r.assign("d", 1.0) == 3
    assert r.release("b", 5.0) == 1
    assert r.assign("e", 6.0) is None, "a slot is not handed out again within the hold time"
    assert r.assign("e", 7.0) == 1
    assert r.release("a", 8.0) == 0 and r.release("a", 8.0) is None
    assert r.free_slot(9.99) is None and r.free_slot(10.0) == 0
    with pytest.raises(ValueError, match="already holds"):
        r.assign("e", 20.0)
    assert r.version == 4  # one per change (d, -b, e, -a), none for the refusals
    assert {m.robot: m.joined for m in r.members.values()} == {"c": 0, "d": 1, "e": 3}
    few = Roster.initial(["a"], n_slots=4, hold_s=0.0)
    assert [few.assign(x, 0.0) for x in ("b", "c")] == [1, 2], "of several free slots, the lowest"
    few.release("b", 1.0)
    assert few.assign("d", 1.0) == 1 and few.assign("e", 1.0) == 3


def test_roster_message_round_trip_and_inconsistent_tables_dropped():
    r = Roster.initial(["a", "b"], n_slots=3, hold_s=1.0)
    r.assign("c", 0.0, "x,y")
    msg = wire.decode(wire.encode("roster", "world", 1.0, **r.body()), wire.DropCounter())
    assert msg is not None and slots_from_body(msg.body) == ["a", "b", "c"]
    assert msg.body["members"][2] == (2, "c", 1, "x,y")
    drops = wire.DropCounter()
    for members in ([[0, "a", 0, ""], [0, "b", 0, ""]],  # two owners of one slot
                    [[0, "a", 0, ""], [1, "a", 0, ""]],  # one robot in two slots
                    [[3, "a", 0, ""]]):  # a slot past the frame
        assert wire.decode(wire.encode("roster", "world", 1.0, version=1, n_slots=3, members=members), drops) is None
    assert drops.by_reason["roster"] == 3


def node(own, roster):
    return MeshNode.create(own, roster, selection="deterministic", slot_len=2, frame_s=0.3, staleness_s=5.0,
                           link=LinkParams(), seed=1)


def frame_from(src, t, frame, state):
    return wire.encode("air", src, t, frame=frame, entries=[[src, t, list(state)]])


def test_node_adopts_roster_hears_newcomer_forgets_leaver():
    a = node("a", ["a", "b", FREE])
    a.table.set_own(0.0, np.zeros(3))
    a.receive(0.2, frame_from("c", 0.2, 0, [1.0, 1.0, 1.0]))
    assert a.stats.wire_drops.by_reason["unknown_sender"] == 1, "no frames from outside the roster"
    a.receive(0.25, frame_from("b", 0.25, 0, [2.0, 0.0, 1.0]))
    assert a.set_roster(1, ["a", "b", "c"])
    assert not a.set_roster(1, ["a", FREE, FREE]), "a version already seen changes nothing"
    a.receive(0.3, frame_from("c", 0.3, 1, [1.0, 1.0, 1.0]))
    a.deliver_due(0.3)
    assert set(a.table.neighbours(0.3)) == {"b", "c"}
    assert a.set_roster(2, ["a", FREE, "c"])
    assert set(a.table.neighbours(0.3)) == {"c"}, "a robot that left is forgotten at once"
    assert not a.set_roster(3, ["a", "c"]), "a table of another frame size is not this run's"
    assert a.stats.wire_drops.by_reason["roster_size"] == 1


def test_newcomer_transmits_only_in_the_slot_it_is_given():
    c = node("c", ["a", "b", FREE])
    assert c.slot == -1
    c.table.set_own(0.0, np.zeros(3))
    sent = [t for t in np.arange(0.0, 0.9, 0.01) if c.maybe_transmit(float(t)) is not None]
    assert not sent and c.next_wake_s(0.0) == float("inf")
    c.set_roster(1, ["a", "b", "c"])
    sent = []
    for t in np.arange(0.9, 2.1, 0.005):
        data = c.maybe_transmit(float(t))
        if data is not None:
            sent.append(float(t))
    slot_s = 0.1
    assert len(sent) == 4  # one per frame
    for t in sent:  # each inside slot 2 of its frame
        assert 2 * slot_s - 1e-9 <= t % 0.3 < 3 * slot_s
    assert c.stats.missed_slots == 0


def test_roster_robot_ids_are_config_ids():
    drops = wire.DropCounter()
    bad = wire.encode("roster", "world", 1.0, version=1, n_slots=2, members=[[0, "../../etc", 1, ""]])
    assert wire.decode(bad, drops) is None and drops.by_reason["robot_id"] == 1


def test_a_robot_removed_while_waiting_for_a_slot_never_joins():
    from camnet.registry import load_config
    from camnet.scenarios.coverage.world import World

    cfg = load_config("configs/indoor_coverage.toml", {"events": [], "mesh.slots": 3})
    world = World(cfg, np.random.default_rng(0))
    world.remove("r3")
    r9 = cfg.added_robot("r9", ["at=1,1,0.6"])
    assert world.add(r9) is None and [w.id for w in world.waiting] == ["r9"]  # r3's slot is held back
    world.remove("r9")
    world.t_s = 10.0
    assert world.admit_waiting() == [] and "r9" not in world.bodies
    with pytest.raises(ValueError, match="already in the world"):
        world.add(cfg.added_robot("r1", ["at=1,1,0.6"]))
    assert world.add(cfg.added_robot("r3", ["at=1,1,0.6"])) == 2  # its old slot, free again after the hold
    with pytest.raises(ValueError, match="no free TDMA slot"):
        world.add(cfg.added_robot("r8", ["at=1,1,0.6"]))
