"""`camnet sim` of a stepped scenario (tracking, stereo): the world's
referee (`world_sim.tracking_process.Referee`, `world_sim.stereo_process.
StereoReferee`), the robots (`TrackerAgent`, `StereoCamera`, each with its
mesh node) and the air stepped in one process in virtual time, through the
same messages as `camnet up`. Deterministic for a seed; writes the same run
folder.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from camnet.agents.stereo.camera import StereoCamera
from camnet.agents.tracking.tracker import TrackerAgent
from camnet.mesh import wire
from camnet.proc import Guard
from camnet.recorder import Recorder, recorder_for
from camnet.simrun import open_sim_run
from camnet.stereo_config import StereoConfig
from camnet.tracking_config import TrackingConfig
from camnet.world_sim.lockstep import Referee
from camnet.world_sim.stereo_process import StereoReferee
from camnet.world_sim.tracking_process import Referee as TrackingReferee


@dataclass
class LockstepSim:
    cfg: TrackingConfig | StereoConfig
    recorder: Recorder | None = None
    ref: Referee = field(init=False)
    agents: dict[str, TrackerAgent | StereoCamera] = field(init=False)
    pending_leave: list[tuple[float, str, str]] = field(default_factory=list)
    drops: wire.DropCounter = field(default_factory=wire.DropCounter)

    def __post_init__(self) -> None:
        cfg = self.cfg
        if isinstance(cfg, TrackingConfig):
            self.ref = TrackingReferee(cfg)
            self.agents = {rid: TrackerAgent.create(rid, cfg) for rid in cfg.roster}
        else:
            self.ref = StereoReferee(cfg)
            self.agents = {rid: StereoCamera.create(rid, cfg) for rid in cfg.roster}
        # as in camnet up, a fault a validated message still sets off is counted (in the robot's wire
        # drops, or the world's) and survived
        self.world_guard = Guard("sim world", self.drops)
        self.guards = {rid: Guard(f"sim {rid}", a.node.stats.wire_drops) for rid, a in self.agents.items()}

    def _record(self, data: bytes) -> None:
        if self.recorder is not None:
            msg = wire.decode(data, self.drops)
            if msg is not None:
                self.recorder.on_message(msg)

    def event(self, source: str, action: str, robot: str = "", detail: str = "") -> None:
        self._record(wire.encode("event", source, self.ref.t_s, action=action, robot=robot, detail=detail))

    def _leave(self, robot: str, why: str) -> None:
        if self.ref.remove(robot):
            self.event("world", "left", robot, why)

    def _drive(self, rid: str, t_s: float, data: bytes) -> None:
        """A robot's readings in, its reply out."""
        msg = wire.decode(data, self.drops, expect=self.ref.SENSE)
        agent = self.agents.get(rid)
        if msg is None or agent is None:
            return
        reply = self.guards[rid](agent.answer, t_s, msg.body)
        if reply is None:
            return
        # through the wire, as in `camnet up`: a reply that would not decode is dropped and counted
        drive = wire.decode(wire.encode(self.ref.DRIVE, rid, t_s, **reply), self.drops, expect=self.ref.DRIVE)
        if drive is not None:
            self.world_guard(self.ref.on_drive, rid, drive.body)

    def _air(self, t_s: float) -> None:
        sent = []
        for rid, agent in self.agents.items():
            out = self.guards[rid](agent.tick, t_s)
            if out is None:
                continue
            if out.air is not None:
                sent.append((rid, out.air))
            if out.telemetry is not None:
                self._record(wire.encode("telemetry", rid, t_s, values=out.telemetry, heard=out.heard))
        for src, data in sent:
            for rid, agent in self.agents.items():
                if rid != src:
                    self.guards[rid](agent.on_air, t_s, data)

    def apply(self, ev: Any) -> None:
        t = self.ref.t_s
        self.event("scenario", ev.action, ev.robot, " ".join(ev.ctl_args()))
        if ev.action == "remove":
            self.agents.pop(ev.robot, None)
            self._leave(ev.robot, "removed")
        elif ev.action in ("kill", "freeze"):  # the world notices when the liveliness lease runs out
            self.agents.pop(ev.robot, None)
            self.pending_leave.append((t + self.cfg.zenoh.lease_ms / 1000.0, ev.robot, f"lost ({ev.action})"))
        else:
            for agent in self.agents.values():
                agent.node.apply_ctl(ev.action, ev.robot, ev.args)

    def start(self) -> None:
        """Step 0: every robot's first reply."""
        for rid in self.agents:
            self._drive(rid, 0.0, self.ref.first_sense(rid))

    def step(self) -> None:
        """The mesh between two steps, then one world step and the replies."""
        t0 = self.ref.t_s
        t1 = t0 + self.cfg.dt
        for due, robot, why in [p for p in self.pending_leave if p[0] <= t0]:
            self.pending_leave.remove((due, robot, why))
            self._leave(robot, why)
        tau = t0
        while tau < t1 - 1e-12:
            self._air(tau)
            tau = min((a.next_wake_s(tau + 1e-9) for a in self.agents.values()), default=t1)
        senses, world_msg = self.ref.step()
        self._record(world_msg)
        for rid, data in senses.items():
            self._drive(rid, self.ref.t_s, data)


def run_lockstep_sim(cfg: TrackingConfig | StereoConfig, *, runs_root: Path = Path("runs"),
                     quiet: bool = False) -> dict[str, Any]:
    """The scenario to the end in virtual time; the run folder's summary
    (`quiet`: not printed, no plot)."""
    from camnet.report import report, summary_of

    run_dir, rec = open_sim_run(cfg, runs_root)
    recorder = recorder_for(cfg, run_dir, rec)
    sim = LockstepSim(cfg, recorder)
    events = sorted(cfg.events, key=lambda e: e.t_s)
    wall0 = last_print = time.monotonic()
    try:
        what = "trackers" if isinstance(cfg, TrackingConfig) else "cameras"
        sim.event("sim", "start", "", f"seed {cfg.run.seed}, {len(cfg.roster)} {what}, {cfg.steps} steps")
        sim.start()
        for _ in range(cfg.steps):
            while events and events[0].t_s <= sim.ref.t_s + 1e-9:
                sim.apply(events.pop(0))
            sim.step()
            if not quiet and time.monotonic() - last_print > 5.0:
                last_print = time.monotonic()
                print(f"  sim step {sim.ref.k} / {cfg.steps}", file=sys.stderr)
        sim.event("sim", "end", "", f"{time.monotonic() - wall0:.1f} s wall")
    finally:
        recorder.close()
        rec.flush()
        rec.disconnect()
    summary = summary_of(cfg, run_dir) if quiet else report(cfg, run_dir)
    summary["run_dir"] = str(run_dir)
    return summary
