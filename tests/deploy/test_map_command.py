"""`stepstone map` (deploy/map_command.py, vision_pc/recording.py): a user's depth recording -> the
steppable map as a coloured point cloud. The scene: a floor at z = 0 and a 0.4 m box, top at 0.15 m,
rendered by the simulated camera (raycast, no noise) from the standard mount, standing at the origin."""

from __future__ import annotations

import io
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from robot.pinhole import Intrinsics
from sim.camera import CameraConfig, DepthCamera, standing_torso_pose
from sim.course import parse_course
from vision_pc import recording as rec

o3d = pytest.importorskip("open3d")
Image = pytest.importorskip("PIL.Image")

ROOT = Path(__file__).resolve().parents[2]
ENV = dict(os.environ, PYTHONPATH=str(ROOT), MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
BOX_TOP_M, BOX_X, BOX_HALF_M = 0.15, 1.0, 0.2
SCENE = {
    "name": "floor-and-box",
    "start": {"x": 0.0, "y": 0.0, "yaw": 0.0},
    "goal": {"x": 2.0, "y": 0.0},
    "blocks": [
        {"id": "floor", "center": [1.0, 0.0, -0.05], "size": [4.0, 3.0, 0.1]},
        {"id": "box", "center": [BOX_X, 0.0, BOX_TOP_M / 2], "size": [0.4, 0.4, BOX_TOP_M]},
    ],
}


def stepstone_map(*args: str, cwd: Path = ROOT) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "deploy.cli", "map", *args],
        capture_output=True,
        text=True,
        env=ENV,
        cwd=cwd,
        timeout=120,
    )


@pytest.fixture(scope="module")
def scene(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("recording")
    with DepthCamera(parse_course(SCENE), CameraConfig.ideal(backend="raycast")) as cam:
        f = cam.render(standing_torso_pose(0.0, 0.0, 0.0))
    k = f.intrinsics
    Image.fromarray(np.rint(f.depth * 1000).astype(np.uint16)).save(d / "depth.png")
    Image.fromarray((f.depth * 100).astype(np.uint8)).save(d / "depth8.png")  # an 8-bit export
    fields = {"fx": k.fx, "fy": k.fy, "cx": k.cx, "cy": k.cy, "width": k.width, "height": k.height}
    (d / "k.json").write_text(json.dumps(fields))
    (d / "k_typo.json").write_text(json.dumps({**fields, "fz": fields.pop("fx")}))
    # a dense scan of the same scene in the world frame (4 mm spacing), not tied to any camera
    s = 0.004
    gx, gy = np.meshgrid(np.arange(-0.5, 3.0, s), np.arange(-1.2, 1.2, s), indexing="ij")
    floor = np.column_stack([gx.ravel(), gy.ravel(), np.zeros(gx.size)])
    on_box = (np.abs(floor[:, 0] - BOX_X) < BOX_HALF_M) & (np.abs(floor[:, 1]) < BOX_HALF_M)
    tx, ty = np.meshgrid(np.arange(0.8, 1.2, s), np.arange(-0.2, 0.2, s), indexing="ij")
    top = np.column_stack([tx.ravel(), ty.ravel(), np.full(tx.size, BOX_TOP_M)])
    fz, fy = np.meshgrid(np.arange(0.0, BOX_TOP_M, s), np.arange(-0.2, 0.2, s), indexing="ij")
    face = np.column_stack([np.full(fz.size, BOX_X - BOX_HALF_M), fy.ravel(), fz.ravel()])
    pcd = o3d.geometry.PointCloud(
        o3d.utility.Vector3dVector(np.vstack([floor[~on_box], top, face]))
    )
    assert o3d.io.write_point_cloud(str(d / "scene.ply"), pcd)
    assert o3d.io.write_point_cloud(str(d / "scene.pcd"), pcd)
    return {"dir": d, "png": d / "depth.png", "k": d / "k.json"}


def regions_of(ply: Path) -> list[np.ndarray]:
    """The written map's points, grouped by colour (one colour per region), largest first."""
    pcd = o3d.io.read_point_cloud(str(ply))
    pts, col = np.asarray(pcd.points), np.rint(np.asarray(pcd.colors) * 255).astype(int)
    keys, inv = np.unique(col, axis=0, return_inverse=True)
    groups = [pts[inv.ravel() == i] for i in range(len(keys))]
    return sorted(groups, key=len, reverse=True)


def check_floor_and_box(ply: Path, summary: dict, dz_m: float) -> None:
    floor, box = regions_of(ply)  # exactly two regions: ValueError otherwise
    assert np.abs(floor[:, 2]).max() <= dz_m
    assert np.abs(box[:, 2] - BOX_TOP_M).max() <= dz_m
    # the box top's cells lie on the top (1 cm cells: centres within half a cell of its edges)
    assert np.abs(box[:, 0] - BOX_X).max() <= BOX_HALF_M and np.abs(box[:, 1]).max() <= BOX_HALF_M
    assert len(box) * 1e-4 == pytest.approx(0.16, rel=0.1)  # 0.4 m x 0.4 m of 1 cm cells
    # no floor cell under the box
    under = (np.abs(floor[:, 0] - BOX_X) < BOX_HALF_M) & (np.abs(floor[:, 1]) < BOX_HALF_M)
    assert not under.any()
    assert len(summary["regions"]) == 2 and summary["out"]
    heights = sorted(r["height_m"] for r in summary["regions"])
    assert heights == pytest.approx([0.0, BOX_TOP_M], abs=dz_m)
    assert summary["points_written"] == len(floor) + len(box)
    assert summary["steppable_area_m2"] == pytest.approx((len(floor) + len(box)) * 1e-4)


@pytest.mark.slow
def test_depth_png_to_map(scene: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "map.ply"
    p = stepstone_map("--depth", str(scene["png"]), "--intrinsics", str(scene["k"]), "--out",
                      str(out), "--json")  # fmt: skip
    assert p.returncode == 0, p.stderr
    check_floor_and_box(out, json.loads(p.stdout), dz_m=0.002)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["scene.ply", "scene.pcd"])
def test_point_cloud_to_map(scene: dict[str, Path], tmp_path: Path, name: str) -> None:
    out = tmp_path / "map.pcd"
    p = stepstone_map("--cloud", str(scene["dir"] / name), "--out", str(out), "--json")
    assert p.returncode == 0, p.stderr
    summary = json.loads(p.stdout)
    assert summary["input"]["points"] > 400_000
    # points land up to half a pixel off the ray through their pixel's centre: a few mm
    check_floor_and_box(out, summary, dz_m=0.005)


@pytest.mark.slow
def test_human_summary_names_regions_and_file(scene: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "m.ply"
    p = stepstone_map(
        "--depth", str(scene["png"]), "--intrinsics", str(scene["k"]), "--out", str(out)
    )
    assert p.returncode == 0, p.stderr
    assert "2 regions" in p.stdout and "region 1: z +0.150 m" in p.stdout and str(out) in p.stdout


def test_camera_pose_file_moves_the_map(scene: dict[str, Path], tmp_path: Path) -> None:
    """The same image from a camera 0.5 m to the left: the box is found 0.5 m to the left."""
    from deploy.cli import main

    T = standing_torso_pose(0.0, 0.5, 0.0) @ CameraConfig().T_torso_cam()
    (tmp_path / "pose.json").write_text(json.dumps({"T_world_cam": T.tolist()}))
    (tmp_path / "pose.toml").write_text(
        f"position_m = [{T[0, 3]}, {T[1, 3]}, {T[2, 3]}]\npitch_deg = 59.0\n"
    )
    for pose in ("pose.json", "pose.toml"):
        out = tmp_path / f"{pose}.ply"
        argv = ["map", "--depth", str(scene["png"]), "--intrinsics", str(scene["k"]),
                "--camera-pose", str(tmp_path / pose), "--out", str(out)]  # fmt: skip
        assert main(argv) == 0
        _, box = regions_of(out)
        assert box[:, 1].mean() == pytest.approx(0.5, abs=0.01)
        assert box[:, 2].mean() == pytest.approx(BOX_TOP_M, abs=0.002)


@pytest.mark.slow
@pytest.mark.parametrize(
    ("case", "named"),
    [
        ("missing depth", "--depth: no such file"),
        ("intrinsics typo", "field 'fz'"),
        ("8-bit png", "not a 16-bit grayscale PNG"),
        ("missing cloud", "--cloud: no such file"),
    ],
)
def test_bad_input_exits_2_naming_the_field(
    scene: dict[str, Path], tmp_path: Path, case: str, named: str
) -> None:
    d, out = scene["dir"], str(tmp_path / "m.ply")
    args = {
        "missing depth": ["--depth", str(d / "nope.png"), "--intrinsics", str(scene["k"])],
        "intrinsics typo": ["--depth", str(scene["png"]), "--intrinsics", str(d / "k_typo.json")],
        "8-bit png": ["--depth", str(d / "depth8.png"), "--intrinsics", str(scene["k"])],
        "missing cloud": ["--cloud", str(d / "nope.ply")],
    }[case]
    p = stepstone_map(*args, "--out", out)
    assert p.returncode == 2, (p.stdout, p.stderr)
    assert named in p.stderr and "Traceback" not in p.stderr
    assert not Path(out).exists()


@pytest.mark.parametrize(
    ("change", "named"),
    [
        ({"fx": "208"}, "field 'fx': must be a finite number"),
        ({"fy": -1.0}, "field 'fy': must be > 0"),
        ({"width": 321}, "320 x 288 px but the intrinsics say width 321"),
        ({"height": 28.8}, "field 'height': must be an integer > 0"),
    ],
)
def test_bad_intrinsics_values_are_named(
    scene: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture, change: dict, named: str
) -> None:
    from deploy.cli import main

    k = {**json.loads(scene["k"].read_text()), **change}
    (tmp_path / "k.json").write_text(json.dumps(k))
    argv = ["map", "--depth", str(scene["png"]), "--intrinsics", str(tmp_path / "k.json"),
            "--out", str(tmp_path / "m.ply")]  # fmt: skip
    assert main(argv) == 2
    assert named in capsys.readouterr().err


@pytest.mark.parametrize(
    ("args", "named"),
    [
        (["--intrinsics", "K"], "--intrinsics FILE.json is needed with --depth"),
        (["--out-suffix"], "--out: "),
        (["--pose", {"position_m": [0, 0, 1], "pitch_deg": 120}], "field 'pitch_deg'"),
        (["--pose", {"position_m": [0, 0], "pitch_deg": 50}], "field 'position_m'"),
        (["--pose", {"T_world_cam": [[2, 0, 0, 0]] * 4}], "field 'T_world_cam'"),
        (["--pose", {"position": [0, 0, 1]}], "field 'position'"),
        (["--depth-scale"], "--depth-scale-m must be > 0"),
    ],
)
def test_other_bad_inputs_are_named(
    scene: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture, args: list, named: str
) -> None:
    from deploy.cli import main

    argv = ["map", "--depth", str(scene["png"]), "--intrinsics", str(scene["k"])]
    out = str(tmp_path / "m.ply")
    if args[0] == "--intrinsics":
        argv = ["map", "--depth", str(scene["png"])]
    elif args[0] == "--out-suffix":
        out = str(tmp_path / "m.obj")
    elif args[0] == "--pose":
        (tmp_path / "pose.json").write_text(json.dumps(args[1]))
        argv += ["--camera-pose", str(tmp_path / "pose.json")]
    elif args[0] == "--depth-scale":
        argv += ["--depth-scale-m", "0"]
    assert main([*argv, "--out", out]) == 2
    assert named in capsys.readouterr().err
    assert not Path(out).exists()


def test_a_view_without_a_plane_writes_nothing(scene: dict[str, Path], tmp_path: Path) -> None:
    """The same image from a level camera: the floor would stand up as a wall; exit 1, no file."""
    from deploy.cli import main

    (tmp_path / "pose.json").write_text(json.dumps({"position_m": [0.12, 0, 1.0], "pitch_deg": 0}))
    out = tmp_path / "m.ply"
    argv = ["map", "--depth", str(scene["png"]), "--intrinsics", str(scene["k"]),
            "--camera-pose", str(tmp_path / "pose.json"), "--out", str(out)]  # fmt: skip
    assert main(argv) == 1
    assert not out.exists()


# ---- the reader's parts ------------------------------------------------------------------------


def test_default_pose_is_the_standard_mount() -> None:
    cfg = CameraConfig()
    T = standing_torso_pose(0.0, 0.0, 0.0) @ cfg.T_torso_cam()
    pos = tuple(T[:3, 3])
    assert np.allclose(rec.optical_pose(pos, cfg.mount_pitch_deg), T)
    yawed = standing_torso_pose(1.0, 2.0, 0.7) @ cfg.T_torso_cam()
    got = rec.optical_pose(tuple(yawed[:3, 3]), cfg.mount_pitch_deg, math.degrees(0.7))
    assert np.allclose(got, yawed)


def test_cloud_to_depth_inverts_the_pinhole() -> None:
    """Points at the pixels' rays come back as the same depth image; nearer points win."""
    k = Intrinsics.from_fov(40, 30, 75.0, 65.0)
    rng = np.random.default_rng(3)
    depth = rng.uniform(0.5, 3.0, k.shape).astype(np.float32)
    depth[5, 7] = 0.0  # no return
    T = rec.optical_pose((0.1, -0.2, 0.9), 50.0, 10.0)
    cam = k.rays() * depth.reshape(-1, 1)
    world = cam @ T[:3, :3].T + T[:3, 3]
    valid = depth.ravel() > 0
    behind = world[valid] + 0.3 * (world[valid] - T[:3, 3])  # farther along the same rays
    got = rec.cloud_to_depth(np.vstack([behind, world[valid]]), k, T)
    assert np.allclose(got, depth, atol=1e-5)


def test_png16_reader_takes_other_encoders_png(tmp_path: Path) -> None:
    """A 16-bit PNG from another encoder (Pillow's adaptive filters, via open3d's libpng)."""
    k = Intrinsics.from_fov(33, 21, 75.0, 65.0)
    img = np.random.default_rng(0).integers(1, 65535, k.shape, dtype=np.uint16)
    o3d.io.write_image(str(tmp_path / "a.png"), o3d.geometry.Image(img))
    buf = io.BytesIO()
    Image.fromarray(img).save(buf, "PNG", optimize=True)
    (tmp_path / "b.png").write_bytes(buf.getvalue())
    for name in ("a.png", "b.png"):
        assert np.array_equal(rec.read_depth_png(tmp_path / name, k, 1.0), img.astype(np.float32))


def test_an_existing_out_is_kept_unless_forced(
    scene: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    from deploy.cli import main

    out = tmp_path / "m.ply"
    out.write_text("a map written before")
    argv = ["map", "--depth", str(scene["png"]), "--intrinsics", str(scene["k"]), "--out", str(out)]
    assert main(argv) == 2
    assert "--out" in capsys.readouterr().err and out.read_text() == "a map written before"
    assert main([*argv, "--force"]) == 0
    assert out.read_bytes().startswith(b"ply")
