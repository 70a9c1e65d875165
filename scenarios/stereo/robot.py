"""A stereo camera on the mesh: the camera of Freundlich et al.
(`StereoAgent`: one Kalman filter per target and Algorithm 1) plus a mesh
node that shares its estimates with the team (`team`), with no I/O. The
agent process and `camnet sim` both drive it.

Each image (`on_sense`): the world reports the rig's pose (§II assumes it
known) and the quantized pixels of the targets in view; the filters update
(6c)-(6e); the own estimates go into the mesh table; the team estimates are
fused from them and the teammates' entries (for the report); the filters
predict (6a)-(6b) and the camera moves by its method, on the team's
estimates predicted to the next image when `stereo.objective = "team"`, on
its own otherwise. It answers with the pose of its next image. Between
images `tick` runs the node's TDMA slot and deliveries. Readings that
cannot be this run's (an old image, a pose that is not a rotation, pixels
off the image, a target that does not exist) are dropped and counted, and
an update that would leave a filter non-finite is undone.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from camnet.agents.meshed import Meshed
from camnet.agents.stereo.agent import StereoAgent
from camnet.agents.stereo.noise import NoiseModel
from camnet.agents.stereo.team import Shared, TeamEstimate, team_estimates
from camnet.agents.tracking.fusion import upper
from camnet.mesh.node import MeshNode
from camnet.runtime.sides import TickOutput
from camnet.scenarios.stereo.config import StereoConfig
from camnet.scenarios.stereo.messages import ESTIMATE_NAMES, estimate_rows, pose_body, pose_from
from camnet.world_sim.stereo import target_name

FloatArray = npt.NDArray[np.float64]


@dataclass
class StereoCamera(Meshed):
    robot_id: str
    cfg: StereoConfig
    core: StereoAgent
    node: MeshNode
    step: int = -1
    gated: int = 0
    team: dict[int, TeamEstimate] | None = None  # at the last image
    reported: dict[int, tuple[FloatArray, FloatArray]] | None = None  # the own estimates at the last image
    no_disparity: int = 0  # targets in view whose pixels had no disparity (too far for a range)
    counted_rows: dict[str, float] = field(default_factory=dict)  # teammate -> stamp of the entry counted

    @classmethod
    def create(cls, robot_id: str, cfg: StereoConfig) -> StereoCamera:
        node = cfg.mesh_node(robot_id)
        robot = cfg.robot(robot_id)
        core = StereoAgent.create(cfg.params(robot_id), cfg.method(robot_id), np.array(robot.look))
        core.travel_schedule = list(robot.travel_schedule) or None
        if cfg.stereo.correction:  # §VI-A: correct the raw pixels; stereo.Q is the learned Q
            core.noise = NoiseModel(np.array(cfg.stereo.correction, float), core.p.q())
        return cls(robot_id, cfg, core, node)

    def teammates(self, t_s: float) -> list[tuple[Shared, float]]:
        """Each teammate's shared estimates in the mesh table, and their age [s]."""
        out = []
        drops = self.node.stats.wire_drops
        for rid, e in self.node.table.neighbours(t_s).items():
            shared, bad_rows = Shared.unpack(e.state, self.cfg.stereo.count)
            if self.counted_rows.get(rid) != e.stamp_s:  # each entry's bad rows once, not at every image
                self.counted_rows[rid] = e.stamp_s
                for _ in range(bad_rows):
                    drops.count("teammate_target_row")
            if shared is None:
                drops.count("not_a_camera_state")
            else:
                out.append((shared, t_s - e.stamp_s))
        return out

    def readings_fault(self, step: int, pose: tuple[FloatArray, FloatArray] | None,
                       pixels: dict[int, FloatArray]) -> str | None:
        """Why an image's readings cannot be this run's, or None (the wire
        checked types, sizes and finiteness; this checks them against the
        scenario)."""
        if step <= self.step:
            return "sense_step_not_new"
        if pose is None:
            return "sense_pose_not_a_rotation"
        if any(not 0 <= i < self.cfg.stereo.count for i in pixels):
            return "sense_target_index"
        xy = np.array(list(pixels.values())).reshape(-1, 3)
        if len(xy) and (np.abs(xy[:, :2]).max() > self.pixel_bounds[0] or np.abs(xy[:, 2]).max() >
                        self.pixel_bounds[1]):
            return "sense_pixels_off_image"
        return None

    @property
    def pixel_bounds(self) -> tuple[float, float]:
        """|x| and |y| of the farthest pixels the rig can report: half the
        image, plus rounding and the run's calibration error."""
        h = self.core.p.width_px / 2
        dy, f_scale, y_per_d = self.cfg.stereo.distortion
        return h * max(1.0, f_scale) + 1.0, h + 1.0 + abs(dy) / 2 + abs(y_per_d) * 2 * h

    def on_readings(self, t_s: float, step: int, pose: tuple[FloatArray, FloatArray] | None,
                    pixels: dict[int, FloatArray]) -> tuple[FloatArray, FloatArray] | None:
        """Image `step` taken at `pose`; returns the pose of the next image,
        or None for readings that are dropped (counted in the node's wire
        drops; the world then holds the camera where it is)."""
        fault = self.readings_fault(step, pose, pixels)
        if fault is not None:
            self.node.stats.wire_drops.count(fault)
            return None
        assert pose is not None
        core = self.core
        core.r, core.R = pose
        kfs = copy.deepcopy(core.kfs)
        self.no_disparity += core.observe(pixels)
        if not all(np.all(np.isfinite(kf.z)) and np.all(np.isfinite(kf.U)) for kf in core.kfs.values()):
            core.kfs = kfs  # an update that broke a filter is not kept
            self.node.stats.wire_drops.count("sense_broke_filter")
            return None
        self.step = step
        self.node.table.set_own(t_s, np.array(Shared.of(core.r, core.kfs).pack()))
        others = self.teammates(t_s)
        model = core.p.model
        self.reported = self.own()
        self.team, gated = team_estimates(self.reported, others, model)
        self.gated += gated
        core.predict()
        if self.cfg.stereo.objective == "team" and others:
            dt = core.p.dt
            ahead, _ = team_estimates(self.own(), [(s, age + dt) for s, age in others], model)
            ids = sorted(ahead)
            core.move(np.array([ahead[i].mean for i in ids]), [ahead[i].cov for i in ids])
        else:
            core.move(core.estimates(), [kf.position_cov for kf in core.kfs.values()])
        return core.r, core.R

    def own(self) -> dict[int, tuple[FloatArray, FloatArray]]:
        """Each filter's position marginal (mean, covariance)."""
        return {i: (kf.z[:3].copy(), kf.position_cov) for i, kf in self.core.kfs.items()}

    def on_sense(self, t_s: float, body: Mapping[str, Any]) -> dict[str, Any] | None:
        """A `stereo_sense` body in, the `stereo_drive` body out (None: dropped)."""
        step = int(body["step"])
        pixels = {int(row[0]): np.asarray(row[1:4], float) for row in body["pixels"]}
        if len(pixels) != len(body["pixels"]):
            self.node.stats.wire_drops.count("sense_duplicate_target")
            return None
        nxt = self.on_readings(t_s, step, pose_from(body["pose"]), pixels)
        if nxt is None:
            return None
        team = {i: (e.mean, e.cov) for i, e in (self.team or {}).items()}
        return {"step": step, "pose": pose_body(*nxt), "estimates": estimate_rows(self.reported or {}),
                "team": estimate_rows(team)}

    def tick(self, t_s: float) -> TickOutput:
        """The TDMA slot and deliveries; a report once per frame, in the slot."""
        return self.slot(t_s, self.report)

    def report(self) -> dict[str, object]:
        own = self.reported or {}
        team = self.team or {}
        return {
            "targets": float(len(own)),
            "own_trace": float(np.mean([np.trace(c) for _, c in own.values()])) if own else 0.0,
            "team_trace": float(np.mean([np.trace(e.cov) for e in team.values()])) if team else 0.0,
            "gated": float(self.gated),
            "no_disparity": float(self.no_disparity),
            "estimate": {f"{target_name(i)}/{name}": float(v) for i, (m, c) in sorted(own.items())
                         for name, v in zip(ESTIMATE_NAMES, [*m, *upper(c)])},
        }
