"""`stepstone bench logging`: what logging costs the 500 Hz loop."""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from shared.run_logger import open_run_log
from shared.stats import summarize_ms

# ---------------------------------------------------------------------------------------------
# Benchmark: what logging costs the 500 Hz loop


def bench_logging_overhead(
    n: int = 2500,
    seed: int = 0,
    rate_hz: float = 500.0,
    body_solves: int = 40,
    block: int = 50,
    path: str | Path | None = None,
) -> dict[str, Any]:
    """What `log_tick` + `log_state` + `log_tf` cost a paced synthetic 500 Hz tick, recorder
    thread live.

    One paced run of 2 * `n` ticks of the same synthetic tick body (small numpy linear algebra of
    a 12-joint controller's size), alternating blocks of `block` ticks without and with the
    logging calls (`log_state` and `log_tf` of the torso and both soles decimated to 100 Hz) on a
    recorder writing a temporary file.
    Interleaving exposes both halves to the same machine noise. Reports p50/p99 of the calls
    themselves (`p50_ms`, `p99_ms`) and of the whole tick in both halves; `added_p50_ms` /
    `added_p99_ms` are the differences, which include the writer thread's GIL interference.
    """
    import tempfile

    rng = np.random.default_rng(seed)
    a = rng.standard_normal((12, 12))
    m = a @ a.T + 12 * np.eye(12)
    q, q_ref = rng.standard_normal(12), np.zeros(12)
    com, com_ref = np.array([0.0, 0.0, 0.8]), np.array([0.0, 0.0, 0.8])
    zmp, zmp_ref, cp, cp_ref = np.zeros(2), np.zeros(2), np.zeros(2), np.zeros(2)
    swing = np.zeros(3)
    # the estimator's frames, as motion_pc.log_relay passes them to log_tf
    p_torso, r_torso = np.array([0.0, 0.0, 0.75]), np.eye(3)
    p_sole, r_sole = np.array([[0.0, 0.1, 0.0], [0.0, -0.1, 0.0]]), np.stack([np.eye(3)] * 2)
    period = 1.0 / rate_hz

    def body(k: int) -> None:
        nonlocal q
        for _ in range(body_solves):
            q = np.linalg.solve(m, q + 0.01 * k % 1.0)
        q_ref[:] = 0.5 * q
        com[0] += 1e-4
        com_ref[0] = com[0] + 1e-3
        zmp[:] = com[:2]
        cp[:] = com[:2]
        swing[:] = com

    without, with_, calls = [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        p = Path(path) if path is not None else Path(tmp) / "bench.mcap"
        logger = open_run_log(p)
        t_next = time.perf_counter()
        for k in range(2 * n):
            t_next += period
            on = (k // block) % 2 == 1
            t0 = time.perf_counter_ns()
            body(k)
            t1 = time.perf_counter_ns()
            if on:
                st = k * period
                logger.log_tick(st, 2.0, (t1 - t0) / 1e6, 1.5, False, k)
                logger.log_state(
                    st,
                    com_ref=com_ref,
                    com=com,
                    zmp_ref=zmp_ref,
                    zmp=zmp,
                    cp_ref=cp_ref,
                    cp=cp,
                    swing_ref=swing,
                    phase="single_left",
                    q=q,
                    q_ref=q_ref,
                )
                logger.log_tf(st, p_torso, r_torso, feet_pos=p_sole, feet_rot=r_sole)
            t2 = time.perf_counter_ns()
            if on:
                with_.append((t2 - t0) / 1e6)
                calls.append((t2 - t1) / 1e6)
            else:
                without.append((t2 - t0) / 1e6)
            while True:  # sleep, then spin to the next tick
                rem = t_next - time.perf_counter()
                if rem <= 0:
                    break
                if rem > 3e-4:
                    time.sleep(rem - 2e-4)
        busy = logger.rec.writer_busy_ms()
        st = logger.close()
        size = os.path.getsize(p)
    b, w, c = summarize_ms(without), summarize_ms(with_), summarize_ms(calls)
    return {
        "p50_ms": c["p50"],
        "p99_ms": c["p99"],
        "max_ms": c["max"],
        "n": c["n"],
        "tick_without_ms": b,
        "tick_with_ms": w,
        "added_p50_ms": round(w["p50"] - b["p50"], 4),
        "added_p99_ms": round(w["p99"] - b["p99"], 4),
        "writer_busy_ms": busy,
        "messages": st["written"],
        "dropped": st["dropped"],
        "file_bytes": size,
        "compression": st["compression"],
        "rate_hz": rate_hz,
        "block_ticks": block,
        "what": "log_tick + log_state + log_tf (100 Hz), paced 500 Hz tick; p50/p99 = the calls",
    }
