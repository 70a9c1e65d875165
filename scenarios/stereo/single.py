"""One run of Freundlich et al. §V in process: world_sim's targets and
sensing (`world_sim.stereo`) and the camera (`agents.stereo.agent`).
Deterministic for a seed: the targets depend only on the seed, so the
methods face the same ones."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from camnet.agents.stereo import batch
from camnet.agents.stereo.agent import StereoAgent, StereoParams
from camnet.agents.stereo.kf import H
from camnet.agents.stereo.noise import NoiseModel
from camnet.world_sim.stereo import StereoWorld

FloatArray = npt.NDArray[np.float64]


@dataclass
class NbvRun:
    method: str
    error: list[float] = field(default_factory=list)  # mean over targets of |x_hat - x| per iteration [b]
    trace: list[float] = field(default_factory=list)  # mean over targets of tr(H U H^T) [b^2]
    poses: list[FloatArray] = field(default_factory=list)
    seen: list[int] = field(default_factory=list)  # targets in view per image
    all_in_view: list[bool] = field(default_factory=list)  # every target in S at each image
    final_nees: list[float] = field(default_factory=list)  # per target: e^T (H U H^T)^-1 e at the end
    nees: list[float] = field(default_factory=list)  # mean over targets per image

    def moves(self) -> list[float]:
        """The distance of each move."""
        return [float(np.linalg.norm(b - a)) for a, b in zip(self.poses, self.poses[1:])]


def run_nbv(p: StereoParams, method: str, world: StereoWorld, images: int,
            noise: NoiseModel | None = None, Q: FloatArray | None = None,
            travel_schedule: list[float] | None = None) -> NbvRun:
    """`images` image pairs: one at the start, then (move, targets move,
    image) until there are that many; `noise`, `Q` and `travel_schedule` as
    in `StereoAgent`."""
    agent = StereoAgent.create(p, method, world.targets.mean(axis=0))
    agent.noise, agent.Q, agent.travel_schedule = noise, Q, travel_schedule
    run = NbvRun(method)

    def image() -> None:
        seen = world.sense(agent.r, agent.R)
        agent.observe(seen)
        run.seen.append(len(seen))
        run.all_in_view.append(len(seen) == len(world.targets))
        run.poses.append(agent.r.copy())
        errs = [np.linalg.norm(H @ kf.z - world.targets[i]) for i, kf in agent.kfs.items()]
        run.error.append(float(np.mean(errs)) if errs else float("nan"))
        run.trace.append(float(np.mean([np.trace(kf.position_cov) for kf in agent.kfs.values()])) if errs
                         else float("nan"))
        nees = [float((H @ kf.z - world.targets[i]) @ np.linalg.solve(kf.position_cov, H @ kf.z - world.targets[i]))
                for i, kf in agent.kfs.items()]
        run.nees.append(float(np.mean(nees)) if nees else float("nan"))

    image()
    for _ in range(images - 1):
        agent.next_pose()
        world.step()
        image()
    for i, kf in agent.kfs.items():
        e = H @ kf.z - world.targets[i]
        run.final_nees.append(float(e @ np.linalg.solve(kf.position_cov, e)))
    return run


def run_nbv_batch(p: StereoParams, methods: list[str], worlds: list[StereoWorld], images: int,
                  travel_schedules: list[list[float] | None] | None = None,
                  progress: Callable[[int], None] | None = None) -> list[NbvRun]:
    """`run_nbv` for many runs at once (`agents.stereo.batch`): run i is
    methods[i] on worlds[i] (its own world object, the same targets for the
    same seed) with travel_schedules[i]; the same runs as `run_nbv` gives,
    to round-off. `progress(k)` after each image k."""
    if len(methods) != len(worlds) or len({len(w.targets) for w in worlds}) > 1:
        raise ValueError("run_nbv_batch: one world per method, each with the same number of targets")
    cams = batch.Cameras.create(p, methods, np.array([w.targets.mean(axis=0) for w in worlds]), len(worlds[0].targets),
                                travel_schedules)
    rig = p.rig()
    dist = np.array([[w.distortion.dy_right, w.distortion.f_right_scale, w.distortion.y_per_disparity]
                     for w in worlds])
    runs = [NbvRun(m) for m in methods]
    poses: list[FloatArray] = []
    error, trace, nees, seen_n = [], [], [], []
    last_nees: list[FloatArray] = []

    def image(k: int) -> None:
        X = np.array([w.targets for w in worlds])
        P = batch.relative(cams.R, cams.r, X)
        seen = batch.in_view(rig, P)
        px = batch.project(rig, np.where(seen[..., None], P, 1.0))
        xl, xr, y = px[..., 0], px[..., 1], px[..., 2]  # world_sim.stereo.Distortion.apply, then quantize
        px = np.round(np.stack([xl, xr * dist[:, 1:2], y + 0.5 * dist[:, :1] + dist[:, 2:] * (xl - xr)], axis=-1))
        cams.observe(px, seen)
        known = cams.known
        e = cams.z[..., :3] - X
        cov = cams.U[..., :3, :3]
        with np.errstate(invalid="ignore", divide="ignore"):
            n = known.sum(axis=-1)
            error.append(np.where(known, np.linalg.norm(e, axis=-1), 0.0).sum(axis=-1) / n)
            trace.append(np.where(known, np.trace(cov, axis1=-2, axis2=-1), 0.0).sum(axis=-1) / n)
            safe = np.where(known[..., None, None], cov, np.eye(3))
            q = np.einsum("nti,nti->nt", e, np.linalg.solve(safe, e[..., None])[..., 0])
            nees.append(np.where(known, q, 0.0).sum(axis=-1) / n)
        last_nees[:] = [q]  # each target's, at the image: the last image's are the runs' final NEES
        seen_n.append(seen.sum(axis=-1))
        poses.append(cams.r.copy())
        if progress is not None:
            progress(k)

    image(0)
    for k in range(1, images):
        cams.next_pose()
        for w in worlds:
            w.step()
        image(k)
    q = last_nees[0]
    T = len(worlds[0].targets)
    for i, run in enumerate(runs):
        run.error = [float(v[i]) for v in error]
        run.trace = [float(v[i]) for v in trace]
        run.nees = [float(v[i]) for v in nees]
        run.seen = [int(v[i]) for v in seen_n]
        run.all_in_view = [n == T for n in run.seen]
        run.poses = [v[i] for v in poses]
        run.final_nees = [float(q[i, t]) for t in np.flatnonzero(cams.known[i])]
    return runs
