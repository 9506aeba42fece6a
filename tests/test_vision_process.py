"""The Vision PC's processes (`stepstone camera`, `stepstone vision`, issue 5, README "Two-process behaviour").

Cross-process tests start both as real OS processes (`python -m deploy.cli camera|vision ...`) on
free loopback ports under a private key prefix; this test process is a real Zenoh peer that plays
the motion process (publishes WorldState and PlanRequest, reads FootstepArray). No mocks. Before
them: the pure conversions, `VisionCore` (the protocol's state machine) and `stepstone replay` on a
log written with the MCAP recorder.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
import uuid
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest

from deploy.cli import main as cli_main
from robot.geometry import pose_matrix
from robot.sole import sole_corners
from shared import messages as m
from shared.bus import (
    BusConfig,
    Mailbox,
    StatusBoard,
    free_tcp_port,
    open_session,
    topic_mailbox,
    topic_publisher,
)
from shared.config import load
from shared.keys import Keys
from shared.run_logger import open_run_log
from sim.camera import DepthCamera
from sim.camera_node import (
    CameraCore,
    depth_frame_from_image,
    depth_m_to_u16,
    load_camera_config,
)
from sim.catalog import load_course
from sim.course import Block, Course
from vision_pc.alignment import FrameAlignment, alignment_from_frame
from vision_pc.conversions import (
    MapEntry,
    PlanTimings,
    depth_u16_to_m,
    failed_plan,
    footstep_array_from_plan,
    map_frame,
    map_summary_from_map,
    mapping_inputs_from_frame,
    plan_request_from_msg,
    planner_seed,
)
from vision_pc.core import VisionConfig, VisionCore
from vision_pc.grid import ground_truth_map
from vision_pc.plan_types import Footstep as PlanFootstep
from vision_pc.plan_types import Plan
from vision_pc.target_trust import target_hidden_by_swing, target_unobserved

ROOT = Path(__file__).resolve().parents[1]
SEED = 3  # an outward 8 cm shift (seed 2's inward shift: see the issue notes)
WAIT_S = 20.0  # bound of every wait for a process or a message
# The planner's default validity cover needs a stone >= ~0.255 m long for the 0.22 m sole; the
# built-in stones are 0.22-0.25 m (see the report of issue 5). These tests are about the processes,
# so they validate a 0.20 m sole with a tight cover (every first stone of seeds 0-7 then plans).
CONFIG_TOML = """
[vision.planner.safety]
sole_length_m = 0.20
inflation_m = 0.0
cover_nx = 15
cover_ny = 8
edge_slack_cells = 0.0
"""
QUAT_ID = (1.0, 0.0, 0.0, 0.0)


# ---------------------------------------------------------------------------------------------
# Message builders (what the motion process sends)


def _quat_yaw(yaw: float) -> tuple[float, float, float, float]:
    return (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))


def world_state(
    seq: int,
    t: float,
    torso_xyz: tuple[float, float, float],
    blocks: tuple[m.BlockPose, ...] = (),
    phase: str = "double",
    swing_side: str | None = None,
) -> m.WorldState:
    x, y, z = torso_xyz
    return m.WorldState(
        seq=seq,
        stamp_ns=time.monotonic_ns(),
        sim_time_s=t,
        torso=m.Pose(pos=(x, y, z), quat=QUAT_ID),
        left_foot=m.Pose(pos=(x, y + 0.1, z - 0.8), quat=QUAT_ID),
        right_foot=m.Pose(pos=(x, y - 0.1, z - 0.8), quat=QUAT_ID),
        left_contact=swing_side != "left",
        right_contact=swing_side != "right",
        blocks=blocks,
        phase=phase,
        swing_side=swing_side,
        phase_progress=0.0,
        step_index=0,
        qpos=None,
    )


def plan_request(
    seq: int,
    w: int | None,
    stance: tuple,
    goal: tuple[float, float] | None,
    *,
    t: float = 0.0,
    swing: tuple | None = None,
    reason: str = "single_support_start",
    step_index: int = 0,
) -> m.PlanRequest:
    """`stance` = (side, x, y, z, yaw); `swing` = (target (side, x, y, z, yaw), xy now, remaining s)."""
    target = swing_pos = None
    remaining = 0.0
    if swing is not None:
        tg, xy, remaining = swing
        target = m.Footstep(side=tg[0], x=tg[1], y=tg[2], z=tg[3], yaw=tg[4])
        swing_pos = (xy[0], xy[1], tg[3] + 0.05)
    return m.PlanRequest(
        seq=seq,
        stamp_ns=time.monotonic_ns(),
        sim_time_s=t,
        reason=reason,
        phase="single" if swing is not None else "double",
        swing_side=target.side if target is not None else None,
        step_index=step_index,
        target=target,
        stance=m.Footstep(side=stance[0], x=stance[1], y=stance[2], z=stance[3], yaw=stance[4]),
        swing_pos=swing_pos,
        swing_remaining_s=remaining,
        goal=m.Goal(x=goal[0], y=goal[1]) if goal is not None else None,
        frame_world_seq=w,
    )


def start_stance(course: Course) -> tuple:
    x, y, yaw = course.start
    return ("right", x, y - 0.1, 0.0, yaw)


def on_block(block: Block, f: m.Footstep | PlanFootstep) -> bool:
    return bool(block.contains_xy(np.array([[f.x, f.y]]))[0])


def sole_on(block: Block, f: m.Footstep | PlanFootstep) -> bool:
    """The whole sole (0.22 x 0.13 m) on the block's top."""
    return bool(block.contains_xy(sole_corners(f.x, f.y, f.yaw)).all())


def steps_of(arr: m.FootstepArray) -> list[tuple]:
    return [f.as_tuple() for f in arr.footsteps]


# ---------------------------------------------------------------------------------------------
# Pure conversions


def test_depth_round_trip_and_frame_poses() -> None:
    z = np.array([[0.0, 0.2504, 1.0], [4.9996, np.nan, 70.0]], np.float32)
    mm = depth_m_to_u16(z)
    assert mm.dtype == np.uint16 and mm.tolist() == [[0, 250, 1000], [5000, 0, 65535]]
    back = depth_u16_to_m(mm)
    assert back.dtype == np.float32 and back[0, 0] == 0.0
    assert np.allclose(back[:1, 1:], [0.25, 1.0], atol=1e-6)

    course = load_course("stepping-stones", SEED)
    cfg = load_camera_config(None, SEED)
    with DepthCamera(course, cfg) as cam:
        T = pose_matrix((0.02, -0.01, 0.81), _quat_yaw(0.1))
        img = cam.render(T, stamp_ns=0)
    frame = depth_frame_from_image(
        img, seq=7, stamp_ns=123, sim_time_s=1.5, world_seq=4, T_torso_cam=cfg.T_torso_cam()
    )
    again = m.DepthFrame.decode(frame.encode())
    assert again == frame and again.world_seq == 4 and again.depth.shape == (288, 320)
    depth, k, T_cam, base = mapping_inputs_from_frame(again)
    assert (k.width, k.height) == (320, 288) and k.fx == pytest.approx(img.intrinsics.fx)
    assert np.abs(depth - img.depth).max() <= 0.0005 + 1e-6  # 1 mm counts
    assert np.allclose(T_cam, img.camera_pose_world, atol=1e-9)
    # the base pose the vision side gets is the VIO's torso pose, the map frame of the frame
    assert np.allclose(base, img.base_pose_world, atol=1e-9)
    assert base == pytest.approx((0.02, -0.01, 0.1), abs=0.01)


def test_plan_request_conversion() -> None:
    goal = (3.0, 0.0)
    req = plan_request(5, 3, ("right", 0.3, -0.1, 0.02, 0.05), None, t=2.0)
    p = plan_request_from_msg(req, seed=11, default_goal=goal)
    assert (p.stance_side, p.stance_pose, p.swing, p.goal, p.seed) == (
        "right",
        (0.3, -0.1, 0.02, 0.05),
        None,
        goal,
        11,
    )
    tgt = ("left", 0.6, 0.1, 0.0, 0.02)
    req = plan_request(
        6, None, ("right", 0.3, -0.1, 0.0, 0.0), (2.0, 0.5), swing=(tgt, (0.4, 0.1), 0.3)
    )
    p = plan_request_from_msg(req, seed=1, default_goal=goal)
    assert p.goal == (2.0, 0.5)
    assert p.swing is not None and p.swing.side == "left" and p.swing.xy == (0.4, 0.1)
    assert p.swing.target == (0.6, 0.1, 0.0, 0.02) and p.swing.remaining_s == 0.3
    # the planner seed: a function of (run seed, request seq) only
    assert planner_seed(3, 10) == planner_seed(3, 10) >= 0
    assert len({planner_seed(3, 10), planner_seed(3, 11), planner_seed(4, 10)}) == 3
    assert planner_seed(-1, 0) >= 0


def _entry(grid=None) -> MapEntry:
    from vision_pc.grid import SteppableMap

    g = grid if grid is not None else SteppableMap.empty("test")
    return MapEntry(g, 9, 4, 1.25, 1_000, 5_000_000, 7_000_000, 100)


def test_footstep_array_conversion() -> None:
    req = plan_request(5, 4, ("right", 0.0, -0.1, 0.0, 0.0), (3.0, 0.0), t=1.3)
    steps = tuple(PlanFootstep(s, 0.3 * (i + 1), 0.1 if s == "left" else -0.1, 0.0, 0.0)
                  for i, s in enumerate(("left", "right", "left", "right")))  # fmt: skip
    plan = Plan(steps, (0.9, 0.8, 0.7, 0.6), 768, 2.0, objective=5.5)
    t = PlanTimings(
        received_ns=2_000_000, publish_ns=9_000_000, planning_ns=3_000_000, map=_entry()
    )
    arr = footstep_array_from_plan(plan, req, t, seq=3)
    assert m.FootstepArray.decode(arr.encode()) == arr
    assert arr.status == "ok" and arr.reason == "" and arr.samples == 768 and arr.score == 5.5
    assert [f.as_tuple() for f in arr.footsteps] == [tuple(f) for f in steps]
    assert (arr.request_seq, arr.request_stamp_ns, arr.request_sim_time_s) == (5, req.stamp_ns, 1.3)
    assert (arr.frame_seq, arr.sim_time_s, arr.mapping_ns) == (9, 1.25, 5_000_000)
    assert arr.request_to_publish_ns == 7_000_000 and arr.planning_ns == 3_000_000
    assert arr.capture_to_map_ns == 6_999_000 and arr.frame_age_ns == 8_999_000
    part = footstep_array_from_plan(
        dataclasses.replace(plan, footsteps=steps[:2], safety=(0.9, 0.8)), req, t, seq=4
    )
    assert part.status == "partial" and part.reason == "2 of 4 footsteps"
    assert not arr.target_invalid  # out of a swing, and a swing target that held: False
    for valid, flag in ((None, False), (True, False), (False, True)):
        a = footstep_array_from_plan(dataclasses.replace(plan, target_valid=valid), req, t, seq=6)
        assert a.target_invalid is flag and m.FootstepArray.decode(a.encode()) == a
    fail = footstep_array_from_plan(
        failed_plan("no_map: none yet"), req, PlanTimings(5, 4, 0), seq=5
    )
    assert m.FootstepArray.decode(fail.encode()) == fail
    assert fail.status == "failed" and fail.reason == "no_map: none yet" and fail.footsteps == ()
    assert fail.frame_seq is None and fail.frame_age_ns is None and fail.request_to_publish_ns == 0


@pytest.fixture(scope="module")
def rendered() -> dict:
    """Lockstep camera + vision cores on moving-stone: three frames (start, near s4, s5 shifted)."""
    course = load_course("moving-stone", SEED)
    cfg = load(VisionConfig, CONFIG_TOML, section="vision")
    cam = DepthCamera(course, load_camera_config(None, SEED))
    core = CameraCore(cam, lockstep=True, seed=SEED)
    fh = course.footholds
    near = ((fh[2][1] + fh[3][1]) / 2, 0.0, fh[3][3] + 0.8)
    s5 = course.block("s5")
    moved = np.add(s5.center, course.events[0].delta)
    bp = m.BlockPose(id="s5", pos=tuple(float(v) for v in moved), quat=_quat_yaw(s5.yaw))
    frames = [
        core.render(world_state(1, 0.0, (*course.start[:2], 0.8))),
        core.render(world_state(2, 4.0, near)),
        core.render(world_state(3, 4.1, near, (bp,))),
    ]
    again = CameraCore(
        DepthCamera(course, load_camera_config(None, SEED)), lockstep=True, seed=SEED
    )
    first_again = again.render(world_state(1, 0.0, (*course.start[:2], 0.8)))
    cam.close()
    again.camera.close()
    return {"course": course, "cfg": cfg, "frames": frames, "first_again": first_again,
            "moved_s5": Block("s5", tuple(moved), s5.size, s5.yaw)}  # fmt: skip


def test_camera_core_is_deterministic_in_lockstep(rendered: dict) -> None:
    a, b = rendered["frames"][0], rendered["first_again"]
    assert np.array_equal(a.depth, b.depth) and a.camera == b.camera and a.base == b.base
    assert [f.world_seq for f in rendered["frames"]] == [1, 2, 3]
    assert [f.seq for f in rendered["frames"]] == [1, 2, 3]
    assert np.count_nonzero(a.depth) > 0.9 * a.depth.size  # stones, start block and the pit floor


def test_another_noise_draw_is_another_frame_of_the_same_scene() -> None:
    """`[camera] noise_draw` redraws the depth noise alone: the same draw twice is the same frame,
    another draw a different one of the same pose (a robustness check of a lockstep result)."""
    course = load_course("stepping-stones", SEED)
    ws = world_state(1, 0.0, (*course.start[:2], 0.8))
    depth = {}
    for draw in (0, 3, 3):
        cfg = dataclasses.replace(load_camera_config(None, SEED), noise_draw=draw)
        core = CameraCore(DepthCamera(course, cfg), lockstep=True, seed=SEED)
        f = core.render(ws)
        core.camera.close()
        if draw in depth:
            assert np.array_equal(f.depth, depth[draw])
        depth[draw] = f.depth
    a, b = depth[0].astype(float), depth[3].astype(float)
    both = (a > 0) & (b > 0)
    assert both.mean() > 0.9 and not np.array_equal(a, b)
    assert np.median(np.abs(a - b)[both]) < 0.05 * np.median(a[both])  # the same scene


def test_a_world_state_received_twice_changes_no_later_frame_in_lockstep() -> None:
    """A world state re-sent (a test's retry, a bus duplicate) gets its frame again and leaves the
    VIO's noise where it was: the next frame is the one a camera that saw it once renders. Before,
    the second render drew the VIO's noise again, and a lockstep pair's footsteps moved 2 mm with
    the timing of a retry (fresh-clone run 10 of issue 14)."""
    course = load_course("stepping-stones", SEED)
    ws1 = world_state(1, 0.0, (*course.start[:2], 0.8))
    ws2 = world_state(2, 0.5, (course.start[0] + 0.1, course.start[1], 0.8))
    frames = []
    for sent in ([ws1, ws1, ws2], [ws1, ws2]):
        core = CameraCore(
            DepthCamera(course, load_camera_config(None, SEED)), lockstep=True, seed=SEED
        )
        frames.append([core.render(ws) for ws in sent])
        core.camera.close()
    (a1, a1_again, a2), (b1, b2) = frames
    assert a1_again is a1
    assert a2.camera == b2.camera and a2.base == b2.base and np.array_equal(a2.depth, b2.depth)
    assert a2.seq == b2.seq == 2


def test_map_summary_of_a_frame(rendered: dict) -> None:
    course = rendered["course"]
    entry = map_frame(rendered["frames"][0], rendered["cfg"].mapping, time.monotonic_ns)
    s = map_summary_from_map(entry, seq=1, publish_ns=5, grid_resolution_m=0.02)
    assert m.MapSummary.decode(s.encode()) == s
    assert s.frame_seq == 1 and s.mapping_ns > 0 and "segment" in s.stage_ns
    s1 = course.block("s1")
    tops = [r for r in s.regions if s1.contains_xy(r.outline.mean(0, keepdims=True))[0]]
    assert len(tops) == 1 and tops[0].height_m == pytest.approx(s1.top_z, abs=0.01)
    assert 0.8 * s1.size[0] * s1.size[1] < tops[0].area_m2 < 1.2 * s1.size[0] * s1.size[1]
    # the world-aligned height grid has the stone's top at the stone's centre
    gx, gy = s.grid_origin_xy
    i = int((s1.center[0] - gx) / s.grid_resolution_m)
    j = int((s1.center[1] - gy) / s.grid_resolution_m)
    assert s.grid_z[i, j] == pytest.approx(s1.top_z, abs=0.01)


def test_vision_core_lockstep_protocol(rendered: dict) -> None:
    course, cfg, frames = rendered["course"], rendered["cfg"], rendered["frames"]
    now = [0]
    core = VisionCore(cfg, course, mode="lockstep", seed=SEED, clock=lambda: now[0])
    assert core.planner_cfg.time_budget_ms == 0.0  # lockstep: sample budget only
    # the request comes before its frame: it waits, and is answered when the frame is mapped
    req = plan_request(1, 1, start_stance(course), course.goal)
    assert core.on_request(req, 10) == []
    summary, answers = core.on_frame(frames[0], 20)
    assert summary is not None and summary.frame_seq == 1  # the first map is summarised
    assert len(answers) == 1 and answers[0].request_seq == 1 and answers[0].frame_seq == 1
    first = answers[0]
    assert first.status in ("ok", "partial") and on_block(course.block("s1"), first.footsteps[0])
    # the frame first, then the request: answered at once, identical footsteps
    again = core.on_request(req, 30)
    assert len(again) == 1 and steps_of(again[0]) == steps_of(first)
    # a request naming a frame that never comes: "failed" after the bounded wait
    core.on_request(plan_request(2, 99, start_stance(course), None), now[0])
    assert core.expire() == []
    now[0] += int(cfg.lockstep_frame_wait_s * 1e9)
    (late,) = core.expire()
    assert late.status == "failed" and late.request_seq == 2 and "world seq 99" in late.reason
    # realtime: no map yet -> failed, with no frame stamps
    rt = VisionCore(cfg, course, mode="realtime", seed=SEED)
    (nomap,) = rt.on_request(plan_request(1, None, start_stance(course), None), time.monotonic_ns())
    assert (
        nomap.status == "failed" and nomap.reason.startswith("no_map") and nomap.frame_seq is None
    )


def test_vision_core_no_replan_resends_the_step_plan(rendered: dict) -> None:
    course, cfg, frames = rendered["course"], rendered["cfg"], rendered["frames"]
    core = VisionCore(cfg, course, mode="lockstep", seed=SEED, replan=False)
    core.on_frame(frames[1], 0)
    core.on_frame(frames[2], 0)  # s5 moved in this one
    fh = course.footholds
    stance, tgt = fh[3], fh[4]
    (a,) = core.on_request(plan_request(1, 2, stance, course.goal, step_index=4), 0)
    refresh = plan_request(2, 3, stance, course.goal, swing=(tgt, tgt[1:3], 0.4),
                           reason="swing_refresh", step_index=4)  # fmt: skip
    (b,) = core.on_request(refresh, 0)
    assert b.request_seq == 2 and steps_of(b) == steps_of(a) and b.planning_ns == 0
    assert core.resent == 1
    # with replanning the same refresh follows the moved stone instead
    live = VisionCore(cfg, course, mode="lockstep", seed=SEED)
    live.on_frame(frames[2], 0)
    (c,) = live.on_request(refresh, 0)
    assert c.footsteps, c.reason
    assert on_block(rendered["moved_s5"], c.footsteps[0])
    assert not sole_on(rendered["moved_s5"], a.footsteps[0])  # the old landing overhangs it


def test_realtime_core_replans_the_swing_on_each_new_map(rendered: dict) -> None:
    """Realtime: a new map during the swing is planned at once for the swing's last request (its
    remaining time advanced), so a moved stone is followed without waiting for the next request."""
    course, cfg, frames = rendered["course"], rendered["cfg"], rendered["frames"]
    now = [0]
    core = VisionCore(cfg, course, mode="realtime", seed=SEED, clock=lambda: now[0])
    core.warm_up(course)  # compiled kernels: the realtime time budget is not spent compiling
    summary, answers = core.on_frame(frames[1], 0)
    assert answers == []  # no request yet
    fh = course.footholds
    stance, tgt = fh[3], fh[4]
    refresh = plan_request(5, None, stance, course.goal, swing=(tgt, tgt[1:3], 0.4),
                           reason="swing_refresh", step_index=4)  # fmt: skip
    (a,) = core.on_request(refresh, 0)
    assert a.frame_seq == frames[1].seq and a.footsteps
    now[0] = 30_000_000  # 30 ms later the frame with s5 moved is mapped
    _, answers = core.on_frame(frames[2], now[0])
    (b,) = answers
    assert b.request_seq == 5 and b.frame_seq == frames[2].seq and core.map_replans == 1
    assert on_block(rendered["moved_s5"], b.footsteps[0]), b.footsteps[0]
    # the answer's own stamps still give the link: received at 0, published after the map
    assert b.request_to_publish_ns >= 30_000_000
    # a request older than live_request_s is not re-planned any more
    now[0] += int(cfg.live_request_s * 1e9) + 1
    assert core.on_frame(frames[2], now[0])[1] == []
    # double support requests are answered once, not on every map
    core.on_request(plan_request(6, None, stance, course.goal), now[0])
    assert core.on_frame(frames[1], now[0])[1] == []
    # lockstep never answers on its own (a request names its frame)
    lock = VisionCore(cfg, course, mode="lockstep", seed=SEED)
    lock.on_frame(frames[1], 0)
    lock.on_request(dataclasses.replace(refresh, frame_world_seq=2), 0)
    assert lock.on_frame(frames[2], 0)[1] == [] and lock.map_replans == 0


def test_a_live_replan_holds_the_newest_landing_not_the_requests(rendered: dict) -> None:
    """Re-planning a swing on each new map starts from the landing vision last sent for that swing
    (the one motion holds now), not from the target in the request: from the request's, the
    planner's hysteresis pulled the landing back to a target already left (a 5.8 cm flip and back
    within 20 ms was measured at the end of a realtime run)."""
    course, cfg, frames = rendered["course"], rendered["cfg"], rendered["frames"]
    now = [0]
    core = VisionCore(cfg, course, mode="realtime", seed=SEED, clock=lambda: now[0])
    core.warm_up(course)
    held: list[tuple[float, ...]] = []
    plan = core.planner.plan

    def spy(grid, preq):
        if preq.swing is not None:
            held.append(tuple(preq.swing.target))
        return plan(grid, preq)

    core.planner.plan = spy
    core.on_frame(frames[1], 0)
    fh = course.footholds
    stance, on_stone = fh[3], fh[4]
    off = (on_stone[0], on_stone[1], on_stone[2] + 0.2, on_stone[3], on_stone[4])  # over the pit
    refresh = plan_request(5, None, stance, course.goal, swing=(off, on_stone[1:3], 0.4),
                           reason="swing_refresh", step_index=4)  # fmt: skip
    (a,) = core.on_request(refresh, 0)
    assert held[-1][:2] == pytest.approx(off[1:3])
    landing = a.footsteps[0]  # a landing on the stone: the target moved
    assert math.hypot(landing.x - off[1], landing.y - off[2]) > 0.05
    now[0] = 30_000_000
    (b,) = core.on_frame(frames[1], now[0])[1]  # the next map, the same request
    assert held[-1][:2] == pytest.approx((landing.x, landing.y), abs=1e-9)
    assert held[-1][3] == pytest.approx(landing.yaw, abs=1e-9)
    k = b.footsteps[0]  # kept (to rounding): no re-planning from over the pit again
    assert (k.x, k.y, k.yaw) == pytest.approx((landing.x, landing.y, landing.yaw), abs=1e-9)
    # a request for another step is planned from its own target again
    core.on_request(dataclasses.replace(refresh, seq=6, step_index=5), now[0])
    assert held[-1][:2] == pytest.approx(off[1:3])


def test_a_target_hidden_by_the_swing_foot_is_trusted_only_if_the_rest_is_ground(
    rendered: dict,
) -> None:
    course, cfg, frames = rendered["course"], rendered["cfg"], rendered["frames"]
    near = map_frame(frames[1], cfg.mapping, time.monotonic_ns)  # s5 in place
    moved = map_frame(frames[2], cfg.mapping, time.monotonic_ns)  # s5 shifted 8 cm
    side, x, y, z, yaw = course.footholds[4]  # the landing on s5
    cam = near.T_world_cam[:3, 3]
    # the swing foot on the line of sight from the camera to the target's toe, 20 % of the way
    toe = np.array([x + 0.11 * math.cos(yaw), y + 0.11 * math.sin(yaw), z])
    foot = toe + 0.2 * (cam - toe) - np.array([0.0, 0.0, 0.08])
    pose = (x, y, z, yaw)
    assert target_hidden_by_swing(near, pose, tuple(foot))
    # the same foot over the moved stone: visible parts of the old target are off the stone
    assert not target_hidden_by_swing(moved, pose, tuple(foot))
    # a foot far from the line of sight hides nothing
    assert not target_hidden_by_swing(near, pose, (x - 0.6, y + 0.3, z + 0.05))


def test_a_target_partly_out_of_view_is_trusted_only_while_what_is_seen_of_it_holds(
    rendered: dict,
) -> None:
    """Trust the hidden, believe the visible: a landing the camera sees only in part (here the
    image ends across its sole) is kept while the part in view still lies on its stone, and not
    once that part shows the stone moved; one seen whole is the map's to judge."""
    course, cfg, frames = rendered["course"], rendered["cfg"], rendered["frames"]
    near = map_frame(frames[1], cfg.mapping, time.monotonic_ns)  # s5 in place
    moved = map_frame(frames[2], cfg.mapping, time.monotonic_ns)  # s5 shifted 8 cm
    _, x, y, z, yaw = course.footholds[4]  # the landing on s5
    pose = (x, y, z, yaw)
    assert not target_unobserved(near, pose, None)  # seen whole: the map judges it
    # the image cut so that its border crosses the sole: some of it unseen, the rest on s5
    k = near.intrinsics
    R, t = near.T_world_cam[:3, :3], near.T_world_cam[:3, 3]
    toe_heel = np.array([[x + d * math.cos(yaw), y + d * math.sin(yaw), z] for d in (-0.11, 0.11)])
    pc = (toe_heel - t) @ R
    v = k.fy * pc[:, 1] / pc[:, 2] + k.cy  # image rows of heel and toe
    cut = dataclasses.replace(k, height=int(round(v.mean())))
    cut_near = dataclasses.replace(near, intrinsics=cut)
    cut_moved = dataclasses.replace(moved, intrinsics=cut)
    assert target_unobserved(cut_near, pose, None)
    assert not target_unobserved(cut_moved, pose, None)  # what is seen shows the stone moved
    # wholly out of view (the image ends above it): nothing seen contradicts it
    gone = dataclasses.replace(near, intrinsics=dataclasses.replace(k, height=int(min(v)) - 20))
    assert target_unobserved(gone, pose, None)


def test_a_partly_seen_target_at_the_very_edge_of_its_stone_is_not_trusted(rendered: dict) -> None:
    """What is seen of a trusted target must hold a centimetre beyond its sole: a stone that moved
    under it so that the sole's seen side now ends at the stone's edge is re-planned (a random
    moving stone's landing, kept so, was measured 0.7 mm over the edge)."""
    course, cfg, frames = rendered["course"], rendered["cfg"], rendered["frames"]
    near = map_frame(frames[1], cfg.mapping, time.monotonic_ns)
    _, x, y, z, _ = course.footholds[4]
    stone = Block("st", (x, y, z - 0.05), (0.30, 0.25, 0.1), 0.0)
    grid = ground_truth_map([stone], (x - 0.5, y, 0.0), (0.0, 1.0), (-0.5, 0.5), 0.01)
    k = near.intrinsics
    R, t = near.T_world_cam[:3, :3], near.T_world_cam[:3, 3]
    v = k.fy * ((np.array([x, y, z]) - t) @ R)[1] / ((np.array([x, y, z]) - t) @ R)[2] + k.cy
    entry = dataclasses.replace(
        near, grid=grid, intrinsics=dataclasses.replace(k, height=int(round(v)))
    )  # the image ends across the stone's middle: a centred sole is half seen
    room = (0.25 - 0.13) / 2  # from the sole's side to the stone's, centred
    assert target_unobserved(entry, (x, y, z, 0.0), None)
    assert target_unobserved(entry, (x, y + room - 0.02, z, 0.0), None)  # 2 cm to the edge
    assert not target_unobserved(entry, (x, y + room - 0.004, z, 0.0), None)  # 4 mm
    assert not target_unobserved(entry, (x, y + room + 0.01, z, 0.0), None)  # over it


# ---------------------------------------------------------------------------------------------
# Real processes over real Zenoh


@dataclasses.dataclass
class Pair:
    """camera + vision processes and this test's peer (plays motion)."""

    course: Course
    keys: Keys
    session: object
    procs: dict[str, subprocess.Popen]
    logs: dict[str, Path]
    board: StatusBoard
    steps: Mailbox
    depth: Mailbox
    pub_ws: object
    pub_req: object
    waited: dict[str, str] = dataclasses.field(default_factory=dict)  # lockstep: start-up waits

    def log_text(self, name: str) -> str:
        return self.logs[name].read_text(errors="replace")

    def exchange(self, ws: m.WorldState | None, req: m.PlanRequest) -> m.FootstepArray:
        """Publish a world state (lockstep: wait for its depth frame) and a request; its answer."""
        if ws is not None:
            self.pub_ws.put(ws)
            if ws.seq is not None and not until(lambda: self._frame_of(ws.seq), 10.0):
                self.pub_ws.put(ws)  # the very first samples can precede the route
                assert until(lambda: self._frame_of(ws.seq), WAIT_S), self.diagnose()
        self.pub_req.put(req)
        deadline = time.monotonic() + WAIT_S
        resent = False
        while time.monotonic() < deadline:
            if self.steps.wait(0.2):
                arr, _ = self.steps.take()
                if arr is not None and arr.request_seq == req.seq:
                    return arr
            elif not resent and time.monotonic() > deadline - WAIT_S / 2:
                self.pub_req.put(req)
                resent = True
        raise AssertionError(f"no answer to request {req.seq}\n{self.diagnose()}")

    def _frame_of(self, world_seq: int) -> bool:
        f, _ = self.depth.take()
        if f is not None:
            self.last_frame = f
        return (
            getattr(self, "last_frame", None) is not None and self.last_frame.world_seq == world_seq
        )

    def diagnose(self) -> str:
        return "\n".join(
            f"--- {n} (rc {p.poll()}):\n{self.log_text(n)[-3000:]}" for n, p in self.procs.items()
        )


def until(pred: Callable[[], bool], timeout_s: float = WAIT_S, dt: float = 0.02) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(dt)
    return pred()


def _stop(proc: subprocess.Popen) -> None:
    """SIGTERM, then SIGKILL if it has not exited within 5 s."""
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(10)


@contextlib.contextmanager
def pair(tmp: Path, course_name: str, mode: str = "lockstep", seed: int = SEED) -> Iterator[Pair]:
    """Start camera and vision on free loopback ports, each linked to the others; kill in finally."""
    tmp.mkdir(parents=True, exist_ok=True)
    cfg_path = tmp / "run.toml"
    cfg_path.write_text(CONFIG_TOML)
    ports = {n: free_tcp_port() for n in ("test", "camera", "vision")}
    ep = {n: f"tcp/127.0.0.1:{p}" for n, p in ports.items()}
    prefix = f"test/vision-{uuid.uuid4().hex[:10]}"
    keys = Keys(prefix)
    env = dict(os.environ, MUJOCO_GL="egl", PYTHONUNBUFFERED="1")
    common = ["--course", course_name, "--mode", mode, "--seed", str(seed)]
    common += ["--config", str(cfg_path), "--key-prefix", prefix]
    links = {"camera": ["--connect", ep["test"]], "vision": ["--connect", ep["test"], "--connect", ep["camera"]]}  # fmt: skip
    procs: dict[str, subprocess.Popen] = {}
    logs = {n: tmp / f"{n}.log" for n in ("camera", "vision")}
    lockstep = mode == "lockstep"
    with open_session(BusConfig(mode="peer", listen=(ep["test"],))) as session:
        board = StatusBoard(session, keys)
        waited: dict[str, str] = {}

        def start(name: str) -> None:
            cmd = [sys.executable, "-m", "deploy.cli", name, *common, "--listen", ep[name], *links[name]]  # fmt: skip
            with open(logs[name], "w") as out:
                procs[name] = subprocess.Popen(
                    cmd, cwd=ROOT, env=env, stdout=out, stderr=subprocess.STDOUT
                )

        def await_wait(name: str) -> None:
            """Lockstep: `name` says whom it waits for, and is not ready before that reader is."""

            def says() -> str:
                st = board.latest().get(name)
                return st[0].detail if st and st[0].state == "starting" else ""

            assert until(lambda: says().startswith("waiting for"), 60.0), diagnose()
            waited[name] = says()

        def diagnose() -> str:
            return "\n".join(
                f"--- {n}:\n{logs[n].read_text(errors='replace')[-3000:]}" for n in procs
            )

        try:
            start("camera")
            if lockstep:  # no depth-frame reader yet: the camera must wait for one
                await_wait("camera")
            start("vision")
            if lockstep:  # the camera's reader came; the footsteps have none yet
                await_wait("vision")
            p = Pair(
                load_course(course_name, seed), keys, session, procs, logs, board,
                topic_mailbox(session, keys, "footsteps"), topic_mailbox(session, keys, "depth_frame"),
                topic_publisher(session, keys, "world_state", lockstep=lockstep),
                topic_publisher(session, keys, "plan_request", lockstep=lockstep), waited,
            )  # fmt: skip
            ok = board.wait_for(["camera", "vision"], ["ready"], 60.0)
            assert ok, p.diagnose()
            assert p.pub_ws.wait_matched(WAIT_S) and p.pub_req.wait_matched(WAIT_S), p.diagnose()
            yield p
        finally:
            for proc in procs.values():
                _stop(proc)
            board.close()


@pytest.fixture(scope="module")
def stones(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Pair]:
    with pair(tmp_path_factory.mktemp("stones"), "stepping-stones") as p:
        yield p


@pytest.fixture(scope="module")
def first_answer(stones: Pair) -> m.FootstepArray:
    c = stones.course
    ws = world_state(1, 0.0, (c.start[0], c.start[1], 0.8))
    return stones.exchange(ws, plan_request(1, 1, start_stance(c), c.goal))


def test_first_footstep_lands_on_the_first_stone(
    stones: Pair, first_answer: m.FootstepArray
) -> None:
    c, arr = stones.course, first_answer
    assert arr.status in ("ok", "partial"), arr.reason
    assert arr.request_seq == 1 and arr.frame_seq is not None and arr.frame_age_ns is not None
    assert arr.mapping_ns and arr.mapping_ns > 0 and arr.planning_ns > 0
    f0 = arr.footsteps[0]
    s1 = c.block("s1")
    assert f0.side == "left" and on_block(s1, f0), (f0, s1)
    assert f0.z == pytest.approx(s1.top_z, abs=0.015)
    for f in arr.footsteps:  # every footstep on a stone top, at its height
        b = c.block_under(f.x, f.y)
        assert b is not None and b.id != "start" and f.z == pytest.approx(b.top_z, abs=0.015)
    assert [f.side for f in arr.footsteps] == ["left", "right", "left", "right"][
        : len(arr.footsteps)
    ]


def test_lockstep_processes_are_ready_only_once_their_readers_subscribed(stones: Pair) -> None:
    """A sample put before its reader subscribed goes nowhere, and lockstep awaits every one: the
    camera waits for vision's depth-frame subscriber, vision for motion's footsteps subscriber."""
    assert stones.waited == {"camera": "waiting for vision", "vision": "waiting for motion"}
    assert "waiting for vision to subscribe" in stones.log_text("camera")
    assert "waiting for motion to subscribe" in stones.log_text("vision")


def test_same_request_twice_gives_identical_footsteps(
    stones: Pair, first_answer: m.FootstepArray
) -> None:
    c = stones.course
    again = stones.exchange(None, plan_request(1, 1, start_stance(c), c.goal))
    assert again.seq > first_answer.seq
    assert steps_of(again) == steps_of(first_answer) and again.safety == first_answer.safety


def test_map_summaries_are_published(stones: Pair, first_answer: m.FootstepArray) -> None:
    del first_answer  # a frame has been mapped
    box = topic_mailbox(stones.session, stones.keys, "map_summary")
    try:
        c = stones.course
        for k in range(3):  # every 3rd map is summarised: three frames give at least one
            stones.exchange(world_state(10 + k, 0.1 * (k + 1), (c.start[0], c.start[1], 0.8)),
                            plan_request(10 + k, 10 + k, start_stance(c), c.goal))  # fmt: skip
        assert box.wait(WAIT_S), stones.diagnose()
        s, _ = box.take()
        assert s is not None and s.regions and s.mapping_ns > 0 and s.grid_z is not None
    finally:
        box.close()


def test_bad_payloads_do_not_kill_vision(stones: Pair, first_answer: m.FootstepArray) -> None:
    del first_answer
    rng = np.random.default_rng(0)
    status = m.Status(seq=1, stamp_ns=1, process="x", state="ready")
    for _ in range(20):
        stones.session.put(stones.keys.plan_request, rng.bytes(int(rng.integers(1, 300))))
        stones.session.put(stones.keys.depth_frame, rng.bytes(64))
    stones.session.put(stones.keys.plan_request, status.encode())  # valid msgpack, wrong type
    c = stones.course
    arr = stones.exchange(world_state(20, 1.0, (c.start[0], c.start[1], 0.8)),
                          plan_request(20, 20, start_stance(c), c.goal))  # fmt: skip
    assert arr.status in ("ok", "partial")
    assert until(lambda: "bad plan_request" in stones.log_text("vision"), 5.0), stones.diagnose()
    assert "Traceback" not in stones.log_text("vision")
    assert all(p.poll() is None for p in stones.procs.values())
    assert stones.board.latest()["vision"][0].state == "ready"


def test_moved_stone_moves_the_landing(
    stones: Pair, first_answer: m.FootstepArray, tmp_path: Path
) -> None:
    """moving-stone: s5 shifted by the course's 8 cm mid-swing; the retarget follows it. Also: fresh
    processes on the same geometry and seed give the footsteps of the first answer."""
    with pair(tmp_path, "moving-stone") as p:
        c = p.course
        start = p.exchange(world_state(1, 0.0, (c.start[0], c.start[1], 0.8)),
                           plan_request(1, 1, start_stance(c), c.goal))  # fmt: skip
        same_geometry = [(b.center, b.size, b.yaw) for b in c.blocks] == [
            (b.center, b.size, b.yaw) for b in stones.course.blocks
        ]
        if same_geometry:  # lockstep: same world states and seed => same footsteps, any process
            assert steps_of(start) == steps_of(first_answer)
        fh = c.footholds
        near = ((fh[2][1] + fh[3][1]) / 2, 0.0, fh[3][3] + 0.8)
        stance = fh[3]  # the right foot on s4; the left swings from s3 to s5
        s5 = c.block("s5")
        a = p.exchange(world_state(2, 4.0, near), plan_request(2, 2, stance, c.goal, step_index=4))
        assert a.status in ("ok", "partial") and on_block(s5, a.footsteps[0]), a
        target = a.footsteps[0].as_tuple()
        delta = c.events[0].delta
        assert abs(delta[1]) == pytest.approx(0.08)
        moved = np.add(s5.center, delta)
        bp = m.BlockPose(id="s5", pos=tuple(float(v) for v in moved), quat=_quat_yaw(s5.yaw))
        ws = world_state(3, 4.2, near, (bp,), phase="single", swing_side="left")
        mid = ((fh[2][1] + target[1]) / 2, (fh[2][2] + target[2]) / 2)
        req = plan_request(3, 3, stance, c.goal, t=4.2, swing=(target, mid, 0.4),
                           reason="swing_refresh", step_index=4)  # fmt: skip
        b = p.exchange(ws, req)
        assert b.status in ("ok", "partial"), b.reason
        f0 = b.footsteps[0]
        moved_s5 = Block("s5", tuple(moved), s5.size, s5.yaw)
        assert f0.side == "left" and on_block(moved_s5, f0), (f0, moved_s5)
        shift = (f0.y - target[2]) * np.sign(delta[1])
        assert shift > 0.04, (target, f0)  # followed the stone, in its direction
        assert "Traceback" not in p.log_text("vision") + p.log_text("camera")


def test_realtime_pair_and_control_shutdown(tmp_path: Path) -> None:
    with pair(tmp_path, "stepping-stones", mode="realtime") as p:
        c = p.course
        seqs: list[int] = []
        frames: list[int | None] = []
        stop = threading.Event()
        sub = p.session.declare_subscriber(  # type: ignore[attr-defined]
            p.keys.depth_frame,
            lambda s: frames.append(m.DepthFrame.decode(s.payload.to_bytes()).world_seq),
        )

        def motion() -> None:  # world states at 62.5 Hz, as the realtime motion process
            k = 0
            while not stop.is_set():
                k += 1
                seqs.append(k)
                p.pub_ws.put(world_state(k, 0.016 * k, (c.start[0], c.start[1], 0.8)))
                time.sleep(0.016)

        th = threading.Thread(target=motion, daemon=True)
        th.start()
        try:
            assert until(lambda: len(frames) >= 10, WAIT_S), p.diagnose()
            arr = p.exchange(None, plan_request(1, None, start_stance(c), c.goal))
            assert arr.status in ("ok", "partial") and arr.frame_seq is not None, arr.reason
            assert on_block(c.block("s1"), arr.footsteps[0])
        finally:
            stop.set()
            th.join(2.0)
            sub.undeclare()
        got = [f for f in frames if f is not None]
        assert got == sorted(got) and set(got) <= set(seqs)  # newest world state, in order
        ctl = topic_publisher(p.session, p.keys, "control")
        ctl.put(m.Control(seq=1, stamp_ns=time.monotonic_ns(), sender="test", command="shutdown"))
        for name, proc in p.procs.items():
            assert proc.wait(WAIT_S) == 0, p.diagnose()
            assert "stopping (control shutdown from test)" in p.log_text(name)
        assert p.board.wait_for(["camera", "vision"], ["stopped"], 5.0)


def test_sigterm_stops_both_cleanly(stones: Pair) -> None:
    for proc in stones.procs.values():
        proc.send_signal(signal.SIGTERM)
    for name, proc in stones.procs.items():
        assert proc.wait(WAIT_S) == 0, stones.diagnose()
        text = stones.log_text(name)
        assert "stopping (SIGTERM)" in text and "Traceback" not in text
    assert stones.board.wait_for(["camera", "vision"], ["stopped"], 5.0)


# ---------------------------------------------------------------------------------------------
# stepstone replay


def _drifted(frame: m.DepthFrame, drift: FrameAlignment) -> m.DepthFrame:
    """The frame with motion's torso pose as if motion's frame had drifted by `drift` from the map's."""
    x, y, z, yaw = drift.to_motion(
        *frame.base.pos, 2.0 * math.atan2(frame.base.quat[3], frame.base.quat[0])
    )
    quat = (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))
    return dataclasses.replace(frame, odom_base=m.Pose(pos=(x, y, z), quat=quat))


def _write_log(
    path: Path,
    rendered: dict,
    *,
    depth: bool = True,
    tamper: bool = False,
    drift: FrameAlignment | None = None,
    log_odom: bool = True,
) -> dict:
    """A run log written with the recorder: depth frames, map summaries, footsteps, config. With
    `drift`, motion's frame has drifted from the map's: requests and answers are in motion's frame,
    and the depth frames carry motion's torso (logged unless `log_odom` is False)."""
    course, cfg = rendered["course"], rendered["cfg"]
    core = VisionCore(cfg, course, mode="lockstep", seed=SEED)
    lg = open_run_log(path, depth_every=1 if depth else 0)
    lg.log_config({"course": course.name, "seed": SEED, "vision": {"planner": {"safety": {
        "sole_length_m": 0.20, "inflation_m": 0.0, "cover_nx": 15, "cover_ny": 8,
        "edge_slack_cells": 0.0}}}})  # fmt: skip
    fh = course.footholds
    answers = []
    for k, frame in enumerate(rendered["frames"][:2]):
        if drift is not None:
            frame = _drifted(frame, drift)
        t = frame.sim_time_s
        k_ = frame.intrinsics
        odom = frame.odom_base if log_odom else None
        lg.log_depth(depth_u16_to_m(frame.depth), frame_seq=frame.seq,
                     intrinsics=(k_.fx, k_.fy, k_.cx, k_.cy), camera_pos=frame.camera.pos,
                     camera_quat_wxyz=frame.camera.quat, sim_time_s=t,
                     odom_base_pos=odom.pos if odom else None,
                     odom_base_quat_wxyz=odom.quat if odom else None)  # fmt: skip
        entry = map_frame(frame, cfg.mapping, time.monotonic_ns)
        s = map_summary_from_map(entry, seq=k + 1, publish_ns=0)
        regions = list(s.regions)
        if tamper and k == 1:
            regions = regions[1:]  # one region less in the logged map
        lg.log_map_summary(frame.seq, {"total": entry.mapping_ns * 1e-6}, regions, sim_time_s=t)
        core.on_frame(frame, 0)
        stance = start_stance(course) if k == 0 else fh[3]
        if k == 1:
            lg.log_step_landed({"index": 3, "foot": "right", "block": "s4", "target": list(fh[3][1:]),
                                "landed": list(fh[3][1:]), "edge_margin_m": 0.01,
                                "replanned_mid_swing": False}, sim_time_s=t - 0.5)  # fmt: skip
        if drift is not None:  # the request in motion's frame, exactly as vision will undo it
            stance = (stance[0], *alignment_from_frame(frame).to_motion(*stance[1:]))
        (arr,) = core.on_request(plan_request(k + 1, frame.world_seq, stance, course.goal), 0)
        answers.append(arr)
        lg.log_footsteps_received(arr.seq, arr.request_seq, steps_of(arr), arr.safety,
                                  status=arr.status, sim_time_s=t + 0.01)  # fmt: skip
    lg.log_summary({"result": "completed", "course": course.name, "seed": SEED, "mode": "lockstep"})
    lg.close()
    return {"answers": answers}


def _replay(path: Path, capsys: pytest.CaptureFixture[str]) -> tuple[int, dict | None, str]:
    capsys.readouterr()
    rc = cli_main(["replay", str(path), "--json"])
    out = capsys.readouterr()
    return rc, (json.loads(out.out) if rc == 0 else None), out.err


def test_replay_reproduces_the_logged_maps_and_plans(
    rendered: dict, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "run.mcap"
    _write_log(path, rendered)
    rc, rep, _ = _replay(path, capsys)
    assert rc == 0 and rep is not None
    assert rep["frames"] == 2 and rep["course"] == "moving-stone" and rep["notes"] == []
    mp, pl = rep["maps"], rep["plans"]
    assert mp["replayed"] == 2 and mp["compared"] == 2 and mp["identical"] == 2, mp
    assert mp["worst_iou"] >= 0.98 and mp["max_dz_m"] <= 0.002
    # both arrays replanned from the rebuilt stance: the same first footstep, all still valid
    assert pl["logged"] == 2 and pl["compared"] == 2 and pl["same"] == 2, pl
    assert (
        pl["logged_footsteps_checked"] >= 4 and pl["logged_footsteps_invalid_on_replayed_map"] == 0
    )
    # the human report
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert cli_main(["replay", str(path)]) == 0
    assert "2 identical" in buf.getvalue()


def test_replay_takes_logged_footsteps_into_the_map_frame(
    rendered: dict, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Motion's frame 7 cm / 0.05 rad off the map's: the logged arrays are in motion's frame; replay
    takes them back with each frame's logged `odom_base` and finds the same plans, all valid."""
    drift = FrameAlignment(0.07, -0.04, 0.03, 0.05)
    path = tmp_path / "drifted.mcap"
    _write_log(path, rendered, drift=drift)
    rc, rep, _ = _replay(path, capsys)
    assert rc == 0 and rep is not None
    pl = rep["plans"]
    assert pl["compared"] == 2 and pl["same"] == 2, pl
    assert pl["logged_footsteps_invalid_on_replayed_map"] == 0, pl
    # the same log without motion's torso in /depth/info: replay sees the drift as a plan change
    blind = tmp_path / "blind.mcap"
    _write_log(blind, rendered, drift=drift, log_odom=False)
    rc, rep, _ = _replay(blind, capsys)
    assert rc == 0 and rep is not None and rep["plans"]["same"] == 0, rep["plans"]


def test_replay_reports_a_changed_map(
    rendered: dict, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "tampered.mcap"
    _write_log(path, rendered, tamper=True)
    rc, rep, _ = _replay(path, capsys)
    assert rc == 0 and rep is not None
    mp = rep["maps"]
    assert mp["identical"] == 1 and mp["region_count_differs"] == 1
    (d,) = mp["differences"]
    assert d["frame_seq"] == 2 and d["unpaired_replayed"] == 1 and d["unpaired_logged"] == 0


def test_replay_without_depth_exits_2(
    rendered: dict, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "nodepth.mcap"
    _write_log(path, rendered, depth=False)
    rc, _, err = _replay(path, capsys)
    assert rc == 2 and "log has no /depth channel; record with --log-depth" in err
    rc, _, err = _replay(tmp_path / "missing.mcap", capsys)
    assert rc == 2 and "no such file" in err
