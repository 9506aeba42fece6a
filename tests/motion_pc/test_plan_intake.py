"""motion_pc/plan_intake.py: an answer's footsteps that landed since its request are dropped, the
rest become SDB rows (side index, pose, phase times)."""

from __future__ import annotations

import numpy as np
import pytest

from motion_pc.plan_intake import next_liftoff, rows_ahead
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
