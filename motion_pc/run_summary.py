"""The motion process's run summary (INTERFACES.md §3): `motion_summary` assembles it from plain
values (counts, samples, the loop's records), with no bus, log or simulator."""

from __future__ import annotations

from array import array
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from motion_pc.loop import StepRecord, TickStats
from shared.latency import link_half_rtt_ns, link_one_way_ns, replan_latency_ns
from shared.messages import FootstepArray
from shared.summary import (
    LATENCY_KEYS,
    build_summary,
    latency_block,
    latency_entry,
    loop_block,
    path_length_m,
    touchdown_mids,
)


@dataclass
class PlanCounts:
    """What the motion process counted of the answers to its requests."""

    received: int = 0  # plans taken (screened and handed to the SDB's intake)
    refused: int = 0  # refused by the SDB
    failed: int = 0  # vision's "failed" plans
    unanswered: int = 0  # lockstep requests with no answer in time
    mid_swing_replans: int = 0
    internal_errors: int = 0  # exceptions while handling one footstep array
    last_failure: dict | None = None  # the newest failed plan: sim time, request, reason


class AnswerLatencies:
    """Every latency sample of the run [ms] for the summary's percentiles, 8 bytes each (a float
    list: 32). The link is one-way where vision reads this process's clock (`own_clock_domain`: one
    host), else half a round trip; the half-round-trip figure is kept beside it."""

    def __init__(self, own_clock_domain: str):
        self.clock_domain = own_clock_domain
        self.samples: dict[str, array] = {k: array("d") for k in LATENCY_KEYS}
        self.link_half_rtt = array("d")
        self.one_clock_n = 0  # link samples measured on one clock

    def answer(self, msg: FootstepArray, rx_ns: int) -> tuple[float, float]:
        """Records an answer's mapping, planning and link; returns (link, half round trip) [ms]."""
        if msg.mapping_ns is not None:
            self.samples["mapping"].append(msg.mapping_ns / 1e6)
        self.samples["planning"].append(msg.planning_ns / 1e6)
        link_ns, one_clock = link_one_way_ns(msg, rx_ns, self.clock_domain)
        link_ms, half_rtt_ms = link_ns / 1e6, link_half_rtt_ns(msg, rx_ns) / 1e6
        self.samples["link"].append(link_ms)
        self.link_half_rtt.append(half_rtt_ms)
        self.one_clock_n += one_clock
        return link_ms, half_rtt_ms

    def applied(self, msg: FootstepArray, rx_ns: int, applied_ns: int) -> float | None:
        """Records depth-frame capture -> applied in the SDB [ms]; None for a plan from no frame."""
        replan_ns = replan_latency_ns(msg, rx_ns, applied_ns, self.clock_domain)
        if replan_ns is None:
            return None
        self.samples["replan"].append(replan_ns / 1e6)
        return replan_ns / 1e6


@dataclass(frozen=True)
class InboxCounts:
    """The footsteps mailbox's counters at the end of the run."""

    decode_failures: int
    last_decode_error: str
    received: int
    overwritten: int


def link_method(half_rtt_ms: Sequence[float], one_clock_n: int) -> dict:
    """How the summary's `link` was measured: "one_clock" (every sample one-way, vision on this
    host's clock), "half_round_trip", "mixed" or None (no plan); the half-round-trip figure of
    the same answers beside it."""
    n = len(half_rtt_ms)
    if n == 0:
        method = None
    elif one_clock_n == n:
        method = "one_clock"
    else:
        method = "half_round_trip" if one_clock_n == 0 else "mixed"
    return {
        "method": method,
        "one_clock_n": one_clock_n,
        "half_round_trip_ms": latency_entry(half_rtt_ms),
    }


def feet_mid(left: Sequence[float], right: Sequence[float]) -> tuple[float, float]:
    """The midpoint (x, y) of two sole poses."""
    return (0.5 * (left[0] + right[0]), 0.5 * (left[1] + right[1]))


def motion_summary(
    *,
    course: str,
    seed: int,
    mode: str,
    result: str,
    sim_time_s: float,
    feet0: tuple[Sequence[float], Sequence[float]],
    steps: Sequence[StepRecord],
    first_liftoff_s: float | None,
    last_touchdown_s: float | None,
    stats: TickStats,
    latency_ms: Mapping[str, Sequence[float]],
    link_half_rtt_ms: Sequence[float],
    link_one_clock_n: int,
    counts: PlanCounts,
    requests: int,
    stop_reason: str | None,
    fall_reason: str | None,
    footsteps_in: InboxCounts,
    rejected: Mapping[str, int],
    lockstep_latency_s: float | None,
    realtime: dict,
    log: str | None,
    failure: dict | None,
    wall_s: float,
    cpu: dict,
) -> dict[str, Any]:
    """The summary of one motion run. `feet0`: the sole poses (left, right) at the start, from
    which the distance is walked; `result` the run's final one (`Supervisor.result`)."""
    distance = path_length_m(feet_mid(*feet0), touchdown_mids(*feet0, steps))
    return build_summary(
        course=course,
        seed=seed,
        mode=mode,
        result=result,
        sim_time_s=sim_time_s,
        distance_m=distance,
        first_liftoff_s=first_liftoff_s,
        last_touchdown_s=last_touchdown_s,
        steps=[s.to_json() for s in steps],
        loop=loop_block(stats.period_ms[: stats.n], stats.compute_ms[: stats.n], stats.overruns),
        latency=latency_block(dict(latency_ms)),
        log=log,
        extra={
            "motion": {
                "plans_received": counts.received,
                "plans_refused": counts.refused,
                "plans_failed": counts.failed,
                "requests": requests,
                "requests_unanswered": counts.unanswered,
                "mid_swing_replans": counts.mid_swing_replans,
                "stop_reason": stop_reason,
                "fall_reason": fall_reason,
                "skipped_ticks": stats.skipped,
                "footsteps_decode_failures": footsteps_in.decode_failures,
                "footsteps_last_decode_error": footsteps_in.last_decode_error,
                "footsteps_received": footsteps_in.received,
                "footsteps_overwritten": footsteps_in.overwritten,
                "footsteps_rejected": dict(rejected),
                "internal_errors": counts.internal_errors,
                "lockstep_latency_s": lockstep_latency_s,
                "realtime": realtime or None,
                "link": link_method(link_half_rtt_ms, link_one_clock_n),
                "last_plan_failure": counts.last_failure,
            },
            "failure": failure,
            "wall_s": round(wall_s, 4),
            "cpu": cpu,
        },
    )
