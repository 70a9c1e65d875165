"""`camnet sim`: a scenario's world side, its robots and the air stepped in
one process in virtual time, through the same messages and checks as
`camnet up` (every reading, reply and frame is encoded and decoded; a fault
a validated message still sets off is counted, as the processes count it).
Deterministic for a seed; writes the same run folder (a Rerun recording,
events.jsonl, metrics.csv, summary.json).

A tick at world time t: the config's [[events]] due, robots whose process
would have been seen gone (a kill or freeze is noticed when the liveliness
lease runs out), then the world: a clock-driven world publishes what it
observes at t; the robots act at their own wake times inside the tick
(TDMA slots may be shorter than a tick), exchanging air frames and
commands; then the world moves to t + dt (a stepped world publishes the new
readings, and each robot answers at once).
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import rerun as rr

from camnet import __version__, registry
from camnet.mesh import wire
from camnet.report import report
from camnet.runtime.bus import LOSS_GRACE_S
from camnet.runtime.config import EventCfg, Team
from camnet.runtime.proc import Guard
from camnet.runtime.recorder import Recorder
from camnet.runtime.runfolder import create_run_dir, new_run_id, provenance
from camnet.runtime.scenario import Scenario
from camnet.runtime.sides import Notice, Observation, RobotSide

PROGRESS_S = 5.0  # how often a long sim says how far it is [s wall]


class SimRun:
    """One run in virtual time: `start()`, then `tick()` `world.ticks` times."""

    def __init__(self, cfg: Team, scenario: Scenario, recorder: Recorder | None = None) -> None:
        self.cfg, self.scenario, self.recorder = cfg, scenario, recorder
        self.codec = scenario.codec()
        self.world = scenario.world(cfg)
        self.robots: dict[str, RobotSide] = {rid: scenario.robot(cfg, rid) for rid in cfg.roster}
        self.drops = wire.DropCounter()
        self.world_guard = Guard("sim world", self.drops)
        self.guards = {rid: Guard(f"sim {rid}", r.node.stats.wire_drops) for rid, r in self.robots.items()}
        self.pending = sorted(cfg.events, key=lambda e: e.t_s)
        self.pending_leave: list[tuple[float, str, str]] = []  # (due [s], robot, why)
        self.roster_version = self.world.roster.version if self.world.roster is not None else 0

    # --- the record ------------------------------------------------------------

    def _record(self, data: bytes) -> None:
        if self.recorder is not None:
            msg = wire.decode(data, self.drops)
            if msg is not None:
                self.recorder.on_message(msg)

    def event(self, source: str, action: str, robot: str = "", detail: str = "") -> None:
        self._record(wire.encode("event", source, self.world.t_s, action=action, robot=robot, detail=detail))

    # --- the team changes --------------------------------------------------------

    def _roster_changed(self) -> None:
        """Every robot adopts the world's slot table (in `camnet up` it goes
        out as a `roster` message on every change and once a second)."""
        roster = self.world.roster
        if roster is not None and roster.version != self.roster_version:
            self.roster_version = roster.version
            for robot in self.robots.values():
                robot.on_roster(roster.version, roster.slots())

    def _notices(self, notices: list[Notice]) -> None:
        for n in notices:
            if n.action == "added":  # the robot's process, as `camnet up` starts it for a roster's joiner
                assert self.world.roster is not None
                member = self.world.roster.member_of(n.robot)
                joined, controls = (member.joined, member.controls) if member is not None else (0, "")
                robot = self.scenario.robot(self.cfg, n.robot, controls=controls, joined=joined)
                if joined > 0:
                    robot.node.leave_slot(min_version=joined)
                self.robots[n.robot] = robot
                self.guards[n.robot] = Guard(f"sim {n.robot}", robot.node.stats.wire_drops)
            self.event("world", n.action, n.robot, n.detail)
        self._roster_changed()

    def _leave(self, robot: str, why: str) -> None:
        self._notices(self.world.remove(robot, why))

    def apply(self, ev: EventCfg) -> None:
        """A scripted event: the world adds and removes; a killed or frozen
        robot's process stops, and the world notices when its liveliness
        lease and the world's grace (LOSS_GRACE_S) run out; link changes go to every robot's link emulator."""
        self.event("scenario", ev.action, ev.robot, " ".join(ev.ctl_args()))
        if ev.action == "add":
            self._notices(self.world.add(ev.robot, ev.ctl_args()))
        elif ev.action == "remove":
            self.robots.pop(ev.robot, None)
            self._leave(ev.robot, "removed")
        elif ev.action in ("kill", "freeze"):
            self.robots.pop(ev.robot, None)
            noticed = self.cfg.zenoh.lease_ms / 1000.0 + LOSS_GRACE_S  # as camnet up's world, in world seconds
            self.pending_leave.append((self.world.t_s + noticed, ev.robot, f"lost ({ev.action})"))
        else:
            for robot in self.robots.values():
                robot.node.apply_ctl(ev.action, ev.robot, ev.args)

    # --- messages between world and robots ---------------------------------------

    def _reply(self, rid: str, t_s: float, body: Mapping[str, Any]) -> None:
        """A robot's reply to the world, through the wire as in `camnet up`
        (one that would not decode is dropped and counted)."""
        msg = self.codec.decode(self.codec.encode(self.scenario.REPLY, rid, t_s, **body), self.drops,
                                expect=self.scenario.REPLY)
        if msg is not None:
            self.world_guard(self.world.on_reply, rid, msg.body)

    def _sense(self, rid: str, t_s: float, body: Mapping[str, Any]) -> None:
        """The world's readings to a robot, and its answer."""
        robot = self.robots.get(rid)
        msg = self.codec.decode(self.codec.encode(self.scenario.SENSE, "world", t_s, **body), self.drops,
                                expect=self.scenario.SENSE)
        if msg is None or robot is None:
            return
        reply = self.guards[rid](robot.on_sense, t_s, msg.body)
        if reply is not None:
            self._reply(rid, t_s, reply)

    def _observation(self, obs: Observation) -> None:
        self._notices(obs.notices)
        for rid, body in obs.senses.items():
            self._sense(rid, obs.t_s, body)
        if obs.vehicles:
            self._record(wire.encode("vehicle", "world", obs.t_s, vehicles=obs.vehicles))
        if obs.world is not None:
            self._record(wire.encode("world", "world", obs.t_s, **obs.world))

    def _robots_at(self, t_s: float) -> None:
        """Every robot's tick at t_s; then the air: each frame sent reaches
        every other robot's radio (its link emulator decides)."""
        sent: list[tuple[str, bytes]] = []
        for rid, robot in self.robots.items():
            out = self.guards[rid](robot.tick, t_s)
            if out is None:
                continue
            if out.air is not None:
                sent.append((rid, out.air))
            if out.cmd is not None:
                self._reply(rid, t_s, out.cmd)
            if out.telemetry is not None:
                self._record(wire.encode("telemetry", rid, t_s, values=out.telemetry, heard=out.heard))
        for src, data in sent:
            for rid, robot in self.robots.items():
                if rid != src:
                    self.guards[rid](robot.on_air, t_s, data)

    # --- the run ---------------------------------------------------------------

    def start(self) -> None:
        """What the world sends before its first tick (stepped: the first readings)."""
        self._observation(self.world.start())

    def tick(self) -> None:
        w = self.world
        t = w.t_s
        while self.pending and self.pending[0].t_s <= t + 1e-9:
            self.apply(self.pending.pop(0))
        for due, robot, why in [p for p in self.pending_leave if p[0] <= t]:
            self.pending_leave.remove((due, robot, why))
            self._leave(robot, why)
        notices, leaving = w.watch()
        self._notices(notices)
        for robot, why in leaving:
            self._leave(robot, why)
        if w.mode == "clock":
            self._observation(w.observe())
        tau, t_next = t, t + w.dt_s
        while tau < t_next - 1e-12:
            self._robots_at(tau)
            tau = min((r.next_wake_s(tau + 1e-9) for r in self.robots.values()), default=t_next)
        obs = w.advance()
        if w.mode == "stepped":
            self._observation(obs)


def open_sim_run(cfg: Team, runs_root: Path) -> tuple[Path, rr.RecordingStream]:
    """A `camnet sim` run's folder (config, run.json) and its recording, saved there."""
    run_id = new_run_id(cfg.run.name)
    run_dir = create_run_dir(cfg, run_id, runs_root)
    info = {"run_id": run_id, "mode": "sim", **provenance(run_dir, __version__)}
    (run_dir / "run.json").write_text(json.dumps(info, indent=2) + "\n")
    rec = rr.RecordingStream("camnet", recording_id=run_id)
    rec.save(str(run_dir / "recording.rrd"))
    return run_dir, rec


def run_sim(cfg: Team, *, runs_root: Path = Path("runs"), quiet: bool = False) -> dict[str, Any]:
    """Run the scenario to its end in virtual time; the run folder's summary
    (`quiet`: not printed, no plot)."""
    scenario = registry.of(cfg)
    run_dir, rec = open_sim_run(cfg, runs_root)
    recorder = scenario.recorder(cfg, run_dir, rec)
    sim = SimRun(cfg, scenario, recorder)
    wall0 = last_print = time.monotonic()
    try:
        sim.event("sim", "start", "", f"seed {cfg.run.seed}, {len(cfg.roster)} robots")
        sim.start()
        for k in range(sim.world.ticks):
            sim.tick()
            if not quiet and time.monotonic() - last_print > PROGRESS_S:
                last_print = time.monotonic()
                print(f"  sim t = {sim.world.t_s:6.1f} / {cfg.run.duration_s:.0f} s ({k + 1}/{sim.world.ticks} ticks)",
                      file=sys.stderr)
        sim.event("sim", "end", "", f"{time.monotonic() - wall0:.1f} s wall")
    finally:
        recorder.close()
        rec.flush()
        rec.disconnect()
    summary = scenario.summarize(cfg, run_dir) if quiet else report(cfg, run_dir)
    summary["run_dir"] = str(run_dir)
    return summary
