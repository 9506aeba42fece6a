"""How this host schedules us: stalls seen by a sleeping sentinel thread (`stepstone bench host`).

A sentinel sleeps `period_s` over and over and records how late each wake-up is. Under SCHED_FIFO
nothing in the guest can keep it from running, so a late wake-up longer than `threshold_ms` is
time the whole CPU (on a VM: the virtual CPU) did not run — a *stall* the latencies of every stage
then contain. On this project's 2-vCPU VM (Firecracker, nested) the sentinels of both vCPUs stall
together several times a second for 2-130 ms even with the guest idle (README "Results").

`stall_model_p99_ms` turns measured stalls into the scale of their effect: the p99 latency of an
operation that needs `work_ms` of running time and starts at a uniformly random instant (outside a
stall), delayed by every stall that begins before it is done. It is a model, not a bound: a
pipeline's operations do not start at random instants (a replan starts with a camera frame, whose
capture stamp is taken after any stall that delayed the render), and a run's p99 over ~100
replans is its one or two largest; measured realtime replan p99s come out both above and below it.

`stepstone run` (realtime) runs one sentinel per CPU during the walk and puts what they saw into the
summary (`host_section`), so a latency tail can be told apart from the host's: `deploy/launcher.py`.
"""

from __future__ import annotations

import array
import dataclasses
import os
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from shared.stats import bench_entry, summarize_ms

STALL_THRESHOLD_MS = 2.0  # a wake-up later than this is a stall (the link budget of issue 5)
MAX_WAKEUPS = 1 << 20  # lateness samples kept per sentinel (8 MB); stalls are counted past it


@dataclasses.dataclass(frozen=True)
class Stalls:
    """What one sentinel saw. Times on `time.monotonic` [s]; lateness [ms]."""

    t0_s: float  # when the sentinel started (monotonic s)
    wall_s: float
    period_s: float
    policy: str  # "SCHED_FIFO" (the sentinel could not be delayed by the guest) or "SCHED_OTHER"
    cpu: int | None  # the CPU it was pinned to, None: any
    lateness_ms: np.ndarray  # every wake-up's lateness (up to MAX_WAKEUPS)
    starts_s: np.ndarray  # each stall's start (monotonic s)
    lengths_ms: np.ndarray  # each stall's length [ms] (its wake-up's lateness)
    threshold_ms: float = STALL_THRESHOLD_MS

    @property
    def n_stalls(self) -> int:
        return int(self.lengths_ms.size)

    def stalled_fraction(self) -> float:
        """Share of the wall time spent in stalls."""
        return float(self.lengths_ms.sum() / 1e3 / self.wall_s) if self.wall_s > 0 else 0.0

    def summary(self) -> dict[str, Any]:
        """The run summary's / benchmark's view: rates, shares and the longest stall."""
        w = summarize_ms(self.lateness_ms)
        return {
            "sentinel": {"policy": self.policy, "cpu": self.cpu, "period_ms": self.period_s * 1e3},
            "wall_s": round(self.wall_s, 3),
            "wakeups": w["n"],
            "lateness_ms": {k: w[k] for k in ("p50", "p99", "max")},
            "stall_threshold_ms": self.threshold_ms,
            "stalls": self.n_stalls,
            "stalls_per_s": round(self.n_stalls / self.wall_s, 3) if self.wall_s > 0 else 0.0,
            "stalled_fraction": round(self.stalled_fraction(), 5),
            "longest_stall_ms": round(float(self.lengths_ms.max()), 3) if self.n_stalls else 0.0,
        }


class Sentinel:
    """A daemon thread that sleeps `period_s` at a time and records each wake-up's lateness.

    `fifo_priority`: run the thread SCHED_FIFO (root / CAP_SYS_NICE; silently SCHED_OTHER if
    refused, reported in `Stalls.policy`). `cpu`: pin the thread to that CPU. It costs one short
    wake-up per period (500 Hz by default: under 1 % of a CPU). A stall shorter than the period
    is seen only if a wake-up falls due inside it, and then shortened by the part before it."""

    def __init__(
        self,
        period_s: float = 0.002,
        *,
        fifo_priority: int | None = 50,
        cpu: int | None = None,
        threshold_ms: float = STALL_THRESHOLD_MS,
        max_wakeups: int = MAX_WAKEUPS,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
    ):
        if not 0 < period_s <= 1.0:
            raise ValueError(f"period_s must be in (0, 1] s, got {period_s!r}")
        if threshold_ms <= 0:
            raise ValueError(f"threshold_ms must be > 0, got {threshold_ms!r}")
        self.period_s, self.cpu, self.threshold_ms = period_s, cpu, threshold_ms
        self._prio = fifo_priority
        self._cap = int(max_wakeups)
        self._clock, self._sleep = clock, sleep  # injectable: tests drive a simulated clock
        self._late = array.array("d")
        self._starts = array.array("d")
        self._lengths = array.array("d")
        self._policy = "SCHED_OTHER"
        self._stop = threading.Event()
        self._t0 = self._t1 = 0.0
        self._thread = threading.Thread(target=self._run, name="stall-sentinel", daemon=True)

    def start(self) -> Sentinel:
        self._t0 = self._clock()
        self._thread.start()
        return self

    def _run(self) -> None:
        if self.cpu is not None:
            try:
                os.sched_setaffinity(0, {self.cpu})  # the calling thread only (Linux)
            except OSError:
                self.cpu = None
        if self._prio is not None:
            try:
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(self._prio))
                self._policy = "SCHED_FIFO"
            except (OSError, AttributeError):
                pass
        per, thr, stop = self.period_s, self.threshold_ms, self._stop
        late, starts, lengths, cap = self._late, self._starts, self._lengths, self._cap
        clock, sleep = self._clock, self._sleep
        while not stop.is_set():
            t0 = clock()
            sleep(per)
            t1 = clock()
            lat = (t1 - t0 - per) * 1e3
            if len(late) < cap:
                late.append(lat)
            if lat > thr:
                starts.append(t0 + per)
                lengths.append(lat)

    def stop(self) -> Stalls:
        """Stop the thread (bounded wait) and return what it saw."""
        self._stop.set()
        self._thread.join(max(1.0, 10 * self.period_s))
        self._t1 = self._clock()
        return Stalls(
            t0_s=self._t0,
            wall_s=max(0.0, self._t1 - self._t0),
            period_s=self.period_s,
            policy=self._policy,
            cpu=self.cpu,
            lateness_ms=np.frombuffer(self._late, dtype=float).copy(),
            starts_s=np.frombuffer(self._starts, dtype=float).copy(),
            lengths_ms=np.frombuffer(self._lengths, dtype=float).copy(),
            threshold_ms=self.threshold_ms,
        )


def common_stalls(all_stalls: Sequence[Stalls]) -> tuple[np.ndarray, np.ndarray]:
    """(starts_s, lengths_ms) of the time every sentinel was stalled at once (the intersection of
    their stall intervals): time no CPU of the guest ran."""
    if not all_stalls:
        return np.zeros(0), np.zeros(0)
    iv = [(s.starts_s, s.starts_s + s.lengths_ms / 1e3) for s in all_stalls]
    a0, a1 = iv[0]
    for b0, b1 in iv[1:]:
        out0, out1 = [], []
        i = j = 0
        while i < a0.size and j < b0.size:
            lo, hi = max(a0[i], b0[j]), min(a1[i], b1[j])
            if lo < hi:
                out0.append(lo)
                out1.append(hi)
            if a1[i] < b1[j]:
                i += 1
            else:
                j += 1
        a0, a1 = np.asarray(out0, float), np.asarray(out1, float)
    return a0, (a1 - a0) * 1e3


def stall_model_p99_ms(
    starts_s: np.ndarray,
    lengths_ms: np.ndarray,
    span_s: tuple[float, float],
    work_ms: float,
    *,
    samples: int = 100_000,
    seed: int = 0,
) -> float:
    """p99 latency [ms] of an operation needing `work_ms` of running time that starts at a
    uniformly random instant of `span_s` outside a stall, delayed by every stall that begins
    before it is done (stalls sorted by start; seeded, so the same stalls give the same figure)."""
    if work_ms < 0:
        raise ValueError(f"work_ms must be >= 0, got {work_ms!r}")
    t_lo, t_hi = span_s
    if not t_hi > t_lo:
        return float(work_ms)
    order = np.argsort(starts_s)
    s0 = np.asarray(starts_s, float)[order]
    ln = np.asarray(lengths_ms, float)[order] / 1e3
    s1 = s0 + ln
    t = np.random.default_rng(seed).uniform(t_lo, t_hi, samples)
    if s0.size:
        prev = np.searchsorted(s0, t, side="right") - 1
        inside = (prev >= 0) & (t < s1[np.clip(prev, 0, None)])
        t = t[~inside]  # nothing starts while the CPUs are stalled
    if t.size == 0:
        return float(work_ms)
    done = t + work_ms / 1e3
    k = np.searchsorted(s0, t, side="right")  # the first stall that may begin during the work
    while True:
        live = k < s0.size
        if not live.any():
            break
        kk = np.clip(k, 0, max(s0.size - 1, 0))
        hit = live & (s0[kk] < done)
        if not hit.any():
            break
        done = np.where(hit, done + ln[kk], done)
        k = np.where(hit, k + 1, k)
    return float(np.percentile((done - t) * 1e3, 99))


def host_section(
    seen: Sequence[Stalls], work_ms: Mapping[str, float] | None = None, *, seed: int = 0
) -> dict[str, Any]:
    """The `host` figures of one sentinel per CPU: each sentinel's own, and the stalls of every CPU
    at once (`common_stalls`: time the guest did not run at all) with their count, rate, share of
    the watched time and longest. With every sentinel SCHED_FIFO (only then are the stalls the
    host's alone) also `stall_model_p99_ms`: for each named operation length of `work_ms` [ms], the
    p99 those stalls alone would give it at random instants (`stall_model_p99_ms`, module doc)."""
    if not seen:
        raise ValueError("host_section needs at least one sentinel's Stalls")
    starts, lengths = common_stalls(seen)
    span = (max(s.t0_s for s in seen), min(s.t0_s + s.wall_s for s in seen))  # all watching
    wall = max(0.0, span[1] - span[0])
    out: dict[str, Any] = {
        "sentinels": [s.summary() for s in seen],
        "wall_s": round(wall, 3),
        "stall_threshold_ms": seen[0].threshold_ms,
        "stalls": int(lengths.size),
        "stalls_per_s": round(lengths.size / wall, 3) if wall > 0 else 0.0,
        "stalled_fraction": round(float(lengths.sum() / 1e3 / wall), 5) if wall > 0 else 0.0,
        "longest_stall_ms": round(float(lengths.max()), 3) if lengths.size else 0.0,
    }
    if all(s.policy == "SCHED_FIFO" for s in seen):
        out["stall_model_p99_ms"] = {
            k: round(stall_model_p99_ms(starts, lengths, span, float(w), seed=seed), 3)
            for k, w in (work_ms or {}).items()
        }
    return out


MODEL_WORK_MS = {"0.5": 0.5, "30": 30.0}  # the link's and the replan's medians, rounded


def bench_host(
    seed: int = 0, n: int = 10_000, period_s: float = 0.001, cpus: Sequence[int] | None = None
) -> dict[str, object]:
    """`stepstone bench host`: one SCHED_FIFO sentinel pinned to each CPU for `n` wake-ups of
    `period_s`; lateness percentiles, stalls, and what they would do to 0.5 ms and 30 ms operations
    (`stall_model_p99_ms`; empty where SCHED_FIFO is not permitted)."""
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    cpu_list = sorted(os.sched_getaffinity(0)) if cpus is None else list(cpus)
    sentinels = [Sentinel(period_s, cpu=c) for c in cpu_list]
    for s in sentinels:
        s.start()
    time.sleep(n * period_s)
    seen = [s.stop() for s in sentinels]
    sec = host_section(seen, MODEL_WORK_MS, seed=seed)
    return bench_entry(
        np.concatenate([s.lateness_ms for s in seen]),
        period_ms=period_s * 1e3,
        cpus=cpu_list,
        policy=sorted({s.policy for s in seen}),
        stall_threshold_ms=STALL_THRESHOLD_MS,
        stalls_per_cpu=[s.n_stalls for s in seen],
        stalled_fraction_per_cpu=[round(s.stalled_fraction(), 5) for s in seen],
        all_cpus_stalled_fraction=sec["stalled_fraction"],
        all_cpus_stalls_per_s=sec["stalls_per_s"],
        longest_stall_ms=max(x["longest_stall_ms"] for x in sec["sentinels"]),
        stall_model_p99_ms=sec.get("stall_model_p99_ms", {}),
    )


__all__ = [
    "Sentinel",
    "Stalls",
    "bench_host",
    "common_stalls",
    "host_section",
    "stall_model_p99_ms",
    "STALL_THRESHOLD_MS",
]
