"""The world side of a stereo run (stepped mode): the targets of
`world_sim.stereo`, the cameras' poses and their images, stepped on the
world clock, in the world process of `camnet up` and in `camnet sim` alike
(`StereoReferee`: messages in, messages out, scores).

Image k (world time k dt): every camera moves toward the pose it last asked
for (`stereo_drive`), its position at most the longest step a method takes
per image (`stereo.travel`, or a grid heuristic's `stereo.grid_edge`; the
kinematics of `world_sim.kinematics.integrator_step`; it turns to the asked
rotation at once, a gimbal), held where it is when its request for this
image is late; the targets move; each camera gets a `stereo_sense`
message: the pose it is at (§II: known) and the quantized pixels of the
targets in its view S. It replies with the pose of its next image and its
estimates after this one, own and team, which the world scores against the
truth of image k. The `world` message of image k carries the truth (the
cameras' poses, the targets) and the scores of the estimates of image k - 1
(they arrive with the request for image k; a camera whose request was late
or refused has none in it): per camera the mean error and
trace over the targets it estimates, own and team, and the mean NEES of the
own; the targets in its view now.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from camnet.agents.stereo.kf import CHI2_3_95
from camnet.scenarios.stereo.config import StereoConfig
from camnet.scenarios.stereo.messages import estimates_from, pose_body, pose_from
from camnet.world_sim.kinematics import integrator_step
from camnet.world_sim.stepped import SteppedWorld
from camnet.world_sim.stereo import Distortion, StereoWorld, make_world, target_name

FloatArray = npt.NDArray[np.float64]
KEEP_TRUTH = 50  # images of target truth kept for scoring late estimates


@dataclass(frozen=True)
class Score:
    step: int  # the image whose estimates these are
    error: float  # mean over the estimated targets of |x_hat - x|
    trace: float  # mean of tr(covariance)
    nees: float  # mean of e^T P^-1 e
    in95: float  # fraction of the targets whose truth is in the estimate's 95 % ellipsoid
    targets: int
    per_target_nees: dict[int, float]


def score(step: int, est: Mapping[int, tuple[FloatArray, FloatArray]], truth: FloatArray) -> Score | None:
    """The estimates of the targets that exist against their truth; None if there are none."""
    rows = {i: (m - truth[i], c) for i, (m, c) in est.items() if i < len(truth)}
    if not rows:
        return None
    nees = {i: float(e @ np.linalg.solve(c, e)) for i, (e, c) in rows.items()}  # each passed `is_covariance`
    v = np.array(list(nees.values()))
    return Score(step, float(np.mean([np.linalg.norm(e) for e, _ in rows.values()])),
                 float(np.mean([np.trace(c) for _, c in rows.values()])), float(v.mean()),
                 float(np.mean(v <= CHI2_3_95)), len(rows), nees)


def is_covariance(c: FloatArray) -> bool:
    """Positive definite (symmetric already: `estimates_from` mirrors the upper triangle)."""
    try:
        np.linalg.cholesky(c)
    except np.linalg.LinAlgError:
        return False
    return True


class StereoReferee(SteppedWorld):
    """A stereo run's world side."""

    def __init__(self, cfg: StereoConfig) -> None:
        super().__init__(cfg)
        self.cfg = cfg
        s = cfg.stereo
        rig = cfg.params().rig()
        if s.positions:
            self.world = StereoWorld(rig, np.array(s.positions, float), "static", dt=s.dt, seed=cfg.run.seed)
        else:
            self.world = make_world(s.targets, rig, cfg.run.seed, n=s.n_targets, dt=s.dt, side=s.cube_side,
                                    ring_radius=s.ring_radius, ring_period=s.ring_period,
                                    accel_sigma=s.accel_sigma)
        self.world.distortion = Distortion(*s.distortion)
        # camera -> (r, R) of the last image, and the pose it asked for next
        self.poses: dict[str, tuple[FloatArray, FloatArray]] = {r.id: cfg.start_pose(r.id) for r in cfg.robots}
        self.wanted: dict[str, tuple[FloatArray, FloatArray]] = {}
        self.scores: dict[str, dict[str, Score]] = {}  # camera -> "own"/"team" -> last score
        self.seen: dict[str, int] = {}  # camera -> targets in its view at the last image
        self.truth: dict[int, FloatArray] = {0: self.world.targets.copy()}  # image -> target positions
        self.rejected: Counter[str] = Counter()
        self.k = 0

    @property
    def robots(self) -> list[str]:
        return list(self.poses)

    @property
    def reach(self) -> float:
        """How far the world moves a camera per image: the longest step a
        method takes (Algorithm 1 and the baselines at most `travel`, a grid
        heuristic its `grid_edge`); each method bounds its own."""
        s = self.cfg.stereo
        return max(s.travel, s.grid_edge) * (1 + 1e-9)

    def _sense(self, robot: str) -> dict[str, Any]:
        r, R = self.poses[robot]
        seen = self.world.sense(r, R)
        self.seen[robot] = len(seen)
        return {"step": self.k, "pose": pose_body(r, R),
                "pixels": [[float(i), *map(float, px)] for i, px in sorted(seen.items())]}

    def first_sense(self, robot: str) -> dict[str, Any]:
        """Image 0, at the start pose."""
        return self._sense(robot)

    def on_reply(self, robot: str, body: Mapping[str, Any]) -> None:
        """A camera's pose for the image after `step`, and its estimates at `step`."""
        if robot not in self.poses:
            return
        step = int(body["step"])
        if step < self.last_drive.get(robot, -1) or step > self.k:
            self.rejected["drive_step"] += 1
            return
        pose = pose_from(body["pose"])
        if pose is None:
            self.rejected["drive_pose_not_a_rotation"] += 1
            return
        self.last_drive[robot] = step
        self.wanted[robot] = pose
        if step in self.truth:
            for kind in ("own", "team"):
                rows = body["estimates" if kind == "own" else "team"]
                est = estimates_from(rows)
                if len(est) != len(rows):  # not scored: the step publishes only this image's scores
                    self.rejected["drive_duplicate_target"] += 1
                    continue
                for i, (_, c) in list(est.items()):
                    if not is_covariance(c):  # would score as contained: not an estimate
                        self.rejected["drive_not_a_covariance"] += 1
                        del est[i]
                sc = score(step, est, self.truth[step])
                if sc is not None:
                    self.scores.setdefault(robot, {})[kind] = sc

    def drop(self, robot: str) -> bool:
        if robot not in self.poses:
            return False
        for table in (self.poses, self.wanted, self.last_drive, self.scores, self.seen):
            table.pop(robot, None)
        return True

    def step(self) -> tuple[dict[str, dict[str, Any]], dict[str, Any]]:
        """One image: each camera's `stereo_sense` body and the `world` body."""
        s = self.cfg.stereo
        shot = self.k  # the image whose estimates this step's message scores
        late = set(self.count_late())
        for rid in self.poses:
            if rid in late:
                continue  # held where it is
            r, R = self.poses[rid]
            r_want, R_want = self.wanted[rid]
            self.poses[rid] = (integrator_step(r, r_want, max_speed_mps=self.reach / s.dt, dt_s=s.dt), R_want)
        self.world.step()
        self.k += 1
        self.truth[self.k] = self.world.targets.copy()
        self.truth.pop(self.k - KEEP_TRUTH, None)
        senses = {rid: self._sense(rid) for rid in self.poses}
        metrics: dict[str, Any] = {"n_robots": float(len(self.poses)), "late_controls": float(self.late_controls),
                                   "controls_due": float(self.controls_due),
                                   "rejected_drives": float(sum(self.rejected.values())),
                                   "seen": {rid: float(n) for rid, n in self.seen.items()}}
        # only the previous image's scores: a camera whose reply was late or refused has none this step
        fresh = {kind: {rid: sc[kind] for rid, sc in self.scores.items() if kind in sc and sc[kind].step == shot}
                 for kind in ("own", "team")}
        metrics["estimated"] = {rid: float(sc.targets) for rid, sc in fresh["own"].items()}
        for i in range(self.cfg.stereo.count):  # each target's NEES, own estimates
            metrics[f"own_nees_{target_name(i)}"] = {
                rid: sc.per_target_nees[i] for rid, sc in fresh["own"].items()
                if np.isfinite(sc.per_target_nees.get(i, np.inf))}
        for kind in ("own", "team"):
            for name in ("error", "trace", "nees", "in95"):
                metrics[f"{kind}_{name}"] = {rid: getattr(sc, name) for rid, sc in fresh[kind].items()
                                             if np.isfinite(getattr(sc, name))}
        robots = {rid: pose_body(r, R) for rid, (r, R) in self.poses.items()}
        world = {"robots": robots, "metrics": metrics,
                 "targets": {target_name(i): [float(v) for v in x] for i, x in enumerate(self.world.targets)}}
        return senses, world
