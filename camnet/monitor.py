"""The monitor process: everything on the run's keys -> Rerun and the run folder.

Always saves runs/<run_id>/recording.rrd; with a gRPC port it also serves
the live recording on 127.0.0.1, for the viewers the launcher starts (web, or
native where a display exists). Process joins and leaves
(liveliness) become events.
"""

from __future__ import annotations

import queue
import threading
import time
from pathlib import Path

import rerun as rr
import zenoh

from camnet.config import Config, load_config
from camnet.mesh import wire
from camnet.proc import (
    Guard,
    log,
    open_client,
    process_parser,
    stop_event,
    subscribe_into,
    watch_liveliness,
)
from camnet.recorder import recorder_for
from camnet.stereo_config import StereoConfig
from camnet.tracking_config import TrackingConfig
from camnet.zenoh_conf import Keys

NAME = "monitor"
DRAIN_S = 0.5  # how long a stopping monitor keeps recording what is queued


def open_recording(run_id: str, run_dir: Path, *, grpc_port: int | None) -> rr.RecordingStream:
    """The run's recording: always the file; with `grpc_port` also a gRPC
    server on 127.0.0.1 that the viewers (started by the launcher) read."""
    rec = rr.RecordingStream("camnet", recording_id=run_id)
    sinks: list[rr.sinks.LogSinkLike] = [rr.FileSink(str(run_dir / "recording.rrd"))]
    if grpc_port is not None:
        sinks.append(rr.GrpcServerSink(bind_ip="127.0.0.1", port=grpc_port))
        log(NAME, f"serving the live recording on rerun+http://127.0.0.1:{grpc_port}/proxy")
    rec.set_sinks(*sinks)
    return rec


def run(
    cfg: Config | TrackingConfig | StereoConfig,
    session: zenoh.Session,
    run_id: str,
    run_dir: Path,
    stop: threading.Event,
    *,
    grpc_port: int | None = None,
) -> int:
    keys = Keys(run_id)
    rec = open_recording(run_id, run_dir, grpc_port=grpc_port)
    recorder = recorder_for(cfg, run_dir, rec)
    drops = wire.DropCounter()
    inbox: queue.Queue[tuple[str, str, bytes]] = queue.Queue()
    subs = [
        subscribe_into(session, keys.world, inbox, "world"),
        subscribe_into(session, keys.vehicle, inbox, "vehicle"),
        subscribe_into(session, keys.telemetry_all, inbox, "telemetry"),
        subscribe_into(session, keys.event, inbox, "event"),
        subscribe_into(session, keys.ctl, inbox, "ctl"),
        watch_liveliness(session, keys.alive_all, inbox),
    ]
    token = session.liveliness().declare_token(keys.alive("monitor"))
    log(NAME, f"recording to {run_dir / 'recording.rrd'}")
    now_s = 0.0
    guard = Guard(NAME, drops)

    def handle(tag: str, key: str, data: bytes) -> None:
        nonlocal now_s
        if tag == "alive":
            who = "/".join(key.split("/")[3:])
            recorder.event(now_s, NAME, "joined" if data == b"+" else "gone", who)
            return
        msg = wire.decode(data, drops, expect=tag)
        if msg is None:
            return
        if tag == "ctl":  # a request, stamped when the monitor saw it
            b = msg.body
            recorder.event(now_s, msg.src, b["action"], b["robot"], " ".join(b["args"]))
            return
        now_s = max(now_s, msg.t_s)
        recorder.on_message(msg)

    try:
        while not stop.is_set():
            try:
                item = inbox.get(timeout=0.2)
            except queue.Empty:
                recorder.flush_if_due()
                continue
            guard(handle, *item)
        # Stopping: record what already arrived, within a bound.
        deadline = time.monotonic() + DRAIN_S
        while time.monotonic() < deadline:
            try:
                guard(handle, *inbox.get_nowait())
            except queue.Empty:
                break
    finally:
        for sub in subs:
            sub.undeclare()
        token.undeclare()
        recorder.close()
        rec.flush()
        log(NAME, f"closed recording ({drops.total} bad messages dropped)")
    return 0


def main(argv: list[str] | None = None) -> int:
    p = process_parser("python -m camnet.monitor")
    p.add_argument("--run-dir", type=Path, required=True)
    p.add_argument("--grpc-port", type=int, default=None)
    a = p.parse_args(argv)
    cfg = load_config(a.config)
    stop = stop_event()
    with open_client(a.endpoint, cfg.zenoh.lease_ms) as session:
        return run(cfg, session, a.run_id, a.run_dir, stop, grpc_port=a.grpc_port)


if __name__ == "__main__":
    raise SystemExit(main())
