"""How an agent's clock beacons reach its loop (agents/process.py): every
beacon goes to the beacons' queue in arrival order; only while the loop has
no clock to go by does a beacon also wake it (issue 16: a beacon a fifth of
a second had doubled a large team's turns)."""

import types

from camnet.agents.process import WAKE, _Route
from camnet.runtime.proc import Inbox


class _Drops:
    def count(self, reason: str) -> None:
        raise AssertionError(f"nothing should be dropped: {reason}")


def _agent(wake: bool):
    import queue

    return types.SimpleNamespace(beacons=queue.SimpleQueue(), inbox=Inbox(_Drops()), wake_for_beacons=wake)


def test_a_beacon_wakes_only_a_loop_without_a_clock():
    running, waiting = _agent(False), _agent(True)
    for k in range(3):
        item = ("clock", repr(float(k)), b"beacon %d" % k)
        _Route(running).put(item)
        _Route(waiting).put(item)
    assert running.inbox.empty()  # its loop sleeps on to its next step
    assert [waiting.inbox.get_nowait() for _ in range(3)] == [WAKE] * 3 and waiting.inbox.empty()
    for agent in (running, waiting):  # both take every beacon, in order, at their next turn
        assert [agent.beacons.get_nowait()[2] for _ in range(3)] == [b"beacon 0", b"beacon 1", b"beacon 2"]
