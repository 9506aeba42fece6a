"""motion_pc/supervisor.py: each safety rule, driven by explicit sim times."""

from __future__ import annotations

import pytest

from motion_pc.supervisor import NOTHING, Supervisor, Verdict

PLAN_S, STOP_S = 1.0, 3.0


@pytest.fixture
def sup() -> Supervisor:
    return Supervisor(plan_timeout_s=PLAN_S, stop_timeout_s=STOP_S)


def walking(sup: Supervisor, t_plan: float) -> Supervisor:
    """Walking on a plan accepted at `t_plan`."""
    sup.plan_accepted(t_plan)
    sup.on_liftoff()
    return sup


# ------------------------------------------------------------------ plan_timeout_s
def test_a_touchdown_with_a_fresh_plan_lets_the_next_step_start(sup: Supervisor) -> None:
    walking(sup, 2.0)
    assert sup.on_touchdown(2.0 + PLAN_S, at_goal=False) == NOTHING
    assert not sup.halted and not sup.vision_lost


def test_a_touchdown_with_no_plan_within_plan_timeout_halts(sup: Supervisor) -> None:
    walking(sup, 2.0)
    v = sup.on_touchdown(2.0 + PLAN_S + 0.01, at_goal=False)
    assert v == Verdict(end_steps=True, reason="no fresh plan", report=True)
    assert sup.halted and sup.vision_lost


def test_a_run_that_never_had_a_plan_halts_at_its_first_touchdown(sup: Supervisor) -> None:
    sup.on_liftoff()
    assert sup.on_touchdown(0.5, at_goal=False).end_steps


def test_a_loss_of_plans_is_reported_once(sup: Supervisor) -> None:
    walking(sup, 0.0)
    assert sup.on_touchdown(5.0, at_goal=False).report
    v = sup.on_touchdown(6.0, at_goal=False)
    assert v.end_steps and not v.report


def test_a_confirming_plan_counts_as_fresh(sup: Supervisor) -> None:
    walking(sup, 0.0)
    sup.plan_confirmed(4.5)
    assert sup.on_touchdown(5.0, at_goal=False) == NOTHING


# ------------------------------------------------------------------ halt and resume
def test_after_a_halt_plans_wait_until_the_robot_stands(sup: Supervisor) -> None:
    walking(sup, 0.0)
    sup.on_touchdown(5.0, at_goal=False)
    assert not sup.may_apply(standing=False)
    assert sup.halted
    assert sup.may_apply(standing=True)
    assert not sup.halted
    assert sup.may_apply(standing=False)  # the halt is over: plans go in while walking


def test_without_a_halt_plans_go_in_mid_step(sup: Supervisor) -> None:
    walking(sup, 0.0)
    assert sup.may_apply(standing=False)


def test_a_plan_after_a_loss_resumes_once(sup: Supervisor) -> None:
    walking(sup, 0.0)
    sup.on_touchdown(5.0, at_goal=False)
    assert sup.plan_accepted(6.0) is True
    assert not sup.vision_lost and sup.last_plan_ok_s == 6.0
    assert sup.plan_accepted(6.5) is False


# ------------------------------------------------------------------ stop_timeout_s
def test_standing_without_footsteps_past_stop_timeout_stops(sup: Supervisor) -> None:
    walking(sup, 0.0)
    sup.on_touchdown(5.0, at_goal=False)
    sup.on_tick(5.4, standing_empty=True)
    sup.on_tick(6.0, standing_empty=True)  # the first instant counts, not the newest
    assert not sup.done(5.4 + STOP_S, standing=True, sdb_empty=True)
    assert sup.stop_reason is None
    assert sup.done(5.4 + STOP_S + 0.002, standing=True, sdb_empty=True)
    assert sup.stop_reason == f"no accepted plan for {STOP_S:.1f} s"
    assert sup.result("completed") == "stopped"


def test_the_stop_timeout_counts_from_the_start_of_the_run(sup: Supervisor) -> None:
    assert not sup.done(STOP_S, standing=True, sdb_empty=True)
    assert sup.done(STOP_S + 0.01, standing=True, sdb_empty=True)


def test_a_step_restarts_the_stop_timeout(sup: Supervisor) -> None:
    sup.on_liftoff()  # standing_since cleared
    assert not sup.done(10.0, standing=True, sdb_empty=True)
    sup.on_tick(10.0, standing_empty=True)
    assert not sup.done(10.0 + STOP_S, standing=True, sdb_empty=True)
    assert sup.done(10.0 + STOP_S + 0.01, standing=True, sdb_empty=True)


def test_footsteps_in_the_sdb_or_walking_hold_off_the_stop_timeout(sup: Supervisor) -> None:
    assert not sup.done(STOP_S + 1.0, standing=True, sdb_empty=False)
    assert not sup.done(STOP_S + 1.0, standing=False, sdb_empty=True)
    sup.on_liftoff()
    sup.on_tick(1.0, standing_empty=False)
    assert sup.standing_since_s is None


# ------------------------------------------------------------------ an operator's stop
def test_a_stop_between_steps_ends_the_steps_at_once(sup: Supervisor) -> None:
    v = sup.request_stop("control stop from op", swinging=False)
    assert v == Verdict(end_steps=True, reason="control stop from op", report=True)
    assert not sup.takes_plans


def test_a_stop_mid_swing_ends_the_steps_at_the_touchdown(sup: Supervisor) -> None:
    walking(sup, 0.0)
    v = sup.request_stop("control stop from op", swinging=True)
    assert not v.end_steps and v.report
    assert sup.on_liftoff() is False  # no request for a further step
    assert sup.on_touchdown(0.5, at_goal=False) == Verdict(
        end_steps=True, reason="control stop from op"
    )
    assert not sup.should_end(standing=False) and sup.should_end(standing=True)
    assert not sup.done(0.6, standing=False, sdb_empty=True)
    assert sup.done(0.7, standing=True, sdb_empty=True)
    assert sup.stop_reason == "control stop from op"
    assert sup.result("completed") == "stopped"


def test_only_the_first_stop_counts(sup: Supervisor) -> None:
    sup.request_stop("first", swinging=True)
    assert sup.request_stop("second", swinging=False) == NOTHING
    assert sup.operator_stop == "first"


# ------------------------------------------------------------------ shutdown
def test_a_shutdown_ends_the_run_at_once_with_its_first_reason(sup: Supervisor) -> None:
    walking(sup, 0.0)
    sup.request_shutdown("signal SIGTERM")
    sup.request_shutdown("control shutdown from op")
    assert sup.should_end(standing=False) and not sup.may_request
    assert sup.done(0.1, standing=False, sdb_empty=False)
    assert sup.stop_reason == "signal SIGTERM"


def test_a_shutdown_with_no_reason_gives_the_generic_one(sup: Supervisor) -> None:
    sup.shutdown = True  # set without a reason: the generic one
    assert sup.done(0.0, standing=True, sdb_empty=True)
    assert sup.stop_reason == "stop requested"


# ------------------------------------------------------------------ the goal
def test_the_goal_ends_the_steps_and_completes_once_standing(sup: Supervisor) -> None:
    walking(sup, 0.0)
    assert sup.on_touchdown(9.0, at_goal=True) == Verdict(end_steps=True, reason="goal reached")
    assert not sup.halted  # an old plan at the goal is not a loss of plans
    assert not sup.may_request and sup.on_liftoff() is False
    assert not sup.done(9.1, standing=False, sdb_empty=True)
    assert sup.done(9.2, standing=True, sdb_empty=True)
    assert sup.stop_reason is None and sup.result("completed") == "completed"


@pytest.mark.parametrize("loop_result", ["fell", "timeout"])
def test_a_fall_or_a_timeout_stays_what_it_is(sup: Supervisor, loop_result: str) -> None:
    sup.goal_reached = True
    assert sup.result(loop_result) == loop_result
