"""Map frame (VIO) <-> motion's footstep frame (leg odometry): vision_pc/alignment.py and its use by
`VisionCore` — a plan asked for in a frame that has drifted from the map's comes back in that frame,
as if there were no drift."""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shared import messages as m
from shared.config import load
from sim.camera import DepthCamera
from sim.camera_node import CameraCore, load_camera_config
from sim.catalog import load_course
from vision_pc.alignment import FrameAlignment, alignment_from_frame, plan_to_motion, request_to_map
from vision_pc.core import VisionConfig, VisionCore
from vision_pc.plan_types import Footstep, Plan

SEED = 3
CONFIG_TOML = None
QUAT_ID = (1.0, 0.0, 0.0, 0.0)

coord = st.floats(-50.0, 50.0, allow_nan=False)
angle = st.floats(-math.pi, math.pi, allow_nan=False)
pose4 = st.tuples(coord, coord, st.floats(-2.0, 2.0), angle)


def _yaw_quat(yaw: float) -> tuple[float, float, float, float]:
    return (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))


def _close(a, b, tol=1e-9) -> bool:
    d = np.subtract(a, b)
    d[3] = math.atan2(math.sin(d[3]), math.cos(d[3]))
    return bool(np.all(np.abs(d) < tol))


@settings(max_examples=200, deadline=None)
@given(pose4, pose4, pose4)
def test_the_alignment_takes_the_torso_to_motions_torso_and_inverts(mb, ob, p) -> None:
    a = FrameAlignment.from_bases(mb, ob)
    assert _close(a.to_motion(*mb), ob)
    assert _close(a.to_map(*a.to_motion(*p)), p)
    # rigid: distances and relative headings between two poses are kept
    q = a.to_motion(*p)
    assert math.dist(q[:3], ob[:3]) == pytest.approx(math.dist(p[:3], mb[:3]), abs=1e-9)


def test_no_odometry_pose_means_no_transform() -> None:
    a = FrameAlignment()
    assert a.is_identity and a.offset_m == 0.0
    req = _request(("right", 0.0, -0.1, 0.0, 0.0), None)
    assert request_to_map(req, a) is req
    plan = Plan((Footstep("left", 0.3, 0.1, 0.0, 0.0),), (1.0,), 1, 0.0)
    assert plan_to_motion(plan, a) is plan


def test_a_kept_target_comes_back_exactly() -> None:
    a = FrameAlignment(0.031, -0.017, 0.012, 0.02)
    held = m.Footstep(side="left", x=1.234567, y=0.1, z=0.02, yaw=0.01)
    in_map = a.to_map(held.x, held.y, held.z, held.yaw)
    plan = Plan(
        (Footstep("left", *in_map), Footstep("right", 1.5, -0.1, 0.0, 0.0)),
        (1.0, 1.0),
        1,
        0.0,
        kept_target=True,
    )
    out = plan_to_motion(plan, a, held)
    assert out.footsteps[0] == Footstep("left", held.x, held.y, held.z, held.yaw)
    assert _close(out.footsteps[1][1:], a.to_motion(1.5, -0.1, 0.0, 0.0))


def _request(stance: tuple, target: tuple | None, seq: int = 1, w: int | None = 1) -> m.PlanRequest:
    tgt = None
    if target is not None:
        tgt = m.Footstep(side=target[0], x=target[1], y=target[2], z=target[3], yaw=target[4])
    return m.PlanRequest(
        seq=seq,
        stamp_ns=time.monotonic_ns(),
        sim_time_s=0.0,
        reason="swing_refresh" if tgt is not None else "startup",
        phase="single" if tgt is not None else "double",
        swing_side=tgt.side if tgt is not None else None,
        step_index=0,
        target=tgt,
        stance=m.Footstep(side=stance[0], x=stance[1], y=stance[2], z=stance[3], yaw=stance[4]),
        swing_pos=None if tgt is None else (tgt.x - 0.1, tgt.y, tgt.z + 0.05),
        swing_remaining_s=0.05 if tgt is not None else 0.0,  # under the retarget lock: kept
        goal=None,
        frame_world_seq=w,
    )


@pytest.fixture(scope="module")
def drifted() -> dict:
    """One stepping-stones frame, rendered once without and once with an odometry torso pose that
    has drifted from the world by (+7 cm, -4 cm, +3 cm, +0.05 rad)."""
    course = load_course("stepping-stones", SEED)
    x, y, _ = course.start
    torso = (x, y, 0.8)
    drift = FrameAlignment(0.07, -0.04, 0.03, 0.05)
    odom = drift.to_motion(*torso, 0.0)

    def ws(odom_torso: m.Pose | None) -> m.WorldState:
        return m.WorldState(
            seq=1,
            stamp_ns=time.monotonic_ns(),
            sim_time_s=0.0,
            torso=m.Pose(pos=torso, quat=QUAT_ID),
            left_foot=m.Pose(pos=(x, y + 0.1, 0.0), quat=QUAT_ID),
            right_foot=m.Pose(pos=(x, y - 0.1, 0.0), quat=QUAT_ID),
            left_contact=True,
            right_contact=True,
            blocks=(),
            phase="double",
            swing_side=None,
            phase_progress=0.0,
            step_index=0,
            qpos=None,
            odom_torso=odom_torso,
        )

    def render(state: m.WorldState) -> m.DepthFrame:  # a fresh camera: the same VIO noise
        cam = DepthCamera(course, load_camera_config(None, SEED))
        try:
            return CameraCore(cam, lockstep=True, seed=SEED).render(state)
        finally:
            cam.close()

    plain = render(ws(None))
    shifted = render(ws(m.Pose(pos=odom[:3], quat=_yaw_quat(odom[3]))))
    return {"course": course, "plain": plain, "shifted": shifted, "drift": drift}


def test_the_camera_passes_motions_torso_on_with_the_frame(drifted: dict) -> None:
    plain, shifted = drifted["plain"], drifted["shifted"]
    assert plain.odom_base is None and shifted.odom_base is not None
    assert np.array_equal(plain.depth, shifted.depth) and plain.base == shifted.base
    assert m.DepthFrame.decode(shifted.encode()) == shifted
    a = alignment_from_frame(shifted)
    b = drifted["drift"]
    # the VIO's own white noise is in `base`: the alignment is the drift to within it
    assert a.offset_m == pytest.approx(b.offset_m, abs=0.01)
    assert a.dyaw == pytest.approx(b.dyaw, abs=0.01)
    assert alignment_from_frame(plain).is_identity


def test_a_plan_asked_in_a_drifted_frame_comes_back_in_it(drifted: dict) -> None:
    """Same frame, same request seen from two frames: the answers are the same footholds."""
    course, plain, shifted = drifted["course"], drifted["plain"], drifted["shifted"]
    cfg = load(VisionConfig, CONFIG_TOML, section="vision")
    x, y, yaw = course.start
    stance_world = ("right", x, y - 0.1, 0.0, yaw)
    a = alignment_from_frame(shifted)  # what vision will use: exactly the inverse of this
    stance_motion = ("right", *a.to_motion(*stance_world[1:]))

    ref = VisionCore(cfg, course, mode="lockstep", seed=SEED)
    ref.on_frame(plain, 0)
    (want,) = ref.on_request(_request(stance_world, None), 0)
    assert want.status in ("ok", "partial") and want.footsteps

    core = VisionCore(cfg, course, mode="lockstep", seed=SEED)
    core.on_frame(shifted, 0)
    (got,) = core.on_request(_request(stance_motion, None), 0)
    assert [f.side for f in got.footsteps] == [f.side for f in want.footsteps]
    for g, w in zip(got.footsteps, want.footsteps, strict=True):
        assert _close(a.to_map(g.x, g.y, g.z, g.yaw), (w.x, w.y, w.z, w.yaw), 1e-6)
    assert core.frame_offset_m == pytest.approx(a.offset_m)
    assert "frames 8." in core.progress()  # ~8.6 cm apart, shown to the user

    # without the odometry pose the planner takes the drifted stance for a map-frame one: the
    # footholds it returns are somewhere else (this is what walked the soak off its stones)
    blind = VisionCore(cfg, course, mode="lockstep", seed=SEED)
    blind.on_frame(plain, 0)
    (off,) = blind.on_request(_request(stance_motion, None), 0)
    assert not off.footsteps or any(
        not _close(a.to_map(g.x, g.y, g.z, g.yaw), (w.x, w.y, w.z, w.yaw), 1e-3)
        for g, w in zip(off.footsteps, want.footsteps, strict=False)
    )


def test_a_held_swing_target_round_trips_through_the_map_frame(drifted: dict) -> None:
    course, shifted = drifted["course"], drifted["shifted"]
    cfg = load(VisionConfig, CONFIG_TOML, section="vision")
    a = alignment_from_frame(shifted)
    x, y, yaw = course.start
    first = VisionCore(cfg, course, mode="lockstep", seed=SEED)
    first.on_frame(shifted, 0)
    stance = ("right", *a.to_motion(x, y - 0.1, 0.0, yaw))
    (plan,) = first.on_request(_request(stance, None), 0)
    f0 = plan.footsteps[0]
    # mid-swing: the held target is the first footstep; a replan that keeps it returns it unchanged
    req = _request(stance, (f0.side, f0.x, f0.y, f0.z, f0.yaw), seq=2)
    (again,) = first.on_request(req, 0)
    assert again.footsteps and again.footsteps[0] == dataclasses.replace(f0)
