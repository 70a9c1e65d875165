"""The `camnet up` status line (camnet/status.py), the missed-slot warning
(runtime/pace.py) and the terminal bar the log lines print above
(runtime/proc.py StatusBar), against a model of a terminal (helpers.screen)."""

from __future__ import annotations

import io
import logging

from helpers import screen

from camnet.runtime import proc
from camnet.runtime.pace import MISSED_SHARE, Pace
from camnet.status import Status


def progress(metrics):
    return f"robots {metrics['n_robots']:.0f}   H = {metrics['H']:.3e}"


def test_the_line_reports_world_time_rate_figure_missed_slots_and_vehicles():
    pace = Pace(time_scale=2.0, tick_s=0.1)
    status = Status(60.0, 2.0, progress, pace)
    assert status.line(100.0).startswith("waiting for the world's clock (0 s)")
    status.on_vehicle("r1", "waiting until ready, STABILIZE, disarmed: PreArm: EKF")
    status.on_vehicle("r2", "flying, GUIDED, armed")
    assert status.line(103.0) == "waiting for the world's clock (3 s)  vehicles 1 flying, 1 waiting until ready"
    status.on_vehicle("r1", "flying, GUIDED, armed")
    wall = 104.0
    for k in range(41):  # 4 s of wall at 1.5 world s per wall s: 0.75 of the time scale
        status.on_world(wall + 0.1 * k, 0.15 * k, {"n_robots": 3.0, "H": 4.2e-5})
    pace.slots("r1", 99.0, 1.0)
    pace.slots("r2", 97.0, 3.0)
    line = status.line(wall + 4.0)
    assert line == ("t    6.0 / 60 s  wall 4 s (1.50x of 2x)  robots 3 H = 4.200e-05  slots missed 2.0 %  "
                    "vehicles 2 flying")


def test_missed_slots_above_one_percent_are_warned_about_with_the_slot_length():
    pace = Pace(time_scale=4.0, tick_s=0.1, slot_s=0.12)
    sent = missed = 0.0
    warnings, k = [], 0
    while k <= 250:  # three robots, 10 frames each per wall second
        for rid in ("r1", "r2", "r3"):
            pace.slots(rid, sent, missed)
        warnings += pace.observe(0.1 * k, 0.4 * k, {"n_robots": 3.0})
        k += 1
        missed, sent = (missed + 1, sent) if k % 25 == 0 else (missed, sent + 1)  # every 25th slot missed
    assert len(warnings) == 2, warnings
    assert "(4.0 %)" in warnings[0] and "a slot is 30.0 ms of wall time" in warnings[0]
    assert any("of 750 TDMA slots over the run (4.0 %)" in v for v in pace.verdict()), pace.verdict()


def test_a_team_that_misses_few_slots_is_not_warned_and_a_new_process_keeps_the_old_count():
    pace = Pace(time_scale=1.0, tick_s=0.1)
    pace.slots("r1", 1000.0, 0.5 * MISSED_SHARE * 1000)
    assert pace.verdict() == []
    pace.slots("r1", 10.0, 0.0)  # r1 added again: its new agent counts from zero
    assert pace.slot_totals() == (1015, 5)


class Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_log_lines_print_above_the_bar_and_the_bar_is_redrawn_in_place(monkeypatch):
    monkeypatch.setenv("COLUMNS", "60")
    out = Tty()
    monkeypatch.setattr("sys.stdout", out)
    monkeypatch.setattr("sys.stderr", out)
    bar = proc.StatusBar.open(out)
    assert bar is not None
    try:
        bar.show("t 1.0 / 10 s")
        bar.show("t 2.0 / 10 s")
        proc.say("r3 left (removed)", proc.NOTE)
        proc.log("world", "a warning", logging.WARNING)
        bar.show("t 3.0 / 10 s  " + "x" * 80)  # wider than the terminal: cut, never wrapped
    finally:
        bar.close()
    shown = screen(out.getvalue())
    assert shown[0] == "camnet: r3 left (removed)"
    assert shown[1].endswith("[world] WARNING: a warning")
    assert shown[2] == ""  # the bar, taken down at the end
    assert len(shown) == 3
    assert max(len(piece) for piece in out.getvalue().split("\r")) <= 59 + len("\x1b[2K")


def test_no_bar_in_a_pipe_or_on_a_dumb_terminal(monkeypatch):
    assert proc.StatusBar.open(io.StringIO()) is None
    monkeypatch.setenv("TERM", "dumb")
    assert proc.StatusBar.open(Tty()) is None


def test_an_inbox_past_its_limit_drops_and_counts_but_keeps_liveliness():
    """Issue 21, finding 6: a flood grew an agent from 70 to 184 MiB; its inbox now holds at most `limit`."""
    from camnet.mesh.wire import DropCounter

    drops = DropCounter()
    inbox = proc.Inbox(drops, limit=100)
    for k in range(250):
        inbox.offer(("air", "camnet/x/air/r9", b"junk %d" % k))
    inbox.offer(("alive", "camnet/x/alive/agent/r1/0", b"-"))
    assert inbox.qsize() == 101 and drops.by_reason == {"inbox_full": 150}
    items = [inbox.get_nowait() for _ in range(101)]
    assert items[0][2] == b"junk 0" and items[-1][0] == "alive"  # the first ones kept, in order
