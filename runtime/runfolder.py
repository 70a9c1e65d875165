"""The run folder runs/<run_id>/ and its files.

config.toml (resolved), run.json (how to reach the run, what made it), events.jsonl,
metrics.csv, recording.rrd, summary.json and logs/. Files are appended and
flushed as a run goes, so a process that dies loses nothing already written.
"""

from __future__ import annotations

import csv
import hashlib
import json
import platform
import secrets
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

import numpy as np
import tomli_w

from camnet.runtime.config import Team

RUNS_DIR = Path("runs")


def new_run_id(name: str) -> str:
    return f"{time.strftime('%Y%m%d-%H%M%S')}-{name}-{secrets.token_hex(2)}"


def provenance(run_dir: Path, version: str) -> dict[str, Any]:
    """What made a run, for its run.json: camnet's `version`, the git commit
    of the checkout it ran from (and whether it had changes) where it ran
    from one, the command line, the resolved config's SHA-256, Python and host."""
    source = Path(__file__).resolve().parent
    commit: str | None = None
    dirty: bool | None = None
    try:
        git = ["git", "-C", str(source)]
        # this very file tracked: camnet runs from a checkout (not from a wheel in a .venv inside some repository)
        subprocess.run([*git, "ls-files", "--error-unmatch", Path(__file__).name], capture_output=True, timeout=5,
                       check=True)
        commit = subprocess.run([*git, "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5,
                                check=True).stdout.strip() or None
        dirty = bool(subprocess.run([*git, "status", "--porcelain", "--untracked-files=no"], capture_output=True,
                                    text=True, timeout=5, check=True).stdout.strip())
    except (OSError, subprocess.SubprocessError):
        pass  # not a checkout (an installed wheel), or no git
    config = run_dir / "config.toml"
    return {
        "camnet_version": version,
        "git_commit": commit,
        "git_dirty": dirty,
        "command": sys.argv,
        "config_sha256": hashlib.sha256(config.read_bytes()).hexdigest() if config.exists() else None,
        "python": platform.python_version(),
        "host": platform.node(),
    }


def write_summary(folder: Path, summary: dict[str, Any]) -> None:
    """A run's or an experiment's summary.json."""
    (folder / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")


def new_experiment_dir(runs_root: Path, name: str, quick: bool) -> Path:
    """An experiment's folder, `runs_root/<id>` (its runs go below it)."""
    exp_dir = runs_root / new_run_id(name + ("-quick" if quick else ""))
    exp_dir.mkdir(parents=True)
    return exp_dir


def create_run_dir(cfg: Team, run_id: str, root: Path = RUNS_DIR) -> Path:
    run_dir = root / run_id
    (run_dir / "logs").mkdir(parents=True, exist_ok=False)
    (run_dir / "config.toml").write_text(tomli_w.dumps(cfg.model_dump(mode="python", exclude_none=True)))
    return run_dir


def run_dirs(root: Path = RUNS_DIR) -> list[Path]:
    """The run folders under `root` (those with a run.json), newest first."""
    return sorted((p for p in root.glob("*") if (p / "run.json").exists()), key=lambda p: p.name, reverse=True)


def find_run_dir(run_id: str, root: Path = RUNS_DIR) -> Path:
    """The folder of run `run_id` under `root`; `latest` is the newest run."""
    if run_id == "latest":
        newest = run_dirs(root)
        if not newest:
            raise FileNotFoundError(f"no runs under {root}/ yet")
        return newest[0]
    run_dir = root / run_id
    if not (run_dir / "run.json").exists():
        known = sorted(p.name for p in root.glob("*") if (p / "run.json").exists())[-5:]
        raise FileNotFoundError(
            f"no run {run_id!r} under {root}/ (recent: {', '.join(known) or 'none'})"
        )
    return run_dir


@dataclass
class RunFiles:
    """Append-only writers for events.jsonl and metrics.csv."""

    events: TextIO
    metrics: TextIO
    _csv: Any

    @classmethod
    def open(cls, run_dir: Path) -> RunFiles:
        events = (run_dir / "events.jsonl").open("a", buffering=1)
        metrics = (run_dir / "metrics.csv").open("a", newline="")
        writer = csv.writer(metrics)
        if metrics.tell() == 0:
            writer.writerow(["t_s", "source", "metric", "value"])
        return cls(events, metrics, writer)

    def event(self, t_s: float, source: str, action: str, robot: str = "", detail: str = "") -> None:
        rec = {"t_s": round(t_s, 4), "source": source, "action": action, "robot": robot, "detail": detail}
        self.events.write(json.dumps(rec) + "\n")

    def metric(self, t_s: float, source: str, name: str, value: float) -> None:
        self._csv.writerow([f"{t_s:.4f}", source, name, repr(float(value))])

    def flush(self) -> None:
        self.events.flush()
        self.metrics.flush()

    def close(self) -> None:
        self.events.close()
        self.metrics.close()


def append_event(run_dir: Path, t_s: float, source: str, action: str, robot: str = "", detail: str = "") -> None:
    """One event added to a run's events.jsonl by a process other than its
    recorder (the launcher, when the monitor is gone or the run has ended):
    one line in one write, so it does not interleave with the monitor's."""
    rec = {"t_s": round(t_s, 4), "source": source, "action": action, "robot": robot, "detail": detail}
    with (run_dir / "events.jsonl").open("a") as fh:
        fh.write(json.dumps(rec) + "\n")


def read_metrics(run_dir: Path) -> list[tuple[float, str, str, float]]:
    rows: list[tuple[float, str, str, float]] = []
    if not (run_dir / "metrics.csv").exists():
        return rows
    with (run_dir / "metrics.csv").open() as fh:
        for row in csv.DictReader(fh):
            try:
                rows.append((float(row["t_s"]), row["source"], row["metric"], float(row["value"])))
            except (KeyError, TypeError, ValueError):
                continue  # a line cut short by a process that died mid-write
    return rows


def read_events(run_dir: Path) -> list[dict[str, Any]]:
    out = []
    path = run_dir / "events.jsonl"
    if not path.exists():
        return out
    for line in path.read_text().splitlines():
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    return out


def world_series(rows: list[tuple[float, str, str, float]], name: str) -> np.ndarray:
    """The world's (t, value) rows of metric `name`, in time order, (n, 2)."""
    return np.array(sorted((t, v) for t, src, n, v in rows if src == "world" and n == name)).reshape(-1, 2)
