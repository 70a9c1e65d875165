"""The config types every scenario shares, and how a config file is read.

A scenario's config is one frozen pydantic model (`Team` plus the scenario's
own tables) loaded from a TOML file; pydantic does the validation, so an
unknown or misspelled key, a wrong type or an out-of-range value is an error
that names the key and the file. Which model a file selects is the
registry's business (`camnet.registry.load_config`); this module only knows
the shared parts: [run], [mesh], [zenoh], [[events]] and the team's TDMA
slot table.
"""

from __future__ import annotations

import hashlib
import json
import math
import re
import tomllib
from pathlib import Path
from typing import Annotated, Any, Literal, TypeVar

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, ValidationError, field_validator

from camnet.mesh.links import LinkParams
from camnet.mesh.node import MeshNode
from camnet.mesh.roster import FREE

ROBOT_ID = r"^[A-Za-z0-9_-]{1,32}$"
LINK_EVENTS = ("cut", "restore", "partition", "heal")  # carried out by every agent's link emulator
ROBOT_EVENTS = ("remove", "kill", "freeze", "cut", "restore")  # name a robot of the team
EVENTS = ("remove", "kill", "freeze", "add", *LINK_EVENTS)


def check_request_form(action: str, robot: str, args: list[str]) -> None:
    """Raise ValueError when a request's robots and groups are not what its
    action takes: a robot for remove, kill, freeze, cut, restore and add;
    cut/restore A B, two different robots; partition, two or more groups of
    robots (a,b c,d), none in two groups; heal, nothing."""
    if action in ROBOT_EVENTS and not robot:
        other = " r3" if action in ("cut", "restore") else ""
        raise ValueError(f"{action} needs a robot id, e.g. {action} r2{other}")
    if action in ("cut", "restore"):
        if len(args) != 1 or not args[0] or args[0] == robot:
            raise ValueError(f"{action} takes the two ends of one link: {action} A B, e.g. {action} {robot} r3")
    elif action == "partition":
        groups = [g.split(",") for g in ([robot] if robot else []) + list(args)]
        members = [r for g in groups for r in g]
        if len(groups) < 2 or not all(members) or len(set(members)) != len(members):
            raise ValueError("partition takes two or more groups of robots, none in two: partition r1,r2 r3")
    elif action == "heal" and (robot or args):
        raise ValueError("heal takes no robots: it ends every partition")


class ConfigError(ValueError):
    """A config file that cannot be used; the message names file and key."""


class Strict(BaseModel):
    """Frozen; an unknown key is an error, and so is a number that is not
    finite (inf, nan): every bound below is a finite one."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


MAX_DURATION_S = 1e6  # [s of world time] about 11 days: a longer run is a typo
MAX_TIME_SCALE = 100.0  # world seconds per wall second; past it no process keeps its slots


class RunCfg(Strict):
    name: str = "run"
    seed: int = 0
    duration_s: float = Field(60.0, gt=0, le=MAX_DURATION_S)
    time_scale: float = Field(1.0, gt=0, le=MAX_TIME_SCALE, description="world seconds per wall second in "
                                                                       "`camnet up`")
    readmit_lost: bool = Field(
        True, description="a robot taken out because its agent was out of reach (its liveliness token gone past "
                          "the grace) is taken back where it was when that agent is heard again, as after a "
                          "host's link comes back; false: it stays out")


class LinkCfg(Strict):
    model: Literal["perfect", "bernoulli", "range", "gilbert_elliott"] = "perfect"
    loss: float = Field(0.0, ge=0, le=1)
    range_m: float | None = Field(None, gt=0, description="hard radio range [m]; absent: no range limit")
    ge_p_good_bad: float = Field(0.05, ge=0, le=1)
    ge_p_bad_good: float = Field(0.3, ge=0, le=1)
    ge_loss_good: float = Field(0.0, ge=0, le=1)
    ge_loss_bad: float = Field(0.8, ge=0, le=1)
    latency_s: float = Field(0.0, ge=0, le=60.0)
    jitter_s: float = Field(0.0, ge=0, le=60.0)

    def params(self) -> LinkParams:
        fields = self.model_dump()
        return LinkParams(**{**fields, "range_m": math.inf if self.range_m is None else self.range_m})


class MeshCfg(Strict):
    slots: int | None = Field(None, ge=1, description="TDMA slots per frame; default: the robots plus one per "
                              "[[events]] add")
    selection: Literal["deterministic", "probabilistic", "flooding"] = "deterministic"
    slot_len: int = Field(3, ge=1, description="gamma: state estimates per slot (flooding: n)")
    entry_airtime_s: float = Field(0.04, ge=1e-3, le=10.0,
                                   description="air time of one state estimate [s; world clock]; from 1 ms, "
                                               "as every slot is a wake-up of its robot's process")
    staleness_s: float = Field(2.0, gt=0, le=3600.0)
    queue_ahead_s: float = Field(0.0, ge=0.0, le=10.0, description=(
        "how long before its TDMA slot a robot hands its frame to the radio [s; world clock]: the frame carries "
        "the estimates the robot knows then and goes on the air at its slot's start, as a radio with a transmit "
        "queue sends it; 0 (default) chooses them in the slot itself, Algorithm 2 as printed. A robot process "
        "woken late by its machine (many processes on few cores) still makes its slot if it wakes within "
        "this much of it (docs/performance.md); held below a frame less a slot"))
    link: LinkCfg = LinkCfg()
    link_log: bool = Field(False, description="each agent writes every link decision (frame, sender, distance, "
                                              "delivered, why, latency) to logs/links-<robot>.csv in its run folder")

    def slot_entries(self, n_robots: int) -> int:
        """gamma: simple flooding sends the whole table, so its slot is n long (§VI-A)."""
        return n_robots if self.selection == "flooding" else self.slot_len

    def frame_s(self, n_robots: int) -> float:
        """TDMA frame length [s]: n slots of gamma estimates each."""
        return n_robots * self.slot_entries(n_robots) * self.entry_airtime_s


ENDPOINT = re.compile(r"(tcp|tls)/(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.-]+):[0-9]{1,5}")


def _endpoint(value: str) -> str:
    if not ENDPOINT.fullmatch(value):
        raise ValueError(f"{value!r}: give it as tcp/HOST:PORT (or tls/HOST:PORT with a zenoh.config_file that "
                         "has the TLS certificates)")
    return value


class ZenohCfg(Strict):
    router_endpoint: str = Field("", description="where this host's processes reach the run's router, "
                                                 "tcp/ADDR:PORT; empty picks a free port on 127.0.0.1")
    lease_ms: int = Field(1000, ge=100, le=60_000)
    connect: list[Annotated[str, AfterValidator(_endpoint)]] = Field(
        [], description="routers on other hosts that this host's router peers with, tcp/ADDR:PORT each (a run "
                        "across hosts: docs/deployment.md); it retries them for as long as it runs")
    config_file: str = Field(
        "", description="a Zenoh config file (JSON5) every session of this host starts from: TLS, "
                        "user/password, interfaces, anything Zenoh takes; camnet's own settings apply where the "
                        "file leaves Zenoh's default, and the mode and endpoints are always camnet's")

    @field_validator("router_endpoint")
    @classmethod
    def _router_endpoint(cls, value: str) -> str:
        return value and _endpoint(value)


class SecurityCfg(Strict):
    """Who may join the run's router and publish what (runtime/security.py)."""

    mode: Literal["auto", "on", "off"] = Field(
        "auto", description="on: per-run credentials and an access-control list; auto: on when "
                            "zenoh.router_endpoint listens beyond loopback")
    spare_ids: list[Annotated[str, Field(pattern=ROBOT_ID)]] = Field(
        [], description="robots that may join with `camnet inject add` in a secured run (their credentials are "
                        "made at the start)")
    tls: Literal["auto", "on", "off"] = Field(
        "auto", description="on: the secured run's links are TLS, with a certificate authority made for the run; "
                            "auto: on when zenoh.router_endpoint listens beyond loopback")
    certificates: str = Field(
        "", description="a folder with your own ca.pem, router.pem and router.key for a TLS run (the router's "
                        "certificate signed by that CA, for the endpoint's host); empty: made for each run")


class EventCfg(Strict):
    """Something that happens to the run at world time t_s: a robot removed,
    killed, frozen or added, a link cut or restored, a partition or a heal."""

    t_s: float = Field(ge=0, le=MAX_DURATION_S)
    action: Literal["remove", "kill", "freeze", "cut", "restore", "partition", "heal", "add"]
    robot: str = ""
    args: list[str] = []
    at: list[float] | None = Field(None, min_length=3, max_length=6, description="add: the new robot's start")
    controls: list[Literal["x", "y", "z", "yaw", "pan", "tilt"]] | None = Field(
        None, description="add: what the new robot moves (default all)")

    def ctl_args(self) -> list[str]:
        """The args of this event's ctl request (an add's start and controls)."""
        if self.action != "add" or self.at is None:
            return list(self.args)
        return [f"at={','.join(repr(v) for v in self.at)}"] + (
            [f"controls={','.join(self.controls)}"] if self.controls else [])


class Team:
    """What the runtime (launcher, world, agents, monitor, sim runner) needs
    of any scenario's config: `scenario`, `run`, `robots` (each with an
    `id`), `events`, `mesh` and `zenoh`; the TDMA slot table they imply; and
    which events and run-time requests the scenario takes.

    A scenario's config model derives from `Team` and `Strict`."""

    scenario: str
    run: RunCfg
    robots: list[Any]
    events: list[EventCfg]
    mesh: MeshCfg
    zenoh: ZenohCfg
    security: SecurityCfg

    EVENTS: tuple[str, ...] = EVENTS  # the [[events]] actions (and `camnet inject` requests) the scenario takes

    @property
    def tick_s(self) -> float:
        """The world clock's tick [s]: the world publishes and moves this often."""
        raise NotImplementedError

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
    def secured(self) -> bool:
        """Whether the run's router takes only credentialed processes ([security])."""
        if self.security.mode != "auto":
            return self.security.mode == "on"
        return self.beyond_loopback and not self.zenoh.config_file  # with a Zenoh file, its own auth and TLS

    @property
    def beyond_loopback(self) -> bool:
        """Whether the run's links leave this host: zenoh.router_endpoint listens
        on an address other hosts can reach, or zenoh.connect names their routers."""
        hosts = [e.partition("/")[2].rpartition(":")[0] for e in [self.zenoh.router_endpoint, *self.zenoh.connect]]
        return any(host and host not in ("127.0.0.1", "localhost", "[::1]") for host in hosts)

    @property
    def tls(self) -> bool:
        """Whether the run's links are TLS (security.tls; a secured run's only)."""
        return self.secured and (self.security.tls == "on" or self.security.tls == "auto" and self.beyond_loopback)

    @property
    def credentialed_ids(self) -> list[str]:
        """Every robot a secured run makes credentials for: the team, its adds, security.spare_ids."""
        return self.all_robot_ids + [r for r in self.security.spare_ids if r not in self.all_robot_ids]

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
        return MeshNode.create(robot_id, self.initial_slots(), selection=m.selection,
                               slot_len=m.slot_entries(self.n_slots), frame_s=m.frame_s(self.n_slots),
                               staleness_s=m.staleness_s, link=m.link.params(), seed=self.run.seed,
                               queue_ahead_s=m.queue_ahead_s)

    def check_events(self) -> None:
        """Raise ValueError for an event the scenario does not take, one that
        names a robot the team never has, or fewer TDMA slots than robots."""
        ids = self.roster
        if len(set(ids)) != len(ids):
            raise ValueError(f"robot ids must be unique: {ids}")
        for ev in self.events:
            if ev.action not in self.EVENTS:
                raise ValueError(f"event at t_s={ev.t_s}: {ev.action!r} is not available in a {self.scenario} "
                                 f"scenario (one of {', '.join(self.EVENTS)})")
            if ev.action in ROBOT_EVENTS and ev.robot not in self.all_robot_ids:
                raise ValueError(f"event at t_s={ev.t_s} names unknown robot {ev.robot!r}")
        if self.mesh.slots is not None and self.mesh.slots < len(self.robots):
            raise ValueError(f"mesh.slots = {self.mesh.slots} is fewer than the {len(self.robots)} robots")
        if self.security.tls == "on" and not self.secured:
            raise ValueError("security.tls = \"on\" needs a secured run (its certificates are made with its "
                             "credentials): set security.mode = \"on\" as well")
        if self.security.certificates:
            missing = [f for f in ("ca.pem", "router.pem", "router.key")
                       if not (Path(self.security.certificates) / f).is_file()]
            if missing:
                raise ValueError(f"security.certificates = {self.security.certificates!r} has no "
                                 f"{', '.join(missing)}")
            if not self.tls:
                raise ValueError("security.certificates is given, but this run's links are not TLS "
                                 "(security.tls, and a secured run)")
        if self.zenoh.config_file and not Path(self.zenoh.config_file).is_file():
            raise ValueError(f"zenoh.config_file = {self.zenoh.config_file!r}: no such file")
        tls = [e for e in [self.zenoh.router_endpoint, *self.zenoh.connect] if e.startswith("tls/")]
        if tls and not self.zenoh.config_file:
            raise ValueError(f"{tls[0]!r} is a TLS endpoint, whose certificates come from a zenoh.config_file "
                             "(docs/deployment.md); for camnet's own TLS give zenoh.router_endpoint as tcp/HOST:PORT "
                             "and set security.tls")

    def digest(self) -> str:
        """What every host of a run must agree on, in 16 hex digits: the
        whole config but [zenoh] and [security], which are each host's own
        (the world sends it with its roster; a joining host checks it)."""
        text = json.dumps(self.model_dump(mode="json", exclude={"zenoh", "security"}), sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def check_request(self, action: str, robot: str, args: list[str]) -> None:
        """Raise ValueError, with the reason, for a run-time request
        (`camnet inject`) this scenario cannot carry out, or whose robots
        and groups are not of the form its action takes."""
        if action not in self.EVENTS:
            raise ValueError(f"{action} is not available in a {self.scenario} run (one of {', '.join(self.EVENTS)})")
        check_request_form(action, robot, args)
        if action == "add":
            self.added_robot(robot, args)
            if self.secured and robot not in self.credentialed_ids:
                raise ValueError(f"{robot} has no credentials in this secured run: it can join only as one of "
                                 f"{', '.join(self.credentialed_ids)} (list more in security.spare_ids)")

    def check_request_robots(self, action: str, robot: str, args: list[str], present: list[str]) -> None:
        """Raise ValueError when a request names a robot that is not in the
        world now (`present`): the world's own check of a request."""
        named = [robot] if action in ROBOT_EVENTS else []
        if action in ("cut", "restore"):
            named += args[:1]
        if action == "partition":
            named += [r for g in args for r in g.split(",")]
        unknown = [r for r in named if r not in present]
        if unknown:
            raise ValueError(f"{', '.join(unknown)}: not in the world (robots now: {', '.join(present) or 'none'})")

    def added_robot(self, robot_id: str, args: list[str]) -> Any:
        """The robot an `add` request brings; raises ValueError naming what
        is wrong (scenarios without joins refuse every add)."""
        raise ValueError(f"add is not available in a {self.scenario} run")


class SteppedTeam(Team):
    """What the configs of stepped scenarios share: the scenario's own table
    (`section`, named like the scenario) with `dt`, `method` and `lockstep`;
    robots with an optional own `method`; the run's length in steps; events
    without joins."""

    EVENTS = tuple(e for e in EVENTS if e != "add")

    @property
    def section(self) -> Any:
        return getattr(self, self.scenario)

    @property
    def dt(self) -> float:
        return float(self.section.dt)

    @property
    def tick_s(self) -> float:
        return self.dt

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
        """Raise ValueError for what no stepped run can use: `check_events`,
        and a run shorter than one `step`."""
        self.check_events()
        if self.steps < 1:
            raise ValueError(f"run.duration_s = {self.run.duration_s} is shorter than one {step} "
                             f"({self.scenario}.dt = {self.dt})")


def format_error(err: ValidationError, source: str) -> str:
    """pydantic's errors as lines `key: message` under the file's name."""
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


def override_value(raw: str) -> Any:
    """A `--set KEY=VALUE` value: read as TOML (3, 0.5, true, "text", [1, 2]), else a bare word as a string."""
    try:
        return tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        return raw


def read_toml(path: str | Path, overrides: dict[str, Any] | None = None) -> dict[str, Any]:
    """A config file's raw data with dotted-key overrides applied."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such config file") from None
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{path}: not valid TOML: {err}") from None
    for key, value in (overrides or {}).items():
        set_key(data, key, value)
    return data


M = TypeVar("M", bound=BaseModel)


def parse(model: type[M], data: dict[str, Any], source: str = "<config>") -> M:
    """Validate raw config data as `model`; ConfigError names file and keys."""
    try:
        return model.model_validate(data)
    except ValidationError as err:
        raise ConfigError(format_error(err, source)) from None


def load(model: type[M], path: str | Path, overrides: dict[str, Any] | None = None) -> M:
    """Read a TOML file as `model` (a scenario that knows its own model)."""
    return parse(model, read_toml(path, overrides), str(path))


SHIPPED = Path(__file__).resolve().parents[1] / "configs"  # camnet/configs/ installed, configs/ in a checkout


def shipped_config(name: str) -> Path:
    """A scenario file that ships with camnet (configs/NAME), installed or in the checkout."""
    path = SHIPPED / name
    if not path.is_file():
        raise ConfigError(f"{name}: not among the configs shipped with camnet (in {SHIPPED})")
    return path
