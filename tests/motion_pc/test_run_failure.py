"""motion_pc/run_failure.py: the summary's `failure` for each way a run can end."""

from __future__ import annotations

import pytest

from motion_pc.run_failure import failure_record
from motion_pc.zmp_reference import DOUBLE, SINGLE, STANDING
from robot.side import RIGHT

WHERE = dict(
    fall_reason="torso below 0.45 m",
    stop_reason="no accepted plan for 4.0 s",
    sim_time_s=7.12345,
    feet_mid_xy=(2.34567, -0.01234),
    liftoffs=9,
    phase=SINGLE,
    swing_side=RIGHT,
    last_plan_failure={"reason": "no_valid_sample"},
)


def test_a_completed_run_with_every_landing_held_has_no_failure() -> None:
    assert failure_record("completed", [], **WHERE) is None


def test_a_completed_run_with_a_landing_off_its_block_is_off_block() -> None:
    f = failure_record("completed", [4], **WHERE)
    assert f["kind"] == "off_block" and f["reason"] is None and f["steps_off_block"] == [4]


@pytest.mark.parametrize(
    ("result", "reason"),
    [
        ("fell", "torso below 0.45 m"),
        ("stopped", "no accepted plan for 4.0 s"),
        ("timeout", "time limit"),
    ],
)
def test_each_ending_gives_its_kind_and_reason(result: str, reason: str) -> None:
    f = failure_record(result, [], **WHERE)
    assert (f["kind"], f["reason"]) == (result, reason)
    assert f["sim_time_s"] == 7.123 and f["feet_mid_xy"] == [2.346, -0.012]
    assert (f["step"], f["phase"], f["swing_side"]) == (9, "single", "right")
    assert f["last_plan_failure"] == {"reason": "no_valid_sample"}


def test_out_of_single_support_there_is_no_swing_side() -> None:
    f = failure_record("stopped", [], **{**WHERE, "phase": STANDING})
    assert (f["phase"], f["swing_side"]) == ("standing", None)
    f = failure_record("stopped", [], **{**WHERE, "phase": DOUBLE})
    assert f["phase"] == "double"
