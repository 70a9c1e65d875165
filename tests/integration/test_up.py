"""`camnet up` end to end: real processes on loopback, Zenoh scouting off.

Every test runs the launcher in its own session and, whatever happens, kills
anything whose command line names the run before it returns.
"""

from __future__ import annotations

import json
import os
import re
import signal
import time

import psutil
import pytest
from helpers import (
    SHORT_EVENTS,
    Run,
    check_stages,
    check_tables_drop,
    left_times,
    recorded_entities,
)

from camnet.registry import load_config
from camnet.runtime.bus import LOSS_GRACE_S
from camnet.runtime.runfolder import read_events, read_metrics

pytestmark = [pytest.mark.integration, pytest.mark.realtime]
ENTITIES = {"/world/environment", "/world/robots/r1", "/world/robots/r1/fov", "/world/robots/r1/cone",
            "/world/links/r1", "/metrics/team/H", "/metrics/robots/grad_norm/r1", "/mesh/age_s/r1/r2", "/events"}


def test_indoor_coverage_stages_over_separate_processes(start):
    events = "[" + ", ".join(
        "{" + f't_s = {e["t_s"]}, action = "{e["action"]}", robot = "{e["robot"]}"' + "}" for e in SHORT_EVENTS
    ) + "]"
    run = start("--duration", "60", "--set", "run.time_scale=4", "--set", f"events={events}")
    run.wait_for(lambda: run.started(), 30, "the world clock to start")
    info = run.info()
    agents = {name: pid for name, pid in info["pids"].items() if name.startswith("agent-")}
    assert len(agents) == 3 and len(set(agents.values())) == 3
    procs = {name: psutil.Process(pid) for name, pid in info["pids"].items()}
    assert all(p.is_running() for p in procs.values())
    assert len({p.pid for p in procs.values()} | {run.proc.pid}) == len(procs) + 1

    rc = run.finish(timeout_s=90)
    assert rc == 0, run.output
    assert "coverage cost H by stage" in run.output
    # in a pipe the status is plain lines (every 10 s and at the end), never redrawn
    status = re.findall(r"^camnet: t +([0-9.]+) / (\d+) s  wall \d+ s .*  robots 1 H = ", run.output, re.M)
    assert status and float(status[-1][0]) >= float(status[-1][1]) - 1.0, run.output
    assert "\r" not in run.output and "\x1b" not in run.output
    for pid in info["pids"].values():
        assert not psutil.pid_exists(pid) or psutil.Process(pid).status() == psutil.STATUS_ZOMBIE

    cfg = load_config(run.run_dir / "config.toml")
    check_stages(run.run_dir, 3)
    check_tables_drop(run.run_dir, cfg.mesh.staleness_s, cfg.mesh.frame_s(len(cfg.roster)))
    assert ENTITIES <= recorded_entities(run.run_dir / "recording.rrd")
    for name in ("config.toml", "events.jsonl", "metrics.csv", "summary.json"):
        assert (run.run_dir / name).stat().st_size > 0


@pytest.mark.parametrize(
    "sig,group",
    [(signal.SIGINT, False), (signal.SIGTERM, False), (signal.SIGINT, True)],
    ids=["SIGINT-launcher", "SIGTERM-launcher", "ctrl-c-whole-group"],
)
def test_signal_stops_every_process_within_5_s(start, sig, group):
    """A signal to the launcher, or Ctrl-C, which the terminal sends to the
    whole foreground group (the run's processes are in sessions of their
    own, so it reaches the launcher alone). Issue 21, finding 5: a group
    Ctrl-C lost the end events (7 against 14); they are all recorded, and the
    run folder says it was interrupted."""
    run = start("--duration", "600")
    run.wait_for(lambda: run.started(), 30, "the world clock to start")
    pids = run.info()["pids"]
    # mid-run, not mid-start: every agent up in its slot and the monitor recording each robot's telemetry
    run.wait_for(lambda: all("up, slot" in (run.run_dir / "logs" / f"agent-{r}.log").read_text()
                             for r in ("r1", "r2", "r3"))
                 and {"world", "r1", "r2", "r3"} <= {src for _, src, _, _ in read_metrics(run.run_dir)},
                 30, "every agent up and recorded")
    t0 = time.monotonic()
    if group:
        os.killpg(run.proc.pid, sig)
    else:
        run.proc.send_signal(sig)
    rc = run.finish(timeout_s=10)
    assert time.monotonic() - t0 < 5.0
    assert rc == 0, run.output
    assert "interrupted" in run.output
    gone = [pid for pid in pids.values() if psutil.pid_exists(pid)
            and psutil.Process(pid).status() != psutil.STATUS_ZOMBIE]
    assert not gone
    assert (run.run_dir / "recording.rrd").stat().st_size > 0
    events = read_events(run.run_dir)
    done = {(e["source"], e["action"]) for e in events}
    assert {("world", "end"), ("r1", "exit"), ("r2", "exit"), ("r3", "exit"), ("launcher", "ended")} <= done, events
    ended = json.loads((run.run_dir / "summary.json").read_text())["ended"]
    assert ended["status"] == "interrupted" and run.info()["ended"] == ended


def inject(run: Run, *args: str) -> str:
    """An accepted request: what the run answered."""
    out = run.inject(*args, timeout_s=20)
    assert out.returncode == 0, out.stderr
    return out.stdout


def test_garbage_injections_and_world_crash(start):
    """Garbage on the run's keys is dropped and counted; freeze, remove and kill
    from `camnet inject` each take a robot out; a killed world is reported and
    ends the run."""
    import zenoh

    from camnet.runtime.bus import Keys, session_config

    run = start("--duration", "600")
    run.wait_for(lambda: run.started(), 30, "the world clock to start")
    run_cfg = load_config(run.run_dir / "config.toml")
    keys = Keys(run.run_dir.name)
    with zenoh.open(session_config(mode="client", endpoint=run.info()["endpoint"])) as s:
        for key in (keys.air("r9"), keys.cmd("r1"), keys.clock, keys.sense("r2"), keys.ctl, keys.world):
            for junk in (b"", b"\xc1", b"\x81\xa1v\x02", bytes(range(256)) * 300):
                # BLOCK: Zenoh's default (DROP) sheds most of a 1.8 MB burst when its queue fills
                s.put(key, junk, congestion_control=zenoh.CongestionControl.BLOCK)

        def r3_drops() -> float:
            return max([v for _, src, name, v in read_metrics(run.run_dir) if name == "wire_drops" and src == "r3"]
                       + [0])

        # the session stays open until the junk has arrived (closing it may drop what it has not sent yet)
        run.wait_for(lambda: r3_drops() >= 4, 10, "junk on air/ and clock to reach r3 and be counted")
    # Issue 18, commands that answer: a refusal says why and exits 1 (the run's answer) or 2 (malformed here)
    for args, rc, why in ((("kill", "r9"), 1, "no running agent process for robot 'r9' (running: r1, r2, r3)"),
                          (("remove", "r9"), 1, "r9: not in the world (robots now: r1, r2, r3)"),
                          (("cut", "r1", "r9"), 1, "r9: not in the world"),
                          (("cut", "r1"), 2, "cut takes the two ends of one link"),
                          (("partition", "r1"), 2, "partition takes two or more groups"),
                          (("kill",), 2, "kill needs a robot id")):
        out = run.inject(*args, timeout_s=20)
        assert out.returncode == rc and why in out.stderr and not out.stdout, (args, out)
    assert "world: accepted r1 (cut r1 r2: done by every agent's link emulator)" in inject(run, "cut", "r1", "r2")
    assert "world: accepted (heal: " in inject(run, "heal")
    assert "launcher: freeze r2 (froze pid" in inject(run, "freeze", "r2")
    run.wait_for(lambda: "r2" in left_times(run.run_dir), 10, "the world to notice the frozen agent")
    frozen_at = next(e["t_s"] for e in read_events(run.run_dir) if e["action"] == "freeze" and e["robot"] == "r2")
    noticed_s = (left_times(run.run_dir)["r2"] - frozen_at) / run_cfg.run.time_scale  # wall s, from the SIGSTOP
    lease_s = run_cfg.zenoh.lease_ms / 1000
    print(f"frozen r2 noticed {noticed_s:.2f} s after its SIGSTOP (lease {lease_s:.1f} s, grace {LOSS_GRACE_S} s)")
    assert lease_s + LOSS_GRACE_S - 0.3 < noticed_s < lease_s + LOSS_GRACE_S + 1.0, \
        "a frozen process is noticed once its lease and the world's grace have run out"
    assert "world: left r3 (removed)" in inject(run, "remove", "r3")
    run.wait_for(lambda: "r3" in left_times(run.run_dir), 10, "r3's removal in events.jsonl")
    assert "launcher: kill r1 (killed pid" in inject(run, "kill", "r1")
    run.wait_for(lambda: "r1" in left_times(run.run_dir), 10, "r1 to be lost")
    assert run.proc.poll() is None, "the run goes on without its robots"

    world_pid = run.info()["pids"]["world"]
    os.kill(world_pid, signal.SIGKILL)
    t0 = time.monotonic()
    rc = run.finish(timeout_s=15)
    assert time.monotonic() - t0 < 6.0
    assert rc == 1
    assert f"world (pid {world_pid}) exited with code -9" in run.output
    assert "last log lines" in run.output
    logs = {p.stem: p.read_text() for p in (run.run_dir / "logs").glob("*.log")}
    assert "exiting (removed from the world)" in logs["agent-r3"]


def test_robots_join_while_running(start):
    """Item 5 over processes: an [[events]] add and `camnet inject add` each
    bring a robot with its own agent process, which takes a free TDMA slot
    and is heard by the team; a full frame refuses the next; a robot removed
    and added again gets a new process; nothing is left behind."""
    events = ('[{t_s = 8.0, action = "remove", robot = "r3"}, '
              '{t_s = 12.0, action = "add", robot = "r4", at = [3.0, 1.8, 0.6]}, '
              '{t_s = 20.0, action = "remove", robot = "r4"}, '  # and at once back, in another slot
              '{t_s = 20.0, action = "add", robot = "r4", at = [2.8, 1.6, 0.7]}]')
    # world time to spare (an agent took 8 s to start on a loaded machine, and the run ended before the last
    # add was answered); the run is stopped once everything is checked
    run = start("--duration", "160", "--set", "run.time_scale=4", "--set", "mesh.slots=4", "--set", f"events={events}")
    run.wait_for(lambda: run.started(), 30, "the world clock to start")

    def world_event(action, robot, n=1):
        return sum(e["source"] == "world" and e["action"] == action and e["robot"] == robot
                   for e in read_events(run.run_dir)) >= n

    run.wait_for(lambda: world_event("added", "r4", 2), 20, "r4 to join from [[events]], twice")
    # the slot r4 left at t = 20 is handed out again only after the roster's hold (the staleness bound): an
    # add that comes sooner waits for it, and is admitted once it is free (seen on a fresh clone)
    answer = inject(run, "add", "r5", "--at", "0.5,1.9,0.7")
    assert "world: added r5 (slot " in answer or "world: waiting r5 (for a TDMA slot to come free)" in answer, answer
    run.wait_for(lambda: world_event("added", "r5"), 10, "r5 to join from camnet inject")
    bad = run.inject("add", "r7", "--at", "1,2", timeout_s=20)
    assert bad.returncode == 2 and "at: List should have at least 3 items" in bad.stderr
    full = run.inject("add", "r6", "--at", "1,1,0.6", timeout_s=20)  # the run's refusal, as the command's answer
    assert full.returncode == 1 and "refused add r6: no free TDMA slot: all 4 have owners" in full.stderr, full
    run.wait_for(lambda: world_event("refused", "r6"), 10, "r6 to be refused (every slot taken)")
    # r5's first process transmits before it is removed (the checks above can take less than its first frames)
    run.wait_for(lambda: max((v for _, src, name, v in read_metrics(run.run_dir)
                              if src == "r5" and name == "frames_sent"), default=0) > 10, 20, "r5's frames")
    first_r5 = run.info()["pids"]["agent-r5"]
    inject(run, "remove", "r5")
    run.wait_for(lambda: world_event("left", "r5"), 10, "r5 to leave")
    inject(run, "add", "r5", "--at", "2,1,0.5")
    run.wait_for(lambda: world_event("added", "r5", 2), 10, "r5 to join again")
    run.wait_for(lambda: run.info()["pids"]["agent-r5"] != first_r5, 10, "a new process for r5")
    run.wait_for(lambda: sum(e["action"] == "joined" and e["robot"].startswith("agent/r5/")
                             for e in read_events(run.run_dir)) >= 2, 20, "the new r5 process up")
    run.proc.send_signal(signal.SIGINT)
    rc = run.finish(timeout_s=90)
    assert rc == 0, run.output
    assert "r6 refused (no free TDMA slot" in run.output
    logs = {p.stem: p.read_text() for p in (run.run_dir / "logs").glob("*.log")}
    assert "slot 2 of 4" in logs["agent-r4"] and "slot 3 of 4" in logs["agent-r4"]
    assert logs["agent-r5"].count("waiting for the world's roster") == 2, "two processes for r5"
    left = [e for e in read_events(run.run_dir) if e["source"] == "world" and e["action"] == "left"]
    assert [e["robot"] for e in left].count("r4") == 1, "r4 back at once is not taken out by its own removal"
    rows = read_metrics(run.run_dir)
    for newcomer in ("r4", "r5"):
        sent = [v for _, src, name, v in rows if src == newcomer and name == "frames_sent"]
        assert sent and max(sent) > 10, f"{newcomer} transmits in its slot"
        for obs in ("r1", "r2"):
            assert any(src == obs and name == f"age/{newcomer}" for _, src, name, _ in rows), f"{obs} hears {newcomer}"
    stages = json.loads((run.run_dir / "summary.json").read_text())["stages"]
    n = [s["n_robots"] for s in stages]
    assert n[:2] == [3, 2] and n[2] >= 3, n  # r5 may join within the merge window of r4
    assert all(s["H_end"] < s["H_start"] for s in stages[:3])
    assert stages[2]["H_start"] < stages[1]["H_end"], "the team re-covers with its newcomers"


@pytest.mark.long
def test_web_viewer_ports_a_taken_web_port_and_a_fixed_grpc_port(start):
    """Issue 18, finding 4: with --web-port taken, the launcher says so and
    serves on the next free port before printing any URL; --grpc-port fixes
    the live recording's port (an SSH tunnel survives the next run); a taken
    --grpc-port is refused in one line; the viewer is gone at the end."""
    import socket

    from camnet.runtime.bus import first_free_port, loopback_port_free

    taken = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    taken.bind(("127.0.0.1", 0))
    taken.listen()
    web = taken.getsockname()[1]
    try:
        grpc = first_free_port(web + 40)
        run = start("--duration", "20", "--web", "--web-port", str(web), "--grpc-port", str(grpc))
        run.wait_for(lambda: run.started(), 30, "the world clock to start")
        assert run.finish(timeout_s=60) == 0, run.output
        said = run.output.splitlines()
        moved = next(k for k, line in enumerate(said) if f"web port {web} is taken on 127.0.0.1: using " in line)
        served = int(said[moved].rsplit(" ", 1)[1])
        assert served > web and f"Hosting a web-viewer at http://127.0.0.1:{served}" in \
            (run.run_dir / "logs" / "web_viewer.log").read_text(), "the viewer served on the port it said"
        url = next(k for k, line in enumerate(said) if "web viewer: open http://127.0.0.1:" in line)
        assert moved < url and f"127.0.0.1:{served}/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A{grpc}%2Fproxy" in said[url]
        assert "\x1b[" not in run.output
        assert loopback_port_free(served) and loopback_port_free(grpc), "the viewer and the recording's server stopped"

        refused = start("--duration", "8", "--web", "--grpc-port", str(web))
        assert refused.finish(timeout_s=60) == 1
        assert f"error: --grpc-port {web} is taken on 127.0.0.1" in refused.output
    finally:
        taken.close()
