"""The plain open3d mapping pipeline that `stepstone bench mapping --reference` times beside ours.

What a robotics engineer would write first for paper §IV with open3d: the frame's points in the
map frame, `voxel_down_sample` at the grid resolution, a crop to the region of interest,
`segment_plane` (RANSAC, open3d's default 100 iterations) up to five times on what is left (or until
the planes found get small: the recipe NOTES.md measured at ~46 ms on a 78k-point stepping-stone
cloud), planes steeper
than the map's tilt limit dropped, the inliers of the others rasterised into a grid of region ids.
It is a yardstick for speed: it has none of the care that keeps stones a few centimetres apart in
height from merging into one tilted plane (NOTES.md), so its maps are not compared, only its time.
"""

from __future__ import annotations

import math

import numpy as np
import open3d as o3d

from robot.geometry import map_from_world
from robot.pinhole import Intrinsics
from vision_pc.depth import depth_to_points
from vision_pc.mapping import MappingConfig


def reference_map(
    depth: np.ndarray,
    intrinsics: Intrinsics,
    camera_pose_world: np.ndarray,
    base_pose_world: tuple[float, float, float],
    cfg: MappingConfig | None = None,
    max_planes: int = 5,
    min_plane_points: int = 200,
    ransac_iterations: int = 100,
) -> np.ndarray:
    """(ny, nx) int16 region ids (-1: none) of one frame, by the plain open3d pipeline."""
    cfg = cfg or MappingConfig()
    res = cfg.resolution_m
    T_map_cam = map_from_world(base_pose_world) @ np.asarray(camera_pose_world, float)
    cloud = depth_to_points(depth, intrinsics, T_map_cam, cfg.min_depth_m, cfg.max_depth_m)
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(cloud.xyz.astype(np.float64)))
    pcd = pcd.voxel_down_sample(res)
    lo = (cfg.roi_x_m[0], cfg.roi_y_m[0], -10.0)
    hi = (cfg.roi_x_m[1], cfg.roi_y_m[1], 10.0)
    pcd = pcd.crop(o3d.geometry.AxisAlignedBoundingBox(lo, hi))
    ny = round((cfg.roi_y_m[1] - cfg.roi_y_m[0]) / res)
    nx = round((cfg.roi_x_m[1] - cfg.roi_x_m[0]) / res)
    region = np.full((ny, nx), -1, np.int16)
    cos_tilt = math.cos(math.radians(cfg.segmentation.max_tilt_deg))
    rest, rid = pcd, 0
    for _ in range(max_planes):
        if len(rest.points) < min_plane_points:
            break
        model, inliers = rest.segment_plane(
            distance_threshold=cfg.segmentation.plane_tol_m,
            ransac_n=3,
            num_iterations=ransac_iterations,
        )
        if len(inliers) < min_plane_points:
            break
        plane = rest.select_by_index(inliers)
        rest = rest.select_by_index(inliers, invert=True)
        normal = np.asarray(model[:3], float)
        if abs(normal[2]) / max(float(np.linalg.norm(normal)), 1e-12) < cos_tilt:
            continue  # a wall, a riser: not terrain
        p = np.asarray(plane.points)
        j = ((p[:, 0] - cfg.roi_x_m[0]) / res).astype(np.intp)
        i = ((p[:, 1] - cfg.roi_y_m[0]) / res).astype(np.intp)
        ok = (i >= 0) & (i < ny) & (j >= 0) & (j < nx)
        region[i[ok], j[ok]] = rid
        rid += 1
    return region
