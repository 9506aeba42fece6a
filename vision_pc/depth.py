"""Depth image -> 3D points in the gravity-aligned map frame (paper §IV, Fig. 3 left).

Frames (all 4x4 homogeneous, right-handed; the pose helpers are `robot.geometry`, the pinhole
model `robot.pinhole`):
- world: x forward, y left, z up (gravity-aligned; VIO keeps roll and pitch observable from gravity).
- camera (optical, as the Azure Kinect and OpenCV): x right, y down, z forward along the optical axis.
  `T_world_cam` maps camera coordinates to world coordinates.
- map: the base pose (x, y, yaw) at capture, gravity-aligned, z = world z. This is the frame of
  `vision_pc.grid.SteppableMap`; heights stay world z.

Depth is planar (the Z coordinate in the camera frame, as a ToF camera reports it) in metres; 0 or NaN
means no return. Pixel centres sit at integer coordinates: pixel (row v, column u) looks along
((u - cx) / fx, (v - cy) / fy, 1).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from robot.pinhole import Intrinsics

# ---- depth -> points -------------------------------------------------------------------------


@dataclass
class PointCloud:
    """Points of the valid pixels of one depth image, in the map frame.

    `pts` (3, N) float32 map-frame x, y, z rows; `pixel` (N,) int64 flat pixel index
    (row * W + col); `depth` (N,) float32 planar depth [m]. `points_of(pixels)` gives the map-frame
    point of any pixel of the image (in the cloud or not).
    """

    pts: np.ndarray
    pixel: np.ndarray
    depth: np.ndarray
    image_depth: np.ndarray = field(repr=False)  # (H*W,) float32
    intrinsics: Intrinsics | None = None
    T_map_cam: np.ndarray | None = field(default=None, repr=False)

    def __len__(self) -> int:
        return int(self.pixel.size)

    @property
    def xyz(self) -> np.ndarray:
        """(N, 3) view of the points."""
        return self.pts.T

    def points_of(self, pix: np.ndarray) -> np.ndarray:
        """(3, k) map-frame points of flat pixel indices (garbage where the depth is not valid)."""
        rx, ry = _ray_xy(self.intrinsics)
        R, t = self.T_map_cam[:3, :3], self.T_map_cam[:3, 3]
        d = self.image_depth[pix]
        ux, uy = rx[pix], ry[pix]
        return np.stack([(R[i, 0] * ux + R[i, 1] * uy + R[i, 2]) * d + t[i] for i in range(3)])


def depth_to_points(
    depth: np.ndarray,
    intrinsics: Intrinsics,
    T_map_cam: np.ndarray,
    min_depth_m: float = 0.0,
    max_depth_m: float = np.inf,
    box: Sequence[float] | None = None,
) -> PointCloud:
    """Back-project the valid pixels (min_depth_m < depth < max_depth_m, finite) into the map frame,
    keeping those inside `box` = (x0, x1, y0, y1, z0, z1) [m, map frame] if given (the ROI crop).

    Flat float32 arrays throughout: z of every pixel first (the height window drops the pit and
    more), then x and y of the survivors only. Gathering (N, 3) rows instead cost 3.3 ms per
    320 x 288 frame here; this is ~1 ms.
    """
    d = depth.reshape(-1).astype(np.float32, copy=False)
    rx, ry = _ray_xy(intrinsics)
    R = np.asarray(T_map_cam[:3, :3], np.float64)
    t = np.asarray(T_map_cam[:3, 3], np.float64)

    def coord(i: int, ux: np.ndarray, uy: np.ndarray, dd: np.ndarray) -> np.ndarray:
        c = ux * np.float32(R[i, 0])  # map coordinate i = (R[i] . ray) * depth + t[i]
        c += uy * np.float32(R[i, 1])
        c += np.float32(R[i, 2])
        c *= dd
        c += np.float32(t[i])
        return c

    with np.errstate(invalid="ignore"):
        ok = (
            (d > min_depth_m) & (d < max_depth_m) if math.isfinite(max_depth_m) else d > min_depth_m
        )
        if box is not None:
            z = coord(2, rx, ry, d)
            ok &= (z >= box[4]) & (z <= box[5])
            pix = np.flatnonzero(ok)
            dd, ux, uy = d[pix], rx[pix], ry[pix]
            x, y = coord(0, ux, uy, dd), coord(1, ux, uy, dd)
            keep = np.flatnonzero((x >= box[0]) & (x < box[1]) & (y >= box[2]) & (y < box[3]))
            pix = pix[keep]
            pts = np.stack([x[keep], y[keep], z[pix]])
        else:
            pix = np.flatnonzero(ok)
            dd, ux, uy = d[pix], rx[pix], ry[pix]
            pts = np.stack([coord(i, ux, uy, dd) for i in range(3)])
    return PointCloud(pts, pix, d[pix], d, intrinsics, np.asarray(T_map_cam, float))


@lru_cache(maxsize=8)
def _ray_xy(k: Intrinsics) -> tuple[np.ndarray, np.ndarray]:
    r = k.rays()
    rx, ry = np.ascontiguousarray(r[:, 0]), np.ascontiguousarray(r[:, 1])
    rx.flags.writeable = False
    ry.flags.writeable = False
    return rx, ry


def project(
    points_map: np.ndarray, intrinsics: Intrinsics, T_map_cam: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Map-frame points (..., 3) -> continuous pixel coordinates u (column), v (row) and depth Z."""
    T_cam_map = np.linalg.inv(T_map_cam)
    p = points_map @ T_cam_map[:3, :3].T + T_cam_map[:3, 3]
    z = p[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = intrinsics.fx * p[..., 0] / z + intrinsics.cx
        v = intrinsics.fy * p[..., 1] / z + intrinsics.cy
    return u, v, z
