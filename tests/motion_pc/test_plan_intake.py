"""motion_pc/plan_intake.py: an answer's footsteps that landed since its request are dropped, the
rest become SDB rows (side index, pose, phase times) and go into the SDB (`write_plan`)."""

from __future__ import annotations

import numpy as np
import pytest

from motion_pc.controller import Controller, ControllerConfig
from motion_pc.plan_intake import CONFIRMED, next_liftoff, rows_ahead, write_plan
from robot.side import LEFT, RIGHT
from shared.messages import Footstep

STEPS = tuple(
    Footstep(side=("left", "right")[i % 2], x=0.3 * (i + 1), y=0.1 * (-1) ** i, z=0.01 * i, yaw=0.1)
    for i in range(4)
)


def test_the_next_footstep_is_the_swings_own_in_single_support() -> None:
    assert next_liftoff(5, single_support=True) == 5
    assert next_liftoff(5, single_support=False) == 6


def test_an_answer_to_a_request_of_this_step_is_taken_whole() -> None:
    out = np.zeros((16, 7))
    assert rows_ahead(STEPS, 6, 6, out, 0.6, 0.2) == 4
    assert out[:4, 0].tolist() == [LEFT, RIGHT, LEFT, RIGHT]
    assert out[2, 1:5].tolist() == pytest.approx([0.9, 0.1, 0.02, 0.1])
    assert (out[:4, 5] == 0.6).all() and (out[:4, 6] == 0.2).all()


@pytest.mark.parametrize("landed", [1, 2, 3])
def test_footsteps_landed_since_the_request_are_dropped(landed: int) -> None:
    out = np.zeros((16, 7))
    n = rows_ahead(STEPS, 6, 6 + landed, out, 0.6, 0.2)
    assert n == 4 - landed
    assert out[0, 1] == pytest.approx(STEPS[landed].x)


def test_nothing_is_left_of_an_answer_overtaken_or_from_the_future() -> None:
    out = np.zeros((16, 7))
    assert rows_ahead(STEPS, 6, 10, out, 0.6, 0.2) == 0  # all four landed since
    assert rows_ahead(STEPS, 7, 6, out, 0.6, 0.2) == 0  # planned from a lift-off not yet made


def test_the_rows_are_bounded_by_the_buffer() -> None:
    out = np.zeros((2, 7))
    assert rows_ahead(STEPS, 6, 6, out, 0.6, 0.2) == 2


# ------------------------------------------------------------------ write_plan
DEADBAND = dict(deadband_m=0.03, deadband_rad=0.08)


def _standing_controller() -> Controller:
    return Controller(ControllerConfig(), (0.0, 0.1, 0.0, 0.0), (0.0, -0.1, 0.0, 0.0))


def _plan(dx: float = 0.0) -> tuple[Footstep, ...]:
    """Three footsteps straight ahead from the standing stance, the first `dx` further."""
    return (
        Footstep(side="left", x=0.2 + dx, y=0.1, z=0.0, yaw=0.0),
        Footstep(side="right", x=0.4, y=-0.1, z=0.0, yaw=0.0),
        Footstep(side="left", x=0.4, y=0.1, z=0.0, yaw=0.0),
    )


def _write(c, steps, planned_from: int = 1, now_from: int = 1):
    return write_plan(
        c, steps, planned_from, now_from, np.zeros((16, 7)), 0.48, 0.12, swinging=False, **DEADBAND
    )


def test_a_new_plan_is_written_into_the_sdb() -> None:
    c = _standing_controller()
    got = _write(c, _plan())
    assert not got.confirmed and got.result.ok and got.snap_refused is None
    assert got.previous_index0 is None and not got.mid_swing
    assert c.sdb.n_steps == 3 and got.rows[:, 1].tolist() == [0.2, 0.4, 0.4]


def test_a_plan_within_the_deadband_of_what_is_held_only_confirms_it() -> None:
    c = _standing_controller()
    _write(c, _plan())
    version = c.sdb.version
    assert _write(c, _plan()) is CONFIRMED
    assert _write(c, _plan(dx=0.02)) is CONFIRMED  # moved less than the deadband
    assert c.sdb.version == version and c.sdb.peek(0)[1] == 0.2


def test_a_plan_that_moved_is_written_with_the_target_it_replaces() -> None:
    c = _standing_controller()
    _write(c, _plan())
    got = _write(c, _plan(dx=0.06))
    assert got.result.ok and got.result.index0_changed
    assert got.previous_index0[1] == 0.2 and c.sdb.peek(0)[1] == pytest.approx(0.26)


def test_a_plan_with_nothing_ahead_writes_nothing() -> None:
    c = _standing_controller()
    assert _write(c, _plan(), planned_from=1, now_from=4) is None
    assert c.sdb.n_steps == 0


def test_a_plan_the_sdb_refuses_is_reported_not_written() -> None:
    c = _standing_controller()
    far = (Footstep(side="left", x=3.0, y=0.1, z=0.0, yaw=0.0),)
    got = _write(c, far)
    assert not got.confirmed and not got.result.ok and got.result.reason
    assert got.snap_refused is None and c.sdb.n_steps == 0
