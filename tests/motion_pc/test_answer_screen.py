"""motion_pc/answer_screen.py: every rule that keeps an answer of vision's out of the SDB, one case
each, and the answers that pass (no bus: messages built here, receive stamps and sim time given)."""

from __future__ import annotations

import dataclasses

import pytest

from motion_pc.answer_screen import (
    REJECT_KINDS,
    REQUESTS_REMEMBERED,
    AnswerScreen,
    SentRequest,
)
from shared.messages import Footstep, FootstepArray

MAX_ANSWER_AGE_S, MAX_FRAME_AGE_S = 0.5, 0.25
MS = 1_000_000


def sent(screen: AnswerScreen, seq: int, sim_s: float, stamp_ns: int | None = None) -> SentRequest:
    req = SentRequest(seq, sim_s, True, 0, stamp_ns if stamp_ns is not None else 1000 * seq)
    screen.sent(req)
    return req


def answer(req: SentRequest, seq: int, **kw) -> FootstepArray:
    """An answer to `req` from frame 7 captured at the request's sim time, 10 ms old."""
    fields = dict(
        seq=seq,
        stamp_ns=5,
        sim_time_s=req.sim_time_s,
        request_seq=req.seq,
        request_stamp_ns=req.stamp_ns,
        request_sim_time_s=req.sim_time_s,
        frame_seq=7,
        request_to_publish_ns=2 * MS,
        planning_ns=MS,
        frame_age_ns=10 * MS,
        footsteps=(Footstep(side="left", x=0.3, y=0.1, z=0.0, yaw=0.0),),
        safety=(0.05,),
        score=1.0,
        samples=10,
        status="ok",
    )
    fields.update(kw)
    return FootstepArray(**fields)


@pytest.fixture
def screen() -> AnswerScreen:
    return AnswerScreen(MAX_ANSWER_AGE_S, MAX_FRAME_AGE_S)


def rx(req: SentRequest, after_ms: float = 5.0) -> int:
    return req.stamp_ns + int(after_ms * MS)


def kind(verdict: tuple[str, str] | None) -> str | None:
    return None if verdict is None else verdict[0]


def test_an_answer_to_a_request_sent_passes_and_is_taken(screen) -> None:
    req = sent(screen, 1, 1.0)
    msg = answer(req, 1)
    assert screen.screen(msg, rx(req), 1.02) is None
    screen.taken(msg)
    assert (req.answered_by, req.answered_frame, screen.newest_answered) == (1, (7, 1.0), 1)


def test_an_answer_to_a_request_never_sent_or_forgotten_is_unknown(screen) -> None:
    req = sent(screen, 1, 1.0)
    stranger = dataclasses.replace(req, seq=99)
    assert kind(screen.screen(answer(stranger, 1), rx(req), 1.02)) == "unknown_request"
    for seq in range(2, REQUESTS_REMEMBERED + 3):
        sent(screen, seq, 1.0)
    assert kind(screen.screen(answer(req, 2), rx(req), 1.02)) == "unknown_request"


@pytest.mark.parametrize("field", ["request_stamp_ns", "request_sim_time_s"])
def test_an_echo_that_does_not_match_the_request_is_refused(screen, field) -> None:
    req = sent(screen, 1, 1.0)
    wrong = {"request_stamp_ns": req.stamp_ns + 1, "request_sim_time_s": req.sim_time_s + 0.01}
    msg = answer(req, 1, **{field: wrong[field]})
    assert kind(screen.screen(msg, rx(req), 1.02)) == "echo_mismatch"


def test_the_same_array_twice_is_a_duplicate(screen) -> None:
    req = sent(screen, 1, 1.0)
    msg = answer(req, 1)
    assert screen.screen(msg, rx(req), 1.02) is None
    assert kind(screen.screen(msg, rx(req), 1.02)) == "duplicate"


def test_an_answer_to_an_older_request_after_a_newer_one_was_taken_is_out_of_order(screen) -> None:
    old, new = sent(screen, 1, 1.0), sent(screen, 2, 1.1)
    screen.taken(answer(new, 1))
    assert kind(screen.screen(answer(old, 2), rx(old), 1.15)) == "out_of_order"


def test_an_old_answer_is_stale(screen) -> None:
    old, new = sent(screen, 1, 1.0), sent(screen, 2, 1.6)
    screen.taken(answer(new, 1))
    assert kind(screen.screen(answer(old, 2), rx(old), 1.61)) == "stale"  # newer taken, 0.61 s
    lone = sent(screen, 3, 2.0)
    assert kind(screen.screen(answer(lone, 3), rx(lone), 2.0 + MAX_ANSWER_AGE_S + 0.01)) == "stale"


def test_lockstep_takes_only_the_awaited_requests_answer(screen) -> None:
    first, second = sent(screen, 1, 1.0), sent(screen, 2, 1.0)
    assert kind(screen.screen(answer(first, 1), rx(first), 1.0, awaited=2)) == "stale"
    assert screen.screen(answer(second, 2), rx(second), 1.0, awaited=2) is None


def test_a_second_answer_is_taken_only_from_a_newer_map(screen) -> None:
    req = sent(screen, 1, 1.0)
    screen.taken(answer(req, 1))
    assert kind(screen.screen(answer(req, 2), rx(req), 1.05)) == "already_answered"
    newer = answer(req, 3, frame_seq=8, sim_time_s=1.03)
    assert screen.screen(newer, rx(req), 1.05) is None


def test_a_plan_with_footsteps_must_name_its_frame(screen) -> None:
    req = sent(screen, 1, 1.0)
    nameless = answer(req, 1, frame_seq=None, frame_age_ns=None)
    assert kind(screen.screen(nameless, rx(req), 1.02)) == "no_frame"
    failed = answer(
        req, 2, frame_seq=None, frame_age_ns=None, footsteps=(), safety=(), status="failed"
    )
    assert screen.screen(failed, rx(req), 1.02) is None


def test_impossible_timing_is_a_time_jump(screen) -> None:
    req = sent(screen, 1, 1.0)
    future = answer(req, 1, sim_time_s=1.5)  # a frame from after the simulation's now
    assert kind(screen.screen(future, rx(req), 1.02)) == "time_jump"
    screen.frame_applied(1.0)
    back = answer(req, 2, sim_time_s=0.9)  # before the newest applied plan's frame
    assert kind(screen.screen(back, rx(req), 1.02)) == "time_jump"
    held = answer(req, 3, request_to_publish_ns=50 * MS)  # held 50 ms of a 5 ms round trip
    assert kind(screen.screen(held, rx(req, 5.0), 1.02)) == "time_jump"


def test_a_map_from_an_old_frame_is_a_stale_frame(screen) -> None:
    req = sent(screen, 1, 1.0)
    old = answer(req, 1, frame_age_ns=int((MAX_FRAME_AGE_S + 0.01) * 1e9))
    assert kind(screen.screen(old, rx(req), 1.02)) == "stale_frame"
    assert screen.screen(answer(req, 2), rx(req), 1.02) is None  # 10 ms: fine


def test_every_rejection_kind_has_a_case_here() -> None:
    src = open(__file__).read()
    assert all(f'== "{k}"' in src for k in REJECT_KINDS)
