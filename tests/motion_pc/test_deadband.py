"""The retarget deadband (motion_pc/deadband.py): a new plan's footsteps that moved less than map noise
keep their held pose, unless vision says the held landing target is not valid on its map."""

from __future__ import annotations

import numpy as np

from motion_pc.deadband import snap_to_held
from motion_pc.sdb import F_X, F_Y, F_YAW, Footstep, SdbConfig, StepDataBuffer
from robot.side import LEFT, RIGHT

TS, TD = 0.6, 0.2
HELD = [
    Footstep(LEFT, 0.3, 0.1, 0.0, 0.0, TS, TD),
    Footstep(RIGHT, 0.6, -0.1, 0.0, 0.0, TS, TD),
    Footstep(LEFT, 0.9, 0.1, 0.0, 0.0, TS, TD),
]


def swinging() -> StepDataBuffer:
    sdb = StepDataBuffer(SdbConfig(), (0.0, 0.1, 0.0, 0.0), (0.0, -0.1, 0.0, 0.0))
    assert sdb.write(HELD, source="test", now_s=0.0).ok
    sdb.begin_swing(LEFT)
    return sdb


def plan(*moves: tuple[float, float, float]) -> np.ndarray:
    """The held footsteps as rows, footstep i moved by moves[i] = (dx, dy, dyaw)."""
    rows = np.array([list(f) for f in HELD], float)
    for i, (dx, dy, dyaw) in enumerate(moves):
        rows[i, F_X] += dx
        rows[i, F_Y] += dy
        rows[i, F_YAW] += dyaw
    return rows


def snap(rows: np.ndarray, **kw) -> int:
    return snap_to_held(rows, swinging(), swinging=True, deadband_m=0.03, deadband_rad=0.08, **kw)


def test_moves_within_the_deadband_are_held_up_to_the_first_real_change():
    rows = plan((0.01, 0.01, 0.0), (0.02, 0.0, 0.0), (0.10, 0.0, 0.0))
    assert snap(rows) == 2
    np.testing.assert_allclose(rows[:2, F_X], [0.3, 0.6])  # held
    assert rows[2, F_X] == 1.0  # moved: taken as planned


def test_the_swing_under_way_ignores_a_yaw_only_change_and_later_footsteps_do_not():
    rows = plan((0.0, 0.0, 0.3), (0.0, 0.0, 0.3))
    assert snap(rows) == 1
    assert rows[0, F_YAW] == 0.0 and rows[1, F_YAW] == 0.3


def test_a_landing_target_vision_found_invalid_is_replaced_however_close_the_new_one_is():
    """random-moving 12: the stone moved, the re-target was 2.9 cm from the held target (inside
    the 3 cm deadband) and the held one lay 0.4 cm over the stone's edge."""
    rows = plan((0.01, 0.027, 0.0))
    assert snap(rows, target_invalid=True) == 0
    assert rows[0, F_Y] == 0.1 + 0.027
    rows = plan((0.01, 0.027, 0.0))
    assert snap(rows) == 3  # the same plan without the flag: map noise, held


def test_in_double_support_the_flag_does_not_apply():
    rows = plan((0.01, 0.0, 0.0))
    sdb = StepDataBuffer(SdbConfig(), (0.0, 0.1, 0.0, 0.0), (0.0, -0.1, 0.0, 0.0))
    assert sdb.write(HELD, source="test", now_s=0.0).ok
    kw = dict(swinging=False, deadband_m=0.03, deadband_rad=0.08, target_invalid=True)
    assert snap_to_held(rows, sdb, **kw) == 3
