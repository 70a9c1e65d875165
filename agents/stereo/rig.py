"""The stereo rig of Freundlich et al. §II-§III and §V-A: projection (20),
quantization, triangulation (1)-(2), the measurement Jacobian (11), the
measurement covariance (13) and the visibility set S.

Camera frame: x along the baseline, y down the image, z the viewing
direction; the left camera at (-b/2, 0, 0), the right at (+b/2, 0, 0), both
looking along +z with focal length f [pixels]. Pixel coordinates are
measured from the principal point, pixel centres at the integers (not
printed; `quantize` rounds to them). The world-from-camera rotation R and
position r place the rig: x = R p + r (2).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class StereoRig:
    """Baseline b [m or baselines], focal length f and image width w [pixels]."""

    b: float
    f: float
    w: float

    @classmethod
    def from_fov(cls, b: float, width_px: float, fov_deg: float = 70.0) -> StereoRig:
        """§V-A: a square sensor of `width_px` with a `fov_deg` field of view:
        tan(fov / 2) = (w / 2) / f."""
        return cls(b, width_px / (2.0 * math.tan(math.radians(fov_deg) / 2.0)), width_px)

    def project(self, p: FloatArray) -> FloatArray:
        """(20): the pixels (x_L, x_R, y) of a point p in the camera frame."""
        x, y, z = np.asarray(p, float)
        return (self.f / z) * np.array([x + self.b / 2.0, x - self.b / 2.0, y])

    def triangulate(self, px: FloatArray) -> FloatArray:
        """(1): the point p in the camera frame from pixels (x_L, x_R, y)."""
        xl, xr, y = np.asarray(px, float)
        return (self.b / (xl - xr)) * np.array([(xl + xr) / 2.0, y, self.f])

    def jacobian(self, px: FloatArray) -> FloatArray:
        """(11): dp/d(x_L, x_R, y) at pixels px."""
        xl, xr, y = np.asarray(px, float)
        d = xl - xr
        return (self.b / d**2) * np.array([[-xr, xl, 0.0], [-y, y, d], [-self.f, self.f, 0.0]])

    def jacobian_at(self, p: FloatArray) -> FloatArray:
        """(11) at the pixels (20) of p, written in p: z/(f b) [[-(x - b/2),
        x + b/2, 0], [-y, y, b], [-z, z, 0]] (the NBV step differentiates it)."""
        x, y, z = np.asarray(p, float)
        b = self.b
        return (z / (self.f * b)) * np.array([[-(x - b / 2.0), x + b / 2.0, 0.0], [-y, y, b], [-z, z, 0.0]])

    def jacobian_at_derivatives(self, p: FloatArray) -> list[FloatArray]:
        """d J(p) / d[p]_j for j = x, y, z (the chain (19) through (20), in closed form)."""
        x, y, z = np.asarray(p, float)
        b, c = self.b, 1.0 / (self.f * self.b)
        dx = c * z * np.array([[-1.0, 1.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
        dy = c * z * np.array([[0.0, 0.0, 0.0], [-1.0, 1.0, 0.0], [0.0, 0.0, 0.0]])
        dz = c * np.array([[-(x - b / 2.0), x + b / 2.0, 0.0], [-y, y, b], [-2.0 * z, 2.0 * z, 0.0]])
        return [dx, dy, dz]

    def covariance(self, R: FloatArray, J: FloatArray, Q: FloatArray) -> FloatArray:
        """(13): Sigma = R J Q J^T R^T, the world-frame covariance of a triangulated point."""
        S = R @ J @ Q @ J.T @ R.T
        return 0.5 * (S + S.T)

    def in_view(self, p: FloatArray) -> bool:
        """p in S (§V-A): inside both cameras' pyramids,
        |x| <= (w z - b f) / (2 f), |y| <= w z / (2 f), z > b f / w."""
        x, y, z = np.asarray(p, float)
        return bool(z > self.b * self.f / self.w and abs(x) <= (self.w * z - self.b * self.f) / (2.0 * self.f)
                    and abs(y) <= self.w * z / (2.0 * self.f))


def quantize(px: FloatArray) -> FloatArray:
    """Pixels rounded to the nearest pixel centre (§V: "all pixels rounded to integers")."""
    return np.round(np.asarray(px, float))
