"""The Python API (camnet/api.py) and `camnet sweep` over `camnet sim` runs:
what they read back is checked against the run folder's files read here
with the standard library, and the example under examples/ runs."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from camnet import api
from camnet.runtime.config import ConfigError

CONFIG = "configs/indoor_coverage.toml"
SHORT = {"run.duration_s": 12.0, "events": [{"t_s": 6.0, "action": "remove", "robot": "r3"}]}


@pytest.fixture(scope="module")
def run(tmp_path_factory) -> api.Run:
    return api.sim(api.load(CONFIG, {**SHORT, "run.seed": 4}), runs_dir=tmp_path_factory.mktemp("runs"))


def test_load_applies_overrides_and_names_a_wrong_key():
    cfg = api.load(CONFIG, {"run.seed": 7, "mesh.selection": "flooding"})
    assert cfg.run.seed == 7 and cfg.mesh.selection == "flooding"
    with pytest.raises(ConfigError, match="mesh.selektion"):
        api.load(CONFIG, {"mesh.selektion": "flooding"})


def test_a_run_reads_back_as_its_files_say(run):
    with (run.dir / "metrics.csv").open() as fh:
        rows = [r for r in csv.DictReader(fh) if r["source"] == "world" and r["metric"] == "H"]
    H = run.metrics.world("H")
    assert H.shape == (len(rows), 2) and H.dtype == np.float64
    assert np.allclose(H, sorted((float(r["t_s"]), float(r["value"])) for r in rows))
    assert np.all(np.diff(H[:, 0]) > 0)
    lines = [json.loads(line) for line in (run.dir / "events.jsonl").read_text().splitlines()]
    assert [(e.t_s, e.action, e.robot) for e in run.events] == [(d["t_s"], d["action"], d["robot"]) for d in lines]
    assert [e.robot for e in run.events if e.action == "left"] == ["r3"]
    assert run.summary == json.loads((run.dir / "summary.json").read_text())
    assert run.config.run.seed == 4 and run.info["mode"] == "sim" and run.scenario == "coverage"
    assert set(run.metrics.sources()) >= {"world", "r1", "r2"}


def test_the_figures_are_the_stages_of_the_H_series(run):
    """Stage 1 ends before the removal at 6 s, stage 2 at the end: each
    figure from the numpy series here, against the scenario's summary."""
    H = run.metrics.world("H")
    removed = next(e.t_s for e in run.events if e.action == "left")
    first, second = H[H[:, 0] < removed], H[H[:, 0] >= removed]
    figures = run.figures
    assert figures["stage1_end/start"] == pytest.approx(first[-1, 1] / first[0, 1], rel=1e-9)
    assert figures["stage2_end/start"] == pytest.approx(second[-1, 1] / second[0, 1], rel=1e-9)
    assert figures["H_end"] == pytest.approx(H[-1, 1], rel=1e-9)
    assert figures["stage1_end/start"] < 0.9  # it converged in the first stage


def test_open_run_by_id_latest_and_path(run):
    assert api.open_run(run.id, run.dir.parent).dir == run.dir
    assert api.open_run("latest", run.dir.parent).dir == run.dir
    assert api.open_run(str(run.dir)).id == run.id
    with pytest.raises(FileNotFoundError, match="no run 'nope'"):
        api.open_run("nope", run.dir.parent)


@pytest.mark.parametrize(("raw", "values"), [
    ("1..4", [1, 2, 3, 4]), ("-1..1", [-1, 0, 1]), ("deterministic,flooding", ["deterministic", "flooding"]),
    ("0.5, 2", [0.5, 2]), ("[1, 2]", [[1, 2]]), ("3", [3]), ("true", [True])])
def test_sweep_values(raw, values):
    assert api.sweep_values(raw) == values


def test_a_sweep_checks_every_combination_before_it_runs_one(tmp_path):
    with pytest.raises(ConfigError, match="selection"):
        api.sweep(CONFIG, {"run.seed": [1, 2], "mesh.selection": ["deterministic", "gossip"]}, runs_dir=tmp_path)
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(ValueError, match="runs upwards"):
        api.sweep_values("5..1")


@pytest.mark.long  # two runs and a plot: make test-long
def test_camnet_sweep_writes_a_row_per_run(tmp_path):
    out = subprocess.run([sys.executable, "-m", "camnet", "sweep", CONFIG, "--set", "run.seed=1..2", "--set",
                          "events=[]", "--duration", "6", "--runs-dir", str(tmp_path)],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    (folder,) = tmp_path.iterdir()
    with (folder / "sweep.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert [r["run.seed"] for r in rows] == ["1", "2"] and all(r["error"] == "" for r in rows)
    for r in rows:  # each row's figure is its own run's last H
        H = api.open_run(r["run_id"], folder).metrics.world("H")
        assert float(r["H_end"]) == pytest.approx(H[-1, 1], rel=1e-9)
    assert (folder / "sweep.png").stat().st_size > 0
    assert "run.seed" in out.stdout.splitlines()[0] and "2/2  run.seed=2" in out.stderr


def test_camnet_sweep_with_nothing_to_sweep_says_how():
    out = subprocess.run([sys.executable, "-m", "camnet", "sweep", CONFIG, "--set", "run.seed=3"],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and "nothing to sweep" in out.stderr


@pytest.mark.long  # three runs: make test-long
def test_the_example_study_runs(tmp_path):
    example = Path(__file__).resolve().parents[2] / "examples" / "selection_study.py"
    out = subprocess.run([sys.executable, str(example), "--runs-dir", str(tmp_path), "--seeds", "1"],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    rows = {line.split()[0]: [float(v) for v in line.split()[1:]] for line in out.stdout.splitlines()[1:]}
    assert set(rows) == {"deterministic", "probabilistic", "flooding"}
    assert all(end > before for before, end in rows.values())  # a removal raises H
    assert len(list(tmp_path.iterdir())) == 3
