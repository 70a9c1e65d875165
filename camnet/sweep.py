"""`camnet sweep CONFIG --set KEY=VALUES ...`: a config run once per
combination of values (`camnet.api.sweep`), in sim or up mode.

Each `--set` whose value names several (`run.seed=1..10`, `mesh.selection=
deterministic,probabilistic`) is swept; one that names one is a plain
override. The sweep's folder, runs/<id>-sweep/, holds each run's folder,
sweep.csv (one row per run: the values, the run id, the scenario's figures),
summary.json, and where one key is swept over numbers, sweep.png (each
figure against it).
"""

from __future__ import annotations

import csv
import json
import math
import sys
from pathlib import Path
from typing import Any

from camnet.api import SweepPoint, sweep, sweep_values
from camnet.runtime.runfolder import new_run_id, write_summary


def run(config: Path, sets: dict[str, str], *, mode: str, runs_root: Path, duration: float | None) -> int:
    grid = {key: sweep_values(raw) for key, raw in sets.items()}
    fixed = {k: v[0] for k, v in grid.items() if len(v) == 1}
    swept = {k: v for k, v in grid.items() if len(v) > 1}
    if duration is not None:
        fixed["run.duration_s"] = duration
    if not swept:
        raise ValueError("nothing to sweep: give a --set with several values, e.g. --set run.seed=1..10 or "
                         "--set mesh.selection=deterministic,probabilistic")
    n = math.prod(len(v) for v in swept.values())
    folder = runs_root / new_run_id(config.stem + "-sweep")
    folder.mkdir(parents=True)
    print(f"sweep of {config}: {n} {mode} runs over " + ", ".join(f"{k} ({len(v)} values)" for k, v in swept.items())
          + f", into {folder}/", file=sys.stderr, flush=True)

    def progress(k: int, total: int, point: SweepPoint) -> None:
        what = point.error or (point.run.headline if point.run else "")
        print(f"  {k}/{total}  {_values(point.values)}  {what}", file=sys.stderr, flush=True)

    points = sweep(config, swept, overrides=fixed, mode=mode, runs_dir=folder, progress=progress)
    keys = list(swept)
    names = sorted({name for p in points for name in p.figures})
    with (folder / "sweep.csv").open("w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow([*keys, "run_id", *names, "error"])
        for p in points:
            writer.writerow([*(p.values[k] for k in keys), p.run.id if p.run else "",
                             *(repr(p.figures[nm]) if nm in p.figures else "" for nm in names), p.error])
    write_summary(folder, {"config": str(config), "mode": mode, "fixed": fixed, "swept": swept,
                           "runs": [{"values": p.values, "run_id": p.run.id if p.run else None,
                                     "figures": p.figures, "error": p.error} for p in points]})
    print(table(points, keys, names), flush=True)
    plot = plot_sweep(folder, points, keys, names)
    print(f"sweep folder: {folder}/  (sweep.csv, summary.json{', sweep.png' if plot else ''}; each run's folder: "
          f"camnet view RUN_ID --runs-dir {folder})")
    failed = sum(bool(p.error) for p in points)
    if failed:
        print(f"camnet: {failed} of {len(points)} runs failed (see the error column)", file=sys.stderr)
    return 1 if failed else 0


def _values(values: dict[str, Any]) -> str:
    return " ".join(f"{k}={json.dumps(v)}" for k, v in values.items())


def table(points: list[SweepPoint], keys: list[str], names: list[str]) -> str:
    """The sweep's rows as the terminal shows them."""
    head = [*keys, *names]
    rows = [[*(json.dumps(p.values[k]) for k in keys),
             *(f"{p.figures[n]:.4g}" if n in p.figures else ("failed" if p.error else "") for n in names)]
            for p in points]
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(head)]
    return "\n".join("  ".join(cell.rjust(w) for cell, w in zip(line, widths, strict=True))
                     for line in [head, *rows])


def plot_sweep(folder: Path, points: list[SweepPoint], keys: list[str], names: list[str]) -> Path | None:
    """sweep.png: each figure against the one swept key when it is numeric (none otherwise)."""
    if len(keys) != 1 or not names or not all(isinstance(p.values[keys[0]], int | float) for p in points):
        return None
    from matplotlib.ticker import MaxNLocator

    from camnet.runtime.plots import plt, save

    key = keys[0]
    fig, axes = plt.subplots(1, len(names), figsize=(4.2 * len(names), 3.4), squeeze=False)
    for ax, name in zip(axes[0], names, strict=True):
        pts = [(p.values[key], p.figures[name]) for p in points if name in p.figures]
        ax.plot([x for x, _ in pts], [y for _, y in pts], "o-", label=name)
        ax.set_xlabel(key)
        ax.set_ylabel(name)
        ax.ticklabel_format(axis="y", useOffset=False)  # the values themselves, not an offset from them
        if all(isinstance(p.values[key], int) for p in points):
            ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(f"sweep over {key} ({len(points)} runs)")
    fig.tight_layout()
    return save(fig, folder / "sweep.png")
