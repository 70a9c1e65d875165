"""The end of a tracking run, from its run folder (the same for `camnet up`
and `camnet sim`): summary.json, tracking.png, and the printed summary.

Per tracker: beta (percentage of steps it measured the target), the first
step k (from 1, as the paper counts) without a measurement, and the RMSE of
its target position estimate; for the team: the percentage of steps in
which any tracker measured the target, and the controls that came late.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from camnet.runtime.runfolder import read_events, read_metrics, world_series, write_summary
from camnet.scenarios.tracking.config import TrackingConfig

DEPARTURES = {"kill": "killed", "freeze": "frozen", "remove": "removed", "crashed": "crashed"}  # event -> mark
LEFT = "left the world"


def departures(run_dir: Path) -> list[tuple[float, str, str]]:
    """(t_s, robot, what) for each robot's way out of the run, once each:
    the kill, freeze, removal or crash (from the scenario, the operator or
    the launcher), and the world's `left` when it dropped the robot (a
    killed or frozen one when its lease ran out); by time, a cause before
    the departure it made at the same time."""
    seen: set[tuple[str, str]] = set()
    marks = []
    for e in read_events(run_dir):
        robot, action = e.get("robot", "").removeprefix("agent-"), e.get("action")
        what = DEPARTURES.get(action) or (LEFT if action == "left" and e.get("source") == "world" else "")
        if robot and what and (robot, what) not in seen:
            seen.add((robot, what))
            marks.append((float(e["t_s"]), what == LEFT, robot, what))
    return [(t, robot, what) for t, _, robot, what in sorted(marks)]


def tracking_summary(run_dir: Path, cfg: TrackingConfig) -> dict[str, Any]:
    """Scores from the world's rows of metrics.csv; written to summary.json."""
    rows = read_metrics(run_dir)
    team = world_series(rows, "team_detected")
    robots = {}
    for rid in cfg.roster:
        det = world_series(rows, f"detected/{rid}")
        err = world_series(rows, f"error_m/{rid}")
        if not len(det):
            continue
        misses = np.flatnonzero(det[:, 1] < 0.5)
        robots[rid] = {
            "steps": len(det),
            "beta_pct": 100.0 * float(det[:, 1].mean()),
            "first_loss_step": int(misses[0]) + 1 if len(misses) else None,
            "target_rmse_m": float(np.sqrt(np.mean(err[:, 1] ** 2))) if len(err) else math.nan,
            "method": cfg.method(rid),
        }
    late = world_series(rows, "late_controls")
    summary = {
        "run_id": run_dir.name, "scenario": "tracking", "steps": len(team),
        "team_beta_pct": 100.0 * float(team[:, 1].mean()) if len(team) else math.nan,
        "late_controls": int(late[-1, 1]) if len(late) else 0,
        "objective": cfg.tracking.objective, "robots": robots,
    }
    write_summary(run_dir, summary)
    return summary


def format_tracking_summary(s: dict[str, Any]) -> str:
    lines = [f"run {s['run_id']}: tracking, {s['steps']} steps, objective {s['objective']}",
             "  tracker  method       beta [%]   first loss (k)   target RMSE [m]"]
    for rid, r in s["robots"].items():
        first = "-" if r["first_loss_step"] is None else str(r["first_loss_step"])
        lines.append(f"  {rid:<8} {r['method']:<12} {r['beta_pct']:8.1f}   {first:>14}   {r['target_rmse_m']:15.2f}")
    lines.append(f"  team: the target measured by some tracker in {s['team_beta_pct']:.1f} % of the steps; "
                 f"{s['late_controls']} late controls")
    return "\n".join(lines)


def plot_tracking(run_dir: Path, cfg: TrackingConfig, summary: dict[str, Any]) -> Path:
    """tracking.png: paths from above (cf. Wei et al. Fig. 3), and when each
    tracker measured the target, with a vertical line where a tracker was
    killed, frozen, removed or crashed (dotted) and where it left the world
    (dashed)."""
    from camnet.runtime.palette import robot_color
    from camnet.runtime.plots import plt, save, top_view

    rows = read_metrics(run_dir)
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(12, 5), constrained_layout=True,
                                  gridspec_kw={"width_ratios": [1.2, 1]})
    tx, ty = world_series(rows, "target_x_m/t1"), world_series(rows, "target_y_m/t1")
    if len(tx):
        ax.plot(tx[:, 1], ty[:, 1], color="black", lw=1.5, label="target (truth)")
    for k, rid in enumerate(cfg.roster):
        x, y = world_series(rows, f"x_m/{rid}"), world_series(rows, f"y_m/{rid}")
        color = np.array(robot_color(cfg.all_robot_ids, rid)) / 255
        if len(x):
            ax.plot(x[:, 1], y[:, 1], color=color, lw=1.2, label=f"{rid} ({cfg.method(rid)})")
        det = world_series(rows, f"detected/{rid}")
        if len(det):
            seen = det[det[:, 1] > 0.5, 0]
            ax2.plot(seen, np.full(len(seen), k), "|", color=color, ms=10)
    team = world_series(rows, "team_detected")
    if len(team):
        seen = team[team[:, 1] > 0.5, 0]
        ax2.plot(seen, np.full(len(seen), len(cfg.roster)), "|", color="black", ms=10)
    for t_s, rid, what in departures(run_dir):
        color = np.array(robot_color(cfg.all_robot_ids, rid)) / 255
        ax2.axvline(t_s, color=color, lw=1.2, ls="--" if what == LEFT else ":",
                    label=f"{rid} {what} (t = {t_s:.1f} s)")
    top_view(ax, f"{cfg.run.name}: paths from above (cf. Wei et al. Fig. 3)")
    ax2.set_yticks(range(len(cfg.roster) + 1), [*cfg.roster, "team"])
    ax2.set_ylabel("tracker")
    ax2.set_xlabel("world time [s]")
    ax2.set_title(f"target measured (team beta = {summary['team_beta_pct']:.1f} %)")
    ax2.grid(alpha=0.3, axis="x")
    if ax2.get_legend_handles_labels()[1]:
        ax2.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    return save(fig, run_dir / "tracking.png")
