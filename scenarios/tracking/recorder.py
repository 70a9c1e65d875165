"""The recorder of a tracking run (`scenario = "tracking"`): the same run
folder and event, telemetry and mesh-age handling as the coverage
`Recorder`, with the tracking world drawn instead of Q and camera footprints.

Entities (ENU, metres, z = 0 the ground):
world/landmarks               the known landmarks (static)
world/targets/<id>            the target's true position, and its recent path
world/robots/<id>             a tracker's true position; /fov its sector FoV
world/estimates/<robot>/<id>  that robot's estimate of the target, 2-sigma ellipse
metrics/tracking/team_beta_pct        percentage of steps any tracker measured the target
metrics/tracking/beta_pct/<id>        the same per tracker
metrics/tracking/detected/<id>        1 when the tracker measured the target this step
metrics/tracking/error_m/<id>         target position error of the tracker's estimate [m]
metrics/tracking/p_detect/<id>        P_d (24) at the tracker's estimate, for its next step
mesh/age_s/<observer>/<about>, events   as in coverage runs
"""

from __future__ import annotations

from collections import deque
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from camnet.mesh.wire import Message
from camnet.runtime.blueprint import WORLD, layout, series
from camnet.runtime.recorder import LANDMARK_RGB, STATE_METRICS, TARGET_RGB, TRAIL, Recorder, robot_color
from camnet.scenarios.tracking.config import TrackingConfig

TRACKING = "metrics/tracking"


def sector_outline(q: np.ndarray, alpha: float, gamma: float, n: int = 24) -> np.ndarray:
    """The sector FoV's outline on the ground (z = 0) at pose q = (x, y, theta)."""
    a = np.linspace(q[2] - alpha / 2, q[2] + alpha / 2, n)
    arc = np.column_stack([q[0] + gamma * np.cos(a), q[1] + gamma * np.sin(a), np.zeros(n)])
    apex = np.array([[q[0], q[1], 0.0]])
    return np.vstack([apex, arc, apex])


def ellipse(mean: np.ndarray, cov: np.ndarray, color: tuple[int, int, int]) -> rr.Ellipsoids3D:
    """The 2-sigma ellipse of a 2-D Gaussian, flat on the ground."""
    w, v = np.linalg.eigh(cov)
    angle = float(np.arctan2(v[1, 1], v[0, 1]))
    return rr.Ellipsoids3D(centers=[[mean[0], mean[1], 0.0]],
                           half_sizes=[[2 * np.sqrt(max(w[0], 0.0)), 2 * np.sqrt(max(w[1], 0.0)), 0.01]],
                           rotation_axis_angles=[rr.RotationAxisAngle(axis=[0, 0, 1], radians=angle - np.pi / 2)],
                           colors=[color], fill_mode=rr.components.FillMode.MajorWireframe)


def tracking_blueprint(center: tuple[float, float], size_m: float) -> rrb.Blueprint:
    cx, cy = center
    eye = rrb.EyeControls3D(kind=rrb.Eye3DKind.Orbital, position=[cx - 0.2 * size_m, cy - 1.2 * size_m, 1.0 * size_m],
                            look_target=[cx, cy, 0.0], eye_up=[0.0, 0.0, 1.0])
    return layout(
        rrb.Spatial3DView(name="World (ENU, m): target, trackers with their FoV, 2-sigma estimates",
                          origin=WORLD, eye_controls=eye),
        [series("Detection percentage beta [%]", f"{TRACKING}/beta_pct"),
         rrb.Tabs(
             series("Target position error [m]", f"{TRACKING}/error_m"),
             series("P_d at the next step", f"{TRACKING}/p_detect"),
             series("Target measured (1) or not (0)", f"{TRACKING}/detected"),
         )],
        [2, 2, 2, 2],
    )


class TrackingRecorder(Recorder):
    def __init__(self, cfg: TrackingConfig, run_dir: Path, rec: rr.RecordingStream) -> None:  # noqa: D107
        super().__init__(cfg.all_robot_ids, run_dir, rec)
        self.tcfg = cfg
        self.alpha, self.gamma = cfg.tracking.alpha, cfg.tracking.gamma
        self.trails: dict[str, deque[tuple[float, float]]] = {}
        starts = np.array([r.start[:2] for r in cfg.robots] + [cfg.tracking.target_start[:2]])
        size = max(8.0, 2 * cfg.tracking.gamma + float(np.ptp(starts, axis=0).max()))
        rec.send_blueprint(tracking_blueprint(tuple(starts.mean(axis=0)), size), make_active=True,
                           make_default=True)
        rec.log(WORLD, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        lm = cfg.params().landmarks()
        rec.log(f"{WORLD}/landmarks", rr.Points3D(np.column_stack([lm, np.zeros(len(lm))]), radii=0.08,
                                                   colors=[LANDMARK_RGB]), static=True)
        h = cfg.tracking.half_width
        rec.log(f"{WORLD}/workspace", rr.LineStrips3D([[[-h, -h, 0], [h, -h, 0], [h, h, 0], [-h, h, 0], [-h, -h, 0]]],
                                                       colors=[LANDMARK_RGB], radii=0.05), static=True)
        rec.log(f"{TRACKING}/beta_pct/team", rr.SeriesLines(colors=[TARGET_RGB], names=["team"], widths=[2.5]),
                static=True)
        for rid in self.roster:
            self._style_robot(rid)

    def _style_robot(self, rid: str) -> None:
        color = [robot_color(self.roster, rid)]
        for name in ("beta_pct", "error_m", "p_detect", "detected"):
            self.rec.log(f"{TRACKING}/{name}/{rid}", rr.SeriesLines(colors=color, names=[rid]), static=True)

    def _on_world(self, msg: Message) -> None:
        robots, metrics = msg.body["robots"], msg.body["metrics"]
        for rid in list(self.positions):
            if rid not in robots:
                self.rec.log(f"{WORLD}/robots/{rid}", rr.Clear(recursive=True))
                self.rec.log(f"{WORLD}/estimates/{rid}", rr.Clear(recursive=True))
                del self.positions[rid]
        for rid, pose in robots.items():
            q = np.array([pose[0], pose[1], pose[3]])
            self.positions[rid] = np.array([pose[0], pose[1], 0.0])
            for axis, v in zip(STATE_METRICS, pose):
                self.files.metric(msg.t_s, "world", f"{axis}/{rid}", float(v))
            color = robot_color(self.roster, rid)
            seen = metrics.get("detected", {}).get(rid, 0.0) > 0.5
            base = f"{WORLD}/robots/{rid}"
            self.rec.log(base, rr.Points3D([self.positions[rid]], colors=[color], radii=0.15, labels=[rid]))
            self.rec.log(f"{base}/fov", rr.LineStrips3D([sector_outline(q, self.alpha, self.gamma)], colors=[color],
                                                        radii=0.04 if seen else 0.015))
        for tid, x in msg.body["targets"].items():
            trail = self.trails.setdefault(tid, deque(maxlen=TRAIL))
            trail.append((x[0], x[1]))
            self.files.metric(msg.t_s, "world", f"target_x_m/{tid}", x[0])
            self.files.metric(msg.t_s, "world", f"target_y_m/{tid}", x[1])
            self.rec.log(f"{WORLD}/targets/{tid}", rr.Points3D([[x[0], x[1], 0.0]], radii=0.2, colors=[TARGET_RGB],
                                                              labels=[tid]))
            self.rec.log(f"{WORLD}/targets/{tid}/path",
                         rr.LineStrips3D([np.column_stack([np.array(trail), np.zeros(len(trail))])],
                                         colors=[TARGET_RGB], radii=0.02))
        for name, value in metrics.items():
            if isinstance(value, dict):
                for rid, v in value.items():
                    self.files.metric(msg.t_s, "world", f"{name}/{rid}", v)
                    if name in ("detected", "beta_pct", "error_m"):
                        self.rec.log(f"{TRACKING}/{name}/{rid}", rr.Scalars(v))
            else:
                self.files.metric(msg.t_s, "world", name, value)
                if name == "team_beta_pct":
                    self.rec.log(f"{TRACKING}/beta_pct/team", rr.Scalars(value))

    def _on_telemetry(self, msg: Message) -> None:
        rid, values = msg.src, msg.body["values"]
        self._telemetry_values(msg)
        if isinstance(values.get("p_detect"), float):
            self.rec.log(f"{TRACKING}/p_detect/{rid}", rr.Scalars(values["p_detect"]))
        est = values.get("estimate")
        if isinstance(est, dict) and all(k in est for k in ("x", "y", "pxx", "pxy", "pyy")):
            cov = np.array([[est["pxx"], est["pxy"]], [est["pxy"], est["pyy"]]])
            self.rec.log(f"{WORLD}/estimates/{rid}/t1", ellipse(np.array([est["x"], est["y"]]), cov,
                                                                 robot_color(self.roster, rid)))
        self._links(msg, radius=0.02)
