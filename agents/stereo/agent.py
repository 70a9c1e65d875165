"""The stereo camera of Freundlich et al. without I/O: one Kalman filter per
target and Algorithm 1 (§V-B) for the next pose, or one of the baselines of
§V-C (straight, circle).

Each iteration (`next_pose`): every filter predicts (6a)-(6b); the objective
picks the target o (the supremum (9), or the centroid (10) as a virtual
target); the NBV step (15) moves o's relative position p by at most the
travel per frame; the flow (24) on psi plus the FoV barriers (31) realizes
it, with (21)'s sign corrected. Then the world images the targets in view
(`observe`): pixels are triangulated (1), their covariance is (13) at the
quantized pixels, and the filters update (6c)-(6e).

The frames: world z up; the camera's z is its viewing direction, its y
points down the image (`look_at`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from camnet.agents.stereo.flow import Barriers, goal, realize
from camnet.agents.stereo.kf import H, TargetKF
from camnet.agents.stereo.nbv import NbvPotential, centroid, nbv_step, supremum_target
from camnet.agents.stereo.noise import NoiseModel
from camnet.agents.stereo.rig import StereoRig

FloatArray = npt.NDArray[np.float64]
METHODS = ("supremum", "centroid", "straight", "circle")
GRIDS = {  # §VI-C's heuristics: the lattice steps from a node (neighbour sets not printed)
    "grid-square": [(1.0, 0.0), (-1.0, 0.0), (0.0, 1.0), (0.0, -1.0)],
    "grid-triangle": [(np.cos(k * np.pi / 3), np.sin(k * np.pi / 3)) for k in range(6)],
}


def look_at(r: FloatArray, c: FloatArray) -> FloatArray:
    """The rotation whose z axis points from r to c, with the image's y as
    close to world down as it goes (columns: the camera's axes in the world)."""
    z = np.asarray(c, float) - np.asarray(r, float)
    z /= np.linalg.norm(z)
    down = np.array([0.0, 0.0, -1.0])
    y = down - (down @ z) * z
    if np.linalg.norm(y) < 1e-9:  # looking straight up or down
        y = np.array([1.0, 0.0, 0.0]) - z[0] * z
    y /= np.linalg.norm(y)
    return np.column_stack([np.cross(y, z), y, z])


@dataclass(frozen=True)
class StereoParams:
    """§V's parameters (lengths in baselines); what is not printed is marked."""

    width_px: float = 1024.0
    fov_deg: float = 70.0
    Q: tuple[float, ...] = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)  # Q = I, row-major
    K: tuple[float, float, float] = (1.0, 1.0, 7.0)
    # §V prints rho = 100. With phi in b^2 (phi ~ z^2) the barrier's push,
    # about 1000 / z^3, balances psi's pull (at most 0.2 per frame) near
    # z = 17 b whatever the targets: the NBV camera could never come closer.
    # rho = 1 lets it approach to about 5 b with every target kept in view.
    rho: float = 1.0
    phi_units: str = "b2"  # not printed: (29)'s phi as printed, in b^2; or "px2", "range" (flow.phi_scale)
    travel: float = 0.1  # per frame [b]
    dt: float = 0.1  # between frames (the filters' Dt)
    model: str = "static"  # or "accel" (5b)
    start: tuple[float, float, float] = (-50.0, 0.0, 0.0)  # 50 b "west" of the cluster
    flow_dt: float = 0.1  # not printed: the exponential-map step of (24)
    flow_steps: int = 150  # not printed: at most this many steps per frame
    sigma_v: float = 1.0  # not printed: the accel model's initial velocity std [b / time]
    sigma_a: float = 1.0
    baseline: float = 1.0  # b, the unit of §V; §VI's rig: 0.04 m
    on_ground: bool = False  # §VI: a ground robot, the camera turning about the vertical
    grid_edge: float = 0.25  # §VI-C: the grid heuristics' edge

    def rig(self) -> StereoRig:
        return StereoRig.from_fov(self.baseline, self.width_px, self.fov_deg)

    def q(self) -> FloatArray:
        return np.array(self.Q, float).reshape(3, 3)


@dataclass
class StereoAgent:
    p: StereoParams
    method: str
    r: FloatArray
    R: FloatArray
    kfs: dict[int, TargetKF] = field(default_factory=dict)
    stopped: bool = False  # the straight baseline, once the FoV would be violated
    noise: NoiseModel | None = None  # §VI-A: correct the raw pixels first, and use its Q
    Q: FloatArray | None = None  # the pixel covariance of (13), if not the params' (or the noise model's)
    travel_schedule: list[float] | None = None  # straight and circle: the distance of each move (§V-C)
    moves: int = 0

    def travel(self) -> float:
        """This move's length: §V-C has the baselines travel what the NBV runs
        did at the same iteration (the larger of the two); without a schedule,
        the bound."""
        if self.travel_schedule and self.moves < len(self.travel_schedule):
            return self.travel_schedule[self.moves]
        return self.p.travel

    def pixel_cov(self) -> FloatArray:
        if self.Q is not None:
            return self.Q
        return self.noise.Q if self.noise is not None else self.p.q()

    @classmethod
    def create(cls, p: StereoParams, method: str, look: FloatArray | None = None) -> StereoAgent:
        """At the start pose, looking at `look` (default the origin)."""
        if method not in METHODS and method not in GRIDS:
            raise ValueError(f"unknown method {method!r}: one of {', '.join([*METHODS, *GRIDS])}")
        r = np.array(p.start, float)
        return cls(p, method, r, look_at(r, np.zeros(3) if look is None else look))

    def observe(self, pixels: dict[int, FloatArray]) -> int:
        """An image pair: each target's quantized pixels triangulated and
        fused. Returns how many had no disparity (no range: not fused)."""
        rig, Q = self.p.rig(), self.pixel_cov()
        skipped = 0
        for i, px in pixels.items():
            if self.noise is not None:
                px = self.noise.correct(px)
            if px[0] - px[1] <= 0:
                skipped += 1
                continue  # no disparity left after rounding: no range
            x = self.R @ rig.triangulate(px) + self.r
            Sigma = rig.covariance(self.R, rig.jacobian(px), Q)
            kf = self.kfs.get(i)
            if kf is None:
                self.kfs[i] = TargetKF.start(x, Sigma, self.p.model, self.p.dt, self.p.sigma_v, self.p.sigma_a)
            else:
                kf.update(x, Sigma)
        return skipped

    def estimates(self) -> FloatArray:
        return np.array([H @ kf.z for kf in self.kfs.values()]).reshape(-1, 3)

    def next_pose(self) -> tuple[FloatArray, FloatArray]:
        """Predict every filter and move by the method: the pose of the next image."""
        self.predict()
        self.move(self.estimates(), [kf.position_cov for kf in self.kfs.values()])
        return self.r, self.R

    def predict(self) -> None:
        """(6a)-(6b) for every filter, to the next image."""
        for kf in self.kfs.values():
            kf.predict()

    def move(self, xs: FloatArray, covs: list[FloatArray]) -> None:
        """One move by the method on the targets' predicted positions `xs`
        and their covariances (the own filters', or the team's)."""
        if not len(xs):
            return
        xs = np.asarray(xs, float).reshape(-1, 3)
        if self.method in ("supremum", "centroid"):
            if self.method == "supremum":
                o = supremum_target(covs)
                x_o, prior = xs[o], covs[o]
            else:
                x_o, prior = centroid(list(xs), covs)
            rig = self.p.rig()
            pot = NbvPotential(rig, self.R, self.pixel_cov(), prior)
            p0 = self.R.T @ (x_o - self.r)
            dp = nbv_step(pot, p0, np.diag(self.p.K), self.p.travel) - p0
            if self.p.on_ground:  # keep the camera's height: the world displacement -R dp made horizontal
                dr = -self.R @ dp
                dr[2] = 0.0
                dp = -self.R.T @ dr
            r_star, z_hat = goal(self.r, self.R, dp, x_o)
            # The barrier guards the estimates now in S: one outside (a noisy first
            # triangulation, a target that moved) would make every step infeasible.
            inside = np.array([x for x in xs if rig.in_view(self.R.T @ (x - self.r))]).reshape(-1, 3)
            self.r, self.R = realize(self.r, self.R, r_star, z_hat, Barriers(rig, self.p.rho, self.p.phi_units), inside,
                                     self.p.travel, dt=self.p.flow_dt, max_steps=self.p.flow_steps,
                                     on_ground=self.p.on_ground)
        elif self.method in GRIDS:
            self._grid(xs, covs)
        elif self.method == "straight":
            self._straight(xs)
        else:
            self._circle(xs)
        self.moves += 1

    def _grid(self, xs: FloatArray, covs: list[FloatArray]) -> None:
        """§VI-C: to the neighbouring lattice node whose view of the
        worst-localized target (9), looking at it, gives the smallest fused
        trace (8); nodes that would lose a target from view are skipped;
        staying is not a move."""
        rig, Q = self.p.rig(), self.pixel_cov()
        s = supremum_target(covs)
        best = None
        for dx, dy in GRIDS[self.method]:
            n = self.r + self.p.grid_edge * np.array([dx, dy, 0.0])
            Rn = look_at(n, np.array([xs[s][0], xs[s][1], n[2]]))  # turning about the vertical only
            if not all(rig.in_view(Rn.T @ (x - n)) for x in xs):
                continue
            value = NbvPotential(rig, Rn, Q, covs[s]).h(Rn.T @ (xs[s] - n))  # (14): the trace of (8) from n
            if best is None or value < best[0]:
                best = (value, n, Rn)
        if best is not None:
            _, self.r, self.R = best

    def _straight(self, xs: FloatArray) -> None:
        """Toward the estimated centroid, looking at it, until a step would
        put an estimated target out of the image (then it stays: §V-C)."""
        if self.stopped:
            return
        c = xs.mean(axis=0)
        d = c - self.r
        r1 = self.r + self.travel() * d / np.linalg.norm(d)
        R1 = look_at(r1, c)
        rig = self.p.rig()
        if all(rig.in_view(R1.T @ (x - r1)) for x in xs):
            self.r, self.R = r1, R1
        else:
            self.stopped = True

    def _circle(self, xs: FloatArray) -> None:
        """Round the estimated centroid in the horizontal plane at the
        current distance, `travel()` per frame, looking at it (radius and
        direction not printed: the current distance, counter-clockwise)."""
        c = xs.mean(axis=0)
        d = self.r - c
        rad = float(np.hypot(d[0], d[1]))
        a = np.arctan2(d[1], d[0]) + self.travel() / rad
        self.r = np.array([c[0] + rad * np.cos(a), c[1] + rad * np.sin(a), self.r[2]])
        self.R = look_at(self.r, c)
