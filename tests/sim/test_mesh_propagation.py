"""`camnet experiment mesh-propagation --quick` (issue 15): its folder, its
figures against the TDMA bounds every method must respect, and the plots."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest


def test_quick_mesh_propagation_writes_its_folder_and_respects_the_bounds(tmp_path):
    from camnet.experiments import run_experiment

    summary = run_experiment("mesh-propagation", quick=True, runs_root=tmp_path, say=lambda s: None)
    (folder,) = tmp_path.iterdir()
    assert json.loads((folder / "summary.json").read_text())["claims"] == summary["claims"]
    rows = list(csv.DictReader((folder / "metrics.csv").open()))
    assert {r["method"] for r in rows} == {"deterministic", "probabilistic", "flooding"}
    assert len(summary["cases"]) == 3 * 2 * 2  # sizes x topologies x links
    for case in summary["cases"]:
        for method, m in case["methods"].items():
            for hop, a in m["age_by_hop"].items():  # sampling noise: 3 % (400 samples a run)
                assert a["mean"] >= 0.97 * a["bound_mean_s"], (case["n"], case["topology"], case["link"], method, hop)
            if m["reach"]["n"]:
                assert m["reach"]["mean"] >= 0.999 * m["reach"]["bound_mean_s"]
        if case["link"] == "none":  # perfect links: a neighbour's own state comes every frame, first in its slot
            for m in case["methods"].values():
                assert m["age_by_hop"]["1"]["mean"] == pytest.approx(m["age_by_hop"]["1"]["bound_mean_s"], rel=0.03)
    # equal channel capacity: flooding's frame is n / gamma times Algorithm 2's
    assert summary["frame_s"]["flooding"]["20"] == pytest.approx(20 / 3 * summary["frame_s"]["deterministic"]["20"])
    for plot in summary["plots"]:
        assert (folder / plot.split("/")[-1]).stat().st_size > 10_000
    # a neighbour's age grows as its bound does, slot + frame / 2, over sizes 5-20: for flooding (slot n tau,
    # frame n^2 tau) d log(n + n^2 / 2) / d log n, near 2; for the others (slot 3 tau, frame 3 n tau) near 0.8
    sizes = np.log([5, 10, 20])
    for method, (slot, frame) in {"flooding": (lambda n: n, lambda n: n * n),
                                  "deterministic": (lambda n: 3, lambda n: 3 * n)}.items():
        closed = np.polyfit(sizes, np.log([slot(n) + frame(n) / 2 for n in (5, 10, 20)]), 1)[0]
        assert summary["claims"]["one_hop_age_exponent"][method]["median"] == pytest.approx(closed, abs=0.05)
    # the outdoor removal run on top of each method: its stages as the config's removals make them, and each
    # method's mesh at equal capacity (flooding's slot carries all five robots' entries: frame 5/3 as long)
    cov = summary["coverage"]["methods"]
    assert set(cov) == {"deterministic", "probabilistic", "flooding"}
    for m in cov.values():
        assert [st["n_robots"] for st in m["stages"]] == [5, 3, 1]
        assert all(st["H_end"] > 0 for st in m["stages"])
    assert cov["flooding"]["frame_s"] == pytest.approx(5 / 3 * cov["deterministic"]["frame_s"])
    assert len(summary["plots"]) == 4
