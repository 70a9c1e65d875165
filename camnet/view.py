"""`camnet view RUN_ID`: open a run's recording in Rerun.

The web form runs the Rerun binary itself (not its Python wrapper, which
would leave the binary behind when terminated), bound to 127.0.0.1: a web
viewer over HTTP and a gRPC server that serves the recording to it. The
native form opens the desktop viewer where a display exists.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path
from urllib.parse import quote

from camnet.runtime.bus import endpoint_host_port, free_loopback_endpoint
from camnet.runtime.runfolder import find_run_dir


def rerun_binary() -> str:
    import rerun_cli

    return str(Path(rerun_cli.__file__).parent / "rerun")


def has_display() -> bool:
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def free_port() -> int:
    return endpoint_host_port(free_loopback_endpoint())[1]


def viewer_url(web_port: int, grpc_port: int) -> str:
    return f"http://127.0.0.1:{web_port}/?url=" + quote(f"rerun+http://127.0.0.1:{grpc_port}/proxy", safe="")


def web_viewer_command(source: str, *, web_port: int, grpc_port: int | None = None) -> list[str]:
    """Serve `source` (an .rrd path, or a rerun+http:// URL of a live gRPC
    server) to the web viewer on 127.0.0.1:web_port."""
    if source.startswith("rerun+http"):
        return [rerun_binary(), "--web-viewer", "--bind", "127.0.0.1", "--web-viewer-port", str(web_port), source]
    assert grpc_port is not None
    return [rerun_binary(), "--serve-web", "--bind", "127.0.0.1", "--web-viewer-port", str(web_port),
            "--port", str(grpc_port), source]


def native_viewer_command(source: str) -> list[str]:
    """The desktop viewer on `source`. Left alone it would also host a gRPC
    server on 0.0.0.0:9876; bind that to loopback on a free port."""
    return [rerun_binary(), "--bind", "127.0.0.1", "--port", str(free_port()), source]


def view(run_id: str, *, runs_root: Path, web: bool, web_port: int | None) -> int:
    run_dir = find_run_dir(run_id, runs_root)
    rrd = run_dir / "recording.rrd"
    if not rrd.exists() or rrd.stat().st_size == 0:
        raise FileNotFoundError(f"run {run_id} has no recording ({rrd} is missing or empty)")
    if not web and has_display():
        return subprocess.call(native_viewer_command(str(rrd)))
    if not web:
        print("camnet: no display here (DISPLAY is unset): serving the web viewer instead", file=sys.stderr)
    web_port = web_port or free_port()
    grpc_port = free_port()
    proc = subprocess.Popen(web_viewer_command(str(rrd), web_port=web_port, grpc_port=grpc_port),
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, stdin=subprocess.DEVNULL)
    print(f"camnet: serving {rrd} on 127.0.0.1 only", flush=True)
    print(f"  open {viewer_url(web_port, grpc_port)}", flush=True)
    print(f"  from another machine: ssh -N -L {web_port}:127.0.0.1:{web_port} -L {grpc_port}:127.0.0.1:{grpc_port} "
          "THIS_HOST, then open the same URL there", flush=True)
    print("  Ctrl-C stops the viewer server", flush=True)

    def stop(signum: int, frame: object) -> None:
        proc.terminate()

    signal.signal(signal.SIGTERM, stop)
    try:
        rc = proc.wait()
    except KeyboardInterrupt:
        proc.terminate()
        rc = 0
    finally:
        try:
            proc.wait(timeout=3)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    return 0 if rc in (0, -signal.SIGTERM) else rc
