"""The operator's side over whole runs (issue 18): the terminal when a run
cannot keep up, and -q / -v / --log-file. Each is two `camnet up` runs, so
they sit in the long tier."""

from __future__ import annotations

import json
import os
import pty
import re
import select
import signal
import subprocess
import sys
import time

import pytest
from helpers import camnet_command, screen

pytestmark = pytest.mark.realtime
CONFIG = "configs/tracking_team.toml"


def test_quiet_verbose_and_a_log_file(tmp_path):
    """Issue 18, finding 8: `camnet -q` keeps warnings, where to look and how
    the run ended in the terminal, and drops the routine lines there only:
    the processes' logs and `--log-file` keep them; `-v` puts debug lines in
    every process's log; `--log-file` copies the command's own lines."""
    def up(*flags: str, events: str = "[]") -> str:
        rc, out = camnet_command(*flags, "up", "configs/indoor_coverage.toml", "--duration", "6", "--set",
                                 f"events={events}", "--runs-dir", str(tmp_path / "runs"), timeout_s=60)
        assert rc == 0, out
        return out

    quiet_log = tmp_path / "quiet.log"
    quiet = up("-q", "--log-file", str(quiet_log))
    assert "camnet: run " in quiet and "world clock ended" in quiet and "processes:" not in quiet
    assert "[launcher] processes:" in quiet_log.read_text()  # the file has what the terminal left out
    first = sorted((tmp_path / "runs").iterdir())[0]
    assert "[world] clock started" in (first / "logs" / "world.log").read_text()  # and so have the run's logs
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


def test_the_status_line_on_a_terminal(tmp_path):
    """Issue 18, deliverable 2: under a terminal (a pty) `camnet up` keeps one
    status line at the bottom, redrawn in place as world time advances, with
    the run's lines printed above it; the last status stays on the screen."""
    master, slave = pty.openpty()
    cmd = [sys.executable, "-m", "camnet", "up", "configs/indoor_coverage.toml", "--duration", "8",
           "--set", 'events=[{t_s = 4.0, action = "remove", robot = "r3"}]', "--runs-dir", str(tmp_path / "runs")]
    proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=slave, stderr=slave, start_new_session=True,
                            env={**os.environ, "TERM": "xterm", "COLUMNS": "200"})
    os.close(slave)
    raw, deadline = b"", time.monotonic() + 60
    try:
        while time.monotonic() < deadline:
            ready, _, _ = select.select([master], [], [], 0.5)
            try:
                chunk = os.read(master, 65536) if ready else b""
            except OSError:  # the child closed the terminal
                break
            if ready and not chunk:
                break
            raw += chunk
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        os.close(master)
    text = raw.decode(errors="replace").replace("\r\n", "\n")
    assert proc.returncode == 0, text
    drawn = [float(t) for t in re.findall(r"\r\x1b\[2Kt +([0-9.]+) / 8 s  wall", text)]
    # redrawn as the clock runs; how many redraws a loaded machine manages varies (CI's last one: the last
    # redraw at 6.5 s), so the end of the run is checked on the line left on the screen, below
    assert len(set(drawn)) >= 4 and drawn == sorted(drawn), drawn
    shown = screen(text)
    left = [line for line in shown if "r3 left (removed)" in line]
    assert left == ["camnet: t =    4.0 s   r3 left (removed)"], shown  # a whole line, not mixed with the bar
    final = [line for line in shown if re.match(r"camnet: t +[78]\.\d / 8 s  wall \d+ s \(\d\.\d\dx of 2x\)  "
                                                r"robots 2 H = ", line)]
    assert len(final) == 1, "\n".join(shown)
    assert not any("\x1b" in line for line in shown)


def test_the_api_runs_a_team_of_processes(tmp_path):
    """Issue 18, deliverable 6: `api.up` is a `camnet up` of the config (one
    process per robot, real time) and gives its run folder back; a run that
    cannot start raises RunFailed with the command's own words."""
    from camnet import api

    cfg = api.load("configs/indoor_coverage.toml", {"run.duration_s": 6.0, "events": []})
    run = api.up(cfg, runs_dir=tmp_path / "runs")
    assert run.info["mode"] == "up" and set(run.info["pids"]) >= {"agent-r1", "agent-r2", "agent-r3", "world"}
    H = run.metrics.world("H")
    assert H[-1, 0] >= 5.0 and run.figures["stage1_end/start"] < 0.9
    with pytest.raises(api.RunFailed, match="(?s)exited with code 2:.*-1 is not a port"):
        api.up(cfg, runs_dir=tmp_path / "runs", args=["--web", "--grpc-port", "-1"])
