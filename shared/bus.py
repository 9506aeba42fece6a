"""The Zenoh side of the messages: sessions from config or flags, QoS per topic, newest-only mailboxes.

    cfg = bus_config_from_args(ns)                  # --zenoh-config / --connect / --listen / ...
    with open_session(cfg) as session:
        keys = keys_from_args(ns)
        steps_in = topic_mailbox(session, keys, "footsteps")      # Mailbox[FootstepArray]
        requests = topic_publisher(session, keys, "plan_request")  # Publisher[PlanRequest]
        requests.put(PlanRequest(...))
        msg, received_ns = steps_in.take()           # never blocks; (None, 0) when nothing new

Real-time rules (ARCHITECTURE.md): a publisher never blocks (congestion control DROP; in lockstep,
which has no deadline, its chain of awaited samples blocks instead: `topic_qos`), a subscriber callback only decodes and swaps one slot under a lock, and small urgent topics (footsteps,
plan requests, control) travel at a higher Zenoh priority than bulk depth frames, so a 180 kB frame
never delays a footstep array queued behind it.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import re
import socket
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any, Generic, TypeVar

import zenoh

from shared.codec import DecodeError, Message
from shared.keys import DEFAULT_ROBOT, TOPICS, Keys
from shared.messages import (
    Control,
    DepthFrame,
    FootstepArray,
    MapSummary,
    PlanRequest,
    Status,
    WorldState,
)

MODES = ("peer", "client", "router")
URGENT_TX_QUEUE_BATCHES = 16  # tx queue size of the REAL_TIME and INTERACTIVE_HIGH priorities
_ENDPOINT = re.compile(r"^[a-z][a-z0-9-]*/\S+$")  # <protocol>/<address>[?metadata][#config]

M = TypeVar("M", bound=Message)


class BusError(RuntimeError):
    """The Zenoh session could not be configured or opened; the message says which setting."""


# ---------------------------------------------------------------------------------------------
# Session configuration
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class BusConfig:
    """How a process joins the bus.

    Without `zenoh_config_file`: mode peer, multicast scouting off, Zenoh's defaults otherwise.
    With a file, the file is the base and only the settings given here override it (None = keep).
    """

    mode: str | None = None  # "peer" | "client" | "router"; None: peer, or the file's
    connect: tuple[str, ...] = ()  # endpoints to connect to, e.g. "tcp/192.0.2.10:7447"
    listen: tuple[str, ...] = ()  # endpoints to listen on, e.g. "tcp/127.0.0.1:7447"
    multicast_scouting: bool | None = None  # None: off, or the file's setting
    zenoh_config_file: str | None = None  # a Zenoh JSON5 config (deploy/zenoh/*.json5)

    def __post_init__(self) -> None:
        object.__setattr__(self, "connect", tuple(self.connect))
        object.__setattr__(self, "listen", tuple(self.listen))
        if self.mode is not None and self.mode not in MODES:
            raise BusError(f"mode {self.mode!r}: expected one of {', '.join(MODES)}")
        for what, eps in (("connect", self.connect), ("listen", self.listen)):
            for ep in eps:
                if not isinstance(ep, str) or not _ENDPOINT.match(ep):
                    raise BusError(
                        f"{what} endpoint {ep!r}: expected <protocol>/<address>, e.g. tcp/127.0.0.1:7447"
                    )

    @classmethod
    def loopback_listener(cls, port: int) -> BusConfig:
        """A peer listening on 127.0.0.1:`port` (no scouting)."""
        return cls(mode="peer", listen=loopback_endpoints(port))

    @classmethod
    def loopback_connector(cls, port: int) -> BusConfig:
        """A peer connecting to 127.0.0.1:`port`, itself listening on a free loopback port only
        (so gossip can link it directly to the other peers, and nothing binds outside loopback)."""
        return cls(mode="peer", connect=loopback_endpoints(port), listen=("tcp/127.0.0.1:0",))

    def to_zenoh_config(self) -> zenoh.Config:
        """The `zenoh.Config` these settings describe."""
        try:
            if self.zenoh_config_file is not None:
                cfg = zenoh.Config.from_file(self.zenoh_config_file)
            else:
                cfg = zenoh.Config()
        except (zenoh.ZError, OSError, ValueError) as e:
            raise BusError(f"zenoh config {self.zenoh_config_file}: {e}") from None
        no_file = self.zenoh_config_file is None
        try:
            if self.mode is not None or no_file:
                cfg.insert_json5("mode", json.dumps(self.mode or "peer"))
            if self.connect:
                cfg.insert_json5("connect/endpoints", json.dumps(list(self.connect)))
            if self.listen:
                cfg.insert_json5("listen/endpoints", json.dumps(list(self.listen)))
            if self.multicast_scouting is not None or no_file:
                cfg.insert_json5(
                    "scouting/multicast/enabled", json.dumps(bool(self.multicast_scouting))
                )
            if no_file:
                # Zenoh's 2-batch default lost back-to-back footstep arrays under load
                # (docs/architecture.md, "Measured defaults"); a file keeps its own setting
                for prio in ("real_time", "interactive_high"):
                    cfg.insert_json5(
                        f"transport/link/tx/queue/size/{prio}", str(URGENT_TX_QUEUE_BATCHES)
                    )
        except zenoh.ZError as e:
            raise BusError(f"zenoh config: {e}") from None
        return cfg

    def describe(self) -> str:
        """One line for logs: mode, endpoints, file."""
        parts = [f"mode={self.mode or ('(file)' if self.zenoh_config_file else 'peer')}"]
        if self.connect:
            parts.append("connect=" + ",".join(self.connect))
        if self.listen:
            parts.append("listen=" + ",".join(self.listen))
        if self.zenoh_config_file:
            parts.append(f"config={self.zenoh_config_file}")
        if self.multicast_scouting is None and self.zenoh_config_file:
            parts.append("multicast=(file)")
        else:
            parts.append(f"multicast={'on' if self.multicast_scouting else 'off'}")
        return " ".join(parts)


# Zenoh's async work on its "net" runtime instead of five thread pools: one thread wake-up fewer per
# received sample (measured: docs/architecture.md); a ZENOH_RUNTIME in the environment wins.
ZENOH_RUNTIME_DEFAULT = (
    "(rx: (handover: net), tx: (handover: net), acc: (handover: net), app: (handover: net))"
)


def open_session(cfg: BusConfig) -> zenoh.Session:
    """Open a Zenoh session (use it as a context manager); `BusError` if Zenoh refuses.

    The first session of a process fixes Zenoh's runtime threads: `ZENOH_RUNTIME_DEFAULT` unless
    the environment names its own `ZENOH_RUNTIME`."""
    os.environ.setdefault("ZENOH_RUNTIME", ZENOH_RUNTIME_DEFAULT)
    try:
        return zenoh.open(cfg.to_zenoh_config())
    except zenoh.ZError as e:
        raise BusError(f"cannot open a Zenoh session ({cfg.describe()}): {e}") from None


def add_bus_args(
    parser: argparse.ArgumentParser, *, mode_flag: str = "--zenoh-mode", keys: bool = True
) -> None:
    """Add the bus flags: --zenoh-config, --connect (repeatable), --listen (repeatable), the mode
    flag (`--zenoh-mode`, since `--mode` is realtime/lockstep in the CLI), --[no-]multicast-scouting,
    and with `keys` also --robot and --key-prefix."""
    g = parser.add_argument_group("bus (Zenoh)")
    g.add_argument(
        "--zenoh-config",
        metavar="FILE.json5",
        default=None,
        help="Zenoh JSON5 config file (deploy/zenoh/)",
    )
    g.add_argument(
        "--connect",
        metavar="ENDPOINT",
        action="append",
        default=[],
        help="endpoint to connect to, e.g. tcp/192.0.2.10:7447 (repeatable)",
    )
    g.add_argument(
        "--listen",
        metavar="ENDPOINT",
        action="append",
        default=[],
        help="endpoint to listen on, e.g. tcp/0.0.0.0:7447 (repeatable)",
    )
    g.add_argument(
        mode_flag,
        dest="zenoh_mode",
        choices=MODES,
        default=None,
        help="Zenoh mode (default peer, or the config file's)",
    )
    g.add_argument(
        "--multicast-scouting",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="Zenoh multicast scouting (default off)",
    )
    if keys:
        g.add_argument(
            "--robot", default=DEFAULT_ROBOT, help="robot name in the key prefix stepstone/<robot>"
        )
        g.add_argument("--key-prefix", default=None, help="full key prefix (overrides --robot)")


def bus_config_from_args(ns: argparse.Namespace) -> BusConfig:
    """The `BusConfig` the flags of `add_bus_args` describe (missing attributes = defaults)."""
    return BusConfig(
        mode=getattr(ns, "zenoh_mode", None),
        connect=tuple(getattr(ns, "connect", None) or ()),
        listen=tuple(getattr(ns, "listen", None) or ()),
        multicast_scouting=getattr(ns, "multicast_scouting", None),
        zenoh_config_file=getattr(ns, "zenoh_config", None),
    )


def keys_from_args(ns: argparse.Namespace) -> Keys:
    """`Keys` from --key-prefix, else from --robot (default stepstone/gazelle)."""
    prefix = getattr(ns, "key_prefix", None)
    if prefix:
        return Keys(prefix)
    return Keys.for_robot(getattr(ns, "robot", None) or DEFAULT_ROBOT)


def _ephemeral_low() -> int:
    """The lowest port the kernel gives outgoing connections (Linux; the usual default elsewhere)."""
    try:
        with open("/proc/sys/net/ipv4/ip_local_port_range") as fh:
            return int(fh.read().split()[0])
    except (OSError, ValueError, IndexError):
        return 32768


def free_tcp_port(host: str = "127.0.0.1") -> int:
    """A TCP port free on `host` right now, below the kernel's ephemeral range when possible.

    A port the OS hands out for binding (port 0) comes from the ephemeral range, where a peer's
    outgoing connection (Zenoh retries its connects while the listener is not up yet) can take it
    before the listener binds: `stepstone run` then failed with "Address already in use". Ports are
    tried at random below that range; another process could still take one, so callers bind soon."""
    lo = _ephemeral_low()
    start = max(1024, lo - 12000)
    if lo - start >= 1000:  # else the range starts too low to leave room below it
        for port in random.sample(range(start, lo), 64):
            with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
                try:
                    s.bind((host, port))
                except OSError:
                    continue
                return port
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def loopback_endpoints(port: int) -> tuple[str, ...]:
    """The Zenoh endpoints of `port` on this host's loopback: ("tcp/127.0.0.1:<port>",)."""
    if not 0 <= int(port) <= 65535:
        raise BusError(f"port {port}: outside 0..65535")
    return (f"tcp/127.0.0.1:{int(port)}",)


def wait_for_peers(session: zenoh.Session, n: int = 1, timeout_s: float = 10.0) -> bool:
    """Wait (bounded) until the session is linked to at least `n` peers or routers."""
    deadline = time.monotonic() + timeout_s
    while True:
        info = session.info
        if len(info.peers_zid()) + len(info.routers_zid()) >= n:
            return True
        if time.monotonic() >= deadline:
            return False
        time.sleep(0.01)


# ---------------------------------------------------------------------------------------------
# QoS per topic
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class QoS:
    """Zenoh publication QoS. `express` sends at once instead of batching."""

    priority: zenoh.Priority
    express: bool
    congestion_control: zenoh.CongestionControl = field(
        default_factory=lambda: zenoh.CongestionControl.DROP
    )


QOS_CONTROL = QoS(zenoh.Priority.REAL_TIME, express=True)  # stop / shutdown
QOS_URGENT = QoS(zenoh.Priority.INTERACTIVE_HIGH, express=True)  # footsteps, plan requests
QOS_STATE = QoS(zenoh.Priority.DATA_HIGH, express=True)  # world state, >= 60 Hz
QOS_INFO = QoS(zenoh.Priority.DATA, express=False)  # status / heartbeats
QOS_BULK = QoS(zenoh.Priority.DATA_LOW, express=False)  # depth frames, ~180 kB
QOS_RECORD = QoS(zenoh.Priority.BACKGROUND, express=False)  # map summaries for the recorder

TOPIC_QOS: dict[str, QoS] = {
    "world_state": QOS_STATE,
    "plan_request": QOS_URGENT,
    "depth_frame": QOS_BULK,
    "footsteps": QOS_URGENT,
    "map_summary": QOS_RECORD,
    "status": QOS_INFO,
    "control": QOS_CONTROL,
}
TOPIC_MESSAGE: dict[str, type[Message]] = {
    "world_state": WorldState,
    "plan_request": PlanRequest,
    "depth_frame": DepthFrame,
    "footsteps": FootstepArray,
    "map_summary": MapSummary,
    "status": Status,
    "control": Control,
}
if not set(TOPIC_QOS) == set(TOPICS) == set(TOPIC_MESSAGE):
    raise RuntimeError("shared.bus: TOPIC_QOS / TOPIC_MESSAGE out of step with shared.keys.TOPICS")

# lockstep's chain: each sample is awaited by the next process, so a dropped one is a different run
LOCKSTEP_CHAIN = ("world_state", "plan_request", "depth_frame", "footsteps")


def topic_qos(topic: str, *, lockstep: bool = False) -> QoS:
    """The QoS of `topic`: `TOPIC_QOS`, except that lockstep's chain blocks instead of dropping
    (lockstep has no deadline; a sample dropped under load cost a 15 s wait and a different run)."""
    qos = TOPIC_QOS[topic]
    if lockstep and topic in LOCKSTEP_CHAIN:
        return QoS(qos.priority, qos.express, zenoh.CongestionControl.BLOCK)
    return qos


# ---------------------------------------------------------------------------------------------
# Publisher and Mailbox
# ---------------------------------------------------------------------------------------------


class Publisher(Generic[M]):
    """A declared Zenoh publisher of one message class with fixed QoS.

    `put` encodes (an invalid message raises `EncodeError`: a bug at the sender) and never blocks
    unless its QoS is BLOCK (lockstep's chain, `topic_qos`); a transport error is counted (`errors`, `last_error`) instead of raised, so a control loop
    survives a dying peer.
    """

    def __init__(
        self, session: zenoh.Session, key_expr: str, msg_cls: type[M], qos: QoS = QOS_URGENT
    ):
        self.key_expr, self.msg_cls, self.qos = key_expr, msg_cls, qos
        self._pub = session.declare_publisher(
            key_expr,
            priority=qos.priority,
            express=qos.express,
            congestion_control=qos.congestion_control,
        )
        self.sent = 0
        self.bytes_sent = 0
        self.errors = 0
        self.last_error = ""

    def put(self, msg: M) -> int:
        """Encode and publish `msg`; the payload size in bytes (0 if the transport refused)."""
        if type(msg) is not self.msg_cls:
            raise TypeError(
                f"{self.key_expr}: expected {self.msg_cls.__name__}, got {type(msg).__name__}"
            )
        raw = msg.encode()
        return len(raw) if self.put_bytes(raw) else 0

    def put_bytes(self, raw: bytes) -> bool:
        """Publish an already encoded payload; False (and counted) on a transport error."""
        try:
            self._pub.put(raw)
        except zenoh.ZError as e:
            self.errors += 1
            self.last_error = str(e)
            return False
        self.sent += 1
        self.bytes_sent += len(raw)
        return True

    def matched(self) -> bool:
        """Whether a subscriber matching this key is known right now."""
        return bool(self._pub.matching_status.matching)

    def wait_matched(
        self, timeout_s: float | None, stop: Callable[[], object] | None = None
    ) -> bool:
        """Wait until a matching subscriber is known: True; False after `timeout_s` (None: no
        bound) or once `stop()` is true. A sample put before the match goes nowhere."""
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        while not self.matched():
            if (deadline is not None and time.monotonic() >= deadline) or (stop and stop()):
                return False
            time.sleep(0.005)
        return True

    def close(self) -> None:
        try:
            self._pub.undeclare()
        except zenoh.ZError:
            pass  # the session is already closed: nothing left to undeclare

    def __enter__(self) -> Publisher[M]:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


@dataclass(frozen=True)
class MailboxStats:
    received: int  # valid messages decoded
    taken: int  # messages handed out by take()
    dropped: int  # valid messages overwritten by a newer one before being taken
    decode_failures: int  # samples that were not a valid message of the class
    last_error: str  # reason of the last decode failure


class Mailbox(Generic[M]):
    """A subscriber that keeps only the newest valid message of one class.

    Zenoh's thread runs `_on_sample`: it stamps the arrival (`clock`, monotonic ns), decodes, and
    swaps one slot under a lock, never waiting on the reader. The reader calls `take()` (never
    blocks) or `wait(timeout_s)` (blocks the reader only). A payload that does not decode is
    counted and never replaces the newest valid message. `wake`, an event shared by several
    mailboxes, is also set on every valid message: one reader waits on it for any of them.
    """

    def __init__(
        self,
        session: zenoh.Session,
        key_expr: str,
        msg_cls: type[M],
        *,
        clock: Callable[[], int] = time.monotonic_ns,
        wake: threading.Event | None = None,
    ):
        self.key_expr, self.msg_cls, self._clock = key_expr, msg_cls, clock
        self._lock = threading.Lock()
        self._ready = threading.Event()
        self._wake = wake
        self._msg: M | None = None
        self._stamp_ns = 0
        self._received = self._taken = self._dropped = self._failures = 0
        self._last_error = ""
        self._sub = session.declare_subscriber(key_expr, self._on_sample)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        stamp = self._clock()
        if sample.kind != zenoh.SampleKind.PUT:
            return
        try:
            msg = self.msg_cls.decode(sample.payload.to_bytes())
        except DecodeError as e:
            self._fail(e.reason)
            return
        except Exception as e:  # never let an exception escape into Zenoh's thread
            self._fail(f"{type(e).__name__}: {e}")
            return
        with self._lock:
            if self._msg is not None:
                self._dropped += 1
            self._msg, self._stamp_ns = msg, stamp
            self._received += 1
            self._ready.set()
        if self._wake is not None:
            self._wake.set()

    def _fail(self, reason: str) -> None:
        with self._lock:
            self._failures += 1
            self._last_error = reason

    def take(self) -> tuple[M | None, int]:
        """(newest unread message, its receive stamp in monotonic ns), or (None, 0). Never blocks."""
        with self._lock:
            msg, stamp = self._msg, self._stamp_ns
            if msg is None:
                return None, 0
            self._msg, self._stamp_ns = None, 0
            self._taken += 1
            self._ready.clear()
        return msg, stamp

    def wait(self, timeout_s: float) -> bool:
        """Block the caller (not Zenoh) up to `timeout_s` until an unread message is there."""
        return self._ready.wait(timeout_s)

    @property
    def received(self) -> int:
        return self._received

    @property
    def dropped(self) -> int:
        return self._dropped

    @property
    def decode_failures(self) -> int:
        return self._failures

    @property
    def last_error(self) -> str:
        return self._last_error

    def stats(self) -> MailboxStats:
        with self._lock:
            return MailboxStats(
                self._received, self._taken, self._dropped, self._failures, self._last_error
            )

    def close(self) -> None:
        try:
            self._sub.undeclare()
        except zenoh.ZError:
            pass  # the session is already closed: nothing left to undeclare

    def __enter__(self) -> Mailbox[M]:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class StatusBoard:
    """The newest `Status` of every process (subscribes to P/status/*)."""

    def __init__(
        self, session: zenoh.Session, keys: Keys, *, clock: Callable[[], int] = time.monotonic_ns
    ):
        self._clock = clock
        self._lock = threading.Lock()
        self._changed = threading.Condition(self._lock)
        self._latest: dict[str, tuple[Status, int]] = {}
        self.decode_failures = 0
        self.last_error = ""
        self._sub = session.declare_subscriber(keys.status_all, self._on_sample)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        stamp = self._clock()
        try:
            msg = Status.decode(sample.payload.to_bytes())
        except Exception as e:  # DecodeError, or anything else: never into Zenoh's thread
            with self._lock:
                self.decode_failures += 1
                self.last_error = str(e)
            return
        with self._changed:
            self._latest[msg.process] = (msg, stamp)
            self._changed.notify_all()

    def latest(self) -> dict[str, tuple[Status, int]]:
        """{process: (newest Status, receive stamp ns)}."""
        with self._lock:
            return dict(self._latest)

    def wait_for(
        self,
        processes: Iterable[str],
        states: Iterable[str],
        timeout_s: float,
        stop: Callable[[], bool] | None = None,
        poll_s: float = 0.1,
    ) -> bool:
        """Wait (bounded) until every one of `processes` has reported one of `states`.

        `stop`, if given, is asked at least every `poll_s`: when it returns True the wait ends at
        once (False). A signal handler only sets a flag and the wait on the condition resumes
        after it, so this is how a process leaves a long wait on SIGTERM/SIGINT."""
        want, ok = set(processes), set(states)
        deadline = time.monotonic() + timeout_s
        with self._changed:
            while not all(p in self._latest and self._latest[p][0].state in ok for p in want):
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                if stop is not None:
                    self._changed.release()  # `stop` may take other locks (a mailbox's)
                    try:
                        if stop():
                            return False
                    finally:
                        self._changed.acquire()
                    left = min(left, poll_s)
                self._changed.wait(left)
        return True

    def close(self) -> None:
        try:
            self._sub.undeclare()
        except zenoh.ZError:
            pass  # the session is already closed: nothing left to undeclare


def topic_publisher(
    session: zenoh.Session,
    keys: Keys,
    topic: str,
    *,
    process: str | None = None,
    lockstep: bool = False,
) -> Publisher[Any]:
    """The publisher of a topic (one of `shared.keys.TOPICS`) with its message class and QoS
    (`topic_qos`: with `lockstep`, the chain's topics block instead of dropping).

    "status" needs `process` (it publishes on P/status/<process>)."""
    if topic == "status":
        if process is None:
            raise ValueError("the status topic needs the publishing process's name")
        key = keys.status_of(process)
    else:
        key = keys.topic(topic)
    return Publisher(session, key, TOPIC_MESSAGE[topic], topic_qos(topic, lockstep=lockstep))


def topic_mailbox(
    session: zenoh.Session, keys: Keys, topic: str, *, wake: threading.Event | None = None
) -> Mailbox[Any]:
    """A newest-only mailbox for a topic; for "status" use `StatusBoard` (one slot per process).

    `wake`: an event set on every valid message (shared by mailboxes a loop waits on together)."""
    if topic == "status":
        raise ValueError("use StatusBoard for the status topic: a single slot would mix processes")
    return Mailbox(session, keys.topic(topic), TOPIC_MESSAGE[topic], wake=wake)


# ---------------------------------------------------------------------------------------------
# `python -m shared.bus router|keys`
# ---------------------------------------------------------------------------------------------


def main(argv: list[str] | None = None) -> int:
    """`router`: run a Zenoh router from Python until SIGINT/SIGTERM (deploy/zenoh/router.json5);
    `keys`: print the key expression of every topic."""
    import signal
    import sys

    p = argparse.ArgumentParser(prog="python -m shared.bus", description=main.__doc__)
    p.add_argument("command", choices=["router", "keys"])
    p.add_argument(
        "--max-seconds", type=float, default=None, help="router: exit after this long [s]"
    )
    add_bus_args(p)
    ns = p.parse_args(argv)
    keys = keys_from_args(ns)
    if ns.command == "keys":
        for name, key in keys.table().items():
            print(f"{name:14s} {key}/<process>" if name == "status" else f"{name:14s} {key}")
        print(f"{'status_all':14s} {keys.status_all}")
        return 0
    cfg = bus_config_from_args(ns)
    if cfg.mode is None and cfg.zenoh_config_file is None:
        cfg = BusConfig(
            mode="router",
            connect=cfg.connect,
            listen=cfg.listen,
            multicast_scouting=cfg.multicast_scouting,
        )
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    try:
        session = open_session(cfg)
    except BusError as e:
        print(f"shared.bus: {e}", file=sys.stderr)
        return 2
    with session:
        print(f"shared.bus: router up ({cfg.describe()}), zid {session.zid()}", flush=True)
        stop.wait(ns.max_seconds)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
