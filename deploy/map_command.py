"""`stepstone map`: a user's own depth recording -> the steppable map, written as a point cloud.

Input: `--depth FILE.png --intrinsics FILE.json` (16-bit depth, millimetres by default) or `--cloud
FILE.ply|.pcd` (world frame, seen through a virtual camera), with `--camera-pose FILE.json|.toml`
(default: the standard torso mount, `sim.camera.CameraConfig`, on a robot standing at the origin,
`sim.camera.standing_torso_pose`). The readers are `vision_pc.recording`; the map is the vision
process's own stage, `vision_pc.mapping.build_map`, in the frame of the torso the mount implies.
Output: `--out MAP.ply|.pcd` (steppable cells coloured by region) and a summary (`--json`).

Exit codes: 0 map written; 1 no steppable region found (the reason is printed, no file written);
2 bad input, one line naming the flag or the file's field.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

EXIT_OK, EXIT_NO_MAP, EXIT_BAD_INPUT = 0, 1, 2
OUT_SUFFIXES = (".ply", ".pcd")


def add_map_args(s: argparse.ArgumentParser) -> None:
    """The flags of `stepstone map`."""
    src = s.add_mutually_exclusive_group(required=True)
    src.add_argument("--depth", metavar="FILE.png", help="16-bit grayscale PNG of planar depth")
    src.add_argument(
        "--cloud",
        metavar="FILE.ply|.pcd",
        help="a point cloud in the world frame (open3d reads it)",
    )
    s.add_argument(
        "--intrinsics",
        metavar="FILE.json",
        help='{"fx", "fy", "cx", "cy", "width", "height"} [px]: needed with --depth; with --cloud '
        "the virtual camera's (default: the simulated camera's)",
    )
    s.add_argument(
        "--camera-pose",
        metavar="FILE.json|.toml",
        help='optical frame in world: {"T_world_cam": 4x4} or {"position_m": [x, y, z], '
        '"pitch_deg": P, "yaw_deg": Y} (default: the standard mount, standing at the origin)',
    )
    s.add_argument(
        "--depth-scale-m",
        type=float,
        default=0.001,
        metavar="M",
        help="metres per depth count of --depth (default 0.001: millimetres)",
    )
    s.add_argument(
        "--config", default=None, help="config TOML: [vision] mapping, [camera] mount and size"
    )
    s.add_argument("--out", required=True, metavar="MAP.ply|.pcd", help="write the map here")
    s.add_argument("--force", action="store_true", help="overwrite an --out that exists")
    s.add_argument("--json", action="store_true", help="the summary as JSON on stdout")


class _Bad(Exception):
    """Bad input: the message names the flag or field."""


def _configs(path: str | None) -> tuple[Any, Any]:
    from deploy.config_check import check_config
    from shared.config import load
    from sim.camera import CameraConfig
    from vision_pc.core import VisionConfig

    if path is None:
        return VisionConfig(), CameraConfig()
    why = check_config(path)
    if why:
        raise _Bad(f"--config {path}: {why}")
    return load(VisionConfig, path, section="vision"), load(CameraConfig, path, section="camera")


def _inputs(ns: argparse.Namespace, ccfg: Any) -> tuple[Any, Any, Any, str, int]:
    """(depth [m], intrinsics, camera pose 4x4, source kind, cloud points or pixels read)."""
    from sim.camera import standing_torso_pose
    from vision_pc import recording as rec

    if not (math.isfinite(ns.depth_scale_m) and ns.depth_scale_m > 0):
        raise _Bad(f"--depth-scale-m must be > 0, got {ns.depth_scale_m}")
    if ns.depth is not None and ns.intrinsics is None:
        raise _Bad("--intrinsics FILE.json is needed with --depth")
    T_cam = (
        rec.read_camera_pose(ns.camera_pose)
        if ns.camera_pose
        else standing_torso_pose(0.0, 0.0, 0.0) @ ccfg.T_torso_cam()
    )
    k = rec.read_intrinsics(ns.intrinsics) if ns.intrinsics else ccfg.intrinsics
    if ns.depth is not None:
        depth = rec.read_depth_png(ns.depth, k, ns.depth_scale_m)
        return depth, k, T_cam, "depth", int((depth > 0).sum())
    pts = rec.read_cloud(ns.cloud)
    depth = rec.cloud_to_depth(pts, k, T_cam)
    if not (depth > 0).any():
        raise _Bad(f"--cloud: no point of {ns.cloud} is in view of the camera (--camera-pose)")
    return depth, k, T_cam, "cloud", len(pts)


def build(ns: argparse.Namespace) -> tuple[Any, dict[str, Any]]:
    """The map and its summary (raises `_Bad` or `RecordingError` on bad input)."""
    import numpy as np

    from robot.geometry import base_pose_of
    from vision_pc.mapping import build_map

    out = Path(ns.out)
    if out.suffix.lower() not in OUT_SUFFIXES:
        raise _Bad(f"--out: {out} must end in .ply or .pcd")
    if not out.parent.is_dir():
        raise _Bad(f"--out: no such folder {out.parent}")
    if out.exists() and not ns.force:  # as `run --log`: a map written before is not lost
        raise _Bad(f"--out: {out} exists (give --force to overwrite it)")
    t0 = time.perf_counter()
    vcfg, ccfg = _configs(ns.config)
    depth, k, T_cam, kind, n_in = _inputs(ns, ccfg)
    t1 = time.perf_counter()
    base = base_pose_of(T_cam @ np.linalg.inv(ccfg.T_torso_cam()))  # the map frame: the torso's
    grid = build_map(depth, k, T_cam, base, vcfg.mapping)
    area_cell = grid.resolution_m**2
    summary: dict[str, Any] = {
        "input": {
            "kind": kind,
            "file": ns.depth or ns.cloud,
            "points" if kind == "cloud" else "valid_pixels": n_in,
            "image": [k.width, k.height],
        },
        "camera_position_m": [round(float(v), 4) for v in T_cam[:3, 3]],
        "map_pose_world": [round(float(v), 4) for v in base],
        "resolution_m": grid.resolution_m,
        "reason": grid.reason,
        "regions": [
            {
                "id": r.id,
                "height_m": round(float(r.height_m), 4),
                "area_m2": round(r.n_cells * area_cell, 4),
                "tilt_deg": round(math.degrees(math.acos(min(1.0, abs(r.normal[2])))), 2),
                "colour_rgb": [round(float(c), 3) for c in _colour(r.id)],
            }
            for r in grid.regions
        ],
        "steppable_area_m2": round(sum(r.n_cells for r in grid.regions) * area_cell, 4),
        "out": None,
        "points_written": 0,
        "timings_ms": {"read": round((t1 - t0) * 1e3, 2)}
        | {f"map_{s}": round(v, 2) for s, v in grid.timings_ms.items()},
    }
    return grid, summary


def _colour(region_id: int) -> Any:
    from vision_pc.recording import REGION_COLOURS

    return REGION_COLOURS[region_id % len(REGION_COLOURS)]


def _print(s: dict[str, Any]) -> None:
    i = s["input"]
    n = i.get("points", i.get("valid_pixels"))
    print(
        f"map of {i['file']} ({i['kind']}, {n} {'points' if i['kind'] == 'cloud' else 'pixels'}, "
        f"camera at {s['camera_position_m']}): {len(s['regions'])} regions, "
        f"{s['steppable_area_m2']:.3f} m^2 steppable"
    )
    for r in s["regions"]:
        print(
            f"  region {r['id']}: z {r['height_m']:+.3f} m, {r['area_m2']:.3f} m^2, "
            f"tilt {r['tilt_deg']:.1f} deg"
        )
    t = s["timings_ms"]
    print(
        f"  timings: import {t['import']:.0f} ms, read {t['read']:.1f} ms, "
        f"map {t.get('map_total', 0.0):.1f} ms, "
        f"write {t.get('write', 0.0):.1f} ms"
    )
    print(f"  -> {s['out']}" if s["out"] else f"  no map written: {s['reason']}")


def main(ns: argparse.Namespace) -> int:
    """`stepstone map`: 0 written, 1 no steppable region, 2 bad input (the flag or field named)."""
    t0 = time.perf_counter()
    import open3d  # noqa: F401 - imported once here, so that the timings below are the work's

    import shared.process  # noqa: F401
    import sim.camera  # noqa: F401
    import vision_pc.core  # noqa: F401
    import vision_pc.mapping  # noqa: F401
    from vision_pc.recording import RecordingError, write_map_cloud

    import_ms = (time.perf_counter() - t0) * 1e3
    try:
        grid, summary = build(ns)
    except (_Bad, RecordingError) as e:
        print(f"stepstone map: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    summary["timings_ms"] = {"import": round(import_ms, 1), **summary["timings_ms"]}
    if not grid.is_empty:
        t0 = time.perf_counter()
        try:
            summary["points_written"] = write_map_cloud(grid, ns.out)
        except OSError as e:
            print(f"stepstone map: --out: {e}", file=sys.stderr)
            return EXIT_BAD_INPUT
        summary["timings_ms"]["write"] = round((time.perf_counter() - t0) * 1e3, 2)
        summary["out"] = str(ns.out)
    if ns.json:
        print(json.dumps(summary, indent=1))
    else:
        _print(summary)
    return EXIT_OK if summary["out"] else EXIT_NO_MAP
