"""`camnet sim`: the same agents, mesh and world stepped in one process in
virtual time. Deterministic for a seed; writes the same run folder as
`camnet up` (a Rerun recording, events.jsonl, metrics.csv, summary.json).
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr

from camnet.agents.coverage.agent import CoverageAgent
from camnet.config import Config, EventCfg, RobotCfg
from camnet.mesh import wire
from camnet.recorder import Recorder, recorder_for
from camnet.report import report
from camnet.runfolder import create_run_dir, new_run_id, stage_summary
from camnet.stereo_config import StereoConfig
from camnet.tracking_config import TrackingConfig
from camnet.world_sim.world import World


@dataclass
class SimRun:
    cfg: Config
    recorder: Recorder
    world: World = field(init=False)
    agents: dict[str, CoverageAgent] = field(init=False)
    frozen: set[str] = field(default_factory=set)
    pending_leave: list[tuple[float, str, str]] = field(default_factory=list)
    drops: wire.DropCounter = field(default_factory=wire.DropCounter)

    def __post_init__(self) -> None:
        self.world = World(self.cfg, np.random.default_rng([self.cfg.run.seed, 0]))
        self.agents = {r.id: CoverageAgent.create(r, self.cfg, self.world.env) for r in self.cfg.robots}
        self.roster_version = self.world.roster.version

    def _roster_changed(self) -> None:
        """Every agent adopts the world's slot table (in `camnet up` it goes
        out as a `roster` message on every change and once a second)."""
        r = self.world.roster
        if r.version != self.roster_version:
            self.roster_version = r.version
            for agent in self.agents.values():
                agent.on_roster(r.version, r.slots())

    def _join(self, robot: RobotCfg, slot: int) -> None:
        agent = CoverageAgent.create(robot, self.cfg, self.world.env)
        agent.node.leave_slot(min_version=self.world.roster.joined_of(robot.id) or 0)  # as `camnet up` starts it
        self.agents[robot.id] = agent
        at = ", ".join(f"{v:.2f}" for v in self.world.bodies[robot.id].pos_m[:3])
        self._event("world", "added", robot.id, f"slot {slot} at ({at})")

    def add(self, robot: RobotCfg) -> None:
        try:
            slot = self.world.add(robot)
        except ValueError as err:
            self._event("world", "refused", robot.id, str(err))
            return
        if slot is None:
            self._event("world", "waiting", robot.id, "for a TDMA slot to come free")
        else:
            self._join(robot, slot)
        self._roster_changed()

    def _record(self, data: bytes) -> None:
        msg = wire.decode(data, self.drops)
        if msg is not None:
            self.recorder.on_message(msg)

    def _event(self, source: str, action: str, robot: str = "", detail: str = "") -> None:
        self._record(wire.encode("event", source, self.world.t_s, action=action, robot=robot, detail=detail))

    def _leave(self, robot: str, why: str) -> None:
        if any(w.id == robot for w in self.world.waiting):
            self._event("world", "refused", robot, f"{why} while waiting for a TDMA slot")
        if self.world.remove(robot):
            self._event("world", "left", robot, why)
        self._roster_changed()

    def apply(self, ev: EventCfg) -> None:
        t = self.world.t_s
        self._event("scenario", ev.action, ev.robot, " ".join(ev.ctl_args()))
        if ev.action == "add":
            self.add(self.cfg.added_robot(ev.robot, ev.ctl_args()))
        elif ev.action == "remove":
            self.agents.pop(ev.robot, None)
            self._leave(ev.robot, "removed")
        elif ev.action in ("kill", "freeze"):
            # The process stops; the world notices when its liveliness lease runs out.
            self.agents.pop(ev.robot, None)
            self.pending_leave.append((t + self.cfg.zenoh.lease_ms / 1000.0, ev.robot, f"lost ({ev.action})"))
        else:
            for agent in self.agents.values():
                agent.node.apply_ctl(ev.action, ev.robot, ev.args)

    def _agents_at(self, t: float) -> None:
        sent: list[tuple[str, bytes]] = []
        for rid, agent in self.agents.items():
            out = agent.tick(t)
            if out.air is not None:
                sent.append((rid, out.air))
            if out.waypoint_m is not None:
                self.world.set_waypoint(rid, out.waypoint_m)
            if out.telemetry is not None:
                self._record(wire.encode("telemetry", rid, t, values=out.telemetry, heard=out.heard))
        for src, data in sent:
            for rid, agent in self.agents.items():
                if rid != src:
                    agent.on_air(t, data)

    def step(self) -> None:
        """One world tick: truth, sensing, every agent's tick, the air, metrics."""
        w = self.world
        t = w.t_s
        for due, robot, why in [p for p in self.pending_leave if p[0] <= t]:
            self.pending_leave.remove((due, robot, why))
            self._leave(robot, why)
        for robot, slot in w.admit_waiting():
            self._join(robot, slot)
        self._roster_changed()
        if w.pose_due():
            for rid in w.present:
                if rid in self.agents:
                    self.agents[rid].on_pose(t, w.sense_pose(rid))
        # Agents act at their own wake times inside the tick (TDMA slots may
        # be shorter than the world tick); the air is exchanged at each.
        tau = t
        t_next = t + self.cfg.world.dt_s
        while tau < t_next - 1e-12:
            self._agents_at(tau)
            tau = min((a.next_wake_s(tau + 1e-9) for a in self.agents.values()), default=t_next)
        if w.metrics_due():
            robots = {rid: [float(v) for v in p] for rid, p in w.truth().items()}
            metrics = {"H": w.coverage_H(), "n_robots": float(len(robots))}
            self._record(wire.encode("world", "world", t, robots=robots, metrics=metrics))
        w.step()


def open_sim_run(cfg: Config | TrackingConfig | StereoConfig, runs_root: Path) -> tuple[Path, rr.RecordingStream]:
    """A `camnet sim` run's folder (config, run.json) and its recording, saved there."""
    run_id = new_run_id(cfg.run.name)
    run_dir = create_run_dir(cfg, run_id, runs_root)
    (run_dir / "run.json").write_text(f'{{"run_id": "{run_id}", "mode": "sim"}}\n')
    rec = rr.RecordingStream("camnet", recording_id=run_id)
    rec.save(str(run_dir / "recording.rrd"))
    return run_dir, rec


def run_sim(cfg: Config, *, runs_root: Path = Path("runs"), quiet: bool = False) -> dict[str, Any]:
    """Run the scenario to cfg.run.duration_s in virtual time; return the summary."""
    run_dir, rec = open_sim_run(cfg, runs_root)
    recorder = recorder_for(cfg, run_dir, rec)
    sim = SimRun(cfg, recorder)
    events = sorted(cfg.events, key=lambda e: e.t_s)
    n_steps = int(round(cfg.run.duration_s / cfg.world.dt_s))
    wall0 = last_print = time.monotonic()
    try:
        sim._event("sim", "start", "", f"seed {cfg.run.seed}, {len(cfg.roster)} robots")
        for _ in range(n_steps + 1):
            while events and events[0].t_s <= sim.world.t_s + 1e-9:
                sim.apply(events.pop(0))
            sim.step()
            if not quiet and time.monotonic() - last_print > 5.0:
                last_print = time.monotonic()
                print(f"  sim t = {sim.world.t_s:6.1f} / {cfg.run.duration_s:.0f} s", file=sys.stderr)
        sim._event("sim", "end", "", f"{time.monotonic() - wall0:.1f} s wall")
    finally:
        recorder.close()
        rec.flush()
        rec.disconnect()
    if quiet:
        summary = stage_summary(run_dir)
    else:
        summary = report(cfg, run_dir)
    summary["run_dir"] = str(run_dir)
    return summary
