"""Schwager et al.'s experiments as commands: `camnet experiment
coverage-corner-cameras | coverage-nonconvex-5 | coverage-heterogeneous |
coverage-indoor-removal | coverage-outdoor-removal`, and the mesh's own,
`mesh-propagation` (scenarios/coverage/propagation_experiment.py).

Each is a shipped config run for several trials with varied starts (and
seeds), in `camnet sim` (default: virtual time, fast) or `camnet up`
(distributed, real time). It writes runs/<id>/ with every trial's run
folder under trials/, summary.json, metrics.csv (one row per trial and
stage) and a PNG in the style of the paper's figure, and prints the summary.
"""

from __future__ import annotations

import csv
import json
import time
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from camnet.agents.coverage.environment import SampledQ, sample_grid
from camnet.agents.coverage.models import covered_fraction
from camnet.runtime.config import load, shipped_config
from camnet.runtime.palette import STATE_METRICS
from camnet.runtime.runfolder import new_experiment_dir, read_metrics, write_summary
from camnet.runtime.scenario import Experiment, Trials, mean_std
from camnet.scenarios.coverage.config import CoverageConfig
from camnet.scenarios.coverage.report import H_UNIT


@dataclass(frozen=True)
class Setup:
    """One of the paper's coverage experiments: its config, trials and jitter, the paper's claim."""

    name: str
    figure: str
    cost_figure: str  # the paper's plot of H that plot_experiment compares with
    config: str
    trials: int
    start_jitter_m: float
    paper: str
    quick: dict[str, Any] = field(default_factory=dict)
    quick_trials: int = 2
    angle_jitter_rad: float = 0.0  # trials also turn every start angle by U(-j, j)


def _removals(pairs: list[tuple[float, list[str]]]) -> list[dict[str, Any]]:
    return [{"t_s": t, "action": "remove", "robot": r} for t, robots in pairs for r in robots]


SETUPS = {
    e.name: e
    for e in [
        Setup(
            name="coverage-corner-cameras",
            figure="Fig. 6",
            cost_figure="Fig. 6(d)",
            config="corner_cameras.toml",
            trials=5,
            start_jitter_m=0.0,
            angle_jitter_rad=0.2,
            paper="§V, Fig. 6: four rotate-only cameras in the upper corners of a square room turn their fields "
                  "of view into it; the cost falls to a very small fraction of its initial value (not zero).",
            quick={"run.duration_s": 40.0},
            quick_trials=1,
        ),
        Setup(
            name="coverage-nonconvex-5",
            figure="Fig. 7",
            cost_figure="Fig. 7(d)",
            config="nonconvex_flyers.toml",
            trials=5,
            start_jitter_m=0.5,
            angle_jitter_rad=0.3,
            paper="§V, Fig. 7: five flyers (x, y, z, yaw) with rectangular FoVs start in an arbitrary "
                  "configuration over a nonconvex environment and spread out and up until they cover it; "
                  "the cost decreases (jaggedly, from the discretization).",
            quick={"run.duration_s": 60.0},
            quick_trials=1,
        ),
        Setup(
            name="coverage-heterogeneous",
            figure="Fig. 8",
            cost_figure="Fig. 8(d)",
            config="heterogeneous_cameras.toml",
            trials=5,
            start_jitter_m=0.0,
            angle_jitter_rad=0.2,
            paper="§V, Fig. 8: two fixed cameras in opposite corners rotate about three axes while three "
                  "6-DOF flyers spread out and up; the team settles covering the environment; the cost "
                  "decreases.",
            quick={"run.duration_s": 40.0},
            quick_trials=1,
        ),
        Setup(
            name="coverage-indoor-removal",
            figure="Figs. 10-11",
            cost_figure="Fig. 11",
            config="indoor_coverage.toml",
            trials=20,
            start_jitter_m=0.25,
            paper="§VII-A, Fig. 11 (mean of 19 runs): the cost falls as three robots converge, rises when one "
                  "is removed, falls as two re-cover, rises when a second is removed, falls again.",
            quick={"run.duration_s": 60.0, "events": _removals([(20.0, ["r3"]), (40.0, ["r2"])])},
        ),
        Setup(
            name="coverage-outdoor-removal",
            figure="Figs. 12-13",
            cost_figure="Fig. 13",
            config="outdoor_coverage.toml",
            trials=10,
            start_jitter_m=3.0,
            paper="§VII-B, Fig. 13 (mean of 10 runs): five robots converge; the cost rises when two are "
                  "removed and falls as three re-cover (several equilibria, large spread); rises when two more "
                  "leave and falls as the last one moves to view the whole environment.",
            quick={"run.duration_s": 160.0,
                   "events": _removals([(60.0, ["r4", "r5"]), (110.0, ["r2", "r3"])])},
        ),
    ]
}


def trial_config(base: CoverageConfig, exp: Setup, trial: int) -> CoverageConfig:
    """Trial k: seed base + k, each start moved by U(-j, j) in x and y."""
    rng = np.random.default_rng([base.run.seed, 97, trial])
    data = base.model_dump(mode="python", exclude_none=True)
    data["run"]["seed"] = base.run.seed + trial
    data["run"]["name"] = f"{exp.name}-t{trial:02d}"
    for robot in data["robots"]:
        if trial > 0:
            robot["start"][0] += float(rng.uniform(-exp.start_jitter_m, exp.start_jitter_m))
            robot["start"][1] += float(rng.uniform(-exp.start_jitter_m, exp.start_jitter_m))
            for k in range(3, len(robot["start"])):
                robot["start"][k] += float(rng.uniform(-exp.angle_jitter_rad, exp.angle_jitter_rad))
    return CoverageConfig.model_validate(data)


def _stage_coverage(
    cfg: CoverageConfig, grid: SampledQ, rows: list[tuple[float, str, str, float]], t_end: float
) -> float:
    """Fraction of Q seen at t_end, from the true states in a trial's metrics."""
    model = cfg.camera.model_()
    names = STATE_METRICS[: model.state_dim]
    values = {name: v for t, src, name, v in rows if src == "world" and t == t_end}
    states = [[values[f"{a}/{rid}"] for a in names] for rid in cfg.roster
              if all(f"{a}/{rid}" in values for a in names)]
    return covered_fraction(model, np.array(states), grid)


def run(exp: Setup, t: Trials) -> dict[str, Any]:
    """The trials of `exp` in the trials' mode; the summary it wrote."""
    name, quick = exp.name, t.quick
    base = load(CoverageConfig, shipped_config(exp.config), exp.quick if quick else None)
    n_trials = t.trials or (exp.quick_trials if quick else exp.trials)
    exp_dir = new_experiment_dir(t.runs_root, name, quick)
    (exp_dir / "trials").mkdir()
    t.say(f"experiment {name} ({exp.figure}): {n_trials} trials in {t.mode} mode -> {exp_dir}")
    per_trial: list[dict[str, Any]] = []
    grid = sample_grid(base.environment(), base.world.metrics_grid_m)  # trials share Q
    wall0 = time.monotonic()
    for k in range(n_trials):
        cfg = trial_config(base, exp, k)
        run_dir = t.run_folder(cfg, exp_dir / "trials")
        stages = json.loads((run_dir / "summary.json").read_text())["stages"]
        rows = read_metrics(run_dir)
        for s in stages:
            s["covered_fraction"] = _stage_coverage(cfg, grid, rows, s["t_end_s"])
        H = sorted((ts, v) for ts, src, n, v in rows if src == "world" and n == "H")
        per_trial.append({"trial": k, "run_dir": str(run_dir), "stages": stages, "H": H})
        t.say(f"  trial {k + 1}/{n_trials}: H end/start by stage "
            + ", ".join(f"{s['H_end_over_start']:.3g}" for s in stages)
            + f"   ({time.monotonic() - wall0:.0f} s)")
    summary = summarize(exp, t.mode, quick, per_trial)
    summary["experiment_dir"] = str(exp_dir)
    write_summary(exp_dir, summary)
    with (exp_dir / "metrics.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["trial", "stage", "n_robots", "t_start_s", "t_end_s", "H_start", "H_end", "covered_fraction"])
        for tr in per_trial:
            for s in tr["stages"]:
                w.writerow([tr["trial"], s["stage"], s["n_robots"], s["t_start_s"], s["t_end_s"], s["H_start"],
                            s["H_end"], f"{s['covered_fraction']:.4f}"])
    summary["plot"] = str(plot_experiment(exp, per_trial, summary, exp_dir))
    print(format_experiment(summary))
    return summary


def summarize(exp: Setup, mode: str, quick: bool, per_trial: list[dict[str, Any]]) -> dict[str, Any]:
    n_stages = min(len(t["stages"]) for t in per_trial)
    stage = [[t["stages"][k] for t in per_trial] for k in range(n_stages)]
    falls = all(s["H_end"] < s["H_start"] for t in per_trial for s in t["stages"])
    rises = all(
        t["stages"][k + 1]["H_start"] > t["stages"][k]["H_end"] for t in per_trial for k in range(n_stages - 1)
    )
    return {
        "experiment": exp.name,
        "figure": exp.figure,
        "mode": mode,
        "quick": quick,
        "trials": len(per_trial),
        "paper": exp.paper,
        "H_initial": mean_std([t["stages"][0]["H_start"] for t in per_trial]),
        "H_final": mean_std([t["stages"][-1]["H_end"] for t in per_trial]),
        "H_stage_start": [mean_std([s["H_start"] for s in st]) for st in stage],
        "H_stage_end": [mean_std([s["H_end"] for s in st]) for st in stage],
        "n_robots": [st[0]["n_robots"] for st in stage],
        "covered_fraction": [mean_std([s["covered_fraction"] for s in st]) for st in stage],
        "falls_in_every_stage": falls,
        "rises_at_every_removal": rises,
        "H_final_over_initial": float(np.mean([t["stages"][-1]["H_end"] / t["stages"][0]["H_start"]
                                               for t in per_trial])),
        "converged": falls and rises,
    }


def format_experiment(s: dict[str, Any]) -> str:
    lines = [f"{s['experiment']} ({s['figure']}), {s['trials']} trials, {s['mode']} mode"
             + (" (quick)" if s["quick"] else "")]
    lines.append("  stage  robots        H_start (mean ± std)          H_end (mean ± std)   covered")
    for k, (a, b, c) in enumerate(zip(s["H_stage_start"], s["H_stage_end"], s["covered_fraction"])):
        lines.append(f"  {k + 1:>5}  {s['n_robots'][k]:>6}   {a['mean']:.4e} ± {a['std']:.1e}"
                     f"   {b['mean']:.4e} ± {b['std']:.1e}   {100 * c['mean']:5.1f} %")
    lines.append(f"  falls in every stage: {s['falls_in_every_stage']};"
                 f" rises at every removal: {s['rises_at_every_removal']}")
    lines.append(f"  paper: {s['paper']}")
    lines.append(f"  summary: {s['experiment_dir']}/summary.json   plot: {s.get('plot', '')}")
    return "\n".join(lines)


def plot_experiment(exp: Setup, per_trial: list[dict[str, Any]], summary: dict[str, Any], out_dir: Path) -> Path:
    """Mean H over the trials with a one-sample-std band and the stage ends
    with one-sample-std error bars, in the style of Figs. 11 and 13 (whose
    error bars are one standard deviation)."""
    from camnet.runtime.plots import plt, save

    t_end = min(t["H"][-1][0] for t in per_trial)
    grid = np.linspace(0.0, t_end, 400)
    series = np.array([np.interp(grid, [p[0] for p in t["H"]], [p[1] for p in t["H"]]) for t in per_trial])
    mean = series.mean(axis=0)
    std = series.std(axis=0, ddof=1) if len(series) > 1 else np.zeros_like(mean)  # as mean_std's
    fig, ax = plt.subplots(figsize=(10.5, 4.5), constrained_layout=True)
    ax.fill_between(grid, mean - std, mean + std, color="tab:blue", alpha=0.2, label="± 1 sample std (ddof = 1)")
    ax.plot(grid, mean, color="tab:blue", lw=1.8, label=f"mean of {len(per_trial)} trials")
    ends = [np.mean([t["stages"][k]["t_end_s"] for t in per_trial]) for k in range(len(summary["H_stage_end"]))]
    ax.errorbar(ends, [s["mean"] for s in summary["H_stage_end"]], yerr=[s["std"] for s in summary["H_stage_end"]],
                fmt="o", color="black", capsize=4, label="stage end: mean ± 1 sample std")
    for k, st in enumerate(per_trial[0]["stages"][1:]):
        ax.axvline(st["t_start_s"], color="grey", ls="--", lw=1, label="robots removed (trial 0)" if k == 0 else None)
    for k, n in enumerate(summary["n_robots"]):
        st = per_trial[0]["stages"][k]
        ax.annotate(f"{n} robot{'s' if n != 1 else ''}", xy=((st["t_start_s"] + st["t_end_s"]) / 2, 1.0),
                    xycoords=("data", "axes fraction"), ha="center", va="top")
    ax.set_xlabel("world time [s]")
    ax.set_ylabel(f"coverage cost H (6) [{H_UNIT}]")
    ax.set_title(f"{exp.name}: cf. Schwager et al. {exp.cost_figure}")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize=8)  # outside: the stages' labels are on top
    return save(fig, out_dir / f"{exp.name}.png")


def _propagation() -> dict[str, Experiment]:
    from camnet.scenarios.coverage.propagation_experiment import EXPERIMENT

    return {EXPERIMENT.name: EXPERIMENT}


EXPERIMENTS = {name: Experiment(name, setup.figure, partial(run, setup)) for name, setup in SETUPS.items()} \
    | _propagation()
