"""Schwager et al.'s experiments in their quick forms: the paper's claims
(the cost falls in every stage and rises at every removal; the corner
cameras, the nonconvex flyers and the heterogeneous team cover their rooms)
reproduced by `camnet experiment NAME --quick`; and §VII-B in short in
`camnet sim`."""


import json
from pathlib import Path

import pytest
from helpers import check_stages

from camnet.registry import load_config
from camnet.sim import run_sim


@pytest.mark.parametrize("name", ["coverage-indoor-removal", "coverage-outdoor-removal"])
def test_removal_experiments_quick(tmp_path, name):
    """The experiment commands in their quick form: the summary holds what
    the issue names, and the paper's claim (Figs. 11, 13): H falls in every
    stage to the equilibrium an exact computation finds from the stage's
    start, and rises at every removal by what it predicts, in every trial."""

    from camnet.experiments import run_experiment

    summary = run_experiment(name, quick=True, runs_root=tmp_path, say=lambda s: None)
    exp_dir = Path(summary["experiment_dir"])
    on_disk = json.loads((exp_dir / "summary.json").read_text())
    for key in ("H_initial", "H_final", "H_stage_end", "converged", "trials", "covered_fraction"):
        assert key in on_disk
    assert on_disk["trials"] == 2 and len(on_disk["H_stage_end"]) == 3
    assert on_disk["converged"] and on_disk["falls_in_every_stage"] and on_disk["rises_at_every_removal"]
    assert on_disk["H_final"]["mean"] > on_disk["H_stage_end"][0]["mean"], "fewer robots cover worse"
    assert all(0.0 < c["mean"] <= 1.0 for c in on_disk["covered_fraction"])
    assert (exp_dir / f"{name}.png").stat().st_size > 10_000
    assert len((exp_dir / "metrics.csv").read_text().splitlines()) == 1 + 2 * 3
    trials = sorted((exp_dir / "trials").iterdir())
    assert len(trials) == 2
    for trial in trials:  # quantitatively (issue 20, finding 1): each stage at its exact equilibrium, each
        check_stages(trial, 3)  # rise as the exact H predicts (indoor; the outdoor's rectangles: relatively)


def test_corner_cameras_quick(tmp_path):
    """Fig. 6 in short: four rotate-only 6-DOF cameras in the corners of a
    square room; H falls to a very small fraction of its start, the cameras
    never leave their corners, and together they see nearly all of the room."""
    from camnet.experiments import run_experiment

    s = run_experiment("coverage-corner-cameras", quick=True, runs_root=tmp_path, say=lambda _: None)
    assert s["falls_in_every_stage"] and s["H_final_over_initial"] < 1e-3
    assert s["covered_fraction"][0]["mean"] > 0.97
    from camnet.runtime.runfolder import read_metrics

    trial = next((Path(s["experiment_dir"]) / "trials").iterdir())
    xs = {v for _, src, n, v in read_metrics(trial) if src == "world" and n == "x_m/c2"}
    assert xs == {6.0}


def test_nonconvex_flyers_and_heterogeneous_team_quick(tmp_path):
    """Figs. 7 and 8 in short: yaw flyers over the nonconvex L cover it and
    H falls by orders of magnitude; in the heterogeneous team the fixed
    cameras stay in their corners while the team lowers H and sees most of
    the room."""
    from camnet.experiments import run_experiment
    from camnet.runtime.runfolder import read_metrics

    s7 = run_experiment("coverage-nonconvex-5", quick=True, runs_root=tmp_path, say=lambda _: None)
    assert s7["falls_in_every_stage"] and s7["H_final_over_initial"] < 1e-3
    assert s7["covered_fraction"][0]["mean"] > 0.99
    s8 = run_experiment("coverage-heterogeneous", quick=True, runs_root=tmp_path, say=lambda _: None)
    assert s8["falls_in_every_stage"] and s8["H_final_over_initial"] < 0.1
    assert s8["covered_fraction"][0]["mean"] > 0.9
    trial = next((Path(s8["experiment_dir"]) / "trials").iterdir())
    rows = read_metrics(trial)
    assert {v for _, src, n, v in rows if src == "world" and n == "x_m/fixed2"} == {8.0}
    assert len({round(v, 3) for _, src, n, v in rows if src == "world" and n == "x_m/fly1"}) > 5


def test_outdoor_rectangular_fov_stages(tmp_path):
    """§VII-B in short: five (x, y, z, yaw) flyers over the nonconvex field,
    states over a range-limited TDMA mesh; H falls in each stage and rises
    when robots leave; the last robot climbs to take in the field."""
    events = [{"t_s": 60.0, "action": "remove", "robot": r} for r in ("r4", "r5")] + [
        {"t_s": 110.0, "action": "remove", "robot": r} for r in ("r2", "r3")]
    cfg = load_config("configs/outdoor_coverage.toml", {"run.duration_s": 160.0, "events": events})
    run_dir = Path(run_sim(cfg, runs_root=tmp_path, quiet=True)["run_dir"])
    stages = check_stages(run_dir, 3)
    assert [s["n_robots"] for s in stages] == [5, 3, 1]
    assert stages[0]["H_end_over_start"] < 0.5
    from camnet.runtime.runfolder import read_metrics

    rows = read_metrics(run_dir)
    z_last = [v for _, src, name, v in rows if src == "world" and name == "z_m/r1"][-1]
    assert z_last > 45.0
    assert any(name == "link_drops" and v > 0 for _, _, name, v in rows), "the radio range cut some frames"
