"""Reaching a run's router: a client waits for a router that is slow to come
up, and `camnet inject` says plainly when there is no run to reach."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time

import pytest
import zenoh

from camnet.registry import load_config
from camnet.runtime.bus import free_loopback_endpoint, session_config
from camnet.runtime.runfolder import create_run_dir

pytestmark = pytest.mark.integration


def test_a_client_connects_to_a_router_that_comes_up_late():
    """Zenoh's client default is one try; camnet's retries within its timeout."""
    endpoint = free_loopback_endpoint()
    routers: list[zenoh.Session] = []
    starter = threading.Timer(1.0, lambda: routers.append(zenoh.open(session_config(mode="router", endpoint=endpoint))))
    starter.start()
    try:
        t0 = time.monotonic()
        with zenoh.open(session_config(mode="client", endpoint=endpoint, connect_timeout_ms=5000)):
            waited = time.monotonic() - t0
        assert 0.9 < waited < 5.0, waited
    finally:
        starter.join()
        for r in routers:
            r.close()


def test_a_client_gives_up_on_no_router_within_its_timeout():
    t0 = time.monotonic()
    with pytest.raises(zenoh.ZError, match="Unable to connect"):
        zenoh.open(session_config(mode="client", endpoint=free_loopback_endpoint(), connect_timeout_ms=500))
    assert time.monotonic() - t0 < 4.0


def test_inject_rejects_unknown_run(tmp_path):
    out = subprocess.run([sys.executable, "-m", "camnet", "inject", "nope", "kill", "r1",
                          "--runs-dir", str(tmp_path)], capture_output=True, text=True, timeout=20)
    assert out.returncode == 2 and "no run 'nope'" in out.stderr


def test_inject_into_a_finished_run_says_so(tmp_path):
    """A finished run (its launcher wrote how it ended), a stopped one (no
    summary, its launcher gone) and one whose launcher lives but whose router
    is gone: a one-line error each, exit 2, no traceback, no Rust source path."""
    cfg = load_config("configs/indoor_coverage.toml")
    endpoint = free_loopback_endpoint()

    def inject_into(name: str, launcher_pid: int, summary: dict | None) -> str:
        run_dir = create_run_dir(cfg, name, tmp_path)
        (run_dir / "run.json").write_text(json.dumps({"run_id": name, "mode": "up", "endpoint": endpoint,
                                                      "launcher_pid": launcher_pid}))
        if summary is not None:
            (run_dir / "summary.json").write_text(json.dumps(summary))
        out = subprocess.run([sys.executable, "-m", "camnet", "inject", name, "remove", "r1",
                              "--runs-dir", str(tmp_path)], capture_output=True, text=True, timeout=30)
        assert out.returncode == 2 and "Traceback" not in out.stderr, out
        return out.stderr

    done = inject_into("20260101-000000-done", 0, {"ended": {"status": "completed"}, "stages": []})
    assert "run 20260101-000000-done is not running: completed" in done, done
    stopped = inject_into("20260101-000001-stopped", 0, None)
    assert "run 20260101-000001-stopped is not running: stopped" in stopped, stopped
    lost = inject_into("20260101-000002-lost", os.getpid(), None)  # a live launcher pid, no router
    assert f"router at {endpoint} does not answer (has the run ended?" in lost and ".rs:" not in lost, lost
