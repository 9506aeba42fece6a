"""What every stepstone process does around its own work (protocol: "All" processes).

    shell = ProcessShell(session, keys, "vision")   # Status "starting"; SIGTERM/SIGINT handlers
    frames = topic_mailbox(session, keys, "depth_frame", wake=shell.wake)
    shell.watch("depth_frame", frames)               # bad payloads: counted, one log line
    shell.set_state("ready")
    while not shell.stop.is_set():
        shell.wait(0.5)                              # any watched mailbox, a signal or a beat due
        ...
        shell.tick(detail="...")                     # heartbeat every 0.5 s, control, bad input
    shell.finish()                                   # Status "stopped"

A Control(command="shutdown") message, SIGTERM or SIGINT set `stop` (and `wake`, so a waiting loop
returns at once); the process then publishes Status("stopped") and exits 0. Progress and problems
go to stdout, one line each, prefixed "[<process>]" (the launcher passes such lines through).
"""

from __future__ import annotations

import os
import signal
import sys
import threading
import time
from collections.abc import Callable
from typing import Any, TextIO

import zenoh

from shared.bus import (
    BusConfig,
    BusError,
    Mailbox,
    bus_config_from_args,
    keys_from_args,
    open_session,
    topic_mailbox,
    topic_publisher,
)
from shared.config import ConfigError
from shared.keys import Keys
from shared.messages import Status
from sim.course import Course, load_course

# The interpreter hands the GIL to a waiting thread after this long (CPython's default: 5 ms). A
# Zenoh callback that stamps a message's arrival waits for the GIL while the main thread computes
# (mapping, the 500 Hz tick), so with the default one message can be stamped up to 5 ms late and
# published up to 5 ms late: that is most of the realtime `link` tail on a loaded host.
GIL_SWITCH_INTERVAL_S = 0.0005


class StartupError(Exception):
    """Bad configuration or bus flags: the process prints this and exits 2."""


def start_process(
    ns: Any, load_config: Callable[[str | None], Any]
) -> tuple[Any, Course, Keys, zenoh.Session, BusConfig]:
    """Config (from --config via `load_config`), course, keys, an open Zenoh session and the bus config.

    Raises `StartupError` with a one-line reason for bad config or bus flags; a bad course raises
    `CourseError`, which shared.cli turns into exit code 2."""
    sys.setswitchinterval(GIL_SWITCH_INTERVAL_S)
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
        self.watch("control", self._control)
        if install_signals:
            for sig in (signal.SIGTERM, signal.SIGINT):
                signal.signal(sig, self._on_signal)
        self.set_state("starting")

    # ---- stopping --------------------------------------------------------------------------
    def _on_signal(self, signum: int, _frame: object) -> None:
        self.request_stop(signal.Signals(signum).name)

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
        """Publish a Status now (and keep repeating it every `status_period_s` in `tick`)."""
        self._state = state
        if detail is not None:
            self._detail = detail[:256]
        if sim_time_s is not None:
            self._sim_time_s = sim_time_s
        self._beat()

    def _beat(self) -> None:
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
