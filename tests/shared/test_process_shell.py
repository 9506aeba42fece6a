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


def test_a_signal_whose_interruption_a_native_callback_swallows_ends_the_start_up_later(
    shell, capsys
) -> None:
    """A fresh-clone `make test` sent SIGTERM while vision's numba start-up was inside llvmlite's
    object-cache callback (ctypes): the StartupInterrupted raised there was printed as an ignored
    exception, with a traceback, and the start-up went on. Now nothing is printed, and leaving
    "starting" raises it."""
    import ctypes

    @ctypes.CFUNCTYPE(None)
    def native_callback() -> None:
        os.kill(os.getpid(), signal.SIGTERM)
        signal.pthread_sigmask(signal.SIG_BLOCK, [])  # the handler runs here, inside the callback

    native_callback()  # returns: ctypes swallowed the StartupInterrupted
    assert shell.stop.is_set() and "Traceback" not in capsys.readouterr().err
    with pytest.raises(StartupInterrupted, match="SIGTERM"):
        shell.set_state("ready")
    shell.set_state("ready")  # raised once


def test_a_signal_during_a_status_beat_ends_the_start_up_at_the_next_step(shell) -> None:
    """The handler runs inside the status put (Zenoh's native call): the put is not cut short and
    nothing is raised there; the start-up ends at the end of the next `uninterrupted()` step, and
    the process can still publish "stopped" (what happened when SIGTERM came as vision said
    "starting": a traceback, exit 1)."""
    put = shell._status.put

    def put_with_a_signal(msg):
        os.kill(os.getpid(), signal.SIGTERM)
        signal.pthread_sigmask(signal.SIG_BLOCK, [])  # a C call: the handler has run by now
        return put(msg)

    shell._status.put = put_with_a_signal
    shell.set_state("starting")  # no StartupInterrupted out of the beat
    shell._status.put = put
    assert shell.stop.is_set()
    steps = []
    with pytest.raises(StartupInterrupted, match="SIGTERM"):
        with shell.uninterrupted():
            steps.append("declared")
    assert steps == ["declared"]
    shell.finish()  # "stopped" is published, nothing raised


def test_a_signal_during_a_status_beat_is_raised_by_the_next_state(shell) -> None:
    put = shell._status.put

    def put_with_a_signal(msg):
        os.kill(os.getpid(), signal.SIGTERM)
        signal.pthread_sigmask(signal.SIG_BLOCK, [])
        return put(msg)

    shell._status.put = put_with_a_signal
    shell.set_state("starting")
    shell._status.put = put
    with pytest.raises(StartupInterrupted, match="SIGTERM"):
        shell.set_state("ready")  # a start-up without an uninterrupted step ends here
