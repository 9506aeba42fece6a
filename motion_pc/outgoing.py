"""What the motion process says on the bus, built from the controller's state (pure; the node
publishes): the world state the camera renders from, and the plan request vision answers."""

from __future__ import annotations

import math
import time

import numpy as np

from motion_pc.zmp_reference import SINGLE, phase_name
from robot.side import SIDE_NAMES
from shared.messages import BlockPose, Footstep, Goal, PlanRequest, Pose, WorldState


def _yaw_pose(p4) -> Pose:
    return Pose(
        pos=(p4[0], p4[1], p4[2]), quat=(math.cos(p4[3] / 2), 0.0, 0.0, math.sin(p4[3] / 2))
    )


def _footstep(side: int, p) -> Footstep:
    return Footstep(
        side=SIDE_NAMES[side], x=float(p[0]), y=float(p[1]), z=float(p[2]), yaw=float(p[3])
    )


def odom_torso_pose(c, obs, ticks: int) -> Pose | None:
    """The controller's own torso pose (leg odometry position, IMU orientation): the frame of
    its SDB, in which vision must answer. None before the first tick. It is one tick older than
    the world's truth beside it (the estimate of the tick's sense, ~1 mm at walking speed)."""
    if ticks == 0 or obs is None:
        return None
    p = c.estimator.p_torso
    q = np.asarray(obs.quat, dtype=float)
    n = float(np.linalg.norm(q))
    if not (n > 0.0 and np.all(np.isfinite(p))):
        return None
    return Pose(pos=(float(p[0]), float(p[1]), float(p[2])), quat=tuple(float(v) / n for v in q))


def world_state_message(ws, c, seq: int, step_index: int, odom_torso: Pose | None) -> WorldState:
    """The world state `ws` (the simulator's truth: torso, feet, blocks) with the gait's phase."""
    blocks = tuple(
        BlockPose(
            id=bid,
            pos=(b[0], b[1], b[2]),
            quat=(math.cos(b[3] / 2), 0.0, 0.0, math.sin(b[3] / 2)),
        )
        for bid, b in ws.blocks.items()
    )
    q = ws.torso_quat / np.linalg.norm(ws.torso_quat)
    single = c.gait.phase == SINGLE
    prog = 0.0
    if math.isfinite(c.gait.duration_s) and c.gait.duration_s > 0:
        prog = min(max(c.gait.elapsed_s / c.gait.duration_s, 0.0), 1.0)
    return WorldState(
        seq=seq,
        stamp_ns=time.monotonic_ns(),
        sim_time_s=max(ws.t_s, 0.0),
        torso=Pose(pos=tuple(float(v) for v in ws.torso_pos), quat=tuple(float(v) for v in q)),
        left_foot=_yaw_pose(ws.feet["left"]),
        right_foot=_yaw_pose(ws.feet["right"]),
        left_contact=not (single and c.gait.swing_side == 0),
        right_contact=not (single and c.gait.swing_side == 1),
        blocks=blocks,
        phase=phase_name(c.gait.phase),
        swing_side=SIDE_NAMES[c.gait.swing_side] if single else None,
        phase_progress=prog,
        step_index=step_index,
        qpos=None,
        odom_torso=odom_torso,
    )


def plan_request_message(
    c,
    *,
    seq: int,
    stamp_ns: int,
    sim_time_s: float,
    reason: str,
    step_index: int,
    start_heading: float,
    goal: Goal,
    frame_world_seq: int | None,
) -> PlanRequest:
    """The request for footsteps from the controller's SDB: in single support the swing's target,
    position and time left; standing or in double support the foot to swing (the SDB's required
    first side, or the rear foot along `start_heading`) and the other sole on the ground."""
    sdb = c.sdb
    single = c.gait.phase == SINGLE
    if single:
        swing = c.gait.swing_side
        target = _footstep(swing, sdb.peek(0)[1:5])
        sp = c.feet_ref[swing]
        swing_pos = (float(sp[0]), float(sp[1]), float(sp[2]))
        remaining = max(float(c.swing.remaining_s(c.gait.elapsed_s)), 0.0)
    else:
        first = sdb.required_first_side
        if first not in (0, 1):
            # standing, either foot may go: swing the rear one (after a mid-course stop the
            # front foot is the stance; side by side at the start: left first)
            h = start_heading
            ahead = [
                sdb.stance_pose(k)[0] * math.cos(h) + sdb.stance_pose(k)[1] * math.sin(h)
                for k in (0, 1)
            ]
            first = 1 if ahead[1] < ahead[0] - 0.05 else 0
        swing = first
        target, swing_pos, remaining = None, None, 0.0
    stance = 1 - swing
    other = None if single else _footstep(swing, sdb.stance_pose(swing))  # the one to swing too
    return PlanRequest(
        seq=seq,
        stamp_ns=stamp_ns,
        sim_time_s=sim_time_s,
        reason=reason,
        phase=phase_name(c.gait.phase),
        swing_side=SIDE_NAMES[swing] if single else None,
        step_index=step_index,
        target=target,
        stance=_footstep(stance, sdb.stance_pose(stance)),
        swing_pos=swing_pos,
        swing_remaining_s=remaining,
        goal=goal,
        frame_world_seq=frame_world_seq,
        other_foot=other,
    )
