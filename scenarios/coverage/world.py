"""The coverage scenario's world: the truth of every camera, own-pose
sensing and the coverage metric H (`World`: pure and seeded), and the world
side the runtime drives (`CoverageWorld`, clock mode), in the world process
of `camnet up` and in `camnet sim` alike.

Each tick (world time t): robots waiting for a TDMA slot that came free are
admitted; at the pose rate every robot gets its own pose (`sense`), at the
metrics rate the monitor gets the truth and H (`world`) and the MAVLink
vehicles' status (`vehicle`); then every camera moves toward the waypoint
it last sent (`cmd`) by world_sim's integrator or through its vehicle.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from concurrent.futures import Future, ThreadPoolExecutor, wait
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from camnet.agents.coverage.environment import Environment, SampledQ, sample_grid
from camnet.mesh.roster import Roster
from camnet.runtime.proc import log
from camnet.runtime.sides import Notice, Observation, WorldBase
from camnet.scenarios.coverage.config import CoverageConfig, RobotCfg
from camnet.vehicle_links.frames import LocalFrame
from camnet.vehicle_links.status import VehicleStatus
from camnet.vehicle_links.vehicles import QuadVehicle, Vehicle
from camnet.world_sim.kinematics import integrator_step, yaw_step

FloatArray = npt.NDArray[np.float64]


@dataclass
class Body:
    """A camera's true state (x, y, z[, yaw]) [m, rad; world], its waypoint,
    and which components its vehicle can actuate (§IV-C)."""

    pos_m: FloatArray
    waypoint_m: FloatArray
    actuated: npt.NDArray[np.bool_]
    vehicle: Vehicle | None = None  # None: world_sim's integrator


def sim_vehicle(cfg: CoverageConfig, robot: RobotCfg) -> Vehicle | None:
    """The vehicle of a robot in `camnet sim`: the integrator (None), or the
    SITL quadrotor's dynamics in process. An external autopilot cannot be
    flown in virtual time."""
    kind = robot.vehicle.kind
    if kind == "integrator":
        return None
    if kind == "sitl":
        start = np.array(cfg.start_state(robot), float)
        v = QuadVehicle.hovering(start[:3], LocalFrame(cfg.origin_enu(robot)), max_speed_mps=cfg.vehicle.max_speed_mps)
        if len(start) >= 4:
            v.ap.yaw = LocalFrame.yaw_to_ned(float(start[3]))
        return v
    raise ValueError(f"robot {robot.id} flies an external MAVLink vehicle (vehicle.kind = 'mavlink'): "
                     "`camnet sim` runs in virtual time and cannot fly it; use `camnet up`")


@dataclass
class World:
    cfg: CoverageConfig
    rng: np.random.Generator
    vehicle_factory: Callable[[RobotCfg], Vehicle | None] | None = None  # default: `sim_vehicle`
    env: Environment = field(init=False)
    metrics_grid: SampledQ = field(init=False)
    bodies: dict[str, Body] = field(init=False)
    t_s: float = 0.0
    step_index: int = 0

    def __post_init__(self) -> None:
        self.env = self.cfg.environment()
        self.metrics_grid = sample_grid(self.env, self.cfg.world.metrics_grid_m)
        self.model = self.cfg.camera.model_()
        self.pan_tilt_limits = self.cfg.pan_tilt_limits_rad()
        self.bodies = {}
        self.roster = Roster.initial(self.cfg.roster, self.cfg.n_slots, hold_s=self.cfg.mesh.staleness_s)
        self.waiting: list[RobotCfg] = []  # adds waiting for a slot to come free
        self.departed: dict[str, Vehicle] = {}  # vehicles of removed robots (landing), by robot
        self.robot_cfgs: dict[str, RobotCfg] = {}  # every robot that has been in the world, by id
        for r in self.cfg.robots:
            self._place(r)

    def _place(self, robot: RobotCfg) -> None:
        start = np.array(self.cfg.start_state(robot), float)
        make = self.vehicle_factory or (lambda r: sim_vehicle(self.cfg, r))
        self.bodies[robot.id] = Body(start, start.copy(), np.array(self.cfg.actuated_mask(robot)), make(robot))
        self.robot_cfgs[robot.id] = robot

    def rejoin(self, robot_id: str) -> int | None:
        """Take back a robot whose vehicle was lost and is back in the air
        (phase `rejoining`): its TDMA slot (None while the one coming free
        is held: asked again later), a body where the vehicle now is, the
        same vehicle. Raises ValueError when every slot has an owner."""
        vehicle = self.departed.get(robot_id)
        st = None if vehicle is None else vehicle.status()
        if vehicle is None or st is None or st.phase != "rejoining" or st.position_enu is None:
            return None
        if robot_id in self.bodies or any(w.id == robot_id for w in self.waiting):
            raise ValueError(f"a robot {robot_id!r} has joined since")
        robot = self.robot_cfgs[robot_id]
        self._check_a_slot_can_come_free()
        if self.roster.free_slot(self.t_s) is None or not vehicle.rejoined():
            return None  # the slot is still held (asked again later), or the vehicle is landing after all
        slot = self.roster.assign(robot_id, self.t_s, ",".join(robot.controls or []))
        assert slot is not None  # free_slot said so, in this same thread
        pos = np.array(self.cfg.start_state(robot), float)
        pos[:3] = st.position_enu
        if len(pos) >= 4 and st.yaw_enu is not None:
            pos[3] = st.yaw_enu
        self.bodies[robot_id] = Body(pos, pos.copy(), np.array(self.cfg.actuated_mask(robot)), vehicle)
        del self.departed[robot_id]
        return slot

    def add(self, robot: RobotCfg) -> int | None:
        """Bring a robot into the world at its start: its TDMA slot, or None
        when it waits for a slot that is coming free (see `admit_waiting`).
        Raises ValueError when it cannot join: a robot of that id is here,
        or every slot has an owner (mesh.slots)."""
        self.cfg.check_robot(robot)
        if robot.id in self.bodies or any(w.id == robot.id for w in self.waiting):
            raise ValueError(f"robot {robot.id!r} is already in the world")
        self._check_a_slot_can_come_free()
        slot = self.roster.assign(robot.id, self.t_s, ",".join(robot.controls or []))
        if slot is None:
            self.waiting.append(robot)
            return None
        try:
            self._place(robot)
        except ValueError:
            self.roster.release(robot.id, self.t_s)
            raise
        return slot

    def _check_a_slot_can_come_free(self) -> None:
        """Raise ValueError when every slot has an owner, or one waiting for it."""
        if len(self.roster.members) + len(self.waiting) >= self.roster.n_slots:
            raise ValueError(f"no free TDMA slot: all {self.roster.n_slots} have owners (start the run with "
                             f"--set mesh.slots={self.roster.n_slots + 1} or more to leave room for joins)")

    def admit_waiting(self) -> list[tuple[RobotCfg, int]]:
        """Robots that were waiting and now have a slot."""
        admitted = []
        while self.waiting:
            slot = self.roster.assign(self.waiting[0].id, self.t_s, ",".join(self.waiting[0].controls or []))
            if slot is None:
                break
            robot = self.waiting.pop(0)
            try:
                self._place(robot)
            except ValueError:
                self.roster.release(robot.id, self.t_s)
                continue
            admitted.append((robot, slot))
        return admitted

    @property
    def present(self) -> list[str]:
        return list(self.bodies)

    def set_waypoint(self, robot: str, waypoint_m: FloatArray) -> bool:
        body = self.bodies.get(robot)
        if body is None or not np.all(np.isfinite(waypoint_m)):
            return False
        wp = np.asarray(waypoint_m, float)
        if len(wp) < self.model.state_dim:
            return False
        # A component the vehicle cannot actuate stays where it is.
        body.waypoint_m = np.where(body.actuated, wp[: self.model.state_dim], body.pos_m)
        return True

    def remove(self, robot: str, *, for_loss: bool = False) -> bool:
        """Take a robot out of the world (`for_loss`: because its vehicle is
        lost); its slot comes free after the staleness bound."""
        self.roster.release(robot, self.t_s)
        body = self.bodies.pop(robot, None)
        self.waiting = [w for w in self.waiting if w.id != robot]
        if body is not None and body.vehicle is not None:
            body.vehicle.land(for_loss=for_loss)
            old = self.departed.pop(robot, None)
            if old is not None:  # an earlier vehicle of the same id: landed, or told to, before its link goes
                old.land()
                old.close()
            self.departed[robot] = body.vehicle  # its link lands it; closed with the world
        return body is not None

    def vehicle_status(self) -> dict[str, VehicleStatus]:
        """The MAVLink (or in-process SITL) vehicles flying robots now."""
        out = {}
        for rid, b in self.bodies.items():
            if b.vehicle is not None:
                st = b.vehicle.status()
                if st is not None:
                    out[rid] = st
        return out

    def departed_status(self) -> dict[str, VehicleStatus]:
        """Vehicles of robots that left the world (landing, or landed)."""
        out = {}
        for rid, v in self.departed.items():
            st = v.status()
            if st is not None:
                out[rid] = st
        return out

    def close(self, land_wait_s: float = 1.0) -> None:
        """Land what still flies (waiting at most `land_wait_s` for the
        vehicles to acknowledge) and let the vehicle links go."""
        vehicles = [b.vehicle for b in self.bodies.values() if b.vehicle is not None] + list(self.departed.values())
        for v in vehicles:
            v.land()
        deadline = time.monotonic() + land_wait_s
        while time.monotonic() < deadline and not all(v.landing_confirmed() for v in vehicles):
            time.sleep(0.02)
        for v in vehicles:
            v.close()

    def step(self) -> None:
        """Advance truth by one world tick dt_s."""
        dt = self.cfg.world.dt_s
        v = self.cfg.vehicle
        for body in self.bodies.values():
            if body.vehicle is not None:
                self._fly(body, dt)
                continue
            body.pos_m[:3] = integrator_step(body.pos_m[:3], body.waypoint_m[:3], max_speed_mps=v.max_speed_mps,
                                             dt_s=dt)
            if self.model.state_dim >= 4:
                body.pos_m[3] = yaw_step(body.pos_m[3], body.waypoint_m[3], max_rate_rps=v.max_yaw_rate_rps,
                                         dt_s=dt)
            if self.model.state_dim == 6:
                self._gimbal(body, dt)
        self.step_index += 1
        self.t_s = self.step_index * dt

    def _gimbal(self, body: Body, dt: float) -> None:
        """Pan and tilt: rate limited, inside P."""
        reach = self.cfg.vehicle.max_yaw_rate_rps * dt
        for k, limit in ((4, self.pan_tilt_limits[0]), (5, self.pan_tilt_limits[1])):
            target = min(max(body.waypoint_m[k], -limit), limit)
            body.pos_m[k] += min(max(target - body.pos_m[k], -reach), reach)

    def _fly(self, body: Body, dt: float) -> None:
        """A robot on a vehicle: the waypoint goes to it, its pose comes back
        as the truth (held while the vehicle reports none)."""
        assert body.vehicle is not None
        dim = self.model.state_dim
        yaw = float(body.waypoint_m[3]) if dim >= 4 and body.actuated[3] else None
        body.vehicle.command(body.waypoint_m[:3], yaw)
        body.vehicle.step(dt)
        pose = body.vehicle.pose()
        if pose is not None:
            body.pos_m[:3] = pose[0]
            if dim >= 4:
                body.pos_m[3] = pose[1]
        if dim == 6:
            self._gimbal(body, dt)

    def _crossed(self, rate_hz: float) -> bool:
        """True on the tick where a rate_hz schedule (keyed to t = 0) fires."""
        dt = self.cfg.world.dt_s
        k_now = math.floor(self.t_s * rate_hz + 1e-9)
        k_prev = math.floor((self.t_s - dt) * rate_hz + 1e-9)
        return self.step_index == 0 or k_now > k_prev

    def pose_due(self) -> bool:
        return self._crossed(self.cfg.world.pose_rate_hz)

    def metrics_due(self) -> bool:
        return self._crossed(self.cfg.world.metrics_rate_hz)

    def sense_pose(self, robot: str) -> FloatArray:
        """Own-pose measurement: truth plus N(0, pose_noise^2) per position axis
        [m] (yaw, where there is one, is measured exactly)."""
        noise = np.zeros(self.model.state_dim)
        noise[:3] = self.cfg.world.pose_noise_m * self.rng.standard_normal(3)
        return self.bodies[robot].pos_m + noise

    def truth(self) -> dict[str, FloatArray]:
        return {rid: b.pos_m.copy() for rid, b in self.bodies.items()}

    def states(self) -> FloatArray:
        """The true states of the robots in the world, (n, state_dim)."""
        return np.array([b.pos_m for b in self.bodies.values()]).reshape(-1, self.model.state_dim)

    def coverage_H(self, states: FloatArray | None = None) -> float:
        """H of (6) at the true states of the robots in the world (or at `states`, a snapshot of them)."""
        return self.model.cost(self.states() if states is None else states, self.metrics_grid)


def vehicle_body(st: VehicleStatus) -> dict[str, Any]:
    """A VehicleStatus as the `vehicle` message carries it."""
    return {"phase": st.phase, "mode": st.mode, "armed": bool(st.armed),
            "hb_age_s": st.heartbeat_age_s if np.isfinite(st.heartbeat_age_s) else -1.0,
            "position": [] if st.position_enu is None else [float(v) for v in st.position_enu],
            "setpoint": [] if st.setpoint_enu is None else [float(v) for v in st.setpoint_enu],
            "error": st.error[:500], "battery_pct": float(st.battery_pct),
            "sensors_healthy": bool(st.sensors_healthy)}


def linked_vehicle_factory(cfg: CoverageConfig, urls: Mapping[str, str]) -> Callable[[RobotCfg], Vehicle | None]:
    """Vehicles for `camnet up`: a MAVLink adapter thread for each robot on a
    SITL endpoint (its URL from the launcher) or an external autopilot."""
    from camnet.vehicle_links.mavlink_link import LinkSettings, MavlinkVehicle
    from camnet.vehicle_links.vehicles import LinkedVehicle

    def make(robot: RobotCfg) -> Vehicle | None:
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
            ready_timeout_s=v.ready_timeout_s, on_failure=v.on_failure, gcs_failsafe=v.gcs_failsafe,
            on_recovery=v.on_recovery,
            signing_key=bytes.fromhex(v.signing_key) if v.signing_key else None, speed_mps=cfg.vehicle.max_speed_mps,
            use_yaw=dim >= 4 and cfg.actuated_mask(robot)[3],
            start_enu=tuple(float(v) for v in cfg.start_state(robot)[:3]))
        link = MavlinkVehicle(robot.id, settings)
        link.start()
        log("world", f"{robot.id}: MAVLink vehicle at {url} (origin {origin} ENU, takeoff to "
                     f"{settings.takeoff_alt_m:.2f} m)")
        return LinkedVehicle(link)

    return make


SETTLED = ("flying", "failed", "lost", "landing", "landed")  # vehicle phases the clock need not wait for


class CoverageWorld(WorldBase):
    """The world side of a coverage run (clock mode): `World` plus the
    messages, the joins and the vehicles' watch."""

    mode = "clock"

    def __init__(self, cfg: CoverageConfig, *, vehicle_factory: Callable[[RobotCfg], Vehicle | None] | None = None,
                 metrics_thread: bool = False) -> None:
        """`metrics_thread` (a live world): H is computed on a thread of its own, off the tick path, and the
        world message goes out when it is done, with the time of the states it scores (at 100 robots H on
        the 2 cm grid took a tick's worth of time and more)."""
        self.cfg = cfg
        self.metrics = ThreadPoolExecutor(1, thread_name_prefix="metrics") if metrics_thread else None
        self._scoring: tuple[float, dict[str, list[float]], Future[float]] | None = None
        self.world = World(cfg, np.random.default_rng([cfg.run.seed, 0]), vehicle_factory=vehicle_factory)
        self.dt_s = cfg.world.dt_s
        self.ticks = int(round(cfg.run.duration_s / cfg.world.dt_s)) + 1  # t = 0 to the duration, both ends
        self.roster = self.world.roster
        self.seen: dict[str, tuple[str, str, bool]] = {}  # vehicle -> (phase, mode, armed) last reported
        self.lost: set[str] = set()  # robots leaving because their vehicle is lost (a rejoin may bring them back)
        self.left_at: dict[str, tuple[RobotCfg, FloatArray]] = {}  # robots that left: their config, last state

    @property
    def t_s(self) -> float:
        return self.world.t_s

    @property
    def robots(self) -> list[str]:
        return self.world.present

    @property
    def joining(self) -> list[str]:
        return [w.id for w in self.world.waiting]

    def _rejoined(self, robot: str) -> Notice:
        at = ", ".join(f"{v:.2f}" for v in self.world.bodies[robot].pos_m[:3])
        slot = self.roster.slot_of(robot)
        return Notice("added", robot, f"slot {slot} at ({at}): its vehicle is back")

    def _joined(self, robot: RobotCfg, slot: int) -> Notice:
        at = ", ".join(f"{v:.2f}" for v in self.world.bodies[robot.id].pos_m[:3])
        return Notice("added", robot.id, f"slot {slot} at ({at})")

    def observe(self) -> Observation:
        w = self.world
        obs = Observation(w.t_s, notices=[self._joined(robot, slot) for robot, slot in w.admit_waiting()])
        if w.pose_due():
            obs.senses = {rid: {"pose": [float(v) for v in w.sense_pose(rid)]} for rid in w.present}
        last = w.t_s >= self.cfg.run.duration_s - self.dt_s / 2  # the run's last H is never left undone
        if w.metrics_due():
            vehicles = w.vehicle_status()
            if vehicles:
                obs.vehicles = {r: vehicle_body(st) for r, st in vehicles.items()}
            robots = {rid: [float(v) for v in p] for rid, p in w.truth().items()}
            if self.metrics is None or last:
                obs.world = {"robots": robots, "metrics": {"H": w.coverage_H(), "n_robots": float(len(robots))}}
                self._scoring = None  # a newer H than the one in hand
            elif self._scoring is None:  # one in hand at a time: a metrics tick while it runs is left out
                self._scoring = (w.t_s, robots, self.metrics.submit(w.coverage_H, w.states()))
        if self._scoring is not None and obs.world is None and (last or self._scoring[2].done()):
            wait(self._scoring[2:], timeout=10.0)  # the run's last: never left undone
            t_s, robots, scored = self._scoring
            self._scoring = None
            obs.world = {"robots": robots, "metrics": {"H": scored.result(), "n_robots": float(len(robots))}}
            obs.world_t_s = t_s
        return obs

    def advance(self) -> Observation:
        self.world.step()
        return Observation(self.world.t_s)

    def on_reply(self, robot: str, body: Mapping[str, Any]) -> None:
        """A waypoint (`cmd`) from a robot in the world."""
        if robot in self.world.bodies:
            self.world.set_waypoint(robot, np.asarray(body["waypoint"]))

    def remove(self, robot: str, why: str) -> list[Notice]:
        out = []
        if any(w.id == robot for w in self.world.waiting):
            out.append(Notice("refused", robot, f"{why} while waiting for a TDMA slot"))
        body = self.world.bodies.get(robot)
        if body is not None:
            self.left_at[robot] = (self.world.robot_cfgs[robot], body.pos_m.copy())
        if self.world.remove(robot, for_loss=robot in self.lost):
            out.append(Notice("left", robot, why))
        self.lost.discard(robot)
        return out

    def add(self, robot: str, args: list[str]) -> list[Notice]:
        try:
            cfg = self.cfg.added_robot(robot, args)
            slot = self.world.add(cfg)
        except ValueError as err:
            return [Notice("refused", robot, str(err))]
        if slot is None:
            return [Notice("waiting", robot, "for a TDMA slot to come free")]
        return [self._joined(cfg, slot)]

    def readmit(self, robot: str) -> list[Notice]:
        """A robot taken out as lost, back where it was when it left, moving
        what it moved; not one with a vehicle (landed when it left, or
        brought back by its own rejoin)."""
        if robot not in self.left_at or robot in self.world.bodies:
            return [Notice("refused", robot, "its agent is heard again, but it is in the world or never left it")]
        cfg, pos = self.left_at[robot]
        if cfg.vehicle.kind != "integrator":
            return [Notice("refused", robot, "its agent is heard again, but its vehicle was landed as it left")]
        args = ["at=" + ",".join(f"{v:.6f}" for v in pos)] + (
            [f"controls={','.join(cfg.controls)}"] if cfg.controls else [])
        out = self.add(robot, args)
        return [Notice(n.action, n.robot, n.detail + (": its agent is heard again" if n.action == "added" else ""))
                for n in out]

    def watch(self) -> tuple[list[Notice], list[tuple[str, str]]]:
        """A `vehicle` notice when a vehicle's phase, mode or armed state
        changes; a vehicle lost or failed takes its robot out of the world,
        and one lost that is back (`rejoining`, vehicle.on_recovery =
        "rejoin") brings its robot back in where it is."""
        notices = []
        for rid, st in self.world.departed_status().items():
            if st.phase != "rejoining":
                continue
            try:
                if self.world.rejoin(rid) is not None:
                    notices.append(self._rejoined(rid))
            except ValueError as err:
                self.world.departed[rid].land()
                notices.append(Notice("refused", rid, f"its vehicle is back, but {err}: landing it"))
        present = self.world.vehicle_status()
        leaving = []
        for key, rid, st in [(r, r, s) for r, s in present.items()] + [
                (f"{r} (left)", r, s) for r, s in self.world.departed_status().items()]:
            now = (st.phase, st.mode, st.armed)
            if self.seen.get(key) != now:
                self.seen[key] = now
                detail = f"{st.phase}, {st.mode}, {'armed' if st.armed else 'disarmed'}"
                notices.append(Notice("vehicle", rid, detail + (f": {st.error}" if st.error else "")))
            if (st.phase in ("lost", "failed") or st.failed) and rid in present:
                leaving.append((rid, f"vehicle {st.phase}: {st.error}"))
                if st.phase == "lost":
                    self.lost.add(rid)
        return notices, leaving

    def _pending(self) -> dict[str, VehicleStatus]:
        """Vehicles still on their way to their starts (not flying, not given up)."""
        return {r: st for r, st in sorted(self.world.vehicle_status().items())
                if st.phase not in SETTLED and not st.failed}

    def ready(self) -> tuple[bool, str]:
        """Vehicles take off to their starts before the clock runs."""
        if not self._pending():
            return True, ""
        status = self.world.vehicle_status()
        return False, "waiting for vehicles: " + ", ".join(f"{r} {st.phase}" for r, st in sorted(status.items()))

    def ready_bound_s(self) -> float:
        """The longest any vehicle's sequence may take (each derived from its
        per-phase timeouts and the distance to its start)."""
        bounds = [b.vehicle.ready_bound_s() for b in self.world.bodies.values() if b.vehicle is not None]
        return max(bounds, default=0.0)

    def unready(self) -> list[tuple[str, str]]:
        """Robots whose vehicles do not fly yet (robot, why): taken out
        (and their vehicles landed) when the wait is over."""
        bound = self.ready_bound_s()
        return [(r, f"vehicle not flying after {bound:.0f} s (still {st.phase})") for r, st in self._pending().items()]

    def close(self) -> None:
        if self.metrics is not None:
            self.metrics.shutdown(wait=False, cancel_futures=True)
        self.world.close()
