"""The recorder of a stereo run (`scenario = "stereo"`): the same run folder
and event, telemetry and mesh-age handling as the coverage `Recorder`, with
the targets, the cameras' views and their estimates drawn in 3-D.

Entities (world frame, z up; lengths in the scenario's unit, b or m):
world/targets/<id>              a target's true position (and its recent path if it moves)
world/robots/<id>               a camera's position; /view the pyramid of its view S, to the
                                targets' distance, drawn thicker while it sees every target
world/estimates/<robot>/<id>    that camera's own estimate of the target, 2-sigma ellipsoid
metrics/stereo/own_error/<id>   log10 of the mean localization error of the camera's own estimates
metrics/stereo/team_error/<id>  the same of its team estimates (the teammates' fused by CI)
metrics/stereo/own_trace/<id>, metrics/stereo/team_trace/<id>   log10 of the mean covariance trace
                                (the viewer's series have no log scale; metrics.csv has the values)
metrics/stereo/own_nees/<id>    mean NEES of the own estimates (3 when consistent)
metrics/stereo/seen/<id>        targets in the camera's view at the image
mesh/age_s/<observer>/<about>, events   as in coverage runs
"""

from __future__ import annotations

from collections import deque
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
from scipy.spatial.transform import Rotation

from camnet.mesh.wire import Message
from camnet.runtime.blueprint import WORLD, layout, series
from camnet.runtime.recorder import LANDMARK_RGB, STATE_METRICS, TARGET_RGB, TRAIL, Recorder, robot_color
from camnet.scenarios.stereo.config import StereoConfig
from camnet.scenarios.stereo.messages import ESTIMATE_NAMES

STEREO = "metrics/stereo"
SERIES = ("own_error", "team_error", "own_trace", "team_trace", "own_nees", "seen")
LOG10 = ("own_error", "team_error", "own_trace", "team_trace")  # drawn as log10: they fall by decades


def view_pyramid(r: np.ndarray, R: np.ndarray, b: float, f: float, w: float, depth: float) -> list[np.ndarray]:
    """The edges of S (§V-A) from its apex to `depth` along the optical axis, in the world."""
    z0, z1 = b * f / w, max(depth, 1.01 * b * f / w)
    corners = []
    for z in (z0, z1):
        hx, hy = (w * z - b * f) / (2 * f), w * z / (2 * f)
        corners.append([R @ np.array([sx * hx, sy * hy, z]) + r for sx, sy in ((1, 1), (-1, 1), (-1, -1), (1, -1))])
    near, far = corners
    return [np.array([*far, far[0]]), *[np.array([r, c]) for c in far]] + [np.array([*near, near[0]])]


def ellipsoid(mean: np.ndarray, cov: np.ndarray, color: tuple[int, int, int]) -> rr.Ellipsoids3D:
    """The 2-sigma ellipsoid of a 3-D Gaussian."""
    w, v = np.linalg.eigh(0.5 * (cov + cov.T))
    if np.linalg.det(v) < 0:
        v[:, 0] = -v[:, 0]
    q = Rotation.from_matrix(v).as_quat()  # x, y, z, w
    return rr.Ellipsoids3D(centers=[mean], half_sizes=[2 * np.sqrt(np.maximum(w, 0.0))],
                           quaternions=[rr.Quaternion(xyzw=q)], colors=[color],
                           fill_mode=rr.components.FillMode.MajorWireframe)


def stereo_blueprint(eye_at: np.ndarray, look_at: np.ndarray) -> rrb.Blueprint:
    eye = rrb.EyeControls3D(kind=rrb.Eye3DKind.Orbital, position=[float(v) for v in eye_at],
                            look_target=[float(v) for v in look_at], eye_up=[0.0, 0.0, 1.0])
    return layout(
        rrb.Spatial3DView(name="World (z up): targets, cameras with their view S, 2-sigma estimates",
                          origin=WORLD, eye_controls=eye),
        [rrb.Tabs(series("log10 mean localization error, own", f"{STEREO}/own_error"),
                  series("log10 mean localization error, team (CI)", f"{STEREO}/team_error")),
         rrb.Tabs(series("log10 mean covariance trace, own", f"{STEREO}/own_trace"),
                  series("log10 mean covariance trace, team", f"{STEREO}/team_trace"),
                  series("Mean NEES, own (3 if consistent)", f"{STEREO}/own_nees")),
         series("Targets in view", f"{STEREO}/seen")],
        [2, 2, 1, 1, 2],
    )


class StereoRecorder(Recorder):
    def __init__(self, cfg: StereoConfig, run_dir: Path, rec: rr.RecordingStream) -> None:  # noqa: D107
        super().__init__(cfg.all_robot_ids, run_dir, rec)
        self.scfg = cfg
        rig = cfg.params().rig()
        self.rig = (rig.b, rig.f, rig.w)
        self.trails: dict[str, deque[list[float]]] = {}
        starts = np.array([r.start for r in cfg.robots])
        centre = np.zeros(3)
        span = float(np.max(np.linalg.norm(starts - centre, axis=1)))
        eye = centre + np.array([-0.3, -1.0, 0.6]) * 1.2 * span
        rec.send_blueprint(stereo_blueprint(eye, centre), make_active=True, make_default=True)
        rec.log(WORLD, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        for rid in self.roster:
            self._style_robot(rid)

    def _style_robot(self, rid: str) -> None:
        color = [robot_color(self.roster, rid)]
        for name in SERIES:
            self.rec.log(f"{STEREO}/{name}/{rid}", rr.SeriesLines(colors=color, names=[rid]), static=True)

    def _on_world(self, msg: Message) -> None:
        robots, metrics, targets = msg.body["robots"], msg.body["metrics"], msg.body["targets"]
        for rid in list(self.positions):
            if rid not in robots:
                self.rec.log(f"{WORLD}/robots/{rid}", rr.Clear(recursive=True))
                self.rec.log(f"{WORLD}/estimates/{rid}", rr.Clear(recursive=True))
                self.rec.log(f"{WORLD}/links/{rid}", rr.Clear(recursive=True))
                del self.positions[rid]
        xs = np.array(list(targets.values())).reshape(-1, 3)
        moving = self.scfg.stereo.targets in ("rings", "accel")
        for tid, x in targets.items():
            for axis, v in zip(("x", "y", "z"), x):
                self.files.metric(msg.t_s, "world", f"target_{axis}/{tid}", v)
            self.rec.log(f"{WORLD}/targets/{tid}", rr.Points3D([x], radii=0.04 * self.rig[0], colors=[TARGET_RGB],
                                                              labels=[tid]))
            if moving:
                trail = self.trails.setdefault(tid, deque(maxlen=TRAIL))
                trail.append(list(x))
                self.rec.log(f"{WORLD}/targets/{tid}/path", rr.LineStrips3D([np.array(trail)], colors=[LANDMARK_RGB],
                                                                           radii=0.01 * self.rig[0]))
        for rid, pose in robots.items():
            r, R = np.array(pose[:3]), np.array(pose[3:12]).reshape(3, 3)
            self.positions[rid] = r
            for axis, v in zip(STATE_METRICS[:3], r):
                self.files.metric(msg.t_s, "world", f"{axis}/{rid}", float(v))
            color = robot_color(self.roster, rid)
            depth = float(np.max(R.T[2] @ (xs - r).T)) if len(xs) else 1.0
            all_seen = metrics.get("seen", {}).get(rid, 0.0) >= len(xs)
            self.rec.log(f"{WORLD}/robots/{rid}", rr.Points3D([r], colors=[color], radii=0.15 * self.rig[0],
                                                             labels=[rid]))
            self.rec.log(f"{WORLD}/robots/{rid}/view", rr.LineStrips3D(
                view_pyramid(r, R, *self.rig, depth), colors=[color],
                radii=(0.02 if all_seen else 0.006) * self.rig[0]))
        for name, value in metrics.items():
            if isinstance(value, dict):
                for rid, v in value.items():
                    self.files.metric(msg.t_s, "world", f"{name}/{rid}", v)
                    if name in SERIES and (name not in LOG10 or v > 0):
                        self.rec.log(f"{STEREO}/{name}/{rid}", rr.Scalars(np.log10(v) if name in LOG10 else v))
            else:
                self.files.metric(msg.t_s, "world", name, value)

    def _on_telemetry(self, msg: Message) -> None:
        rid, values = msg.src, msg.body["values"]
        for name, value in values.items():  # the estimates are drawn, not written to metrics.csv
            if isinstance(value, dict) and name == "age":
                for about, v in value.items():
                    self.files.metric(msg.t_s, rid, f"age/{about}", v)
                    self._age(rid, about, v)
            elif not isinstance(value, dict):
                self.files.metric(msg.t_s, rid, name, value)
        est = values.get("estimate")
        if isinstance(est, dict):
            color = robot_color(self.roster, rid)
            for tid in sorted({k.split("/")[0] for k in est}):
                comps = [est.get(f"{tid}/{c}") for c in ESTIMATE_NAMES]
                if any(c is None for c in comps):
                    continue
                m = np.array(comps[:3])
                cxx, cxy, cxz, cyy, cyz, czz = comps[3:]
                cov = np.array([[cxx, cxy, cxz], [cxy, cyy, cyz], [cxz, cyz, czz]])
                self.rec.log(f"{WORLD}/estimates/{rid}/{tid}", ellipsoid(m, cov, color))
        self._links(msg, radius=0.01 * self.rig[0])
