"""The world-sim process: owns truth and the clock of a `camnet up` run.

Publishes the world clock every tick, own-pose measurements to each robot,
and truth plus H for the monitor; takes waypoints from the agents; executes
the config's [[events]] on its clock; sees agents join and leave through
their liveliness tokens (a robot whose process is gone leaves the world).
"""

from __future__ import annotations

import queue
import signal
import threading
import time

import numpy as np
import zenoh
from camnet.mesh import wire
from camnet.world_sim import stereo_process, tracking_process
from camnet.world_sim.world import World

from camnet.config import Config, EventCfg, RobotCfg, load_config
from camnet.proc import (
    Guard,
    log,
    open_client,
    process_parser,
    stop_event,
    subscribe_into,
    wait_for_team,
    watch_liveliness,
)
from camnet.proc import drain as drain_queue
from camnet.stereo_config import StereoConfig
from camnet.tracking_config import TrackingConfig
from camnet.zenoh_conf import Keys

NAME = "world"


def linked_vehicle_factory(cfg: Config, urls: dict[str, str]):  # type: ignore[no-untyped-def]
    """Vehicles for `camnet up`: a MAVLink adapter thread for each robot on a
    SITL endpoint (its URL from the launcher) or an external autopilot."""
    from camnet.vehicle_links.frames import LocalFrame
    from camnet.vehicle_links.mavlink_link import LinkSettings, MavlinkVehicle
    from camnet.vehicle_links.vehicles import LinkedVehicle

    def make(robot: RobotCfg) -> LinkedVehicle | None:
        v = robot.vehicle
        if v.kind == "integrator":
            return None
        url = urls.get(robot.id, "") if v.kind == "sitl" else v.url
        if not url:
            raise ValueError(f"robot {robot.id}: no URL for its {v.kind} vehicle")
        origin = cfg.origin_enu(robot)
        dim = cfg.camera.state_dim
        settings = LinkSettings(
            url=url, frame=LocalFrame(origin), takeoff_alt_m=cfg.start_state(robot)[2] - origin[2],
            sysid=v.sysid, flavor=v.flavor, setpoint_hz=v.setpoint_hz, heartbeat_timeout_s=v.heartbeat_timeout_s,
            ready_timeout_s=v.ready_timeout_s, on_failure=v.on_failure,
            signing_key=bytes.fromhex(v.signing_key) if v.signing_key else None,
            use_yaw=dim >= 4 and cfg.actuated_mask(robot)[3],
            start_enu=tuple(float(v) for v in cfg.start_state(robot)[:3]))
        link = MavlinkVehicle(robot.id, settings)
        link.start()
        log(NAME, f"{robot.id}: MAVLink vehicle at {url} (origin {origin} ENU, takeoff to "
                  f"{settings.takeoff_alt_m:.2f} m)")
        return LinkedVehicle(link)

    return make


def vehicle_body(st) -> dict:  # type: ignore[no-untyped-def, type-arg]
    """A VehicleStatus as the `vehicle` message carries it."""
    return {"phase": st.phase, "mode": st.mode, "armed": bool(st.armed),
            "hb_age_s": st.heartbeat_age_s if np.isfinite(st.heartbeat_age_s) else -1.0,
            "position": [] if st.position_enu is None else [float(v) for v in st.position_enu],
            "setpoint": [] if st.setpoint_enu is None else [float(v) for v in st.setpoint_enu],
            "error": st.error[:500], "battery_pct": float(st.battery_pct),
            "sensors_healthy": bool(st.sensors_healthy)}


def run(
    cfg: Config, session: zenoh.Session, run_id: str, stop: threading.Event, *, start_timeout_s: float = 30.0,
    vehicle_urls: dict[str, str] | None = None, vehicle_timeout_s: float = 120.0,
) -> int:
    keys = Keys(run_id)
    inbox: queue.Queue[tuple[str, str, bytes]] = queue.Queue()
    world = World(cfg, np.random.default_rng([cfg.run.seed, 0]),
                  vehicle_factory=linked_vehicle_factory(cfg, vehicle_urls or {}))
    try:
        return _run(cfg, session, keys, inbox, world, stop, start_timeout_s, vehicle_timeout_s)
    finally:
        world.close()


def _run(cfg, session, keys, inbox, world, stop, start_timeout_s, vehicle_timeout_s) -> int:  # type: ignore[no-untyped-def]
    drops = wire.DropCounter()
    pub = {name: session.declare_publisher(k) for name, k in
           [("clock", keys.clock), ("world", keys.world), ("event", keys.event), ("ctl", keys.ctl),
            ("roster", keys.roster), ("vehicle", keys.vehicle)]}
    sense: dict[str, zenoh.Publisher] = {}
    roster_sent = -1

    def publish_roster(force: bool = False) -> None:
        """The slot table: on every change, and periodically (`force`) so a
        node that missed one, or joined late, catches up."""
        nonlocal roster_sent
        if force or world.roster.version != roster_sent:
            roster_sent = world.roster.version
            pub["roster"].put(wire.encode("roster", NAME, world.t_s, **world.roster.body()))
    token = session.liveliness().declare_token(keys.alive("world"))
    subs = [
        subscribe_into(session, keys.cmd_all, inbox, "cmd"),
        subscribe_into(session, keys.ctl, inbox, "ctl"),
        watch_liveliness(session, keys.alive_all, inbox),
    ]

    def event(action: str, robot: str = "", detail: str = "") -> None:
        pub["event"].put(wire.encode("event", NAME, world.t_s, action=action, robot=robot, detail=detail))

    def leave(robot: str, why: str) -> None:
        if any(w.id == robot for w in world.waiting):
            event("refused", robot, f"{why} while waiting for a TDMA slot")
        if world.remove(robot):
            event("left", robot, why)
            log(NAME, f"t={world.t_s:.2f}s {robot} left the world ({why})")
            publish_roster()

    def joined(robot: RobotCfg, slot: int) -> None:
        at = ", ".join(f"{v:.2f}" for v in world.bodies[robot.id].pos_m[:3])
        event("added", robot.id, f"slot {slot} at ({at})")
        log(NAME, f"t={world.t_s:.2f}s {robot.id} joined in slot {slot} at ({at})")
        publish_roster()

    def add(robot_id: str, args: list[str]) -> None:
        try:
            robot = cfg.added_robot(robot_id, args)
            slot = world.add(robot)
        except ValueError as err:
            event("refused", robot_id, str(err))
            log(NAME, f"t={world.t_s:.2f}s add {robot_id} refused: {err}")
            return
        if slot is None:
            event("waiting", robot_id, "for a TDMA slot to come free")
        else:
            joined(robot, slot)

    def watch_vehicles(seen: dict[str, tuple[str, str, bool]]) -> None:
        """Events when a vehicle's phase, mode or armed state changes; a
        vehicle lost or failed takes its robot out of the world."""
        present = world.vehicle_status()
        for key, rid, st in [(r, r, s) for r, s in present.items()] + [
                (f"{r} (left)", r, s) for r, s in world.departed_status().items()]:
            now = (st.phase, st.mode, st.armed)
            if seen.get(key) != now:
                seen[key] = now
                detail = f"{st.phase}, {st.mode}, {'armed' if st.armed else 'disarmed'}"
                event("vehicle", rid, detail + (f": {st.error}" if st.error else ""))
                log(NAME, f"t={world.t_s:.2f}s {rid} vehicle {detail}" + (f": {st.error}" if st.error else ""))
            if (st.phase in ("lost", "failed") or st.failed) and rid in present:
                leave(rid, f"vehicle {st.phase}: {st.error}")

    guard = Guard(NAME, drops)
    alive_agents: set[str] = set()
    monitor_up = False

    def handle(tag: str, key: str, data: bytes) -> None:
        nonlocal monitor_up
        if tag == "alive":
            role, name, incarnation = Keys.parse_alive(key)
            if role == "agent":
                if data == b"+":
                    alive_agents.add(name)
                    publish_roster(force=True)  # a joining agent learns its slot at once
                else:
                    alive_agents.discard(name)
                    # only the process of the robot's current incarnation can take it out
                    if world.roster.joined_of(name) in (None, incarnation):
                        leave(name, "lost")
            elif role == "monitor":
                monitor_up = data == b"+"
            return
        msg = wire.decode(data, drops, expect=tag)
        if msg is None:
            return
        if tag == "cmd" and msg.src in world.bodies and key.rsplit("/", 1)[-1] == msg.src:
            world.set_waypoint(msg.src, np.asarray(msg.body["waypoint"]))
        elif tag == "ctl" and msg.body["action"] == "remove" and msg.src != "scenario":
            leave(msg.body["robot"], "removed")  # the world's own [[events]] remove is done in `execute`
        elif tag == "ctl" and msg.body["action"] == "add" and msg.src != "scenario":
            add(msg.body["robot"], msg.body["args"])  # the world's own [[events]] add is done in `execute`

    def drain() -> None:
        drain_queue(inbox, guard, handle)

    wait_for_team(NAME, cfg.roster, alive_agents, lambda: monitor_up, drain, stop, start_timeout_s)
    # Vehicles take off to their starts before the clock runs.
    deadline = time.monotonic() + vehicle_timeout_s
    last_note, seen = 0.0, {}
    while not stop.is_set() and time.monotonic() < deadline:
        drain()
        status = world.vehicle_status()
        phases = {rid: st.phase for rid, st in status.items()}
        watch_vehicles(seen)
        if all(st.phase in ("flying", "failed", "lost", "landing", "landed") or st.failed for st in status.values()):
            break
        if time.monotonic() - last_note > 5.0:
            last_note = time.monotonic()
            log(NAME, "waiting for vehicles: " + ", ".join(f"{r} {p}" for r, p in sorted(phases.items())))
        time.sleep(0.1)
    watch_vehicles(seen)
    event("start", "", f"seed {cfg.run.seed}, {len(cfg.roster)} robots, time x{cfg.run.time_scale}")
    log(NAME, f"clock started: {cfg.run.duration_s:.0f} s of world time at x{cfg.run.time_scale}")

    pending = sorted(cfg.events, key=lambda e: e.t_s)
    n_steps = int(round(cfg.run.duration_s / cfg.world.dt_s))
    wall0 = time.monotonic()
    overruns = 0
    for _ in range(n_steps + 1):
        if stop.is_set():
            break
        lag = wall0 + world.t_s / cfg.run.time_scale - time.monotonic()
        if lag > 0:
            stop.wait(lag)
        elif lag < -cfg.world.dt_s / cfg.run.time_scale:
            # Late by more than a tick: let world time slip against the wall
            # rather than catch up in a burst of ticks, which would jump every
            # agent's clock over its TDMA slot.
            overruns += 1
            wall0 -= lag
        drain()
        while pending and pending[0].t_s <= world.t_s + 1e-9:
            execute(pending.pop(0), world, pub["ctl"], leave, add)
        for robot, slot in world.admit_waiting():
            joined(robot, slot)
        t = world.t_s
        publish_roster(force=world.roster_due())
        if world.pose_due():
            for rid in world.present:
                if rid not in sense:
                    sense[rid] = session.declare_publisher(keys.sense(rid))
                sense[rid].put(wire.encode("sense", NAME, t, pose=[float(v) for v in world.sense_pose(rid)]))
        pub["clock"].put(wire.encode("clock", NAME, t, running=True))
        watch_vehicles(seen)
        if world.metrics_due():
            vehicles = world.vehicle_status()
            if vehicles:
                pub["vehicle"].put(wire.encode("vehicle", NAME, t, vehicles={r: vehicle_body(st)
                                                                          for r, st in vehicles.items()}))
            robots = {rid: [float(v) for v in p] for rid, p in world.truth().items()}
            metrics = {"H": world.coverage_H(), "n_robots": float(len(robots)), "overruns": float(overruns)}
            pub["world"].put(wire.encode("world", NAME, t, robots=robots, metrics=metrics))
        world.step()
    pub["clock"].put(wire.encode("clock", NAME, world.t_s, running=False))
    event("end", "", f"{time.monotonic() - wall0:.1f} s wall, {overruns} overruns, {drops.total} bad messages")
    log(NAME, f"clock stopped at t={world.t_s:.2f}s ({overruns} ticks late, {dict(drops.by_reason)} dropped)")
    time.sleep(0.2)  # let the last messages leave before the session closes
    for s in subs:
        s.undeclare()
    token.undeclare()
    return 0


def execute(ev: EventCfg, world: World, ctl: zenoh.Publisher, leave, add) -> None:  # type: ignore[no-untyped-def]
    """A scripted event at its time: the world acts on removals and adds
    itself; the launcher acts on kill/freeze, the agents on link changes
    (via ctl)."""
    ctl.put(wire.encode("ctl", "scenario", world.t_s, action=ev.action, robot=ev.robot, args=ev.ctl_args()))
    if ev.action == "remove":
        leave(ev.robot, "removed")
    elif ev.action == "add":
        add(ev.robot, ev.ctl_args())


def main(argv: list[str] | None = None) -> int:
    p = process_parser("python -m camnet.world_sim.process")
    p.add_argument("--vehicle-url", action="append", default=[], metavar="ROBOT=URL",
                   help="where the SITL endpoint of ROBOT listens (camnet up passes these)")
    a = p.parse_args(argv)
    cfg = load_config(a.config)
    urls = dict(pair.split("=", 1) for pair in a.vehicle_url)
    stop = stop_event(death_signal=signal.SIGKILL)  # holds no data; may be frozen
    with open_client(a.endpoint, cfg.zenoh.lease_ms) as session:
        if isinstance(cfg, TrackingConfig):
            return tracking_process.run(cfg, session, a.run_id, stop)
        if isinstance(cfg, StereoConfig):
            return stereo_process.run(cfg, session, a.run_id, stop)
        return run(cfg, session, a.run_id, stop, vehicle_urls=urls)


if __name__ == "__main__":
    raise SystemExit(main())
