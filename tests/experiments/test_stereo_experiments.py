"""Freundlich et al.'s experiments in their quick forms: the straight
baseline stops and its filter diverges while the NBV methods keep every
target in view and end below it; the learned noise model keeps the filter
consistent; NBV against the grid heuristics (`camnet experiment nbv-*`);
and §V's barrier keeps every target in view for whole runs."""

from __future__ import annotations

import numpy as np
import pytest


def test_nbv_static_quick_reproduces_the_papers_claims(tmp_path):
    """Fig. 5's claims in a short form (start 15 b away, 220 images, 3
    simulations): straight stops at the FoV's edge, and from then on its
    error improves no more while its trace keeps shrinking (the filter
    trusts the same biased, quantized view); the barrier keeps every target
    in view at every image for supremum and centroid, which end with a
    lower error than straight. (They do not keep reducing it to the end:
    the barrier holds them about 4 b from the targets, where their error
    levels off too.)"""
    import json

    from camnet.experiments import run_experiment

    s = run_experiment("nbv-static", quick=True, runs_root=tmp_path, say=lambda _: None)
    out = tmp_path / s["experiment_dir"].split("/")[-1]
    assert {"summary.json", "metrics.csv", "nbv-static.png"} <= {p.name for p in out.iterdir()}
    m = json.loads((out / "summary.json").read_text())["methods"]
    for nbv in ("supremum", "centroid"):
        assert m[nbv]["all_targets_in_view_every_image"] == s["simulations"]
    rows = np.genfromtxt(out / "metrics.csv", delimiter=",", names=True, dtype=None, encoding=None)

    def series(method, sim, name):
        return rows[(rows["method"] == method) & (rows["simulation"] == sim)][name]

    for sim in range(s["simulations"]):
        err, tr = series("straight", sim, "mean_error_b"), series("straight", sim, "mean_trace_b2")
        pos = np.column_stack([series("straight", sim, f"camera_{a}_b") for a in "xyz"])
        moving = np.flatnonzero(np.any(np.diff(pos, axis=0) != 0, axis=1))
        stop = int(moving[-1]) + 1  # the image from which straight stays put
        assert stop < len(err) - 40, "straight should stop well before the end"
        assert tr[-1] < 0.5 * tr[stop], (sim, tr[stop], tr[-1])
        assert err[stop:].min() > 0.8 * err[stop], (sim, err[stop], err[stop:].min())
        for nbv in ("supremum", "centroid"):
            assert series(nbv, sim, "mean_error_b")[-1] < err[-1], (nbv, sim)


def test_noise_model_quick_keeps_the_filter_consistent(tmp_path):
    """Figs. 10-11 in a short form: the correction removes the training
    residuals' mean, and with corrected pixels and the learned Q the truth
    lies in the filter's 95 % ellipsoid for most targets, with raw pixels
    and the raw residuals' covariance for few."""
    from camnet.experiments import run_experiment

    s = run_experiment("nbv-noise-model", quick=True, runs_root=tmp_path, say=lambda _: None)
    assert max(abs(v) for v in s["raw_residual_mean_px"]) > 0.5  # the calibration error biases raw pixels
    assert max(abs(v) for v in s["corrected_residual_mean_px"]) < 0.05
    raw, cor = s["arms"]["raw pixels, Q_uc"], s["arms"]["corrected pixels, learned Q"]
    assert cor["in_95_pct_ellipsoid"] >= 70.0 and raw["in_95_pct_ellipsoid"] <= 30.0, (raw, cor)
    assert cor["final_error_b"]["mean"] < raw["final_error_b"]["mean"]


def test_grid_heuristics_move_along_their_lattice_and_keep_targets_in_view(tmp_path):
    """§VI-C: every move of a grid heuristic is one lattice step (0.25 m;
    four directions on the square grid, six on the triangular), and the
    quick experiment writes its files with every target in view."""
    import json

    from camnet.experiments import run_experiment

    s = run_experiment("nbv-grid-heuristic", quick=True, runs_root=tmp_path, say=lambda _: None)
    out = tmp_path / s["experiment_dir"].split("/")[-1]
    rows = np.genfromtxt(out / "metrics.csv", delimiter=",", names=True, dtype=None, encoding=None)
    for grid, n_dirs in (("grid-square", 4), ("grid-triangle", 6)):
        dirs = set()
        for trial in range(s["trials"]):
            sel = rows[(rows["method"] == grid) & (rows["trial"] == trial)]
            steps = np.diff(np.column_stack([sel["camera_x_m"], sel["camera_y_m"]]), axis=0)
            assert np.allclose(np.linalg.norm(steps, axis=1), 0.25, atol=1e-4)
            dirs |= {round(float(np.degrees(np.arctan2(dy, dx)))) % 360 for dx, dy in steps}
        assert dirs <= ({0, 90, 180, 270} if n_dirs == 4 else {0, 60, 120, 180, 240, 300}), dirs
    m = json.loads((out / "summary.json").read_text())["methods"]
    assert all(r["all_targets_in_view_every_image"] == s["trials"] for r in m.values()), m


def test_nbv_trace_ends_below_the_square_grid_and_not_above_the_triangular(tmp_path):
    """§VI-C, Fig. 15b, 20 trials as in the paper, NBV travelling no further
    than the grid heuristics: NBV's final trace is well below the square
    grid's (the paper: "extremely poorly") and not above the triangular
    grid's by more than 10 % (the paper: NBV slightly better. Here it is 11 %
    lower on these 20 trials, but the two are level over 40: docs/stereo.md)."""
    from camnet.experiments import run_experiment

    s = run_experiment("nbv-grid-heuristic", trials=20, runs_root=tmp_path, say=lambda _: None)
    trace = {m: r["final_trace_m2"]["mean"] for m, r in s["methods"].items()}
    travel = {m: r["travel_m"]["mean"] for m, r in s["methods"].items()}
    assert travel["supremum"] <= min(travel["grid-square"], travel["grid-triangle"])
    assert trace["supremum"] < 0.7 * trace["grid-square"]
    assert trace["supremum"] <= 1.1 * trace["grid-triangle"]


@pytest.mark.parametrize("rho", [100.0, 1.0])
def test_the_barrier_keeps_every_target_in_view_for_a_whole_run(rho):
    """§V's barrier with the printed rho = 100 (and camnet's rho = 1): the
    supremum camera starting 20 b from five targets in the unit cube keeps
    every one in both images at every one of 120 images, for two seeds."""
    from camnet.agents.stereo.agent import StereoParams
    from camnet.scenarios.stereo.single import run_nbv
    from camnet.world_sim.stereo import make_world

    p = StereoParams(rho=rho, start=(-20.0, 0.0, 0.0))
    for seed in range(2):
        run = run_nbv(p, "supremum", make_world("static", p.rig(), seed, n=5, dt=p.dt), 120)
        assert all(run.all_in_view), (seed, run.seen)
        assert np.linalg.norm(run.poses[-1] - run.poses[0]) > 1.0  # it moved


def test_readings_scale_of_q_changes_no_path_and_multiplies_nees(tmp_path):
    """`camnet experiment nbv-readings` in a short form, two readings that
    differ only in Q's scale (I against I/12, the rounding's own variance).
    For static targets the filter starts from its first measurement, so
    every covariance scales with Q: the views (9), (15) and the estimates
    are the same, the traces 12 times smaller and the NEES 12 times larger.
    Checks the experiment's plumbing and that the runs follow the theory."""
    from camnet.experiments import run_experiment
    from camnet.scenarios.stereo.readings import READINGS

    names = ["camnet: rho 1, phi in b^2, 1200 / 300 images", "Q = I/12"]
    assert READINGS[names[0]] == {} and set(READINGS[names[1]]) == {"Q"}
    s = run_experiment("nbv-readings", quick=True, trials=1, runs_root=tmp_path, say=lambda _: None,
                       params={"reading": names})
    a, b = (s["readings"][n]["nbv-static"] for n in names)
    # supremum alone: under rho = 100 in pixels^2 the centroid's flow reached psi's tolerance (1e-10), where
    # round-off (1/12 is not exact in binary) decides one Euler step more or less, and its NBV direction
    # amplified that (seed 0: poses within 1e-13 b to image 162, 5e-3 b apart at image 180); the
    # baselines travel on a schedule taken from both NBV runs
    m = "supremum"
    assert b["final_error_b"][m] == pytest.approx(a["final_error_b"][m], rel=1e-6)
    assert b["final_trace_b2"][m] == pytest.approx(a["final_trace_b2"][m] / 12, rel=1e-6)
    assert b["tail_nees"][m] == pytest.approx(12 * a["tail_nees"][m], rel=1e-6)
    assert set(a["claims"]) == {"straight diverges once it stops", "circle, supremum and centroid do not diverge",
                                "straight's error rises once it stops",
                                "circle's, supremum's and centroid's errors keep falling",
                                "straight's trace below NBV's until it stops", "NBV ends below straight in error"}
    out = tmp_path / s["experiment_dir"].split("/")[-1]
    assert {"summary.json", "claims.csv", "nbv-readings.png"} <= {p.name for p in out.iterdir()}


def test_nbv_static_claims_that_hold_at_1200_images_over_seeds():
    """§V-C's 3-D claims that hold at camnet's defaults (issue 19's readings),
    over six seeds of the full-length run (1200 images from 50 b): the NBV
    methods end below straight in error in at least five of six; straight's
    filter ends inconsistent and its error risen from its lowest in every
    one; supremum's and centroid's filters end consistent in at least five
    of six. (Not pinned: the claims that fail, said in freundlich_reading.md.)"""
    from camnet.agents.stereo.agent import StereoParams
    from camnet.scenarios.stereo.experiments import SETUPS, diverged, simulate
    from camnet.scenarios.stereo.readings import error_rises

    setup = SETUPS["nbv-static"]
    assert setup.images == 1200
    runs = simulate(setup, StereoParams(start=setup.start), setup.images, list(range(6)), lambda _: None)
    for m in ("supremum", "centroid"):
        below = sum(a.error[-1] < s.error[-1] for a, s in zip(runs[m], runs["straight"]))
        assert below >= 5, (m, [r.error[-1] for r in runs[m]], [r.error[-1] for r in runs["straight"]])
        assert sum(not diverged(r) for r in runs[m]) >= 5, (m, [r.nees[-1] for r in runs[m]])
    assert all(diverged(r) and error_rises(r) for r in runs["straight"]), [r.nees[-1] for r in runs["straight"]]
