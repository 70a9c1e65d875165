"""The monitor behind its messages (issue 16: at 100 robots it fell behind
the world and lost what it had not reached at stop): everything that reached
its inbox is in metrics.csv, read back here with the csv module, whether it
was drawn, recorded while the drawing was paused, or drained at stop. The
monitor runs in this process on a stand-in for the Zenoh session (it only
declares subscribers and a token on it)."""

from __future__ import annotations

import csv
import threading
from pathlib import Path

import pytest

from camnet import monitor as monitor_mod
from camnet import registry
from camnet.mesh import wire
from camnet.registry import load_config


class _Declared:
    def undeclare(self) -> None:
        pass


class _Liveliness:
    def declare_subscriber(self, *args, **kwargs) -> _Declared:
        return _Declared()

    def declare_token(self, *args, **kwargs) -> _Declared:
        return _Declared()


class _Session:
    def declare_subscriber(self, *args, **kwargs) -> _Declared:
        return _Declared()

    def liveliness(self) -> _Liveliness:
        return _Liveliness()


def _monitor(tmp_path: Path) -> monitor_mod.Monitor:
    cfg = load_config("configs/indoor_coverage.toml")
    return monitor_mod.Monitor(cfg, registry.of(cfg), _Session(), "test-run", tmp_path, threading.Event())


def _telemetry(k: int) -> tuple[str, str, bytes]:
    src = f"r{k % 3 + 1}"
    body = wire.encode("telemetry", src, 0.01 * k, values={"probe": float(k), "age": {"r9": 0.5}}, heard=[])
    return ("telemetry", f"camnet/test-run/telemetry/{src}", body)


def _probes(run_dir: Path) -> list[float]:
    with (run_dir / "metrics.csv").open() as fh:
        return sorted(float(r["value"]) for r in csv.DictReader(fh) if r["metric"] == "probe")


@pytest.mark.parametrize("drain_s", [0.5, 0.0])
def test_a_backlog_at_stop_is_all_in_the_run_folder(tmp_path, monkeypatch, drain_s):
    """Stopped with messages queued: each is in metrics.csv; past DRAIN_S (0 here: all of them) they
    go to the files without being drawn."""
    monkeypatch.setattr(monitor_mod, "DRAIN_S", drain_s)
    mon = _monitor(tmp_path)
    for k in range(300):
        mon.inbox.offer(_telemetry(k))
    mon.stop.set()
    assert mon.run() == 0
    assert _probes(tmp_path) == [float(k) for k in range(300)]
    if drain_s == 0.0:
        assert mon.recorder.rec.skipped >= 300  # nothing of it drawn
    assert (tmp_path / "recording.rrd").stat().st_size > 0


def test_far_behind_it_records_without_drawing_then_draws_again(tmp_path):
    """A backlog past BEHIND_ITEMS pauses the drawing; once it is down to a tenth, drawing resumes.
    Every message is recorded either way."""
    mon = _monitor(tmp_path)
    n = monitor_mod.BEHIND_ITEMS + 50
    for k in range(n):
        mon.inbox.offer(_telemetry(k))
    states = []
    while not mon.inbox.empty():
        mon.step(mon.inbox.get_nowait())
        states.append(mon.recorder.rec.paused)
    assert states[0] and not states[-1]  # paused at first, drawing again at the end
    assert 0 < mon.recorder.rec.skipped
    mon.stop.set()
    mon.run()
    assert _probes(tmp_path) == [float(k) for k in range(n)]


def test_a_backlog_past_the_stop_bound_is_counted_and_the_recording_closed(tmp_path, monkeypatch):
    """What is still queued after DRAIN_MAX_S (0 here: all of it) is counted as unrecorded, and the monitor
    closes its files and recording within the launcher's grace instead of being killed mid-way."""
    monkeypatch.setattr(monitor_mod, "DRAIN_MAX_S", 0.0)
    mon = _monitor(tmp_path)
    for k in range(300):
        mon.inbox.offer(_telemetry(k))
    mon.stop.set()
    assert mon.run() == 0
    assert mon.drops.by_reason["unrecorded_at_stop"] == 300
    assert (tmp_path / "recording.rrd").stat().st_size > 0 and (tmp_path / "metrics.csv").exists()


def test_a_paused_drawing_still_clears_what_left():
    """A robot taken out while the monitor is behind must not stay drawn for the rest of the recording."""
    import rerun as rr

    from camnet.runtime.recorder import Drawing

    logged = []
    stream = type("Stream", (), {"log": lambda self, path, *a, **k: logged.append(path)})()
    drawing = Drawing(stream)
    drawing.paused = True
    drawing.log("world/robots/r1", rr.Clear(recursive=True))
    drawing.log("world/robots/r2", rr.Points3D([[0.0, 0.0, 0.0]]))
    drawing.log("world/layout", rr.Points3D([[0.0, 0.0, 0.0]]), static=True)
    assert logged == ["world/robots/r1", "world/layout"] and drawing.skipped == 1
