"""Stalls survived (issue 21, finding 1 and deliverable 1), over processes:
a world or router stopped for longer than the Zenoh lease takes every
liveliness token away for a moment, and the world must not take that for
the team leaving; an agent stopped for less than the lease and the world's
grace stays; one stopped for longer is taken out ("lost"), and when it
resumes it is taken back where it was, in a new process (run.readmit_lost),
instead of running on as a ghost; an agent that resumes sends no frame after its slot
(it drops the clock beacons that waited while it was stopped) and counts
the slots it missed. One `camnet up` run, about 45 s."""

from __future__ import annotations

import json
import os
import re
import signal
import time

import pytest
import zenoh
from helpers import left_times, wait_until, world_time_s

from camnet.mesh import wire
from camnet.registry import load_config
from camnet.runtime.bus import LOSS_GRACE_S, Keys, session_config
from camnet.runtime.runfolder import read_events, read_metrics

pytestmark = pytest.mark.realtime


def stall(pid: int, seconds: float) -> None:
    os.kill(pid, signal.SIGSTOP)
    time.sleep(seconds)  # the subject, not a wait: how long the process stays stopped
    os.kill(pid, signal.SIGCONT)


class AirWatch:
    """A client of the run's router that notes when each of a robot's frames
    arrives against the world's clock (its latest beacon, extrapolated): how
    far past the end of the frame's TDMA slot it came."""

    def __init__(self, run, robot: str) -> None:
        info, cfg = run.info(), load_config(run.run_dir / "config.toml")
        self.schedule, self.slot, self.scale = cfg.mesh_node(robot).schedule, cfg.roster.index(robot), \
            cfg.run.time_scale
        self.beacon: tuple[float, float] | None = None
        self.frames: list[tuple[float, int, float]] = []  # (arrival mono, frame, world s past the slot's end)
        self.drops = wire.DropCounter()
        self.session = zenoh.open(session_config(mode="client", endpoint=info["endpoint"]))
        keys = Keys(info["run_id"])
        self.subs = [self.session.declare_subscriber(keys.clock, self.on_clock),
                     self.session.declare_subscriber(f"{keys.root}/air/{robot}", self.on_air)]

    def on_clock(self, sample) -> None:
        msg = wire.decode(sample.payload.to_bytes(), self.drops, expect="clock")
        if msg is not None:
            self.beacon = (msg.t_s, time.monotonic())

    def on_air(self, sample) -> None:
        msg = wire.decode(sample.payload.to_bytes(), self.drops, expect="air")
        if msg is not None and self.beacon is not None:
            now = self.beacon[0] + (time.monotonic() - self.beacon[1]) * self.scale
            end = self.schedule.slot_start_s(msg.body["frame"], self.slot) + self.schedule.slot_s
            self.frames.append((time.monotonic(), msg.body["frame"], now - end))

    def close(self) -> None:
        for sub in self.subs:
            sub.undeclare()
        self.session.close()


def test_stalls_of_the_world_the_router_and_agents(start):
    run = start("--duration", "70", "--set", "run.time_scale=2", "--set", "events=[]")
    run.wait_for(run.started, 60, "the world's clock")
    pids = run.info()["pids"]
    lease_s = 1.0
    world_log = run.run_dir / "logs" / "world.log"

    def tokens_back() -> int:
        return world_log.read_text().count("(its token came back): it stays")

    run.wait_for(lambda: world_time_s(run.run_dir) >= 6.0, 30, "the team at work")
    stall(pids["world"], 1.2 * lease_s)  # finding 1: r1, r2, r3 "left the world (lost)", n_robots 3 -> 0
    run.wait_for(lambda: tokens_back() >= 3, 15, "r1-r3's tokens back at the world after its stall")
    stall(pids["router"], 3.0)  # finding 1: the same without a "left" line
    t_router = world_time_s(run.run_dir)
    run.wait_for(lambda: world_time_s(run.run_dir) >= t_router + 4.0, 20, "the clock going on after the router's stall")
    watch = AirWatch(run, "r3")
    try:
        wait_until(lambda: len(watch.frames) >= 10, 15, "r3's frames at the watch")
        # within the grace: it stays; finding 4: its frames after SIGCONT went out up to 1.37 world s after
        # their slots ended (it read the beacons queued meanwhile as current), and none was counted missed
        stall(pids["agent-r3"], lease_s + LOSS_GRACE_S - 1.7)
        resumed = time.monotonic()
        wait_until(lambda: sum(at > resumed for at, _, _ in watch.frames) > 10, 15, "r3's frames after its stall")
    finally:
        watch.close()
    stall(pids["agent-r2"], lease_s + LOSS_GRACE_S + 2.0)  # past it: taken out, and back when heard again
    assert run.finish(timeout_s=90) == 0, run.output

    after = [(frame, late) for at, frame, late in watch.frames if at > resumed]
    late = [frame for frame, s in after if s >= 0.05]  # 0.05 world s: the watch's own jitter
    # at most the frame that sat in the process's send queue when it was stopped, the first to arrive after it
    # resumed (1.48 s late in one run); the old clock sent a run of them (6, up to 1.38 s late)
    assert len(after) > 10 and len(late) <= 1 and (not late or late[0] == after[0][0]), after
    assert re.search(r"\[agent r3\] exiting \(world clock stopped\): sent \d+ frames, heard \d+, missed [1-9]",
                     (run.run_dir / "logs" / "agent-r3.log").read_text())

    left = left_times(run.run_dir)
    assert list(left) == ["r2"], (left, run.output)
    assert "r2 left (lost)" in run.output
    # run.readmit_lost (the default): r2's agent heard again as it resumes, r2 taken back where it was, in a
    # new agent process its launcher starts (the old one stopped, not reported as a crash)
    back = [e for e in read_events(run.run_dir) if e["source"] == "world" and e["action"] == "added"
            and e["robot"] == "r2"]
    assert back and back[0]["t_s"] > left["r2"] and "heard again" in back[0]["detail"], back
    n_robots = [(t, v) for t, src, name, v in read_metrics(run.run_dir) if src == "world" and name == "n_robots"]
    assert all(v == 3 for t, v in n_robots if t < left["r2"]) and n_robots[-1][1] == 3, n_robots
    assert any(v == 2 for t, v in n_robots if left["r2"] <= t < back[0]["t_s"]), n_robots
    assert tokens_back() >= 4, world_log.read_text()  # r1-r3 after a stall, r3 alone
    assert "r2 joined: agent process pid" in run.output
    assert "agent-r2 (pid" not in run.output  # an exit the launcher does not report as a crash
    stages = json.loads((run.run_dir / "summary.json").read_text())["stages"]
    assert stages[0]["H_end"] < 0.75 * stages[0]["H_start"], stages  # the team covered through the stalls
