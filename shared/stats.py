"""Percentile summaries used by summaries, benchmarks and analysis (medians and tails, never means)."""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np


def summarize_ms(samples_ms: Iterable[float]) -> dict[str, float | int]:
    """{"p50", "p95", "p99", "max", "n"} of a sample in milliseconds (zeros when empty)."""
    a = np.asarray(list(samples_ms), dtype=float)
    a = a[np.isfinite(a)]
    if a.size == 0:
        return {"p50": 0.0, "p95": 0.0, "p99": 0.0, "max": 0.0, "n": 0}
    p50, p95, p99 = np.percentile(a, [50, 95, 99])
    return {
        "p50": round(float(p50), 4),
        "p95": round(float(p95), 4),
        "p99": round(float(p99), 4),
        "max": round(float(a.max()), 4),
        "n": int(a.size),
    }


def bench_entry(samples_ms: Iterable[float], **extra: object) -> dict[str, object]:
    """A benchmark's JSON entry (INTERFACES.md §4): p50_ms, p99_ms, n plus what it ran on."""
    s = summarize_ms(samples_ms)
    return {"p50_ms": s["p50"], "p99_ms": s["p99"], "max_ms": s["max"], "n": s["n"], **extra}
