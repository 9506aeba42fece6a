"""A user's own depth recordings as mapping inputs, and a map written back as a point cloud.

Inputs (`stepstone map`, docs/INTERFACES.md §5):

- a 16-bit grayscale PNG of planar depth in counts of `scale_m` (millimetres by default, 0 = no
  return), read with Pillow, and its intrinsics JSON `{"fx", "fy", "cx", "cy", "width", "height"}`
  [px] (pixel centres at integer coordinates, `robot.pinhole`);
- or a point cloud in the world frame (PLY or PCD, read with open3d), seen through a virtual
  camera: each pixel takes the nearest point projecting into it (`cloud_to_depth`). The mapping
  stage labels pixels and projects cells back into the image (vision_pc/mapping.py), so a cloud
  goes through the same image path rather than a second, point-only pipeline;
- a camera pose, JSON or TOML (`read_camera_pose`): the optical frame (x right, y down, z forward)
  in the gravity-aligned world (x forward, y left, z up), either `T_world_cam` (4x4, row-major) or
  `position_m` = [x, y, z] with `pitch_deg` below the horizontal and optional `yaw_deg`.

Output: `write_map_cloud`, one point per steppable cell at its centre and plane height, coloured by
region (`REGION_COLOURS`, cycled), PLY or PCD by the file's suffix.
"""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path
from typing import Any

import numpy as np

from robot.geometry import pose_matrix, rot_y, rot_z
from robot.pinhole import Intrinsics
from shared.foxglove import decode_png16
from vision_pc.grid import SteppableMap

INTRINSICS_FIELDS = ("fx", "fy", "cx", "cy", "width", "height")
CLOUD_SUFFIXES = (".ply", ".pcd")
# the optical frame's axes in a frame with x forward, y left, z up (camera level, looking along x)
_R_LEVEL_OPTICAL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
# tab10: distinct at a glance in any PLY viewer; region k takes colour k mod 10
REGION_COLOURS = np.array(
    [
        (0.12, 0.47, 0.71),
        (1.00, 0.50, 0.05),
        (0.17, 0.63, 0.17),
        (0.84, 0.15, 0.16),
        (0.58, 0.40, 0.74),
        (0.55, 0.34, 0.29),
        (0.89, 0.47, 0.76),
        (0.50, 0.50, 0.50),
        (0.74, 0.74, 0.13),
        (0.09, 0.75, 0.81),
    ]
)


class RecordingError(ValueError):
    """Unusable recording input; `field` is the flag (or flag and file field) at fault."""

    def __init__(self, field: str, message: str):
        super().__init__(f"{field}: {message}")
        self.field = field


def _read_doc(path: str | Path, flag: str) -> dict[str, Any]:
    """A JSON or TOML (by suffix) document that must be a table."""
    p = Path(path)
    try:
        text = p.read_text()
    except FileNotFoundError:
        raise RecordingError(flag, f"no such file {p}") from None
    except (OSError, UnicodeDecodeError) as e:
        raise RecordingError(flag, f"cannot read {p}: {e}") from None
    try:
        doc = tomllib.loads(text) if p.suffix == ".toml" else json.loads(text)
    except (tomllib.TOMLDecodeError, json.JSONDecodeError) as e:
        kind = "TOML" if p.suffix == ".toml" else "JSON"
        raise RecordingError(flag, f"{p} is not valid {kind}: {e}") from None
    if not isinstance(doc, dict):
        raise RecordingError(flag, f"{p}: expected an object with named fields")
    return doc


def _number(doc: dict[str, Any], key: str, where: str, positive: bool = False) -> float:
    v = doc.get(key)
    if v is None:
        raise RecordingError(f"{where} field {key!r}", "missing")
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise RecordingError(f"{where} field {key!r}", f"must be a finite number, got {v!r}")
    if positive and v <= 0:
        raise RecordingError(f"{where} field {key!r}", f"must be > 0, got {v!r}")
    return float(v)


def intrinsics_from_doc(doc: dict[str, Any], where: str = "--intrinsics") -> Intrinsics:
    """`Intrinsics` from {"fx", "fy", "cx", "cy", "width", "height"}; unknown fields are refused."""
    extra = sorted(set(doc) - set(INTRINSICS_FIELDS))
    if extra:
        raise RecordingError(
            f"{where} field {extra[0]!r}", f"unknown (expected {', '.join(INTRINSICS_FIELDS)})"
        )
    for key in ("width", "height"):
        v = doc.get(key)
        if v is not None and (isinstance(v, bool) or not isinstance(v, int) or v <= 0):
            raise RecordingError(f"{where} field {key!r}", f"must be an integer > 0, got {v!r}")
    fx, fy = (_number(doc, k, where, positive=True) for k in ("fx", "fy"))
    cx, cy = (_number(doc, k, where) for k in ("cx", "cy"))
    w, h = (int(_number(doc, k, where, positive=True)) for k in ("width", "height"))
    return Intrinsics(w, h, fx, fy, cx, cy)


def read_intrinsics(path: str | Path, flag: str = "--intrinsics") -> Intrinsics:
    """The intrinsics JSON (or TOML) file of a depth recording."""
    return intrinsics_from_doc(_read_doc(path, flag), f"{flag} {path}")


def read_depth_png(
    path: str | Path, k: Intrinsics, scale_m: float = 0.001, flag: str = "--depth"
) -> np.ndarray:
    """(H, W) float32 planar depth [m] of a 16-bit grayscale PNG in counts of `scale_m`."""
    p = Path(path)
    try:
        data = p.read_bytes()
    except FileNotFoundError:
        raise RecordingError(flag, f"no such file {p}") from None
    except OSError as e:
        raise RecordingError(flag, f"cannot read {p}: {e}") from None
    try:
        counts = decode_png16(data)
    except ValueError as e:
        raise RecordingError(flag, f"{p}: {e} (depth must be a 16-bit grayscale PNG)") from None
    if counts.shape != k.shape:
        raise RecordingError(
            flag,
            f"{p} is {counts.shape[1]} x {counts.shape[0]} px but the intrinsics say width "
            f"{k.width}, height {k.height}",
        )
    if not (counts > 0).any():
        raise RecordingError(flag, f"{p} has no valid pixel (all 0)")
    return counts.astype(np.float32) * np.float32(scale_m)


def optical_pose(
    position_m: tuple[float, float, float], pitch_deg: float, yaw_deg: float = 0.0
) -> np.ndarray:
    """4x4 optical frame at `position_m`, looking along `yaw_deg`, pitched `pitch_deg` down."""
    R = rot_z(math.radians(yaw_deg)) @ rot_y(math.radians(pitch_deg)) @ _R_LEVEL_OPTICAL
    return pose_matrix(position_m, R)


def camera_pose_from_doc(doc: dict[str, Any], where: str = "--camera-pose") -> np.ndarray:
    """The camera pose of a document: `T_world_cam` (4x4), or `position_m` + `pitch_deg`
    [+ `yaw_deg`]."""
    if "T_world_cam" in doc:
        extra = sorted(set(doc) - {"T_world_cam"})
        if extra:
            raise RecordingError(f"{where} field {extra[0]!r}", "not allowed with 'T_world_cam'")
        try:
            T = np.asarray(doc["T_world_cam"], dtype=float)
        except (TypeError, ValueError):
            T = np.zeros(0)
        if T.shape != (4, 4) or not np.isfinite(T).all():
            raise RecordingError(f"{where} field 'T_world_cam'", "must be a 4x4 array of numbers")
        R = T[:3, :3]
        if np.abs(R.T @ R - np.eye(3)).max() > 1e-3 or np.linalg.det(R) < 0:
            raise RecordingError(f"{where} field 'T_world_cam'", "rotation is not a rotation")
        if np.abs(T[3] - (0.0, 0.0, 0.0, 1.0)).max() > 1e-9:
            raise RecordingError(f"{where} field 'T_world_cam'", "last row must be 0 0 0 1")
        return T
    extra = sorted(set(doc) - {"position_m", "pitch_deg", "yaw_deg"})
    if extra:
        raise RecordingError(
            f"{where} field {extra[0]!r}",
            "unknown (expected T_world_cam, or position_m, pitch_deg and yaw_deg)",
        )
    pos = doc.get("position_m")
    if pos is None:
        raise RecordingError(f"{where} field 'position_m'", "missing (or give 'T_world_cam')")
    if (
        not isinstance(pos, list)
        or len(pos) != 3
        or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in pos)
        or not all(math.isfinite(v) for v in pos)
    ):
        raise RecordingError(f"{where} field 'position_m'", f"must be [x, y, z] in m, got {pos!r}")
    pitch = _number(doc, "pitch_deg", where)
    yaw = _number(doc, "yaw_deg", where) if "yaw_deg" in doc else 0.0
    if not -90.0 <= pitch <= 90.0:
        raise RecordingError(f"{where} field 'pitch_deg'", f"must be in [-90, 90], got {pitch}")
    return optical_pose((float(pos[0]), float(pos[1]), float(pos[2])), pitch, yaw)


def read_camera_pose(path: str | Path, flag: str = "--camera-pose") -> np.ndarray:
    """The camera pose file (JSON, or TOML by its .toml suffix) as a 4x4 optical frame in world."""
    return camera_pose_from_doc(_read_doc(path, flag), f"{flag} {path}")


def read_cloud(path: str | Path, flag: str = "--cloud") -> np.ndarray:
    """(N, 3) float64 points of a PLY or PCD file (open3d), non-finite points dropped."""
    import open3d as o3d  # lazy: 1-2 s to import, and only the cloud path needs it

    p = Path(path)
    if p.suffix.lower() not in CLOUD_SUFFIXES:
        raise RecordingError(flag, f"{p}: expected a .ply or .pcd file")
    if not p.is_file():
        raise RecordingError(flag, f"no such file {p}")
    pcd = o3d.io.read_point_cloud(str(p), remove_nan_points=True, remove_infinite_points=True)
    pts = np.asarray(pcd.points, dtype=np.float64)
    if pts.size == 0:  # open3d answers an unreadable file with an empty cloud and a warning
        raise RecordingError(flag, f"{p}: no points read (not a point cloud, or empty)")
    return pts


def cloud_to_depth(
    points_world: np.ndarray,
    k: Intrinsics,
    T_world_cam: np.ndarray,
    min_depth_m: float = 0.0,
    max_depth_m: float = math.inf,
) -> np.ndarray:
    """(H, W) float32 planar depth [m] of world points seen by a virtual pinhole camera: each pixel
    takes the nearest point whose projection rounds to it (0 where none does)."""
    p = np.asarray(points_world, dtype=np.float64).reshape(-1, 3)
    T_cam_world = np.linalg.inv(T_world_cam)
    q = p @ T_cam_world[:3, :3].T + T_cam_world[:3, 3]
    z = q[:, 2]
    keep = (z > max(min_depth_m, 1e-6)) & (z <= max_depth_m)
    q, z = q[keep], z[keep]
    u = np.rint(k.fx * q[:, 0] / z + k.cx).astype(np.int64)
    v = np.rint(k.fy * q[:, 1] / z + k.cy).astype(np.int64)
    inside = (u >= 0) & (u < k.width) & (v >= 0) & (v < k.height)
    pix, z = v[inside] * k.width + u[inside], z[inside]
    order = np.lexsort((z, pix))  # by pixel, nearest first
    pix, z = pix[order], z[order]
    first = np.ones(pix.size, bool)
    first[1:] = pix[1:] != pix[:-1]
    depth = np.zeros(k.width * k.height, np.float32)
    depth[pix[first]] = z[first]
    return depth.reshape(k.shape)


def map_cells(m: SteppableMap) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3) world points of the steppable cells (centre, plane height) and their (N,) region."""
    if m.region.size == 0:
        return np.zeros((0, 3)), np.zeros(0, np.int64)
    i, j = np.nonzero(m.region >= 0)
    xy = m.cells_to_world(i, j)
    pts = np.column_stack([xy, m.height[i, j].astype(np.float64)])
    return pts, m.region[i, j].astype(np.int64)


def write_map_cloud(m: SteppableMap, path: str | Path) -> int:
    """Write the steppable cells as a point cloud coloured by region (PLY or PCD by suffix);
    the number of points written. OSError if open3d cannot write the file."""
    import open3d as o3d

    pts, reg = map_cells(m)
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    pcd.colors = o3d.utility.Vector3dVector(REGION_COLOURS[reg % len(REGION_COLOURS)])
    if not o3d.io.write_point_cloud(str(path), pcd):
        raise OSError(f"open3d could not write {path}")
    return len(pts)
