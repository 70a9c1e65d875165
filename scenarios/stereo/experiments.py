"""Freundlich et al. §V as commands: `camnet experiment nbv-static | nbv-mobile`.

Each runs the four methods (the supremum and centroid objectives of
Algorithm 1, and the straight and circle baselines of §V-C) on the same
targets (one seed per simulation), and writes runs/<id>/summary.json (per
method: the final mean localization error and covariance trace, and in how
many simulations its filter diverged, that is became inconsistent: the
targets' mean NEES over the last quarter of the run above the chi-square
95 % point), metrics.csv (one row per method, simulation and image)
and a plot like the paper's figure (mean error and trace per iteration), and
prints the summary. `--mode sim` runs each simulation in process
(`agents.stereo.sim.run_nbv`); `--mode up` runs each as a `camnet up` of a
one-camera stereo scenario in lockstep (world, camera agent, monitor and
router as processes), the results read back from its run folder.

Not printed, and chosen here (`Setup`): five targets; the number of
images (nbv-static 1200: the straight baseline stops at about image 490,
and the paper's Fig. 5 goes on long enough to show its filter diverge and
the NBV methods end below it, which they do after about 600 images at 0.1
b per image from 50 b; nbv-static-2d 300; `--param images=N` for another;
docs/freundlich_reading.md, "Readings"); the Olympic rings' geometry
(`world_sim.stereo`). As in §V-C the baselines travel, at each iteration,
the larger of the two NBV runs' distances. rho is 1, not §V's 100
(`agents.stereo.agent.StereoParams`; the readings weigh both).
"""

from __future__ import annotations

import csv
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import ValidationError

from camnet.agents.stereo.agent import METHODS, StereoParams
from camnet.agents.stereo.kf import CHI2_3_95, tail_mean
from camnet.agents.stereo.noise import NoiseModel, raw_covariance
from camnet.runtime.config import load, shipped_config
from camnet.runtime.cores import Report, cores, map_cores
from camnet.runtime.runfolder import new_experiment_dir, read_metrics, world_series, write_summary
from camnet.runtime.scenario import Experiment, Trials, mean_std
from camnet.scenarios.stereo.config import NOT_CONFIGURED, PARAMS_FIELDS, StereoCfg, StereoConfig
from camnet.scenarios.stereo.report import camera_path
from camnet.scenarios.stereo.single import NbvRun, run_nbv, run_nbv_batch
from camnet.world_sim.stereo import Distortion, StereoWorld, target_name, training_set
from camnet.world_sim.stereo import make_world as stereo_world

COLORS = {"supremum": "tab:red", "centroid": "tab:blue", "straight": "tab:green", "circle": "tab:purple"}


@dataclass(frozen=True)
class Setup:
    name: str
    figure: str
    paper: str
    kind: str  # the targets: world_sim.stereo.make_world's kind
    sims: int
    images: int
    quick_sims: int
    quick_images: int
    quick_start: tuple[float, float, float]
    plot_cf: str  # what the paper shows that `plot`'s error and trace curves compare with
    n_targets: int = 5
    start: tuple[float, float, float] = (-50.0, 0.0, 0.0)
    on_ground: bool = False


SETUPS = {
    s.name: s for s in [
        Setup("nbv-static", "Fig. 5",
              "§V-C, Fig. 5 (50 simulations, 3-D, targets in the unit cube, start 50 b away): straight has the "
              "lower trace until it stops at the FoV's edge, but supremum and centroid end with the lower "
              "error; once straight stops its filter diverges (error stalls or grows while the trace shrinks); "
              "circle, supremum and centroid do not diverge.",
              "static", 50, 1200, 3, 220, (-15.0, 0.0, 0.0), plot_cf="Fig. 5"),
        Setup("nbv-mobile", "Figs. 6-8",
              "§V-D, Fig. 8 (50 simulations, targets on the Olympic rings, constant-acceleration filters): "
              "error and trace fall, the trace flattening (process noise (7)); centroid slightly ahead of "
              "supremum; error-trace correlation 0.84 (centroid) and 0.87 (supremum).",
              "rings", 50, 400, 3, 150, (-15.0, 0.0, 0.0), plot_cf="Fig. 8"),
        Setup("nbv-static-2d", "Figs. 3-4",
              "§V-C, Figs. 3-4 (5 static targets in 2-D): straight is slightly better at first (range "
              "reduction), then re-observes from one spot and its filter diverges; circle, supremum and centroid "
              "keep moving and their error keeps falling; supremum and centroid reduce the error by an order of "
              "magnitude against straight (before it diverges) after about 23 observations.",
              "square", 10, 300, 2, 60, (-15.0, 0.0, 0.0), start=(-15.0, 0.0, 0.0), on_ground=True,
              plot_cf="§V-C's 2-D example (paths: Fig. 3; error in the text)"),
    ]
}


GRID_EXPERIMENT = "nbv-grid-heuristic"
GRID_METHODS = ("supremum", "grid-square", "grid-triangle")
GRID_COLORS = {"supremum": "tab:red", "grid-square": "tab:purple", "grid-triangle": "tab:green"}


def grid_params() -> StereoParams:
    """§VI's rig and §VI-C's set-up: b = 4 cm, a 54-pixel-wide image (1280
    downsampled 24 times; the FoV is not printed: 70 degrees), a ground robot,
    0.25 m grids, 10 images. The NBV camera travels at most 0.25 m per image,
    the grid's edge, so no method reaches further per image than another
    (the paper asks for about equal travel, 2.19 m for NBV over 9 moves,
    0.24 a move; here the travels are reported). With a 0.22 m bound
    instead, NBV's final trace (3.5e-4) lay between the triangular grid's
    (2.9e-4) and the square's (4.9e-4).
    Targets and start are not printed: three targets in a 0.6 m square, the
    camera 1.5 m from them. Nor is rho for §VI: §V's 100 is in units of b
    (phi ~ 1e3 b^2 there) and in metres with a 4 cm rig it outweighs psi and
    pushes the camera away; 1e-3 keeps the barrier to the FoV's edges."""
    return StereoParams(baseline=0.04, width_px=54.0, fov_deg=70.0, travel=0.25, grid_edge=0.25,
                        start=(-1.5, 0.0, 0.0), on_ground=True, rho=1e-3)


def run_grid(t: Trials) -> dict[str, Any]:
    """§VI-C, Figs. 14-15: NBV (supremum) against the square and triangular
    grid heuristics, the same targets per trial, 10 images each."""
    quick, mode = t.quick, t.mode
    p = grid_params()
    sims, images = t.trials or (4 if quick else 20), 10
    exp_dir = new_experiment_dir(t.runs_root, GRID_EXPERIMENT, quick)
    t.say(f"experiment {GRID_EXPERIMENT} (Figs. 14-15, --mode {mode}): {sims} trials x {len(GRID_METHODS)} methods, "
        f"{images} images -> {exp_dir}")
    runs: dict[str, list[NbvRun]] = {m: [] for m in GRID_METHODS}
    for seed in range(sims):
        for m in GRID_METHODS:
            rng = np.random.default_rng([seed, 14])
            targets = np.column_stack([rng.uniform(-0.3, 0.3, 3), rng.uniform(-0.3, 0.3, 3), np.zeros(3)])
            runs[m].append(run_one(t, p, m, StereoWorld(p.rig(), targets, "static", dt=p.dt, seed=seed), images,
                                   exp_dir / "runs", f"{GRID_EXPERIMENT}-{m}-s{seed}", placed=True))
    travel = {m: [sum(r.moves()) for r in rs] for m, rs in runs.items()}
    methods = {m: {"final_error_m": mean_std([r.error[-1] for r in rs]),
                   "final_trace_m2": mean_std([r.trace[-1] for r in rs]), "travel_m": mean_std(travel[m]),
                   "diverged": sum(diverged(r) for r in rs),
                   "all_targets_in_view_every_image": sum(all(r.all_in_view) for r in rs)}
               for m, rs in runs.items()}
    summary = {"experiment": GRID_EXPERIMENT, "figure": "Figs. 14-15", "mode": mode, "quick": quick, "trials": sims,
               "images": images, "methods": methods,
               "paper": "§VI-C, 20 trials, 10 images: mean travel square 2.31 m, triangular 2.22 m, NBV 2.19 m; the "
                        "square grid's error diverges (re-observing from the same spots), the triangular is similar "
                        "to NBV; NBV has the lowest trace, the square grid a very poor one.",
               "experiment_dir": str(exp_dir)}
    write_summary(exp_dir, summary)
    with (exp_dir / "metrics.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["method", "trial", "image", "mean_error_m", "mean_trace_m2", "camera_x_m", "camera_y_m"])
        for m in GRID_METHODS:
            for k, r in enumerate(runs[m]):
                for i, (e, tr, pose) in enumerate(zip(r.error, r.trace, r.poses)):
                    w.writerow([m, k, i, f"{e:.6g}", f"{tr:.6g}", f"{pose[0]:.6g}", f"{pose[1]:.6g}"])
    summary["plot"] = str(plot_grid(runs, exp_dir))
    lines = [f"{GRID_EXPERIMENT} (Figs. 14-15): {sims} trials x {images} images" + (" (quick)" if quick else ""),
             "  method          final error [m]   final trace [m^2]   travel [m]   inconsistent"]
    for m, r in methods.items():
        lines.append(f"  {m:<14} {r['final_error_m']['mean']:10.4f}        {r['final_trace_m2']['mean']:10.3e}"
                     f"        {r['travel_m']['mean']:6.2f}       {r['diverged']:>3}/{sims}")
    lines.append(f"  paper: {summary['paper']}")
    lines.append(f"  summary: {exp_dir}/summary.json   plot: {summary['plot']}")
    print("\n".join(lines))
    return summary


def plot_grid(runs: dict[str, list[NbvRun]], out_dir: Path) -> Path:
    """Trial 0's camera paths from above (cf. Fig. 14 (a)-(c)) and each
    method's mean error and trace against the images taken, averaged over
    the trials and the targets (cf. Fig. 15, which shows one target)."""
    from camnet.runtime.plots import plt, save, top_view

    fig, axes = plt.subplots(1, 3, figsize=(15, 4.8), constrained_layout=True)
    for m, rs in runs.items():
        path = np.array(rs[0].poses)[:, :2]
        axes[0].plot(*path.T, "o-", color=GRID_COLORS[m], ms=3, label=m)
        axes[0].plot(*path[0], "s", color=GRID_COLORS[m], ms=7, mfc="none")
        images = np.arange(1, len(rs[0].error) + 1)
        axes[1].semilogy(images, np.mean([r.error for r in rs], axis=0), color=GRID_COLORS[m], label=m)
        axes[2].semilogy(images, np.mean([r.trace for r in rs], axis=0), color=GRID_COLORS[m], label=m)
    top_view(axes[0], "trial 0: camera paths (□: start; cf. Fig. 14 (a)-(c))")
    for a, label, title in ((axes[1], "mean localization error [m]", "cf. Fig. 15 (a)"),
                            (axes[2], "mean trace of the position covariance [m^2]", "cf. Fig. 15 (b)")):
        a.set_xlabel("images taken [images]")
        a.set_ylabel(label)
        a.set_title(title)
        a.grid(alpha=0.3, which="both")
        a.legend(fontsize=8)
    fig.suptitle(f"{GRID_EXPERIMENT}: cf. Freundlich et al. Figs. 14-15, means over {len(next(iter(runs.values())))} "
                 "trials and the targets (Fig. 15: one target)")
    return save(fig, out_dir / f"{GRID_EXPERIMENT}.png")


NOISE_EXPERIMENT = "nbv-noise-model"
DISTORTION = Distortion(dy_right=1.5, f_right_scale=1.003, y_per_disparity=0.02)  # not the paper's: a sim's


def run_noise_model(t: Trials) -> dict[str, Any]:
    """§VI-A, Figs. 10-11: 600 training pairs from world_sim with a
    calibration error (`DISTORTION`), the correction (36) and Q fitted to
    them; then the supremum camera on fresh targets with raw pixels and the
    raw residuals' covariance, against corrected pixels and the learned Q,
    scored by the final NEES of each target and how often the truth lies in
    the filter's 95 % ellipsoid."""
    quick, mode = t.quick, t.mode
    p = StereoParams(start=(-10.0, 0.0, 0.0))
    rig = p.rig()
    raw, truth = training_set(rig, DISTORTION, 600, seed=0)
    model = NoiseModel.fit(raw, truth)
    Q_uc = raw_covariance(raw, truth)
    sims, images = t.trials or (3 if quick else 20), 30 if quick else 60
    exp_dir = new_experiment_dir(t.runs_root, NOISE_EXPERIMENT, quick)
    t.say(f"experiment {NOISE_EXPERIMENT} (Figs. 10-11, --mode {mode}): 600 training pairs, {sims} simulations x "
        f"{images} images -> {exp_dir}")
    np.savetxt(exp_dir / "training_set.csv", np.column_stack([raw, truth]), delimiter=",", fmt="%.6f",
               header="raw_x_L,raw_x_R,raw_y,true_x_L,true_x_R,true_y", comments="")
    arms = {"raw pixels, Q_uc": (replace(p, Q=tuple(Q_uc.ravel())), None),
            "corrected pixels, learned Q": (replace(p, Q=tuple(model.Q.ravel())), model)}
    nees: dict[str, list[float]] = {a: [] for a in arms}
    errors: dict[str, list[float]] = {a: [] for a in arms}
    inconsistent = dict.fromkeys(arms, 0)
    for seed in range(sims):
        for arm, (pa, noise) in arms.items():
            world = StereoWorld.static_cube(rig, 5, seed + 100, dt=p.dt, distortion=DISTORTION)
            run = run_one(t, pa, "supremum", world, images, exp_dir / "runs",
                          f"{NOISE_EXPERIMENT}-{'corrected' if noise else 'raw'}-s{seed}", noise=noise)
            nees[arm] += run.final_nees
            errors[arm].append(run.error[-1])
            inconsistent[arm] += int(diverged(run))
    e_raw = truth - raw
    e_cor = truth - model.correct(raw)
    summary = {
        "experiment": NOISE_EXPERIMENT, "figure": "Figs. 10-11", "mode": mode, "quick": quick, "simulations": sims,
        "images": images,
        "paper": "§VI-A: raw pixels have a biased, skewed error and make the KF inconsistent (its 95 % ellipses "
                 "miss the truth); the corrected pixels with the learned Q keep it consistent.",
        "distortion": DISTORTION.__dict__, "beta": model.beta.tolist(), "Q_learned": model.Q.tolist(),
        "Q_raw": Q_uc.tolist(), "raw_residual_mean_px": e_raw.mean(axis=0).tolist(),
        "corrected_residual_mean_px": e_cor.mean(axis=0).tolist(),
        "arms": {a: {"mean_nees": float(np.mean(nees[a])), "in_95_pct_ellipsoid": float(np.mean(
            np.array(nees[a]) <= CHI2_3_95)) * 100.0, "final_error_b": mean_std(errors[a]),
            "diverged": inconsistent[a]} for a in arms},
        "experiment_dir": str(exp_dir)}
    write_summary(exp_dir, summary)
    with (exp_dir / "metrics.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["arm", "target", "final_nees"])
        for a in arms:
            for k, v in enumerate(nees[a]):
                w.writerow([a, k, f"{v:.6g}"])
    summary["plot"] = str(plot_noise(e_raw, e_cor, nees, exp_dir))
    lines = [f"{NOISE_EXPERIMENT} (Figs. 10-11): {sims} simulations x {images} images" + (" (quick)" if quick else ""),
             f"  training residual mean [px]: raw {np.round(e_raw.mean(axis=0), 3).tolist()}, corrected "
             f"{np.round(e_cor.mean(axis=0), 3).tolist()}",
             "  arm                           mean NEES (3 expected)   truth in the 95 % ellipsoid   final error [b]"]
    for a, r in summary["arms"].items():
        lines.append(f"  {a:<29} {r['mean_nees']:10.2f}              {r['in_95_pct_ellipsoid']:6.1f} %"
                     f"                  {r['final_error_b']['mean']:.4f}")
    lines.append(f"  paper: {summary['paper']}")
    lines.append(f"  summary: {exp_dir}/summary.json   plot: {summary['plot']}")
    print("\n".join(lines))
    return summary


def plot_noise(e_raw: np.ndarray, e_cor: np.ndarray, nees: dict[str, list[float]], out_dir: Path) -> Path:
    """Residuals before and after the correction (cf. Fig. 10) and the final
    NEES of each arm against the chi-square 95 % point (Fig. 11 shows the
    same consistency as 95 % ellipses on the ground plane)."""
    from camnet.runtime.plots import plt, save

    fig, axes = plt.subplots(1, 3, figsize=(14, 4.8), constrained_layout=True)
    for ax, e, title in ((axes[0], e_raw, "raw pixels (cf. Fig. 10, left)"),
                         (axes[1], e_cor, "corrected pixels (36) (cf. Fig. 10, right)")):
        ax.scatter(e[:, 0] - e[:, 1], e[:, 2], s=6, alpha=0.6)
        ax.axhline(0, color="grey", lw=0.8)
        ax.axvline(0, color="grey", lw=0.8)
        ax.set_title(f"training residuals, {title}")
        ax.set_xlabel("disparity error [px]")
        ax.set_ylabel("y error [px]")
        ax.grid(alpha=0.3)
    values = np.maximum(np.concatenate([np.asarray(v, float) for v in nees.values()]), 1e-3)
    bins = np.logspace(np.log10(values.min()), np.log10(max(values.max(), CHI2_3_95)), 21)
    for arm, v in nees.items():
        axes[2].hist(np.maximum(v, 1e-3), bins=bins, alpha=0.6, label=arm)
    axes[2].axvline(CHI2_3_95, color="black", ls="--", label="chi-square 95 % point (3 dof)")
    axes[2].set_xscale("log")
    axes[2].set_xlabel("final NEES per target [dimensionless]")
    axes[2].set_ylabel("targets [count]")
    axes[2].set_title("filter consistency (cf. Fig. 11)")
    axes[2].legend(fontsize=8)
    fig.suptitle(f"{NOISE_EXPERIMENT}: cf. Freundlich et al. Figs. 10-11")
    return save(fig, out_dir / f"{NOISE_EXPERIMENT}.png")


def make_world(setup: Setup, p: StereoParams, seed: int) -> StereoWorld:
    return stereo_world(setup.kind, p.rig(), seed, n=setup.n_targets, dt=p.dt)


UP_TIME_SCALE = 20.0  # --mode up: world seconds per wall second (lockstep: the world waits for the camera anyway)


def one_camera_config(p: StereoParams, method: str, seed: int, images: int, name: str, *, targets: str = "static",
                      n_targets: int = 5, positions: list[list[float]] | None = None,
                      look: list[float] | None = None, schedule: list[float] | None = None,
                      distortion: Distortion | None = None, noise: NoiseModel | None = None) -> StereoConfig:
    """A stereo scenario of one camera (`c1`) with the experiment's parameters,
    in lockstep (runs comparable with --mode sim). It runs `images` moves,
    one more than the experiment's images: the world scores an image's
    estimates in its next step's message."""
    stereo = {k: (list(v) if isinstance(v, tuple) else v) for k, v in p.__dict__.items() if k not in NOT_CONFIGURED}
    return StereoConfig.model_validate({
        "scenario": "stereo",
        "run": {"name": name, "seed": seed, "duration_s": images * p.dt, "time_scale": UP_TIME_SCALE},
        "stereo": {**stereo, "method": method, "objective": "own", "targets": targets, "n_targets": n_targets,
                   "positions": positions or [], "lockstep": True,
                   **({"distortion": [distortion.dy_right, distortion.f_right_scale, distortion.y_per_disparity]}
                      if distortion else {}),
                   **({"correction": noise.beta.tolist(), "Q": noise.Q.ravel().tolist()} if noise else {})},
        "robots": [{"id": "c1", "start": list(p.start), "look": look or [0.0, 0.0, 0.0],
                    "travel_schedule": schedule or []}],
    })


def run_up(t: Trials, cfg: StereoConfig, root: Path, images: int) -> NbvRun:
    """`camnet up` of a one-camera config under root; its first `images`
    images' scores, as `run_nbv` gives them (image 0's targets in view: the
    targets it estimated after it)."""
    run_dir = t.run_folder(cfg, root)
    rows = read_metrics(run_dir)

    def series(name: str) -> list[float]:
        return [float(v) for v in world_series(rows, f"{name}/c1")[:, 1]]

    run = NbvRun(cfg.method("c1"))
    run.error, run.trace, run.nees = series("own_error")[:images], series("own_trace")[:images], \
        series("own_nees")[:images]
    run.seen = [int(v) for v in (series("estimated")[:1] + series("seen"))[:images]]
    run.all_in_view = [n == cfg.stereo.count for n in run.seen]
    run.poses = [np.array(cfg.robots[0].start, float), *camera_path(rows, "c1")[:images - 1]]
    last = images * cfg.dt  # the message that scores image images - 1
    run.final_nees = [float(s[np.isclose(s[:, 0], last), 1][0]) for s in (
        world_series(rows, f"own_nees_{target_name(i)}/c1") for i in range(cfg.stereo.count))
        if np.isclose(s[:, 0], last).any()]  # each target estimated at the last image
    if len(run.error) < images:
        raise RuntimeError(f"{run_dir}: {len(run.error)} images scored, expected {images} (see its logs/)")
    return run


def run_one(t: Trials, p: StereoParams, method: str, world: StereoWorld, images: int, root: Path, name: str, *,
            targets: str = "static", n_targets: int = 5, placed: bool = False,
            schedule: list[float] | None = None, noise: NoiseModel | None = None) -> NbvRun:
    """One simulation: in process (`run_nbv`), or as a `camnet up` of the
    same scenario (`placed`: the world's targets by position; the world's
    distortion; `noise`: the cameras correct their pixels with it and use
    its Q, else p's Q)."""
    if t.mode == "sim":
        return run_nbv(p, method, world, images, travel_schedule=schedule, noise=noise)
    cfg = one_camera_config(p, method, world.seed, images, name, targets=targets, n_targets=n_targets,
                            positions=[list(map(float, x)) for x in world.targets] if placed else None,
                            look=[float(v) for v in world.targets.mean(axis=0)], schedule=schedule,
                            distortion=world.distortion, noise=noise)
    return run_up(t, cfg, root, images)


def tail_nees(run: NbvRun) -> float:
    """The targets' mean NEES over the run's last quarter."""
    return tail_mean(run.nees)


def diverged(run: NbvRun) -> bool:
    """The filter no longer believes its error: `tail_nees` above the
    chi-square 95 % point (its trace says it knows the targets better than
    it does)."""
    return tail_nees(run) > CHI2_3_95


def baseline_schedule(supremum: NbvRun, centroid: NbvRun) -> list[float]:
    """§V-C: the baselines travel, at each iteration, the larger of the two NBV runs' distances."""
    return [max(a, b) for a, b in zip(supremum.moves(), centroid.moves())]


POOL_MIN_IMAGES = 2000  # simulations x images below which one process is quicker than spawning workers (~1 s each)


def simulate_all(setup: Setup, p: StereoParams, images: int, sims: int, say: Report) -> dict[str, list[NbvRun]]:
    """`simulate` of seeds 0 .. sims - 1, the seeds split over the cores
    (`runtime.cores.map_cores`) when the work is large enough to pay for it."""
    chunks = [[int(s) for s in c] for c in np.array_split(np.arange(sims), cores() if sims * images >= POOL_MIN_IMAGES
                                                        else 1) if len(c)]
    parts = map_cores(partial(simulate, setup, p, images), chunks, say)
    return {m: [r for part in parts for r in part[m]] for m in METHODS}


def simulate(setup: Setup, p: StereoParams, images: int, seeds: list[int], report: Report) -> dict[str, list[NbvRun]]:
    """The four methods on each seed's targets in process, every seed's
    cameras side by side (`single.run_nbv_batch`, the same runs as
    `single.run_nbv` to round-off): supremum and centroid, then the
    baselines on their schedule."""
    wall0 = time.monotonic()
    span = f"simulations {seeds[0] + 1}-{seeds[-1] + 1}" if len(seeds) > 1 else f"simulation {seeds[0] + 1}"
    every = max(1, images // 5)

    def progress(what: str) -> Callable[[int], None]:
        def at(k: int) -> None:
            if (k + 1) % every == 0:
                report(f"  {span}, {what}: image {k + 1}/{images}   ({time.monotonic() - wall0:.0f} s)")
        return at

    def worlds(n: int) -> list[StereoWorld]:
        return [make_world(setup, p, s) for s in seeds for _ in range(n)]

    nbv = run_nbv_batch(p, ["supremum", "centroid"] * len(seeds), worlds(2), images,
                        progress=progress("supremum and centroid"))
    sup, cen = nbv[0::2], nbv[1::2]
    schedules = [baseline_schedule(a, b) for a, b in zip(sup, cen) for _ in range(2)]
    base = run_nbv_batch(p, ["straight", "circle"] * len(seeds), worlds(2), images, schedules,
                         progress=progress("straight and circle"))
    runs = {"supremum": sup, "centroid": cen, "straight": base[0::2], "circle": base[1::2]}
    for k, s in enumerate(seeds):
        report(f"  simulation {s + 1}: final error " + ", ".join(f"{m} {runs[m][k].error[-1]:.3f}" for m in METHODS))
    return runs


def with_params(p: StereoParams, params: dict[str, Any]) -> StereoParams:
    """p with --param KEY=VALUE overrides of its fields, checked as the
    config's [stereo] keys are (`config.StereoCfg`)."""
    unknown = sorted(set(params) - set(PARAMS_FIELDS))
    if unknown:
        raise ValueError(f"--param {unknown[0]}: not a stereo parameter; one of {', '.join(sorted(PARAMS_FIELDS))}")
    if not params:
        return p
    try:
        cfg = StereoCfg.model_validate({**{k: getattr(p, k) for k in PARAMS_FIELDS}, **params})
    except ValidationError as e:
        raise ValueError(f"--param: {e.errors()[0]['loc'][0]}: {e.errors()[0]['msg']}") from None
    return cfg.params(start=p.start)


def run_setup(setup: Setup, t: Trials) -> dict[str, Any]:
    """§V's experiment `setup`: the four methods on the same targets per
    simulation, with --param overrides of StereoParams and of the number of
    images (`images`; the readings of docs/freundlich_reading.md)."""
    name, quick, mode = setup.name, t.quick, t.mode
    p = StereoParams(model="accel" if setup.kind == "rings" else "static", start=setup.start,
                     on_ground=setup.on_ground)
    if quick:
        p = replace(p, start=setup.quick_start)
    params = dict(t.params)
    images = int(params.pop("images", setup.quick_images if quick else setup.images))
    if images < 2:
        raise ValueError(f"--param images={images}: at least 2")
    p = with_params(p, params)
    sims = t.trials or (setup.quick_sims if quick else setup.sims)
    exp_dir = new_experiment_dir(t.runs_root, name, quick)
    t.say(f"experiment {name} ({setup.figure}, --mode {mode}): {sims} simulations x {len(METHODS)} methods, "
        f"{images} images each, start {p.start} -> {exp_dir}")
    wall0 = time.monotonic()
    if mode == "sim":
        runs = simulate_all(setup, p, images, sims, t.say)
    else:
        runs = {m: [] for m in METHODS}
        for seed in range(sims):
            for m in ("supremum", "centroid"):
                runs[m].append(run_one(t, p, m, make_world(setup, p, seed), images, exp_dir / "runs",
                                       f"{name}-{m}-s{seed}", targets=setup.kind, n_targets=setup.n_targets))
            for m in ("straight", "circle"):
                runs[m].append(run_one(t, p, m, make_world(setup, p, seed), images, exp_dir / "runs",
                                       f"{name}-{m}-s{seed}", targets=setup.kind, n_targets=setup.n_targets,
                                       schedule=baseline_schedule(runs["supremum"][-1], runs["centroid"][-1])))
            t.say(f"  simulation {seed + 1}/{sims}: final error " + ", ".join(
                f"{m} {runs[m][-1].error[-1]:.3f}" for m in METHODS) + f"   ({time.monotonic() - wall0:.0f} s)")
    t.say(f"  {sims} simulations in {time.monotonic() - wall0:.1f} s")
    summary = summarize(setup, quick, sims, images, p, runs)
    summary["mode"] = mode
    summary["overrides"] = dict(t.params)  # --param: the reading, where not the defaults
    summary["experiment_dir"] = str(exp_dir)
    write_summary(exp_dir, summary)
    with (exp_dir / "metrics.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["method", "simulation", "image", "mean_error_b", "mean_trace_b2", "targets_in_view",
                    "camera_x_b", "camera_y_b", "camera_z_b", "mean_nees"])
        for m in METHODS:
            for k, r in enumerate(runs[m]):
                for i, (e, tr, n, pose) in enumerate(zip(r.error, r.trace, r.seen, r.poses)):
                    q = r.nees[i] if i < len(r.nees) else float("nan")
                    w.writerow([m, k, i, f"{e:.6g}", f"{tr:.6g}", n, *(f"{v:.9g}" for v in pose), f"{q:.6g}"])
    summary["plot"] = str(plot(setup, runs, exp_dir))
    print(format_summary(summary))
    return summary


def summarize(setup: Setup, quick: bool, sims: int, images: int, p: StereoParams,
              runs: dict[str, list[NbvRun]]) -> dict[str, Any]:
    methods = {}
    for m in METHODS:
        rs = runs[m]
        methods[m] = {
            "final_error_b": mean_std([r.error[-1] for r in rs]),
            "final_trace_b2": mean_std([r.trace[-1] for r in rs]),
            "min_error_b": mean_std([float(np.nanmin(r.error)) for r in rs]),
            "diverged": sum(diverged(r) for r in rs),
            "all_targets_in_view_every_image": sum(all(r.all_in_view) for r in rs),
            # as the paper's: of the error and trace curves averaged over the simulations
            "error_trace_correlation": float(np.corrcoef(np.nanmean([r.error for r in rs], axis=0),
                                                         np.nanmean([r.trace for r in rs], axis=0))[0, 1]),
            "final_mean_nees": mean_std([tail_nees(r) for r in rs]),
        }
    return {"experiment": setup.name, "figure": setup.figure, "mode": "sim", "quick": quick, "simulations": sims,
            "images": images, "paper": setup.paper, "methods": methods,
            "params": {k: (list(v) if isinstance(v, tuple) else v) for k, v in p.__dict__.items()}}


def format_summary(s: dict[str, Any]) -> str:
    lines = [f"{s['experiment']} ({s['figure']}), {s['simulations']} simulations x {s['images']} images"
             + (" (quick)" if s["quick"] else "")
             + ("".join(f", {k} = {v}" for k, v in s.get("overrides", {}).items())),
             "  method      final error [b]     final trace [b^2]    inconsistent   all in view   corr(error, trace)"]
    for m, r in s["methods"].items():
        lines.append(f"  {m:<10} {r['final_error_b']['mean']:8.4f} ± {r['final_error_b']['std']:6.4f}"
                     f"   {r['final_trace_b2']['mean']:9.2e}        {r['diverged']:>3}/{s['simulations']:<5}"
                     f"   {r['all_targets_in_view_every_image']:>3}/{s['simulations']:<3}"
                     f"        {r['error_trace_correlation']:5.2f}")
    lines.append(f"  paper: {s['paper']}")
    lines.append(f"  summary: {s['experiment_dir']}/summary.json   plot: {s.get('plot', '')}")
    return "\n".join(lines)


def plot(setup: Setup, runs: dict[str, list[NbvRun]], out_dir: Path) -> Path:
    """Mean localization error (top) and mean covariance trace (middle)
    against the images taken, over the simulations, log scale, as in the
    paper's figure (`Setup.plot_cf`); and the filters' mean NEES (bottom:
    not in the paper; above the chi-square 95 % point a filter believes it
    knows the targets better than it does)."""
    from camnet.runtime.plots import plt, save

    fig, (a1, a2, a3) = plt.subplots(3, 1, figsize=(8, 9.5), sharex=True, constrained_layout=True)
    for m, rs in runs.items():
        e = np.nanmean([r.error for r in rs], axis=0)
        t = np.nanmean([r.trace for r in rs], axis=0)
        images = np.arange(1, len(e) + 1)
        a1.semilogy(images, e, color=COLORS[m], label=m)
        a2.semilogy(images, t, color=COLORS[m], label=m)
        if all(len(r.nees) == len(e) for r in rs):
            a3.semilogy(images, np.nanmean([r.nees for r in rs], axis=0), color=COLORS[m], label=m)
    a3.axhline(CHI2_3_95, color="black", ls="--", lw=0.8, label="chi-square 95 % point (3 dof)")
    a1.set_ylabel("mean localization error [b]")
    a2.set_ylabel("mean trace of the position covariance [b^2]")
    a3.set_ylabel("mean NEES of the targets [dimensionless]")
    a3.set_xlabel("images taken [images]")
    a1.set_title(f"{setup.name}, means over {len(next(iter(runs.values())))} simulations\n"
                 f"cf. Freundlich et al. {setup.plot_cf}")
    a2.set_title("mean covariance trace")
    a3.set_title("filter consistency (not in the paper)")
    for a in (a1, a2, a3):
        a.grid(alpha=0.3, which="both")
        a.legend(fontsize=8)
    return save(fig, out_dir / f"{setup.name}.png")


TEAM_EXPERIMENT = "nbv-team"
TEAM_CONFIG = "stereo_team.toml"
TEAM_ARMS = {  # arm -> (cameras, objective)
    "1 camera": (["c1"], "own"),
    "3 cameras, own objective": (["c1", "c2", "c3"], "own"),
    "3 cameras, team objective": (["c1", "c2", "c3"], "team"),
}
TEAM_COLORS = {"1 camera": "tab:grey", "3 cameras, own objective": "tab:orange",
               "3 cameras, team objective": "tab:blue"}


def team_config(arm: str, seed: int, images: int) -> StereoConfig:
    """configs/stereo_team.toml with the arm's cameras and objective, in
    lockstep, `images` moves."""
    cameras, objective = TEAM_ARMS[arm]
    base = load(StereoConfig, shipped_config(TEAM_CONFIG))
    robots = [r.model_dump() for r in base.robots if r.id in cameras]
    return load(StereoConfig, shipped_config(TEAM_CONFIG), {"run.seed": seed, "run.duration_s": images * base.dt,
                                    "run.time_scale": UP_TIME_SCALE / 4, "stereo.objective": objective,
                                    "stereo.lockstep": True, "robots": robots})


def team_series_sim(t: Trials, cfg: StereoConfig) -> dict[str, list[float]]:
    """c1's scores per image in camnet sim: own and team error, trace, in95."""
    sim = t.simulate(cfg)
    sim.start()
    out: dict[str, list[float]] = {k: [] for k in TEAM_SERIES}
    ref = sim.world

    def record() -> None:
        sc = ref.scores.get("c1", {})
        for kind in ("own", "team"):
            for name in ("error", "trace", "in95"):
                fresh = kind in sc and sc[kind].step == ref.k
                out[f"{kind}_{name}"].append(getattr(sc[kind], name) if fresh else float("nan"))

    record()
    for _ in range(cfg.steps - 1):
        sim.tick()
        record()
    return out


TEAM_SERIES = ("own_error", "own_trace", "own_in95", "team_error", "team_trace", "team_in95")


def team_series_up(t: Trials, cfg: StereoConfig, root: Path) -> dict[str, list[float]]:
    """The same from the run folder of a `camnet up` of cfg."""
    rows = read_metrics(t.run_folder(cfg, root))
    return {k: [float(v) for v in world_series(rows, f"{k}/c1")[:, 1]][:cfg.steps] for k in TEAM_SERIES}


def run_team(t: Trials) -> dict[str, Any]:
    """nbv-team (camnet's extension, the paper's "multiple observers"): one
    camera against three, each arm on the same targets (seeds); the scores
    of c1's own and team estimates per image."""
    quick, mode = t.quick, t.mode
    n_runs, images = t.trials or (2 if quick else 10), 40 if quick else 150
    exp_dir = new_experiment_dir(t.runs_root, TEAM_EXPERIMENT, quick)
    t.say(f"experiment {TEAM_EXPERIMENT}: {len(TEAM_ARMS)} arms x {n_runs} runs, {images} images, {mode} mode "
        f"-> {exp_dir}")
    wall0 = time.monotonic()
    results: dict[str, list[dict[str, list[float]]]] = {}
    for arm in TEAM_ARMS:
        cfgs = [team_config(arm, seed, images) for seed in range(n_runs)]
        results[arm] = [team_series_sim(t, c) if mode == "sim" else team_series_up(t, c, exp_dir / "runs")
                        for c in cfgs]
        t.say(f"  {arm}: c1's final team error {np.mean([r['team_error'][-1] for r in results[arm]]):.5f} b   "
            f"({time.monotonic() - wall0:.0f} s)")
    arms = {arm: {
        "final_own_error_b": mean_std([r["own_error"][-1] for r in rs]),
        "final_team_error_b": mean_std([r["team_error"][-1] for r in rs]),
        "final_team_trace_b2": mean_std([r["team_trace"][-1] for r in rs]),
        "team_in_95_pct_ellipsoid": 100.0 * float(np.mean([r["team_in95"][-1] for r in rs])),
        "own_in_95_pct_ellipsoid": 100.0 * float(np.mean([r["own_in95"][-1] for r in rs])),
    } for arm, rs in results.items()}
    summary = {"experiment": TEAM_EXPERIMENT, "mode": mode, "quick": quick, "runs_per_arm": n_runs, "images": images,
               "arms": arms, "experiment_dir": str(exp_dir)}
    write_summary(exp_dir, summary)
    with (exp_dir / "metrics.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["arm", "run", "image", *TEAM_SERIES])
        for arm, rs in results.items():
            for k, r in enumerate(rs):
                for i in range(len(r["own_error"])):
                    w.writerow([arm, k, i, *(f"{r[s][i]:.6g}" for s in TEAM_SERIES)])
    summary["plot"] = str(plot_team(results, exp_dir))
    lines = [f"{TEAM_EXPERIMENT}: {n_runs} runs per arm, {images} images, {mode} mode (c1's estimates)",
             "  arm                          final error, own [b]   final error, team [b]   team trace [b^2]   "
             "team in 95 % ellipsoid"]
    for arm, a in arms.items():
        lines.append(f"  {arm:<28} {a['final_own_error_b']['mean']:10.5f}             "
                     f"{a['final_team_error_b']['mean']:10.5f}            {a['final_team_trace_b2']['mean']:9.2e}"
                     f"          {a['team_in_95_pct_ellipsoid']:5.1f} %")
    lines.append(f"  summary: {exp_dir}/summary.json   plot: {summary['plot']}")
    print("\n".join(lines))
    return summary


def plot_team(results: dict[str, list[dict[str, list[float]]]], out_dir: Path) -> Path:
    """c1's team error and trace against the images taken, averaged over
    the runs, per arm (own estimates dotted)."""
    from camnet.runtime.plots import plt, save

    fig, (a1, a2) = plt.subplots(1, 2, figsize=(12, 4.8), constrained_layout=True)
    for arm, rs in results.items():
        for ax, name in ((a1, "error"), (a2, "trace")):
            team = np.nanmean([r[f"team_{name}"] for r in rs], axis=0)
            images = np.arange(1, len(team) + 1)
            ax.semilogy(images, team, color=TEAM_COLORS[arm], label=f"{arm}: team")
            ax.semilogy(images, np.nanmean([r[f"own_{name}"] for r in rs], axis=0), ":", color=TEAM_COLORS[arm],
                        label=f"{arm}: own")
    a1.set_title("c1: mean localization error")
    a1.set_ylabel("mean localization error [b]")
    a2.set_title("c1: mean covariance trace")
    a2.set_ylabel("mean trace of the position covariance [b^2]")
    for ax in (a1, a2):
        ax.set_xlabel("images taken [images]")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7)
    fig.suptitle(f"{TEAM_EXPERIMENT}: one camera against three, means of {len(next(iter(results.values())))} runs "
                 "per arm (camnet's extension; no counterpart figure in the paper)")
    return save(fig, out_dir / f"{TEAM_EXPERIMENT}.png")


EXPERIMENTS = {
    **{name: Experiment(name, setup.figure, partial(run_setup, setup), takes_params=True)
       for name, setup in SETUPS.items()},
    NOISE_EXPERIMENT: Experiment(NOISE_EXPERIMENT, "Figs. 10-11", run_noise_model),
    GRID_EXPERIMENT: Experiment(GRID_EXPERIMENT, "Figs. 14-15", run_grid),
    TEAM_EXPERIMENT: Experiment(TEAM_EXPERIMENT, "camnet's (one camera against three)", run_team),
}
