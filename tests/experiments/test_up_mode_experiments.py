"""An experiment's `--mode up` (each run a `camnet up` of real processes on
loopback, in lockstep) against its `--mode sim`: the same figures."""


from __future__ import annotations

import json

import pytest


def test_visibility_experiment_in_up_mode_matches_sim_mode(tmp_path):
    """`camnet experiment visibility-aperture --mode up --quick --trials 1`
    (each run a `camnet up` of one tracker) against the same in sim mode:
    same seeds, so the same target paths; beta and the first loss agree
    within what a late control (held for one step) can change."""
    from camnet.experiments import run_experiment

    quiet = {"quick": True, "trials": 1, "runs_root": tmp_path, "say": lambda s: None}
    up = run_experiment("visibility-aperture", mode="up", **quiet)
    sim = run_experiment("visibility-aperture", mode="sim", **quiet)
    assert up["mode"] == "up" and len(up["settings"]) == 2
    for a, b in zip(up["settings"], sim["settings"]):
        for m in ("visibility", "potential"):
            assert abs(a[m]["beta_pct"]["mean"] - b[m]["beta_pct"]["mean"]) <= 5.0, (a, b)
            la, lb = a[m]["first_loss_step"][0], b[m]["first_loss_step"][0]
            assert (la is None) == (lb is None) and (la is None or abs(la - lb) <= 5), (la, lb)
    runs = list((tmp_path / up["experiment_dir"].split("/")[-1] / "runs").iterdir())
    assert len(runs) == 4 and all((r / "summary.json").exists() for r in runs)
    # lockstep: the world waited for every control, so none was late
    assert all(json.loads((r / "summary.json").read_text())["late_controls"] == 0 for r in runs)


def test_stereo_experiment_in_up_mode_matches_sim_mode(tmp_path):
    """`camnet experiment nbv-static-2d --mode up --quick --trials 1` (each
    run a `camnet up` of one camera in lockstep) gives the figures of the
    same in sim mode: the same targets, images and poses."""
    from camnet.experiments import run_experiment

    up = run_experiment("nbv-static-2d", mode="up", quick=True, trials=1, runs_root=tmp_path, say=lambda s: None)
    sim = run_experiment("nbv-static-2d", mode="sim", quick=True, trials=1, runs_root=tmp_path, say=lambda s: None)
    assert up["mode"] == "up" and sim["mode"] == "sim"
    for m in ("supremum", "centroid", "straight", "circle"):
        a, b = up["methods"][m], sim["methods"][m]
        for key in ("final_error_b", "final_trace_b2", "min_error_b"):
            assert a[key]["mean"] == pytest.approx(b[key]["mean"], rel=1e-9), (m, key)
        assert a["all_targets_in_view_every_image"] == b["all_targets_in_view_every_image"]
    runs = list((tmp_path / up["experiment_dir"].split("/")[-1] / "runs").iterdir())
    assert len(runs) == 4 and all(json.loads((r / "summary.json").read_text())["late_replies"] == 0 for r in runs)


@pytest.mark.realtime  # ten agents in real time: not beside another real-time team
def test_mesh_propagation_as_processes_ages_as_the_model_does(tmp_path):
    """`camnet experiment mesh-propagation --mode up` (issue 15, deliverable
    3), one setting: ten robots of the random graph, 30 % Bernoulli loss,
    each method as a `camnet up` team of ten agent processes in real time.
    The ages the agents report by hop distance agree with the in-process
    model's at the same instants (each robot's own slot) within 15 % plus a
    slot, a world tick and three standard errors; at one hop, where the ages
    are most precise, that bound is under a frame, so a table a frame late
    fails it."""
    from camnet.experiments import run_experiment

    s = run_experiment("mesh-propagation", mode="up", runs_root=tmp_path, say=lambda x: None,
                       params={"sizes": [10], "topologies": ["rgg"], "links": ["bernoulli-0.3"], "frames": 60,
                               "coverage": 0})
    (case,) = s["cases"]
    for method, m in case["methods"].items():
        rows = m["up"]["age_by_hop"]
        assert rows and m["up"]["agrees"] and all(r["judged"] for r in rows.values()), (method, rows)
        for hop, r in rows.items():
            assert r["up_n"] > 50, (method, hop, r)
        assert rows["1"]["allowed_s"] < m["frame_s"], (method, rows["1"])
