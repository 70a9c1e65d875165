"""Turns run messages into the Rerun recording and the run folder's files.

The monitor process feeds it from Zenoh; `camnet sim` feeds it in process. It
consumes decoded `wire.Message`s, so both modes record through one path, and
it sends the default layout (`camnet.blueprint`) with the recording.

Entities (units and frames in the names; see camnet/blueprint.py):
world/environment        outline of Q on the ground, z = 0 [m; ENU]
world/robots/<id>        camera position [m; ENU]
world/robots/<id>/fov    footprint of the field of view on the ground
world/robots/<id>/cone   edges of the viewing cone, camera to footprint
world/links/<id>         segments from each robot heard in <id>'s last frame
metrics/team/H, metrics/team/n_robots
metrics/robots/grad_norm/<id>, metrics/robots/local_cost/<id>
world/robots/<id>/setpoint   a MAVLink vehicle's position target, and a line to it
metrics/vehicles/heartbeat_age_s/<id>, metrics/vehicles/setpoint_error_m/<id>
vehicles/<id>            a MAVLink vehicle's phase, mode and armed state, on change
mesh/age_s/<observer>/<about>   age of observer's copy of about's state [s]
events                   text log: joins, removals, kills, link changes
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr

from camnet.blueprint import (
    EVENTS,
    MESH_AGE,
    ROBOT_METRICS,
    TEAM_COST,
    VEHICLE_METRICS,
    VEHICLES,
    WORLD,
    default_blueprint,
)
from camnet.config import Config
from camnet.mesh.wire import Message
from camnet.runfolder import RunFiles
from camnet.world_sim.environment import Environment

PALETTE = [
    (230, 25, 75), (60, 180, 75), (0, 130, 200), (245, 130, 48), (145, 30, 180),
    (70, 240, 240), (240, 50, 230), (210, 245, 60), (250, 190, 212), (0, 128, 128),
]
TIMELINE = "sim_time"
STATE_METRICS = ("x_m", "y_m", "z_m", "yaw_rad", "pan_rad", "tilt_rad")  # metrics.csv names per component
Q_OUTLINE = (255, 200, 60)  # amber: apart from every robot colour
H_LINE = (128, 128, 128)  # grey: visible on the light and the dark theme
ROBOT_SERIES = ("grad_norm", "local_cost")
WARN_ACTIONS = ("crashed", "kill", "freeze", "lost", "left", "gone", "cut", "partition")


def robot_color(roster: list[str], robot: str) -> tuple[int, int, int]:
    idx = roster.index(robot) if robot in roster else len(roster)
    return PALETTE[idx % len(PALETTE)]


def recorder_for(cfg: Any, run_dir: Path, rec: rr.RecordingStream) -> Recorder:
    """The recorder of a run's scenario (coverage, tracking or stereo), for
    the monitor of `camnet up` and for `camnet sim` alike."""
    from camnet.stereo_config import StereoConfig
    from camnet.stereo_recorder import StereoRecorder
    from camnet.tracking_config import TrackingConfig
    from camnet.tracking_recorder import TrackingRecorder
    from camnet.world_sim.world import environment_from_config

    if isinstance(cfg, TrackingConfig):
        return TrackingRecorder(cfg, run_dir, rec)
    if isinstance(cfg, StereoConfig):
        return StereoRecorder(cfg, run_dir, rec)
    return Recorder(cfg, environment_from_config(cfg), run_dir, rec)


class Recorder:
    def __init__(self, cfg: Config, env: Environment, run_dir: Path, rec: rr.RecordingStream) -> None:
        self._open(cfg.all_robot_ids, run_dir, rec)
        self.cfg = cfg
        self.model = cfg.camera.model_()
        rec.send_blueprint(default_blueprint(env.bounds), make_active=True, make_default=True)
        rec.log(WORLD, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        rec.log(
            f"{WORLD}/environment",
            rr.LineStrips3D([np.column_stack([r, np.zeros(len(r))]) for r in env.outlines()],
                            colors=[Q_OUTLINE], radii=0.012),
            static=True,
        )
        rec.log(TEAM_COST, rr.SeriesLines(colors=[H_LINE], names=["H"], widths=[2.5]), static=True)
        for rid in self.roster:
            self._style_robot(rid)

    def _open(self, roster: list[str], run_dir: Path, rec: rr.RecordingStream) -> None:
        """What every recorder keeps: the robots' colours (the roster grows as
        robots join, so colours stay put), the run files, the stream."""
        self.roster = roster
        self.rec = rec
        self.files = RunFiles.open(run_dir)
        self.positions: dict[str, np.ndarray] = {}
        self._styled: set[str] = set()
        self._vehicle_state: dict[str, tuple[str, str, bool, bool]] = {}
        self._last_flush = time.monotonic()

    def _style_robot(self, rid: str) -> None:
        color = [robot_color(self.roster, rid)]
        for name in ROBOT_SERIES:
            self.rec.log(f"{ROBOT_METRICS}/{name}/{rid}", rr.SeriesLines(colors=color, names=[rid]), static=True)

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

    def _on_world(self, msg: Message) -> None:
        robots = msg.body["robots"]
        for rid in list(self.positions):
            if rid not in robots:  # left the world: clear its entities
                self.rec.log(f"{WORLD}/robots/{rid}", rr.Clear(recursive=True))
                self.rec.log(f"{WORLD}/links/{rid}", rr.Clear(recursive=True))
                del self.positions[rid]
        for rid, pose in robots.items():
            if rid not in self.roster:  # joined at run time (camnet inject add)
                self.roster.append(rid)
                self._style_robot(rid)
            state = np.asarray(pose)
            p = state[:3]
            self.positions[rid] = p
            for axis, v in zip(STATE_METRICS, state):
                self.files.metric(msg.t_s, "world", f"{axis}/{rid}", float(v))
            color = robot_color(self.roster, rid)
            ring = self.model.footprint(state)
            footprint = np.column_stack([ring, np.zeros(len(ring))])
            corners = footprint[:-1:max(1, (len(footprint) - 1) // 4)][:4]
            base = f"{WORLD}/robots/{rid}"
            self.rec.log(base, rr.Points3D([p], colors=[color], radii=0.05, labels=[rid]))
            self.rec.log(f"{base}/fov", rr.LineStrips3D([footprint], colors=[color], radii=0.008))
            self.rec.log(
                f"{base}/cone",
                rr.LineStrips3D([np.array([p, corner]) for corner in corners], colors=[color], radii=0.003),
            )
        for name, value in msg.body["metrics"].items():
            if isinstance(value, float):
                self.rec.log(f"metrics/team/{name}", rr.Scalars(value))
                self.files.metric(msg.t_s, "world", name, value)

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
                    if name == "age":
                        self._age(msg.src, about, v)
            else:
                self.files.metric(msg.t_s, msg.src, name, value)

    def _on_telemetry(self, msg: Message) -> None:
        rid = msg.src
        values = msg.body["values"]
        self._telemetry_values(msg)
        for name in ROBOT_SERIES:
            if isinstance(values.get(name), float):
                self.rec.log(f"{ROBOT_METRICS}/{name}/{rid}", rr.Scalars(values[name]))
        me = self.positions.get(rid)
        strips = [
            np.array([self.positions[s], me]) for s in msg.body["heard"] if me is not None and s in self.positions
        ]
        self.rec.log(f"{WORLD}/links/{rid}", rr.LineStrips3D(strips, colors=[robot_color(self.roster, rid)],
                                                              radii=0.004))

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
