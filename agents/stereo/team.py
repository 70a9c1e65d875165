"""Several stereo cameras (the paper's future work, "using multiple
observers"): what a camera shares over the mesh, and how it fuses what the
others share.

What a camera broadcasts (its mesh state, `Shared.pack`): the rig's
position (the mesh's states start with a 3-D position; its importance
weighting uses it), then per target it has a filter for, 18 numbers: the
target's index, the position marginal of its estimate (mean and the 6
entries of the upper triangle of H U H^T), the velocity and acceleration
estimates and the largest eigenvalue of each one's covariance (all 0 under
the static model), stamped with the time of the image. At most
`MAX_SHARED_TARGETS` targets fit in a mesh state; a target whose estimate
has grown too uncertain (a number beyond `MAX_COORD` or a variance beyond
`MAX_VAR`: under the accel model, after about 28 s out of view) is not
shared.

What a camera believes of what it hears (`Shared.unpack`): a state of the
wrong shape, with a value that is not finite (the wire lets none through)
or a position beyond `MAX_COORD`, is no camera's and is dropped whole; a target row with a repeated index, an index
the run does not have, a value beyond `MAX_COORD` or a covariance that is
not positive definite with eigenvalues in [`MIN_VAR`, `MAX_VAR`] is dropped
alone (counted), and the camera's other targets are kept. A teammate's
estimate that contradicts the one fused so far (squared Mahalanobis
distance above `GATE_CHI2`, the chi-square 99.99 % point for 3 degrees of
freedom) is left out of the fusion.

The team estimate (`team_estimates`). Each teammate's position marginal is
predicted over its age a (`predict`) with the motion model (5b): the mean
moves by a v + a^2/2 acc; the position error is the sum of three
correlated errors, of the position, of a v and of a^2/2 acc, whose
covariances are bounded by P, Y_v = a^2 l_v I and Y_a = (a^2/2)^2 l_a I.
For weights w_i > 0 summing to 1, (x_1 + x_2 + x_3)(...)^T <= sum x_i
x_i^T / w_i (convexity), so the covariance is bounded by sum C_i / w_i
whatever the correlations; w_i proportional to sqrt(tr C_i) minimizes the
trace. The position block of the process noise (7) over the age, which is
independent of the estimate's error, is added. Static targets are not
predicted at all. Then the own marginal
(or, for a target the camera has not imaged, the first teammate's) is
fused with each teammate's by covariance intersection
(`agents.tracking.fusion.covariance_intersection`), one at a time:
consistent whatever the unknown correlation of the cameras' errors (they
image the same targets, and estimates travel back and forth). The team
estimate is recomputed from the own filters and the current mesh table at
every image and never fed back into the filters, so an estimate that
arrives twice, relayed over several hops or echoed back, changes nothing.

How it is used: with `stereo.objective = "team"` Algorithm 1 runs on the
team estimates (the supremum target is the team's worst-localized, and the
NBV step minimizes the trace of the team's covariance fused with the next
view (8)); each camera's own filters fuse only its own images.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from camnet.agents.stereo.kf import TargetKF, motion
from camnet.agents.tracking.fusion import covariance_intersection, from_upper, upper
from camnet.mesh.wire import MAX_STATE_DIM

FloatArray = npt.NDArray[np.float64]
PER_TARGET = 18
MAX_SHARED_TARGETS = 8
MAX_COORD = 1e6
MIN_VAR, MAX_VAR = 1e-14, 1e8
GATE_CHI2 = 21.11  # chi-square, 3 degrees of freedom, 99.99 %
assert 3 + PER_TARGET * MAX_SHARED_TARGETS <= MAX_STATE_DIM


@dataclass(frozen=True)
class TargetShare:
    """One target's position marginal as a camera shares it."""

    mean: FloatArray  # (3,)
    cov: FloatArray  # (3, 3)
    vel: FloatArray  # (3,) velocity estimate (0 for the static model)
    vel_var: float  # largest eigenvalue of the velocity covariance
    acc: FloatArray = field(default_factory=lambda: np.zeros(3))  # acceleration estimate
    acc_var: float = 0.0  # largest eigenvalue of the acceleration covariance

    @classmethod
    def of(cls, kf: TargetKF) -> TargetShare:
        def top(block: FloatArray) -> float:
            return float(max(np.linalg.eigvalsh(0.5 * (block + block.T)).max(), 0.0))

        P = kf.position_cov
        return cls(kf.z[:3].copy(), 0.5 * (P + P.T), kf.z[3:6].copy(), top(kf.U[3:6, 3:6]), kf.z[6:9].copy(),
                   top(kf.U[6:9, 6:9]))

    def row(self, i: int) -> list[float]:
        return [float(i), *map(float, self.mean), *upper(self.cov), *map(float, self.vel),
                float(self.vel_var), *map(float, self.acc), float(self.acc_var)]

    @classmethod
    def from_row(cls, row: FloatArray) -> TargetShare | None:
        """A row of a mesh state (without its index); None if it is not a
        target's estimate (see the module text)."""
        cov = from_upper(row[3:9], 3)
        w = np.linalg.eigvalsh(cov)
        if np.abs(row).max() > MAX_COORD or w[0] < MIN_VAR or w[-1] > MAX_VAR or not (
                0.0 <= row[12] <= MAX_VAR and 0.0 <= row[16] <= MAX_VAR):
            return None
        return cls(row[0:3].copy(), cov, row[9:12].copy(), float(row[12]), row[13:16].copy(), float(row[16]))


@dataclass(frozen=True)
class Shared:
    """A camera's broadcast: its position and its targets' marginals."""

    position: FloatArray
    targets: dict[int, TargetShare]

    def pack(self) -> list[float]:
        out = [float(v) for v in self.position]
        for i, s in sorted(self.targets.items())[:MAX_SHARED_TARGETS]:
            out += s.row(i)
        return out

    @classmethod
    def unpack(cls, state: FloatArray, n_targets: int) -> tuple[Shared | None, int]:
        """The broadcast in a mesh state, and how many of its target rows
        were dropped; None for a state that is no camera's (see the module
        text)."""
        s = np.asarray(state, float)
        if len(s) < 3 or (len(s) - 3) % PER_TARGET or not np.all(np.isfinite(s)) or \
                np.abs(s[:3]).max() > MAX_COORD:
            return None, 0
        targets: dict[int, TargetShare] = {}
        dropped = 0
        for row in s[3:].reshape(-1, PER_TARGET):
            i = int(row[0])
            share = TargetShare.from_row(row[1:]) if row[0] == i and 0 <= i < n_targets and i not in targets \
                else None
            if share is None:
                dropped += 1
            else:
                targets[i] = share
        return cls(s[:3].copy(), targets), dropped

    @classmethod
    def of(cls, position: FloatArray, kfs: dict[int, TargetKF]) -> Shared:
        """The camera's broadcast: the targets a teammate would take
        (`TargetShare.from_row`), so one grown too uncertain is left out."""
        shares = {i: TargetShare.of(kf) for i, kf in kfs.items()}
        return cls(np.asarray(position, float).copy(), {
            i: s for i, s in shares.items() if TargetShare.from_row(np.array(s.row(i)[1:])) is not None})


def predict(s: TargetShare, age_s: float, model: str) -> tuple[FloatArray, FloatArray]:
    """A teammate's position marginal `age_s` later (see the module text)."""
    if age_s <= 0 or model == "static":
        return s.mean, s.cov
    parts = [C for C in (s.cov, age_s**2 * s.vel_var * np.eye(3), (age_s**2 / 2) ** 2 * s.acc_var * np.eye(3))
             if np.trace(C) > 0]
    roots = np.sqrt([np.trace(C) for C in parts])
    cov = sum(C * (roots.sum() / r) for C, r in zip(parts, roots)) + motion(model, age_s)[1][:3, :3]
    return s.mean + age_s * s.vel + age_s**2 / 2 * s.acc, 0.5 * (cov + cov.T)


@dataclass(frozen=True)
class TeamEstimate:
    mean: FloatArray
    cov: FloatArray
    sources: int  # estimates fused (own and teammates')


def team_estimates(own: dict[int, tuple[FloatArray, FloatArray]], others: list[tuple[Shared, float]],
                   model: str) -> tuple[dict[int, TeamEstimate], int]:
    """Per target, the own position marginal (mean, covariance) fused with
    each teammate's predicted over its age [s] by covariance intersection;
    and how many teammates' estimates were left out for contradicting the
    one fused so far (the gate)."""
    out = {i: TeamEstimate(m, c, 1) for i, (m, c) in own.items()}
    gated = 0
    for other, age_s in others:
        for i, share in sorted(other.targets.items()):
            b, B = predict(share, age_s, model)
            cur = out.get(i)
            if cur is None:
                out[i] = TeamEstimate(b, B, 1)
                continue
            d = b - cur.mean
            if float(d @ np.linalg.solve(cur.cov + B, d)) > GATE_CHI2:
                gated += 1
                continue
            x, P, _ = covariance_intersection(cur.mean, cur.cov, b, B)
            out[i] = TeamEstimate(x, P, cur.sources + 1)
    return out, gated

