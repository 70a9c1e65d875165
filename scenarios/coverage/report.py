"""The end of a coverage run, from its run folder (the same for `camnet up`
and `camnet sim`): H at the start and end of each stage (summary.json),
coverage.png, and the printed table.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from camnet.runtime.palette import STATE_METRICS, robot_color
from camnet.runtime.runfolder import read_events, read_metrics, write_summary
from camnet.scenarios.coverage.config import CoverageConfig

H_UNIT = "phi·m^4"  # H (6): h [m^2] times phi, integrated over Q [m^2]
MERGE_DEPARTURES_S = 2.0  # team changes closer than this end one stage together
TEAM_CHANGES = ("left", "added")  # the world's events that cut a stage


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


def plot_coverage(run_dir: Path, cfg: CoverageConfig, summary: dict[str, Any]) -> Path:
    """coverage.png: H over time with the stages (cf. Schwager et al. Fig.
    11), and the team seen from above at the end of each stage (cf. Fig. 10)."""
    from camnet.runtime.plots import plt, save

    rows = read_metrics(run_dir)
    H = np.array(sorted((t, v) for t, src, name, v in rows if src == "world" and name == "H"))
    stages = summary["stages"]
    if not len(H):
        raise ValueError("no H samples were recorded")
    fig = plt.figure(figsize=(11, 7.5), constrained_layout=True)
    grid = fig.add_gridspec(2, max(1, len(stages)))
    ax = fig.add_subplot(grid[0, :])
    ax.plot(H[:, 0], H[:, 1], color="black", lw=1.5, label="H (6), true states")
    for k, s in enumerate(stages[1:]):
        ax.axvline(s["t_start_s"], color="grey", ls="--", lw=1, label="the team changes" if k == 0 else None)
    for s in stages:
        label = f"{s['n_robots']} robot" + ("" if s["n_robots"] == 1 else "s")
        ax.annotate(label, xy=((s["t_start_s"] + s["t_end_s"]) / 2, 1.0),
                    xycoords=("data", "axes fraction"), ha="center", va="top")
    ax.set_xlabel("world time [s]")
    ax.set_ylabel(f"coverage cost H (6) [{H_UNIT}]")
    ax.set_title(f"{cfg.run.name}: cost by stage (cf. Schwager et al. Fig. 11)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower left")

    env = cfg.environment()
    model = cfg.camera.model_()
    robots = cfg.all_robot_ids  # and any that joined at run time, in the recorder's colour order
    for _, src, name, _ in rows:
        rid = name.partition("/")[2]
        if src == "world" and name.startswith("x_m/") and rid not in robots:
            robots.append(rid)
    for k, s in enumerate(stages):
        sub = fig.add_subplot(grid[1, k])
        for j, ring in enumerate(env.outlines()):
            sub.plot(ring[:, 0], ring[:, 1], color="black", lw=1, label="Q" if k == 0 and j == 0 else None)
        t_end = s["t_end_s"]
        first = k == 0  # the first panel's legend says what every panel shows
        for rid in robots:
            names = STATE_METRICS[: model.state_dim]
            pos = {a: [v for t, src, name, v in rows if src == "world" and name == f"{a}/{rid}" and t == t_end]
                   for a in names}
            if not all(pos.values()):
                continue
            state = np.array([pos[a][0] for a in names])
            x, y, z = state[:3]
            color = np.array(robot_color(robots, rid)) / 255.0
            sub.add_patch(plt.Polygon(model.footprint(state), color=color, alpha=0.25,
                                      label="field of view" if first else None))
            sub.plot([x], [y], "o", color=color, label="camera (x, y)" if first else None)
            first = False
            sub.annotate(f"{rid}\nz={z:.2f} m", (x, y), textcoords="offset points", xytext=(4, 4), fontsize=8)
        sub.set_aspect("equal")
        sub.set_title(f"end of stage {s['stage']} (t = {t_end:.0f} s)\nH = {s['H_end']:.3e} {H_UNIT}", fontsize=9)
        sub.set_xlabel("x [m]")
        sub.set_ylabel("y [m]")
        if k == 0:
            sub.legend(fontsize=7, loc="upper left")
    return save(fig, run_dir / "coverage.png")
