"""What every stepstone process does around its own work (protocol: "All" processes).

    shell = ProcessShell(session, keys, "vision", interrupt_startup=True)  # Status "starting"
    try:                                             # until "ready", SIGTERM/SIGINT raise
        frames = topic_mailbox(session, keys, "depth_frame", wake=shell.wake)
        shell.watch("depth_frame", frames)           # bad payloads: counted, one log line
        ...                                          # compile, warm up, first render
        shell.set_state("ready")                     # from now on a signal sets `stop`
    except StartupInterrupted:
        shell.finish()
        return 0
    while not shell.stop.is_set():
        shell.wait(0.5)                              # any watched mailbox, a signal or a beat due
        ...
        shell.tick(detail="...")                     # heartbeat every 0.5 s, control, bad input
    shell.finish()                                   # Status "stopped"

A Control(command="shutdown") message, SIGTERM or SIGINT set `stop` (and `wake`, so a waiting loop
returns at once); the process then publishes Status("stopped") and exits 0. With
`interrupt_startup`, while the process is still starting (state "starting": compiling the planner,
the first render), SIGTERM/SIGINT raise `StartupInterrupted` in the main thread instead, so a long
start-up is left at once (the process catches it, publishes "stopped" and exits 0). A
Control(command="stop") is the motion process's (it finishes the step and stands,
motion_pc/node.py); vision and camera log it once and keep serving until a shutdown (a motion
process started again finds them ready). Progress and problems
go to stdout, one line each, prefixed "[<process>]" (the launcher passes such lines through).

`check_args` is the check every process makes of its flags, as a function the launcher
(`stepstone run`, `stepstone eval`) calls before it starts any process; the `--config` file's is
`deploy.config_check.check_config` (it imports the three processes' loaders).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import signal
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, TextIO

import zenoh

from shared.bus import (
    BusConfig,
    BusError,
    Mailbox,
    Publisher,
    bus_config_from_args,
    keys_from_args,
    open_session,
    topic_mailbox,
    topic_publisher,
)
from shared.config import ConfigError
from shared.keys import KeyExprError, Keys
from shared.messages import Status
from sim.catalog import load_course
from sim.course import Course

# The interpreter hands the GIL to a waiting thread after this long (CPython's default: 5 ms). A
# Zenoh callback that stamps a message's arrival waits for the GIL while the main thread computes
# (mapping, the 500 Hz tick), so with the default one message can be stamped up to 5 ms late and
# published up to 5 ms late: that is most of the realtime `link` tail on a loaded host.
GIL_SWITCH_INTERVAL_S = 0.0005


class StartupError(Exception):
    """Bad configuration or bus flags: the process prints this and exits 2."""


class StartupInterrupted(Exception):  # noqa: N818 - it is what happened, not a fault
    """SIGTERM/SIGINT while the process was still starting (`ProcessShell`): leave at once."""


def _positive(value: Any) -> bool:
    return isinstance(value, int | float) and math.isfinite(value) and value > 0


def check_args(ns: Any) -> str | None:
    """Why these flags would be refused (one line naming the flag), or None. The flags a process
    does not have are skipped, so every process and the launcher call this one function."""
    seed = getattr(ns, "seed", 0)
    if seed is not None and seed < 0:
        return f"--seed must be >= 0, got {seed}"
    draw = getattr(ns, "noise_draw", 0)
    if draw is not None and draw < 0:
        return f"--noise-draw must be >= 0, got {draw}"
    timeout = getattr(ns, "timeout", None)
    if timeout is not None and not _positive(timeout):
        return f"--timeout must be > 0 s, got {timeout}"
    wait = getattr(ns, "wait_peers", None)
    if wait is not None and not (math.isfinite(wait) and wait >= 0):
        return f"--wait-peers must be >= 0 s, got {wait}"
    for flag, attr in (("--log-rotate-mb", "log_rotate_mb"), ("--log-rotate-s", "log_rotate_s")):
        v = getattr(ns, attr, None)
        if v is not None and not _positive(v):
            return f"{flag} must be > 0, got {v}"
    keep = getattr(ns, "log_keep", None)
    if keep is not None and keep < 2:
        return f"--log-keep must be >= 2 (the first file and the newest), got {keep}"
    depth = getattr(ns, "log_depth", None)
    if depth is not None and depth < 0:
        return f"--log-depth must be >= 0, got {depth}"
    log = getattr(ns, "log", None)
    if log and Path(log).is_dir():
        return f"--log {log}: is a directory (give a file path, e.g. {Path(log) / 'run.mcap'})"
    summary = getattr(ns, "summary", None)
    if summary and Path(summary).is_dir():
        return f"--summary {summary}: is a directory (give a file path)"
    try:
        keys_from_args(ns)
    except (KeyExprError, ValueError) as e:
        flag = "--key-prefix" if getattr(ns, "key_prefix", None) else "--robot"
        return f"{flag}: {e}"
    return None


def write_json_file(path: str | Path, doc: Any) -> str | None:
    """Write `doc` as JSON to `path` in one step: a temporary file beside it, flushed to disk, then
    renamed over `path`. None when written; else why not (e.g. "[Errno 28] No space left on
    device"), with no partial or empty file left behind (an older file at `path` stays)."""
    p = Path(path)
    try:
        text = json.dumps(doc, indent=1) + "\n"
    except (TypeError, ValueError) as e:
        return f"cannot encode it as JSON: {e}"
    tmp = None
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=p.parent)
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, p)
        return None
    except OSError as e:
        if tmp is not None:
            try:
                os.unlink(tmp)
            except OSError:
                pass
        return str(e)


def start_process(
    ns: Any, load_config: Callable[[str | None], Any]
) -> tuple[Any, Course, Keys, zenoh.Session, BusConfig]:
    """Config (from --config via `load_config`), course, keys, an open Zenoh session and the bus config.

    Raises `StartupError` with a one-line reason for bad config or bus flags; a bad course raises
    `CourseError`, which deploy.cli turns into exit code 2."""
    sys.setswitchinterval(GIL_SWITCH_INTERVAL_S)
    why = check_args(ns)
    if why:
        raise StartupError(why)
    try:
        cfg = load_config(getattr(ns, "config", None))
        bus_cfg = bus_config_from_args(ns)
        keys = keys_from_args(ns)
    except (ConfigError, BusError, ValueError, OSError) as e:
        raise StartupError(f"bad configuration: {e}") from None
    course = load_course(ns.course, ns.seed)
    try:
        session = open_session(bus_cfg)
    except BusError as e:
        raise StartupError(str(e)) from None
    return cfg, course, keys, session, bus_cfg


class ProcessShell:
    """Stop flag, Status heartbeats, Control handling and bad-input logging of one process."""

    def __init__(
        self,
        session: zenoh.Session,
        keys: Keys,
        name: str,
        *,
        status_period_s: float = 0.5,
        bad_log_period_s: float = 1.0,
        clock: Callable[[], float] = time.monotonic,
        out: TextIO | None = None,
        install_signals: bool = True,
        interrupt_startup: bool = False,
    ):
        self.name = name
        self.stop = threading.Event()  # set: leave the main loop
        self.wake = threading.Event()  # set by watched mailboxes, the stop request and signals
        self.stop_reason = ""
        self._clock = clock
        self._out = out
        self._status_period_s = status_period_s
        self._bad_period_s = bad_log_period_s
        self._status = topic_publisher(session, keys, "status", process=name)
        self._control = topic_mailbox(session, keys, "control", wake=self.wake)
        self._state, self._detail, self._sim_time_s = "starting", "", None
        self._seq = 0
        self._next_beat = 0.0
        self._watched: list[tuple[str, Mailbox[Any]]] = []
        self._bad_seen: dict[str, int] = {}
        self._bad_unlogged: dict[str, tuple[int, str]] = {}
        self._next_bad_log = 0.0
        self.bad_inputs = 0  # malformed messages of every kind, decode failures included
        # until a state other than "starting": a signal raises StartupInterrupted (module doc)
        self._interrupt_startup = self._starting = interrupt_startup
        self._interrupt_lost = False  # a StartupInterrupted swallowed by a native callback
        self._stops_seen = 0
        self.watch("control", self._control)
        if install_signals:
            for sig in (signal.SIGTERM, signal.SIGINT):
                signal.signal(sig, self._on_signal)
            if interrupt_startup:
                self._unraisable = sys.unraisablehook
                sys.unraisablehook = self._on_unraisable
        self.set_state("starting")

    # ---- stopping --------------------------------------------------------------------------
    def _on_signal(self, signum: int, _frame: object) -> None:
        self.request_stop(signal.Signals(signum).name)
        if self._starting:
            self._starting = False  # once: a second signal while leaving only sets `stop`
            raise StartupInterrupted(self.stop_reason)

    def _on_unraisable(self, unraisable: Any) -> None:
        # a signal's StartupInterrupted raised inside a native callback (numba's object cache,
        # called through ctypes) is swallowed there: the stop is already requested, and
        # `set_state` ends the start-up with it; nothing to print
        if isinstance(unraisable.exc_value, StartupInterrupted):
            self._interrupt_lost = True
            return
        self._unraisable(unraisable)

    @contextlib.contextmanager
    def uninterrupted(self) -> Iterator[None]:
        """A start-up step a signal must not cut short: bus declarations start native threads, and
        StartupInterrupted raised into `Thread.start` leaves one half-started (a traceback at exit).
        A signal inside only sets `stop`; StartupInterrupted is raised once the step is done."""
        starting, self._starting = self._starting, False
        try:
            yield
        finally:
            self._starting = starting
        if starting and self.stop.is_set():
            self._starting = self._interrupt_lost = False
            raise StartupInterrupted(self.stop_reason)

    def request_stop(self, reason: str) -> None:
        if not self.stop.is_set():
            self.stop_reason = reason
        self.stop.set()
        self.wake.set()

    # ---- output ------------------------------------------------------------------------------
    def log(self, text: str) -> None:
        """One line on stdout, prefixed with the process name."""
        out = self._out or sys.stdout
        try:
            out.write(f"[{self.name}] {text}\n")
            out.flush()
        except (OSError, ValueError):  # stdout closed (the launcher went away): keep running
            pass

    # ---- status ------------------------------------------------------------------------------
    def set_state(
        self, state: str, detail: str | None = None, sim_time_s: float | None = None
    ) -> None:
        """Publish a Status now (and keep repeating it every `status_period_s` in `tick`). Any
        state but "starting" ends the start-up (signals only set `stop` from then on); a stop
        requested while starting whose StartupInterrupted was lost (`_on_unraisable`) is raised
        here instead."""
        if self._interrupt_lost and state not in ("starting", "stopped"):
            self._interrupt_lost = self._interrupt_startup = self._starting = False
            raise StartupInterrupted(self.stop_reason)
        self._starting = self._interrupt_startup and state == "starting"
        self._state = state
        if detail is not None:
            self._detail = detail[:256]
        if sim_time_s is not None:
            self._sim_time_s = sim_time_s
        self._beat()

    def _beat(self) -> None:
        # a signal while starting raises StartupInterrupted wherever the main thread is; inside
        # Zenoh's put (native) it escaped the start-up `try` from the very first beat, in
        # `__init__`: here it only sets `stop`, and the start-up ends at the next step that can
        # raise (the end of an `uninterrupted()` step, or `set_state`)
        starting, self._starting = self._starting, False
        try:
            self._put_status()
        finally:
            self._starting = starting
            if starting and self.stop.is_set():
                self._interrupt_lost = True

    def _put_status(self) -> None:
        self._seq += 1
        self._status.put(
            Status(
                seq=self._seq,
                stamp_ns=time.monotonic_ns(),
                sim_time_s=self._sim_time_s,
                process=self.name,
                state=self._state,
                pid=os.getpid(),
                detail=self._detail,
            )
        )
        self._next_beat = self._clock() + self._status_period_s

    # ---- the loop ----------------------------------------------------------------------------
    def watch(self, label: str, mailbox: Mailbox[Any]) -> None:
        """Count and log the payloads `mailbox` could not decode."""
        self._watched.append((label, mailbox))
        self._bad_seen[label] = 0

    def bad_input(self, label: str, reason: str) -> None:
        """A message that decoded but could not be used: counted, logged (rate-limited)."""
        self.bad_inputs += 1
        n, _ = self._bad_unlogged.get(label, (0, ""))
        self._bad_unlogged[label] = (n + 1, reason)

    def wait(self, timeout_s: float) -> None:
        """Block until a watched mailbox has news, a stop is requested, a heartbeat is due or
        `timeout_s` passed; then clear the wake event (take from the mailboxes after this)."""
        left = min(timeout_s, max(self._next_beat - self._clock(), 0.0))
        if left > 0:
            self.wake.wait(left)
        self.wake.clear()
        if self.stop.is_set():
            self.wake.set()  # stay awake: every later wait returns at once

    def tick(
        self, detail: str | None = None, sim_time_s: float | None = None, state: str | None = None
    ) -> None:
        """Control messages, bad-input bookkeeping, and the heartbeat when it is due."""
        msg, _ = self._control.take()
        if msg is not None and msg.command == "shutdown":
            self.request_stop(f"control shutdown from {msg.sender}")
        elif msg is not None and msg.command == "stop":
            self._stops_seen += 1
            if self._stops_seen == 1 or self._stops_seen % 50 == 0:
                self.log(
                    f"control stop from {msg.sender}: the motion process stops the robot; "
                    f"{self.name} keeps running until a shutdown ({self._stops_seen} stop(s) seen)"
                )
        for label, box in self._watched:
            n = box.decode_failures
            new = n - self._bad_seen[label]
            if new > 0:
                self._bad_seen[label] = n
                self.bad_inputs += new
                k, _ = self._bad_unlogged.get(label, (0, ""))
                self._bad_unlogged[label] = (k + new, box.last_error)
        now = self._clock()
        if self._bad_unlogged and now >= self._next_bad_log:
            for label, (k, reason) in self._bad_unlogged.items():
                self.log(
                    f"ignored {k} bad {label} message(s) ({self.bad_inputs} in all): {reason[:160]}"
                )
            self._bad_unlogged.clear()
            self._next_bad_log = now + self._bad_period_s
        if detail is not None:
            self._detail = detail[:256]
        if sim_time_s is not None:
            self._sim_time_s = sim_time_s
        if state is not None and state != self._state:
            self.set_state(state)
        elif now >= self._next_beat:
            self._beat()

    def await_subscriber(self, pub: Publisher[Any], who: str) -> None:
        """Start-up: stay "starting" until `pub` has a subscriber (`who` reads it), with the
        heartbeat going. Lockstep's first samples are awaited downstream, and one put before the
        match goes nowhere (a 15 s wait and a different run). StartupInterrupted on a stop."""
        if pub.matched():
            return
        self.log(f"waiting for {who} to subscribe to {pub.key_expr}")
        self.set_state("starting", detail=f"waiting for {who}")
        while True:
            self.tick()  # control (a shutdown) and the heartbeat
            if self.stop.is_set():
                self._starting = False
                raise StartupInterrupted(self.stop_reason)
            if pub.wait_matched(self._status_period_s, stop=self.stop.is_set):
                return

    def finish(self) -> None:
        """Publish Status("stopped") and give it a moment on the wire."""
        self.tick()
        self.set_state("stopped", detail=self.stop_reason or self._detail)
        time.sleep(0.05)
        self._status.close()
        self._control.close()


class RateLimiter:
    """True at most once per `period_s` (progress lines)."""

    def __init__(self, period_s: float, clock: Callable[[], float] = time.monotonic):
        self.period_s, self._clock = period_s, clock
        self._next = clock() + period_s

    def due(self) -> bool:
        now = self._clock()
        if now < self._next:
            return False
        self._next = now + self.period_s
        return True


class TolerantStream:
    """stdout/stderr that never raise: the launcher may be gone (its pipe closed, SIGKILL) while
    this process still has a summary and a log to finish. Lines that cannot be written are lost."""

    def __init__(self, inner):
        self._inner = inner
        self.broken = False

    def write(self, text: str) -> int:
        if not self.broken:
            try:
                return self._inner.write(text)
            except (OSError, ValueError):
                self.broken = True
        return len(text)

    def flush(self) -> None:
        if not self.broken:
            try:
                self._inner.flush()
            except (OSError, ValueError):
                self.broken = True

    def __getattr__(self, name: str):
        return getattr(self._inner, name)


def write_summary_or_stderr(path: str, summary: dict, who: str) -> bool:
    """The summary to `path` (atomically: never a partial or empty file); if that fails (a full
    disk), one message from `who` naming the path and why, then the summary JSON on one line, on
    stderr. True if written."""
    why = write_json_file(path, summary)
    if why is None:
        return True
    print(
        f"{who}: cannot write the summary to {path}: {why}; the summary JSON follows on stderr",
        file=sys.stderr,
        flush=True,
    )
    try:
        print(json.dumps(summary), file=sys.stderr, flush=True)
    except (TypeError, ValueError) as e:
        print(f"{who}: the summary cannot be encoded either: {e}", file=sys.stderr)
    return False
