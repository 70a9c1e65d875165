"""`camnet experiment mesh-propagation`: Schwager et al. §VI's claims about
state propagation, measured with `propagation.propagate` in process.

Algorithm 2, (34) and simple flooding at equal channel capacity (the
outdoor experiment's radio: one state entry per 1/60 s on the air, gamma =
3, a 40 m radio range), for each team size, topology (line, grid, random
geometric graph), motion (static, random waypoint at the outdoor robots'
3 m/s) and link model (none, 10 % and 30 % Bernoulli loss, Gilbert-Elliott
bursts). Every method runs at least as long as `frames` of Algorithm 2's
frame, and at least four of its own frames (flooding's frame grows as n^2).

--param sizes=[5,10,20,50,100] topologies=["line","grid","rgg"]
motions=["static","moving"] links=["none","bernoulli-0.1","bernoulli-0.3","gilbert-elliott"]
frames=200 seed=1 coverage=1. --quick: sizes 5, 10, 20, lines and graphs,
static, no loss and 30 %, 40 frames.

The default sizes stop at 100 (about 12 minutes here, static and moving);
docs/coverage.md's static table adds `--param sizes=[5,10,20,50,100,300,1000]
motions=["static"]` (37 minutes here, beside another job: a 1000-robot
setting is about 2 minutes for the three methods' 200 frames).

coverage=1 (the default) also runs §VII-B's outdoor removal experiment
(configs/outdoor_coverage.toml: five cameras, two removed at 100 s, two more
at 200 s; --quick: 30 s, removals at 10 and 20 s) on top of each method, in
the experiment's mode (`--mode up`: one process per robot), and reports H at
the end of each stage; coverage=0 leaves it out.
"""

from __future__ import annotations

import csv
import json
import time
from pathlib import Path
from typing import Any

import numpy as np
from scipy.stats import skew

from camnet.mesh.links import LinkParams
from camnet.runtime.config import MeshCfg, load, shipped_config
from camnet.runtime.runfolder import new_experiment_dir, read_metrics, write_summary
from camnet.runtime.scenario import Experiment, Trials
from camnet.scenarios.coverage.config import CoverageConfig
from camnet.scenarios.coverage.propagation import METHODS, Result, Team, hops, layout, propagate

NAME = "mesh-propagation"
FIGURE = "§VI's propagation claims (no figure)"
RANGE_M = 40.0  # the outdoor config's mesh.link.range_m
ENTRY_AIRTIME_S = 1.0 / 60.0  # its mesh.entry_airtime_s: 5 robots x 3 entries in a 0.25 s frame
SLOT_LEN = 3  # its gamma
SPEED_MPS = 3.0  # its vehicle.max_speed_mps: the random waypoint speed
OVERLAP_M = 35.0  # footprints can overlap: two rectangular FoVs of the outdoor camera at about 32 m
CONTROL_S = 1.0  # the controller's period (controller.rate_hz = 1)
SAMPLES = 400  # age samples per run, at uniform random times after the warm-up
LINKS = {
    "none": LinkParams(model="perfect", range_m=RANGE_M),
    "bernoulli-0.1": LinkParams(model="bernoulli", loss=0.1, range_m=RANGE_M),
    "bernoulli-0.3": LinkParams(model="bernoulli", loss=0.3, range_m=RANGE_M),
    "gilbert-elliott": LinkParams(model="gilbert_elliott", range_m=RANGE_M),  # camnet's defaults: 0.05/0.3, 80 %
}
MESH = {m: MeshCfg(selection=m, slot_len=SLOT_LEN, entry_airtime_s=ENTRY_AIRTIME_S) for m in METHODS}  # frame_s(n)
FULL = {"sizes": [5, 10, 20, 50, 100], "topologies": ["line", "grid", "rgg"], "motions": ["static", "moving"],
        "links": list(LINKS), "frames": 200, "seed": 1, "coverage": 1}
QUICK = {"sizes": [5, 10, 20], "topologies": ["line", "rgg"], "motions": ["static"],
         "links": ["none", "bernoulli-0.3"], "frames": 40, "seed": 1, "coverage": 1}
COVERAGE_CONFIG = "outdoor_coverage.toml"  # §VII-B's removal run, on top of each method
COVERAGE_QUICK = {"run.duration_s": 30.0, "events": [{"t_s": 10.0, "action": "remove", "robot": "r4"},
                                                      {"t_s": 10.0, "action": "remove", "robot": "r5"},
                                                      {"t_s": 20.0, "action": "remove", "robot": "r2"},
                                                      {"t_s": 20.0, "action": "remove", "robot": "r3"}]}
PAPER = ("§VI: deterministic propagation time is bounded by the longest path; the probabilistic (34) has no "
         "such bound: a positively skewed distribution and a larger mean; flooding's frame rate falls "
         "quadratically with n")


def settings(params: dict[str, Any], quick: bool) -> dict[str, Any]:
    out = dict(QUICK if quick else FULL)
    for key, value in params.items():
        if key not in out:
            raise ValueError(f"--param {key}: not a {NAME} parameter; one of {', '.join(out)}")
        if isinstance(out[key], list) != isinstance(value, list):
            kind = "list" if isinstance(out[key], list) else "number"
            raise ValueError(f"--param {key}={value!r}: expected a {kind}")
        out[key] = value
    unknown = [k for k in out["links"] if k not in LINKS]
    if unknown:
        raise ValueError(f"--param links: unknown {unknown}; one of {', '.join(LINKS)}")
    return out


def stats(values: np.ndarray) -> dict[str, float]:
    if values.size == 0:
        return {"n": 0, "mean": float("nan"), "median": float("nan"), "p95": float("nan"), "max": float("nan"),
                "skew": float("nan")}
    return {"n": int(values.size), "mean": float(values.mean()), "median": float(np.median(values)),
            "p95": float(np.percentile(values, 95)), "max": float(values.max()),
            "skew": float(skew(values)) if values.size > 2 and values.std() > 0 else 0.0}


def case_row(r: Result) -> dict[str, Any]:
    sampled = sum(v.size for v in r.age_by_hop.values()) + r.never_heard
    return {
        "method": r.method, "slot_s": r.slot_s, "frame_s": r.frame_s, "duration_s": r.duration_s,
        "age_by_hop": {str(k): {**stats(v), "bound_mean_s": k * r.slot_s + r.frame_s / 2}
                       for k, v in r.age_by_hop.items()},
        "never_heard_share": r.never_heard / sampled if sampled else float("nan"),
        "reach": {**stats(r.reach_s), "bound_mean_s": float(np.mean(r.reach_bound_s)) if r.reach_s.size else None,
                  "unreached": r.unreached,
                  "unreached_share": r.unreached / (r.unreached + r.reach_s.size)
                  if r.unreached + r.reach_s.size else float("nan")},
        "relevant_fresh_share": r.relevant_fresh,
    }


def run(t: Trials) -> dict[str, Any]:
    p = settings(t.params, t.quick)
    if t.mode == "up":  # processes: the teams a machine holds in real time, static (the model's layouts)
        p["sizes"] = [n for n in p["sizes"] if n <= UP_MAX_N] or [min(p["sizes"] + [UP_MAX_N])]
        p["motions"] = ["static"]
        t.say(f"experiment {NAME} --mode up: teams of {p['sizes']} robots, static, each setting also run as "
              "processes (`camnet up`, real time)")
    exp_dir = new_experiment_dir(t.runs_root, NAME, t.quick)
    n_cases = len(p["sizes"]) * len(p["topologies"]) * len(p["motions"]) * len(p["links"])
    t.say(f"experiment {NAME}: {n_cases} settings x {len(METHODS)} methods, in process -> {exp_dir}")
    cases: list[dict[str, Any]] = []
    reach: dict[tuple[Any, ...], np.ndarray] = {}  # (n, topology, motion, link, method) -> every state's reach [s]
    wall0 = time.monotonic()
    for n in p["sizes"]:
        base_s = p["frames"] * MESH["deterministic"].frame_s(n)  # `frames` of Algorithm 2
        for topology in p["topologies"]:
            for motion in p["motions"]:
                team = layout(topology, n, RANGE_M, p["seed"], SPEED_MPS if motion == "moving" else 0.0)
                for link in p["links"]:
                    case: dict[str, Any] = {"n": n, "topology": topology, "motion": motion, "link": link,
                                            "methods": {}}
                    for method in METHODS:
                        frame_s = MESH[method].frame_s(n)
                        duration = max(base_s, 4 * frame_s)
                        warmup = max(0.25 * duration, 2 * frame_s)
                        r = propagate(team, method, slot_len=SLOT_LEN, entry_airtime_s=ENTRY_AIRTIME_S,
                                      link=LINKS[link], duration_s=duration, seed=p["seed"],
                                      sample_s=(duration - warmup) / SAMPLES, warmup_s=warmup,
                                      overlap_m=OVERLAP_M, control_s=CONTROL_S, own_slot_ages=t.mode == "up")
                        case["methods"][method] = case_row(r)
                        if t.mode == "up":
                            up = compare_up(t, exp_dir, team, link, method, duration, warmup, p["seed"], r)
                            case["methods"][method]["up"] = up
                            t.say(f"    as processes, {method}: mean age by hop, up / model [s] "
                                  + ", ".join(f"{k}: {v['up_mean_s']:.3g}/{v['model_mean_s']:.3g}"
                                              + ("" if v["judged"] else " (few)") for k, v in up["age_by_hop"].items())
                                  + ("" if up["agrees"] else "   DISAGREES"))
                        reach[(n, topology, motion, link, method)] = r.reach_s
                    cases.append(case)
                    m = case["methods"]
                    t.say(f"  n {n:>4} {topology:<5} {motion:<7} {link:<16} reach mean "
                          + " / ".join(f"{m[k]['reach']['mean']:.3g}" for k in METHODS)
                          + f" s (det / prob / flood)   ({time.monotonic() - wall0:.0f} s)")
    summary = {"experiment": NAME, "figure": FIGURE, "quick": t.quick, "paper": PAPER, "settings": p,
               "radio": {"range_m": RANGE_M, "entry_airtime_s": ENTRY_AIRTIME_S, "slot_len": SLOT_LEN,
                         "speed_mps": SPEED_MPS, "overlap_m": OVERLAP_M, "control_s": CONTROL_S},
               "frame_s": {m: {str(n): MESH[m].frame_s(n)
                               for n in p["sizes"]} for m in METHODS},
               "claims": claims(cases), "cases": cases, "experiment_dir": str(exp_dir)}
    if p["coverage"]:
        summary["coverage"] = coverage_on_top(t, exp_dir)
    write_summary(exp_dir, summary)
    write_metrics(exp_dir / "metrics.csv", cases)
    summary["plots"] = [str(x) for x in plot(exp_dir, cases, summary, reach)]
    write_summary(exp_dir, summary)
    print(format_summary(summary))
    return summary


UP_MAX_N = 20  # --mode up runs teams up to this size as processes (static), beside the in-process model
UP_TOLERANCE = 0.15  # their mean ages by hop agree within this share, plus one slot and one world tick, plus
# three standard errors of the difference (batch means; (34)'s draws are the agents' own, not the model's)
UP_MIN_SAMPLES = 20  # a hop with fewer ages on either side (a far entry (34) rarely relays) is shown, not judged
POSE_RATE_HZ = 20.0  # [Hz] every world tick (0.05 s): an agent stamps its state with its last pose's time, and
# at the outdoor 4 Hz that pose is on average half a 0.25 s frame old when the slot comes (the model has none)


def team_config(team: Team, method: str, link: str, duration_s: float, seed: int) -> Any:
    """`team` as a coverage run whose robots hold their places (a vanishing
    gain, no pose noise): r0 ... r(n-1) at the layout's points, 8 m up, over a
    field just larger than the team, with the experiment's mesh and link, and
    a staleness bound no age of the run reaches (the agents report every
    entry they hold)."""
    lo, hi = team.positions.min(axis=0) - 5.0, team.positions.max(axis=0) + 5.0
    lp = LINKS[link]
    overrides = {
        "run.name": f"{NAME}-up-n{len(team.positions)}-{method}", "run.seed": seed, "run.duration_s": duration_s,
        "run.time_scale": 1.0, "events": [], "world.pose_noise_m": 0.0, "world.pose_rate_hz": POSE_RATE_HZ,
        "controller.gain": 1e-12, "controller.yaw_gain": 0.0,
        "world.environment.polygons": [{"vertices": [[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]],
                                        "phi": 1.0}],
        "robots": [{"id": f"r{k}", "start": [float(x), float(y), 8.0, 0.0]} for k, (x, y) in enumerate(team.positions)],
        "mesh.selection": method, "mesh.slot_len": SLOT_LEN, "mesh.entry_airtime_s": ENTRY_AIRTIME_S,
        "mesh.staleness_s": 3600.0,
        "mesh.link": {"model": lp.model, "loss": lp.loss, "range_m": lp.range_m, "ge_p_good_bad": lp.ge_p_good_bad,
                      "ge_p_bad_good": lp.ge_p_bad_good, "ge_loss_good": lp.ge_loss_good,
                      "ge_loss_bad": lp.ge_loss_bad},
    }
    return load(CoverageConfig, shipped_config(COVERAGE_CONFIG), overrides)


def up_ages(run_dir: Path, hop: np.ndarray, warmup_s: float) -> dict[int, np.ndarray]:
    """The ages the agents of a `camnet up` run reported (telemetry age/rj
    at robot ri's slot), by hop distance, after the warm-up."""
    out: dict[int, list[float]] = {}
    for ts, src, metric, value in read_metrics(run_dir):
        if ts >= warmup_s and metric.startswith("age/r") and src.startswith("r"):
            i, j = int(src[1:]), int(metric[5:])
            out.setdefault(int(hop[i, j]), []).append(value)
    return {k: np.array(v) for k, v in sorted(out.items())}


def batch_se(x: np.ndarray, batches: int = 10) -> float:
    """The standard error of the mean of a time series, from the means of
    `batches` consecutive batches (the ages are a sawtooth: not independent)."""
    if x.size < 2 * batches:
        return float("inf") if x.size < 2 else float(x.std(ddof=1))  # too few to batch: no claim of precision
    means = np.array([b.mean() for b in np.array_split(x, batches)])
    return float(means.std(ddof=1) / np.sqrt(batches))


def compare_up(t: Trials, exp_dir: Path, team: Team, link: str, method: str, duration_s: float, warmup_s: float,
               seed: int, model: Result) -> dict[str, Any]:
    """One setting as processes: the agents' reported ages by hop against the
    in-process model's at the same instants (each robot's own slots)."""
    run_dir = t.run_folder(team_config(team, method, link, duration_s, seed), exp_dir / "up")
    up = up_ages(run_dir, hops(team.positions, team.range_m), warmup_s)
    rows = {}
    for k, v in model.own_slot_age_by_hop.items():
        u = up.get(k, np.array([]))
        row = {"model_mean_s": float(v.mean()), "up_mean_s": float(u.mean()) if u.size else float("nan"),
               "up_n": int(u.size), "model_n": int(v.size), "se_s": float(np.hypot(batch_se(u), batch_se(v)))}
        allowed = UP_TOLERANCE * row["model_mean_s"] + model.slot_s + 1.0 / POSE_RATE_HZ + 3.0 * row["se_s"]
        row["allowed_s"] = allowed
        row["judged"] = min(u.size, v.size) >= UP_MIN_SAMPLES
        row["agrees"] = bool(abs(row["up_mean_s"] - row["model_mean_s"]) <= allowed) or not row["judged"]
        rows[str(k)] = row
    return {"run_dir": str(run_dir), "age_by_hop": rows, "agrees": all(r["agrees"] for r in rows.values())}


def coverage_on_top(t: Trials, exp_dir: Path) -> dict[str, Any]:
    """§VII-B's outdoor removal run (five cameras, two removed, then two more)
    on top of each method, in the trials' mode: the mesh as the controller
    meets it (its range-model links, 3 s staleness). H at the end of each
    stage, and the H series for the plot."""
    out: dict[str, Any] = {"config": COVERAGE_CONFIG, "methods": {}}
    for method in METHODS:
        overrides = {"mesh.selection": method, "run.name": f"{NAME}-coverage-{method}",
                     **(COVERAGE_QUICK if t.quick else {})}
        cfg = load(CoverageConfig, shipped_config(COVERAGE_CONFIG), overrides)
        run_dir = t.run_folder(cfg, exp_dir / "coverage")
        stages = json.loads((run_dir / "summary.json").read_text())["stages"]
        H = sorted((ts, v) for ts, src, n, v in read_metrics(run_dir) if src == "world" and n == "H")
        rows = []
        for st in stages:
            row = {k: st[k] for k in ("n_robots", "t_start_s", "t_end_s", "H_start", "H_end")}
            # H is noisy (GPS-like poses): its mean over the last fifth of the stage says more than its last sample
            tail = [v for ts, v in H if st["t_end_s"] - 0.2 * (st["t_end_s"] - st["t_start_s"]) <= ts <= st["t_end_s"]]
            row["H_settled"] = float(np.mean(tail)) if tail else float("nan")
            rows.append(row)
        out["methods"][method] = {"run_dir": str(run_dir), "frame_s": cfg.mesh.frame_s(cfg.n_slots), "stages": rows,
                                  "H": H}
        t.say(f"  coverage on top of {method}: H over the last fifth of each stage "
              + ", ".join(f"{st['H_settled']:.4g}" for st in rows))
    return out


def claims(cases: list[dict[str, Any]]) -> dict[str, Any]:
    """The paper's three claims, as numbers over the settings run."""
    det_max_le_prob = [c["methods"]["deterministic"]["reach"]["max"] <= c["methods"]["probabilistic"]["reach"]["max"]
                       for c in cases if c["methods"]["probabilistic"]["reach"]["n"]]
    det_mean_le_prob = [c["methods"]["deterministic"]["reach"]["mean"]
                        <= c["methods"]["probabilistic"]["reach"]["mean"]
                        for c in cases if c["methods"]["probabilistic"]["reach"]["n"]]
    prob_skew = [c["methods"]["probabilistic"]["reach"]["skew"] for c in cases
                 if c["methods"]["probabilistic"]["reach"]["n"] > 2]
    det_skew = [c["methods"]["deterministic"]["reach"]["skew"] for c in cases
                if c["methods"]["deterministic"]["reach"]["n"] > 2]
    return {
        "deterministic_max_reach_at_most_probabilistic": f"{sum(det_max_le_prob)} of {len(det_max_le_prob)} settings",
        "deterministic_mean_reach_at_most_probabilistic": f"{sum(det_mean_le_prob)} of {len(det_mean_le_prob)} "
                                                          "settings",
        "probabilistic_reach_skew_median": float(np.median(prob_skew)) if prob_skew else None,
        "deterministic_reach_skew_median": float(np.median(det_skew)) if det_skew else None,
        "flooding_frame_over_deterministic": "n / gamma (frame n^2 tau against 3 n tau)",
        "one_hop_age_exponent": age_exponents(cases),
    }


def age_exponents(cases: list[dict[str, Any]]) -> dict[str, Any]:
    """How a neighbour's mean age grows with n, per method: the slope of log
    (1-hop mean age) against log n over the sizes of each (topology, motion)
    without loss, their median, and the same slope of the TDMA bound
    (slot + frame / 2: n^1 for Algorithm 2 and (34), n^2 for flooding, once
    n is large). §VI's quadratic fall of flooding, measured."""
    out: dict[str, Any] = {}
    for method in METHODS:
        slopes, bounds = [], []
        for key in sorted({(c["topology"], c["motion"]) for c in cases}):
            pts = [(c["n"], c["methods"][method]["age_by_hop"]["1"]) for c in cases
                   if (c["topology"], c["motion"]) == key and c["link"] == "none"
                   and "1" in c["methods"][method]["age_by_hop"]]
            if len({n for n, _ in pts}) >= 3:
                n = np.log([p[0] for p in pts])
                slopes.append(float(np.polyfit(n, np.log([p[1]["mean"] for p in pts]), 1)[0]))
                bounds.append(float(np.polyfit(n, np.log([p[1]["bound_mean_s"] for p in pts]), 1)[0]))
        out[method] = {"median": float(np.median(slopes)) if slopes else None,
                       "bound_median": float(np.median(bounds)) if bounds else None, "fits": len(slopes)}
    return out


def write_metrics(path: Path, cases: list[dict[str, Any]]) -> None:
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["n", "topology", "motion", "link", "method", "quantity", "hops", "count", "mean_s", "median_s",
                    "p95_s", "max_s", "bound_mean_s", "skew"])
        for c in cases:
            key = [c["n"], c["topology"], c["motion"], c["link"]]
            for method, m in c["methods"].items():
                for hop, a in m["age_by_hop"].items():
                    w.writerow(key + [method, "age", hop, a["n"], a["mean"], a["median"], a["p95"], a["max"],
                                      a["bound_mean_s"], a["skew"]])
                r = m["reach"]
                w.writerow(key + [method, "reach_all", "", r["n"], r["mean"], r["median"], r["p95"], r["max"],
                                  r["bound_mean_s"], r["skew"]])


COLORS = {"deterministic": "tab:blue", "probabilistic": "tab:orange", "flooding": "tab:green"}


def plot(out_dir: Path, cases: list[dict[str, Any]], summary: dict[str, Any],
         reach: dict[tuple[Any, ...], np.ndarray]) -> list[Path]:
    """Age against hop distance per method with its bound, one panel per
    topology (the largest static team without loss); the distributions of
    the time to reach every robot; frame time against n."""
    from camnet.runtime.plots import plt, save

    n_max = max(c["n"] for c in cases)
    clean = [c for c in cases if c["n"] == n_max and c["motion"] == "static" and c["link"] == "none"] or \
        [c for c in cases if c["n"] == n_max]
    width = 5.2 * len(clean) + 3.4  # the legend to the right of the last panel
    fig, axes = plt.subplots(1, len(clean), figsize=(width, 4.2), constrained_layout=True, squeeze=False)
    for ax, c in zip(axes[0], clean):
        for method, m in c["methods"].items():
            hop = sorted(int(k) for k in m["age_by_hop"])
            a = [m["age_by_hop"][str(k)] for k in hop]
            ax.errorbar(hop, [x["mean"] for x in a], yerr=[[0] * len(a), [x["p95"] - x["mean"] for x in a]],
                        fmt="o-", ms=3, capsize=2, color=COLORS[method], label=f"{method}: mean, bar to p95")
            ax.plot(hop, [x["bound_mean_s"] for x in a], ls=":", color=COLORS[method],
                    label=f"{method}: bound k slots + frame/2")
        ax.set_yscale("log")
        ax.set_xlabel("hop distance from j to i [hops]")
        ax.set_ylabel("age of j's entry at i [s]")
        ax.set_title(f"{c['topology']}, n = {c['n']}, {c['motion']}, loss {c['link']}", fontsize=9)
        ax.grid(alpha=0.3, which="both")
    axes[0][-1].legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    fig.suptitle(f"{NAME}: age against hop distance (cf. Schwager et al. §VI)")
    ages = save(fig, out_dir / f"{NAME}-age.png")

    fig, axes = plt.subplots(1, len(clean), figsize=(max(7.5, 5.2 * len(clean)), 4.0), constrained_layout=True,
                             squeeze=False)
    for ax, c in zip(axes[0], clean):
        for method, m in c["methods"].items():
            r = m["reach"]
            if not r["n"]:
                ax.plot([], [], color=COLORS[method], label=f"{method}: no state reached everyone")
                continue
            values = reach[(c["n"], c["topology"], c["motion"], c["link"], method)]
            ax.hist(values, bins=30, histtype="step", lw=1.5, color=COLORS[method],
                    label=f"{method}: mean {r['mean']:.3g} s, max {r['max']:.3g} s, skew {r['skew']:.2f}, "
                          f"unreached {100 * r['unreached_share']:.0f} %")
            ax.axvline(r["mean"], color=COLORS[method], ls="--", lw=1)
        ax.set_xlabel("time for a new state to reach every robot [s]")
        ax.set_ylabel("new states [count]")
        ax.set_title(f"{c['topology']}, n = {c['n']}, {c['motion']}, loss {c['link']}", fontsize=9)
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
    fig.suptitle(f"{NAME}: propagation times (dashed: means; cf. §VI's skew claim)")
    reach = save(fig, out_dir / f"{NAME}-reach.png")

    fig, ax = plt.subplots(figsize=(5.5, 4.0), constrained_layout=True)
    sizes = sorted({c["n"] for c in cases})
    for method in METHODS:
        ax.plot(sizes, [summary["frame_s"][method][str(n)] for n in sizes], "o-", color=COLORS[method], label=method)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("robots n [count]")
    ax.set_ylabel("TDMA frame [s] at equal channel capacity")
    ax.set_title(f"{NAME}: frame time, cf. §VI-A (flooding n^2, the others n)", fontsize=9)
    ax.legend()
    ax.grid(alpha=0.3, which="both")
    frames = save(fig, out_dir / f"{NAME}-frame.png")
    out = [ages, reach, frames]
    if "coverage" in summary:
        out.append(plot_coverage(out_dir, summary["coverage"]))
    return out


def plot_coverage(out_dir: Path, cov: dict[str, Any]) -> Path:
    """H over time of the outdoor removal run on top of each method, the
    removals marked (cf. Fig. 13)."""
    from camnet.runtime.plots import plt, save

    fig, ax = plt.subplots(figsize=(7.5, 4.2), constrained_layout=True)
    for method, m in cov["methods"].items():
        if m["H"]:
            t, H = zip(*m["H"])
            ax.plot(t, H, color=COLORS[method], lw=1.2,
                    label=f"{method} (frame {m['frame_s']:.3g} s): H over each stage's last fifth "
                          + ", ".join(f"{st['H_settled']:.3g}" for st in m["stages"]))
    first = next(iter(cov["methods"].values()))
    for st in first["stages"][1:]:
        ax.axvline(st["t_start_s"], color="0.5", ls="--", lw=0.8)
    ax.set_xlabel("world time [s]")
    ax.set_ylabel("H (6) [m^2]")
    ax.set_title(f"{NAME}: {cov['config']} on each method (dashed: removals; cf. Fig. 13)", fontsize=9)
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    return save(fig, out_dir / f"{NAME}-coverage.png")


def format_summary(s: dict[str, Any]) -> str:
    lines = [f"{NAME} ({'quick' if s['quick'] else 'full'}): time for a new state to reach every robot [s], "
             "mean / p95 / max (unreached %), and the 1-hop age [s] against its bound"]
    lines.append(f"  {'n':>4} {'topology':<8} {'motion':<7} {'link':<16} "
                 + "".join(f"{m:<40}" for m in METHODS))
    for c in s["cases"]:
        cells = []
        for m in METHODS:
            r, a1 = c["methods"][m]["reach"], c["methods"][m]["age_by_hop"].get("1")
            one = f" a1 {a1['mean']:.3g}/{a1['bound_mean_s']:.3g}" if a1 else ""
            cells.append(f"{r['mean']:.3g}/{r['p95']:.3g}/{r['max']:.3g} ({100 * r['unreached_share']:.0f} %){one}"
                         .ljust(40))
        lines.append(f"  {c['n']:>4} {c['topology']:<8} {c['motion']:<7} {c['link']:<16} " + "".join(cells))
    for k, v in s["claims"].items():
        lines.append(f"  {k}: {v}")
    if "coverage" in s:
        lines.append(f"  coverage on top ({s['coverage']['config']}), H at the end of each stage (its mean over "
                     "the stage's last fifth):")
        for method, m in s["coverage"]["methods"].items():
            lines.append(f"    {method:<14} " + "  ".join(f"{st['n_robots']} robots {st['H_end']:.4g} "
                                                       f"({st['H_settled']:.4g})" for st in m["stages"]))
    lines.append(f"  paper: {s['paper']}")
    lines.append(f"  summary: {s['experiment_dir']}/summary.json   plots: {', '.join(s.get('plots', []))}")
    return "\n".join(lines)


EXPERIMENT = Experiment(NAME, FIGURE, run, takes_params=True)
