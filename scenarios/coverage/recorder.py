"""The recorder of a coverage run: Q and each camera's field of view in 3-D,
the coverage cost H and each robot's local cost and gradient.

Entities (units and frames in the names; the rest as every recorder's,
`camnet.runtime.recorder`):
world/environment        outline of Q on the ground, z = 0 [m; ENU]
world/robots/<id>        camera position [m; ENU]
world/robots/<id>/fov    footprint of the field of view on the ground
world/robots/<id>/cone   edges of the viewing cone, camera to footprint
world/team, world/team/fov  a team of more than PAIR_MAPS_MAX_ROBOTS (mesh.node): every camera and footprint
                         in one entity each, instead of the three above for each robot
metrics/team/H, metrics/team/n_robots
metrics/robots/grad_norm/<id>, metrics/robots/local_cost/<id>
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from camnet.mesh.wire import Message
from camnet.runtime.blueprint import VEHICLE_METRICS, VEHICLES, WORLD, layout, series
from camnet.runtime.recorder import STATE_METRICS, Recorder, robot_color
from camnet.scenarios.coverage.config import CoverageConfig

TEAM_COST = "metrics/team/H"  # coverage cost (6) at the true states
ROBOT_METRICS = "metrics/robots"  # metrics/robots/<name>/<id>
ROBOT_SERIES = ("grad_norm", "local_cost")
Q_OUTLINE = (255, 200, 60)  # amber: apart from every robot colour
H_LINE = (128, 128, 128)  # grey: visible on the light and the dark theme


def coverage_blueprint(bounds_m: tuple[float, float, float, float]) -> rrb.Blueprint:
    """`bounds_m` = (xmin, ymin, xmax, ymax) of Q: the 3-D view starts looking
    at Q from the south-west and above, all of it in view. Right: H, then
    per-robot metrics and, for MAVLink vehicles, link health, setpoint error
    and mode / armed state (tabs)."""
    xmin, ymin, xmax, ymax = bounds_m
    cx, cy, size = (xmin + xmax) / 2, (ymin + ymax) / 2, max(xmax - xmin, ymax - ymin)
    eye = rrb.EyeControls3D(
        kind=rrb.Eye3DKind.Orbital,
        position=[cx - 0.35 * size, cy - 1.1 * size, 1.0 * size],
        look_target=[cx, cy, 0.3],
        eye_up=[0.0, 0.0, 1.0],
    )
    return layout(
        rrb.Spatial3DView(name="World (ENU, m)", origin=WORLD, eye_controls=eye),
        [series("Coverage cost H (6)", TEAM_COST),
         rrb.Tabs(
             series("Local cost over own FoV", f"{ROBOT_METRICS}/local_cost"),
             series("|dH/dp| per robot", f"{ROBOT_METRICS}/grad_norm"),
             series("Vehicle: setpoint - position [m]", f"{VEHICLE_METRICS}/setpoint_error_m"),
             series("Vehicle: heartbeat age [s]", f"{VEHICLE_METRICS}/heartbeat_age_s"),
             rrb.TextLogView(name="Vehicles: mode, armed, phase", origin=VEHICLES),
         )],
        [2, 2, 2, 2],
    )


class CoverageRecorder(Recorder):
    def __init__(self, cfg: CoverageConfig, run_dir: Path, rec: rr.RecordingStream) -> None:
        super().__init__(cfg.all_robot_ids, run_dir, rec)
        env = cfg.environment()
        self.model = cfg.camera.model_()
        rec.send_blueprint(coverage_blueprint(env.bounds), make_active=True, make_default=True)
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

    def _style_robot(self, rid: str) -> None:
        color = [robot_color(self.roster, rid)]
        for name in ROBOT_SERIES:
            self.rec.log(f"{ROBOT_METRICS}/{name}/{rid}", rr.SeriesLines(colors=color, names=[rid]), static=True)

    def _on_world(self, msg: Message) -> None:
        robots = msg.body["robots"]
        for rid in list(self.positions):
            if rid not in robots:  # left the world: clear its entities
                self.rec.log(f"{WORLD}/robots/{rid}", rr.Clear(recursive=True))
                self.rec.log(f"{WORLD}/links/{rid}", rr.Clear(recursive=True))
                del self.positions[rid]
        team: list[tuple[str, np.ndarray, np.ndarray, list[int]]] = []  # a large team's, drawn at once below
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
            if self.large:
                ring = self.model.footprint(state, n=24)
                team.append((rid, p, np.column_stack([ring, np.zeros(len(ring))]), color))
                continue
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
        if team:  # one entity for the whole team, not three for each robot (each log is a conversion)
            colors = [c for _, _, _, c in team]
            self.rec.log(f"{WORLD}/team", rr.Points3D([p for _, p, _, _ in team], colors=colors, radii=0.05,
                                                      labels=[rid for rid, _, _, _ in team]))
            self.rec.log(f"{WORLD}/team/fov", rr.LineStrips3D([f for _, _, f, _ in team], colors=colors, radii=0.008))
        for name, value in msg.body["metrics"].items():
            if isinstance(value, float):
                self.rec.log(f"metrics/team/{name}", rr.Scalars(value))
                self.files.metric(msg.t_s, "world", name, value)

    def _on_telemetry(self, msg: Message) -> None:
        values = msg.body["values"]
        self._telemetry_values(msg)
        for name in ROBOT_SERIES:
            if isinstance(values.get(name), float):
                self.rec.log(f"{ROBOT_METRICS}/{name}/{msg.src}", rr.Scalars(values[name]))
        self._links(msg, radius=0.004)
