"""Depth -> points and the frame conventions (hand-solved cases, round trips)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from robot.geometry import (
    as_pose_matrix,
    base_pose_of,
    map_from_world,
    matrix_to_quat,
    pose_matrix,
    quat_to_matrix,
    rot_x,
    rot_y,
    rot_z,
)
from robot.pinhole import Intrinsics
from vision_pc.depth import depth_to_points, project

K = Intrinsics.from_fov(320, 288, 75.0, 65.0)


def test_intrinsics_from_fov():
    assert K.cx == 159.5 and K.cy == 143.5
    assert 2 * math.degrees(math.atan(160 / K.fx)) == pytest.approx(75.0)
    r = K.rays()
    assert r.shape == (320 * 288, 3) and not r.flags.writeable
    assert r[0] == pytest.approx([-159.5 / K.fx, -143.5 / K.fy, 1.0])  # top-left pixel: left and up


@pytest.mark.parametrize("seed", range(5))
def test_quaternion_round_trip(seed):
    rng = np.random.default_rng(seed)
    R = rot_z(rng.uniform(-3, 3)) @ rot_y(rng.uniform(-1.5, 1.5)) @ rot_x(rng.uniform(-3, 3))
    q = matrix_to_quat(R)
    assert np.linalg.norm(q) == pytest.approx(1.0) and q[0] >= 0
    assert quat_to_matrix(q) == pytest.approx(R, abs=1e-12)
    T = as_pose_matrix([1.0, 2.0, 3.0, *q])
    assert T[:3, :3] == pytest.approx(R, abs=1e-12) and T[:3, 3] == pytest.approx([1, 2, 3])


def test_base_pose_and_map_frame():
    T = pose_matrix((2.0, 1.0, 0.8), rot_z(math.pi / 2) @ rot_y(0.1))
    x, y, yaw = base_pose_of(T)
    assert (x, y) == (2.0, 1.0) and yaw == pytest.approx(math.pi / 2)
    M = map_from_world((2.0, 1.0, math.pi / 2))
    p = M @ np.array([2.0, 2.0, 0.3, 1.0])  # 1 m to the world's +y = straight ahead of the base
    assert p[:3] == pytest.approx([1.0, 0.0, 0.3])


def test_depth_to_points_and_project_round_trip():
    """A camera 1 m above a floor looking straight down: every point lies on the floor."""
    T_map_cam = pose_matrix(
        (0.5, 0.0, 1.0), np.array([[0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
    )
    depth = np.full((K.height, K.width), 1.0, np.float32)
    depth[0, 0] = 0.0  # no return
    depth[0, 1] = np.nan
    depth[0, 2] = 0.1  # nearer than min_depth_m
    pc = depth_to_points(depth, K, T_map_cam, min_depth_m=0.25, max_depth_m=5.0)
    assert len(pc) == K.width * K.height - 3 and pc.pixel[0] == 3
    assert np.abs(pc.pts[2]).max() < 1e-6
    # pixel (row 0, col 3): up and left in the image = ahead (+x) and left (+y) here
    assert pc.pts[0, 0] == pytest.approx(0.5 + 143.5 / K.fy, abs=1e-5)
    assert pc.pts[1, 0] == pytest.approx(-(3 - 159.5) / K.fx, abs=1e-5)
    u, v, z = project(pc.xyz.astype(float), K, T_map_cam)
    assert u == pytest.approx(pc.pixel % K.width, abs=1e-3) and v == pytest.approx(
        pc.pixel // K.width, abs=1e-3
    )
    assert z == pytest.approx(1.0, abs=1e-5)
    assert pc.points_of(pc.pixel[:5]) == pytest.approx(pc.pts[:, :5], abs=1e-5)


def test_crop_box():
    T_map_cam = pose_matrix(
        (0.5, 0.0, 1.0), np.array([[0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
    )
    depth = np.full((K.height, K.width), 1.0, np.float32)
    pc = depth_to_points(depth, K, T_map_cam, box=(0.5, 0.7, -0.1, 0.1, -0.05, 0.05))
    x, y, _ = pc.pts
    assert len(pc) > 0 and (x >= 0.5).all() and (x < 0.7).all() and (np.abs(y) <= 0.1).all()
    assert (
        len(depth_to_points(depth, K, T_map_cam, box=(0.5, 0.7, -0.1, 0.1, 0.5, 0.6))) == 0
    )  # z window
