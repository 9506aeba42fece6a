"""Screening of vision's answers before they reach the Step Data Buffer (paper §VI-A: the SDB may
change at any time, so what writes it must be an answer to a request this process made, in time).

`AnswerScreen` remembers the requests sent (the newest `REQUESTS_REMEMBERED`), the answers seen (to
refuse exact duplicates), the newest request answered and the newest applied plan's frame time;
`screen` gives the first rule an answer breaks as (kind, reason), `REJECT_KINDS` being every kind
(the summary's `footsteps_rejected` keys). No bus, no clock of its own: motion's receive stamp and
sim time are passed in.
"""

from __future__ import annotations

import collections
import math
from dataclasses import dataclass

from shared.messages import FootstepArray

REJECT_KINDS = (
    "unknown_request",
    "echo_mismatch",
    "duplicate",
    "out_of_order",
    "stale",
    "already_answered",
    "time_jump",
    "stale_frame",
    "no_frame",
)
SIM_EPS_S = 1e-6  # [s] sim-time comparisons
RTT_SLACK_NS = 1_000_000  # [ns] clock-rate / rounding slack of "held longer than the round trip"
REQUESTS_REMEMBERED = 64
ANSWERS_REMEMBERED = 512  # (array seq, request seq, stamp) keys kept to refuse exact duplicates


@dataclass
class SentRequest:
    """A plan request as this process sent it, and what answered it."""

    seq: int
    sim_time_s: float
    phase_single: bool
    liftoffs: int  # lift-offs counted when it was sent
    stamp_ns: int = 0  # PlanRequest.stamp_ns (motion clock), which the answer must echo
    answered_by: int | None = None  # FootstepArray.seq of the answer taken
    answered_frame: tuple[int, float] | None = None  # its (frame_seq, frame sim time), if any


class AnswerScreen:
    """The rules an answer must pass; `max_frame_age_s` is the mode's limit on the map's age."""

    def __init__(self, max_answer_age_s: float, max_frame_age_s: float):
        self.max_answer_age_s, self.max_frame_age_s = max_answer_age_s, max_frame_age_s
        self.requests: dict[int, SentRequest] = {}
        self.newest_sent = 0
        self.newest_answered = 0  # highest request seq whose answer was taken
        self.last_frame_sim_s = -math.inf  # frame sim time of the newest plan applied or confirmed
        self._seen_keys: collections.deque = collections.deque(maxlen=ANSWERS_REMEMBERED)
        self._seen_set: set[tuple[int, int, int]] = set()

    def sent(self, req: SentRequest) -> None:
        """A request went out: remember it (and forget those `REQUESTS_REMEMBERED` older)."""
        self.requests[req.seq] = req
        self.newest_sent = max(self.newest_sent, req.seq)
        for old in [k for k in self.requests if k < req.seq - REQUESTS_REMEMBERED]:
            del self.requests[old]

    def taken(self, msg: FootstepArray) -> None:
        """`msg` passed and was taken as its request's answer."""
        req = self.requests[msg.request_seq]
        req.answered_by = msg.seq
        if msg.frame_seq is not None:
            req.answered_frame = (msg.frame_seq, msg.sim_time_s)
        self.newest_answered = max(self.newest_answered, msg.request_seq)

    def frame_applied(self, frame_sim_time_s: float) -> None:
        """A plan from the frame of this sim time was applied or confirmed."""
        self.last_frame_sim_s = max(self.last_frame_sim_s, frame_sim_time_s)

    def screen(
        self, msg: FootstepArray, rx_ns: int, now_sim_s: float, awaited: int | None = None
    ) -> tuple[str, str] | None:
        """(kind, reason) if `msg`, received at `rx_ns` (motion's clock) when the simulation is at
        `now_sim_s`, must not reach the SDB; None if it may (it decoded already).

        Checks, first match reported: the request it answers was sent by this process (the last 64
        are remembered) and its echo (stamp, sim time) matches exactly; it is not an exact
        duplicate; it is not older than an answer already taken (out of order, or stale when that
        request is older than `max_answer_age_s` of sim time; lockstep: not the awaited request);
        the request was not already answered (a re-plan of it on a newer map is taken); a plan
        with footsteps names its depth frame; its timing is possible (frame sim time not after
        motion's own, not before the newest applied plan's frame; vision's hold time within the
        measured round trip; frame age below `max_frame_age_s` in realtime,
        `lockstep_reply_timeout_s` in lockstep); lockstep: it answers the `awaited` request.
        `stamp_ns` is vision's clock and is never used.
        """
        req = self.requests.get(msg.request_seq)
        if req is None:
            return "unknown_request", (
                f"answers request {msg.request_seq}, which this process did not send "
                f"(newest {self.newest_sent}, {REQUESTS_REMEMBERED} remembered)"
            )
        if (
            msg.request_stamp_ns != req.stamp_ns
            or abs(msg.request_sim_time_s - req.sim_time_s) > SIM_EPS_S
        ):
            return "echo_mismatch", (
                f"echo of request {req.seq} does not match: stamp {msg.request_stamp_ns} ns "
                f"(sent {req.stamp_ns}, {(msg.request_stamp_ns - req.stamp_ns) / 1e9:+.3g} s), "
                f"sim time {msg.request_sim_time_s:.4f} s (sent {req.sim_time_s:.4f} s)"
            )
        key = (msg.seq, msg.request_seq, msg.stamp_ns)
        if key in self._seen_set:
            return "duplicate", f"duplicate of array seq {msg.seq} for request {msg.request_seq}"
        self._seen_set.add(key)
        if len(self._seen_keys) == self._seen_keys.maxlen:
            self._seen_set.discard(self._seen_keys[0])
        self._seen_keys.append(key)
        age_s = now_sim_s - req.sim_time_s
        newest = max(self.newest_answered, awaited or 0)
        if req.seq < newest:
            state = "awaited" if awaited == newest else "answered"
            if age_s > self.max_answer_age_s + SIM_EPS_S or (
                req.answered_by is None and awaited is not None
            ):
                return "stale", (
                    f"answers request {req.seq} made {age_s:.3f} s ago (sim) while the newer "
                    f"request {newest} is {state}"
                )
            if req.seq < self.newest_answered:
                return "out_of_order", (
                    f"answers request {req.seq} after the answer to the newer request "
                    f"{self.newest_answered} was taken"
                )
        if (
            req.answered_by is not None
            and not (
                msg.frame_seq is not None
                and req.answered_frame is not None
                and msg.frame_seq > req.answered_frame[0]
            )
        ):  # a second answer is taken only as a re-plan of the request on a newer map (vision does that)
            return "already_answered", (
                f"request {req.seq} was already answered by array seq {req.answered_by} "
                f"and this one is not from a newer map (frame {msg.frame_seq}, "
                f"answer's {None if req.answered_frame is None else req.answered_frame[0]})"
            )
        if age_s > self.max_answer_age_s + SIM_EPS_S:
            return (
                "stale",
                f"answers request {req.seq} made {age_s:.3f} s ago (sim), over {self.max_answer_age_s} s",
            )
        if msg.frame_seq is None and msg.status != "failed":
            return (
                "no_frame",
                "a plan with footsteps must name the depth frame its map came from (frame_seq is null)",
            )
        if msg.frame_seq is not None:
            if msg.sim_time_s > now_sim_s + SIM_EPS_S:
                return "time_jump", (
                    f"map from sim time {msg.sim_time_s:.4f} s, ahead of the simulation "
                    f"({now_sim_s:.4f} s)"
                )
            if msg.sim_time_s < self.last_frame_sim_s - SIM_EPS_S:
                return "time_jump", (
                    f"frame sim time went backwards: {msg.sim_time_s:.4f} s after a plan "
                    f"from {self.last_frame_sim_s:.4f} s"
                )
        rtt = rx_ns - req.stamp_ns
        if msg.request_to_publish_ns > rtt + RTT_SLACK_NS + rtt // 100:
            return "time_jump", (
                f"vision says it held request {req.seq} for {msg.request_to_publish_ns / 1e6:.1f} ms, "
                f"longer than the {rtt / 1e6:.1f} ms round trip"
            )
        max_age = self.max_frame_age_s
        if msg.frame_age_ns is not None and msg.frame_age_ns > max_age * 1e9:
            return (
                "stale_frame",
                f"map from a depth frame {msg.frame_age_ns / 1e9:.3g} s old (limit {max_age} s)",
            )
        if awaited is not None and msg.request_seq != awaited:
            return "stale", f"answers request {msg.request_seq} while request {awaited} is awaited"
        return None
