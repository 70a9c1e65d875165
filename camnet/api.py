"""camnet from Python, for scripted studies: load a config with overrides,
run it (`sim`: one process, virtual time; `up`: one process per robot, real
time), and read its run folder back as typed objects.

    from camnet import api

    cfg = api.load(path, {"run.seed": 3, "run.duration_s": 60})   # a config file, as --set overrides it
    run = api.sim(cfg)                       # or api.up(cfg)
    run.metrics.world("n_robots")            # (n, 2) array: t [s], value
    [e.t_s for e in run.events if e.action == "left"]
    run.figures                              # the scenario's result as named numbers
    api.open_run("latest").summary

`sweep` runs a config once per combination of values (`camnet sweep` is
built on it); `sweep_values` reads the CLI's `1..10` and `a,b,c` forms.
"""

from __future__ import annotations

import itertools
import json
import signal
import subprocess
import sys
import tempfile
import tomllib
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
import tomli_w

from camnet import registry
from camnet.runtime.config import Team, override_value
from camnet.runtime.runfolder import RUNS_DIR, find_run_dir, read_events, read_metrics

__all__ = ["Event", "Metrics", "Run", "RunFailed", "load", "open_run", "sim", "sweep", "sweep_values", "up"]


class RunFailed(RuntimeError):
    """A `camnet up` that ended with a non-zero exit code (its run folder, if one was made, in `run_dir`)."""

    def __init__(self, message: str, run_dir: Path | None) -> None:
        super().__init__(message)
        self.run_dir = run_dir


@dataclass(frozen=True)
class Event:
    """One line of events.jsonl: at world time `t_s`, `source` did or saw `action` to `robot`."""

    t_s: float
    source: str
    action: str
    robot: str = ""
    detail: str = ""


@dataclass(frozen=True)
class Metrics:
    """metrics.csv: every (t, source, metric, value) row, and each series as a numpy array."""

    rows: list[tuple[float, str, str, float]]

    def names(self, source: str | None = None) -> list[str]:
        """The metric names (of `source`'s rows only, if given)."""
        return sorted({n for _, src, n, _ in self.rows if source is None or src == source})

    def sources(self) -> list[str]:
        """Who wrote rows: `world`, and robot ids for the robots' own metrics."""
        return sorted({src for _, src, _, _ in self.rows})

    def series(self, name: str, source: str = "world") -> np.ndarray:
        """(n, 2) float array of `source`'s `name` in time order: columns t [s] and value."""
        pts = sorted((t, v) for t, src, n, v in self.rows if src == source and n == name)
        return np.array(pts, dtype=float).reshape(-1, 2)

    def world(self, name: str) -> np.ndarray:
        """The world's series `name` (H, n_robots, team_beta, ...)."""
        return self.series(name, "world")

    def per_source(self, name: str) -> dict[str, np.ndarray]:
        """Series `name` of every source that wrote it (e.g. a metric each robot writes)."""
        return {src: self.series(name, src) for src in sorted({s for _, s, n, _ in self.rows if n == name})}


@dataclass(frozen=True)
class Run:
    """A run folder (`runs/<run_id>/`), read when asked."""

    dir: Path

    @property
    def id(self) -> str:
        return self.dir.name

    @cached_property
    def info(self) -> dict[str, Any]:
        """run.json: mode, provenance (version, commit, command line, config hash), pids."""
        return dict(json.loads((self.dir / "run.json").read_text()))

    @cached_property
    def config(self) -> Team:
        """The run's resolved config, as its scenario's model."""
        return registry.load_config(self.dir / "config.toml")

    @property
    def events(self) -> list[Event]:
        """events.jsonl, in the order written (a line cut short by a process that died is skipped)."""
        out = []
        for e in read_events(self.dir):
            try:
                out.append(Event(float(e["t_s"]), str(e["source"]), str(e["action"]), str(e.get("robot", "")),
                                 str(e.get("detail", ""))))
            except (KeyError, TypeError, ValueError):
                continue
        return out

    @property
    def metrics(self) -> Metrics:
        return Metrics(read_metrics(self.dir))

    @property
    def summary(self) -> dict[str, Any]:
        """summary.json; {} for a run that ended without one (killed, or still running)."""
        path = self.dir / "summary.json"
        return dict(json.loads(path.read_text())) if path.exists() else {}

    @property
    def figures(self) -> dict[str, float]:
        """The result as named numbers (the scenario's `figures`): what a sweep tabulates."""
        summary = self.summary
        return registry.get(self.scenario).figures(summary) if summary else {}

    @property
    def headline(self) -> str:
        summary = self.summary
        return registry.get(self.scenario).headline(summary) if summary else ""

    @cached_property
    def scenario(self) -> str:
        return str(tomllib.loads((self.dir / "config.toml").read_text()).get("scenario", registry.DEFAULT))


def load(path: str | Path, overrides: Mapping[str, Any] | None = None) -> Team:
    """A config file with dotted-key overrides (`{"run.seed": 3}`, as `--set`), validated:
    ConfigError names the file and the key."""
    return registry.load_config(path, dict(overrides or {}))


def open_run(run_id: str = "latest", runs_dir: str | Path = RUNS_DIR) -> Run:
    """A run by id (`latest`: the newest) under `runs_dir`, or a run folder's path."""
    path = Path(run_id)
    if (path / "run.json").exists():
        return Run(path)
    return Run(find_run_dir(run_id, Path(runs_dir)))


def sim(cfg: Team, *, runs_dir: str | Path = RUNS_DIR, report: bool = False) -> Run:
    """Run `cfg` to its end in this process, in virtual time (`camnet sim`);
    `report`: print the summary and draw the plot, as the command does."""
    from camnet.sim import run_sim

    return Run(Path(run_sim(cfg, runs_root=Path(runs_dir), quiet=not report)["run_dir"]))


def up(cfg: Team, *, runs_dir: str | Path = RUNS_DIR, args: Iterable[str] = (), quiet: bool = True,
       timeout_s: float | None = None) -> Run:
    """Run `cfg` distributed (`camnet up`): a `camnet up` process of its own,
    so its processes, signals and Ctrl-C stay out of the caller's; `args`
    more of the command's options (e.g. `["--web"]`); `quiet`: its terminal
    output captured (kept in the exception on a failure) instead of shown.
    Raises RunFailed on a non-zero exit or a run that did not complete (its
    run folder, where one was made, in the exception)."""
    root = Path(runs_dir)
    before = set(root.glob("*")) if root.exists() else set()
    with tempfile.TemporaryDirectory(prefix="camnet-up-") as tmp:
        config = Path(tmp) / f"{cfg.run.name}.toml"
        config.write_text(tomli_w.dumps(cfg.model_dump(mode="python", exclude_none=True)))
        cmd = [sys.executable, "-m", "camnet", "up", str(config), "--runs-dir", str(root), *args]
        out = subprocess.PIPE if quiet else None
        # a session of its own: the caller's Ctrl-C or timeout becomes the launcher's orderly stop, never a SIGKILL
        proc = subprocess.Popen(cmd, stdout=out, stderr=out, text=True, stdin=subprocess.DEVNULL,
                                start_new_session=True)
        try:
            stdout, stderr = proc.communicate(timeout=timeout_s)
        except (KeyboardInterrupt, subprocess.TimeoutExpired):
            proc.send_signal(signal.SIGINT)
            proc.communicate(timeout=60)
            raise
    run_dir = _run_folder(root, stdout or "", before)
    if proc.returncode != 0:
        tail = "\n".join((stdout or "").splitlines()[-15:] + (stderr or "").splitlines()[-15:])
        raise RunFailed(f"camnet up of {cfg.run.name} exited with code {proc.returncode}"
                        + (f" (run folder {run_dir})" if run_dir else "") + (f":\n{tail}" if tail else ""), run_dir)
    if run_dir is None:
        raise RunFailed(f"camnet up of {cfg.run.name} made no run folder under {root}", None)
    ended = Run(run_dir).summary.get("ended", {})
    if ended.get("status") != "completed":
        raise RunFailed(f"camnet up of {cfg.run.name} did not complete: {ended.get('status')} "
                        f"({ended.get('detail')}), run folder {run_dir}", run_dir)
    return Run(run_dir)


def _run_folder(root: Path, said: str, before: set[Path]) -> Path | None:
    """The run folder a `camnet up` named in its first line ("camnet: run <id>: ..."); where its output
    was not captured, the one folder that appeared while it ran (None if not exactly one)."""
    for line in said.splitlines():
        if line.startswith("camnet: run ") and ":" in line[len("camnet: run "):]:
            path = root / line[len("camnet: run "):].split(":", 1)[0]
            if (path / "run.json").exists():
                return path
    made = [p for p in set(root.glob("*")) - before if (p / "run.json").exists()]
    return made[0] if len(made) == 1 and not said else None


def sweep_values(raw: str) -> list[Any]:
    """The values of one swept key, from the CLI's form: `1..10` (integers,
    both ends included), `a,b,c` (each a TOML value or a bare word), a TOML
    array or one value (`[1, 2]` is one value: a list)."""
    lo, sep, hi = raw.partition("..")
    if sep and _is_int(lo) and _is_int(hi):
        a, b = int(lo), int(hi)
        if b < a:
            raise ValueError(f"{raw!r}: a range runs upwards, e.g. 1..10")
        return list(range(a, b + 1))
    if raw.lstrip().startswith("[") or "," not in raw:
        return [override_value(raw)]
    return [override_value(part.strip()) for part in raw.split(",")]


def _is_int(text: str) -> bool:
    return text.strip().lstrip("-").isdigit()


@dataclass
class SweepPoint:
    """One run of a sweep: the values it was given, its run (None when it failed) and why it failed."""

    values: dict[str, Any]
    run: Run | None = None
    error: str = ""
    figures: dict[str, float] = field(default_factory=dict)


def sweep(path: str | Path, grid: Mapping[str, list[Any]], *, overrides: Mapping[str, Any] | None = None,
          mode: str = "sim", runs_dir: str | Path = RUNS_DIR,
          progress: Callable[[int, int, SweepPoint], None] | None = None) -> list[SweepPoint]:
    """Run the config at `path` once per combination of `grid`'s values (its
    keys dotted config keys, as `--set`), each with `overrides` too, in
    `mode` (`sim` or `up`); every combination is checked before the first
    runs. A run that fails is kept as a point with its error, and the sweep
    goes on. `progress(k, n, point)` after each."""
    if mode not in ("sim", "up"):
        raise ValueError(f"mode {mode!r}: sim or up")
    keys = list(grid)
    combos = [dict(zip(keys, vals, strict=True)) for vals in itertools.product(*(grid[k] for k in keys))]
    configs = [load(path, {**(overrides or {}), **combo}) for combo in combos]  # a bad value fails here, at once
    points = []
    for k, (combo, cfg) in enumerate(zip(combos, configs, strict=True)):
        point = SweepPoint(combo)
        try:
            point.run = sim(cfg, runs_dir=runs_dir) if mode == "sim" else up(cfg, runs_dir=runs_dir)
            point.figures = point.run.figures
        except RunFailed as err:
            point.run = Run(err.run_dir) if err.run_dir else None
            point.error = str(err).splitlines()[0]
        except (ValueError, RuntimeError, OSError, ArithmeticError) as err:  # one run's fault, not the sweep's
            point.error = f"{type(err).__name__}: {err}".splitlines()[0]
        points.append(point)
        if progress:
            progress(k + 1, len(combos), point)
    return points
