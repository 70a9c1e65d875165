"""`camnet view RUN_ID`: open a run's recording in Rerun.

The web form runs the Rerun binary itself (not its Python wrapper, which
would leave the binary behind when terminated), bound to 127.0.0.1, hosting
the web viewer over HTTP; the recording is served as a file over HTTP from
this process (127.0.0.1 too), so the viewer loads it as a file, whole, and
does not take it for a live stream (which a gRPC server would make it, with
a "latency" of the recording's age). The native form opens the desktop
viewer on the file where a display exists.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from urllib.parse import quote

from camnet.runtime.bus import free_loopback_port as free_port
from camnet.runtime.runfolder import find_run_dir


def rerun_binary() -> str:
    import rerun_cli

    return str(Path(rerun_cli.__file__).parent / "rerun")


def has_display() -> bool:
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def viewer_url(web_port: int, grpc_port: int) -> str:
    """The web viewer on a live recording (a gRPC server's proxy)."""
    return f"http://127.0.0.1:{web_port}/?url=" + quote(f"rerun+http://127.0.0.1:{grpc_port}/proxy", safe="")


def file_viewer_url(web_port: int, rrd_url: str) -> str:
    """The web viewer on a recording file served over HTTP."""
    return f"http://127.0.0.1:{web_port}/?url=" + quote(rrd_url, safe="")


@contextmanager
def serve_file(path: Path) -> Iterator[str]:
    """`path` over HTTP on 127.0.0.1 (a free port), with the CORS header the
    web viewer (another origin) needs, and nothing else; yields its URL."""
    data_path, name = path, path.name

    class Handler(BaseHTTPRequestHandler):
        def do_GET(self) -> None:  # noqa: N802 (http.server's name)
            if self.path.split("?")[0] != f"/{name}":
                self.send_error(404)
                return
            body = data_path.read_bytes()
            self.send_response(200)
            self.send_header("Content-Type", "application/octet-stream")
            self.send_header("Content-Length", str(len(body)))
            self.send_header("Access-Control-Allow-Origin", "*")
            self.end_headers()
            try:
                self.wfile.write(body)
            except (BrokenPipeError, ConnectionResetError):
                pass  # the browser went away mid-download

        def log_message(self, format: str, *args: object) -> None:  # noqa: A002 (http.server's signature)
            pass

    server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
    server.daemon_threads = True
    thread = threading.Thread(target=server.serve_forever, name="rrd-server", daemon=True)
    thread.start()
    try:
        yield f"http://127.0.0.1:{server.server_address[1]}/{name}"
    finally:
        server.shutdown()
        server.server_close()


def web_viewer_command(source: str, *, web_port: int) -> list[str]:
    """The web viewer on 127.0.0.1:web_port for `source`: a rerun+http://
    URL of a live gRPC server, or an http:// URL of an .rrd file (which the
    viewer then loads itself; no gRPC server is started)."""
    if source.startswith("rerun+http"):
        return [rerun_binary(), "--web-viewer", "--bind", "127.0.0.1", "--web-viewer-port", str(web_port), source]
    return [rerun_binary(), "--serve-web", "--bind", "127.0.0.1", "--web-viewer-port", str(web_port), source]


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
    with serve_file(rrd) as rrd_url:
        file_port = int(rrd_url.split(":")[2].split("/")[0])
        proc = subprocess.Popen(web_viewer_command(rrd_url, web_port=web_port),
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, stdin=subprocess.DEVNULL)
        print(f"camnet: serving {rrd} on 127.0.0.1 only", flush=True)
        print(f"  open {file_viewer_url(web_port, rrd_url)}", flush=True)
        print(f"  from another machine: ssh -N -L {web_port}:127.0.0.1:{web_port} -L {file_port}:127.0.0.1:{file_port} "
              "THIS_HOST, then open the same URL there", flush=True)
        print("  Ctrl-C stops the viewer server", flush=True)
        return _wait_viewer(proc)


def _wait_viewer(proc: subprocess.Popen[bytes]) -> int:
    """Until the viewer server ends (Ctrl-C or SIGTERM stop it); its exit code."""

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
