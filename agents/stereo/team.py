"""Several stereo cameras (the paper's future work, "using multiple
observers"): what a camera shares over the mesh, and how it fuses what the
others share.

What a camera broadcasts (its mesh state, `Shared.pack`): the rig's
position (the mesh's states start with a 3-D position; its importance
weighting uses it), then per target it has a filter for, 14 numbers: the
target's index, the position marginal of its estimate (mean and the 6
entries of the upper triangle of H U H^T), the velocity estimate and the
largest eigenvalue of the velocity covariance (both 0 under the static
model), stamped with the time of the image. At most `MAX_SHARED_TARGETS`
targets fit in a mesh state.

What a camera believes of what it hears (`Shared.unpack`): a state of the
wrong shape, non-finite, with a coordinate beyond `MAX_COORD`, a repeated or
negative index, or a covariance that is not positive definite with
eigenvalues in [`MIN_VAR`, `MAX_VAR`] is no camera's and is dropped. A
teammate's estimate that contradicts the own one (squared Mahalanobis
distance above `GATE_CHI2`, the chi-square 99.99 % point for 3 degrees of
freedom) is left out of the fusion.

The team estimate (`team_estimates`). Each teammate's position marginal is
predicted over its age (`predict`): the mean moves by age * velocity; the
covariance becomes (1 + e) P + (1 + 1/e) age^2 l_v I plus the position
block of the process noise (7) over the age, with e = sqrt(tr(age^2 l_v I)
/ tr P). That bounds the covariance of the sum of two correlated errors
(for any e > 0, (x + y)(x + y)^T <= (1 + e) x x^T + (1 + 1/e) y y^T; this e
minimizes the trace); the acceleration's share of the displacement, age^2 /
2 times it, is left out (ages are below the mesh's staleness, a fraction of
a second). Static targets are not predicted at all. Then the own marginal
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

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from agents.stereo.kf import TargetKF, motion
from agents.tracking.fusion import covariance_intersection
from mesh.wire import MAX_STATE_DIM

FloatArray = npt.NDArray[np.float64]
PER_TARGET = 14
MAX_SHARED_TARGETS = 8
MAX_COORD = 1e6
MIN_VAR, MAX_VAR = 1e-14, 1e8
GATE_CHI2 = 21.11  # chi-square, 3 degrees of freedom, 99.99 %
_IU = np.triu_indices(3)
assert 3 + PER_TARGET * MAX_SHARED_TARGETS <= MAX_STATE_DIM


@dataclass(frozen=True)
class TargetShare:
    """One target's position marginal as a camera shares it."""

    mean: FloatArray  # (3,)
    cov: FloatArray  # (3, 3)
    vel: FloatArray  # (3,) velocity estimate (0 for the static model)
    vel_var: float  # largest eigenvalue of the velocity covariance

    @classmethod
    def of(cls, kf: TargetKF) -> TargetShare:
        P = kf.position_cov
        Pv = kf.U[3:6, 3:6]
        return cls(kf.z[:3].copy(), 0.5 * (P + P.T), kf.z[3:6].copy(),
                   float(max(np.linalg.eigvalsh(0.5 * (Pv + Pv.T)).max(), 0.0)))


@dataclass(frozen=True)
class Shared:
    """A camera's broadcast: its position and its targets' marginals."""

    position: FloatArray
    targets: dict[int, TargetShare]

    def pack(self) -> list[float]:
        out = [float(v) for v in self.position]
        for i, s in sorted(self.targets.items())[:MAX_SHARED_TARGETS]:
            out += [float(i), *map(float, s.mean), *map(float, s.cov[_IU]), *map(float, s.vel), float(s.vel_var)]
        return out

    @classmethod
    def unpack(cls, state: FloatArray) -> Shared | None:
        """The broadcast in a mesh state; None for one that is no camera's
        (see the module text)."""
        s = np.asarray(state, float)
        if len(s) < 3 or (len(s) - 3) % PER_TARGET or not np.all(np.isfinite(s)) or \
                np.abs(s).max(initial=0.0) > MAX_COORD:
            return None
        targets: dict[int, TargetShare] = {}
        for row in s[3:].reshape(-1, PER_TARGET):
            i = int(row[0])
            if row[0] != i or i < 0 or i in targets:
                return None
            cov = np.zeros((3, 3))
            cov[_IU] = row[4:10]
            cov = cov + np.triu(cov, 1).T
            w = np.linalg.eigvalsh(cov)
            if w[0] < MIN_VAR or w[-1] > MAX_VAR or not 0.0 <= row[13] <= MAX_VAR:
                return None
            targets[i] = TargetShare(row[1:4].copy(), cov, row[10:13].copy(), float(row[13]))
        return cls(s[:3].copy(), targets)

    @classmethod
    def of(cls, position: FloatArray, kfs: dict[int, TargetKF]) -> Shared:
        return cls(np.asarray(position, float).copy(), {i: TargetShare.of(kf) for i, kf in kfs.items()})


def predict(s: TargetShare, age_s: float, model: str) -> tuple[FloatArray, FloatArray]:
    """A teammate's position marginal `age_s` later (see the module text)."""
    if age_s <= 0 or model == "static":
        return s.mean, s.cov
    Y = age_s**2 * s.vel_var * np.eye(3)
    e = float(np.sqrt(np.trace(Y) / np.trace(s.cov))) if s.vel_var > 0 else 0.0
    cov = (1 + e) * s.cov + ((1 + 1 / e) * Y if e > 0 else 0.0) + motion(model, age_s)[1][:3, :3]
    return s.mean + age_s * s.vel, 0.5 * (cov + cov.T)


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

