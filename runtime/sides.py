"""What a scenario plugs into the runtime: its world side and its robot side.

The world process (`world_sim.process`), the agent process
(`agents.process`) and `camnet sim` (`camnet.sim`) drive these two
interfaces and know nothing else of a scenario. A world side runs in one of
two modes of the same world runtime:

- `clock`: the world ticks every `dt_s`. At each tick it publishes what it
  observes at t (readings when they are due, truth and scores), then moves
  its truth to t + dt_s. Robots act on the world clock in their own time;
  a command they send (`TickOutput.cmd`) takes effect from the world's next
  tick.
- `stepped`: at each step the world moves everything by the replies the
  robots sent to its last readings (holding a late one), then publishes the
  readings of the new time; a robot answers each reading at once
  (`RobotSide.on_sense`). With `lockstep` the world waits for every reply
  before it steps, so a run does not depend on the machine's timing.

Both sides exchange wire messages of the scenario's own kinds (its
`Scenario.codec`): the world's readings (`Scenario.SENSE`) and the robots'
replies (`Scenario.REPLY`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal, Protocol

from camnet.mesh.node import MeshNode
from camnet.mesh.roster import Roster

Mode = Literal["clock", "stepped"]


@dataclass(frozen=True)
class TickOutput:
    """What a robot's `tick` gives the runtime to send."""

    air: bytes | None = None  # a mesh frame for every robot's radio
    cmd: dict[str, Any] | None = None  # the body of a reply to the world (clock mode: e.g. a waypoint)
    telemetry: dict[str, object] | None = None  # for the monitor, with its frame (a large team: 1 Hz)
    heard: list[str] = field(default_factory=list)  # robots whose frames this robot heard in its last frame


class RobotSide(Protocol):
    """One robot's controller and estimator with its mesh node, without I/O."""

    node: MeshNode

    def on_sense(self, t_s: float, body: Mapping[str, Any]) -> dict[str, Any] | None:
        """The world's readings (a validated `SENSE` body) at world time t_s;
        the reply's body, or None for none (clock mode, or readings dropped)."""
        ...

    def on_air(self, t_s: float, data: bytes, sender: str = "") -> None:
        """A mesh frame heard at t_s (the link emulator decides if it arrives),
        published under `sender`'s key (where known: the frame must claim it)."""
        ...

    def on_roster(self, version: int, slots: list[str]) -> None:
        """The world's TDMA slot table."""
        ...

    def next_wake_s(self, t_s: float) -> float:
        """When `tick` next has work: a slot, a delivery or a control step [s; world]."""
        ...

    def tick(self, t_s: float) -> TickOutput:
        """Whatever is due at t_s: the TDMA slot, deliveries, a control step."""
        ...


@dataclass(frozen=True)
class Notice:
    """Something the world side reports, for the event log: a robot
    `added` (with its slot), `waiting` for a slot, `refused`, `left`, a
    `vehicle` changing phase."""

    action: str
    robot: str = ""
    detail: str = ""


@dataclass
class Observation:
    """What the world publishes at world time `t_s`: each robot's readings
    (the bodies of `SENSE` messages), the `world` message's body for the
    monitor (`robots`: each robot's state, `metrics`, and `targets` where
    there are any), the `vehicle` message's body where robots fly
    vehicles, and notices for the event log."""

    t_s: float
    senses: dict[str, dict[str, Any]] = field(default_factory=dict)
    world: dict[str, Any] | None = None
    world_t_s: float | None = None  # the world message's own time, where it is older than t_s (metrics computed
    # off the tick path: the message goes out when they are done, with the time of the states they score)
    vehicles: dict[str, Any] | None = None
    notices: list[Notice] = field(default_factory=list)


class WorldSide(Protocol):
    """A scenario's truth, sensing and scoring, without I/O."""

    mode: Mode
    lockstep: bool  # stepped mode: wait for every reply before a step
    dt_s: float  # world time per tick [s]
    ticks: int  # how many ticks a run has
    roster: Roster | None  # the TDMA slot table, where robots can join during a run

    @property
    def t_s(self) -> float:
        """World time now [s]."""
        ...

    @property
    def robots(self) -> list[str]:
        """The robots in the world now."""
        ...

    @property
    def joining(self) -> list[str]:
        """Robots added that wait for a TDMA slot (a removal cancels the wait)."""
        ...

    def start(self) -> Observation:
        """What goes out before the first tick (stepped: the first readings)."""
        ...

    def observe(self) -> Observation:
        """Clock mode, at each tick: what the world publishes at t_s
        (joins admitted, readings and metrics when due)."""
        ...

    def advance(self) -> Observation:
        """Move the truth by one tick; stepped mode: the readings and scores
        at the new time."""
        ...

    def on_reply(self, robot: str, body: Mapping[str, Any]) -> None:
        """A robot's validated `REPLY` body."""
        ...

    def awaiting(self) -> list[str]:
        """Lockstep: the robots whose reply to the last readings is not in."""
        ...

    def remove(self, robot: str, why: str) -> list[Notice]:
        """Take a robot out of the world; what became of it (`left`, or
        `refused` for one that was waiting for a slot)."""
        ...

    def add(self, robot: str, args: list[str]) -> list[Notice]:
        """An `add` request: `added`, `waiting` or `refused` (with the reason)."""
        ...

    def readmit(self, robot: str) -> list[Notice]:
        """A robot taken out as lost whose agent is heard again (run.readmit_lost):
        back where it was (`added`, `waiting`), or `refused` with the reason."""
        ...

    def watch(self) -> tuple[list[Notice], list[tuple[str, str]]]:
        """Changes to report (a vehicle's phase), and robots that must leave
        (robot, why): a vehicle lost or failed."""
        ...

    def ready(self) -> tuple[bool, str]:
        """Whether the clock may start (every vehicle flying); what it waits for."""
        ...

    def ready_bound_s(self) -> float:
        """The longest `ready` may take to become true [s wall]."""
        ...

    def unready(self) -> list[tuple[str, str]]:
        """When that wait is over: the robots that are still not ready (robot, why)."""
        ...

    def end_notes(self) -> tuple[str, list[str]]:
        """For the end of the run: a phrase for the `end` event ("", or e.g.
        "4 late replies") and lines for the world's log."""
        ...

    def close(self) -> None:
        """Let go of what the world holds (land and release vehicles)."""
        ...


class WorldBase:
    """Defaults for a world side: no roster, no joins, no vehicles, nothing
    out at the start or between steps."""

    lockstep = False
    roster: Roster | None = None

    @property
    def joining(self) -> list[str]:
        return []

    @property
    def t_s(self) -> float:
        raise NotImplementedError

    def start(self) -> Observation:
        return Observation(self.t_s)

    def observe(self) -> Observation:
        return Observation(self.t_s)

    def awaiting(self) -> list[str]:
        return []

    def add(self, robot: str, args: list[str]) -> list[Notice]:
        return [Notice("refused", robot, "add is not available in this scenario")]

    def readmit(self, robot: str) -> list[Notice]:
        return [Notice("refused", robot, "its agent is heard again, but this scenario takes no robot back")]

    def watch(self) -> tuple[list[Notice], list[tuple[str, str]]]:
        return [], []

    def ready(self) -> tuple[bool, str]:
        return True, ""

    def ready_bound_s(self) -> float:
        return 0.0

    def unready(self) -> list[tuple[str, str]]:
        return []

    def end_notes(self) -> tuple[str, list[str]]:
        return "", []

    def close(self) -> None:
        return None
