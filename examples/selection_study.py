"""A study scripted with camnet's Python API: does the way each robot picks
the states it relays (Schwager et al.'s Algorithm 2, the probabilistic rule
(34), or simple flooding) change how the indoor team covers, and re-covers
after a robot is removed?

    .venv/bin/python examples/selection_study.py [--runs-dir DIR] [--seeds N]

Each method runs the indoor scenario for 40 s of world time in `camnet sim`
(virtual time, one process), r3 removed at 20 s, for each seed; the table
gives H (the coverage cost, lower is better) just before the removal and at
the end, as mean over the seeds. Swap `api.sim` for `api.up` to run every
robot as its own process in real time.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from camnet import api

CONFIG = Path(__file__).resolve().parent.parent / "configs" / "indoor_coverage.toml"
METHODS = ("deterministic", "probabilistic", "flooding")


def study(runs_dir: Path, seeds: int) -> dict[str, np.ndarray]:
    """Per method, an array (seeds x 2): H just before the removal, H at the end."""
    out = {}
    for method in METHODS:
        rows = []
        for seed in range(1, seeds + 1):
            cfg = api.load(CONFIG, {"run.seed": seed, "run.duration_s": 40.0, "mesh.selection": method,
                                    "events": [{"t_s": 20.0, "action": "remove", "robot": "r3"}]})
            run = api.sim(cfg, runs_dir=runs_dir)
            H = run.metrics.world("H")  # columns: t [s], H
            (removed,) = [e.t_s for e in run.events if e.action == "left" and e.robot == "r3"]
            before = H[H[:, 0] < removed][-1, 1]
            rows.append((before, H[-1, 1]))
        out[method] = np.array(rows)
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs-dir", type=Path, default=Path("runs"), help="where the run folders go (default runs/)")
    p.add_argument("--seeds", type=int, default=2, help="runs per method (default 2)")
    a = p.parse_args()
    results = study(a.runs_dir, a.seeds)
    print(f"{'selection':>14}  {'H before removal':>16}  {'H at the end':>12}  (mean of {a.seeds} seeds)")
    for method, rows in results.items():
        before, end = rows.mean(axis=0)
        print(f"{method:>14}  {before:16.4e}  {end:12.4e}")


if __name__ == "__main__":
    main()
