"""`stepstone bench link`: one-way Zenoh transport of a footstep array between two OS processes.

The benchmark listens on a free loopback TCP port (no scouting), starts an echo peer
(`python -m shared.link_bench --echo --connect tcp/127.0.0.1:<port> --key-prefix <p>`) that
republishes every ping unchanged, and sends `n` pings, each a 4-footstep `FootstepArray` encoded
as the vision node would (seeded contents), one at a time. The round trip is timed on this
process's clock only (publish -> echo received), and one-way = RTT / 2 (INTERFACES.md §3 "link").
Both directions use the footstep topic's QoS (INTERACTIVE_HIGH, express, DROP). Every wait is
bounded: a lost ping counts in `lost`, the echo peer is shut down by a control message, stdin EOF
or, failing those, terminate/kill.
"""

from __future__ import annotations

import argparse
import json
import os
import select
import subprocess
import sys
import tempfile
import threading
import time
from typing import Any

import numpy as np
import zenoh

from robot.side import alternate_side
from shared.bus import (
    QOS_BULK,
    QOS_CONTROL,
    QOS_URGENT,
    BusConfig,
    add_bus_args,
    bus_config_from_args,
    free_tcp_port,
    keys_from_args,
    loopback_endpoints,
    open_session,
)
from shared.messages import DepthFrame, Footstep, FootstepArray, Intrinsics, Pose
from shared.stats import bench_entry

PING_TIMEOUT_S = 1.0  # a ping without echo after this long is lost
READY_TIMEOUT_S = 20.0  # echo process start-up (imports + session)
LINK_TIMEOUT_S = 10.0  # first echo after start-up
STOP_TIMEOUT_S = 5.0  # echo process exit after the shutdown message
WARMUP = 50  # pings sent and discarded before measuring


class LinkBenchError(RuntimeError):
    """The echo peer did not start or never answered; the message carries its stderr."""


def bench_keys(prefix: str) -> tuple[str, str, str]:
    """(ping, pong, control) keys of the benchmark under `prefix`."""
    return f"{prefix}/bench/link/ping", f"{prefix}/bench/link/pong", f"{prefix}/bench/link/control"


def bulk_key(prefix: str) -> str:
    """The key of the optional background load (depth-frame-sized payloads, bulk QoS)."""
    return f"{prefix}/bench/link/bulk"


def footstep_payload(rng: np.random.Generator, seq: int, n_steps: int = 4) -> bytes:
    """An encoded FootstepArray of `n_steps` footsteps with seeded, plausible contents."""
    steps = []
    x = float(rng.uniform(0.0, 2.0))
    for i in range(n_steps):
        x += float(rng.uniform(0.2, 0.35))
        side = alternate_side(i)
        y = (0.1 if side == "left" else -0.1) + float(rng.normal(0.0, 0.02))
        steps.append(
            Footstep(
                side=side,
                x=x,
                y=y,
                z=float(rng.uniform(-0.05, 0.05)),
                yaw=float(rng.normal(0.0, 0.05)),
            )
        )
    now = time.monotonic_ns()
    msg = FootstepArray(
        seq=seq,
        stamp_ns=now,
        sim_time_s=float(seq) * 0.5,
        request_seq=seq,
        request_stamp_ns=now,
        request_sim_time_s=float(seq) * 0.5,
        frame_seq=seq,
        request_to_publish_ns=int(rng.integers(1_000_000, 5_000_000)),
        planning_ns=int(rng.integers(1_000_000, 5_000_000)),
        mapping_ns=int(rng.integers(20_000_000, 70_000_000)),
        capture_to_map_ns=int(rng.integers(20_000_000, 90_000_000)),
        frame_age_ns=int(rng.integers(30_000_000, 120_000_000)),
        footsteps=tuple(steps),
        safety=tuple(float(v) for v in rng.uniform(0.0, 0.1, n_steps)),
        score=float(rng.uniform(0.0, 10.0)),
        samples=int(rng.integers(50, 500)),
        status="ok",
    )
    return msg.encode()


# ---------------------------------------------------------------------------------------------
# Echo peer
# ---------------------------------------------------------------------------------------------


def run_echo(cfg: BusConfig, prefix: str, max_seconds: float) -> int:
    """Republish every ping on the pong key until told to stop, stdin closes, or `max_seconds`."""
    ping_key, pong_key, ctl_key = bench_keys(prefix)
    stop = threading.Event()
    with open_session(cfg) as session:
        pong = session.declare_publisher(
            pong_key,
            priority=QOS_URGENT.priority,
            express=QOS_URGENT.express,
            congestion_control=QOS_URGENT.congestion_control,
        )

        def on_ping(sample: zenoh.Sample) -> None:
            try:
                pong.put(sample.payload)
            except zenoh.ZError:
                stop.set()  # session closing

        subs = [
            session.declare_subscriber(ping_key, on_ping),
            session.declare_subscriber(ctl_key, lambda _s: stop.set()),
            session.declare_subscriber(bulk_key(prefix), lambda _s: None),  # receive, drop
        ]

        def watch_stdin() -> None:
            try:
                while sys.stdin.read(1024):
                    pass
            except (OSError, ValueError):
                pass
            stop.set()  # the parent went away

        threading.Thread(target=watch_stdin, daemon=True).start()
        print("ready", flush=True)
        stop.wait(max_seconds)
        for s in subs:
            s.undeclare()
        pong.undeclare()
    return 0


# ---------------------------------------------------------------------------------------------
# Benchmark
# ---------------------------------------------------------------------------------------------


def wait_ready(proc: subprocess.Popen[str], timeout_s: float) -> bool:
    """Wait (bounded) for the echo peer's "ready" line on its stdout; False if it died or timed out."""
    assert proc.stdout is not None
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        ready, _, _ = select.select(
            [proc.stdout], [], [], max(0.0, min(0.2, deadline - time.monotonic()))
        )
        if ready:
            line = proc.stdout.readline()
            if line.strip() == "ready":
                return True
            if not line:  # EOF: the echo process died
                return False
        elif proc.poll() is not None:
            return False
    return False


def _stop_echo(proc: subprocess.Popen[str], ctl: zenoh.Publisher | None) -> None:
    if ctl is not None:
        try:
            ctl.put(b"shutdown")
        except zenoh.ZError:
            pass  # session already closed; stdin EOF below still stops the echo
    try:
        if proc.stdin is not None:
            proc.stdin.close()
    except OSError:
        pass
    try:
        proc.wait(STOP_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        proc.terminate()
        try:
            proc.wait(STOP_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(STOP_TIMEOUT_S)


def bench_link(
    n: int = 2000, seed: int = 0, *, bulk_hz: float = 0.0, timeout_s: float = 120.0
) -> dict[str, Any]:
    """Round trips of `n` 4-footstep FootstepArray payloads to an echo process over loopback TCP.

    With `bulk_hz` > 0 a thread also streams depth-frame-sized payloads (320 x 288 uint16 DepthFrame)
    to the echo peer at that rate with the depth topic's bulk QoS, to show the footstep topic's
    priority holds under load. Returns `bench_entry(one_way_ms)` plus what it ran on
    (INTERFACES.md §4 "link"). Raises `LinkBenchError` if the echo peer cannot start or never answers.
    """
    if n < 1:
        raise ValueError(f"n={n}: need at least one sample")
    rng = np.random.default_rng(seed)
    payloads = [footstep_payload(rng, i) for i in range(n + WARMUP)]
    prefix = f"stepstone/bench-{os.getpid()}-{time.monotonic_ns() % 1_000_000}"
    ping_key, pong_key, ctl_key = bench_keys(prefix)
    port = free_tcp_port()
    got = threading.Event()
    state: dict[str, Any] = {"expected": b"", "stamp": 0}

    def on_pong(sample: zenoh.Sample) -> None:
        t = time.monotonic_ns()
        if sample.payload.to_bytes() == state["expected"]:
            state["stamp"] = t
            got.set()

    rtt_ms: list[float] = []
    bulk_stop = threading.Event()
    bulk_sent = [0]
    bulk_raw = _depth_payload(rng) if bulk_hz > 0 else b""
    lost = 0
    deadline = time.monotonic() + timeout_s
    with (
        tempfile.TemporaryFile(mode="w+") as err,
        open_session(BusConfig.loopback_listener(port)) as session,
    ):
        ping = session.declare_publisher(
            ping_key,
            priority=QOS_URGENT.priority,
            express=QOS_URGENT.express,
            congestion_control=QOS_URGENT.congestion_control,
        )
        ctl = session.declare_publisher(ctl_key, priority=QOS_CONTROL.priority, express=True)
        sub = session.declare_subscriber(pong_key, on_pong)
        cmd = [
            sys.executable,
            "-m",
            "shared.link_bench",
            "--echo",
            "--key-prefix",
            prefix,
            "--max-seconds",
            str(timeout_s + 30.0),
        ]
        for ep in loopback_endpoints(port):
            cmd += ["--connect", ep]
        cmd += ["--listen", "tcp/127.0.0.1:0"]  # never bind outside loopback
        proc = subprocess.Popen(
            cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=err, text=True
        )
        try:
            if not wait_ready(proc, READY_TIMEOUT_S):
                raise LinkBenchError(f"echo peer did not start: {_tail(err)}")
            # Warm up: the first echo proves both directions are routed.
            warm_deadline = time.monotonic() + LINK_TIMEOUT_S
            linked = False
            i = 0
            while time.monotonic() < warm_deadline:
                got.clear()
                state["expected"] = payloads[i % WARMUP]
                ping.put(state["expected"])
                if got.wait(0.1):
                    linked = True
                    break
                i += 1
            if not linked:
                raise LinkBenchError(
                    f"echo peer never answered within {LINK_TIMEOUT_S} s: {_tail(err)}"
                )
            for p in payloads[:WARMUP]:
                got.clear()
                state["expected"] = p
                ping.put(p)
                got.wait(PING_TIMEOUT_S)
            if bulk_hz > 0:
                bulk = session.declare_publisher(
                    bulk_key(prefix),
                    priority=QOS_BULK.priority,
                    express=QOS_BULK.express,
                    congestion_control=QOS_BULK.congestion_control,
                )
                threading.Thread(
                    target=_stream,
                    args=(bulk, bulk_raw, bulk_hz, bulk_stop, bulk_sent),
                    daemon=True,
                ).start()
            for p in payloads[WARMUP:]:
                if time.monotonic() > deadline:
                    break
                got.clear()
                state["expected"] = p
                t0 = time.monotonic_ns()
                ping.put(p)
                if got.wait(PING_TIMEOUT_S):
                    rtt_ms.append((state["stamp"] - t0) / 1e6)
                else:
                    lost += 1
        finally:
            bulk_stop.set()
            _stop_echo(proc, ctl)
            sub.undeclare()
            ping.undeclare()
            ctl.undeclare()
    sizes = [len(p) for p in payloads[WARMUP:]]
    one_way = [r / 2.0 for r in rtt_ms]
    rtt = bench_entry(rtt_ms)
    return bench_entry(
        one_way,
        payload_bytes=int(np.median(sizes)),
        footsteps=4,
        transport=f"zenoh {_zenoh_version()} peer-to-peer, tcp loopback, 2 processes, "
        "INTERACTIVE_HIGH, express, congestion DROP",
        method="one-way = round trip / 2, timed on one clock",
        rtt_p50_ms=rtt["p50_ms"],
        rtt_p99_ms=rtt["p99_ms"],
        lost=lost,
        seed=seed,
        bulk_hz=bulk_hz,
        bulk_bytes=len(bulk_raw),
        bulk_sent=bulk_sent[0],
    )


def _depth_payload(rng: np.random.Generator) -> bytes:
    pose = Pose(pos=(0.0, 0.0, 0.8), quat=(1.0, 0.0, 0.0, 0.0))
    return DepthFrame(
        seq=0,
        stamp_ns=time.monotonic_ns(),
        sim_time_s=0.0,
        intrinsics=Intrinsics(fx=252.0, fy=252.0, cx=159.5, cy=143.5, width=320, height=288),
        camera=pose,
        base=pose,
        depth=rng.integers(300, 3000, (288, 320)).astype(np.uint16),
    ).encode()


def _stream(
    pub: zenoh.Publisher, raw: bytes, hz: float, stop: threading.Event, sent: list[int]
) -> None:
    period = 1.0 / hz
    next_t = time.monotonic()
    while not stop.is_set():
        try:
            pub.put(raw)
        except zenoh.ZError:
            return  # session closed
        sent[0] += 1
        next_t += period
        stop.wait(max(0.0, next_t - time.monotonic()))


def _tail(f: Any, limit: int = 2000) -> str:
    try:
        f.flush()
        f.seek(0)
        text = f.read()
    except (OSError, ValueError):
        return "(no stderr)"
    return text[-limit:].strip() or "(no stderr)"


def _zenoh_version() -> str:
    try:
        from importlib.metadata import version

        return version("eclipse-zenoh")
    except Exception:  # metadata missing in an odd install: the benchmark still runs
        return "?"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m shared.link_bench", description=__doc__.splitlines()[0]
    )
    p.add_argument("--echo", action="store_true", help="run as the echo peer")
    p.add_argument(
        "--max-seconds", type=float, default=300.0, help="echo peer: exit after this long [s]"
    )
    p.add_argument("-n", type=int, default=2000, help="round trips to time")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--bulk-hz", type=float, default=0.0, help="also stream depth frames at this rate"
    )
    add_bus_args(p)
    ns = p.parse_args(argv)
    if ns.echo:
        return run_echo(bus_config_from_args(ns), keys_from_args(ns).prefix, ns.max_seconds)
    print(json.dumps(bench_link(ns.n, ns.seed, bulk_hz=ns.bulk_hz), indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
