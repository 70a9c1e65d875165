"""`camnet experiment nbv-readings`: §V-C's two static experiments under each
reading of what the paper leaves unprinted, and which of its claims hold
under each (issue 19; docs/freundlich_reading.md, "Readings").

A reading (`READINGS`) is a set of StereoParams overrides (the same as
`camnet experiment nbv-static --param KEY=VALUE`): the barrier's weight rho
and the unit of phi (29) it is meant in (`flow.phi_scale`), the pixel
covariance Q; and, not a parameter of the camera, the run's length and the
2-D camera's start (neither printed). For each reading both set-ups run in
full (nbv-static: 50 simulations x 1200 images from 50 b; nbv-static-2d: 10
x 300 from 15 b, unless the reading says otherwise), and the claims of §V-C's text are scored against the
curves averaged over the simulations, as the paper's figures are:

- 3-D, "the straight baseline method outperforms the supremum and centroid
  objective in terms of the trace ... up to the point when it stops":
  straight's mean trace below both NBV methods' at 90 % of the images from
  a tenth of its (median) stop to the stop;
- 3-D, "the centroid and supremum objectives still outperform the straight
  baseline method in terms of localization error": both NBV methods' mean
  final error below straight's;
- "once the stereo rig following the straight baseline method stops moving
  ... [it] causes the KF to diverge", and "the KFs from the rigs following
  the circle baseline and the centroid and supremum objectives do not
  diverge", in two senses: inconsistent (tail NEES above the chi-square 95 %
  point), and the paper's own picture of it, an error that stops falling
  while the trace shrinks (`error_rises`): straight in at least half the
  simulations, each of the others in at most a tenth;
- 2-D, "the supremum and centroid objectives reduce noise by an order of
  magnitude compared to the straight baseline (before its KF diverges)
  after around 23 observations": straight's mean error at least 10 times
  each NBV method's at image 23.
"""

from __future__ import annotations

import csv
import time
from typing import Any

import numpy as np

from camnet.agents.stereo.agent import METHODS, StereoParams
from camnet.runtime.runfolder import new_experiment_dir, write_summary
from camnet.runtime.scenario import Experiment, Trials
from camnet.scenarios.stereo.experiments import COLORS, SETUPS, Setup, make_world, simulate_all, summarize, with_params
from camnet.scenarios.stereo.single import NbvRun

NAME = "nbv-readings"
QUANTIZATION_Q = [1 / 12, 0.0, 0.0, 0.0, 1 / 12, 0.0, 0.0, 0.0, 1 / 12]  # rounding's own variance, 1/12 px^2
READINGS: dict[str, dict[str, Any]] = {  # label -> StereoParams overrides, and "setup" overrides of a Setup's own
    "camnet: rho 1, phi in b^2, 1200 / 300 images": {},
    "camnet 0.x: 600 / 150 images": {"setup": {"images_scale": 0.5}},
    "as printed: rho 100, phi in b^2": {"rho": 100.0},
    "rho 100, phi in pixels^2": {"rho": 100.0, "phi_units": "px2"},
    "rho 100, phi / z^2": {"rho": 100.0, "phi_units": "range"},
    "Q = I/12": {"Q": QUANTIZATION_Q},
    "the 2-D camera from 5 b": {"setup": {"start_2d": (-5.0, 0.0, 0.0)}},
}
OBSERVATION_2D = 23  # §V-C: "after around 23 observations"


def stop_image(run: NbvRun) -> int:
    """The image from which a straight run stays put (its length if it never stops)."""
    moving = np.flatnonzero(np.any(np.diff(np.array(run.poses), axis=0) != 0, axis=1))
    return int(moving[-1]) + 2 if len(moving) else 1


def disparity_rounding(setup: Setup, p: StereoParams, runs: list[NbvRun]) -> dict[str, float]:
    """Why a filter stays consistent or not (§V-C: "the individual measurement
    bias changes when the relative vector changes"): over the last quarter
    of each run, each target's disparity rounding error round(d) - d with
    d = f b / range (the range standing for the depth z; targets near the
    optical axis). I.i.d. uniform rounding has mean 0, std 0.289 px and no
    correlation from one image to the next."""
    bias, std, lag1 = [], [], []
    rig = p.rig()
    for seed, run in enumerate(runs):
        targets = make_world(setup, p, seed).targets
        d = rig.f * rig.b / np.array([np.linalg.norm(targets - r, axis=1) for r in run.poses])
        e = (np.round(d) - d)[-max(2, len(d) // 4):]
        bias.append(np.abs(e.mean(axis=0)).mean())
        std.append(e.std(axis=0).mean())
        lag1 += [float(np.corrcoef(e[:-1, t], e[1:, t])[0, 1]) for t in range(e.shape[1]) if e[:, t].std() > 1e-9]
    # (a camera that stands still repeats the same error: no correlation to take, its std is 0)
    return {"mean_abs_bias_px": float(np.mean(bias)), "std_px": float(np.mean(std)),
            "lag1_correlation": float(np.mean(lag1)) if lag1 else float("nan")}


def error_rises(run: NbvRun) -> bool:
    """The paper's sense of a filter that diverges (§V-C: the error stops
    falling while the trace shrinks): the error over the run's last tenth,
    on average, more than 20 % above its lowest before then."""
    e = np.asarray(run.error, float)
    tail = max(2, len(e) // 10)
    return bool(np.nanmean(e[-tail:]) > 1.2 * np.nanmin(e[:-tail]))


def claims(setup: Setup, runs: dict[str, list[NbvRun]], s: dict[str, Any]) -> dict[str, Any]:
    """The figures behind §V-C's claims for one set-up's runs, and whether each holds."""
    err = {m: np.nanmean([r.error for r in rs], axis=0) for m, rs in runs.items()}
    tr = {m: np.nanmean([r.trace for r in rs], axis=0) for m, rs in runs.items()}
    sims = len(runs["straight"])
    stops = [stop_image(r) for r in runs["straight"]]
    stop = int(np.median(stops))
    d = {m: s["methods"][m]["diverged"] for m in METHODS}
    rises = {m: sum(error_rises(r) for r in rs) for m, rs in runs.items()}
    out: dict[str, Any] = {
        "straight_stop_image_median": stop, "straight_stopped": sum(k < len(err["straight"]) for k in stops),
        "final_error_b": {m: float(err[m][-1]) for m in METHODS},
        "final_trace_b2": {m: float(tr[m][-1]) for m in METHODS},
        "inconsistent": d,
        "error_rises": rises,
        "tail_nees": {m: s["methods"][m]["final_mean_nees"]["mean"] for m in METHODS},
        "error_ratio_straight_to": {m: {str(k): float(err["straight"][k - 1] / err[m][k - 1])
                                        for k in (OBSERVATION_2D, 100, 200, 300) if k <= len(err[m])}
                                    for m in ("supremum", "centroid")},
    }
    before = slice(max(1, stop // 10), max(stop - 1, 2))
    below = (tr["straight"][before] < np.minimum(tr["supremum"][before], tr["centroid"][before])).mean()
    held = {
        "straight diverges once it stops": d["straight"] >= sims / 2,
        "circle, supremum and centroid do not diverge": all(d[m] <= sims / 10 for m in ("circle", "supremum",
                                                                                         "centroid")),
        "straight's error rises once it stops": rises["straight"] >= sims / 2,
        "circle's, supremum's and centroid's errors keep falling": all(
            rises[m] <= sims / 10 for m in ("circle", "supremum", "centroid")),
    }
    if setup.on_ground:
        ratio = [out["error_ratio_straight_to"][m][str(OBSERVATION_2D)] for m in ("supremum", "centroid")]
        held[f"NBV 10x below straight at observation {OBSERVATION_2D}"] = min(ratio) >= 10.0
    else:
        out["straight_trace_below_nbv_before_stop"] = float(below)
        held["straight's trace below NBV's until it stops"] = bool(below >= 0.9)
        held["NBV ends below straight in error"] = all(err[m][-1] < err["straight"][-1]
                                                      for m in ("supremum", "centroid"))
    out["claims"] = {k: bool(v) for k, v in held.items()}
    out["claims_held"] = int(sum(held.values()))
    return out


def run(t: Trials) -> dict[str, Any]:
    quick = t.quick
    chosen = t.params.get("reading") or list(READINGS)
    chosen = [chosen] if isinstance(chosen, str) else chosen
    unknown = [c for c in chosen if c not in READINGS]
    if unknown or set(t.params) - {"reading"}:
        raise ValueError(f"--param reading={unknown[0] if unknown else ''!r}: the readings are "
                         f"{', '.join(repr(k) for k in READINGS)} (one, or a list; default all)")
    readings = {k: READINGS[k] for k in chosen}
    exp_dir = new_experiment_dir(t.runs_root, NAME, quick)
    setups = [SETUPS["nbv-static"], SETUPS["nbv-static-2d"]]
    t.say(f"experiment {NAME}: {len(readings)} readings x {', '.join(s.name for s in setups)} -> {exp_dir}")
    wall0 = time.monotonic()
    results: dict[str, dict[str, Any]] = {}
    curves: dict[str, dict[str, list[NbvRun]]] = {}
    for label, reading in readings.items():
        overrides = {k: v for k, v in reading.items() if k != "setup"}
        own = reading.get("setup", {})
        results[label] = {"overrides": reading}
        for setup in setups:
            start = setup.quick_start if quick else setup.start
            if setup.on_ground and "start_2d" in own:
                start = own["start_2d"]
            p = with_params(StereoParams(model="static", start=start, on_ground=setup.on_ground), overrides)
            sims = t.trials or (setup.quick_sims if quick else setup.sims)
            images = int((setup.quick_images if quick else setup.images) * own.get("images_scale", 1))
            runs = simulate_all(setup, p, images, sims, lambda _: None)
            s = summarize(setup, quick, sims, images, p, runs)
            results[label][setup.name] = {"simulations": sims, "images": images, **claims(setup, runs, s)}
            if not setup.on_ground:
                results[label][setup.name]["disparity_rounding"] = {
                    m: disparity_rounding(setup, p, runs[m]) for m in ("supremum", "straight", "circle")}
            if setup.name == "nbv-static":
                curves[label] = runs
            t.say(f"  {label}, {setup.name}: {results[label][setup.name]['claims_held']} of "
                  f"{len(results[label][setup.name]['claims'])} claims hold   ({time.monotonic() - wall0:.0f} s)")
    summary = {"experiment": NAME, "quick": quick, "readings": results, "experiment_dir": str(exp_dir)}
    write_summary(exp_dir, summary)
    with (exp_dir / "claims.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["reading", "setup", "claim", "holds"])
        for label, r in results.items():
            for setup in setups:
                for claim, ok in r[setup.name]["claims"].items():
                    w.writerow([label, setup.name, claim, int(ok)])
    summary["plot"] = str(plot(curves, exp_dir))
    print(format_table(summary))
    return summary


def format_table(s: dict[str, Any]) -> str:
    lines = [f"{NAME}: §V-C's claims under each reading" + (" (quick)" if s["quick"] else "")]
    for label, r in s["readings"].items():
        a, b = r["nbv-static"], r["nbv-static-2d"]
        e, d = a["final_error_b"], a["inconsistent"]
        lines.append(f"  {label}")
        lines.append(f"    3-D final error [b]: supremum {e['supremum']:.4f}, centroid {e['centroid']:.4f}, straight "
                     f"{e['straight']:.4f}, circle {e['circle']:.4f}; inconsistent " + ", ".join(
                         f"{m} {d[m]}/{a['simulations']}" for m in METHODS))
        lines.append("    3-D error rising at the end (last tenth > 1.2 x the lowest before): " + ", ".join(
            f"{m} {a['error_rises'][m]}/{a['simulations']}" for m in METHODS))
        lines.append("    3-D mean NEES over the last quarter (3 expected): " + ", ".join(
            f"{m} {a['tail_nees'][m]:.1f}" for m in METHODS))
        lines.append("    3-D disparity rounding error over the last quarter (i.i.d.: bias 0, std 0.29 px, corr 0): "
                     + ", ".join(f"{m} bias {v['mean_abs_bias_px']:.2f} std {v['std_px']:.2f} corr "
                                 f"{v['lag1_correlation']:.2f}" for m, v in a["disparity_rounding"].items()))
        ratio = a["error_ratio_straight_to"]["supremum"]
        lines.append("    3-D straight / supremum error at images "
                     + ", ".join(f"{k}: {v:.1f}" for k, v in ratio.items())
                     + f"; straight stops at image {a['straight_stop_image_median']} (median)")
        r2 = b["error_ratio_straight_to"]
        lines.append(f"    2-D straight / NBV error at observation {OBSERVATION_2D}: supremum "
                     f"{r2['supremum'][str(OBSERVATION_2D)]:.1f}, centroid {r2['centroid'][str(OBSERVATION_2D)]:.1f}")
        for setup, res in (("3-D", a), ("2-D", b)):
            for claim, ok in res["claims"].items():
                lines.append(f"    {'holds ' if ok else 'fails '} {setup}: {claim}")
    lines.append(f"  summary: {s['experiment_dir']}/summary.json   plot: {s.get('plot', '')}")
    return "\n".join(lines)


def plot(curves: dict[str, dict[str, list[NbvRun]]], out_dir: Any) -> Any:
    """nbv-static's mean error and trace curves under each reading (cf. Fig. 5)."""
    from camnet.runtime.plots import plt, save

    fig, axes = plt.subplots(2, len(curves), figsize=(4.2 * len(curves), 7), sharex=True, sharey="row",
                             squeeze=False, constrained_layout=True)
    for col, (label, runs) in enumerate(curves.items()):
        for m, rs in runs.items():
            images = np.arange(1, len(rs[0].error) + 1)
            axes[0, col].semilogy(images, np.nanmean([r.error for r in rs], axis=0), color=COLORS[m], label=m)
            axes[1, col].semilogy(images, np.nanmean([r.trace for r in rs], axis=0), color=COLORS[m], label=m)
        axes[0, col].set_title(label, fontsize=9)
        axes[1, col].set_xlabel("images taken [images]")
        for a in axes[:, col]:
            a.grid(alpha=0.3, which="both")
    axes[0, 0].set_ylabel("mean localization error [b]")
    axes[1, 0].set_ylabel("mean trace of the position covariance [b^2]")
    fig.legend(*axes[0, 0].get_legend_handles_labels(), loc="outside lower center", ncols=len(COLORS), fontsize=9)
    fig.suptitle(f"{NAME}: nbv-static under each reading, means over the simulations (cf. Freundlich et al. Fig. 5)")
    return save(fig, out_dir / f"{NAME}.png")


EXPERIMENT = Experiment(NAME, "Figs. 3-5 (§V-C's claims under each reading)", run, takes_params=True)
