"""The run's Zenoh router: a session opened in router mode (no zenohd needed)."""

from __future__ import annotations

import argparse

import zenoh

from camnet.runtime.bus import session_config
from camnet.runtime.proc import log, stop_event


def run(endpoint: str, lease_ms: int) -> int:
    stop = stop_event()
    with zenoh.open(session_config(mode="router", endpoint=endpoint, lease_ms=lease_ms)):
        log("router", f"listening on {endpoint}")
        stop.wait()
    log("router", "stopped")
    return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="camnet router", description="Run a camnet Zenoh router.")
    p.add_argument("--endpoint", default="tcp/127.0.0.1:7447")
    p.add_argument("--lease-ms", type=int, default=1000)
    p.add_argument("--run-id", default="", help="the run it serves (for process listings)")
    a = p.parse_args(argv)
    return run(a.endpoint, a.lease_ms)


if __name__ == "__main__":
    raise SystemExit(main())
