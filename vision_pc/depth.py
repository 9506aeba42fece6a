"""Depth image -> 3D points in the gravity-aligned map frame (paper §IV, Fig. 3 left).

Frames (all 4x4 homogeneous, right-handed):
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


# ---- poses ------------------------------------------------------------------------------------


def quat_to_matrix(q_wxyz: Sequence[float]) -> np.ndarray:
    """Unit quaternion (w, x, y, z) -> 3x3 rotation matrix (normalises the input)."""
    w, x, y, z = (float(v) for v in q_wxyz)
    n = math.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / n, x / n, y / n, z / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def matrix_to_quat(R: np.ndarray) -> np.ndarray:
    """3x3 rotation matrix -> unit quaternion (w, x, y, z) with w >= 0."""
    R = np.asarray(R, dtype=float)
    t = np.trace(R)
    if t > 0:
        s = math.sqrt(t + 1.0) * 2
        q = [0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    else:
        i = int(np.argmax(np.diag(R)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = math.sqrt(max(1.0 + R[i, i] - R[j, j] - R[k, k], 1e-300)) * 2
        q = [0.0, 0.0, 0.0, 0.0]
        q[0] = (R[k, j] - R[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (R[j, i] + R[i, j]) / s
        q[1 + k] = (R[k, i] + R[i, k]) / s
    qa = np.array(q)
    qa /= np.linalg.norm(qa)
    return -qa if qa[0] < 0 else qa


def rot_x(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])


def rot_y(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1.0, 0], [-s, 0, c]])


def rot_z(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def pose_matrix(pos: Sequence[float], R_or_quat: np.ndarray | Sequence[float]) -> np.ndarray:
    """4x4 pose from a position and a 3x3 rotation or a (w, x, y, z) quaternion."""
    R = np.asarray(R_or_quat, dtype=float)
    if R.shape == (4,):
        R = quat_to_matrix(R)
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = np.asarray(pos, dtype=float)
    return T


def as_pose_matrix(pose: np.ndarray | Sequence[float]) -> np.ndarray:
    """A 4x4 pose from a 4x4 matrix or a 7-vector (x, y, z, qw, qx, qy, qz) (MuJoCo free-joint qpos)."""
    a = np.asarray(pose, dtype=float)
    if a.shape == (4, 4):
        return a.copy()
    if a.shape == (7,):
        return pose_matrix(a[:3], a[3:])
    raise ValueError(f"expected a 4x4 pose or a 7-vector (pos, quat wxyz), got shape {a.shape}")


def yaw_of(R: np.ndarray) -> float:
    """Heading of a body's x axis projected on the ground plane [rad]."""
    return math.atan2(float(R[1, 0]), float(R[0, 0]))


def base_pose_of(T_world_body: np.ndarray) -> tuple[float, float, float]:
    """The gravity-aligned base pose (x, y, yaw) of a body: the map frame of a frame captured there."""
    return (float(T_world_body[0, 3]), float(T_world_body[1, 3]), yaw_of(T_world_body[:3, :3]))


def map_from_world(base_pose_world: Sequence[float]) -> np.ndarray:
    """4x4 transform world -> map for a base pose (x, y, yaw); z passes through unchanged."""
    x, y, yaw = (float(v) for v in base_pose_world)
    T = np.eye(4)
    R = rot_z(yaw)
    T[:3, :3] = R.T
    T[:3, 3] = -R.T @ np.array([x, y, 0.0])
    return T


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
    r = _rays(k)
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
