"""The scale benchmark's small form (benchmarks/bench_scale.py, issue 16):
ten robot processes for a few seconds, to see that it still runs and writes
its results (the machine, the commit, every figure of its table) and its
plot. No timing is asserted: the figures are the benchmark's, not a test's."""

import json
import math
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "benchmarks"))

import bench_scale  # noqa: E402


def test_the_scale_benchmark_runs_ten_robots_and_writes_its_results(tmp_path, capsys):
    assert bench_scale.main(["--ns", "10", "--rates", "4", "--queue-ahead", "0", "--seconds", "6",
                             "--out", str(tmp_path)]) == 0
    results = json.loads((tmp_path / "scale.json").read_text())
    assert results["machine"]["cores"] >= 1 and results["machine"]["commit"]
    (row,) = results["runs"]
    assert "error" not in row, row
    assert row["n"] == 10 and row["rc"] == 0
    assert row["frames_sent"] > 0 and 0.0 <= row["missed_pct"] <= 100.0
    assert math.isfinite(row["world_speed"]) and row["startup_s"] > 0
    assert row["pss_mib_total"] > 0 and row["cpu_cores"].get("agent", 0) > 0
    assert len(row["stages"]) == 2  # r1 removed at half time
    assert (tmp_path / "scale.png").stat().st_size > 0
    assert "| 10 | 4 Hz |" in capsys.readouterr().out


def test_the_floor_benchmark_runs_and_counts_every_frame(tmp_path, capsys):
    """bench_floor's small form: three processes keep their slots over Zenoh for 2 s at 4 Hz, decoding what
    they hear; each hears every frame of the others' (all on one loopback router) save those after its
    own last slot, and none is bad."""
    import bench_floor

    assert bench_floor.main(["--ns", "3", "--rates", "4", "--seconds", "2", "--modes", "sleep,decode",
                             "--runtimes", "agents", "--out", str(tmp_path)]) == 0
    results = json.loads((tmp_path / "floor.json").read_text())
    assert results["machine"]["zenoh"] and results["machine"]["commit"]
    sleep, decode = results["runs"]
    assert sleep["mode"] == "sleep" and sleep["sent"] + sleep["missed"] == 3 * 8
    assert decode["runtime"] == "agents" and decode["bad"] == 0
    n = 3  # every frame sent reaches all three (its sender too), less those after a receiver's last slot
    assert n * decode["sent"] - n * (n - 1) // 2 - n <= decode["heard"] <= n * decode["sent"]
    assert "| 3 | 4 Hz |" in capsys.readouterr().out
