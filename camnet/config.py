"""The scenario config: one frozen, typed object loaded from a TOML file.

pydantic does the validation: an unknown or misspelled key, a wrong type or an
out-of-range value is an error that names the key and the file.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from camnet.agents.coverage.circular import CircularCamera
from camnet.agents.coverage.models import CoverageModel
from camnet.agents.coverage.rectangular import RectCamera
from camnet.agents.coverage.sixdof import PanTiltCamera
from camnet.mesh.links import LinkParams
from camnet.mesh.node import MeshNode
from camnet.mesh.roster import FREE

if TYPE_CHECKING:
    from camnet.stereo_config import StereoConfig
    from camnet.tracking_config import TrackingConfig


class ConfigError(ValueError):
    """A config file that cannot be used; the message names file and key."""


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class RunCfg(_Strict):
    name: str = "run"
    seed: int = 0
    duration_s: float = Field(60.0, gt=0)
    time_scale: float = Field(1.0, gt=0, description="world seconds per wall second in `camnet up`")


class PolygonCfg(_Strict):
    vertices: list[tuple[float, float]] = Field(min_length=3)
    holes: list[list[tuple[float, float]]] = []
    phi: float = Field(1.0, gt=0)


class BumpCfg(_Strict):
    center: tuple[float, float]
    sigma_m: float = Field(gt=0)
    peak: float = Field(gt=0)


class RasterCfg(_Strict):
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


class EnvironmentCfg(_Strict):
    """Q and phi(q): each polygon's constant phi, plus Gaussian bumps and a raster."""

    polygons: list[PolygonCfg] = Field(min_length=1)
    bumps: list[BumpCfg] = []
    raster: RasterCfg | None = None


class WorldCfg(_Strict):
    dt_s: float = Field(0.05, gt=0, le=1.0)
    pose_rate_hz: float = Field(4.0, gt=0)
    pose_noise_m: float = Field(0.0, ge=0)
    metrics_rate_hz: float = Field(2.0, gt=0)
    metrics_grid_m: float = Field(0.02, gt=0, description="quadrature spacing for the reported H")
    environment: EnvironmentCfg


class CameraCfg(_Strict):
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


class ControllerCfg(_Strict):
    kind: Literal["coverage"] = "coverage"
    rate_hz: float = Field(1.0, gt=0)
    gain: float = Field(gt=0, description="k of (10) for the position components")
    yaw_gain: float = Field(0.0, ge=0, description="k of (10) for yaw (rectangular FoV)")
    grid_m: float = Field(0.05, gt=0, description="Algorithm 1 interior grid spacing")
    boundary_spacing_m: float = Field(0.02, gt=0, description="Algorithm 1 boundary point spacing")
    max_step_m: float = Field(0.5, gt=0)
    max_yaw_step_rad: float = Field(0.5, gt=0, description="per waypoint, for every angle")
    pan_tilt_gain: float = Field(0.0, ge=0, description="k of (10) for pan and tilt (pantilt camera)")
    pan_tilt_margin_rad: float = Field(0.1, gt=0, description="kept inside the pan/tilt limits of P")
    z_min_m: float = Field(0.3, gt=0)
    z_max_m: float = Field(3.0, gt=0)


class VehicleCfg(_Strict):
    """The team's vehicle limits: world_sim's integrator, and the SITL
    endpoints camnet starts (their WPNAV_SPEED)."""

    kind: Literal["integrator"] = "integrator"
    max_speed_mps: float = Field(0.5, gt=0)
    max_yaw_rate_rps: float = Field(1.0, gt=0)


class RobotVehicleCfg(_Strict):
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


class LinkCfg(_Strict):
    model: Literal["perfect", "bernoulli", "range", "gilbert_elliott"] = "perfect"
    loss: float = Field(0.0, ge=0, le=1)
    range_m: float = Field(math.inf, gt=0)
    ge_p_good_bad: float = Field(0.05, ge=0, le=1)
    ge_p_bad_good: float = Field(0.3, ge=0, le=1)
    ge_loss_good: float = Field(0.0, ge=0, le=1)
    ge_loss_bad: float = Field(0.8, ge=0, le=1)
    latency_s: float = Field(0.0, ge=0)
    jitter_s: float = Field(0.0, ge=0)

    def params(self) -> LinkParams:
        return LinkParams(**self.model_dump())


class MeshCfg(_Strict):
    slots: int | None = Field(None, ge=1, description="TDMA slots per frame; default: the robots plus one per "
                              "[[events]] add")
    selection: Literal["deterministic", "probabilistic", "flooding"] = "deterministic"
    slot_len: int = Field(3, ge=1, description="gamma: state estimates per slot (flooding: n)")
    entry_airtime_s: float = Field(0.04, gt=0, description="air time of one state estimate [s; world clock]")
    staleness_s: float = Field(2.0, gt=0)
    link: LinkCfg = LinkCfg()

    def slot_entries(self, n_robots: int) -> int:
        """gamma: simple flooding sends the whole table, so its slot is n long (§VI-A)."""
        return n_robots if self.selection == "flooding" else self.slot_len

    def frame_s(self, n_robots: int) -> float:
        """TDMA frame length [s]: n slots of gamma estimates each."""
        return n_robots * self.slot_entries(n_robots) * self.entry_airtime_s


STATE_COMPONENTS = ("x", "y", "z", "yaw", "pan", "tilt")
Component = Literal["x", "y", "z", "yaw", "pan", "tilt"]
ROBOT_ID = r"^[A-Za-z0-9_-]{1,32}$"


class TieCfg(_Strict):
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


class RobotCfg(_Strict):
    id: str = Field(pattern=ROBOT_ID)
    start: list[float] = Field(min_length=3, max_length=6,
                               description="[x, y, z], + yaw_rad, + pan_rad, tilt_rad as the camera has them")
    controls: list[Component] | None = Field(
        None, description="state components this robot moves (§IV-C); all of them when absent"
    )
    ties: list[TieCfg] = Field([], description="components on a curve y = g(x) of another, (32)")
    vehicle: RobotVehicleCfg = RobotVehicleCfg()


class EventCfg(_Strict):
    t_s: float = Field(ge=0)
    action: Literal["remove", "kill", "freeze", "cut", "restore", "partition", "heal", "add"]
    robot: str = ""
    args: list[str] = []
    at: list[float] | None = Field(None, min_length=3, max_length=6, description="add: the new robot's start")
    controls: list[Component] | None = Field(None, description="add: what the new robot moves (default all)")

    def ctl_args(self) -> list[str]:
        """The args of this event's ctl request (an add's start and controls)."""
        if self.action != "add" or self.at is None:
            return list(self.args)
        return [f"at={','.join(repr(v) for v in self.at)}"] + (
            [f"controls={','.join(self.controls)}"] if self.controls else [])

    def new_robot(self) -> RobotCfg:
        """The robot an `add` event brings."""
        if self.action != "add" or self.at is None:
            raise ValueError(f"event at t_s={self.t_s}: action 'add' needs at = [x, y, z, ...]")
        try:
            return RobotCfg(id=self.robot, start=self.at, controls=self.controls)
        except ValidationError as err:
            raise ValueError(f"event at t_s={self.t_s}: add {self.robot!r}: "
                             + "; ".join(e["msg"] for e in err.errors())) from None


class ZenohCfg(_Strict):
    router_endpoint: str = Field("", description="tcp/127.0.0.1:PORT; empty picks a free port")
    lease_ms: int = Field(1000, ge=100)


class TeamMixin:
    """What the runtime (launcher, mesh, monitor) needs of any scenario's
    team: `robots` (each with an `id`), `events` and `mesh`."""

    robots: list[Any]
    events: list[EventCfg]
    mesh: MeshCfg

    @property
    def roster(self) -> list[str]:
        """The robots at the start, in slot order."""
        return [r.id for r in self.robots]

    @property
    def all_robot_ids(self) -> list[str]:
        """The start roster, then robots [[events]] add, each once."""
        out = self.roster
        for ev in self.events:
            if ev.action == "add" and ev.robot not in out:
                out.append(ev.robot)
        return out

    @property
    def n_slots(self) -> int:
        """TDMA slots per frame (fixed for the run: the frame does not change
        length when the team does)."""
        if self.mesh.slots is not None:
            return self.mesh.slots
        return len(self.robots) + sum(ev.action == "add" for ev in self.events)

    def initial_slots(self) -> list[str]:
        """Owner per TDMA slot at the start: the roster in order, then free slots."""
        return self.roster + [FREE] * (self.n_slots - len(self.robots))

    def mesh_node(self, robot_id: str) -> MeshNode:
        """A robot's mesh node as [mesh] configures it, from the config's slot
        table (a robot added later gets its slot from the world's roster)."""
        m = self.mesh
        seed = self.run.seed  # type: ignore[attr-defined]
        return MeshNode.create(robot_id, self.initial_slots(), selection=m.selection,
                               slot_len=m.slot_entries(self.n_slots), frame_s=m.frame_s(self.n_slots),
                               staleness_s=m.staleness_s, link=m.link.params(), seed=seed)


STEPPED_EVENTS = ("remove", "kill", "freeze", "cut", "restore", "partition", "heal")  # no joins


class SteppedTeam(TeamMixin):
    """What the configs of the stepped scenarios (tracking, stereo) share:
    the scenario's own table (`section`: [tracking] or [stereo]) with `dt`,
    `method` and `lockstep`; robots with an optional own `method`; the run's
    length in steps; events without joins."""

    scenario: str
    run: RunCfg

    @property
    def section(self) -> Any:
        return getattr(self, self.scenario)

    @property
    def dt(self) -> float:
        return float(self.section.dt)

    @property
    def steps(self) -> int:
        return int(round(self.run.duration_s / self.dt))

    def robot(self, robot_id: str) -> Any:
        for r in self.robots:
            if r.id == robot_id:
                return r
        raise KeyError(f"robot {robot_id!r} is not in the config (roster {self.roster})")

    def method(self, robot_id: str) -> str:
        return str(self.robot(robot_id).method or self.section.method)

    def check_team(self, step: str) -> None:
        """Raise ValueError for what no stepped run can use: repeated ids,
        an event it cannot take or naming an unknown robot, fewer TDMA slots
        than robots, a run shorter than one `step`."""
        ids = self.roster
        if len(set(ids)) != len(ids):
            raise ValueError(f"robot ids must be unique: {ids}")
        for ev in self.events:
            if ev.action not in STEPPED_EVENTS:
                raise ValueError(f"event at t_s={ev.t_s}: {ev.action!r} is not available in a {self.scenario} "
                                 f"scenario (one of {', '.join(STEPPED_EVENTS)})")
            if ev.action in ("remove", "kill", "freeze", "cut", "restore") and ev.robot not in ids:
                raise ValueError(f"event at t_s={ev.t_s} names unknown robot {ev.robot!r}")
        if self.mesh.slots is not None and self.mesh.slots < len(self.robots):
            raise ValueError(f"mesh.slots = {self.mesh.slots} is fewer than the {len(self.robots)} robots")
        if self.steps < 1:
            raise ValueError(f"run.duration_s = {self.run.duration_s} is shorter than one {step} "
                             f"({self.scenario}.dt = {self.dt})")


class Config(TeamMixin, _Strict):
    scenario: Literal["coverage"] = "coverage"
    run: RunCfg = RunCfg()
    world: WorldCfg
    camera: CameraCfg
    controller: ControllerCfg
    vehicle: VehicleCfg = VehicleCfg()
    mesh: MeshCfg = MeshCfg()
    zenoh: ZenohCfg = ZenohCfg()
    robots: list[RobotCfg] = Field(min_length=1)
    events: list[EventCfg] = []

    @model_validator(mode="after")
    def _check(self) -> Config:
        ids = [r.id for r in self.robots]
        if len(set(ids)) != len(ids):
            raise ValueError(f"robot ids must be unique: {ids}")
        for ev in self.events:
            if ev.action == "add":
                self.check_robot(ev.new_robot())
            elif ev.action in ("remove", "kill", "freeze", "cut", "restore") and ev.robot not in self.all_robot_ids:
                raise ValueError(f"event at t_s={ev.t_s} names unknown robot {ev.robot!r}")
        for r in self.robots:
            self.check_robot(r)
        if self.mesh.slots is not None and self.mesh.slots < len(self.robots):
            raise ValueError(f"mesh.slots = {self.mesh.slots} is fewer than the {len(self.robots)} robots")
        if self.controller.z_min_m <= self.camera.b_m:
            raise ValueError("controller.z_min_m must exceed camera.b_m (f of (3) needs z > b)")
        return self

    def check_robot(self, r: RobotCfg) -> None:
        """Raise ValueError if robot r cannot fly this config's camera."""
        dim = self.camera.state_dim
        names = STATE_COMPONENTS[:dim]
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
                return ev.new_robot()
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


def shipped_config(name: str) -> Path:
    """A scenario file that ships with camnet (configs/NAME): inside the
    installed package (camnet/configs/), or in the checkout's configs/ for an
    editable install."""
    import camnet

    package = Path(camnet.__file__).resolve().parent
    for folder in (package / "configs", package.parent / "configs"):
        if (folder / name).is_file():
            return folder / name
    raise ConfigError(f"{name}: not among the configs shipped with camnet (looked in {package / 'configs'})")


def _format(err: ValidationError, source: str) -> str:
    lines = [f"{source}: invalid config"]
    for e in err.errors():
        key = ".".join(str(p) for p in e["loc"]) or "(top level)"
        msg = "unknown key" if e["type"] == "extra_forbidden" else e["msg"]
        lines.append(f"  {key}: {msg}")
    return "\n".join(lines)


def set_key(data: dict[str, Any], dotted: str, value: Any) -> None:
    """Apply an override like 'run.duration_s' = 30 to raw config data."""
    node = data
    *parents, leaf = dotted.split(".")
    for p in parents:
        node = node.setdefault(p, {})
        if not isinstance(node, dict):
            raise ConfigError(f"override {dotted!r}: {p!r} is not a table")
    node[leaf] = value


def parse_config(data: dict[str, Any], source: str = "<config>") -> Config | TrackingConfig | StereoConfig:
    """A coverage scenario (`Config`), or with `scenario = "tracking"` a
    tracking one (`camnet.tracking_config.TrackingConfig`), with `scenario =
    "stereo"` a stereo one (`camnet.stereo_config.StereoConfig`)."""
    from camnet.stereo_config import StereoConfig
    from camnet.tracking_config import TrackingConfig

    kind = data.get("scenario", "coverage")
    if kind not in ("coverage", "tracking", "stereo"):
        raise ConfigError(f"{source}: invalid config\n  scenario: expected 'coverage', 'tracking' or 'stereo', "
                          f"got {kind!r}")
    try:
        if kind == "tracking":
            return TrackingConfig.model_validate(data)
        if kind == "stereo":
            return StereoConfig.model_validate(data)
        return Config.model_validate(data)
    except ValidationError as err:
        raise ConfigError(_format(err, source)) from None


def load_config(path: str | Path, overrides: dict[str, Any] | None = None) -> Config | TrackingConfig | StereoConfig:
    """Read a TOML scenario, apply dotted-key overrides, validate."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such config file") from None
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{path}: not valid TOML: {err}") from None
    for key, value in (overrides or {}).items():
        set_key(data, key, value)
    return parse_config(data, str(path))
