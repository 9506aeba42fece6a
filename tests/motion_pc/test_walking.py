"""Acceptance of the walking core (issue 2) in lockstep MuJoCo: straight walks at 0.6 and 0.3 m/s,
stepping stones from the course geometry, and footsteps changed in the middle of a swing."""

import math

import numpy as np
import pytest

from motion_pc.sdb import F_X, F_Y
from motion_pc.zmp_reference import SINGLE
from tests.motion_pc.walking import Walk

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def fast_walk():
    w = Walk.straight(20, 0.3, 0.5)
    assert w.run() == "completed", w.world.fall_reason
    return w


def test_20_steps_at_0_6_mps_land_on_target(fast_walk):
    w = fast_walk
    assert len(w.loop.steps) == 20
    assert w.mean_speed_mps() >= 0.5
    assert max(w.landing_errors_m) <= 0.02
    assert [s.foot for s in w.loop.steps] == ["left", "right"] * 10


def test_zmp_tracking_within_2_cm(fast_walk):
    # measured ZMP (ankle F/T, force-weighted CoPs) vs the ZMP reference row of the same tick
    assert fast_walk.loop.zmp_rms_m <= 0.02


def test_20_steps_at_0_3_mps():
    w = Walk.straight(20, 0.16, 0.5)
    assert w.run() == "completed", w.world.fall_reason
    assert 0.3 <= w.mean_speed_mps() < 0.35
    assert max(w.landing_errors_m) <= 0.02
    assert w.loop.zmp_rms_m <= 0.02


@pytest.mark.parametrize("seed", [0, 3])
def test_stepping_stones_every_sole_on_its_stone(seed):
    w = Walk.course_footholds("stepping-stones", seed)
    assert w.run() == "completed", w.world.fall_reason
    assert len(w.loop.steps) == len(w.rows)
    for s, row in zip(w.loop.steps, w.rows, strict=True):
        stone = w.course.block_under(row[F_X], row[F_Y])
        assert s.block == stone.id, (s.index, s.block, stone.id)
    mid = 0.5 * (w.world.sole_pose("left")[0] + w.world.sole_pose("right")[0])
    assert mid > w.course.goal[0]


def retarget_hook(step_index: int, delta: tuple[float, float], at: float, log: dict):
    """During the swing of footstep `step_index`, at fraction `at` of it, move its landing target by
    `delta` through the SDB as the planner would (the whole queue rewritten from index 0)."""

    def hook(w: Walk) -> None:
        c = w.controller
        g = c.gait
        if log.get("done") or g.phase != SINGLE or g.n_steps_done != step_index:
            return
        if g.elapsed_s < at * g.duration_s:
            return
        rows = np.array(c.sdb.steps)
        log["old"] = rows[0, F_X : F_Y + 1].copy()
        rows[0, F_X] += delta[0]
        rows[0, F_Y] += delta[1]
        log["result"] = c.write_footsteps(rows, source="planner")
        log["new"] = rows[0, F_X : F_Y + 1].copy()
        log["tick"] = w.loop.ticks
        log["fraction"] = g.elapsed_s / g.duration_s
        log["done"] = True

    return hook


@pytest.mark.parametrize(
    ("direction_deg", "at"),
    [
        (0, 0.3),
        (90, 0.3),
        (180, 0.5),
        (225, 0.6),
        (270, 0.5),
        (315, 0.6),
        (0, 0.7),
        (90, 0.7),
        (180, 0.7),
        (225, 0.7),
        (270, 0.7),
    ],
)
def test_mid_swing_retarget_lands_on_the_new_target(direction_deg, at):
    a = math.radians(direction_deg)
    delta = (0.10 * math.cos(a), 0.10 * math.sin(a))
    log: dict = {}
    w = Walk.straight(8, 0.3, 0.5)
    w.hook = retarget_hook(3, delta, at, log)
    assert w.run() == "completed", w.world.fall_reason
    assert log["result"].ok, log["result"].reason
    assert 0.3 <= log["fraction"] <= at + 0.01
    s = w.loop.steps[3]
    assert s.replanned_mid_swing and not any(
        x.replanned_mid_swing for i, x in enumerate(w.loop.steps) if i != 3
    )
    assert s.target[:2] == pytest.approx(tuple(log["new"]))
    assert math.hypot(s.landed[0] - s.target[0], s.landed[1] - s.target[1]) <= 0.02
    assert len(w.loop.steps) == 8 and max(w.landing_errors_m) <= 0.02  # and it keeps walking
    if at == 0.7 and direction_deg in (180, 270):
        # too late for the swing's time: balance control lengthened it through the SDB
        assert any(r.ok and r.source == "stabilizer" for r in w.controller.sdb.history)


def test_mid_swing_retarget_does_not_make_the_com_reference_jump():
    """Two identical lockstep runs, one retargeted: at the update tick the CoM references differ
    by far less than 1 mm (the short-cycle preview changes the jerk, not the state)."""
    log: dict = {}
    a = Walk.straight(8, 0.3, 0.5)
    a.hook = retarget_hook(3, (0.07, 0.07), 0.5, log)
    a.run_until(lambda w: "tick" in log and w.loop.ticks > log["tick"])
    b = Walk.straight(8, 0.3, 0.5)
    b.run_until(lambda w: w.loop.ticks > log["tick"])
    assert a.controller.sdb.peek(0)[F_X] != b.controller.sdb.peek(0)[F_X]
    jump = np.linalg.norm(a.controller.preview.com - b.controller.preview.com)
    assert jump <= 1e-3
    assert np.linalg.norm(a.controller.com_ref - b.controller.com_ref) <= 1e-3
    # and the new target does change the CoM trajectory afterwards
    a.run_until(lambda w: w.loop.ticks > log["tick"] + 100)
    b.run_until(lambda w: w.loop.ticks > log["tick"] + 100)
    assert np.linalg.norm(a.controller.preview.com - b.controller.preview.com) > 1e-3


def test_target_beyond_half_a_metre_is_refused_and_the_old_one_kept():
    log: dict = {}
    w = Walk.straight(8, 0.3, 0.5)
    w.hook = retarget_hook(
        3, (0.05, -0.3), 0.5, log
    )  # 0.61 m from the stance foot, reachable in time
    assert w.run() == "completed", w.world.fall_reason
    res = log["result"]
    assert not res.ok and res.rule == "distance" and "0.5" in res.reason
    s = w.loop.steps[3]
    assert not s.replanned_mid_swing
    assert s.target[:2] == pytest.approx(tuple(log["old"]))
    assert math.hypot(s.landed[0] - s.target[0], s.landed[1] - s.target[1]) <= 0.02
    assert any(not r.ok and "0.5" in r.reason for r in w.controller.sdb.history)
