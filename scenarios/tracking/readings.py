"""`camnet experiment visibility-readings`: Wei et al. §V's tracking runs
under each reading of what the paper leaves unprinted, and which of its
claims hold under each (issue 19; docs/tracking.md, "Readings").

A reading (`READINGS`) is a set of TrackingParams overrides (as `--param`
of the visibility experiments): the target's noise (42) with sigma = 0.5 as
a spectral density (camnet's) or as the per-step standard deviation of the
velocity (the same model with sigma / sqrt(dt)), a slower target, and the
potential method's constants a_p, b_p, c_p (not printed: 1, camnet's
default, or tuned for the best mean beta on seeds kept apart from the
reported ones, `TUNING_SEEDS`, at alpha = pi/6, gamma = 2.5 m and sigma =
0.5; only a_p c_p and b_p c_p enter (38)-(40), so c_p stays 1). Each reading runs both methods on
the seeds 0-19 (alpha = pi/6, gamma = 2.5 m, 300 steps), and each run's
loss is counted three ways (`losses`): the first step without a target
measurement (camnet's), the first of five steps (1 s) in a row without one,
and the step from which the target is never measured again. Against §V:

- Fig. 3, "the robot is able to track the target throughout the
  simulation" (optimized visibility, one realization): optimized visibility
  never loses the target in at least half the runs;
- Fig. 3, "the robot lost the target at time step k = 170" ("around 200"
  in the caption; the potential method): the potential method's median loss
  step between 120 and 250;
- Figs. 5-6: optimized visibility's mean beta above the potential method's.
"""

from __future__ import annotations

import csv
import math
import time
from dataclasses import replace
from functools import partial
from typing import Any

import numpy as np

from camnet.runtime.cores import Report, map_cores
from camnet.runtime.runfolder import new_experiment_dir, write_summary
from camnet.runtime.scenario import Experiment, Trials, mean_std
from camnet.scenarios.tracking.experiments import COLORS, METHODS, with_params
from camnet.scenarios.tracking.single import TrackingParams, run_tracking

NAME = "visibility-readings"
SEEDS = range(20)
TUNING_SEEDS = range(100, 120)  # the potential method's constants are tuned on these, never reported
GAINS = (0.25, 0.5, 1.0, 2.0, 4.0, 8.0, 16.0, 32.0)  # a_p and b_p tried (c_p = 1)
GAP_STEPS = 5  # one second at dt = 0.2: "lost" in the second sense
READINGS: dict[str, dict[str, Any]] = {
    "camnet: sigma 0.5 a spectral density, a_p = b_p = c_p = 1": {},
    "the potential's constants tuned on seeds 100-119": {"tune": True},
    "sigma 0.5 per step (density 0.5 / sqrt(dt))": {"target_sigma": 0.5 / math.sqrt(0.2)},
    "sigma 0.5 per step, the potential tuned": {"target_sigma": 0.5 / math.sqrt(0.2), "tune": True},
    "sigma 0.2 (not the paper's: a slower target)": {"target_sigma": 0.2},
    "sigma 0.2, the potential tuned": {"target_sigma": 0.2, "tune": True},
}
LOSSES = ("first step unseen", f"{GAP_STEPS} steps unseen", "never seen again")


def losses(detected: list[bool]) -> dict[str, int | None]:
    """A run's loss step k (from 1, as the paper's k) in each sense of `LOSSES`; None: not lost."""
    d = np.asarray(detected, bool)
    misses = np.flatnonzero(~d)
    first = int(misses[0]) + 1 if len(misses) else None
    gap = None
    run = 0
    for k, seen in enumerate(d, start=1):
        run = 0 if seen else run + 1
        if run == GAP_STEPS:
            gap = k - GAP_STEPS + 1
            break
    seen_at = np.flatnonzero(d)
    never = None if d[-1] else (int(seen_at[-1]) + 2 if len(seen_at) else 1)
    return {LOSSES[0]: first, LOSSES[1]: gap, LOSSES[2]: never}


def detections(p: TrackingParams, method: str, seeds: list[int], report: Report) -> list[list[bool]]:
    """Each seed's per-step detections (a worker's share of the runs; the
    caller says a line a reading, so `report` stays unused)."""
    return [run_tracking(p, method, s).detected for s in seeds]


def tune(p: TrackingParams, say: Report, seeds: range = TUNING_SEEDS) -> tuple[float, float, float]:
    """a_p and b_p (c_p = 1) of the best mean beta on `seeds` (never reported ones), and that beta."""
    best = (-1.0, 1.0, 1.0)
    for a in GAINS:
        for b in GAINS:
            q = replace(p, a_p=a, b_p=b, c_p=1.0)
            beta = float(np.mean([run_tracking(q, "potential", s).beta for s in seeds]))
            best = max(best, (beta, a, b))
    say(f"  potential tuned on seeds {seeds.start}-{seeds.stop - 1}: a_p = {best[1]:g}, b_p = {best[2]:g}"
        f" (c_p = 1), mean beta {best[0]:.1f} %")
    return best[1], best[2], best[0]


def score(det: dict[str, list[list[bool]]], steps: int) -> dict[str, Any]:
    """beta (mean and sample std over the seeds) and each sense's losses and claims; a run
    that keeps the target counts at `steps` in the potential method's median loss step."""
    beta = {m: [100.0 * float(np.mean(d)) for d in det[m]] for m in METHODS}
    out: dict[str, Any] = {"beta_pct": {m: mean_std(beta[m]) for m in METHODS}, "losses": {}}
    lost = {m: [losses(d) for d in det[m]] for m in METHODS}
    for sense in LOSSES:
        ks = {m: [run[sense] for run in lost[m]] for m in METHODS}
        kept = sum(k is None for k in ks["visibility"])
        pot = [steps if k is None else k for k in ks["potential"]]
        med = float(np.median(pot))
        out["losses"][sense] = {
            "visibility_never_lost": kept,
            "visibility_loss_steps": ks["visibility"], "potential_loss_steps": ks["potential"],
            "potential_median_loss_step": med,
            "claims": {"optimized visibility keeps the target throughout (half the runs or more)":
                       kept >= len(det["visibility"]) / 2,
                       "the potential method loses it near k = 170-200 (median 120-250)": 120 <= med <= 250},
        }
    out["claims"] = {"optimized visibility's beta above the potential method's":
                     out["beta_pct"]["visibility"]["mean"] > out["beta_pct"]["potential"]["mean"]}
    return out


def run(t: Trials) -> dict[str, Any]:
    quick = t.quick
    steps = 100 if quick else 300
    seeds = list(range(t.trials)) if t.trials else list(SEEDS)[: 4 if quick else None]
    base = with_params(TrackingParams(steps=steps), t.params)
    steps = base.steps  # --param steps=N runs N
    exp_dir = new_experiment_dir(t.runs_root, NAME, quick)
    t.say(f"experiment {NAME}: {len(READINGS)} readings x {len(seeds)} seeds x 2 methods, {steps} steps -> {exp_dir}")
    wall0 = time.monotonic()
    tuning_seeds = TUNING_SEEDS[:5] if quick else TUNING_SEEDS
    a_p, b_p, tuned_beta = tune(base, t.say, tuning_seeds)
    results: dict[str, Any] = {}
    done: dict[tuple[str, TrackingParams], list[list[bool]]] = {}  # runs that a reading shares with another
    half = [seeds[: len(seeds) // 2], seeds[len(seeds) // 2:]] if len(seeds) > 1 else [seeds]
    for label, reading in READINGS.items():
        over = {k: v for k, v in reading.items() if k != "tune"}
        p = replace(base, **over)
        if reading.get("tune"):
            p = replace(p, a_p=a_p, b_p=b_p, c_p=1.0)
        det: dict[str, list[list[bool]]] = {}
        for m in METHODS:
            key = (m, p if m == "potential" else replace(p, a_p=1.0, b_p=1.0, c_p=1.0))  # a_p..c_p: potential's
            if key not in done:
                parts = map_cores(partial(detections, p, m), half, lambda _: None)
                done[key] = [d for part in parts for d in part]
            det[m] = done[key]
        results[label] = {"overrides": {**over, **({"a_p": a_p, "b_p": b_p} if reading.get("tune") else {})},
                          **score(det, steps)}
        b = results[label]["beta_pct"]
        t.say(f"  {label}: beta visibility {b['visibility']['mean']:.1f} %, potential {b['potential']['mean']:.1f} %"
              f"   ({time.monotonic() - wall0:.0f} s)")
    summary = {"experiment": NAME, "quick": quick, "steps": steps, "seeds": seeds,
               "tuning": {"seeds": list(tuning_seeds), "gains": list(GAINS), "a_p": a_p, "b_p": b_p,
                          "mean_beta_pct": tuned_beta},
               "readings": results, "experiment_dir": str(exp_dir)}
    write_summary(exp_dir, summary)
    with (exp_dir / "losses.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["reading", "sense", "method", "seed", "loss_step"])
        for label, r in results.items():
            for sense, v in r["losses"].items():
                for m, key in (("visibility", "visibility_loss_steps"), ("potential", "potential_loss_steps")):
                    for s, k in zip(seeds, v[key]):
                        w.writerow([label, sense, m, s, "" if k is None else k])
    summary["plot"] = str(plot(summary, exp_dir))
    print(format_table(summary))
    return summary


def plot(s: dict[str, Any], out_dir: Any) -> Any:
    """Each reading's mean beta (one sample standard deviation as the bar)
    and median loss step (the target never seen again; a run that keeps it
    counted at the run's length) for both methods (cf. Figs. 3-6)."""
    from camnet.runtime.plots import plt, save

    labels = list(s["readings"])
    y = np.arange(len(labels))
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(13, 0.6 * len(labels) + 2.5), sharey=True, constrained_layout=True)
    for k, m in enumerate(METHODS):
        beta = [s["readings"][r]["beta_pct"][m] for r in labels]
        a1.barh(y + (k - 0.5) * 0.38, [b["mean"] for b in beta], 0.38, xerr=[b["std"] for b in beta],
                color=COLORS[m], label=f"{m} (bar: one sample std)")
        loss = [np.median([s["steps"] if v is None else v for v in s["readings"][r]["losses"][LOSSES[2]][
            f"{m}_loss_steps"]]) for r in labels]
        a2.barh(y + (k - 0.5) * 0.38, loss, 0.38, color=COLORS[m], label=m)
    a1.set_yticks(y, labels, fontsize=8)
    a1.set_ylabel("reading [label]")
    a1.set_xlabel("detection percentage beta [%]")
    a1.set_title("beta over the seeds (cf. Figs. 5-6)")
    a2.axvline(170, color="grey", ls="--", lw=0.8, label="the paper's potential loss, k = 170 (Fig. 3)")
    a2.set_xlabel(f"median step the target is never seen again [steps; {s['steps']}: kept]")
    a2.set_title("loss (cf. Fig. 3)")
    for a in (a1, a2):
        a.grid(alpha=0.3, axis="x")
        a.legend(fontsize=8)
    fig.suptitle(f"{NAME}: Wei et al. §V under each reading, {len(s['seeds'])} seeds")
    return save(fig, out_dir / f"{NAME}.png")


def format_table(s: dict[str, Any]) -> str:
    lines = [f"{NAME}: Wei et al. §V's claims under each reading, {len(s['seeds'])} seeds, {s['steps']} steps"
             + (" (quick)" if s["quick"] else "")]
    tu = s["tuning"]
    lines.append(f"  potential's constants tuned on seeds {tu['seeds'][0]}-{tu['seeds'][-1]}: a_p = {tu['a_p']:g}, "
                 f"b_p = {tu['b_p']:g}, c_p = 1")
    for label, r in s["readings"].items():
        b = r["beta_pct"]
        lines.append(f"  {label}")
        lines.append(f"    beta: visibility {b['visibility']['mean']:.1f} ± {b['visibility']['std']:.1f} %, potential "
                     f"{b['potential']['mean']:.1f} ± {b['potential']['std']:.1f} %   "
                     + ("holds" if all(r["claims"].values()) else "fails") + ": visibility above potential")
        for sense, v in r["losses"].items():
            vis = [k for k in v["visibility_loss_steps"] if k is not None]
            lines.append(f"    loss = {sense}: visibility never lost in {v['visibility_never_lost']}/{len(s['seeds'])}"
                         + (f" (others at k = {int(np.median(vis))} median)" if vis else "")
                         + f", potential's median loss k = {v['potential_median_loss_step']:.0f}   "
                         + ", ".join(("holds " if ok else "fails ") + c for c, ok in v["claims"].items()))
    lines.append(f"  summary: {s['experiment_dir']}/summary.json   plot: {s.get('plot', '')}")
    return "\n".join(lines)


EXPERIMENT = Experiment(NAME, "Figs. 3-6 (§V's claims under each reading)", run, takes_params=True)
