"""The robot in the run log: `LogRelay` on a real lockstep walk writes `/tf` for the torso, both
soles (from the controller's estimator) and the camera's mount at `log_state_hz`, the feet's frames
land where the steps landed, and `/scene` holds the robot's boxes locked to those frames (issue
18.5)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

import robot
from motion_pc.log_relay import LogRelay
from motion_pc.node import camera_mount
from robot.geometry import quat_to_matrix
from shared import foxglove as fg
from shared.log_reader import read_log
from shared.run_logger import open_run_log
from tests.motion_pc.walking import Walk

STATE_HZ = 100.0


@pytest.fixture(scope="module")
def walked(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Walk]:
    path = tmp_path_factory.mktemp("relay") / "walk.mcap"
    w = Walk.straight(4, 0.25, 0.5)
    logger = open_run_log(path, t0_ns=0, state_rate_hz=STATE_HZ)
    relay = LogRelay(logger, round(1.0 / (STATE_HZ * w.controller.cfg.dt_s)), 0, camera_mount(None))

    def post(lp) -> None:  # what motion_pc.node's post_tick does with the relay
        relay.tick(lp, lp.controller, lp.obs, lp.obs.t_s)
        relay.landed(lp.steps, w.world.blocks_now)

    w.loop.post_tick = post
    assert w.run() == "completed"
    st = logger.close()
    assert st["dropped"] == 0 and st["logger_errors"] == 0
    return path, w


def _tfs(path: Path) -> dict[tuple[str, str], list[tuple[float, dict]]]:
    out: dict[tuple[str, str], list[tuple[float, dict]]] = {}
    for m in read_log(path, topics=["/tf"]):
        d = m.data
        out.setdefault((d["parent_frame_id"], d["child_frame_id"]), []).append(
            (m.log_time_ns / 1e9, d)
        )
    return out


def test_tf_has_torso_both_feet_and_camera_at_the_state_rate(walked: tuple[Path, Walk]) -> None:
    path, w = walked
    tfs = _tfs(path)
    assert set(tfs) == {
        ("world", "torso"),
        ("world", "left_foot"),
        ("world", "right_foot"),
        ("torso", "camera"),
    }
    n_states = sum(1 for _ in read_log(path, topics=["/robot/state"]))
    for pair, rows in tfs.items():
        t = np.array([r[0] for r in rows])
        assert len(rows) == n_states, pair  # one of each frame per logged state
        assert np.allclose(np.diff(t), 1.0 / STATE_HZ, atol=1e-6), pair
        assert t[-1] - t[0] > 0.8 * w.loop.obs.t_s


def _pose(d: dict) -> tuple[np.ndarray, float]:
    p, q = d["translation"], d["rotation"]
    yaw = math.atan2(2 * (q["w"] * q["z"] + q["x"] * q["y"]), 1 - 2 * (q["y"] ** 2 + q["z"] ** 2))
    return np.array([p["x"], p["y"], p["z"]]), yaw


def test_feet_frames_are_where_the_steps_landed(walked: tuple[Path, Walk]) -> None:
    path, w = walked
    tfs = _tfs(path)
    landed = [m.data for m in read_log(path, topics=["/steps/landed"])]
    assert len(landed) == len(w.loop.steps) >= 4
    for s, rec in zip(w.loop.steps, landed, strict=True):
        rows = tfs[("world", f"{s.foot}_foot")]
        # the first frame at least 50 ms after touchdown: the sole has settled
        t, d = next(r for r in rows if r[0] >= s.t_s + 0.05)
        p, yaw = _pose(d)
        assert math.dist(p[:2], rec["landed"][:2]) < 0.03, (s.index, p, rec["landed"])
        assert abs(p[2] - rec["landed"][2]) < 0.02
        assert abs(yaw - rec["landed"][3]) < 0.05
        assert math.dist(p[:2], s.landed_motion[:2]) < 0.01  # the estimate it was taken from
    # and the frames move: each foot travels the walk's length
    for side in robot.SIDES:
        xs = [_pose(d)[0][0] for _, d in tfs[("world", f"{side}_foot")]]
        assert max(xs) - min(xs) > 0.5


def test_torso_frame_is_above_the_feet_and_matches_the_estimate(walked: tuple[Path, Walk]) -> None:
    path, w = walked
    tfs = _tfs(path)
    p_torso, _ = _pose(tfs[("world", "torso")][-1][1])
    assert np.allclose(p_torso, w.controller.estimator.p_torso, atol=0.02)
    p_left, _ = _pose(tfs[("world", "left_foot")][-1][1])
    assert 0.5 < p_torso[2] - p_left[2] < 0.9


def test_scene_draws_the_robot_once_locked_to_its_frames(walked: tuple[Path, Walk]) -> None:
    jsonschema = pytest.importorskip("jsonschema")
    path, _ = walked
    scenes = [m.data for m in read_log(path, topics=["/scene"])]
    ents = {e["id"]: e for s in scenes for e in s["entities"] if e["id"].startswith("robot_")}
    n = sum(1 for s in scenes for e in s["entities"] if e["id"] == "robot_torso")
    assert n == 1  # published once: Foxglove moves the boxes with /tf
    assert {k: e["frame_id"] for k, e in ents.items()} == {
        "robot_torso": "torso",
        "robot_left_foot": "left_foot",
        "robot_right_foot": "right_foot",
        "robot_camera": "camera",
        "robot_legs": "torso",  # re-drawn as the joints move (its own test below)
    }
    assert all(e["frame_locked"] for e in ents.values())
    sole = ents["robot_left_foot"]["cubes"][0]["size"]
    assert (sole["x"], sole["y"], sole["z"]) == (
        robot.SOLE_LENGTH_M,
        robot.SOLE_WIDTH_M,
        robot.SOLE_THICKNESS_M,
    )
    v_scene = jsonschema.Draft202012Validator(fg.SCHEMAS["foxglove.SceneUpdate"])
    v_tf = jsonschema.Draft202012Validator(fg.SCHEMAS["foxglove.FrameTransform"])
    for s in scenes:
        v_scene.validate(s)
    for rows in _tfs(path).values():
        for _, d in rows:
            v_tf.validate(d)


def _matrix(d: dict) -> np.ndarray:
    q = d["rotation"]
    T = np.eye(4)
    T[:3, :3] = quat_to_matrix((q["w"], q["x"], q["y"], q["z"]))
    T[:3, 3] = [d["translation"][k] for k in "xyz"]
    return T


def test_the_camera_frame_is_the_mount_ahead_of_the_head_looking_down_the_path(
    walked: tuple[Path, Walk],
) -> None:
    path, _ = walked
    tfs = _tfs(path)
    mount = {_matrix(d).round(9).tobytes() for _, d in tfs[("torso", "camera")]}
    assert len(mount) == 1  # a fixed mount
    T_tc = _matrix(tfs[("torso", "camera")][0][1])
    for (_, torso), _ in zip(tfs[("world", "torso")][::50], range(10), strict=False):
        T_wc = _matrix(torso) @ T_tc
        p_torso = _matrix(torso)[:3, 3]
        assert T_wc[2, 3] > p_torso[2] and T_wc[0, 3] > p_torso[0]  # above and ahead of the torso
        look = T_wc[:3, 2]  # the optical axis
        assert look[0] > 0.3 and look[2] < -0.6  # forward and down, at the mount's 59 deg pitch


def test_the_legs_are_drawn_from_the_hips_to_the_ankles_above_the_feet(
    walked: tuple[Path, Walk],
) -> None:
    path, w = walked
    scenes = [(m.log_time_ns / 1e9, m.data) for m in read_log(path, topics=["/scene"])]
    legs = [(t, e) for t, s in scenes for e in s["entities"] if e["id"] == "robot_legs"]
    n_states = sum(1 for _ in read_log(path, topics=["/robot/state"]))
    assert abs(len(legs) - n_states / 5) <= 1  # a fifth of the state rate
    assert all(e["frame_id"] == "torso" and e["frame_locked"] for _, e in legs)
    tfs = _tfs(path)
    torso = {round(t, 4): d for t, d in tfs[("world", "torso")]}
    feet = {
        side: {round(t, 4): d for t, d in tfs[("world", f"{side}_foot")]} for side in robot.SIDES
    }
    checked = 0
    for t, e in legs[::10]:
        T = _matrix(torso[round(t, 4)])
        for side, line in zip(robot.SIDES, e["lines"], strict=True):
            hip, knee, ankle = (np.array([p["x"], p["y"], p["z"], 1.0]) for p in line["points"])
            assert hip[1] * (1 if side == "left" else -1) > 0  # each leg on its own side
            a = (T @ ankle)[:3]
            foot = _matrix(feet[side][round(t, 4)])
            # the ankle is the ankle height above the sole, along the sole's z
            assert np.linalg.norm(a - (foot[:3, 3] + robot.ANKLE_HEIGHT_M * foot[:3, 2])) < 0.02
            assert np.linalg.norm(knee[:3] - hip[:3]) == pytest.approx(
                robot.THIGH_LENGTH_M, abs=1e-6
            )
            checked += 1
    assert checked >= 10
