"""`ProcessShell`'s start-up interruption (shared/process.py): a signal while a process starts
leaves at once, except inside an `uninterrupted()` step (bus declarations, which start threads:
an exception raised into `Thread.start` left a half-started thread whose traceback a fresh-clone
`make test` caught at vision's exit). Real Zenoh session on loopback, real signals to this process."""

from __future__ import annotations

import os
import signal
import uuid

import pytest

from shared.bus import BusConfig, free_tcp_port, open_session
from shared.keys import Keys
from shared.process import ProcessShell, StartupInterrupted


@pytest.fixture
def shell():
    saved = {s: signal.getsignal(s) for s in (signal.SIGTERM, signal.SIGINT)}
    with open_session(BusConfig.loopback_listener(free_tcp_port())) as session:
        keys = Keys(prefix=f"stepstone/shell{uuid.uuid4().hex[:8]}")
        yield ProcessShell(session, keys, "vision", interrupt_startup=True)
    for s, h in saved.items():
        signal.signal(s, h)


def test_a_signal_while_starting_raises_at_once(shell) -> None:
    reached = False
    with pytest.raises(StartupInterrupted, match="SIGTERM"):
        os.kill(os.getpid(), signal.SIGTERM)
        signal.pthread_sigmask(signal.SIG_BLOCK, [])  # a C call: the handler has run by now
        reached = True
    assert not reached and shell.stop.is_set()


def test_a_signal_inside_an_uninterrupted_step_is_raised_once_it_is_done(shell) -> None:
    steps = []
    with pytest.raises(StartupInterrupted, match="SIGTERM"):
        with shell.uninterrupted():
            os.kill(os.getpid(), signal.SIGTERM)
            signal.pthread_sigmask(signal.SIG_BLOCK, [])
            steps.append("declared")  # the step runs to its end
        steps.append("after")  # never: the interruption is raised at the step's end
    assert steps == ["declared"] and shell.stop.is_set()
    os.kill(os.getpid(), signal.SIGTERM)  # once left, a second signal only sets `stop`
    signal.pthread_sigmask(signal.SIG_BLOCK, [])


def test_an_uninterrupted_step_without_a_signal_changes_nothing(shell) -> None:
    with shell.uninterrupted():
        pass
    assert not shell.stop.is_set()
    with pytest.raises(StartupInterrupted):  # still starting: signals raise again
        os.kill(os.getpid(), signal.SIGTERM)
        signal.pthread_sigmask(signal.SIG_BLOCK, [])
    shell.set_state("ready")
    os.kill(os.getpid(), signal.SIGINT)  # ready: only `stop`
    signal.pthread_sigmask(signal.SIG_BLOCK, [])
    assert shell.stop_reason == "SIGTERM" and shell.stop.is_set()
