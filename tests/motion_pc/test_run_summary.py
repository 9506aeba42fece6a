"""motion_pc/run_summary.py: the motion summary from plain values."""

from __future__ import annotations

import math

import pytest

from motion_pc.loop import StepRecord, TickStats
from motion_pc.run_summary import (
    AnswerLatencies,
    InboxCounts,
    PlanCounts,
    feet_mid,
    link_method,
    motion_summary,
)
from shared.messages import Footstep, FootstepArray

LEFT0, RIGHT0 = (0.0, 0.1, 0.0, 0.0), (0.0, -0.1, 0.0, 0.0)


def _step(i: int, foot: str, x: float, y: float, t: float) -> StepRecord:
    pose = (x, y, 0.0, 0.0)
    return StepRecord(i, foot, "b", pose, pose, 0.05, i == 1, t, pose)


def _stats() -> TickStats:
    st = TickStats(10)
    st.period_ms[:4] = [2.0, 2.0, 2.0, 8.0]
    st.compute_ms[:4] = [0.5, 0.5, 0.5, 3.0]
    st.n, st.overruns, st.skipped = 4, 1, 2
    return st


def _summary(**over) -> dict:
    kw = dict(
        course="flat",
        seed=3,
        mode="lockstep",
        result="completed",
        sim_time_s=2.123456,
        feet0=(LEFT0, RIGHT0),
        steps=[_step(0, "left", 0.3, 0.1, 0.8), _step(1, "right", 0.6, -0.1, 1.6)],
        first_liftoff_s=0.4,
        last_touchdown_s=1.6,
        stats=_stats(),
        latency_ms={"planning": [3.0, 5.0], "link": [1.0, 1.0]},
        link_half_rtt_ms=[1.5, 1.5],
        link_one_clock_n=2,
        counts=PlanCounts(received=2, refused=1, failed=1, unanswered=0, mid_swing_replans=1),
        requests=4,
        stop_reason=None,
        fall_reason=None,
        footsteps_in=InboxCounts(1, "bad bytes", 3, 0),
        rejected={"duplicate": 1, "stale": 0},
        lockstep_latency_s=0.05,
        realtime={},
        log=None,
        failure=None,
        wall_s=1.234567,
        cpu={"motion": None},
    )
    kw.update(over)
    return motion_summary(**kw)


def test_the_distance_is_walked_from_the_feet_at_the_start() -> None:
    s = _summary()
    # the feet's midpoint after the last touchdown (left 0.3, right 0.6) from the start's (0, 0)
    assert s["distance_m"] == pytest.approx(0.45)
    assert s["mean_speed_mps"] == pytest.approx(0.45 / 1.2, abs=1e-4)
    assert feet_mid(LEFT0, RIGHT0) == (0.0, 0.0)


def test_the_steps_loop_and_latencies_come_from_the_records() -> None:
    s = _summary()
    assert [st["foot"] for st in s["steps"]] == ["left", "right"]
    assert s["steps"][1]["replanned_mid_swing"] is True and s["steps"][0]["target"][0] == 0.3
    assert s["loop"]["ticks"] == 4 and s["loop"]["overruns"] == 1
    assert s["loop"]["period_ms"]["max"] == 8.0  # the unrecorded rest of the capacity is not used
    assert s["latency_ms"]["planning"]["n"] == 2 and s["latency_ms"]["replan"]["n"] == 0
    assert s["sim_time_s"] == 2.1235 and s["wall_s"] == 1.2346


def test_the_motion_block_holds_every_count_in_its_order() -> None:
    m = _summary()["motion"]
    assert list(m) == [
        "plans_received",
        "plans_refused",
        "plans_failed",
        "requests",
        "requests_unanswered",
        "mid_swing_replans",
        "stop_reason",
        "fall_reason",
        "skipped_ticks",
        "footsteps_decode_failures",
        "footsteps_last_decode_error",
        "footsteps_received",
        "footsteps_overwritten",
        "footsteps_rejected",
        "internal_errors",
        "lockstep_latency_s",
        "realtime",
        "link",
        "last_plan_failure",
    ]
    assert (m["plans_received"], m["plans_refused"], m["plans_failed"], m["requests"]) == (
        2,
        1,
        1,
        4,
    )
    assert m["skipped_ticks"] == 2 and m["mid_swing_replans"] == 1
    assert m["footsteps_decode_failures"] == 1 and m["footsteps_last_decode_error"] == "bad bytes"
    assert m["footsteps_received"] == 3 and m["footsteps_rejected"] == {"duplicate": 1, "stale": 0}
    assert m["realtime"] is None  # no realtime settings applied


def test_a_stopped_run_carries_its_reasons_and_failure() -> None:
    fail = {"kind": "stopped", "reason": "no accepted plan for 3.0 s"}
    s = _summary(
        result="stopped",
        stop_reason="no accepted plan for 3.0 s",
        failure=fail,
        counts=PlanCounts(last_failure={"reason": "no_path"}),
        realtime={"core": 1},
        lockstep_latency_s=None,
        mode="realtime",
    )
    assert s["result"] == "stopped" and s["failure"] == fail
    m = s["motion"]
    assert m["stop_reason"] == "no accepted plan for 3.0 s"
    assert m["last_plan_failure"] == {"reason": "no_path"}
    assert m["realtime"] == {"core": 1} and m["lockstep_latency_s"] is None


def test_a_run_with_no_step_has_no_distance_nor_speed() -> None:
    s = _summary(steps=[], first_liftoff_s=None, last_touchdown_s=None)
    assert s["distance_m"] == 0.0 and s["mean_speed_mps"] == 0.0 and s["steps"] == []


def test_a_bad_result_is_refused() -> None:
    with pytest.raises(ValueError):
        _summary(result="walked")


@pytest.mark.parametrize(
    ("n", "one_clock", "method"),
    [(0, 0, None), (3, 3, "one_clock"), (3, 0, "half_round_trip"), (3, 1, "mixed")],
)
def test_the_link_method_says_how_the_link_was_measured(
    n: int, one_clock: int, method: str | None
) -> None:
    link = link_method([2.0] * n, one_clock)
    assert link["method"] == method and link["one_clock_n"] == one_clock
    assert link["half_round_trip_ms"]["n"] == n
    if n:
        assert math.isclose(link["half_round_trip_ms"]["p50"], 2.0)


MS = 1_000_000


def _answer(**kw) -> FootstepArray:
    """An answer sent at 100 ms, to a request stamped at 0 that vision held 80 ms, from a frame
    30 ms old, measured on the clock "boot-a"."""
    fields = dict(
        seq=1,
        stamp_ns=100 * MS,
        sim_time_s=1.0,
        request_seq=1,
        request_stamp_ns=0,
        request_sim_time_s=1.0,
        frame_seq=7,
        request_to_publish_ns=80 * MS,
        planning_ns=4 * MS,
        mapping_ns=6 * MS,
        frame_age_ns=30 * MS,
        clock_domain="boot-a",
        footsteps=(Footstep(side="left", x=0.3, y=0.1, z=0.0, yaw=0.0),),
        safety=(0.05,),
        score=1.0,
        samples=10,
        status="ok",
    )
    fields.update(kw)
    return FootstepArray(**fields)


def test_an_answer_on_one_clock_records_its_one_way_link() -> None:
    lat = AnswerLatencies("boot-a")
    link_ms, half_rtt_ms = lat.answer(_answer(), 110 * MS)  # received 10 ms after it was sent
    assert (link_ms, half_rtt_ms) == (10.0, 15.0)  # (110 - 0 - 80) / 2
    assert list(lat.samples["mapping"]) == [6.0] and list(lat.samples["planning"]) == [4.0]
    assert list(lat.samples["link"]) == [10.0] and list(lat.link_half_rtt) == [15.0]
    assert lat.one_clock_n == 1 and len(lat.samples["replan"]) == 0


def test_an_answer_from_another_clock_records_half_the_round_trip() -> None:
    lat = AnswerLatencies("boot-b")
    assert lat.answer(_answer(mapping_ns=None), 110 * MS) == (15.0, 15.0)
    assert lat.one_clock_n == 0 and len(lat.samples["mapping"]) == 0


def test_the_replan_latency_runs_from_the_frame_to_the_sdb() -> None:
    lat = AnswerLatencies("boot-a")
    assert lat.applied(_answer(), 110 * MS, 112 * MS) == 30.0 + 10.0 + 2.0
    assert lat.applied(_answer(frame_seq=None, frame_age_ns=None), 110 * MS, 112 * MS) is None
    assert list(lat.samples["replan"]) == [42.0]
