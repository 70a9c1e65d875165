"""The run's Zenoh router: a session opened in router mode (no zenohd needed);
for a secured run (`--secrets DIR`), it admits only the users of
DIR/users.txt and applies DIR/acl.json, and with DIR/router.key listens
with TLS (runtime/security.py)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import zenoh

from camnet.runtime.bus import session_config
from camnet.runtime.proc import log, stop_event
from camnet.runtime.security import folder_credentials


def run(endpoint: str, lease_ms: int, secrets: Path | None = None) -> int:
    stop = stop_event()
    secured = {}
    if secrets is not None:
        secured = {"auth": folder_credentials(secrets, "router"),
                   "users_file": str(secrets / "users.txt"), "acl": json.loads((secrets / "acl.json").read_text())}
        if (secrets / "router.key").exists():
            secured["tls_listen"] = (str(secrets / "router.key"), str(secrets / "router.pem"))
    with zenoh.open(session_config(mode="router", endpoint=endpoint, lease_ms=lease_ms, **secured)):
        log("router", f"listening on {endpoint}" + (" (secured: credentials and an access-control list"
                                                    + (", TLS" if "tls_listen" in secured else "") + ")"
                                                    if secured else ""))
        stop.wait()
    log("router", "stopped")
    return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="camnet router", description="Run a camnet Zenoh router.")
    p.add_argument("--endpoint", default="tcp/127.0.0.1:7447")
    p.add_argument("--lease-ms", type=int, default=1000)
    p.add_argument("--run-id", default="", help="the run it serves (for process listings)")
    p.add_argument("--secrets", type=Path, default=None, help="a secured run's secrets folder")
    a = p.parse_args(argv)
    return run(a.endpoint, a.lease_ms, a.secrets)


if __name__ == "__main__":
    raise SystemExit(main())
