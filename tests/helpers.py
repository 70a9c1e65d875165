"""Shared checks on a run folder, used by the sim and the multi-process tests."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import psutil
from rerun.chunk import RrdReader

from camnet import registry
from camnet.runtime.runfolder import read_events, read_metrics
from camnet.sim import SimRun

SHORT_EVENTS = [
    {"t_s": 20.0, "action": "remove", "robot": "r3"},
    {"t_s": 40.0, "action": "remove", "robot": "r2"},
]


def load_as(path: str, cls: type, **overrides):
    """A config file (with dotted-key overrides), checked to load as `cls`."""
    cfg = registry.load_config(path, overrides)
    assert isinstance(cfg, cls), type(cfg)
    return cfg


def simulate(cfg) -> SimRun:
    """cfg as an in-process run to step by hand (`start`, `tick`), no recording."""
    return SimRun(cfg, registry.of(cfg))


def recorded_entities(rrd: Path) -> set[str]:
    """Entity paths in a recording, read back with Rerun's own reader."""
    return {chunk.entity_path for chunk in RrdReader(rrd).stream()}


def check_stages(run_dir: Path, n_stages: int) -> list[dict]:
    stages = json.loads((run_dir / "summary.json").read_text())["stages"]
    assert len(stages) == n_stages, stages
    for s in stages:
        assert s["H_end"] < s["H_start"], f"stage {s['stage']} did not lower H: {s}"
    for prev, nxt in zip(stages, stages[1:]):
        assert nxt["H_start"] > prev["H_end"], "H rises when a robot leaves"
        assert nxt["n_robots"] < prev["n_robots"]
    return stages


def left_times(run_dir: Path) -> dict[str, float]:
    return {e["robot"]: e["t_s"] for e in read_events(run_dir) if e["source"] == "world" and e["action"] == "left"}


def check_tables_drop(run_dir: Path, staleness_s: float, frame_s: float) -> None:
    """After a robot leaves, every other robot's table lets it go within the
    staleness bound (plus one report interval), and held it before."""
    rows = read_metrics(run_dir)
    left = left_times(run_dir)
    assert left, "no robot left the world"
    for gone, t_left in left.items():
        observers = {src for _, src, name, _ in rows if name == f"age/{gone}"}
        assert observers, f"nobody ever held {gone}"
        for obs in observers - set(left):
            seen = [t for t, src, name, _ in rows if src == obs and name == f"age/{gone}"]
            assert min(seen) < t_left, f"{obs} held {gone} before it left"
            assert max(seen) <= t_left + staleness_s + 2 * frame_s, (
                f"{obs} still held {gone} {max(seen) - t_left:.2f} s after it left"
            )


def central_differences(H, states, i: int, steps) -> np.ndarray:
    """dH/dp_i by central differences, one step per component of robot i."""
    fd = np.zeros(len(steps))
    for k, step in enumerate(steps):
        plus, minus = states.copy(), states.copy()
        plus[i, k] += step
        minus[i, k] -= step
        fd[k] = (H(plus) - H(minus)) / (2 * step)
    return fd


class Run:
    """`camnet up CONFIG ...` in a session of its own, and what it leaves."""

    def __init__(self, runs_dir: Path, *args: str, config: str = "configs/indoor_coverage.toml") -> None:
        self.runs_dir = runs_dir
        cmd = [sys.executable, "-m", "camnet", "up", config, "--runs-dir", str(runs_dir), *args]
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                     start_new_session=True, text=True)
        self.output = ""

    def inject(self, *args: str, timeout_s: float = 30.0) -> subprocess.CompletedProcess[str]:
        """`camnet inject RUN_ID ...` against this run."""
        return subprocess.run([sys.executable, "-m", "camnet", "inject", self.run_dir.name, *args,
                               "--runs-dir", str(self.runs_dir)], capture_output=True, text=True, timeout=timeout_s)

    @property
    def run_dir(self) -> Path:
        dirs = [p for p in self.runs_dir.iterdir() if (p / "run.json").exists()]
        assert len(dirs) == 1, dirs
        return dirs[0]

    def info(self) -> dict:
        return json.loads((self.run_dir / "run.json").read_text())

    def wait_for(self, predicate, timeout_s: float, what: str) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            try:
                if predicate():
                    return
            except (OSError, AssertionError, json.JSONDecodeError):
                pass
            if self.proc.poll() is not None:
                break
            time.sleep(0.1)
        raise AssertionError(f"timed out waiting for {what}")

    def started(self) -> bool:
        events = (self.run_dir / "events.jsonl").read_text()
        return '"action": "start"' in events

    def finish(self, timeout_s: float) -> int:
        try:
            self.output, _ = self.proc.communicate(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.kill_all()
            self.output, _ = self.proc.communicate()
            raise
        return self.proc.returncode

    def survivors(self) -> list[psutil.Process]:
        out = []
        for p in psutil.process_iter(["cmdline"]):
            try:
                cmd = " ".join(p.info["cmdline"] or [])
                if str(self.runs_dir) in cmd or any(
                    f"--run-id {run_id}" in cmd for run_id in [d.name for d in self.runs_dir.iterdir()]
                ):
                    if p.status() != psutil.STATUS_ZOMBIE:
                        out.append(p)
            except (psutil.NoSuchProcess, psutil.AccessDenied):
                continue
        return out

    def kill_all(self) -> None:
        try:
            os.killpg(self.proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        for p in self.survivors():
            p.kill()
