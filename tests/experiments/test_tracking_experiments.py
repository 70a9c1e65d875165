"""Wei et al.'s experiments in their quick forms: optimized visibility
detects the target more often than the potential method, and a team of
trackers, by `camnet experiment visibility-* --quick`."""

import json
from pathlib import Path

import numpy as np
import pytest


@pytest.mark.parametrize("name", ["visibility-single", "visibility-aperture", "visibility-radius"])
def test_tracking_experiments_quick(tmp_path, name):
    """The quick forms of Figs. 3-6 (the same target paths for both methods):
    optimized visibility detects the target in more of the steps than the
    potential method at every setting (the paper's claim), by 5 percentage
    points or more on average over a sweep's settings; each writes its
    summary, table and plot."""
    import json

    from camnet.experiments import run_experiment

    s = run_experiment(name, quick=True, runs_root=tmp_path, say=lambda _: None)
    out = Path(s["experiment_dir"])
    assert {"summary.json", "metrics.csv", f"{name}.png"} <= {p.name for p in out.iterdir()}
    saved = json.loads((out / "summary.json").read_text())
    gains = [row["visibility"]["beta_pct"]["mean"] - row["potential"]["beta_pct"]["mean"] for row in saved["settings"]]
    assert min(gains) > 0.0, gains
    if saved["swept"]:
        assert np.mean(gains) >= 5.0, gains
    assert saved["visibility_beats_potential_everywhere"]
    if not saved["swept"]:  # the single run is also a recording `camnet view` opens
        from helpers import recorded_entities

        assert (out / "run.json").exists()
        assert {"/world/targets/t1", "/world/robots/visibility/fov", "/world/estimates/potential/t1",
                "/metrics/tracking/detected/visibility"} <= recorded_entities(out / "recording.rrd")
    with pytest.raises(ValueError, match="sim or up"):
        run_experiment(name, mode="cloud", quick=True, runs_root=tmp_path)


def test_team_experiment_quick(tmp_path):
    """visibility-team's quick form, one run per arm: its files, and the
    team's beta at least each arm's mean tracker beta (the team measures the
    target whenever any of its trackers does)."""
    from camnet.experiments import run_experiment

    s = run_experiment("visibility-team", quick=True, trials=1, runs_root=tmp_path, say=lambda _: None)
    out = tmp_path / s["experiment_dir"].split("/")[-1]
    assert {"summary.json", "metrics.csv", "visibility-team.png"} <= {p.name for p in out.iterdir()}
    arms = json.loads((out / "summary.json").read_text())["arms"]
    assert list(arms) == ["1 tracker", "3 trackers, own P_d", "3 trackers, team P_d"]
    for a in arms.values():
        assert 0.0 <= a["mean_beta_pct"]["mean"] <= a["team_beta_pct"]["mean"] <= 100.0
    single = arms["1 tracker"]
    assert single["team_beta_pct"]["mean"] == single["mean_beta_pct"]["mean"]


def test_readings_quick(tmp_path):
    """`camnet experiment visibility-readings --quick`: every reading scored in
    every sense of a loss, the tuned constants from the tuning seeds alone;
    a slower target (sigma 0.2) is tracked at least as well by both methods."""
    from camnet.experiments import run_experiment
    from camnet.scenarios.tracking.readings import LOSSES, READINGS, TUNING_SEEDS

    s = run_experiment("visibility-readings", quick=True, runs_root=tmp_path, say=lambda _: None)
    assert set(s["readings"]) == set(READINGS) and not set(s["seeds"]) & set(TUNING_SEEDS)
    for r in s["readings"].values():
        assert set(r["losses"]) == set(LOSSES)
    slow = s["readings"]["sigma 0.2 (not the paper's: a slower target)"]["beta_pct"]
    base = s["readings"]["camnet: sigma 0.5 a spectral density, a_p = b_p = c_p = 1"]["beta_pct"]
    for m in ("visibility", "potential"):
        assert slow[m]["mean"] >= base[m]["mean"], m
    assert (tmp_path / s["experiment_dir"].split("/")[-1] / "losses.csv").exists()
