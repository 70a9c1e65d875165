"""Several trackers: what each shares over the mesh, and how it uses what the
others share (the paper has one robot; this is camnet's extension).

What a tracker broadcasts (its mesh state, 20 numbers): its pose estimate
(x, y, 0, theta: the mesh's states start with a 3-D position), its own
EKF's marginal of the target, mean (x, y, vx, vy) and covariance (the 10
entries of the upper triangle), and the control it chose, stamped with the
time of the estimate. A teammate's pose is predicted with that control to
the step the own control is for (`teammate_pose`).

What a tracker believes of what it hears (`Shared.unpack`): a state of the
wrong size, non-finite, with a position outside the workspace (plus
`MARGIN_M`), a speed above `MAX_SPEED_MPS` or a covariance that is not
positive definite with eigenvalues in [`MIN_VAR`, `MAX_VAR`] is no
tracker's and is dropped. A teammate's marginal that contradicts the own
one (squared Mahalanobis distance of the means above `GATE_CHI2`, the
chi-square 99.99 % point for 4 degrees of freedom) is left out of the
fusion (`team_estimate` says which), so one faulty tracker cannot pull the
team's estimate away.

The team estimate. A tracker predicts each teammate's marginal to the
present with the target model (41)-(42) and fuses it with its own by
covariance intersection (`fusion.covariance_intersection`), one teammate at a
time. The fusion is recomputed every step from the own filter and the
current mesh table and never fed back as a measurement, so an estimate that
arrives twice (relayed over several hops, or the same frame heard again)
changes nothing, and CI stays consistent whatever the unknown correlation of
the trackers' errors (they watch the same target, and a tracker that took a
teammate's estimate, below, passes it on).

Taking a teammate's estimate. When the own marginal is much worse than the
team's (trace of the position block above `ADOPT_RATIO` times the team's,
e.g. a tracker that has not seen the target for a while), the tracker
replaces the target block of its joint EKF with the team estimate and zeroes
the robot-target cross-covariance: the adopted estimate came from the
others' sensing, not from this robot's pose. Replacing, not adding, keeps
information from being counted twice; it keeps the joint filter's
linearization near the target when the tracker sees it again.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from camnet.agents.tracking.ekf import JointEKF
from camnet.agents.tracking.fusion import covariance_intersection, from_upper, upper
from camnet.agents.tracking.models import Phi_t, Q_t, propagate_robot

FloatArray = npt.NDArray[np.float64]
SHARED_DIM = 20
ADOPT_RATIO = 4.0
MARGIN_M = 10.0
MAX_SPEED_MPS = 50.0
MIN_VAR, MAX_VAR = 1e-9, 1e8  # [m^2, (m/s)^2]
GATE_CHI2 = 23.51  # chi-square, 4 degrees of freedom, 99.99 %


@dataclass(frozen=True)
class Shared:
    """A tracker's broadcast: pose estimate and its target marginal."""

    pose: FloatArray  # (x, y, theta)
    mean: FloatArray  # (x, y, vx, vy)
    cov: FloatArray  # 4 x 4
    u: FloatArray  # the control it chose (v, omega)

    def pack(self) -> list[float]:
        return [float(self.pose[0]), float(self.pose[1]), 0.0, float(self.pose[2]),
                *map(float, self.mean), *upper(self.cov), *map(float, self.u)]

    @classmethod
    def unpack(cls, state: FloatArray, half_width: float) -> Shared | None:
        """The broadcast in a mesh state; None for one that is no tracker's
        (see the module text)."""
        s = np.asarray(state, float)
        if len(s) != SHARED_DIM or not np.all(np.isfinite(s)):
            return None
        bound = half_width + MARGIN_M
        if max(abs(s[0]), abs(s[1]), abs(s[4]), abs(s[5])) > bound or np.hypot(s[6], s[7]) > MAX_SPEED_MPS:
            return None
        cov = from_upper(s[8:18], 4)
        w = np.linalg.eigvalsh(cov)
        if w[0] < MIN_VAR or w[-1] > MAX_VAR:
            return None
        return cls(np.array([s[0], s[1], s[3]]), s[4:8].copy(), cov, s[18:20].copy())

    @classmethod
    def of(cls, ekf: JointEKF, u: FloatArray) -> Shared:
        return cls(ekf.q[:3].copy(), ekf.q[3:].copy(), 0.5 * (ekf.P[3:, 3:] + ekf.P[3:, 3:].T),
                   np.asarray(u, float).copy())


def teammate_pose(shared: Shared, ahead_s: float) -> FloatArray:
    """A teammate's pose `ahead_s` after its estimate, driven by its control
    (the unicycle (2), in steps of at most 0.1 s)."""
    q = shared.pose.copy()
    n = max(1, int(np.ceil(ahead_s / 0.1)))
    for _ in range(n if ahead_s > 0 else 0):
        q = propagate_robot(q, shared.u, ahead_s / n)
    return q


def predict(mean: FloatArray, cov: FloatArray, age_s: float, sigma: float) -> tuple[FloatArray, FloatArray]:
    """The target marginal `age_s` later, by (41)-(42)."""
    if age_s <= 0:
        return mean, cov
    F = Phi_t(age_s)
    return F @ mean, F @ cov @ F.T + Q_t(age_s, sigma)


def team_estimate(own: Shared, others: list[tuple[Shared, float]],
                  sigma: float) -> tuple[FloatArray, FloatArray, int]:
    """The own target marginal fused with each teammate's (predicted over
    its age [s]) by covariance intersection; and how many teammates' were
    left out for contradicting the own (the gate in the module text)."""
    mean, cov = own.mean, own.cov
    gated = 0
    for other, age_s in others:
        b, B = predict(other.mean, other.cov, age_s, sigma)
        d = b - own.mean
        if float(d @ np.linalg.solve(own.cov + B, d)) > GATE_CHI2:
            gated += 1
            continue
        mean, cov, _ = covariance_intersection(mean, cov, b, B)
    return mean, cov, gated


def adopt_if_better(ekf: JointEKF, mean: FloatArray, cov: FloatArray) -> bool:
    """Take the team's target estimate into the joint EKF when the own is
    much worse (see the module text). True if it did."""
    if not (np.all(np.isfinite(mean)) and np.all(np.isfinite(cov))):
        return False
    if np.trace(ekf.P[3:5, 3:5]) <= ADOPT_RATIO * np.trace(cov[:2, :2]):
        return False
    ekf.q[3:] = mean
    ekf.P[3:, 3:] = cov
    ekf.P[:3, 3:] = 0.0
    ekf.P[3:, :3] = 0.0
    return True
