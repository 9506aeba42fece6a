"""The depth camera's pinhole model: intrinsics of a depth image and its pixels' rays.

Pixel centres sit at integer coordinates: pixel (row v, column u) looks along ((u - cx) / fx,
(v - cy) / fy, 1) in the optical frame (x right, y down, z forward, as the Azure Kinect and OpenCV).
Used by the simulated camera (sim) and by mapping (vision_pc) alike.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics of a depth image of `height` x `width` pixels [px]."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    @classmethod
    def from_fov(cls, width: int, height: int, fov_h_deg: float, fov_v_deg: float) -> Intrinsics:
        """Centred principal point; the FOV spans the outer edges of the outer pixels."""
        fx = (width / 2.0) / math.tan(math.radians(fov_h_deg) / 2.0)
        fy = (height / 2.0) / math.tan(math.radians(fov_v_deg) / 2.0)
        return cls(int(width), int(height), fx, fy, (width - 1) / 2.0, (height - 1) / 2.0)

    @property
    def shape(self) -> tuple[int, int]:
        return (self.height, self.width)

    def is_sane(self) -> bool:
        v = (self.fx, self.fy, self.cx, self.cy)
        return (
            self.width > 0
            and self.height > 0
            and all(math.isfinite(x) for x in v)
            and self.fx > 0
            and self.fy > 0
        )

    def rays(self) -> np.ndarray:
        """(H*W, 3) float32 rays (x/z, y/z, 1) of the pixels in row-major order (cached, read-only)."""
        return _rays(self)


@lru_cache(maxsize=8)
def _rays(k: Intrinsics) -> np.ndarray:
    u = (np.arange(k.width, dtype=np.float64) - k.cx) / k.fx
    v = (np.arange(k.height, dtype=np.float64) - k.cy) / k.fy
    r = np.empty((k.height, k.width, 3), np.float32)
    r[..., 0] = u[None, :]
    r[..., 1] = v[:, None]
    r[..., 2] = 1.0
    r = r.reshape(-1, 3)
    r.flags.writeable = False
    return r
