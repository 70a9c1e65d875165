"""The fork server (camnet/forkserver.py) the launcher starts agents from: a
child is a process of its own in its own process group, with its output in
its log, its exit code and its death by a signal reported as `Popen` reports
them, and nothing outlives the server."""

import os
import signal
import subprocess
import sys
import time

import psutil
import pytest

from camnet.forkserver import ForkServer

SLEEP = ["-n", "1", "-r", "1", "import time; time.sleep(60)"]  # python -m timeit: a child that waits


@pytest.fixture
def server(tmp_path):
    forks = ForkServer(tmp_path / "forkserver.log", {**os.environ})
    proc = forks.start()
    yield forks
    forks.close()
    for child in forks.children.values():
        child.kill()
    try:
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_a_child_runs_the_roles_program_and_its_exit_is_reported(server, tmp_path):
    log = tmp_path / "bad.log"
    child = server.spawn(["--run-id", "x"], log)  # no --endpoint, no role: argparse's usage error
    assert child.wait(timeout=10) == 2
    assert "usage: python -m camnet.roles" in log.read_text()
    assert child.poll() == 2


def test_a_child_is_its_own_process_and_group_and_a_signal_is_its_exit(server, tmp_path):
    child = server.spawn(SLEEP, tmp_path / "sleep.log", module="timeit")
    p = psutil.Process(child.pid)
    assert p.ppid() == server.proc.pid
    assert os.getpgid(child.pid) == child.pid != os.getpgid(os.getpid())
    with pytest.raises(subprocess.TimeoutExpired):
        child.wait(timeout=0.3)
    assert child.poll() is None
    child.send_signal(signal.SIGTERM)
    assert child.wait(timeout=10) == -signal.SIGTERM


def test_children_die_with_the_server(tmp_path):
    """A server that is killed takes its children with it, and each is reported gone."""
    forks = ForkServer(tmp_path / "forkserver.log", {**os.environ})
    proc = forks.start()
    children = [forks.spawn(SLEEP, tmp_path / f"s{k}.log", module="timeit") for k in range(3)]
    proc.kill()
    proc.wait()
    for child in children:
        assert child.wait(timeout=10) < 0
        deadline = time.monotonic() + 5
        while psutil.pid_exists(child.pid) and psutil.Process(child.pid).status() != psutil.STATUS_ZOMBIE:
            assert time.monotonic() < deadline, f"pid {child.pid} outlived the fork server"
            time.sleep(0.05)


def test_the_server_and_its_children_die_with_a_launcher_killed_outright(tmp_path):
    """The launcher SIGKILLed (an OOM kill, a closed terminal's SIGHUP): the server's own death signal takes
    it, and its death signal takes its children (from the review: both outlived their parent before)."""
    script = tmp_path / "launcher.py"
    script.write_text(
        "import os, sys, time\n"
        "from pathlib import Path\n"
        "from camnet.forkserver import ForkServer\n"
        "env = {**os.environ, 'CAMNET_LAUNCHER_PID': str(os.getpid())}\n"
        f"forks = ForkServer(Path({str(tmp_path / 'fs.log')!r}), env)\n"
        "proc = forks.start()\n"
        f"child = forks.spawn({SLEEP!r}, Path({str(tmp_path / 'c.log')!r}), module='timeit')\n"
        "print(proc.pid, child.pid, flush=True)\n"
        "time.sleep(60)\n")
    launcher = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True)
    try:
        server_pid, child_pid = (int(x) for x in launcher.stdout.readline().split())
        launcher.kill()
        launcher.wait()
        deadline = time.monotonic() + 10
        for pid in (server_pid, child_pid):
            while psutil.pid_exists(pid) and psutil.Process(pid).status() != psutil.STATUS_ZOMBIE:
                assert time.monotonic() < deadline, f"pid {pid} outlived its launcher"
                time.sleep(0.05)
    finally:
        if launcher.poll() is None:
            launcher.kill()
