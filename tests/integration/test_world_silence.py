"""The world's second way of noticing a robot it cannot hear: its agent's
silence. A router that loses the link to another host's router does not
always take that host's liveliness tokens away (the three-host test saw it
with Zenoh 1.10.2), so the world also takes out, as lost, a robot whose
agent has sent no waypoint for the lease, the grace and a second while the
world reached its router and ran itself; a waypoint from it later takes it
back (run.readmit_lost). The world's own loop driven by hand on a real
router on loopback; its clock does not run, so the test is a few seconds."""

from __future__ import annotations

import threading
import time

import pytest
import zenoh

from camnet import registry
from camnet.mesh import wire
from camnet.runtime.bus import LOSS_GRACE_S, Keys, free_loopback_endpoint, session_config

RUN = "silence-test"


@pytest.fixture
def world():
    from camnet.world_sim.process import WorldProcess

    endpoint = free_loopback_endpoint()
    cfg = registry.load_config("configs/indoor_coverage.toml", {"events": []})
    scenario = registry.of(cfg)
    with zenoh.open(session_config(mode="router", endpoint=endpoint)), \
            zenoh.open(session_config(mode="client", endpoint=endpoint)) as session:
        side = scenario.world(cfg, live=False)
        process = WorldProcess(cfg, scenario, side, session, RUN, threading.Event())
        yield process
        for sub in process.subs:
            sub.undeclare()
        process.token.undeclare()


def waypoint(process, robot: str) -> None:
    body = {"waypoint": [1.0, 1.0, 1.5]}
    msg = wire.Message(process.reply_kind, robot, process.side.t_s, body)
    process.on_reply(Keys(RUN).cmd(robot), msg)


def test_a_silent_robot_is_taken_out_within_its_bound_and_back_when_heard(world):
    bound = world.cfg.zenoh.lease_ms / 1000 + LOSS_GRACE_S + 1.0
    start = time.monotonic()
    while time.monotonic() - start < 1.0:  # every robot heard at 10 Hz
        for robot in ("r1", "r2", "r3"):
            waypoint(world, robot)
        world.check_losses()
        time.sleep(0.1)
    silent_from = time.monotonic()
    while "r3" in world.side.robots:  # r3 falls silent; the others go on
        assert time.monotonic() - silent_from < bound + 1.5, "r3 not taken out within its silence bound"
        for robot in ("r1", "r2"):
            waypoint(world, robot)
        world.check_losses()
        time.sleep(0.05)
    took = time.monotonic() - silent_from
    assert bound - 0.1 <= took, f"r3 taken out after {took:.2f} s of silence, before its bound {bound:.2f} s"
    assert world.side.robots == ["r1", "r2"] and world.lost == {"r3": 0}

    waypoint(world, "r3")  # heard again: taken back once its old slot is free (held for the staleness bound)
    for _ in range(int(2 * world.cfg.mesh.staleness_s / world.side.dt_s) + 2):
        world.publish(world.side.observe())
        world.side.advance()
        if "r3" in world.side.robots:
            break
    assert "r3" in world.side.robots and "r3" not in world.lost


def test_a_robot_removed_and_added_at_once_is_judged_from_its_new_agents_first_waypoint(world):
    """The new agent of a robot added again takes a while to start; the old one's last waypoint does not count."""
    for robot in ("r1", "r2", "r3"):
        waypoint(world, robot)
    world.leave("r3", "removed")
    world.add("r3", ["at=2.0,1.0,1.0"])  # in the same tick: its slot comes free later, and then it is in
    for _ in range(int(2 * world.cfg.mesh.staleness_s / world.side.dt_s) + 2):
        world.publish(world.side.observe())
        world.side.advance()
    assert "r3" in world.side.robots
    start = time.monotonic()
    while time.monotonic() - start < world.cfg.zenoh.lease_ms / 1000 + LOSS_GRACE_S + 1.5:  # its agent starting
        for robot in ("r1", "r2"):
            waypoint(world, robot)
        world.check_losses()
        time.sleep(0.05)
    assert "r3" in world.side.robots, "r3 taken out for the silence of the agent it had before"


def test_the_worlds_own_stall_is_nobodys_silence(world):
    for robot in ("r1", "r2", "r3"):
        waypoint(world, robot)
    world.check_losses()
    time.sleep(world.cfg.zenoh.lease_ms / 1000 + LOSS_GRACE_S + 1.5)  # the world itself held up (no checks)
    world.check_losses()
    assert world.side.robots == ["r1", "r2", "r3"]


def test_a_lost_robot_removed_by_request_is_not_taken_back_when_heard(world):
    for _ in range(5):
        for robot in ("r1", "r2", "r3"):
            waypoint(world, robot)
        time.sleep(0.05)
    world.lost["r3"] = 0  # as its silence or its token would have it ...
    world.leave("r3", "lost")
    assert world.side.robots == ["r1", "r2"] and "r3" in world.lost
    request = wire.Message("ctl", "operator", world.side.t_s, {"action": "remove", "robot": "r3", "args": [],
                                                                 "request": "req1"})
    world.on_ctl(request)  # ... and then the operator removes it: it stays out
    assert "r3" not in world.lost
    waypoint(world, "r3")  # its agent heard again (the link back)
    assert world.side.robots == ["r1", "r2"]
    world.add("r3", ["at=2.0,1.0,1.0"])  # an add brings it back, and clears nothing it should not
    assert "r3" not in world.lost
