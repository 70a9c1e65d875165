"""The coverage scenario's config (Schwager et al.): `scenario = "coverage"`,
the default when a file names none.

[world] holds the environment Q and phi and the world clock, [camera] the
optics of (3) and the FoV model (circular (2), rectangular (14) or pan/tilt
(18)-(27)), [controller] the gains of (10), [vehicle] the team's speed
limits, [[robots]] each camera's start, the components it controls and its
ties (§IV-C), and what flies it (vehicle_links); [team] generates robots in
a grid, a line or at random in a box.
"""

from __future__ import annotations

import math
from functools import cached_property
from typing import Literal

import numpy as np
from pydantic import Field, ValidationError, model_validator

from camnet.agents.coverage.circular import CircularCamera
from camnet.agents.coverage.environment import Bump, Environment, Raster
from camnet.agents.coverage.models import CoverageModel
from camnet.agents.coverage.rectangular import RectCamera
from camnet.agents.coverage.sixdof import PanTiltCamera
from camnet.runtime.config import ROBOT_ID, EventCfg, MeshCfg, RunCfg, SecurityCfg, Strict, Team, ZenohCfg

MAX_GRID_POINTS = 4e6  # a sampling grid over Q of more points than this is a typo, and would not fit a process


class PolygonCfg(Strict):
    vertices: list[tuple[float, float]] = Field(min_length=3)
    holes: list[list[tuple[float, float]]] = []
    phi: float = Field(1.0, gt=0)


class BumpCfg(Strict):
    center: tuple[float, float]
    sigma_m: float = Field(gt=0)
    peak: float = Field(gt=0)


class RasterCfg(Strict):
    """Importance added cell by cell: values[row][col], row 0 at origin's y."""

    values: list[list[float]] = Field(min_length=1)
    origin: tuple[float, float] = (0.0, 0.0)
    cell_m: float = Field(gt=0)

    @model_validator(mode="after")
    def _rect(self) -> RasterCfg:
        if len({len(r) for r in self.values}) != 1 or not self.values[0]:
            raise ValueError("raster.values must be a rectangular, non-empty table")
        if any(v < 0 or not math.isfinite(v) for r in self.values for v in r):
            raise ValueError("raster.values must be finite and >= 0")
        return self


class EnvironmentCfg(Strict):
    """Q and phi(q): each polygon's constant phi, plus Gaussian bumps and a raster."""

    polygons: list[PolygonCfg] = Field(min_length=1)
    bumps: list[BumpCfg] = []
    raster: RasterCfg | None = None


class WorldCfg(Strict):
    dt_s: float = Field(0.05, ge=1e-3, le=1.0, description="the world's tick [s]; from 1 ms (each tick is a "
                                                             "step of every body and a wake-up of the world)")
    pose_rate_hz: float = Field(4.0, gt=0, le=1000.0)
    pose_noise_m: float = Field(0.0, ge=0)
    metrics_rate_hz: float = Field(2.0, gt=0, le=100.0, description="how often H is computed and recorded [Hz]")
    metrics_grid_m: float = Field(0.02, gt=0, description="quadrature spacing for the reported H")
    environment: EnvironmentCfg


class CameraCfg(Strict):
    """A downward-facing camera: circular FoV (2) with half angle theta, or
    rectangular FoV (14) with half angles (theta_1, theta_2) and yaw; optics
    of (3) and the prior w of (5)."""

    model: Literal["circular", "rectangular", "pantilt"] = "circular"
    a: float = Field(gt=0)
    b_m: float = Field(gt=0)
    half_angle_deg: float | None = Field(None, gt=0, lt=90, description="circular")
    half_angles_deg: tuple[float, float] | None = Field(None, description="rectangular: (theta_1, theta_2)")
    w_m2: float = Field(gt=0)

    @model_validator(mode="after")
    def _angles(self) -> CameraCfg:
        if self.model == "circular" and self.half_angle_deg is None:
            raise ValueError("camera.half_angle_deg is required for model = 'circular'")
        if self.model in ("rectangular", "pantilt"):
            if self.half_angles_deg is None:
                raise ValueError(f"camera.half_angles_deg = [theta_1, theta_2] is required for model = '{self.model}'")
            if not all(0 < t < 90 for t in self.half_angles_deg):
                raise ValueError("camera.half_angles_deg must lie in (0, 90)")
        return self

    def optics(self) -> CircularCamera | RectCamera | PanTiltCamera:
        if self.model == "circular":
            assert self.half_angle_deg is not None
            return CircularCamera(
                a=self.a, b_m=self.b_m, half_angle_rad=math.radians(self.half_angle_deg), w_m2=self.w_m2
            )
        assert self.half_angles_deg is not None
        t1, t2 = self.half_angles_deg
        kind = RectCamera if self.model == "rectangular" else PanTiltCamera
        return kind(a=self.a, b_m=self.b_m, half_angles_rad=(math.radians(t1), math.radians(t2)), w_m2=self.w_m2)

    def model_(self) -> CoverageModel:
        return CoverageModel(self.optics())

    @property
    def state_dim(self) -> int:
        return {"circular": 3, "rectangular": 4, "pantilt": 6}[self.model]


class ControllerCfg(Strict):
    kind: Literal["coverage"] = "coverage"
    rate_hz: float = Field(1.0, gt=0, le=100.0)
    gain: float = Field(gt=0, description="k of (10) for the position components")
    yaw_gain: float = Field(0.0, ge=0, description="k of (10) for yaw (rectangular FoV)")
    grid_m: float = Field(0.05, gt=0, description="Algorithm 1 interior grid spacing")
    boundary_spacing_m: float = Field(0.02, gt=0, description="Algorithm 1 boundary point spacing")
    max_step_m: float = Field(0.5, gt=0)
    max_yaw_step_rad: float = Field(0.5, gt=0, description="per waypoint, for every angle")
    pan_tilt_gain: float = Field(0.0, ge=0, description="k of (10) for pan and tilt (pantilt camera)")
    pan_tilt_margin_rad: float = Field(0.1, gt=0, description="kept inside the pan/tilt limits of P")
    z_min_m: float = Field(0.3, gt=0)
    z_max_m: float = Field(3.0, gt=0, le=10_000.0)


class VehicleCfg(Strict):
    """The team's vehicle limits: world_sim's integrator, and the SITL
    endpoints camnet starts (their WPNAV_SPEED)."""

    kind: Literal["integrator"] = "integrator"
    max_speed_mps: float = Field(0.5, gt=0)
    max_yaw_rate_rps: float = Field(1.0, gt=0)


class RobotVehicleCfg(Strict):
    """What flies a robot (vehicle_links): world_sim's integrator, a SITL
    endpoint camnet starts (`sitl`), or any MAVLink autopilot at `url`
    (`mavlink`: ArduPilot or PX4 SITL, or hardware)."""

    kind: Literal["integrator", "sitl", "mavlink"] = "integrator"
    url: str = Field("", description="mavlink: tcp:HOST:PORT (ArduPilot SITL 5760 + 10 i), udpin:0.0.0.0:14540 "
                     "(PX4 SITL 14540 + i), udpout:HOST:PORT, or a serial device")
    flavor: Literal["auto", "ardupilot", "px4"] = "auto"
    sysid: int | None = Field(None, ge=1, le=255, description="the vehicle's system id (None: the first heard)")
    origin_enu: tuple[float, float, float] | None = Field(
        None, description="where the vehicle's local NED origin lies in camnet's world [m; ENU]; default: on "
                          "the ground below the robot's start")
    on_failure: Literal["land", "hold", "retry"] = "land"
    on_recovery: Literal["land", "rejoin"] = Field(
        "land", description="a vehicle camnet lost that is heard again: land it, or (back armed in the air in "
                            "GUIDED / OFFBOARD) hold it and bring its robot back into the team where it is")
    gcs_failsafe: Literal["set", "require", "ignore"] = Field(
        "set", description="the autopilot's ground-station failsafe, which lands the vehicle should camnet stop: "
                           "set it where it is off (ArduPilot FS_GCS_ENABLE = 5, PX4 NAV_DLL_ACT = 3), require "
                           "it on, or ignore it")
    signing_key: str = Field("", description="MAVLink 2 signing key, 64 hex digits (empty: unsigned)")
    setpoint_hz: float = Field(10.0, ge=4.0, le=50.0)
    ready_timeout_s: float = Field(60.0, gt=0)
    heartbeat_timeout_s: float = Field(3.0, gt=0)

    @model_validator(mode="after")
    def _url(self) -> RobotVehicleCfg:
        if self.kind == "mavlink" and not self.url:
            raise ValueError("vehicle.url is required for kind = 'mavlink'")
        if self.kind != "mavlink" and self.url:
            raise ValueError(f"vehicle.url is for kind = 'mavlink' (kind {self.kind!r} needs none)")
        if self.signing_key:
            try:
                if len(bytes.fromhex(self.signing_key)) != 32:
                    raise ValueError
            except ValueError:
                raise ValueError("vehicle.signing_key must be 64 hex digits (32 bytes)") from None
        return self


STATE_COMPONENTS = ("x", "y", "z", "yaw", "pan", "tilt")
Component = Literal["x", "y", "z", "yaw", "pan", "tilt"]


class TieCfg(Strict):
    """A component held on a curve of another, y = g(x) (§IV-C): g is the
    polynomial sum_k poly[k] x^k. The controller moves x along (32) and sets
    y = g(x); y is not controlled on its own."""

    component: Component
    follows: Component
    poly: list[float] = Field(min_length=1, description="g(x) = poly[0] + poly[1] x + poly[2] x^2 + ...")

    def g(self, x: float) -> float:
        return sum(c * x**k for k, c in enumerate(self.poly))

    def dg(self, x: float) -> float:
        return sum(k * c * x ** (k - 1) for k, c in enumerate(self.poly) if k > 0)


class RobotCfg(Strict):
    id: str = Field(pattern=ROBOT_ID)
    start: list[float] = Field(min_length=3, max_length=6,
                               description="[x, y, z], + yaw_rad, + pan_rad, tilt_rad as the camera has them")
    controls: list[Component] | None = Field(
        None, description="state components this robot moves (§IV-C); all of them when absent"
    )
    ties: list[TieCfg] = Field([], description="components on a curve y = g(x) of another, (32)")
    vehicle: RobotVehicleCfg = RobotVehicleCfg()


class TeamCfg(Strict):
    """A team generated instead of (or after) listing [[robots]] one by one:
    `n` robots at altitude `z` inside `box` = [x_min, y_min, x_max, y_max],
    laid out on a `grid` (the cells' centres of the most nearly square grid
    of at least n cells, filled row by row from y_min), on a `line` from
    (x_min, y_min) to (x_max, y_max), both ends included, or `random`
    (uniform in the box, from `seed`). Ids are `prefix` + 1, 2, ... after
    the listed robots' count; each robot takes `vehicle`."""

    n: int = Field(ge=1, le=1000)
    layout: Literal["grid", "line", "random"] = "grid"
    box: tuple[float, float, float, float]
    z: float = Field(gt=0)
    seed: int = 0
    prefix: str = Field("r", pattern=r"^[A-Za-z_-]{1,16}$")
    vehicle: RobotVehicleCfg = RobotVehicleCfg()

    @model_validator(mode="after")
    def _box(self) -> TeamCfg:
        x0, y0, x1, y1 = self.box
        if not all(math.isfinite(v) for v in self.box) or x1 < x0 or y1 < y0 or (
                self.layout != "line" and (x1 == x0 or y1 == y0)):
            raise ValueError(f"team.box {list(self.box)}: expected [x_min, y_min, x_max, y_max] with min < max")
        return self

    def positions(self) -> list[tuple[float, float]]:
        x0, y0, x1, y1 = self.box
        if self.layout == "line":
            ts = [0.5] if self.n == 1 else [k / (self.n - 1) for k in range(self.n)]
            return [(x0 + t * (x1 - x0), y0 + t * (y1 - y0)) for t in ts]
        if self.layout == "random":
            rng = np.random.default_rng(self.seed)
            return [(float(x), float(y)) for x, y in zip(rng.uniform(x0, x1, self.n), rng.uniform(y0, y1, self.n))]
        cols = math.ceil(math.sqrt(self.n))
        rows = math.ceil(self.n / cols)
        return [(x0 + (k % cols + 0.5) * (x1 - x0) / cols, y0 + (k // cols + 0.5) * (y1 - y0) / rows)
                for k in range(self.n)]

    def robots(self, first: int) -> list[dict[str, object]]:
        """The generated [[robots]] entries, numbered from `first`."""
        return [{"id": f"{self.prefix}{first + k}", "start": [x, y, self.z], "vehicle": self.vehicle.model_dump()}
                for k, (x, y) in enumerate(self.positions())]


class CoverageConfig(Team, Strict):
    scenario: Literal["coverage"] = "coverage"
    run: RunCfg = RunCfg()
    world: WorldCfg
    camera: CameraCfg
    controller: ControllerCfg
    vehicle: VehicleCfg = VehicleCfg()
    mesh: MeshCfg = MeshCfg()
    zenoh: ZenohCfg = ZenohCfg()
    security: SecurityCfg = SecurityCfg()
    robots: list[RobotCfg] = Field(min_length=1)
    events: list[EventCfg] = []
    team: TeamCfg | None = Field(None, description="robots generated in a grid, a line or at random (after "
                                                   "[[robots]], if any); spent into `robots` as it loads")

    @model_validator(mode="before")
    @classmethod
    def _generate(cls, data: object) -> object:
        """[team] adds its robots to [[robots]] before anything is checked, and
        is then spent: the resolved config (the run folder's) lists them all."""
        if not isinstance(data, dict) or data.get("team") is None:
            return data
        team = data["team"] if isinstance(data["team"], TeamCfg) else TeamCfg.model_validate(data["team"])
        listed = list(data.get("robots") or [])
        rest = {k: v for k, v in data.items() if k != "team"}
        return {**rest, "robots": listed + team.robots(len(listed) + 1)}

    @model_validator(mode="after")
    def _check(self) -> CoverageConfig:
        ids = [r.id for r in self.robots]
        if len(set(ids)) != len(ids):
            raise ValueError(f"robot ids repeat: {sorted({i for i in ids if ids.count(i) > 1})} (a [team] prefix "
                             "that collides with [[robots]]?)")
        self.check_events()
        for ev in self.events:
            if ev.action == "add":
                self.check_robot(self.event_robot(ev))
        for r in self.robots:
            self.check_robot(r)
        if self.controller.z_min_m <= self.camera.b_m:
            raise ValueError("controller.z_min_m must exceed camera.b_m (f of (3) needs z > b)")
        if self.controller.z_max_m < self.controller.z_min_m:
            raise ValueError("controller.z_max_m must be at least controller.z_min_m")
        self._check_sampling()
        return self

    def _check_sampling(self) -> None:
        """Q a valid environment, and the grids over it of a size a process
        can hold (each is an array as long as its points)."""
        x0, y0, x1, y1 = self.q_bounds
        area, perimeter = (x1 - x0) * (y1 - y0), 2 * ((x1 - x0) + (y1 - y0))
        for key, spacing in (("controller.grid_m", self.controller.grid_m),
                             ("world.metrics_grid_m", self.world.metrics_grid_m)):
            points = area / spacing / spacing  # in this order: no overflow for a huge spacing
            if spacing > max(x1 - x0, y1 - y0):
                raise ValueError(f"{key} = {spacing:g} m is coarser than Q itself ({x1 - x0:g} x {y1 - y0:g} m)")
            if points > MAX_GRID_POINTS:
                raise ValueError(f"{key} = {spacing} m puts {points:.2g} points on Q's "
                                 f"{x1 - x0:g} x {y1 - y0:g} m box (at most {MAX_GRID_POINTS:.0e}): a larger spacing")
        if self.controller.boundary_spacing_m > perimeter:
            raise ValueError(f"controller.boundary_spacing_m = {self.controller.boundary_spacing_m:g} m is longer than "
                             f"Q's outline ({perimeter:g} m)")
        if perimeter / self.controller.boundary_spacing_m > MAX_GRID_POINTS:
            raise ValueError(f"controller.boundary_spacing_m = {self.controller.boundary_spacing_m} m is too fine "
                             f"for Q's {perimeter:g} m of outline (at most {MAX_GRID_POINTS:.0e} points)")

    @property
    def tick_s(self) -> float:
        return self.world.dt_s

    @cached_property
    def q_bounds(self) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) of Q [m]; a ValueError naming the key where Q is not a valid environment."""
        try:
            return self.environment().bounds
        except ValueError as err:
            raise ValueError(f"world.environment: {err}") from None

    def environment(self) -> Environment:
        """Q and phi(q) of [world.environment]."""
        e = self.world.environment
        raster = None
        if e.raster is not None:
            raster = Raster(values=np.asarray(e.raster.values, float), origin_m=e.raster.origin,
                            cell_m=e.raster.cell_m)
        return Environment(
            polygons=tuple(np.asarray(p.vertices, float) for p in e.polygons),
            phi=tuple(p.phi for p in e.polygons),
            holes=tuple(tuple(np.asarray(h, float) for h in p.holes) for p in e.polygons),
            bumps=tuple(Bump(center_m=b.center, sigma_m=b.sigma_m, peak=b.peak) for b in e.bumps),
            raster=raster,
        )

    def event_robot(self, ev: EventCfg) -> RobotCfg:
        """The robot an [[events]] `add` brings."""
        if ev.action != "add" or ev.at is None:
            raise ValueError(f"event at t_s={ev.t_s}: action 'add' needs at = [x, y, z, ...]")
        try:
            return RobotCfg(id=ev.robot, start=ev.at, controls=ev.controls)
        except ValidationError as err:
            raise ValueError(f"event at t_s={ev.t_s}: add {ev.robot!r}: "
                             + "; ".join(e["msg"] for e in err.errors())) from None

    def check_robot(self, r: RobotCfg) -> None:
        """Raise ValueError if robot r cannot fly this config's camera."""
        dim = self.camera.state_dim
        names = STATE_COMPONENTS[:dim]
        x0, y0, x1, y1 = self.q_bounds
        reach = max(x1 - x0, y1 - y0)  # a robot may start off Q, but not more than Q's size away
        if not (x0 - reach <= r.start[0] <= x1 + reach and y0 - reach <= r.start[1] <= y1 + reach):
            raise ValueError(f"robot {r.id}: start ({r.start[0]:g}, {r.start[1]:g}) is far outside the environment "
                             f"(x {x0:g}..{x1:g}, y {y0:g}..{y1:g} m; at most {reach:g} m off it)")
        if r.start[2] > self.controller.z_max_m:
            raise ValueError(f"robot {r.id}: start z = {r.start[2]:g} m is above controller.z_max_m = "
                             f"{self.controller.z_max_m:g} m")
        if r.start[2] <= self.camera.b_m and not any(t.component == "z" for t in r.ties):
            raise ValueError(f"robot {r.id}: start z = {r.start[2]} m must exceed camera.b_m = {self.camera.b_m} m")
        if dim == 3 and len(r.start) != 3:
            raise ValueError(f"robot {r.id}: start is [x, y, z] for a circular camera")
        if len(r.start) > dim:
            raise ValueError(f"robot {r.id}: start has {len(r.start)} values, the camera's state {dim}")
        extra = set(r.controls or []) - set(names)
        if extra:
            raise ValueError(f"robot {r.id}: a {self.camera.model} camera has no {sorted(extra)} to control")
        if r.vehicle.kind != "integrator":
            origin = r.vehicle.origin_enu or (r.start[0], r.start[1], 0.0)
            if r.start[2] - origin[2] < 0.2:
                raise ValueError(f"robot {r.id}: a {r.vehicle.kind} vehicle takes off to its start, which must be "
                                 f"at least 0.2 m above its vehicle's origin (z {origin[2]})")
        tied = [t.component for t in r.ties]
        for t in r.ties:
            if t.component not in names or t.follows not in names:
                raise ValueError(f"robot {r.id}: a {self.camera.model} camera has no {t.component}/{t.follows}")
            if t.component == t.follows or t.follows in tied or tied.count(t.component) > 1:
                raise ValueError(f"robot {r.id}: tie {t.component} = g({t.follows}) must follow a free "
                                 "component, once")
            if r.controls is not None and (t.component in r.controls or t.follows not in r.controls):
                raise ValueError(f"robot {r.id}: tie {t.component} = g({t.follows}) needs {t.follows} in "
                                 f"controls and {t.component} not")

    def added_robot(self, robot_id: str, args: list[str]) -> RobotCfg:
        """The robot of an `add` request (`camnet inject RUN add ID --at ...`),
        from its args ["at=x,y,z[,...]", "controls=x,y,..."]. Raises
        ValueError naming what is wrong."""
        fields: dict[str, str] = {}
        for arg in args:
            key, sep, value = arg.partition("=")
            if not sep or key not in ("at", "controls"):
                raise ValueError(f"add {robot_id}: expected at=x,y,z or controls=x,y,..., got {arg!r}")
            fields[key] = value
        if "at" not in fields:
            raise ValueError(f"add {robot_id}: where? give --at x,y,z")
        try:
            at = [float(v) for v in fields["at"].split(",")]
        except ValueError:
            raise ValueError(f"add {robot_id}: --at {fields['at']!r} is not a list of numbers") from None
        if not all(math.isfinite(v) for v in at):
            raise ValueError(f"add {robot_id}: --at must be finite")
        controls = [c for c in fields.get("controls", "").split(",") if c] or None
        try:
            robot = RobotCfg(id=robot_id, start=at, controls=controls)  # type: ignore[arg-type]
        except ValidationError as err:
            names = {"start": "at", "id": "robot id"}
            raise ValueError(f"add {robot_id!r}: " + "; ".join(
                f"{names.get(str(e['loc'][0]), e['loc'][0]) if e['loc'] else 'request'}: {e['msg']}"
                for e in err.errors())) from None
        self.check_robot(robot)
        return robot

    def joined_robot(self, robot_id: str, controls: str, joined: int = 0) -> RobotCfg:
        """The config of a robot the world's roster names: a start-roster
        robot's own (joined = 0), else the one its add request made, which
        the world built from the same `controls` (its start is not needed by
        its agent: the world holds the truth)."""
        if joined == 0:
            return self.robot(robot_id)
        at = [f"at={self.camera.b_m + 1.0},0,{self.camera.b_m + 1.0}"]
        return self.added_robot(robot_id, at + ([f"controls={controls}"] if controls else []))

    def origin_enu(self, robot: RobotCfg) -> tuple[float, float, float]:
        """The robot's vehicle's local NED origin in the world: configured, or
        on the ground below its start."""
        if robot.vehicle.origin_enu is not None:
            return robot.vehicle.origin_enu
        return (robot.start[0], robot.start[1], 0.0)

    def robot(self, robot_id: str) -> RobotCfg:
        """A start-roster robot by id, else the last [[events]] add of it."""
        for r in self.robots:
            if r.id == robot_id:
                return r
        for ev in reversed(self.events):
            if ev.action == "add" and ev.robot == robot_id:
                return self.event_robot(ev)
        raise KeyError(f"robot {robot_id!r} is not in the config (roster {self.roster})")

    def pan_tilt_limits_rad(self) -> tuple[float, float]:
        """Pan and tilt bounds kept by controller and world: the limits of P
        less a margin (the trapezoid is unbounded at the limits)."""
        cam = self.camera.optics()
        if not isinstance(cam, PanTiltCamera):
            return (0.0, 0.0)
        m = self.controller.pan_tilt_margin_rad
        p, t = cam.pan_tilt_limits_rad()
        return (p - m, t - m)

    def control_mask(self, robot: RobotCfg) -> list[bool]:
        """Which components the controller moves by (10) (§IV-C): those in
        `controls` (all when absent) that are not tied to another."""
        names = STATE_COMPONENTS[: self.camera.state_dim]
        tied = {t.component for t in robot.ties}
        return [(robot.controls is None or n in robot.controls) and n not in tied for n in names]

    def actuated_mask(self, robot: RobotCfg) -> list[bool]:
        """Which components the vehicle moves: the controlled and the tied."""
        names = STATE_COMPONENTS[: self.camera.state_dim]
        tied = {t.component for t in robot.ties}
        return [c or n in tied for c, n in zip(self.control_mask(robot), names)]

    def start_state(self, robot: RobotCfg) -> list[float]:
        """The robot's start as a full state (yaw 0 where the config gives
        none), with each tied component put on its curve, y = g(x)."""
        state = list(robot.start) + [0.0] * (self.camera.state_dim - len(robot.start))
        for t in robot.ties:
            state[STATE_COMPONENTS.index(t.component)] = t.g(state[STATE_COMPONENTS.index(t.follows)])
        return state
