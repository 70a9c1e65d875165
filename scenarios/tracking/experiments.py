"""Wei et al. §V as commands: `camnet experiment visibility-single |
visibility-aperture | visibility-radius`.

Each runs `agents.tracking.sim.run_tracking` for both methods (optimized
visibility, Alg. 1; the potential-field trailer, (38)-(40)) on the same
target paths (one seed per run), and writes runs/<id>/summary.json (per
method and setting: beta mean and std, target position RMSE, the first
step k without a detection, counted from 1 as the paper's k; per setting
whether optimized visibility's mean beta is above the potential method's,
and whether by more than twice the standard error of the difference),
metrics.csv (one row per run) and a plot like
the paper's figure, and prints the summary.

`--mode up` runs every run as a `camnet up` of a one-tracker scenario
(world, tracker agent, monitor and router as processes, at `UP_TIME_SCALE`,
in lockstep: the world waits for each control) under runs/<id>/runs/, on
the same seeds, so the target paths are the same
as in `--mode sim`; beta, the first loss and the RMSE come from each run
folder's summary (the RMSE there scores the estimates of steps 0 to N - 1,
as they arrive with the controls, where `--mode sim` scores steps 1 to N).

`camnet experiment visibility-team` (camnet's, not the paper's): one
tracker against three, with each tracker's own P_d or the team's as
Alg. 1's objective, scored by the team's detection percentage.
"""

from __future__ import annotations

import csv
import json
import math
import time
from dataclasses import dataclass, replace
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from camnet.runtime.config import load, shipped_config
from camnet.runtime.runfolder import new_experiment_dir, read_metrics, world_series, write_summary
from camnet.runtime.scenario import Experiment, Trials, mean_std
from camnet.scenarios.tracking.config import NOT_CONFIGURED, TrackingConfig
from camnet.scenarios.tracking.single import TrackingParams, TrackingRun, run_tracking

METHODS = ("visibility", "potential")
COLORS = {"visibility": "tab:blue", "potential": "tab:red"}


@dataclass(frozen=True)
class Sweep:
    name: str
    figure: str
    paper: str
    setting: str  # the swept TrackingParams field ("" for one setting)
    values: tuple[float, ...]
    runs: int
    quick_values: tuple[float, ...]
    quick_runs: int
    quick_steps: int


SWEEPS = {
    s.name: s
    for s in [
        Sweep("visibility-single", "Figs. 3-4",
              "§V, Figs. 3-4: in one run with alpha = pi/6, gamma = 2.5 m the potential method loses the target "
              "near k = 170 while optimized visibility keeps it in view.",
              "", (0.0,), 1, (0.0,), 1, 300),
        Sweep("visibility-aperture", "Fig. 5",
              "§V, Fig. 5: detection percentage beta against the aperture alpha, 10 runs each: optimized "
              "visibility above the potential method at every alpha.",
              "alpha", (math.pi / 12, math.pi / 6, math.pi / 4, math.pi / 3, math.pi / 2), 10,
              (math.pi / 6, math.pi / 3), 6, 150),
        Sweep("visibility-radius", "Fig. 6",
              "§V, Fig. 6: beta against the radius gamma, 10 runs each: optimized visibility above the potential "
              "method at every gamma.",
              "gamma", (1.5, 2.0, 2.5, 3.0, 4.0), 10, (2.5, 4.0), 6, 150),
    ]
}


def run_sweep(sw: Sweep, t: Trials) -> dict[str, Any]:
    """One of §V's sweeps; --param sets TrackingParams fields (e.g. target_sigma) for every run."""
    name, quick, mode = sw.name, t.quick, t.mode
    values = sw.quick_values if quick else sw.values
    n_runs = t.trials or (sw.quick_runs if quick else sw.runs)
    base = with_params(TrackingParams(steps=sw.quick_steps) if quick else TrackingParams(), t.params)
    exp_dir = new_experiment_dir(t.runs_root, name, quick)
    t.say(f"experiment {name} ({sw.figure}): {len(values)} setting(s) x {n_runs} runs x 2 methods, "
        f"{base.steps} steps each, {mode} mode -> {exp_dir}")
    wall0 = time.monotonic()
    results: dict[str, dict[float, list[Any]]] = {m: {} for m in METHODS}
    for value in values:
        params = replace(base, **{sw.setting: value}) if sw.setting else base
        for method in METHODS:
            if mode == "sim":
                results[method][value] = [run_tracking(params, method, seed) for seed in range(n_runs)]
            else:
                results[method][value] = [
                    run_up(t, single_config(params, method, seed, f"{name}-{method}-{value:.3g}-s{seed}"),
                           exp_dir / "runs") for seed in range(n_runs)]
        t.say(f"  {sw.setting or 'run'} = {value:.3g}: beta "
            + ", ".join(f"{m} {np.mean([r.beta for r in results[m][value]]):.1f} %" for m in METHODS)
            + f"   ({time.monotonic() - wall0:.0f} s)")
    summary = summarize(sw, quick, n_runs, base, values, results)
    summary["mode"] = mode
    summary["experiment_dir"] = str(exp_dir)
    write_summary(exp_dir, summary)
    with (exp_dir / "metrics.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["method", sw.setting or "setting", "run", "beta_pct", "target_rmse_m", "first_loss_step"])
        for method in METHODS:
            for value in values:
                for k, r in enumerate(results[method][value]):
                    w.writerow([method, f"{value:.6g}", k, f"{r.beta:.2f}", f"{r.target_rmse():.4f}",
                                "" if r.first_loss is None else r.first_loss])
    summary["plot"] = str(plot_sweep(sw, values, results, exp_dir))
    if not sw.setting and mode == "sim":  # one run: also a Rerun recording of it, for `camnet view`
        summary["recording"] = str(record_runs(exp_dir, base, {m: results[m][values[0]][0] for m in METHODS}))
    elif not sw.setting:  # each `camnet up` run has its own recording
        summary["recording"] = [str(r.run_dir / "recording.rrd") for m in METHODS for r in results[m][values[0]]]
    print(format_sweep(summary))
    return summary


def with_params(base: TrackingParams, params: dict[str, Any] | None) -> TrackingParams:
    """`base` with --param KEY=VALUE overrides, each checked by name and type."""
    known = set(TrackingParams.__dataclass_fields__)
    for key, value in (params or {}).items():
        if key not in known:
            raise ValueError(f"--param {key}: not a tracking parameter; one of {', '.join(sorted(known))}")
        if not isinstance(value, (int, float, bool)) or isinstance(value, bool) != isinstance(
                getattr(base, key), bool):
            raise ValueError(f"--param {key}={value!r}: expected a {type(getattr(base, key)).__name__}")
        base = replace(base, **{key: type(getattr(base, key))(value)})
    return base


UP_TIME_SCALE = 10.0  # world seconds per wall second for --mode up runs (a 300-step run takes 6 s)


def scenario(p: TrackingParams, robots: list[dict[str, Any]], seed: int, name: str, *,
             objective: str = "team", time_scale: float = UP_TIME_SCALE) -> TrackingConfig:
    """A tracking scenario from paper parameters: robots [{id, start, method}]."""
    tracking = {k: (list(v) if isinstance(v, tuple) else v) for k, v in p.__dict__.items() if k not in NOT_CONFIGURED}
    return TrackingConfig.model_validate({
        "scenario": "tracking",
        "run": {"name": name, "seed": seed, "duration_s": p.steps * p.dt, "time_scale": time_scale},
        "tracking": {**tracking, "objective": objective, "lockstep": True},  # runs comparable with --mode sim
        "robots": robots,
    })


def single_config(p: TrackingParams, method: str, seed: int, name: str) -> TrackingConfig:
    """One tracker at the paper's start, as in `run_tracking`."""
    return scenario(p, [{"id": "r1", "start": list(p.robot_start), "method": method}], seed, name)


@dataclass
class FolderRun:
    """A run's results read back from its run folder (`--mode up`), with what
    the summaries and plots use of a `TrackingRun`."""

    run_dir: Path
    beta: float
    first_loss: int | None
    rmse: float
    robot: list[Any]
    target: list[Any]
    estimate: list[Any]
    detected: list[bool]

    def target_rmse(self) -> float:
        return self.rmse


def run_up(t: Trials, cfg: TrackingConfig, root: Path, robot: str = "r1") -> FolderRun:
    """`camnet up` of cfg under root; its results for `robot`."""
    run_dir = t.run_folder(cfg, root)
    r = json.loads((run_dir / "summary.json").read_text())["robots"][robot]
    rows = read_metrics(run_dir)

    def series(name: str) -> np.ndarray:
        return world_series(rows, name)[:, 1]

    x, y, yaw = series(f"x_m/{robot}"), series(f"y_m/{robot}"), series(f"yaw_rad/{robot}")
    tx, ty = series("target_x_m/t1"), series("target_y_m/t1")
    ex, ey = series(f"estimate_x_m/{robot}"), series(f"estimate_y_m/{robot}")
    est = np.full((len(ex), 7), np.nan)
    est[:, 3], est[:, 4] = ex, ey
    return FolderRun(run_dir, r["beta_pct"], r["first_loss_step"], r["target_rmse_m"],
                     list(np.column_stack([x, y, yaw])), list(np.column_stack([tx, ty])), list(est),
                     [bool(d > 0.5) for d in series(f"detected/{robot}")])


TEAM_EXPERIMENT = "visibility-team"
TEAM_ARMS = {  # arm -> (robots, objective)
    "1 tracker": (["r1"], "own"),
    "3 trackers, own P_d": (["r1", "r2", "r3"], "own"),
    "3 trackers, team P_d": (["r1", "r2", "r3"], "team"),
}
TEAM_CONFIG = "tracking_team.toml"


def team_scenario(arm: str, seed: int, p: TrackingParams) -> TrackingConfig:
    """An arm of visibility-team on configs/tracking_team.toml's mesh and starts."""
    ids, objective = TEAM_ARMS[arm]
    base = load(TrackingConfig, shipped_config(TEAM_CONFIG))
    robots = [r.model_dump() for r in base.robots if r.id in ids]
    cfg = scenario(p, robots, seed, f"team-{len(ids)}-{objective}-s{seed}", objective=objective,
                   time_scale=base.run.time_scale)
    return cfg.model_copy(update={"mesh": base.mesh})


def run_team_sim(t: Trials, cfg: TrackingConfig) -> dict[str, float]:
    """One arm's run in process: the team's beta, the trackers' mean beta
    and the RMSE of their target estimates."""
    sim = t.simulate(cfg)
    sim.start()
    sq: list[float] = []
    for _ in range(cfg.steps):
        sim.tick()
        target = sim.world.world.target
        sq += [(a.core.ekf.q[3] - target[0]) ** 2 + (a.core.ekf.q[4] - target[1]) ** 2 for a in sim.robots.values()]
    return {"team_beta_pct": 100.0 * sim.world.team_detections / cfg.steps,
            "mean_beta_pct": float(np.mean([100.0 * d / cfg.steps for d in sim.world.detections.values()])),
            "target_rmse_m": float(np.sqrt(np.mean(sq)))}


def run_team_up(t: Trials, cfg: TrackingConfig, root: Path) -> dict[str, float]:
    """One arm's run as `camnet up`, scored from its run folder."""
    s = json.loads((t.run_folder(cfg, root) / "summary.json").read_text())
    robots = s["robots"].values()
    return {"team_beta_pct": s["team_beta_pct"], "mean_beta_pct": float(np.mean([r["beta_pct"] for r in robots])),
            "target_rmse_m": float(np.sqrt(np.mean([r["target_rmse_m"] ** 2 for r in robots])))}


def run_team(t: Trials) -> dict[str, Any]:
    """visibility-team: each arm on the same seeds (the same target paths)."""
    quick, mode = t.quick, t.mode
    p = with_params(TrackingParams(steps=100 if quick else 300), t.params)
    n_runs = t.trials or (3 if quick else 10)
    exp_dir = new_experiment_dir(t.runs_root, TEAM_EXPERIMENT, quick)
    t.say(f"experiment {TEAM_EXPERIMENT}: {len(TEAM_ARMS)} arms x {n_runs} runs, {p.steps} steps, "
        f"target_sigma {p.target_sigma}, {mode} mode -> {exp_dir}")
    wall0 = time.monotonic()
    results: dict[str, list[dict[str, float]]] = {}
    for arm in TEAM_ARMS:
        cfgs = [team_scenario(arm, seed, p) for seed in range(n_runs)]
        results[arm] = [run_team_sim(t, c) if mode == "sim" else run_team_up(t, c, exp_dir / "runs") for c in cfgs]
        t.say(f"  {arm}: team beta {np.mean([r['team_beta_pct'] for r in results[arm]]):.1f} %   "
            f"({time.monotonic() - wall0:.0f} s)")
    arms = {arm: {k: mean_std([r[k] for r in rs]) for k in rs[0]} for arm, rs in results.items()}
    summary = {"experiment": TEAM_EXPERIMENT, "mode": mode, "quick": quick, "runs_per_arm": n_runs,
               "steps": p.steps, "target_sigma": p.target_sigma, "arms": arms,
               "per_run": {arm: rs for arm, rs in results.items()}, "experiment_dir": str(exp_dir)}
    write_summary(exp_dir, summary)
    with (exp_dir / "metrics.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["arm", "run", "team_beta_pct", "mean_beta_pct", "target_rmse_m"])
        for arm, rs in results.items():
            for k, r in enumerate(rs):
                w.writerow([arm, k, f"{r['team_beta_pct']:.2f}", f"{r['mean_beta_pct']:.2f}",
                            f"{r['target_rmse_m']:.4f}"])
    summary["plot"] = str(plot_team(results, p, exp_dir))
    lines = [f"{TEAM_EXPERIMENT}: {n_runs} runs per arm, {p.steps} steps, target_sigma {p.target_sigma}, {mode} mode",
             "  arm                     team beta [%]     mean tracker beta [%]   target RMSE [m]"]
    for arm, a in arms.items():
        lines.append(f"  {arm:<22} {a['team_beta_pct']['mean']:6.1f} ± {a['team_beta_pct']['std']:4.1f}"
                     f"      {a['mean_beta_pct']['mean']:6.1f} ± {a['mean_beta_pct']['std']:4.1f}"
                     f"          {a['target_rmse_m']['mean']:8.2f}")
    lines.append(f"  summary: {exp_dir}/summary.json   plot: {summary['plot']}")
    print("\n".join(lines))
    return summary


def plot_team(results: dict[str, list[dict[str, float]]], p: TrackingParams, out_dir: Path) -> Path:
    """Team beta per arm: each run a dot, the mean a bar with one sample std
    (ddof = 1) as its error bar."""
    from camnet.runtime.plots import plt, save

    fig, ax = plt.subplots(figsize=(7, 4.8), constrained_layout=True)
    for k, rs in enumerate(results.values()):
        betas = [r["team_beta_pct"] for r in rs]
        ax.bar(k, np.mean(betas), yerr=np.std(betas, ddof=1) if len(betas) > 1 else 0.0, capsize=5,
               color=["tab:grey", "tab:orange", "tab:blue"][k], alpha=0.6,
               label="mean ± 1 sample std (ddof = 1)" if k == 0 else None)
        ax.plot(np.full(len(betas), k) + np.linspace(-0.15, 0.15, len(betas)), betas, "o", color="black", ms=3,
                label="one run" if k == 0 else None)
    ax.set_xticks(range(len(results)), list(results))
    ax.set_xlabel("team and objective of Alg. 1")
    ax.set_ylabel("team detection percentage beta [%]")
    ax.set_ylim(0, 105)
    ax.set_title(f"{TEAM_EXPERIMENT}: one tracker against three (target_sigma = {p.target_sigma} m/s)\n"
                 "camnet's extension: no counterpart figure in the paper")
    ax.grid(alpha=0.3, axis="y")
    ax.legend(fontsize=8, loc="lower right")
    return save(fig, out_dir / f"{TEAM_EXPERIMENT}.png")


def summarize(sw: Sweep, quick: bool, n_runs: int, base: TrackingParams, values: tuple[float, ...],
              results: dict[str, dict[float, list[TrackingRun]]]) -> dict[str, Any]:
    settings = []
    for value in values:
        row: dict[str, Any] = {sw.setting or "setting": value}
        for m in METHODS:
            runs = results[m][value]
            row[m] = {"beta_pct": mean_std([r.beta for r in runs]),
                      "target_rmse_m": mean_std([r.target_rmse() for r in runs]),
                      "first_loss_step": [r.first_loss for r in runs]}
        settings.append(row)
    better = []
    for s in settings:
        v, p = s["visibility"]["beta_pct"], s["potential"]["beta_pct"]
        diff = v["mean"] - p["mean"]
        better.append(diff > 0.0)
        # the difference of means against twice its standard error (std with ddof = 1); undefined for one run
        se = math.sqrt((v["std"] ** 2 + p["std"] ** 2) / n_runs) if n_runs > 1 else None
        s["beta_diff_pct"] = {"mean": diff, "se": se}
        s["visibility_beats_potential_significantly"] = None if se is None else bool(diff > 2.0 * se)
    significant = [s["visibility_beats_potential_significantly"] for s in settings]
    return {
        "experiment": sw.name, "figure": sw.figure, "quick": quick, "runs_per_setting": n_runs,
        "steps": base.steps, "paper": sw.paper, "swept": sw.setting or None, "settings": settings,
        "visibility_beats_potential_everywhere": all(better),
        "visibility_beats_potential_significant_everywhere": None if None in significant else all(significant),
        "params": {k: (list(v) if isinstance(v, tuple) else v) for k, v in base.__dict__.items()},
    }


def format_sweep(s: dict[str, Any]) -> str:
    key = s["swept"] or "setting"
    lines = [f"{s['experiment']} ({s['figure']}), {s['runs_per_setting']} run(s) per setting, {s['steps']} steps, "
             f"{s.get('mode', 'sim')} mode"
             + (" (quick)" if s["quick"] else "")]
    lines.append(f"  {key:>8}   method        beta [%] (mean ± std)   target RMSE [m]   first loss (k, from 1)")
    for row in s["settings"]:
        for m in METHODS:
            r = row[m]
            losses = ", ".join("-" if x is None else str(x) for x in r["first_loss_step"][:5])
            lines.append(f"  {row[key]:8.3f}   {m:<12}  {r['beta_pct']['mean']:6.1f} ± {r['beta_pct']['std']:4.1f}"
                         f"          {r['target_rmse_m']['mean']:8.2f}        {losses}")
        d = row["beta_diff_pct"]
        lines.append(f"  {'':8}   difference {d['mean']:+6.1f} pp"
                     + ("" if d["se"] is None else f", standard error {d['se']:.1f} pp, above 2 SE: "
                        f"{row['visibility_beats_potential_significantly']}"))
    lines.append(f"  optimized visibility above the potential method at every setting: "
                 f"{s['visibility_beats_potential_everywhere']}")
    sig = s["visibility_beats_potential_significant_everywhere"]
    lines.append("  ... by more than 2 standard errors at every setting: "
                 + ("n/a (one run per setting)" if sig is None else str(sig)))
    lines.append(f"  paper: {s['paper']}")
    lines.append(f"  summary: {s['experiment_dir']}/summary.json   plot: {s.get('plot', '')}")
    return "\n".join(lines)


def record_runs(exp_dir: Path, p: TrackingParams, runs: dict[str, TrackingRun]) -> Path:
    """recording.rrd and run.json in the experiment folder, so `camnet view
    ID` shows the run: the target (truth), each method's robot with its FoV,
    its estimate of the target with a 2-sigma ellipse, detections and errors.

    Entities: world/landmarks, world/targets/t1, world/robots/<method>
    (+ /fov), world/estimates/<method>/t1, metrics/tracking/{detected,
    error_m}/<method> [m]; ENU, z = 0 the ground."""
    import rerun as rr
    import rerun.blueprint as rrb

    from camnet.runtime.blueprint import series
    from camnet.scenarios.tracking.recorder import ellipse, sector_outline

    rgb = {"visibility": (31, 119, 180), "potential": (214, 39, 40)}
    rec = rr.RecordingStream("camnet", recording_id=exp_dir.name)
    rec.save(str(exp_dir / "recording.rrd"))
    path = np.array(next(iter(runs.values())).target)[:, :2]
    lo, hi = path.min(axis=0) - p.gamma, path.max(axis=0) + p.gamma
    (cx, cy), size = (lo + hi) / 2, float(max(hi - lo))
    eye = rrb.EyeControls3D(kind=rrb.Eye3DKind.Orbital, position=[cx, cy - 0.8 * size, 0.9 * size],
                            look_target=[cx, cy, 0.0], eye_up=[0.0, 0.0, 1.0])
    rec.send_blueprint(rrb.Blueprint(rrb.Horizontal(
        rrb.Spatial3DView(name="World (ENU, m): target, robots with their FoV, 2-sigma estimates", origin="world",
                          eye_controls=eye),
        rrb.Vertical(series("Target measured (1) or not (0)", "metrics/tracking/detected"),
                     series("Target position error [m]", "metrics/tracking/error_m")),
        column_shares=[3, 2])), make_active=True, make_default=True)
    for m in runs:
        for name in ("detected", "error_m"):
            rec.log(f"metrics/tracking/{name}/{m}", rr.SeriesLines(colors=[rgb[m]], names=[m]), static=True)
    lm = p.landmarks()
    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    rec.log("world/landmarks", rr.Points3D(np.column_stack([lm, np.zeros(len(lm))]), radii=0.08,
                                           colors=[(150, 150, 150)]), static=True)
    any_run = next(iter(runs.values()))
    for k in range(len(any_run.target)):
        rec.set_time("sim_time", duration=(k + 1) * p.dt)
        t = any_run.target[k]
        rec.log("world/targets/t1", rr.Points3D([[t[0], t[1], 0.0]], radii=0.15, colors=[(0, 0, 0)], labels=["target"]))
        for m, r in runs.items():
            q, est, cov = r.robot[k], r.estimate[k], r.target_cov[k]
            rec.log(f"world/robots/{m}", rr.Points3D([[q[0], q[1], 0.0]], radii=0.12, colors=[rgb[m]], labels=[m]))
            rec.log(f"world/robots/{m}/fov", rr.LineStrips3D([sector_outline(q, p.alpha, p.gamma)], colors=[rgb[m]],
                                                              radii=0.02))
            rec.log(f"world/estimates/{m}/t1", ellipse(est[3:5], cov, rgb[m]))
            rec.log(f"metrics/tracking/detected/{m}", rr.Scalars(float(r.detected[k])))
            rec.log(f"metrics/tracking/error_m/{m}", rr.Scalars(float(np.hypot(*(est[3:5] - t[:2])))))
    rec.flush()
    rec.disconnect()
    (exp_dir / "run.json").write_text(json.dumps({"run_id": exp_dir.name, "mode": "sim"}) + "\n")
    return exp_dir / "recording.rrd"


def plot_sweep(sw: Sweep, values: tuple[float, ...], results: dict[str, dict[float, list[TrackingRun]]],
               out_dir: Path) -> Path:
    """One run's trajectories (Figs. 3-4), or beta against the setting with
    error bars of one sample standard deviation (ddof = 1) over the runs, as
    the paper's "one standard variance" (Figs. 5-6)."""
    from camnet.runtime.plots import plt, save, top_view

    if not sw.setting:
        fig, axes = plt.subplots(1, 2, figsize=(11, 5), constrained_layout=True)
        for ax, m in zip(axes, METHODS):
            r = results[m][values[0]][0]
            robot, target, est = np.array(r.robot), np.array(r.target), np.array(r.estimate)
            ax.plot(target[:, 0], target[:, 1], color="black", lw=1.2, label="target (truth)")
            ax.plot(est[:, 3], est[:, 4], color="tab:green", lw=1, ls="--", label="target (EKF)")
            ax.plot(robot[:, 0], robot[:, 1], color=COLORS[m], lw=1.2, label="robot")
            lost = [k for k, d in enumerate(r.detected) if not d]
            if lost:
                ax.plot(target[lost, 0], target[lost, 1], "x", color="grey", ms=3, label="target not detected")
            first = r.first_loss
            top_view(ax, f"{m}: beta = {r.beta:.1f} %, first loss at k = {first if first is not None else '-'}")
        fig.suptitle(f"{sw.name}: cf. Wei et al. {sw.figure} (Fig. 3: paths, Fig. 4: estimated target)")
    else:
        fig, ax = plt.subplots(figsize=(7, 4.8), constrained_layout=True)
        xs = np.array(values)
        n_runs = len(results[METHODS[0]][values[0]])
        for k, m in enumerate(METHODS):
            betas = [[r.beta for r in results[m][v]] for v in values]
            mean = [np.mean(b) for b in betas]
            std = [np.std(b, ddof=1) if len(b) > 1 else 0.0 for b in betas]
            off = (k - 0.5) * 0.01 * (xs.max() - xs.min() if len(xs) > 1 else 1.0)
            ax.errorbar(xs + off, mean, yerr=std, fmt="o-", capsize=4, color=COLORS[m],
                        label="optimized visibility" if m == "visibility" else "potential (trailer)")
        ax.set_xlabel("aperture alpha [rad]" if sw.setting == "alpha" else "radius gamma [m]")
        ax.set_ylabel("detection percentage beta [%]")
        ax.set_ylim(0, 105)
        ax.set_title(f"{sw.name}: cf. Wei et al. {sw.figure}")
        ax.grid(alpha=0.3)
        ax.legend(title=f"mean ± 1 sample std (ddof = 1) of {n_runs} runs\n(error bars: not the standard error)",
                  fontsize=8, title_fontsize=8)
    return save(fig, out_dir / f"{sw.name}.png")


EXPERIMENTS = {
    **{name: Experiment(name, sw.figure, partial(run_sweep, sw), takes_params=True) for name, sw in SWEEPS.items()},
    TEAM_EXPERIMENT: Experiment(TEAM_EXPERIMENT, "camnet's (one tracker against three)", run_team, takes_params=True),
}
