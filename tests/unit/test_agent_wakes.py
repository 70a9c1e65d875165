"""How an agent's clock beacons and rosters reach its loop (agents/process.py):
each goes to the agent's queue of them in arrival order; only while the loop
needs it at once does it also wake the loop (issue 16: a beacon a fifth of a
second had doubled a large team's turns, the roster's republication each
second woke the whole team at once)."""

import types

from camnet.agents.process import WAKE, _Route
from camnet.runtime.proc import Inbox


class _Drops:
    def count(self, reason: str) -> None:
        raise AssertionError(f"nothing should be dropped: {reason}")


def _agent(wake: bool, slot: int = 0):
    import queue

    return types.SimpleNamespace(beacons=queue.SimpleQueue(), inbox=Inbox(_Drops()), wake_for_beacons=wake,
                                 robot=types.SimpleNamespace(node=types.SimpleNamespace(slot=slot)))


def _beacon_route(agent):  # as AgentProcess routes its beacons and rosters
    return _Route(agent, lambda: agent.wake_for_beacons)


def _roster_route(agent):
    return _Route(agent, lambda: agent.wake_for_beacons or agent.robot.node.slot < 0)


def test_a_beacon_wakes_only_a_loop_without_a_clock():
    running, waiting = _agent(False), _agent(True)
    for k in range(3):
        item = ("clock", repr(float(k)), b"beacon %d" % k)
        _beacon_route(running).put(item)
        _beacon_route(waiting).put(item)
    assert running.inbox.empty()  # its loop sleeps on to its next step
    assert [waiting.inbox.get_nowait() for _ in range(3)] == [WAKE] * 3 and waiting.inbox.empty()
    for agent in (running, waiting):  # both take every beacon, in order, at their next turn
        assert [agent.beacons.get_nowait()[2] for _ in range(3)] == [b"beacon 0", b"beacon 1", b"beacon 2"]


def test_a_roster_wakes_only_a_robot_without_a_slot_or_a_clock():
    """The roster's once-a-second republication waits for a running robot's next turn; a joiner waiting
    for its slot, or a loop with no clock, is woken by it. All take it, in order with the beacons."""
    running, joiner, unclocked = _agent(False), _agent(False, slot=-1), _agent(True)
    for agent in (running, joiner, unclocked):
        _beacon_route(agent).put(("clock", "1.0", b"beacon"))
        _roster_route(agent).put(("roster", "camnet/roster", b"roster"))
    assert running.inbox.empty()
    assert [joiner.inbox.get_nowait()] == [WAKE] and joiner.inbox.empty()  # the roster's wake, not the beacon's
    assert [unclocked.inbox.get_nowait() for _ in range(2)] == [WAKE] * 2
    for agent in (running, joiner, unclocked):
        assert [agent.beacons.get_nowait()[2] for _ in range(2)] == [b"beacon", b"roster"]
