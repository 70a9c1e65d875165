"""The scenario interface: what one scenario (a package under scenarios/)
gives the runtime, behind one small class.

A scenario is one package under `scenarios/` whose `SCENARIO` is an
instance of a `Scenario` subclass; `camnet.registry` maps the config's
`scenario = "..."` to it. The runtime (launcher, world and agent processes,
monitor, sim runner, inject, view, CLI) reaches a scenario only through
these methods. Each method imports what it needs when it is called, so a
process pays only for the parts it uses (an agent process never imports
the recorder or matplotlib).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

if TYPE_CHECKING:
    import rerun as rr

    from camnet.mesh.wire import Codec
    from camnet.runtime.config import Team
    from camnet.runtime.recorder import Recorder
    from camnet.runtime.sides import Mode, RobotSide, WorldSide


@dataclass(frozen=True)
class Endpoint:
    """A SITL vehicle endpoint the launcher starts for a robot before the
    world (`python -m camnet.vehicle_links.sitl_quad`)."""

    robot: str
    sysid: int
    params: dict[str, float] = field(default_factory=dict)  # autopilot parameters set at its start


class Trials(Protocol):
    """What an experiment is given to run its trials (`camnet.experiments`)."""

    mode: str  # "sim" (in process, virtual time) or "up" (distributed, real time)
    quick: bool  # the short form the tests run
    trials: int | None  # --trials, or None for the experiment's own number
    runs_root: Path  # where the experiment's folder goes
    params: dict[str, Any]  # --param KEY=VALUE, for experiments that take them

    def say(self, text: str) -> None:
        """Progress, on stderr."""
        ...

    def run_folder(self, cfg: Team, root: Path) -> Path:
        """Run cfg to its end in the trials' mode; its run folder under root."""
        ...

    def simulate(self, cfg: Team) -> Any:
        """cfg as a `camnet.sim.SimRun` to step by hand (`start`, `tick`)."""
        ...


@dataclass(frozen=True)
class Experiment:
    """One of a paper's experiments as a command: `camnet experiment NAME`."""

    name: str
    figure: str  # which figure of the paper it stands beside
    run: Callable[[Trials], dict[str, Any]]  # its trials; returns the summary it wrote
    takes_params: bool = False  # accepts --param


class Scenario:
    """A scenario's parts. Subclasses set the class attributes and override
    what the scenario has; the defaults are a scenario without vehicles or
    experiments."""

    name: str  # the config's `scenario = "..."`
    mode: Mode  # the world runtime's mode (`camnet.runtime.sides`)
    SENSE: str  # the message kind of the world's readings to a robot
    REPLY: str  # the message kind of a robot's reply to the world

    def config_model(self) -> type[Team]:
        """The config's pydantic model."""
        raise NotImplementedError

    def codec(self) -> Codec:
        """The run's wire format: camnet's message kinds and the scenario's."""
        raise NotImplementedError

    def world(self, cfg: Any, *, vehicle_urls: Mapping[str, str] | None = None, live: bool = False) -> WorldSide:
        """The world side. `live`: in the world process of `camnet up`
        (vehicles over MAVLink, SITL endpoints at `vehicle_urls`), else in
        `camnet sim`."""
        raise NotImplementedError

    def robot(self, cfg: Any, robot_id: str, *, controls: str = "", joined: int = 0) -> RobotSide:
        """Robot `robot_id`'s side; `joined` > 0 for a robot added during the
        run (at that roster version, moving `controls`)."""
        raise NotImplementedError

    def recorder(self, cfg: Any, run_dir: Path, rec: rr.RecordingStream) -> Recorder:
        """What the monitor and `camnet sim` record: the scenario's entities and layout."""
        raise NotImplementedError

    def summarize(self, cfg: Any, run_dir: Path) -> dict[str, Any]:
        """The end-of-run summary from the run folder (also written to summary.json)."""
        raise NotImplementedError

    def format_summary(self, summary: dict[str, Any]) -> str:
        """The summary as the terminal shows it."""
        raise NotImplementedError

    def plot(self, run_dir: Path, cfg: Any, summary: dict[str, Any]) -> Path:
        """The run's figure, in the run folder."""
        raise NotImplementedError

    def headline(self, summary: Mapping[str, Any]) -> str:
        """A run's result in a few words, from its summary.json (`camnet runs`)."""
        return ""

    def figures(self, summary: Mapping[str, Any]) -> dict[str, float]:
        """A run's result as named numbers, from its summary (a sweep's columns)."""
        return {}

    def progress(self, metrics: Mapping[str, Any]) -> str:
        """A few words on how the run goes, from the world's metrics."""
        n = metrics.get("n_robots")
        return f"robots {n:.0f}" if isinstance(n, float) else ""

    def endpoints(self, cfg: Any) -> list[Endpoint]:
        """The SITL vehicle endpoints `camnet up` starts for cfg."""
        return []

    def experiments(self) -> dict[str, Experiment]:
        """The paper's experiments, by name."""
        return {}


def mean_std(values: list[float]) -> dict[str, float]:
    """Mean and sample standard deviation (0 for one value), as experiments report them."""
    a = np.asarray(values, float)
    return {"mean": float(a.mean()), "std": float(a.std(ddof=1)) if len(a) > 1 else 0.0}
