"""One run of Freundlich et al. §V in process: world_sim's targets and
sensing (`world_sim.stereo`) and the camera (`agents.stereo.agent`).
Deterministic for a seed: the targets depend only on the seed, so the
methods face the same ones."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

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
