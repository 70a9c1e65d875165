"""The world model: truth of every robot, the clock, own-pose sensing and the
coverage metric. Pure and seeded; the world-sim process and `camnet sim` both
step this same object.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt
from camnet.mesh.roster import Roster
from camnet.vehicle_links.frames import LocalFrame
from camnet.vehicle_links.status import VehicleStatus
from camnet.vehicle_links.vehicles import QuadVehicle, Vehicle
from camnet.world_sim.environment import Bump, Environment, Raster, SampledQ, sample_grid
from camnet.world_sim.kinematics import integrator_step, yaw_step

from camnet.config import Config, RobotCfg

FloatArray = npt.NDArray[np.float64]
ROSTER_RATE_HZ = 1.0  # the slot table is republished this often, and on every change


def environment_from_config(cfg: Config) -> Environment:
    e = cfg.world.environment
    raster = None
    if e.raster is not None:
        raster = Raster(values=np.asarray(e.raster.values, float), origin_m=e.raster.origin, cell_m=e.raster.cell_m)
    return Environment(
        polygons=tuple(np.asarray(p.vertices, float) for p in e.polygons),
        phi=tuple(p.phi for p in e.polygons),
        holes=tuple(tuple(np.asarray(h, float) for h in p.holes) for p in e.polygons),
        bumps=tuple(Bump(center_m=b.center, sigma_m=b.sigma_m, peak=b.peak) for b in e.bumps),
        raster=raster,
    )


@dataclass
class Body:
    """A camera's true state (x, y, z[, yaw]) [m, rad; world], its waypoint,
    and which components its vehicle can actuate (§IV-C)."""

    pos_m: FloatArray
    waypoint_m: FloatArray
    actuated: npt.NDArray[np.bool_]
    vehicle: Vehicle | None = None  # None: world_sim's integrator


def sim_vehicle(cfg: Config, robot: RobotCfg) -> Vehicle | None:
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
    cfg: Config
    rng: np.random.Generator
    vehicle_factory: Callable[[RobotCfg], Vehicle | None] | None = None  # default: `sim_vehicle`
    env: Environment = field(init=False)
    metrics_grid: SampledQ = field(init=False)
    bodies: dict[str, Body] = field(init=False)
    t_s: float = 0.0
    step_index: int = 0

    def __post_init__(self) -> None:
        self.env = environment_from_config(self.cfg)
        self.metrics_grid = sample_grid(self.env, self.cfg.world.metrics_grid_m)
        self.model = self.cfg.camera.model_()
        self.pan_tilt_limits = self.cfg.pan_tilt_limits_rad()
        self.bodies = {}
        self.roster = Roster.initial(self.cfg.roster, self.cfg.n_slots, hold_s=self.cfg.mesh.staleness_s)
        self.waiting: list[RobotCfg] = []  # adds waiting for a slot to come free
        self.departed: dict[str, Vehicle] = {}  # vehicles of removed robots (landing), by robot
        for r in self.cfg.robots:
            self._place(r)

    def _place(self, robot: RobotCfg) -> None:
        start = np.array(self.cfg.start_state(robot), float)
        make = self.vehicle_factory or (lambda r: sim_vehicle(self.cfg, r))
        self.bodies[robot.id] = Body(start, start.copy(), np.array(self.cfg.actuated_mask(robot)), make(robot))

    def add(self, robot: RobotCfg) -> int | None:
        """Bring a robot into the world at its start: its TDMA slot, or None
        when it waits for a slot that is coming free (see `admit_waiting`).
        Raises ValueError when it cannot join: a robot of that id is here,
        or every slot has an owner (mesh.slots)."""
        self.cfg.check_robot(robot)
        if robot.id in self.bodies or any(w.id == robot.id for w in self.waiting):
            raise ValueError(f"robot {robot.id!r} is already in the world")
        if len(self.roster.members) + len(self.waiting) >= self.roster.n_slots:
            raise ValueError(f"no free TDMA slot: all {self.roster.n_slots} have owners (raise mesh.slots)")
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

    def remove(self, robot: str) -> bool:
        """Take a robot out of the world; its slot comes free after the
        staleness bound."""
        self.roster.release(robot, self.t_s)
        body = self.bodies.pop(robot, None)
        self.waiting = [w for w in self.waiting if w.id != robot]
        if body is not None and body.vehicle is not None:
            body.vehicle.land()
            old = self.departed.pop(robot, None)
            if old is not None:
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

    def roster_due(self) -> bool:
        return self._crossed(ROSTER_RATE_HZ)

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

    def coverage_H(self) -> float:
        """H of (6) at the true states of the robots in the world."""
        states = np.array([b.pos_m for b in self.bodies.values()]).reshape(-1, self.model.state_dim)
        return self.model.cost(states, self.metrics_grid)
