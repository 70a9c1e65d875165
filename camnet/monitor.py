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

from camnet.mesh import wire
from camnet.runtime.bus import Keys
from camnet.runtime.config import Team
from camnet.runtime.proc import Guard, log, subscribe_into, watch_liveliness
from camnet.runtime.scenario import Scenario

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


class Monitor:
    """The run's recorder fed from Zenoh: `run()` it in the process that holds the session."""

    def __init__(self, cfg: Team, scenario: Scenario, session: zenoh.Session, run_id: str, run_dir: Path,
                 stop: threading.Event, *, grpc_port: int | None = None) -> None:
        self.stop = stop
        keys = Keys(run_id)
        self.rec = open_recording(run_id, run_dir, grpc_port=grpc_port)
        self.recorder = scenario.recorder(cfg, run_dir, self.rec)
        self.run_dir = run_dir
        self.drops = wire.DropCounter()
        self.guard = Guard(NAME, self.drops)
        self.inbox: queue.Queue[tuple[str, str, bytes]] = queue.Queue()
        self.subs = [
            subscribe_into(session, keys.world, self.inbox, "world"),
            subscribe_into(session, keys.vehicle, self.inbox, "vehicle"),
            subscribe_into(session, keys.telemetry_all, self.inbox, "telemetry"),
            subscribe_into(session, keys.event, self.inbox, "event"),
            subscribe_into(session, keys.ctl, self.inbox, "ctl"),
            watch_liveliness(session, keys.alive_all, self.inbox),
        ]
        self.token = session.liveliness().declare_token(keys.alive("monitor"))
        self.now_s = 0.0  # the latest world time seen

    def handle(self, tag: str, key: str, data: bytes) -> None:
        if tag == "alive":
            who = "/".join(key.split("/")[3:])
            self.recorder.event(self.now_s, NAME, "joined" if data == b"+" else "gone", who)
            return
        msg = wire.decode(data, self.drops, expect=tag)
        if msg is None:
            return
        if tag == "ctl":  # a request, stamped when the monitor saw it
            b = msg.body
            self.recorder.event(self.now_s, msg.src, b["action"], b["robot"], " ".join(b["args"]))
            return
        self.now_s = max(self.now_s, msg.t_s)
        self.recorder.on_message(msg)

    def run(self) -> int:
        log(NAME, f"recording to {self.run_dir / 'recording.rrd'}")
        try:
            while not self.stop.is_set():
                try:
                    item = self.inbox.get(timeout=0.2)
                except queue.Empty:
                    self.recorder.flush_if_due()
                    continue
                self.guard(self.handle, *item)
            # Stopping: record what already arrived, within a bound.
            deadline = time.monotonic() + DRAIN_S
            while time.monotonic() < deadline:
                try:
                    self.guard(self.handle, *self.inbox.get_nowait())
                except queue.Empty:
                    break
        finally:
            for sub in self.subs:
                sub.undeclare()
            self.token.undeclare()
            self.recorder.close()
            self.rec.flush()
            log(NAME, f"closed recording ({self.drops.total} bad messages dropped)")
        return 0
