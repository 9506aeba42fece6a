"""Frames and rotations: 4x4 poses, quaternions (w, x, y, z), yaw, and the one angle wrap.

Frames are right-handed, world x forward, y left, z up. These are plain numpy (no scipy): the
same formulas as before the move, so that lockstep runs stay bit for bit what they were.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

TWO_PI = 2.0 * math.pi


def wrap_angle(a: np.ndarray | float) -> np.ndarray | float:
    """Angle(s) wrapped to [-pi, pi) (a float stays a float: the 500 Hz tick uses it)."""
    if isinstance(a, float):
        return (a + math.pi) % TWO_PI - math.pi
    return (np.asarray(a) + math.pi) % TWO_PI - math.pi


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


def rows_to_quat(m: Sequence[Sequence[float]]) -> tuple[float, float, float, float]:
    """`matrix_to_quat` of a rotation given as 3 rows of floats, in plain floats: a few us where
    numpy's small-array calls cost ~50 us (the log writer's thread, per `/tf` frame)."""
    (a, b, c), (d, e, f), (g, h, i) = m
    tr = a + e + i
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = (0.25 * s, (h - f) / s, (c - g) / s, (d - b) / s)
    elif a >= e and a >= i:
        s = 2.0 * math.sqrt(max(1.0 + a - e - i, 1e-300))
        q = ((h - f) / s, 0.25 * s, (b + d) / s, (c + g) / s)
    elif e >= i:
        s = 2.0 * math.sqrt(max(1.0 + e - a - i, 1e-300))
        q = ((c - g) / s, (b + d) / s, 0.25 * s, (f + h) / s)
    else:
        s = 2.0 * math.sqrt(max(1.0 + i - a - e, 1e-300))
        q = ((d - b) / s, (c + g) / s, (f + h) / s, 0.25 * s)
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    n = -n if q[0] < 0.0 else n
    return (q[0] / n, q[1] / n, q[2] / n, q[3] / n)


def rot_x(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])


def rot_y(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1.0, 0], [-s, 0, c]])


def rot_z(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def rpy(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll)."""
    return rot_z(yaw) @ rot_y(pitch) @ rot_x(roll)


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
