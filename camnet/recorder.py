"""Turns run messages into the Rerun recording and the run folder's files.

The monitor process feeds it from Zenoh; `camnet sim` feeds it in process. It
consumes decoded `wire.Message`s, so both modes record through one path.

Entities: world/environment (outline of Q, ground plane z = 0), world/robots/<id>
(camera position [m; world]), world/robots/<id>/fov (footprint on the ground),
world/links/<receiver> (senders heard in the receiver's last frame),
metrics/H, metrics/<id>/grad_norm, mesh/age/<observer>/<about> [s], events.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import rerun as rr

from camnet.config import Config
from camnet.runfolder import RunFiles
from mesh.wire import Message
from world_sim.environment import Environment

PALETTE = [
    (230, 25, 75), (60, 180, 75), (0, 130, 200), (245, 130, 48), (145, 30, 180),
    (70, 240, 240), (240, 50, 230), (210, 245, 60), (250, 190, 212), (0, 128, 128),
]
TIMELINE = "sim_time"


def robot_color(roster: list[str], robot: str) -> tuple[int, int, int]:
    idx = roster.index(robot) if robot in roster else len(roster)
    return PALETTE[idx % len(PALETTE)]


def circle_m(center_xy: np.ndarray, radius_m: float, n: int = 64) -> np.ndarray:
    ang = np.linspace(0.0, 2.0 * math.pi, n + 1)
    return np.column_stack(
        [center_xy[0] + radius_m * np.cos(ang), center_xy[1] + radius_m * np.sin(ang), np.zeros(n + 1)]
    )


class Recorder:
    def __init__(self, cfg: Config, env: Environment, run_dir: Path, rec: rr.RecordingStream) -> None:
        self.cfg = cfg
        self.roster = cfg.roster
        self.rec = rec
        self.files = RunFiles.open(run_dir)
        self.tan_theta = math.tan(math.radians(cfg.camera.half_angle_deg))
        self.positions: dict[str, np.ndarray] = {}
        self._last_flush = time.monotonic()
        rec.log(
            "world/environment",
            rr.LineStrips3D([np.column_stack([r, np.zeros(len(r))]) for r in env.outlines()],
                            colors=[(255, 255, 255)], radii=0.01),
            static=True,
        )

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
                self.rec.log(f"world/robots/{rid}", rr.Clear(recursive=True))
                self.rec.log(f"world/links/{rid}", rr.Clear(recursive=True))
                del self.positions[rid]
        for rid, pose in robots.items():
            p = np.asarray(pose[:3])
            self.positions[rid] = p
            for axis, v in zip("xyz", p):
                self.files.metric(msg.t_s, "world", f"{axis}_m/{rid}", float(v))
            color = robot_color(self.roster, rid)
            self.rec.log(f"world/robots/{rid}", rr.Points3D([p], colors=[color], radii=0.05, labels=[rid]))
            self.rec.log(
                f"world/robots/{rid}/fov",
                rr.LineStrips3D([circle_m(p[:2], p[2] * self.tan_theta)], colors=[color], radii=0.008),
            )
        for name, value in msg.body["metrics"].items():
            if isinstance(value, float):
                self.rec.log(f"metrics/{name}", rr.Scalars(value))
                self.files.metric(msg.t_s, "world", name, value)

    def _on_telemetry(self, msg: Message) -> None:
        rid = msg.src
        values = msg.body["values"]
        for name, value in values.items():
            if isinstance(value, dict):
                for about, v in value.items():
                    self.files.metric(msg.t_s, rid, f"{name}/{about}", v)
                    if name == "age":
                        self.rec.log(f"mesh/age/{rid}/{about}", rr.Scalars(v))
            else:
                self.files.metric(msg.t_s, rid, name, value)
        for name in ("grad_norm", "local_cost"):
            if isinstance(values.get(name), float):
                self.rec.log(f"metrics/{rid}/{name}", rr.Scalars(values[name]))
        me = self.positions.get(rid)
        strips = [
            np.array([self.positions[s], me]) for s in msg.body["heard"] if me is not None and s in self.positions
        ]
        self.rec.log(f"world/links/{rid}", rr.LineStrips3D(strips, colors=[robot_color(self.roster, rid)], radii=0.004))

    def _on_event(self, msg: Message) -> None:
        b = msg.body
        self.files.event(msg.t_s, msg.src, b["action"], b["robot"], b["detail"])
        text = f"[{msg.src}] {b['action']} {b['robot']} {b['detail']}".strip()
        level = "WARN" if b["action"] in ("crashed", "kill", "freeze", "lost") else "INFO"
        self.rec.log("events", rr.TextLog(text, level=level))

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
