"""Simulated depth camera and VIO: geometry against hand-solved scenes, the two back-ends against
each other, the noise model's statistics, world-state updates."""

from __future__ import annotations

import math

import numpy as np
import pytest

from robot.geometry import base_pose_of, pose_matrix, rot_z
from robot.pinhole import Intrinsics
from sim.camera import (
    CameraConfig,
    DepthCamera,
    DepthNoiseConfig,
    SimulatedVio,
    VioConfig,
    apply_depth_noise,
    standing_torso_pose,
)
from sim.course import parse_course
from sim.courses import BUILTIN
from vision_pc.depth import project

FLAT = BUILTIN["flat"](0)
# a floor wider than the view: every pixel has a return
FLOOR = parse_course(
    {
        "name": "floor",
        "start": {"x": 0.0, "y": 0.0},
        "goal": {"x": 1.0},
        "blocks": [{"id": "floor", "center": [0.0, 0.0, -0.05], "size": [20.0, 20.0, 0.1]}],
    }
)


def back_project(depth: np.ndarray, k: Intrinsics, T_world_cam: np.ndarray) -> np.ndarray:
    """(N, 3) world points of the pixels with a return."""
    v, u = np.nonzero(depth > 0)
    z = depth[v, u]
    p = np.stack([(u - k.cx) / k.fx * z, (v - k.cy) / k.fy * z, z], axis=1)
    return p @ T_world_cam[:3, :3].T + T_world_cam[:3, 3]


@pytest.fixture(scope="module")
def ideal_cam():
    cam = DepthCamera(FLOOR, CameraConfig.ideal())
    yield cam
    cam.close()


def test_defaults_are_kinect_nfov_binned():
    cfg = CameraConfig()
    k = cfg.intrinsics
    assert (k.width, k.height) == (320, 288) and cfg.rate_hz == 15.0 and cfg.vio.rate_hz == 200.0
    assert math.degrees(2 * math.atan(k.width / 2 / k.fx)) == pytest.approx(75.0)
    assert math.degrees(2 * math.atan(k.height / 2 / k.fy)) == pytest.approx(65.0)
    assert cfg.noise.enabled and not CameraConfig.ideal().noise.enabled


def test_flat_floor_back_projects_onto_the_floor(ideal_cam):
    """Every pixel's return lies on z = 0: intrinsics, pixel order and the pose convention agree."""
    T = standing_torso_pose(0.3, -0.2, 0.4)
    img = ideal_cam.render(T)
    assert img.depth.shape == (288, 320) and img.depth.dtype == np.float32
    assert (img.depth > 0).all()
    p = back_project(img.depth, img.intrinsics, img.camera_pose_world_true)
    assert np.abs(p[:, 2]).max() < 1e-3
    # the top rows look farther ahead than the bottom rows (camera pitched down, image not flipped)
    assert img.depth[0].mean() > img.depth[-1].mean() * 1.5
    assert img.base_pose_world_true == pytest.approx((0.3, -0.2, 0.4))


@pytest.mark.parametrize("torso_height_m", [0.75, 0.85])
def test_default_mount_sees_the_region_of_interest(ideal_cam, torso_height_m):
    """0.1 m .. 2 m ahead of the base and +-0.5 m across are in view for torso heights 0.75-0.85 m."""
    T = standing_torso_pose(0.0, 0.0, 0.0, height_m=torso_height_m)
    T_cam = ideal_cam.camera_pose(T)
    xs, ys = np.meshgrid(np.linspace(0.1, 2.0, 20), np.linspace(-0.5, 0.5, 11))
    pts = np.stack([xs.ravel(), ys.ravel(), np.zeros(xs.size)], axis=1)
    u, v, z = project(pts, ideal_cam.intrinsics, T_cam)
    k = ideal_cam.intrinsics
    assert (z > 0).all() and (u >= -0.5).all() and (u <= k.width - 0.5).all()
    assert (v >= -0.5).all() and (v <= k.height - 0.5).all()


def test_mount_is_configurable():
    cfg = CameraConfig.ideal(mount_offset_m=(0.1, 0.05, 0.3), mount_pitch_deg=45.0)
    T = cfg.T_torso_cam()
    assert T[:3, 3] == pytest.approx([0.1, 0.05, 0.3])
    optical_axis = T[:3, 2]  # camera z in the torso frame
    assert math.degrees(math.atan2(-optical_axis[2], optical_axis[0])) == pytest.approx(45.0)
    assert T[:3, 0] == pytest.approx([0.0, -1.0, 0.0])  # image x points to the robot's right


def test_raycast_matches_egl():
    course = BUILTIN["stepping-stones"](0)
    cams = {}
    for backend in ("egl", "raycast"):
        try:
            cams[backend] = DepthCamera(course, CameraConfig.ideal(backend=backend))
        except RuntimeError:
            pytest.skip("no EGL here")
    T = standing_torso_pose(0.5, 0.05, 0.1)
    a, b = (cams[k].render(T).depth for k in ("egl", "raycast"))
    for c in cams.values():
        c.close()
    assert cams["egl"].backend == "egl" and cams["raycast"].backend == "raycast"
    both = (a > 0) & (b > 0)
    assert both.mean() > 0.99
    close = np.abs(a - b)[both] < 1e-3
    assert close.mean() > 0.999  # only pixels exactly on a depth edge differ


def test_auto_backend_falls_back_or_renders():
    cam = DepthCamera(FLOOR, CameraConfig.ideal(backend="auto"))
    assert cam.backend in ("egl", "raycast")
    assert (cam.render(standing_torso_pose(0, 0, 0)).depth > 0).all()
    cam.close()


def test_moving_a_block_changes_the_image():
    course = BUILTIN["moving-stone"](0)
    ev = course.events[0]
    b = course.block(ev.block)
    with DepthCamera(course, CameraConfig.ideal()) as cam:
        assert cam.movable_blocks() == [b.id]
        T = standing_torso_pose(b.center[0] - 0.8, 0.0, 0.0)
        d0 = cam.render(T).depth
        cam.set_block_pose(b.id, np.add(b.center, ev.delta))
        d1 = cam.render(T).depth
        cam.set_block_pose(b.id, b.center)
        d2 = cam.render(T).depth
        with pytest.raises(KeyError):
            cam.set_block_pose("start", (0, 0, 0))  # static
        with pytest.raises(KeyError):
            cam.set_block_pose("nope", (0, 0, 0))
    assert (np.abs(d1 - d0) > 0.05).sum() > 500
    assert np.array_equal(d0, d2)


def test_tilted_block_renders_tilted():
    """scene.py rotates blocks by their tilt: the top's points fit a plane of that tilt."""
    roll, pitch = math.radians(10.0), math.radians(-6.0)
    doc = {
        "name": "tilt",
        "start": {"x": 0.0, "y": 0.0},
        "goal": {"x": 1.0},
        "blocks": [
            {"id": "start", "center": [-0.235, 0.0, -0.05], "size": [0.73, 0.8, 0.1]},
            {"id": "t", "center": [0.9, 0.0, -0.1], "size": [0.5, 0.5, 0.2], "tilt": [roll, pitch]},
        ],
    }
    course = parse_course(doc, allow_tilt=True)
    with DepthCamera(course, CameraConfig.ideal()) as cam:
        img = cam.render(standing_torso_pose(0.0, 0.0, 0.0))
    p = back_project(img.depth, img.intrinsics, img.camera_pose_world_true)
    sel = (np.abs(p[:, 0] - 0.9) < 0.15) & (np.abs(p[:, 1]) < 0.15)
    A = np.column_stack([p[sel, 0], p[sel, 1], np.ones(sel.sum())])
    a, b, _ = np.linalg.lstsq(A, p[sel, 2], rcond=None)[0]
    n = np.array([-a, -b, 1.0]) / math.sqrt(a * a + b * b + 1)
    R = (
        rot_z(0.0)
        @ np.array(
            [
                [math.cos(pitch), 0, math.sin(pitch)],
                [0, 1, 0],
                [-math.sin(pitch), 0, math.cos(pitch)],
            ]
        )
        @ np.array(
            [[1, 0, 0], [0, math.cos(roll), -math.sin(roll)], [0, math.sin(roll), math.cos(roll)]]
        )
    )
    assert n == pytest.approx(R[:, 2], abs=1e-3)


# ---- noise model ------------------------------------------------------------------------------


def test_noise_off_is_exact(ideal_cam):
    T = standing_torso_pose(0.0, 0.0, 0.0)
    z = ideal_cam.render_exact(ideal_cam.camera_pose(T))
    out = apply_depth_noise(z, DepthNoiseConfig.off(), np.random.default_rng(0))
    assert np.array_equal(out, z) and out is not z


def test_gaussian_noise_follows_the_range_model(ideal_cam):
    T = standing_torso_pose(0.0, 0.0, 0.0)
    z = ideal_cam.render_exact(ideal_cam.camera_pose(T))
    cfg = DepthNoiseConfig(
        sigma_m=0.002,
        sigma_per_m=0.003,
        flying_pixel_prob=0.0,
        edge_dropout_prob=0.0,
        dropout_prob=0.0,
    )
    ray_norm = np.linalg.norm(ideal_cam.intrinsics.rays(), axis=1).astype(np.float32)
    out = apply_depth_noise(z, cfg, np.random.default_rng(1), ray_norm)
    rng_m = z.reshape(-1) * ray_norm
    err_range = (out - z).reshape(-1) * ray_norm  # error along the ray
    for lo, hi in ((0.9, 1.2), (1.8, 2.4)):
        sel = (rng_m > lo) & (rng_m < hi)
        want = cfg.sigma_m + cfg.sigma_per_m * rng_m[sel].mean()
        assert np.std(err_range[sel]) == pytest.approx(want, rel=0.1)
        assert abs(np.mean(err_range[sel])) < 0.1 * want


def test_dropouts_and_flying_pixels():
    """A step in depth: flying pixels only at the step, between its two sides; dropouts at rate."""
    z = np.full((100, 100), 1.0, np.float32)
    z[:, 50:] = 2.0
    cfg = DepthNoiseConfig(
        sigma_m=0.0, sigma_per_m=0.0, flying_pixel_prob=1.0, edge_dropout_prob=0.0, dropout_prob=0.0
    )
    out = apply_depth_noise(z, cfg, np.random.default_rng(2))
    changed = out != z
    assert (
        changed[:, 49:51].mean() > 0.95 and not changed[:, :49].any() and not changed[:, 51:].any()
    )
    assert ((out[:, 49:51] > 1.0) & (out[:, 49:51] < 2.0)).mean() > 0.95
    cfg = DepthNoiseConfig(
        sigma_m=0.0,
        sigma_per_m=0.0,
        flying_pixel_prob=0.0,
        edge_dropout_prob=0.0,
        dropout_prob=0.05,
    )
    out = apply_depth_noise(np.full((200, 200), 1.0, np.float32), cfg, np.random.default_rng(3))
    assert (out == 0).mean() == pytest.approx(0.05, abs=0.01)


def test_default_noise_is_a_few_mm_and_reseedable():
    with (
        DepthCamera(FLOOR, CameraConfig(vio=VioConfig.off())) as cam,
        DepthCamera(FLOOR, CameraConfig.ideal()) as exact,
    ):
        T = standing_torso_pose(0.0, 0.0, 0.0)
        cam.reseed_noise((7, 1))
        a = cam.render(T).depth
        cam.reseed_noise((7, 1))
        b = cam.render(T).depth
        e = exact.render(T).depth
    assert np.array_equal(a, b)
    both = (a > 0) & (e > 0)
    err = np.abs(a - e)[both]
    assert 0.001 < np.median(err) < 0.005 and (a == 0).mean() < 0.01


def test_render_reports_the_vio_pose_and_stamps():
    cfg = CameraConfig.ideal(vio=VioConfig(pos_noise_m=0.01, rot_noise_rad=0.01, seed=3))
    with DepthCamera(FLAT, cfg) as cam:
        T = standing_torso_pose(0.5, 0.1, 0.2)
        f0, f1 = cam.render(T), cam.render(T, stamp_ns=123)
    assert (f0.seq, f1.seq) == (0, 1) and f1.stamp_ns == 123 and f0.stamp_ns == 0
    assert not np.allclose(f0.camera_pose_world, f0.camera_pose_world_true)
    # the camera pose and the base pose come from the same VIO estimate of the torso
    T_est_torso = f0.camera_pose_world @ np.linalg.inv(cfg.T_torso_cam())
    assert base_pose_of(T_est_torso) == pytest.approx(f0.base_pose_world)
    assert np.allclose(f0.camera_pose_world_true, T @ cfg.T_torso_cam())


# ---- VIO --------------------------------------------------------------------------------------


def test_vio_off_is_exact():
    vio = SimulatedVio(VioConfig.off())
    T = pose_matrix((1.0, 2.0, 0.8), rot_z(0.3))
    for t in (0.0, 0.5, 10.0):
        assert np.allclose(vio.estimate(T, t), T)


def test_vio_drift_grows_as_a_random_walk():
    """x/y/z/yaw drift std after t seconds ~ rate * sqrt(t); roll/pitch do not drift."""
    cfg = VioConfig(
        pos_noise_m=0.0,
        rot_noise_rad=0.0,
        pos_drift_m_per_sqrt_s=0.01,
        yaw_drift_rad_per_sqrt_s=0.002,
    )
    T = pose_matrix((0.0, 0.0, 0.8), np.eye(3))
    ends = []
    for seed in range(300):
        vio = SimulatedVio(VioConfig(**{**cfg.__dict__, "seed": seed}))
        vio.estimate(T, 0.0)
        for t in np.arange(0.005, 4.0 + 1e-9, 0.033):  # camera frames at ~30 Hz
            est = vio.estimate(T, float(t))
        ends.append(
            (*est[:3, 3] - T[:3, 3], math.atan2(est[1, 0], est[0, 0]), est[2, 0], est[2, 1])
        )
    e = np.array(ends)
    t_end = 3.993  # the last whole 200 Hz tick
    assert np.std(e[:, :3], axis=0) == pytest.approx([0.01 * math.sqrt(t_end)] * 3, rel=0.15)
    assert np.std(e[:, 3]) == pytest.approx(0.002 * math.sqrt(t_end), rel=0.15)
    assert np.abs(e[:, 4:]).max() < 1e-12
