"""Nothing lost, and the truth told (issue 21, finding 5 and deliverable 4),
over processes: a monitor killed mid-run is started again and the run's
recording holds both sides of the kill, closed (it verifies); a run whose
router dies says it crashed and which process; one stopped in its first
seconds points only at files that were written."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time

import pytest
from helpers import world_time_s
from rerun.chunk import RrdReader

from camnet.runtime.runfolder import read_events
from camnet.view import rerun_binary

pytestmark = pytest.mark.realtime


def recorded_span(rrd) -> tuple[float, float]:
    """First and last world time [s] of the team's H in a recording, read back with Rerun's reader."""
    times = []
    for chunk in RrdReader(rrd).stream():
        if chunk.entity_path == "/metrics/team/H" and "sim_time" in chunk.timeline_names:
            ns = chunk.to_record_batch().column("sim_time").cast("int64").to_numpy()
            times += [ns.min() / 1e9, ns.max() / 1e9]
    return min(times), max(times)


def test_a_killed_monitor_is_started_again_and_the_recording_is_whole(start):
    run = start("--duration", "40", "--set", "run.time_scale=2", "--set", "events=[]")
    run.wait_for(run.started, 60, "the world's clock")
    run.wait_for(lambda: world_time_s(run.run_dir) >= 10.0, 30, "the first monitor to record 10 s of the run")
    os.kill(run.info()["pids"]["monitor"], signal.SIGKILL)
    killed_wall = time.monotonic()
    assert run.finish(timeout_s=90) == 0, run.output
    assert "monitor started again as pid" in run.output and "merged into recording.rrd" in run.output
    verify = subprocess.run([rerun_binary(), "rrd", "verify", str(run.run_dir / "recording.rrd")],
                            capture_output=True, text=True, timeout=60)
    assert verify.returncode == 0, verify.stderr
    assert not list(run.run_dir.glob("recording.part*.rrd"))
    first, last = recorded_span(run.run_dir / "recording.rrd")
    assert first == 0.0 and last >= 39.0, (first, last)  # both monitors' parts: the start and the end
    actions = [(e["source"], e["action"], e["robot"]) for e in read_events(run.run_dir)]
    assert ("launcher", "crashed", "monitor") in actions and ("launcher", "restarted", "monitor") in actions
    summary = json.loads((run.run_dir / "summary.json").read_text())
    assert summary["ended"]["status"] == "completed" and summary["stages"][0]["t_end_s"] >= 39.0
    assert time.monotonic() - killed_wall < 60


def test_a_run_whose_router_dies_says_it_crashed_and_which(start):
    """Finding 5: after the router was killed, summary.json read like a normal run, with no end or crash event."""
    run = start("--duration", "40", "--set", "run.time_scale=2", "--set", "events=[]")
    run.wait_for(run.started, 60, "the world's clock")
    run.wait_for(lambda: world_time_s(run.run_dir) >= 6.0, 30, "6 s of the run recorded")  # mid-run
    os.kill(run.info()["pids"]["router"], signal.SIGKILL)
    assert run.finish(timeout_s=60) == 1, run.output
    summary = json.loads((run.run_dir / "summary.json").read_text())
    assert summary["ended"]["status"] == "crashed" and "router (exit code -9)" in summary["ended"]["detail"]
    assert "ended:     crashed at t = " in run.output
    last = read_events(run.run_dir)[-1]
    assert last["source"] == "launcher" and last["action"] == "ended" and last["detail"].startswith("crashed")
    rrd = run.run_dir / "recording.rrd"
    verify = subprocess.run([rerun_binary(), "rrd", "verify", str(rrd)], capture_output=True, text=True, timeout=60)
    assert verify.returncode == 0, verify.stderr


def test_a_run_stopped_at_once_points_only_at_what_it_wrote(start):
    """Finding 6: a Ctrl-C in the first 1.5 s printed the paths of files never written."""
    run = start("--duration", "60")
    run.wait_for(lambda: (run.run_dir / "run.json").exists(), 30, "the run folder")
    run.proc.send_signal(signal.SIGINT)
    assert run.finish(timeout_s=30) == 0, run.output
    said = run.output
    for line in said.splitlines():
        if line.startswith(("plot:", "recording:")) and "/" in line:
            path = line.split()[1]
            assert os.path.exists(path), line
    assert json.loads((run.run_dir / "summary.json").read_text())["ended"]["status"] == "interrupted"
