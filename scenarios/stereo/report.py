"""The end of a stereo run, from its run folder (the same for `camnet up`
and `camnet sim`): summary.json, stereo.png, and the printed summary.

Per camera, from the world's rows: images taken and scored, the final mean localization
error and covariance trace of its own estimates and of its team estimates,
the own estimates' mean NEES over the last quarter of the run and whether
that says the filter diverged (above the chi-square 95 % point, as the
experiments judge it), and the distance it travelled; for the run: late
replies.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from camnet.agents.stereo.kf import CHI2_3_95, tail_mean
from camnet.runtime.runfolder import read_metrics, world_series, write_summary
from camnet.scenarios.stereo.config import StereoConfig


def camera_path(rows: list[tuple[float, str, str, float]], rid: str) -> np.ndarray:
    """(n, 3) positions of camera `rid` at each image."""
    axes = [world_series(rows, f"{a}/{rid}")[:, 1] for a in ("x_m", "y_m", "z_m")]
    n = min(map(len, axes))
    return np.column_stack([a[:n] for a in axes])


def length_unit(cfg: StereoConfig) -> str:
    """The run's unit of length: the baseline b, or metres where
    stereo.baseline is given in metres (config.py)."""
    return "b" if cfg.stereo.baseline == 1.0 else "m"


def stereo_summary(run_dir: Path, cfg: StereoConfig) -> dict[str, Any]:
    """Scores from the world's rows of metrics.csv; written to summary.json."""
    rows = read_metrics(run_dir)

    def last(name: str) -> float:
        s = world_series(rows, name)
        return float(s[-1, 1]) if len(s) else math.nan

    robots = {}
    for rid in cfg.roster:
        nees = world_series(rows, f"own_nees/{rid}")
        if not len(nees):
            continue
        tail = tail_mean(nees[:, 1])
        path = camera_path(rows, rid)
        robots[rid] = {
            "method": cfg.method(rid),
            "images": len(path) + 1,  # image 0 at the start, then one per step it was in the world
            "images_scored": len(nees),  # a late reply's estimates are not scored
            "final_error": last(f"own_error/{rid}"), "final_trace": last(f"own_trace/{rid}"),
            "final_team_error": last(f"team_error/{rid}"), "final_team_trace": last(f"team_trace/{rid}"),
            "tail_nees": tail, "diverged": bool(tail > CHI2_3_95),
            "targets_in_view_at_end": last(f"seen/{rid}"),
            "travel": float(np.sum(np.linalg.norm(np.diff(path, axis=0), axis=1))) if len(path) > 1 else 0.0,
        }
    late = world_series(rows, "late_controls")
    rejected = world_series(rows, "rejected_drives")
    summary = {"run_id": run_dir.name, "scenario": "stereo", "steps": cfg.steps,
               "targets": "placed" if cfg.stereo.positions else cfg.stereo.targets,
               "objective": cfg.stereo.objective, "length_unit": length_unit(cfg),
               "late_replies": int(late[-1, 1]) if len(late) else 0,
               "rejected_replies": int(rejected[-1, 1]) if len(rejected) else 0,
               "robots": robots}
    write_summary(run_dir, summary)
    return summary


def format_stereo_summary(s: dict[str, Any]) -> str:
    u = s["length_unit"]
    error, trace = f"final error [{u}] (own / team)", f"final trace [{u}^2] (own / team)"
    lines = [f"run {s['run_id']}: stereo, {s['steps'] + 1} images, {s['targets']} targets, objective "
             f"{s['objective']}",
             f"  camera   method      {error:<28}   {trace:<30}   tail NEES [-]   travel [{u}]"]
    for rid, r in s["robots"].items():
        lines.append(f"  {rid:<8} {r['method']:<11} {r['final_error']:10.4f} / {r['final_team_error']:<15.4f}"
                     f"   {r['final_trace']:10.3g} / {r['final_team_trace']:<17.3g}   {r['tail_nees']:13.2f}"
                     f"   {r['travel']:10.2f}{' (diverged)' if r['diverged'] else ''}")
    lines.append(f"  {s['late_replies']} late replies, {s['rejected_replies']} rejected by the world")
    return "\n".join(lines)


def plot_stereo(run_dir: Path, cfg: StereoConfig, summary: dict[str, Any]) -> Path:
    """stereo.png: the cameras' paths and the targets from above, and the
    mean error and trace of the own and team estimates against the images
    taken (cf. Fig. 5), lengths in the run's unit (`length_unit`)."""
    from camnet.runtime.palette import robot_color
    from camnet.runtime.plots import plt, save, top_view

    rows = read_metrics(run_dir)
    fig, (ax, ax_e, ax_t) = plt.subplots(1, 3, figsize=(15, 4.6), constrained_layout=True)
    for i in range(cfg.stereo.count):
        tx, ty = world_series(rows, f"target_x/t{i + 1}"), world_series(rows, f"target_y/t{i + 1}")
        if len(tx):
            ax.plot(tx[:, 1], ty[:, 1], "k.-" if len(np.unique(tx[:, 1])) > 1 else "k*", ms=4, lw=0.8,
                    label="targets" if i == 0 else None)
    for rid in cfg.roster:
        color = np.array(robot_color(cfg.all_robot_ids, rid)) / 255
        path = camera_path(rows, rid)
        if len(path):
            ax.plot(path[:, 0], path[:, 1], color=color, lw=1.2, label=f"{rid} ({cfg.method(rid)})")
            ax.plot(path[0, 0], path[0, 1], "o", color=color, ms=5)
        for kind, style in (("own", "-"), ("team", "--")):
            for axis, name in ((ax_e, "error"), (ax_t, "trace")):
                s = world_series(rows, f"{kind}_{name}/{rid}")
                if len(s):
                    axis.semilogy(s[:, 0] / cfg.dt, s[:, 1], style, color=color, lw=1.2, label=f"{rid} {kind}")
    unit = length_unit(cfg)
    top_view(ax, f"{cfg.run.name}: camera paths from above (o: start)", unit=unit)
    for axis, name, label in ((ax_e, "error", f"mean localization error [{unit}]"),
                              (ax_t, "trace", f"mean trace of the position covariance [{unit}^2]")):
        axis.set_xlabel("images taken, t / dt [images]")
        axis.set_ylabel(label)
        axis.set_title(f"mean {name}: own (solid), team (dashed)\n(cf. Freundlich et al. Fig. 5, "
                       f"{'top' if name == 'error' else 'bottom'})")
        axis.grid(alpha=0.3, which="both")
        axis.legend(fontsize=8)
    return save(fig, run_dir / "stereo.png")
