"""Figures drawn from a run folder's files, in the style of the paper's;
and the Agg `plt` and `save` every figure of camnet uses (import them
inside the function that draws, so start-up does not pay for matplotlib)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from camnet.config import Config  # noqa: E402
from camnet.recorder import STATE_METRICS, robot_color  # noqa: E402
from camnet.runfolder import read_metrics  # noqa: E402
from camnet.world_sim.world import environment_from_config  # noqa: E402


def save(fig: Any, out: Path) -> Path:
    """Write a figure as PNG and free it."""
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def plot_coverage(run_dir: Path, cfg: Config, summary: dict) -> Path:  # type: ignore[type-arg]
    """coverage.png: H over time with the stages (cf. Fig. 11), and the team
    seen from above at the end of each stage (cf. Fig. 10)."""
    rows = read_metrics(run_dir)
    H = np.array(sorted((t, v) for t, src, name, v in rows if src == "world" and name == "H"))
    stages = summary["stages"]
    fig = plt.figure(figsize=(11, 7.5), constrained_layout=True)
    grid = fig.add_gridspec(2, max(1, len(stages)))
    ax = fig.add_subplot(grid[0, :])
    if len(H):
        ax.plot(H[:, 0], H[:, 1], color="black", lw=1.5, label="H (6), true states")
    for s in stages[1:]:
        ax.axvline(s["t_start_s"], color="grey", ls="--", lw=1)
    for s in stages:
        label = f"{s['n_robots']} robot" + ("" if s["n_robots"] == 1 else "s")
        ax.annotate(label, xy=((s["t_start_s"] + s["t_end_s"]) / 2, 1.0),
                    xycoords=("data", "axes fraction"), ha="center", va="top")
    ax.set_xlabel("world time [s]")
    ax.set_ylabel("coverage cost H")
    ax.set_title(f"{cfg.run.name}: cost by stage (dashed: the team changes)")
    ax.grid(alpha=0.3)

    env = environment_from_config(cfg)
    model = cfg.camera.model_()
    robots = cfg.all_robot_ids  # and any that joined at run time, in the recorder's colour order
    for _, src, name, _ in rows:
        rid = name.partition("/")[2]
        if src == "world" and name.startswith("x_m/") and rid not in robots:
            robots.append(rid)
    for k, s in enumerate(stages):
        sub = fig.add_subplot(grid[1, k])
        for ring in env.outlines():
            sub.plot(ring[:, 0], ring[:, 1], color="black", lw=1)
        t_end = s["t_end_s"]
        for rid in robots:
            names = STATE_METRICS[: model.state_dim]
            pos = {a: [v for t, src, name, v in rows if src == "world" and name == f"{a}/{rid}" and t == t_end]
                   for a in names}
            if not all(pos.values()):
                continue
            state = np.array([pos[a][0] for a in names])
            x, y, z = state[:3]
            color = np.array(robot_color(robots, rid)) / 255.0
            sub.add_patch(plt.Polygon(model.footprint(state), color=color, alpha=0.25))
            sub.plot([x], [y], "o", color=color)
            sub.annotate(f"{rid}\nz={z:.2f} m", (x, y), textcoords="offset points", xytext=(4, 4), fontsize=8)
        sub.set_aspect("equal")
        sub.set_title(f"end of stage {s['stage']} (t = {t_end:.0f} s)\nH = {s['H_end']:.3e}", fontsize=9)
        sub.set_xlabel("x [m]")
        if k == 0:
            sub.set_ylabel("y [m]")
    return save(fig, run_dir / "coverage.png")
