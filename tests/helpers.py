"""Shared checks on a run folder, used by the sim and the multi-process tests."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from rerun.chunk import RrdReader

from camnet.runfolder import read_events, read_metrics

SHORT_EVENTS = [
    {"t_s": 20.0, "action": "remove", "robot": "r3"},
    {"t_s": 40.0, "action": "remove", "robot": "r2"},
]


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
