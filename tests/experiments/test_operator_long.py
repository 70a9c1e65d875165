"""The operator's side over whole runs (issue 18): the terminal when a run
cannot keep up, and -q / -v / --log-file. Each is two `camnet up` runs, so
they sit in the long tier."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys

import pytest

pytestmark = pytest.mark.realtime
CONFIG = "configs/tracking_team.toml"


def test_quiet_verbose_and_a_log_file(tmp_path):
    """Issue 18, finding 8: `camnet -q` keeps warnings, where to look and how
    the run ended, and drops the routine lines; `-v` puts debug lines in
    every process's log; `--log-file` copies the command's own lines."""
    def up(*flags: str, events: str = "[]") -> str:
        cmd = [sys.executable, "-m", "camnet", *flags, "up", "configs/indoor_coverage.toml", "--duration", "6",
               "--set", f"events={events}", "--runs-dir", str(tmp_path / "runs")]
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                start_new_session=True)
        try:
            out, _ = proc.communicate(timeout=60)
        finally:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
        assert proc.returncode == 0, out
        return out

    quiet = up("-q")
    assert "camnet: run " in quiet and "world clock ended" in quiet and "processes:" not in quiet
    log_file = tmp_path / "camnet.log"
    loud = up("-v", "--log-file", str(log_file), events='[{t_s = 2.0, action = "remove", robot = "r3"}]')
    assert "processes:" in loud and "r3 left (removed)" in loud
    newest = sorted((tmp_path / "runs").iterdir())[-1]
    assert "[world] DEBUG: roster v" in (newest / "logs" / "world.log").read_text()
    copied = log_file.read_text()
    assert "[launcher] processes:" in copied and "[launcher] NOTE: world clock ended" in copied


def test_a_run_that_cannot_keep_up_says_so_and_what_to_do(start):
    """Issue 18, finding 2: at ten times real time the trackers' controls
    come late (Alg. 1 takes longer than a step of wall time); the terminal
    says how many, of how many, and names the remedies. In lockstep the
    same run waits for them, and nothing is said."""
    fast = start("--duration", "20", "--set", "run.time_scale=10", config=CONFIG)
    assert fast.finish(timeout_s=90) == 0, fast.output
    said = [line for line in fast.output.splitlines() if "controls came late over the run" in line]
    assert said and "set tracking.lockstep = true" in said[0] and "lower run.time_scale (now 10)" in said[0]
    late = json.loads((fast.run_dir / "summary.json").read_text())["late_controls"]
    assert f"warning: {late} controls came late" in said[0], (late, said)

    waited = start("--duration", "4", "--set", "run.time_scale=10", "--set", "tracking.lockstep=true", config=CONFIG)
    assert waited.finish(timeout_s=90) == 0, waited.output
    assert "controls came late" not in waited.output and "0 late replies" in waited.output
