"""The run summary of INTERFACES.md §3, shared by `stepstone walk` and `stepstone run`.

`build_summary` assembles the document from plain values (no simulator or controller objects), so
both the one-process walk and the two-process run produce the same shape; `write_summary` writes it.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from shared.stats import summarize_ms

RESULTS = ("completed", "fell", "timeout", "stopped")
LATENCY_KEYS = ("mapping", "planning", "link", "replan")


def latency_entry(samples_ms: Iterable[float]) -> dict[str, float | int]:
    """{"p50", "p99", "max", "n"} [ms] (zeros and n = 0 when there are no samples)."""
    s = summarize_ms(samples_ms)
    return {"p50": s["p50"], "p99": s["p99"], "max": s["max"], "n": s["n"]}


def latency_block(
    samples: dict[str, Iterable[float]] | None = None,
) -> dict[str, dict[str, float | int]]:
    """The four `latency_ms` entries; missing figures are present with n = 0."""
    samples = samples or {}
    return {k: latency_entry(samples.get(k, ())) for k in LATENCY_KEYS}


def loop_block(
    period_ms: Sequence[float], compute_ms: Sequence[float], overruns: int, rate_hz: float = 500.0
) -> dict[str, Any]:
    """The `loop` entry: period and compute percentiles [ms], overruns and ticks."""
    p, c = summarize_ms(period_ms), summarize_ms(compute_ms)
    return {
        "rate_hz": rate_hz,
        "period_ms": {"p50": p["p50"], "p99": p["p99"], "max": p["max"]},
        "compute_ms": {"p50": c["p50"], "p99": c["p99"], "max": c["max"]},
        "overruns": int(overruns),
        "ticks": int(c["n"]),
    }


def forward_progress_m(
    start_mid: Sequence[float], end_mid: Sequence[float], heading_rad: float
) -> float:
    """Progress of the feet's midpoint along the start heading [m]."""
    dx, dy = end_mid[0] - start_mid[0], end_mid[1] - start_mid[1]
    return dx * math.cos(heading_rad) + dy * math.sin(heading_rad)


def touchdown_mids(
    left0: Sequence[float], right0: Sequence[float], steps: Iterable[Any]
) -> list[tuple[float, float]]:
    """The feet's midpoint after each landed step (`foot`, `landed` [x, y, ...] attributes), from
    the feet's start poses."""
    feet = {"left": tuple(left0[:2]), "right": tuple(right0[:2])}
    out = []
    for s in steps:
        feet[s.foot] = (float(s.landed[0]), float(s.landed[1]))
        out.append(
            ((feet["left"][0] + feet["right"][0]) / 2, (feet["left"][1] + feet["right"][1]) / 2)
        )
    return out


def path_length_m(start_mid: Sequence[float], touchdown_mids: Sequence[Sequence[float]]) -> float:
    """Length of the path the feet's midpoint walked, stride by stride [m].

    The midpoint after each touchdown zigzags sideways from step to step (feet on their own side
    lines); after every second touchdown (one full stride) the zigzag repeats, so the waypoints are
    the start, the midpoint after every second touchdown counted back from the last, and the last.
    On a straight course this is the forward progress; on a turning one, the distance along the
    path (a chord every stride)."""
    first = (len(touchdown_mids) - 1) % 2  # the last touchdown is always a waypoint
    pts = [tuple(start_mid[:2])] + [tuple(m[:2]) for m in touchdown_mids[first::2]]
    return float(sum(math.dist(a, b) for a, b in zip(pts, pts[1:], strict=False)))


def build_summary(
    *,
    course: str,
    seed: int,
    mode: str,
    result: str,
    sim_time_s: float,
    distance_m: float,
    first_liftoff_s: float | None,
    last_touchdown_s: float | None,
    steps: list[dict[str, Any]],
    loop: dict[str, Any],
    latency: dict[str, dict[str, float | int]] | None = None,
    log: str | None = None,
    extra: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """The summary document (INTERFACES.md §3). `mean_speed_mps` = distance / (last touchdown -
    first lift-off), 0 when no step was taken. `extra` keys are added at the top level."""
    if result not in RESULTS:
        raise ValueError(f"result must be one of {RESULTS}, got {result!r}")
    walked = (
        (last_touchdown_s - first_liftoff_s)
        if (first_liftoff_s is not None and last_touchdown_s is not None)
        else 0.0
    )
    speed = distance_m / walked if walked > 0 else 0.0
    doc: dict[str, Any] = {
        "course": course,
        "seed": int(seed),
        "mode": mode,
        "result": result,
        "sim_time_s": round(float(sim_time_s), 4),
        "distance_m": round(float(distance_m), 4),
        "mean_speed_mps": round(float(speed), 4),
        "steps": steps,
        "latency_ms": latency if latency is not None else latency_block(),
        "loop": loop,
        "log": log,
    }
    if extra:
        for k, v in extra.items():
            if k in doc:
                raise ValueError(f"extra key {k!r} would overwrite a summary field")
            doc[k] = v
    return doc


def write_summary(path: str | Path, summary: dict[str, Any]) -> Path:
    """Write the summary as JSON (creating the directory)."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(json.dumps(summary, indent=1) + "\n")
    return p
