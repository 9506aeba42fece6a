"""`python -m deploy.probe`: check a deployment's bus before the robot walks on it.

With the same bus flags as `stepstone motion|vision|camera` (--zenoh-config, --connect, --listen,
--zenoh-mode, --robot / --key-prefix):

    echo     answer pings (run it where one process will run, e.g. the Motion PC)
    ping     time round trips of 4-footstep FootstepArray payloads to an echo (the other host);
             prints JSON: sent, received, lost, rtt p50/p95/p99/max [ms]
    listen   print one JSON line per message received on the topics (default: all), decoded
             with the topic's message class ("ok": false and the reason if it does not decode)
    publish  publish test messages on a topic (footsteps: seeded 4-footstep arrays; status:
             Status of --process), then a fence Status on P/status/<process> at the same
             priority; prints JSON: linked, matched, sent

`publish` is how to check that an identity can (or cannot) drive the robot: with an ACL, its
footsteps must never reach a `listen` on the Motion PC while its fence does. Every wait is bounded.
Probe traffic uses P/probe/ping, P/probe/pong, P/probe/stop.
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time
from typing import Any

import numpy as np
import zenoh

from shared.bus import (
    QOS_URGENT,
    TOPIC_MESSAGE,
    BusError,
    Publisher,
    add_bus_args,
    bus_config_from_args,
    keys_from_args,
    open_session,
    wait_for_peers,
)
from shared.codec import decode_any
from shared.keys import TOPICS, Keys
from shared.link_bench import footstep_payload
from shared.messages import Status
from shared.stats import summarize_ms

PING_TIMEOUT_S = 1.0  # a ping without its echo after this long is lost


def probe_keys(keys: Keys) -> tuple[str, str, str]:
    """(ping, pong, stop) keys under the prefix."""
    p = keys.prefix
    return f"{p}/probe/ping", f"{p}/probe/pong", f"{p}/probe/stop"


def _declare(session: zenoh.Session, key: str) -> zenoh.Publisher:
    return session.declare_publisher(
        key,
        priority=QOS_URGENT.priority,
        express=QOS_URGENT.express,
        congestion_control=QOS_URGENT.congestion_control,
    )


def _watch_stdin(stop: threading.Event) -> None:
    def run() -> None:
        try:
            while sys.stdin.readline():
                pass
        except (OSError, ValueError):
            pass
        stop.set()

    threading.Thread(target=run, daemon=True).start()


def run_echo(session: zenoh.Session, keys: Keys, max_seconds: float, stdin_eof: bool) -> int:
    """Republish every ping on the pong key until a stop message, stdin EOF or `max_seconds`."""
    ping_key, pong_key, stop_key = probe_keys(keys)
    stop = threading.Event()
    pong = _declare(session, pong_key)

    def on_ping(sample: zenoh.Sample) -> None:
        try:
            pong.put(sample.payload)
        except zenoh.ZError:
            stop.set()  # the session is closing

    subs = [
        session.declare_subscriber(ping_key, on_ping),
        session.declare_subscriber(stop_key, lambda _s: stop.set()),
    ]
    if stdin_eof:
        _watch_stdin(stop)
    print("ready", flush=True)
    stop.wait(max_seconds)
    for s in subs:
        s.undeclare()
    pong.undeclare()
    return 0


def run_ping(
    session: zenoh.Session, keys: Keys, n: int, link_timeout_s: float, seed: int, stop_echo: bool
) -> dict[str, Any]:
    """`n` round trips, one at a time; a ping unanswered for PING_TIMEOUT_S counts as lost."""
    ping_key, pong_key, stop_key = probe_keys(keys)
    rng = np.random.default_rng(seed)
    payloads = [footstep_payload(rng, i) for i in range(n)]
    got = threading.Event()
    state: dict[str, Any] = {"expected": b"", "stamp": 0}

    def on_pong(sample: zenoh.Sample) -> None:
        t = time.monotonic_ns()
        if sample.payload.to_bytes() == state["expected"]:
            state["stamp"] = t
            got.set()

    sub = session.declare_subscriber(pong_key, on_pong)
    ping = _declare(session, ping_key)
    linked = False
    deadline = time.monotonic() + link_timeout_s
    warm = footstep_payload(rng, n + 1)
    while time.monotonic() < deadline:  # the first echo proves both directions are routed
        got.clear()
        state["expected"] = warm
        ping.put(warm)
        if got.wait(0.2):
            linked = True
            break
    rtt_ms: list[float] = []
    lost = 0
    if linked:
        for p in payloads:
            got.clear()
            state["expected"] = p
            t0 = time.monotonic_ns()
            ping.put(p)
            if got.wait(PING_TIMEOUT_S):
                rtt_ms.append((state["stamp"] - t0) / 1e6)
            else:
                lost += 1
    if stop_echo:
        session.put(stop_key, b"stop")
        time.sleep(0.05)  # let the stop message leave before the session closes
    sub.undeclare()
    ping.undeclare()
    return {
        "linked": linked,
        "sent": n if linked else 0,
        "received": len(rtt_ms),
        "lost": lost,
        "rtt_ms": summarize_ms(rtt_ms),
        "payload_bytes": len(payloads[0]) if payloads else 0,
    }


def run_listen(
    session: zenoh.Session, keys: Keys, topics: list[str], max_seconds: float, stdin_eof: bool
) -> int:
    """Print one JSON line per received sample until stdin EOF or `max_seconds`."""
    lock = threading.Lock()

    def on_sample(sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        topic = keys.topic_of_key(key)
        line: dict[str, Any] = {"key": key, "topic": topic}
        try:
            msg = decode_any(sample.payload.to_bytes())
            expected = TOPIC_MESSAGE.get(topic or "")
            if expected is not None and type(msg) is not expected:
                raise ValueError(f"a {type(msg).__name__} on the {topic} key")
            line["ok"] = True
            line["type"] = type(msg).__name__
            line["seq"] = getattr(msg, "seq", None)
            if isinstance(msg, Status):
                line["process"] = msg.process
                line["detail"] = msg.detail
        except Exception as e:  # anything a stranger sends must be reported, never raised
            line["ok"] = False
            line["error"] = str(e)[:200]
        with lock:
            print(json.dumps(line), flush=True)

    subs = []
    for t in topics:
        key = keys.status_all if t == "status" else keys.topic(t)
        subs.append(session.declare_subscriber(key, on_sample))
    stop = threading.Event()
    if stdin_eof:
        _watch_stdin(stop)
    print("ready", flush=True)
    stop.wait(max_seconds)
    for s in subs:
        s.undeclare()
    return 0


def run_publish(
    session: zenoh.Session,
    keys: Keys,
    topic: str,
    process: str,
    first_seq: int,
    count: int,
    wait_s: float,
    seed: int,
    interval_s: float = 0.05,
) -> dict[str, Any]:
    """Publish `count` test messages on `topic` `interval_s` apart, then a fence Status (same
    priority, same link).

    The pause matters: the bus publishes with congestion control DROP, and Zenoh's queue for an
    urgent priority holds one batch, so back-to-back express puts on a loaded CPU are dropped
    silently at the sender (the real stack sends a footstep array every few hundred ms)."""
    linked = wait_for_peers(session, 1, wait_s)
    if topic == "footsteps":
        pub: Publisher[Any] = Publisher(session, keys.footsteps, TOPIC_MESSAGE["footsteps"])
    elif topic == "status":
        pub = Publisher(session, keys.status_of(process), Status)
    else:
        raise ValueError(f"publish: topic {topic!r} not supported (footsteps, status)")
    fence = Publisher(session, keys.status_of(process), Status, QOS_URGENT)
    matched = pub.wait_matched(wait_s if linked else 0.0)
    rng = np.random.default_rng(seed)
    sent = 0
    for i in range(count):
        seq = first_seq + i
        if topic == "footsteps":
            ok = pub.put_bytes(footstep_payload(rng, seq))
        else:
            ok = pub.put(_status(seq, process, "probe")) > 0
        sent += int(ok)
        time.sleep(interval_s)
    fence.put(_status(first_seq + count, process, "fence"))
    time.sleep(0.5)  # let the samples leave before the session closes
    pub.close()
    fence.close()
    return {"linked": linked, "matched": matched, "sent": sent, "topic": topic, "process": process}


def _status(seq: int, process: str, detail: str) -> Status:
    return Status(
        seq=seq,
        stamp_ns=time.monotonic_ns(),
        sim_time_s=None,
        process=process,
        state="running",
        pid=0,
        detail=detail,
    )


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m deploy.probe", description=__doc__.splitlines()[0])
    p.add_argument("command", choices=["echo", "ping", "listen", "publish"])
    p.add_argument("-n", type=int, default=200, help="ping: round trips")
    p.add_argument("--link-timeout", type=float, default=10.0, help="ping: wait for the echo [s]")
    p.add_argument("--stop-echo", action="store_true", help="ping: stop the echo when done")
    p.add_argument(
        "--max-seconds", type=float, default=300.0, help="echo/listen: exit after this long [s]"
    )
    p.add_argument(
        "--stdin-eof", action="store_true", help="echo/listen: also exit when stdin closes"
    )
    p.add_argument(
        "--topic",
        action="append",
        default=None,
        help="listen: topic to print (repeatable; default all); publish: footsteps or status",
    )
    p.add_argument("--process", default="probe", help="publish: process name of the fence status")
    p.add_argument("--first-seq", type=int, default=1, help="publish: seq of the first message")
    p.add_argument("--count", type=int, default=5, help="publish: messages to send")
    p.add_argument("--wait", type=float, default=5.0, help="publish: wait for a link/match [s]")
    p.add_argument("--interval", type=float, default=0.05, help="publish: between messages [s]")
    p.add_argument("--seed", type=int, default=0)
    add_bus_args(p)
    ns = p.parse_args(argv)
    zenoh.init_log_from_env_or("error")  # RUST_LOG=info shows Zenoh's own view of the links
    keys = keys_from_args(ns)
    try:
        session = open_session(bus_config_from_args(ns))
    except BusError as e:
        if ns.command in ("ping", "publish"):
            print(json.dumps({"linked": False, "error": str(e)}), flush=True)
        print(f"deploy.probe: {e}", file=sys.stderr)
        return 2
    with session:
        if ns.command == "echo":
            return run_echo(session, keys, ns.max_seconds, ns.stdin_eof)
        if ns.command == "listen":
            topics = ns.topic or list(TOPICS)
            bad = [t for t in topics if t not in TOPICS]
            if bad:
                print(f"deploy.probe: unknown topics {bad}; topics: {TOPICS}", file=sys.stderr)
                return 2
            return run_listen(session, keys, topics, ns.max_seconds, ns.stdin_eof)
        if ns.command == "ping":
            out = run_ping(session, keys, ns.n, ns.link_timeout, ns.seed, ns.stop_echo)
        else:
            topic = (ns.topic or ["footsteps"])[0]
            out = run_publish(
                session,
                keys,
                topic,
                ns.process,
                ns.first_seq,
                ns.count,
                ns.wait,
                ns.seed,
                ns.interval,
            )
        print(json.dumps(out), flush=True)
        return 0 if out["linked"] else 1


if __name__ == "__main__":
    sys.exit(main())
