"""The monitor process: everything on the run's keys -> Rerun and the run folder.

Always saves runs/<run_id>/recording.rrd (a monitor the launcher started
again after the first died: recording.part<N>.rrd, merged into
recording.rrd at the end of the run); with a gRPC port it also serves
the live recording on 127.0.0.1, for the viewers the launcher starts (web, or
native where a display exists). Process joins and leaves
(liveliness) become events.
"""

from __future__ import annotations

import queue
import subprocess
import threading
import time
from pathlib import Path

import rerun as rr
import zenoh

from camnet.mesh import wire
from camnet.runtime.bus import Keys
from camnet.runtime.config import Team
from camnet.runtime.proc import Guard, Inbox, log, subscribe_into, watch_liveliness
from camnet.runtime.scenario import Scenario

NAME = "monitor"
DRAIN_S = 0.5  # how long a stopping monitor keeps drawing what is queued; the rest goes to the files only
# How long it records what is queued at all: within the launcher's grace (launcher.STOP_GRACE_S, 1.5 s) with
# time left to close the files and the recording; what is left then is counted, not recorded
DRAIN_MAX_S = 1.0
BEHIND_ITEMS = 500  # a backlog past this (4 s of a 100-robot team's reports) pauses drawing until down to a tenth


def recording_path(run_dir: Path, part: int = 0) -> Path:
    """The file the `part`th monitor of a run records to (0: the first, the run's own recording.rrd)."""
    return run_dir / ("recording.rrd" if part == 0 else f"recording.part{part}.rrd")


def open_recording(run_id: str, run_dir: Path, *, grpc_port: int | None, part: int = 0) -> rr.RecordingStream:
    """The run's recording: always the file; with `grpc_port` also a gRPC
    server on 127.0.0.1 that the viewers (started by the launcher) read."""
    rec = rr.RecordingStream("camnet", recording_id=run_id)
    sinks: list[rr.sinks.LogSinkLike] = [rr.FileSink(str(recording_path(run_dir, part)))]
    if grpc_port is not None:
        sinks.append(rr.GrpcServerSink(bind_ip="127.0.0.1", port=grpc_port))
        log(NAME, f"serving the live recording on rerun+http://127.0.0.1:{grpc_port}/proxy")
    rec.set_sinks(*sinks)
    return rec


class Monitor:
    """The run's recorder fed from Zenoh: `run()` it in the process that holds the session."""

    def __init__(self, cfg: Team, scenario: Scenario, session: zenoh.Session, run_id: str, run_dir: Path,
                 stop: threading.Event, *, grpc_port: int | None = None, part: int = 0) -> None:
        self.stop = stop
        keys = Keys(run_id)
        self.path = recording_path(run_dir, part)
        self.rec = open_recording(run_id, run_dir, grpc_port=grpc_port, part=part)
        self.recorder = scenario.recorder(cfg, run_dir, self.rec)
        self.run_dir = run_dir
        self.drops = wire.DropCounter()
        self.guard = Guard(NAME, self.drops)
        self.inbox = Inbox(self.drops, limit=200_000)  # it records everything: a burst is kept
        self.subs = [
            subscribe_into(session, keys.world, self.inbox, "world"),
            subscribe_into(session, keys.vehicle, self.inbox, "vehicle"),
            subscribe_into(session, keys.telemetry_all, self.inbox, "telemetry"),
            subscribe_into(session, keys.event, self.inbox, "event"),
            subscribe_into(session, keys.exit_all, self.inbox, "exit"),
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
        msg = wire.decode(data, self.drops, expect="event" if tag == "exit" else tag)
        if msg is None:
            return
        if tag == "exit" and msg.src != key.rsplit("/", 1)[-1]:
            self.drops.count("sender_mismatch")  # an agent speaks for itself only
            return
        if tag == "ctl":  # a request, stamped when the monitor saw it
            b = msg.body
            self.recorder.event(self.now_s, msg.src, b["action"], b["robot"], " ".join(b["args"]))
            return
        self.now_s = max(self.now_s, msg.t_s)
        self.recorder.on_message(msg)

    def step(self, item: tuple[str, str, bytes]) -> None:
        """One message. A monitor behind its messages (on a full machine: 100 robots' reports) pauses
        the drawing until it has caught up, so metrics.csv and events.jsonl keep pace with the run; the
        Rerun log calls are most of its work."""
        backlog = self.inbox.qsize()
        drawing = self.recorder.rec
        if not drawing.paused and backlog > BEHIND_ITEMS:
            drawing.paused = True
            log(NAME, f"{backlog} messages behind the run: recording them to the run folder, not drawing "
                      f"them, until it has caught up")
        elif drawing.paused and backlog < BEHIND_ITEMS // 10 and not self.stop.is_set():
            drawing.paused = False
            log(NAME, f"caught up: drawing again ({drawing.skipped} log calls left out so far)")
        self.guard(self.handle, *item)

    def drain(self) -> int:
        """Stopping: what arrived is recorded, drawn only for DRAIN_S, for DRAIN_MAX_S in all (what is still
        queued then is counted as `unrecorded_at_stop`, so the monitor closes its files before the launcher's
        grace is over). How many messages went to the files only."""
        for sub in self.subs:
            sub.undeclare()
        self.subs = []
        start = time.monotonic()
        deadline = start + DRAIN_S
        undrawn = 0
        while True:
            try:
                item = self.inbox.get_nowait()
            except queue.Empty:
                return undrawn
            if time.monotonic() > start + DRAIN_MAX_S:
                left = self.inbox.qsize() + 1
                self.drops.by_reason["unrecorded_at_stop"] += left
                log(NAME, f"stopping: {left} messages still queued after {DRAIN_MAX_S:.1f} s were not recorded")
                return undrawn
            if time.monotonic() > deadline and not self.recorder.rec.paused:
                self.recorder.rec.paused = True
                log(NAME, f"stopping with {self.inbox.qsize() + 1} messages queued: recording them to the "
                          f"run folder without drawing them")
            undrawn += self.recorder.rec.paused
            self.guard(self.handle, *item)

    def run(self) -> int:
        log(NAME, f"recording to {self.path}")
        try:
            while not self.stop.is_set():
                try:
                    item = self.inbox.get(timeout=0.2)
                except queue.Empty:
                    self.recorder.flush_if_due()
                    continue
                self.step(item)
            undrawn = self.drain()
        finally:
            for sub in self.subs:
                sub.undeclare()
            self.token.undeclare()
            self.recorder.close()
            self.rec.flush()
            skipped = self.recorder.rec.skipped
            log(NAME, f"closed recording ({self.drops.total} bad messages dropped"
                      + (f"; {skipped} log calls not drawn while behind" if skipped else "") + ")")
        if undrawn:
            log(NAME, f"{undrawn} messages of the run's end are in the run folder, not in the recording")
        return 0


def finish_recording(run_dir: Path, parts: int, *, repair: bool) -> str:
    """After the run: the recording parts of monitors started again (1..parts)
    merged into recording.rrd, or (`repair`: the last monitor did not close
    it) the recording rewritten whole, with the footer a killed monitor never
    wrote (`rerun rrd merge`, which reads up to the last complete chunk).
    What was done, or '' when nothing was needed."""
    if parts == 0 and not repair:
        return ""
    from camnet.view import rerun_binary

    paths = [p for p in (recording_path(run_dir, k) for k in range(parts + 1)) if p.exists()]
    if not paths:
        return ""  # the monitor stopped before it opened one: the report says so
    merged = run_dir / "recording.merged.rrd"
    try:
        done = subprocess.run([rerun_binary(), "rrd", "merge", "--continue-on-error", *map(str, paths), "-o",
                               str(merged)], capture_output=True, text=True, timeout=300)
        checked = done.returncode == 0 and merged.exists() and subprocess.run(
            [rerun_binary(), "rrd", "verify", str(merged)], capture_output=True, timeout=300).returncode == 0
    except (OSError, subprocess.TimeoutExpired) as err:
        done, checked = None, False
        why = str(err)
    if not checked:  # the parts stay as they are: nothing recorded is thrown away
        merged.unlink(missing_ok=True)
        why = why if done is None else (done.stderr.strip().splitlines() or ["the merge does not verify"])[-1]
        return f"recording: could not merge {', '.join(p.name for p in paths)} (kept as they are): {why}"
    merged.replace(run_dir / "recording.rrd")
    for p in paths:
        if p.name != "recording.rrd":
            p.unlink()
    return (f"recording: the {len(paths)} parts of its monitors merged into recording.rrd" if len(paths) > 1
            else "recording: rewritten with the footer its monitor did not write")
