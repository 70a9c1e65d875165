"""`camnet experiment NAME`: one of the papers' experiments as a command.

The experiments belong to their scenarios (`Scenario.experiments`); this
module finds one by name and gives it what it runs its trials with
(`Trials`): the mode (`sim`, in process and virtual time; `up`, distributed
and real time), the quick form, the number of trials, where the folder goes
and a way to run a config to its end or to step it by hand. Each writes
runs/<id>/ with its trials' run folders, summary.json, metrics.csv and a
plot in the style of the paper's figure, and prints the summary.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from camnet import registry
from camnet.runtime.config import Team

MODES = ("sim", "up")


def _stderr(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


def up_run_dir(cfg: Team, root: Path) -> Path:
    """`camnet up` of cfg with its run folder under root; that folder."""
    from camnet.launcher import up

    before = set(root.glob("*")) if root.exists() else set()
    rc = up(cfg, runs_root=root)
    (new,) = set(root.glob("*")) - before
    if rc != 0:
        raise RuntimeError(f"camnet up of {cfg.run.name} exited with {rc}: see {new}/logs")
    return new


@dataclass
class Trials:
    """What an experiment runs its trials with (`camnet.runtime.scenario.Trials`)."""

    mode: str = "sim"
    quick: bool = False
    trials: int | None = None
    runs_root: Path = Path("runs")
    params: dict[str, Any] = field(default_factory=dict)
    progress: Callable[[str], None] = _stderr

    def say(self, text: str) -> None:
        self.progress(text)

    def run_folder(self, cfg: Team, root: Path) -> Path:
        if self.mode == "sim":
            from camnet.sim import run_sim

            return Path(run_sim(cfg, runs_root=root, quiet=True)["run_dir"])
        return up_run_dir(cfg, root)

    def simulate(self, cfg: Team) -> Any:
        from camnet.sim import SimRun

        return SimRun(cfg, registry.of(cfg))


def listing() -> str:
    """Every experiment, with its scenario and the figure it stands beside."""
    rows = [f"  {name:<26} {scenario.name:<9} {exp.figure}" + ("   (takes --param)" if exp.takes_params else "")
            for name, (scenario, exp) in registry.experiments().items()]
    return "\n".join(["experiments (camnet experiment NAME [--mode sim|up] [--quick]):", *rows])


def run_experiment(
    name: str,
    *,
    mode: str = "sim",
    quick: bool = False,
    trials: int | None = None,
    runs_root: Path = Path("runs"),
    say: Callable[[str], None] = _stderr,
    params: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Run experiment `name`; its summary (also in its folder's summary.json)."""
    if mode not in MODES:
        raise ValueError(f"--mode is {' or '.join(MODES)}")
    known = registry.experiments()
    if name not in known:
        raise ValueError(f"unknown experiment {name!r}; one of: {', '.join(known)}")
    _, exp = known[name]
    if params and not exp.takes_params:
        takers = [n for n, (_, e) in known.items() if e.takes_params]
        raise ValueError(f"--param: {name} takes none (the experiments that do: {', '.join(takers)})")
    return exp.run(Trials(mode, quick, trials, runs_root, dict(params or {}), say))
