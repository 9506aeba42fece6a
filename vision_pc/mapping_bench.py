"""`stepstone bench mapping`: depth frame -> steppable map latency (INTERFACES.md §4, paper §VII: 67 ms).

Frames are rendered first (their synthesis time is reported too: the simulated camera must keep up
with 30 Hz), then mapped one after another; both are timed by the wall clock per frame. Inputs come
from a seed: the camera (noise and VIO on) walks the stepping-stones course of that seed along its
footholds, with the torso's height, yaw, roll and pitch jittered as a walking robot's are.
"""

from __future__ import annotations

import gc
import math
import time
from dataclasses import replace

import numpy as np

from robot.geometry import pose_matrix, rot_x, rot_y, rot_z
from shared.stats import bench_entry, summarize_ms
from sim.camera import CameraConfig, DepthCamera
from sim.courses import BUILTIN
from vision_pc.mapping import MappingConfig, map_from_frame
from vision_pc.reference_mapping import reference_map

COURSE = "stepping-stones"


def walking_torso_poses(course_name: str, n: int, seed: int) -> list[np.ndarray]:
    """`n` torso poses along a course's footholds (x between the first and the last), jittered."""
    course = BUILTIN[course_name](seed)
    rng = np.random.default_rng(seed + 1)
    fh = course.footholds
    xs = np.array([f[1] for f in fh])
    ys = np.array([f[2] for f in fh])
    zs = np.array([f[3] for f in fh])
    out = []
    for x in np.linspace(course.start[0], xs[-3], n):
        y = float(np.interp(x, xs, ys)) * 0.5  # the torso sways less than the feet
        gz = float(np.interp(x, xs, zs))
        R = (
            rot_z(rng.uniform(-0.05, 0.05))
            @ rot_y(math.radians(rng.uniform(-2, 2)))
            @ rot_x(math.radians(rng.uniform(-2, 2)))
        )
        out.append(pose_matrix((float(x), y, gz + rng.uniform(0.76, 0.84)), R))
    return out


def bench_mapping(
    n: int = 200,
    seed: int = 0,
    course: str = COURSE,
    resolution_m: float = 0.01,
    reference: bool = False,
) -> dict:
    """p50/p99 of `build_map` on `n` rendered 320 x 288 frames at `resolution_m`, plus camera
    synthesis; with `reference`, also the plain open3d pipeline (reference_mapping.py) on the same
    frames, interleaved frame by frame with ours so that both see the same machine."""
    c = BUILTIN[course](seed)
    cam_cfg = CameraConfig(seed=seed)
    cfg = MappingConfig(resolution_m=resolution_m)
    frames, cam_ms = [], []
    with DepthCamera(c, cam_cfg) as cam:
        poses = walking_torso_poses(course, n, seed)
        cam.render(poses[0])  # first render builds the GL context
        for T in poses:
            t0 = time.perf_counter()
            frames.append(cam.render(T))
            cam_ms.append((time.perf_counter() - t0) * 1e3)
        backend = cam.backend
    ray_ms: list[float] = []
    if backend != "raycast":  # the GL-free fallback, on a tenth of the frames
        with DepthCamera(c, replace(cam_cfg, backend="raycast")) as ray_cam:
            for T in poses[:: max(1, n // 20)]:
                t0 = time.perf_counter()
                ray_cam.render(T)
                ray_ms.append((time.perf_counter() - t0) * 1e3)
    map_from_frame(frames[0], cfg)  # warm caches (ray tables, imports)
    if reference:
        ref_args = (frames[0].depth, frames[0].intrinsics, frames[0].camera_pose_world)
        reference_map(*ref_args, frames[0].base_pose_world, cfg)
    gc.collect()
    ms, ref_ms, stages, regions, empty = [], [], {}, [], 0
    for f in frames:
        t0 = time.perf_counter()
        m = map_from_frame(f, cfg)
        ms.append((time.perf_counter() - t0) * 1e3)
        if reference:
            t0 = time.perf_counter()
            reference_map(f.depth, f.intrinsics, f.camera_pose_world, f.base_pose_world, cfg)
            ref_ms.append((time.perf_counter() - t0) * 1e3)
        for k, v in m.timings_ms.items():
            stages.setdefault(k, []).append(v)
        regions.append(len(m.regions))
        empty += m.is_empty
    cs = summarize_ms(cam_ms)
    k = frames[0].intrinsics
    ref: dict = {}
    if reference:
        r50, p50 = summarize_ms(ref_ms)["p50"], summarize_ms(ms)["p50"]
        ref = {
            "reference_p50_ms": r50,
            "reference_p99_ms": summarize_ms(ref_ms)["p99"],
            "ratio_to_reference": round(p50 / r50, 4) if r50 > 0 else None,
            "reference": "open3d voxel_down_sample + crop + segment_plane x5 (100 iterations), "
            "non-horizontal planes dropped, rasterised",
        }
    return bench_entry(
        ms,
        **ref,
        resolution_m=resolution_m,
        frame=[k.height, k.width],
        course=course,
        seed=seed,
        roi_m=[list(cfg.roi_x_m), list(cfg.roi_y_m)],
        stage_p50_ms={s: round(float(np.median(v)), 3) for s, v in stages.items() if s != "total"},
        regions_mean=round(float(np.mean(regions)), 2),
        empty_maps=int(empty),
        camera_p50_ms=cs["p50"],
        camera_p99_ms=cs["p99"],
        camera_backend=backend,
        camera_noise=cam_cfg.noise.enabled,
        **(
            {"camera_raycast_p50_ms": summarize_ms(ray_ms)["p50"], "camera_raycast_n": len(ray_ms)}
            if ray_ms
            else {}
        ),
    )
