"""Turns run messages into the Rerun recording and the run folder's files:
what every scenario's recorder shares.

The monitor process feeds a recorder from Zenoh; `camnet sim` feeds it in
process. It consumes decoded `wire.Message`s, so both modes record through
one path. A scenario's recorder (`Scenario.recorder`) derives from
`Recorder`: it sends its layout and static entities and draws its `world`
messages; this class handles the rest.

Entities (units and frames in the names; see camnet/runtime/blueprint.py):
world/links/<id>                 segments from each robot heard in <id>'s last frame
world/robots/<id>/setpoint       a MAVLink vehicle's position target, and a line to it
metrics/vehicles/heartbeat_age_s/<id>, metrics/vehicles/setpoint_error_m/<id>, .../battery_pct/<id>
vehicles/<id>                    a MAVLink vehicle's phase, mode and armed state, on change
mesh/age_s/<observer>/<about>    age of observer's copy of about's state [s] (a team of more than
                                 PAIR_MAPS_MAX_ROBOTS: mesh/age_s/<observer>/oldest, its oldest)
events                           text log: joins, removals, kills, link changes
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import rerun as rr

from camnet.mesh.node import PAIR_MAPS_MAX_ROBOTS
from camnet.mesh.wire import Message
from camnet.runtime.blueprint import EVENTS, MESH_AGE, VEHICLE_METRICS, VEHICLES, WORLD
from camnet.runtime.palette import LANDMARK_RGB, PALETTE, STATE_METRICS, TARGET_RGB, robot_color  # noqa: F401
from camnet.runtime.runfolder import RunFiles

TIMELINE = "sim_time"
TRAIL = 150  # positions kept in a moving target's path
WARN_ACTIONS = ("crashed", "kill", "freeze", "lost", "left", "gone", "cut", "partition")


class Drawing:
    """A recording stream whose drawing can be paused: while `paused`, a
    non-static `log` is skipped and counted in `skipped` (what a recorder
    behind its messages leaves out so the run folder's files stay complete);
    static entities (layout, styles), clears (a robot taken out) and
    everything else pass through."""

    def __init__(self, rec: rr.RecordingStream) -> None:
        self.stream = rec
        self.paused = False
        self.skipped = 0

    def log(self, path: str, *args: object, static: bool = False, **kwargs: object) -> None:
        if self.paused and not static and not (args and isinstance(args[0], rr.Clear)):  # a removal stays
            self.skipped += 1
            return
        self.stream.log(path, *args, static=static, **kwargs)  # type: ignore[arg-type]

    def __getattr__(self, name: str) -> object:
        return getattr(self.stream, name)


class Recorder:
    """The run folder and the recording of one run, fed message by message."""

    def __init__(self, roster: list[str], run_dir: Path, rec: rr.RecordingStream) -> None:
        """What every recorder keeps: the robots' colours (the roster grows as
        robots join, so colours stay put), the run files, the stream. A
        scenario's recorder then sends its layout and its static entities."""
        self.roster = roster
        self.rec = Drawing(rec)  # type: ignore[assignment]  (a stream, with drawing that can pause)
        self.files = RunFiles.open(run_dir)
        self.positions: dict[str, np.ndarray] = {}
        self._styled: set[str] = set()
        self._vehicle_state: dict[str, tuple[str, str, bool, bool]] = {}
        self._last_flush = time.monotonic()

    def _style_robot(self, rid: str) -> None:
        """Series styles in the robot's colour (for the robots that join, too)."""

    @property
    def large(self) -> bool:
        """A team past PAIR_MAPS_MAX_ROBOTS: its mesh ages are drawn as each robot's oldest, not n x n lines
        (metrics.csv keeps them all)."""
        return len(self.roster) > PAIR_MAPS_MAX_ROBOTS

    def on_message(self, msg: Message) -> None:
        self.rec.set_time(TIMELINE, duration=msg.t_s)
        handler = getattr(self, f"_on_{msg.kind}", None)
        if handler is not None:
            handler(msg)
        self.flush_if_due()

    def flush_if_due(self) -> None:
        """Flush at least every second while the run goes."""
        if time.monotonic() - self._last_flush > 1.0:
            self.flush()

    def _on_vehicle(self, msg: Message) -> None:
        """MAVLink vehicles: link health, setpoint against position, mode and armed state."""
        for rid, v in msg.body["vehicles"].items():
            color = robot_color(self.roster, rid)
            age = v["hb_age_s"]
            if age >= 0:
                self.rec.log(f"{VEHICLE_METRICS}/heartbeat_age_s/{rid}", rr.Scalars(age))
                self.files.metric(msg.t_s, rid, "vehicle_heartbeat_age_s", age)
            self.files.metric(msg.t_s, rid, "vehicle_armed", float(v["armed"]))
            if v["battery_pct"] >= 0:
                self.rec.log(f"{VEHICLE_METRICS}/battery_pct/{rid}", rr.Scalars(v["battery_pct"]))
                self.files.metric(msg.t_s, rid, "vehicle_battery_pct", v["battery_pct"])
            if len(v["position"]) == 3 and len(v["setpoint"]) == 3:
                p, sp = np.asarray(v["position"]), np.asarray(v["setpoint"])
                err = float(np.linalg.norm(sp - p))
                self.rec.log(f"{VEHICLE_METRICS}/setpoint_error_m/{rid}", rr.Scalars(err))
                self.files.metric(msg.t_s, rid, "vehicle_setpoint_error_m", err)
                self.rec.log(f"{WORLD}/robots/{rid}/setpoint", rr.Points3D([sp], colors=[color], radii=0.025))
                self.rec.log(f"{WORLD}/robots/{rid}/setpoint_line",
                             rr.LineStrips3D([np.array([p, sp])], colors=[color], radii=0.004))
            state = (v["phase"], v["mode"], v["armed"], v["sensors_healthy"])
            if self._vehicle_state.get(rid) != state:
                self._vehicle_state[rid] = state
                text = (f"{rid}: {v['phase']}, {v['mode']}, {'ARMED' if v['armed'] else 'disarmed'}"
                        + ("" if v["sensors_healthy"] else ", SENSORS UNHEALTHY"))
                level = "WARN" if v["phase"] in ("lost", "failed") else "INFO"
                self.rec.log(f"{VEHICLES}/{rid}", rr.TextLog(text + (f" ({v['error']})" if v["error"] else ""),
                                                              level=level))

    def _telemetry_values(self, msg: Message) -> None:
        """A robot's telemetry into metrics.csv (nested maps as name/about),
        its mesh ages into the recording."""
        for name, value in msg.body["values"].items():
            if isinstance(value, dict):
                for about, v in value.items():
                    self.files.metric(msg.t_s, msg.src, f"{name}/{about}", v)
                    if name == "age" and not self.large:
                        self._age(msg.src, about, v)
            else:
                self.files.metric(msg.t_s, msg.src, name, value)
                if name == "age_max" and self.large:
                    self.rec.log(f"{MESH_AGE}/{msg.src}/oldest", rr.Scalars(value))

    def _links(self, msg: Message, radius: float) -> None:
        """Segments from each robot this one heard in its last frame (not drawn for a large team: n x n
        segments a second, most of the monitor's work at 100 robots, and no picture; metrics.csv has who
        heard whom as frames_heard)."""
        if self.large:
            return
        rid = msg.src
        me = self.positions.get(rid)
        strips = [np.array([self.positions[s], me]) for s in msg.body["heard"]
                  if me is not None and s in self.positions]
        self.rec.log(f"{WORLD}/links/{rid}", rr.LineStrips3D(strips, colors=[robot_color(self.roster, rid)],
                                                              radii=radius))

    def _on_telemetry(self, msg: Message) -> None:
        self._telemetry_values(msg)
        self._links(msg, radius=0.004)

    def _age(self, observer: str, about: str, age_s: float) -> None:
        """One line per (observer, about), in the colour of the robot whose
        state is ageing."""
        path = f"{MESH_AGE}/{observer}/{about}"
        if path not in self._styled:
            self._styled.add(path)
            self.rec.log(path, rr.SeriesLines(colors=[robot_color(self.roster, about)],
                                              names=[f"{about} held by {observer}"]), static=True)
        self.rec.log(path, rr.Scalars(age_s))

    def _on_event(self, msg: Message) -> None:
        b = msg.body
        self.files.event(msg.t_s, msg.src, b["action"], b["robot"], b["detail"])
        text = f"[{msg.src}] {b['action']} {b['robot']} {b['detail']}".strip()
        level = "WARN" if b["action"] in WARN_ACTIONS else "INFO"
        self.rec.log(EVENTS, rr.TextLog(text, level=level))

    def event(self, t_s: float, source: str, action: str, robot: str = "", detail: str = "") -> None:
        """Record an event that did not come over the wire (the recorder's own host)."""
        self.on_message(Message("event", source, t_s, {"action": action, "robot": robot, "detail": detail}))

    def flush(self) -> None:
        self.files.flush()
        self.rec.flush()
        self._last_flush = time.monotonic()

    def close(self) -> None:
        self.flush()
        self.files.close()
