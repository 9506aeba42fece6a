"""Step Data Buffer: every rule refuses for the right reason, refusals leave the buffer untouched."""

from __future__ import annotations

import math

import numpy as np
import pytest

from motion_pc.sdb import (
    F_SIDE,
    F_X,
    F_Y,
    Footstep,
    SdbConfig,
    StepDataBuffer,
    SwingState,
    opposite,
    parse_side,
    side_name,
    sole_gap_m,
)
from robot import SOLE_LENGTH_M, SOLE_WIDTH_M
from robot.side import LEFT, NO_SIDE, RIGHT
from sim import courses

TS, TD = 0.6, 0.2
LEFT_POSE = (0.0, 0.10, 0.0, 0.0)
RIGHT_POSE = (0.0, -0.10, 0.0, 0.0)


def walk(n: int, stride: float = 0.3, first: int = LEFT, x0: float = 0.0) -> list[Footstep]:
    """n alternating footsteps, `stride` forward each, feet 0.2 m apart."""
    out = []
    side = first
    for i in range(n):
        out.append(
            Footstep(side, x0 + stride * (i + 1), 0.10 if side == LEFT else -0.10, 0.0, 0.0, TS, TD)
        )
        side = opposite(side)
    return out


def fresh(capacity: int = 16) -> StepDataBuffer:
    return StepDataBuffer(SdbConfig(capacity=capacity), LEFT_POSE, RIGHT_POSE)


def snapshot(sdb: StepDataBuffer) -> tuple:
    return (sdb.n_steps, sdb.steps.copy(), sdb.poses.copy(), sdb.swing_side, sdb.version)


def assert_unchanged(sdb: StepDataBuffer, snap: tuple) -> None:
    n, steps, poses, swing, version = snap
    assert sdb.n_steps == n
    np.testing.assert_array_equal(sdb.steps, steps)
    np.testing.assert_array_equal(sdb.poses, poses)
    assert sdb.swing_side == swing
    assert sdb.version == version


def in_swing(stride: float = 0.3, n: int = 4) -> StepDataBuffer:
    """A buffer whose left foot is swinging onto footstep 0."""
    sdb = fresh()
    assert sdb.write(walk(n, stride), source="test", now_s=0.0).ok
    sdb.begin_swing(LEFT)
    return sdb


def test_sides_helpers():
    assert parse_side("left") == LEFT and parse_side("Right") == RIGHT and parse_side(1) == RIGHT
    assert side_name(LEFT) == "left" and opposite(LEFT) == RIGHT
    with pytest.raises(ValueError):
        parse_side("middle")
    with pytest.raises(ValueError):
        parse_side(2)


def test_accepts_a_walk_and_reads_are_views():
    sdb = fresh()
    res = sdb.write(walk(6), source="planner", now_s=1.0)
    assert res.ok and res.reason == "" and res.index0_changed
    assert sdb.n_steps == 6 and sdb.version == 1 == res.version
    assert sdb.steps.shape == (6, 7)
    assert np.shares_memory(sdb.steps, sdb.buffer) and np.shares_memory(sdb.peek(2), sdb.buffer)
    assert not sdb.steps.flags.writeable and not sdb.poses.flags.writeable
    assert sdb.peek(1)[F_SIDE] == RIGHT and sdb.peek(1)[F_X] == pytest.approx(0.6)
    assert sdb.footstep(0) == Footstep(LEFT, 0.3, 0.1, 0.0, 0.0, TS, TD)
    np.testing.assert_array_equal(sdb.stance_pose(RIGHT), RIGHT_POSE)
    with pytest.raises(IndexError):
        sdb.peek(6)


def test_accepts_string_sides_and_arrays():
    sdb = fresh()
    rows = [("left", 0.3, 0.1, 0.0, 0.0, TS, TD), ("right", 0.6, -0.1, 0.0, 0.0, TS, TD)]
    assert sdb.write(rows, source="t", now_s=0).ok
    arr = np.array([[LEFT, 0.25, 0.1, 0.0, 0.0, TS, TD], [RIGHT, 0.5, -0.1, 0.0, 0.0, TS, TD]])
    assert sdb.write(arr, source="t", now_s=0).ok and sdb.peek(0)[F_X] == 0.25


# Each case: (steps relative to the standing pose, offending index, rule, words of the reason)
BAD = {
    "nan": ([Footstep(LEFT, math.nan, 0.1, 0, 0, TS, TD)], 0, "finite", "not finite"),
    "inf-yaw": (walk(1) + [Footstep(RIGHT, 0.6, -0.1, 0, math.inf, TS, TD)], 1, "finite", "yaw"),
    "not-alternating": (
        walk(2) + [Footstep(RIGHT, 0.9, -0.1, 0, 0, TS, TD)],
        2,
        "side",
        "alternate",
    ),
    "too-far": ([Footstep(LEFT, 0.45, 0.35, 0, 0, TS, TD)], 0, "distance", "exceeds 0.5"),
    "too-far-ahead": ([Footstep(LEFT, 0.46, 0.0, 0, 0, TS, TD)], 0, "reach", "ahead"),
    "too-far-back": ([Footstep(LEFT, -0.26, 0.1, 0, 0, TS, TD)], 0, "reach", "ahead"),
    "crossing": ([Footstep(LEFT, 0.3, -0.04, 0, 0, TS, TD)], 0, "reach", "to the left"),
    "crossed-over": ([Footstep(LEFT, 0.3, -0.25, 0, 0, TS, TD)], 0, "reach", "to the left"),
    "too-wide": ([Footstep(LEFT, 0.0, 0.31, 0, 0, TS, TD)], 0, "reach", "to the left"),
    "yaw": ([Footstep(LEFT, 0.3, 0.1, 0, 0.5, TS, TD)], 0, "reach", "yaw"),
    "height": ([Footstep(LEFT, 0.3, 0.1, 0.21, 0, TS, TD)], 0, "reach", "height"),
    "overlap": ([Footstep(LEFT, 0.15, 0.0, 0, 0, TS, TD)], 0, "overlap", "overlaps"),
    "short-single": (
        walk(1) + [Footstep(RIGHT, 0.6, -0.1, 0, 0, 0.1, TD)],
        1,
        "duration",
        "t_single_s",
    ),
    "long-double": ([Footstep(LEFT, 0.3, 0.1, 0, 0, TS, 2.5)], 0, "duration", "t_double_s"),
    "bad-side": ([(3, 0.3, 0.1, 0, 0, TS, TD)], 0, "side", "unknown side"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_refusals_name_index_and_rule_and_leave_buffer_untouched(case):
    steps, index, rule, words = BAD[case]
    sdb = fresh()
    assert sdb.write(walk(3), source="t", now_s=0.0).ok
    snap = snapshot(sdb)
    res = sdb.write(steps, source="planner", now_s=2.0)
    assert not res.ok
    assert res.index == index and res.rule == rule, res.reason
    assert f"footstep {index}" in res.reason and words in res.reason, res.reason
    assert_unchanged(sdb, snap)
    rec = sdb.history[-1]
    assert not rec.ok and rec.reason == res.reason and rec.source == "planner" and rec.t_s == 2.0


def test_too_many_footsteps():
    sdb = fresh(capacity=4)
    snap = snapshot(sdb)
    res = sdb.write(walk(5, stride=0.2), source="t", now_s=0)
    assert not res.ok and res.rule == "capacity" and "capacity 4" in res.reason
    assert_unchanged(sdb, snap)


def test_reach_limits_are_inclusive_and_in_the_previous_footsteps_frame():
    sdb = fresh()
    assert sdb.write([Footstep(LEFT, 0.45, 0.1, 0, 0, TS, TD)], source="t", now_s=0).ok
    # previous footstep turned by 0.4 rad: 0.3 m ahead *in its frame* is fine, although the same
    # world offset from an unturned footstep would be out of lateral reach
    yaw = 0.4
    first = Footstep(LEFT, 0.3, 0.1, 0, yaw, TS, TD)
    ahead = Footstep(
        RIGHT,
        0.3 + 0.3 * math.cos(yaw) + 0.2 * math.sin(yaw),
        0.1 + 0.3 * math.sin(yaw) - 0.2 * math.cos(yaw),
        0,
        yaw,
        TS,
        TD,
    )
    assert sdb.write([first, ahead], source="t", now_s=0).ok
    straight = Footstep(RIGHT, ahead.x, ahead.y, 0, yaw, TS, TD)
    unturned = Footstep(LEFT, 0.3, 0.1, 0, 0.0, TS, TD)
    res = sdb.write([unturned, straight._replace(yaw=0.0)], source="t", now_s=0)
    assert not res.ok and res.index == 1 and res.rule == "reach"


def test_narrow_path_in_line_needs_the_feet_apart_lengthwise():
    sdb = fresh()
    beam = [
        Footstep(LEFT, 0.25, 0.05, 0, 0, TS, TD),
        Footstep(RIGHT, 0.5, -0.05, 0, 0, TS, TD),
        Footstep(LEFT, 0.75, 0.05, 0, 0, TS, TD),
    ]
    assert sdb.write(beam, source="t", now_s=0).ok
    cramped = beam[:1] + [Footstep(RIGHT, 0.40, -0.05, 0, 0, TS, TD)]
    res = sdb.write(cramped, source="t", now_s=0)
    assert not res.ok and res.index == 1 and res.rule == "overlap"


def test_sole_gap_reference_values():
    L, W = SOLE_LENGTH_M, SOLE_WIDTH_M
    assert sole_gap_m((0, 0, 0), (0, 0.20, 0), L, W) == pytest.approx(0.20 - W)
    assert sole_gap_m((0, 0, 0), (0.30, 0, 0), L, W) == pytest.approx(0.30 - L)
    # rotated by 90 degrees: the second sole's length lies along y
    assert sole_gap_m((0, 0, 0), (0, 0.30, math.pi / 2), L, W) == pytest.approx(
        0.30 - W / 2 - L / 2
    )
    assert sole_gap_m((0, 0, 0), (0.05, 0.05, 0.3), L, W) < 0


def test_midswing_retarget_rules():
    # a new landing target 8 cm to the side, with plenty of time: accepted and flagged
    sdb = in_swing()
    moved = walk(4)
    moved[0] = moved[0]._replace(y=0.18)
    res = sdb.write(moved, source="planner", now_s=0.3, swing_state=SwingState((0.15, 0.1), 0.3))
    assert res.ok and res.index0_changed and sdb.peek(0)[F_Y] == pytest.approx(0.18)
    assert sdb.n_midswing_retargets == 1 and sdb.history[-1].midswing
    # too late
    sdb = in_swing()
    snap = snapshot(sdb)
    res = sdb.write(moved, source="p", now_s=0.55, swing_state=((0.29, 0.1), 0.05))
    assert not res.ok and res.index == 0 and res.rule == "retarget" and "0.050 s left" in res.reason
    assert_unchanged(sdb, snap)
    # too fast: 0.35 m to go in 0.1 s
    res = sdb.write(moved, source="p", now_s=0.5, swing_state=((-0.05, 0.1), 0.1))
    assert not res.ok and res.rule == "retarget" and "m/s" in res.reason
    assert_unchanged(sdb, snap)
    # no swing state: cannot check, refused
    res = sdb.write(moved, source="p", now_s=0.3)
    assert not res.ok and res.rule == "retarget" and "swing_state" in res.reason
    # the swinging foot must stay footstep 0
    res = sdb.write(walk(3, first=RIGHT), source="p", now_s=0.3, swing_state=((0.1, 0.1), 0.3))
    assert not res.ok and res.index == 0 and res.rule == "side" and "swinging" in res.reason
    # its swing time may not change
    res = sdb.write(
        [moved[0]._replace(t_single_s=0.5)], source="p", now_s=0.3, swing_state=((0.1, 0.1), 0.3)
    )
    assert not res.ok and res.rule == "timing"
    # and it needs a landing target
    res = sdb.write([], source="p", now_s=0.3, swing_state=((0.1, 0.1), 0.3))
    assert not res.ok and res.rule == "swing"
    assert_unchanged(sdb, snap)


def test_balance_control_may_lengthen_the_swing_in_progress():
    sdb = in_swing()
    v0 = sdb.version
    res = sdb.extend_swing(TS + 0.12, source="stabilizer", now_s=0.4)
    assert res.ok and sdb.peek(0)[5] == pytest.approx(TS + 0.12) and sdb.version == v0 + 1
    rec = sdb.history[-1]
    assert rec.ok and rec.source == "stabilizer" and rec.midswing
    # a later planner write with the swing's original timing keeps the extension...
    moved = walk(4)
    moved[0] = moved[0]._replace(y=0.14)
    res = sdb.write(moved, source="planner", now_s=0.45, swing_state=((0.2, 0.1), 0.3))
    assert res.ok and sdb.peek(0)[5] == pytest.approx(TS + 0.12)
    # ...as does a write that repeats the extended one; any other timing is refused
    assert sdb.write(list(sdb.steps), source="planner", now_s=0.46).ok
    res = sdb.write([moved[0]._replace(t_single_s=TS + 0.05)], source="p", now_s=0.47)
    assert not res.ok and res.rule == "timing"
    # shorter, beyond the limit, non-finite, or with no swing under way: refused, buffer untouched
    snap = snapshot(sdb)
    for t in (TS, 2.5, math.nan):
        res = sdb.extend_swing(t, source="stabilizer", now_s=0.5)
        assert not res.ok and res.rule == "timing" and not sdb.history[-1].ok
        assert_unchanged(sdb, snap)
    idle = fresh()
    assert idle.write(walk(4), source="test", now_s=0.0).ok
    snap = snapshot(idle)
    assert not idle.extend_swing(TS + 0.1, source="stabilizer", now_s=0.1).ok
    assert_unchanged(idle, snap)


def test_unchanged_target_needs_no_swing_state_and_tiny_changes_keep_it():
    sdb = in_swing()
    same = walk(4)
    res = sdb.write(same, source="p", now_s=0.58)  # no swing_state, almost landed: fine
    assert res.ok and not res.index0_changed
    jitter = walk(4)
    jitter[0] = jitter[0]._replace(x=jitter[0].x + 0.001)
    res = sdb.write(jitter, source="p", now_s=0.58)
    assert res.ok and not res.index0_changed and sdb.peek(0)[F_X] == pytest.approx(0.3)


def test_from_index_keeps_the_landing_target():
    sdb = in_swing()
    v = sdb.version
    later = [Footstep(RIGHT, 0.55, -0.12, 0, 0, TS, TD), Footstep(LEFT, 0.8, 0.1, 0, 0, TS, TD)]
    res = sdb.write(later, source="p", now_s=0.58, from_index=1)  # late in the swing: allowed
    assert res.ok and not res.index0_changed and sdb.version == v + 1
    assert sdb.n_steps == 3 and sdb.peek(0)[F_X] == pytest.approx(0.3) and sdb.peek(1)[F_X] == 0.55
    # the chain is checked against the kept footstep 0
    res = sdb.write([Footstep(LEFT, 0.6, 0.1, 0, 0, TS, TD)], source="p", now_s=0.58, from_index=1)
    assert not res.ok and res.index == 1 and res.rule == "side"
    res = sdb.write(later, source="p", now_s=0, from_index=5)
    assert not res.ok and res.rule == "from_index"


def test_touchdown_pops_and_sets_measured_pose_and_side_order():
    sdb = in_swing()
    v = sdb.version
    with pytest.raises(ValueError):
        sdb.touchdown(RIGHT)
    sdb.touchdown(LEFT, (0.31, 0.11, 0.005, 0.01))
    assert sdb.version == v + 1 and sdb.n_steps == 3 and sdb.swing_side == NO_SIDE
    np.testing.assert_allclose(sdb.stance_pose(LEFT), (0.31, 0.11, 0.005, 0.01))
    assert sdb.peek(0)[F_SIDE] == RIGHT and sdb.last_landed_side == LEFT
    # after a left touchdown the next step is right
    assert sdb.required_first_side == RIGHT
    res = sdb.write([Footstep(LEFT, 0.6, 0.1, 0, 0, TS, TD)], source="p", now_s=1.0)
    assert not res.ok and res.rule == "side" and "landed last" in res.reason
    with pytest.raises(ValueError):
        sdb.begin_swing(LEFT)
    # once standing, either foot may start
    sdb.mark_standing()
    assert sdb.required_first_side == NO_SIDE
    assert sdb.write([Footstep(LEFT, 0.35, 0.1, 0, 0, TS, TD)], source="p", now_s=1.0).ok


def test_history_is_bounded_and_records_each_write():
    sdb = StepDataBuffer(SdbConfig(history_length=5), LEFT_POSE, RIGHT_POSE)
    for i in range(8):
        sdb.write(
            walk(2) if i % 2 == 0 else [Footstep(LEFT, 9.0, 0, 0, 0, TS, TD)],
            source=f"s{i}",
            now_s=float(i),
        )
    assert len(sdb.history) == 5
    assert [r.source for r in sdb.history] == ["s3", "s4", "s5", "s6", "s7"]
    assert [r.ok for r in sdb.history] == [False, True, False, True, False]
    assert sdb.n_writes_ok == 4 and sdb.n_writes_refused == 4
    ok = sdb.history[1]  # the write of s4, the third accepted one
    assert ok.n_steps == 2 and ok.version == 3 and sdb.version == 4 and not ok.midswing


@pytest.mark.parametrize("name", sorted(courses.BUILTIN))
def test_builtin_courses_foothold_lists_are_accepted(name):
    for seed in range(5):
        c = courses.BUILTIN[name](seed)
        x0, y0, yaw0 = c.start
        hw = c.step_width_m / 2
        block = c.block_under(x0, y0 + hw)
        z = block.top_z if block else 0.0
        sdb = StepDataBuffer(
            SdbConfig(capacity=64),
            (x0 - hw * math.sin(yaw0), y0 + hw * math.cos(yaw0), z, yaw0),
            (x0 + hw * math.sin(yaw0), y0 - hw * math.cos(yaw0), z, yaw0),
        )
        steps = [
            Footstep(parse_side(s), x, y, zz, yw, TS, TD)
            for (s, x, y, zz, yw) in courses.footholds_from_geometry(c)
        ]
        res = sdb.write(steps, source="course", now_s=0.0)
        assert res.ok, f"{name} seed {seed}: {res.reason}"
        assert sdb.n_steps == len(steps)
        # walking it through (touchdown on each target) keeps the buffer consistent
        for i in range(len(steps)):
            side = int(sdb.peek(0)[F_SIDE])
            sdb.begin_swing(side)
            sdb.touchdown(side)
            assert sdb.n_steps == len(steps) - i - 1
        assert sdb.version == len(steps) + 1
