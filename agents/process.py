"""The agent process: one robot's controller and mesh node, over Zenoh.

A thin shell around `CoverageAgent`: Zenoh callbacks only enqueue; this loop
hands pose measurements and air frames to the agent, keeps a world-clock
estimate from the world's clock messages, and calls `tick` when the agent
next has work (its TDMA slot, a delivery, a control step), publishing what it
returns. It ends when the world clock
stops, when the robot is removed from the world, or on SIGINT/SIGTERM.
"""

from __future__ import annotations

import queue
import signal
import threading
import time

import numpy as np
import zenoh
from camnet.agents.coverage.agent import CoverageAgent
from camnet.agents.stereo.camera import StereoCamera
from camnet.agents.tracking.tracker import TrackerAgent
from camnet.mesh import wire
from camnet.mesh.clock import ClockSync
from camnet.mesh.roster import slots_from_body
from camnet.world_sim.world import environment_from_config

from camnet.config import Config, load_config
from camnet.proc import Guard, log, open_client, process_parser, stop_event, subscribe_into
from camnet.stereo_config import StereoConfig
from camnet.tracking_config import TrackingConfig
from camnet.zenoh_conf import Keys


def run(
    cfg: Config | TrackingConfig | StereoConfig, session: zenoh.Session, robot_id: str, run_id: str,
    stop: threading.Event, *, controls: str = "", joined: int = 0,
) -> int:
    """`joined` > 0: the robot joined the run at that roster version; its
    agent starts without a slot and takes the one a roster of that version
    or later gives it (a re-added robot's old slot may belong to another)."""
    keys = Keys(run_id)
    name = f"agent {robot_id}"
    agent: CoverageAgent | TrackerAgent | StereoCamera
    drive_kind = ""
    if isinstance(cfg, TrackingConfig):
        agent, sense_kind, drive_kind, world_dt = TrackerAgent.create(robot_id, cfg), "track_sense", "drive", cfg.dt
    elif isinstance(cfg, StereoConfig):
        agent, sense_kind, drive_kind, world_dt = StereoCamera.create(robot_id, cfg), "stereo_sense", \
            "stereo_drive", cfg.dt
    else:
        agent = CoverageAgent.create(cfg.joined_robot(robot_id, controls, joined), cfg, environment_from_config(cfg))
        sense_kind, world_dt = "sense", cfg.world.dt_s
    if joined > 0:
        agent.node.leave_slot(min_version=joined)
    drops = agent.node.stats.wire_drops
    inbox: queue.Queue[tuple[str, str, bytes]] = queue.Queue()
    air_pub = session.declare_publisher(keys.air(robot_id), congestion_control=zenoh.CongestionControl.DROP)
    cmd_pub = session.declare_publisher(keys.cmd(robot_id))
    tel_pub = session.declare_publisher(keys.telemetry(robot_id))
    event_pub = session.declare_publisher(keys.event)
    subs = [
        subscribe_into(session, keys.clock, inbox, "clock"),
        subscribe_into(session, keys.sense(robot_id), inbox, sense_kind),
        subscribe_into(session, keys.air_all, inbox, "air"),
        subscribe_into(session, keys.ctl, inbox, "ctl"),
        subscribe_into(session, keys.roster, inbox, "roster"),
    ]
    token = session.liveliness().declare_token(keys.alive("agent", f"{robot_id}/{joined}"))  # one per incarnation
    slot = agent.node.slot
    log(name, f"up, slot {slot} of {cfg.n_slots}" if slot >= 0 else "up, waiting for the world's roster to give a slot")

    # Clock messages are sync beacons; between them the loop extrapolates the
    # world clock (at most two world ticks past the last beacon, then it waits
    # for the world) and wakes at the agent's next slot, delivery or control step.
    clock = ClockSync(time_scale=cfg.run.time_scale, max_ahead_s=2 * world_dt)
    guard = Guard(name, drops)
    now_s = 0.0  # world time of the last tick; never goes back

    def handle(tag: str, key: str, data: bytes) -> str | None:
        """One queued message; returns why the agent should exit, if it should."""
        if tag == "air":
            est = clock.now(time.monotonic())
            if est is None:
                drops.count("before_clock")  # no world time yet to judge the frame by
            elif not key.endswith("/" + robot_id):
                agent.on_air(max(est, now_s), data)
            return None
        msg = wire.decode(data, drops, expect=tag)
        if msg is None:
            return None
        if tag == "sense" and isinstance(agent, CoverageAgent):
            agent.on_pose(msg.t_s, np.asarray(msg.body["pose"]))
        elif tag == sense_kind and not isinstance(agent, CoverageAgent):
            # the world applies this reply at its next step: answer at once.
            # The readings are stamped with world time as they leave the world,
            # so they are a clock beacon too (the own estimate is stamped with
            # it, and a frame must not be older than what it carries).
            if msg.src != "world":
                drops.count("sense_not_from_world")
                return None
            clock.beacon(msg.t_s, time.monotonic())
            reply = agent.answer(msg.t_s, msg.body)
            if reply is not None:
                cmd_pub.put(wire.encode(drive_kind, robot_id, msg.t_s, **reply))
        elif tag == "roster":
            if msg.src != "world":
                drops.count("roster_not_from_world")
                return None
            before = agent.node.slot
            agent.on_roster(msg.body["version"], slots_from_body(msg.body))
            if agent.node.slot != before:
                log(name, f"t={msg.t_s:.2f}s slot {agent.node.slot} of {cfg.n_slots}")
        elif tag == "ctl":
            b = msg.body
            if b["action"] == "remove" and b["robot"] == robot_id:
                return "removed from the world"
            agent.node.apply_ctl(b["action"], b["robot"], b["args"])
        elif tag == "clock":
            if not msg.body["running"]:
                return "world clock stopped"
            clock.beacon(msg.t_s, time.monotonic())
        return None

    def tick(t_s: float) -> None:
        out = agent.tick(t_s)
        if out.air is not None:
            air_pub.put(out.air)
        if out.waypoint_m is not None:
            cmd_pub.put(wire.encode("cmd", robot_id, t_s, waypoint=[float(v) for v in out.waypoint_m]))
        if out.telemetry is not None:
            tel_pub.put(wire.encode("telemetry", robot_id, t_s, values=out.telemetry, heard=out.heard))

    reason = "stopped"
    while not stop.is_set():
        mono = time.monotonic()
        est = clock.now(mono)
        # Sleep until the next wake, measured from the later of the estimate
        # and the last tick: when a beacon moves the estimate back, wait for
        # it to catch up instead of spinning.
        wake = None if est is None else agent.next_wake_s(max(est, now_s))
        timeout = 0.2 if wake is None else min(0.2, clock.wall_until(wake, mono))
        try:
            item = inbox.get(timeout=timeout) if timeout > 0 else inbox.get_nowait()
        except queue.Empty:
            item = None
        if item is not None:
            why = guard(handle, *item)
            if why is not None:
                reason = why
                break
        est = clock.now(time.monotonic())
        if est is None or est < now_s or est < agent.next_wake_s(est):
            continue
        now_s = est
        guard(tick, now_s)
    s = agent.node.stats
    log(name, f"exiting ({reason}): sent {s.frames_sent} frames, heard {s.frames_heard}, "
              f"missed {s.missed_slots} slots, dropped {dict(s.link_drops)} by link, {dict(drops.by_reason)} bad")
    event_pub.put(wire.encode("event", robot_id, now_s, action="exit", robot=robot_id, detail=reason))
    for sub in subs:
        sub.undeclare()
    token.undeclare()
    return 0


def main(argv: list[str] | None = None) -> int:
    p = process_parser("python -m camnet.agents.process")
    p.add_argument("--robot", required=True)
    p.add_argument("--controls", default="", help="a robot added at run time: the components it moves")
    p.add_argument("--joined", type=int, default=0, help="a robot added at run time: the roster version it joined at")
    a = p.parse_args(argv)
    cfg = load_config(a.config)
    stop = stop_event(death_signal=signal.SIGKILL)  # holds no data; may be frozen
    with open_client(a.endpoint, cfg.zenoh.lease_ms) as session:
        return run(cfg, session, a.robot, a.run_id, stop, controls=a.controls, joined=a.joined)


if __name__ == "__main__":
    raise SystemExit(main())
