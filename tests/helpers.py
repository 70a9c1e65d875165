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
import pytest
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


def sim_folder(cfg, root: Path) -> Path:
    """cfg run by `camnet sim` into root: its run folder."""
    from camnet.sim import run_sim

    return root / run_sim(cfg, runs_root=root, quiet=True)["run_id"]


def recorded_entities(rrd: Path) -> set[str]:
    """Entity paths in a recording, read back with Rerun's own reader."""
    return {chunk.entity_path for chunk in RrdReader(rrd).stream()}


# Tolerances of check_stages, from where each difference comes from:
QUADRATURE_TOL = 0.002  # the world's H is midpoint quadrature on a 2 cm grid, wrong only in the cells the
# discs' edges cut, with errors that mostly cancel: at most 0.04 % over 200 random teams (test_coverage_exact)
EQUILIBRIUM_TOL = 0.003  # the controller descends a gradient sampled on a 4 cm grid and 2 cm boundary points,
# from poses with 5 mm noise, so it rests a little off the exact minimum: 0.01-0.13 % in the indoor runs
RISE_TOL = 0.01  # a removal's rise is read from samples 0.5 s apart while the others move, each with the
# quadrature's error on an H five times the rise: within 0.1 % in the indoor runs


def stage_positions(rows, t_s: float) -> dict[str, list[float]]:
    """Each robot's last recorded (x, y, z) at or before world time t_s (robots present then)."""
    out: dict[str, dict[str, float]] = {}
    for t, src, name, v in sorted(rows):
        if src == "world" and t <= t_s + 1e-9 and name[:4] in ("x_m/", "y_m/", "z_m/"):
            out.setdefault(name[4:], {})[name[0]] = v
    return {r: [p["x"], p["y"], p["z"]] for r, p in out.items() if len(p) == 3}


def check_stages(run_dir: Path, n_stages: int) -> list[dict]:
    """A coverage run's stages: H falls in each, rises at each removal; and
    for circular cameras over one polygon of constant phi (the indoor runs),
    against an independent computation (tests/exact_coverage.py, exact
    areas): the recorded H is the exact H of
    the recorded positions; each stage ends at the local minimum of the exact
    H reached from its start (Schwager et al. Fig. 11: the cost settles in
    every stage); each removal raises H by what taking that camera out of
    the exact H predicts."""
    import math

    from exact_coverage import equilibrium, exact_H

    stages = json.loads((run_dir / "summary.json").read_text())["stages"]
    assert len(stages) == n_stages, stages
    for s in stages:
        assert s["H_end"] < s["H_start"], f"stage {s['stage']} did not lower H: {s}"
    for prev, nxt in zip(stages, stages[1:]):
        assert nxt["H_start"] > prev["H_end"] and nxt["n_robots"] < prev["n_robots"], "H rises when a robot leaves"
    cfg = registry.load_config(run_dir / "config.toml")
    env = cfg.world.environment
    if cfg.camera.model != "circular" or len(env.polygons) != 1 or env.bumps or env.raster is not None:
        return stages  # exact_coverage covers circular cameras over one polygon of constant phi only
    (poly,) = env.polygons
    cam = cfg.camera

    def H(states) -> float:
        return exact_H(states, poly.vertices, poly.phi, a=cam.a, b=cam.b_m,
                       half_angle_rad=math.radians(cam.half_angle_deg), w=cam.w_m2)

    rows = read_metrics(run_dir)
    left = left_times(run_dir)
    for k, s in enumerate(stages):
        end = stage_positions(rows, s["t_end_s"])
        team = {r: p for r, p in end.items() if r not in left or left[r] > s["t_end_s"]}
        assert len(team) == s["n_robots"], (team, s)
        H_end = H(list(team.values()))
        assert H_end == pytest.approx(s["H_end"], rel=QUADRATURE_TOL), f"stage {k + 1}'s H"
        start = stage_positions(rows, s["t_start_s"])
        _, H_star = equilibrium([start[r] for r in team], H, (cfg.controller.z_min_m, cfg.controller.z_max_m))
        assert H_end <= H_star * (1 + EQUILIBRIUM_TOL), \
            f"stage {k + 1} ended at H {H_end:.5e}, the equilibrium from its start is {H_star:.5e}: not converged"
        if k + 1 < len(stages):
            nxt = stages[k + 1]
            gone = [r for r in team if r in left and left[r] <= nxt["t_start_s"]]
            assert gone and nxt["n_robots"] == len(team) - len(gone)
            predicted = H([p for r, p in team.items() if r not in gone]) - H(list(team.values()))
            assert nxt["H_start"] - s["H_end"] == pytest.approx(predicted, rel=RISE_TOL), \
                f"the removal of {gone} raised H by {nxt['H_start'] - s['H_end']:.3e}, predicted {predicted:.3e}"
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


def camnet_command(*args: str, timeout_s: float) -> tuple[int, str]:
    """`python -m camnet ARGS` to its end: its exit code and its output (stdout
    and stderr). In a process group of its own, killed with everything it
    started (its run's processes die with their launcher) if it outlasts the
    timeout."""
    proc = subprocess.Popen([sys.executable, "-m", "camnet", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, process_group=0)
    try:
        out, _ = proc.communicate(timeout=timeout_s)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    return proc.returncode, out


def wait_until(predicate, timeout_s: float, what: str, poll_s: float = 0.05):
    """Poll `predicate` until it returns something true, and return that; an
    AssertionError naming `what` once `timeout_s` [s wall] have passed
    without. For tests that wait for a condition instead of sleeping a
    fixed time and hoping it held by then."""
    deadline = time.monotonic() + timeout_s
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() >= deadline:
            raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
        time.sleep(poll_s)


def world_time_s(run_dir: Path) -> float:
    """The world time [s] of the run's latest recorded metric (0 before any)."""
    return max((t for t, *_ in read_metrics(run_dir)), default=0.0)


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
                if "camnet.forkserver" in cmd:  # a forked agent reads as its server: look at its log's path
                    cmd += " " + " ".join(f.path for f in p.open_files())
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


def screen(raw: str) -> list[str]:
    """What a terminal shows after `raw`: the lines, with carriage returns
    (back to the line's start), ESC[2K (the line cleared) and newlines
    carried out as a VT100 does. A model of the terminal, not of camnet."""
    lines, line, col = [], [], 0
    i = 0
    while i < len(raw):
        if raw.startswith("\x1b[2K", i):
            line, i = [" "] * len(line), i + 4
            continue
        ch = raw[i]
        if ch == "\r":
            col = 0
        elif ch == "\n":
            lines.append("".join(line).rstrip())
            line, col = [], 0
        else:
            line[col:col + 1] = [ch]
            col += 1
        i += 1
    return lines + ["".join(line).rstrip()]
