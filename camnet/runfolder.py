"""The run folder runs/<run_id>/ and its files.

config.toml (resolved), run.json (how to reach the run), events.jsonl,
metrics.csv, recording.rrd, summary.json and logs/. Files are appended and
flushed as a run goes, so a process that dies loses nothing already written.
"""

from __future__ import annotations

import csv
import json
import math
import secrets
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

import tomli_w

from camnet.config import Config

RUNS_DIR = Path("runs")
MERGE_DEPARTURES_S = 2.0  # team changes closer than this end one stage together
TEAM_CHANGES = ("left", "added")  # the world's events that cut a stage


def new_run_id(name: str) -> str:
    return f"{time.strftime('%Y%m%d-%H%M%S')}-{name}-{secrets.token_hex(2)}"


def write_summary(folder: Path, summary: dict[str, Any]) -> None:
    """A run's or an experiment's summary.json."""
    (folder / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")


def new_experiment_dir(runs_root: Path, name: str, quick: bool) -> Path:
    """An experiment's folder, `runs_root/<id>` (its runs go below it)."""
    exp_dir = runs_root / new_run_id(name + ("-quick" if quick else ""))
    exp_dir.mkdir(parents=True)
    return exp_dir


def create_run_dir(cfg: Config, run_id: str, root: Path = RUNS_DIR) -> Path:
    run_dir = root / run_id
    (run_dir / "logs").mkdir(parents=True, exist_ok=False)
    (run_dir / "config.toml").write_text(tomli_w.dumps(cfg.model_dump(mode="python", exclude_none=True)))
    return run_dir


def find_run_dir(run_id: str, root: Path = RUNS_DIR) -> Path:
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


def stage_summary(run_dir: Path) -> dict[str, Any]:
    """H at the start and end of each stage; stages are cut where the team
    changes: a robot leaves the world (remove, kill, freeze) or joins it
    (add). Changes within MERGE_DEPARTURES_S of each other are one cut: the
    stage before ends at the first, the next starts after the last. Written
    to summary.json."""
    rows = read_metrics(run_dir)
    H = sorted((t, v) for t, src, name, v in rows if src == "world" and name == "H")
    n_rob = sorted((t, v) for t, src, name, v in rows if src == "world" and name == "n_robots")
    cuts = sorted(
        e["t_s"] for e in read_events(run_dir) if e.get("source") == "world" and e.get("action") in TEAM_CHANGES
    )
    groups: list[list[float]] = []
    for t in cuts:
        if groups and t - groups[-1][-1] <= MERGE_DEPARTURES_S:
            groups[-1].append(t)
        else:
            groups.append([t])
    stages = []
    if H:
        starts = [H[0][0]] + [g[-1] for g in groups]
        ends = [g[0] for g in groups] + [H[-1][0] + 1e-9]
        for lo, hi in zip(starts, ends):
            seg = [(t, v) for t, v in H if lo <= t < hi]
            if not seg:
                continue
            robots = [v for t, v in n_rob if lo <= t < hi]
            stages.append(
                {
                    "stage": len(stages) + 1,
                    "t_start_s": seg[0][0],
                    "t_end_s": seg[-1][0],
                    "n_robots": int(robots[-1]) if robots else None,
                    "H_start": seg[0][1],
                    "H_end": seg[-1][1],
                    "H_end_over_start": seg[-1][1] / seg[0][1] if seg[0][1] else math.nan,
                }
            )
    summary = {"run_id": run_dir.name, "stages": stages}
    write_summary(run_dir, summary)
    return summary


def format_summary(summary: dict[str, Any]) -> str:
    lines = [f"run {summary['run_id']}: coverage cost H by stage"]
    lines.append("  stage  robots   t_start   t_end      H_start       H_end   end/start")
    for s in summary["stages"]:
        lines.append(
            f"  {s['stage']:>5}  {s['n_robots'] if s['n_robots'] is not None else '?':>6}  "
            f"{s['t_start_s']:7.1f}s {s['t_end_s']:6.1f}s  {s['H_start']:.4e}  {s['H_end']:.4e}"
            f"  {s['H_end_over_start']:9.3f}"
        )
    if not summary["stages"]:
        lines.append("  (no H samples were recorded)")
    return "\n".join(lines)
