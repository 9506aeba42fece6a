"""deploy/realtime.py and deploy/pin.sh on real processes: affinity, SCHED_FIFO, mlockall.

Pinning is checked in this process (and undone); SCHED_FIFO and mlockall run in child processes
so the test runner never becomes real-time. "Not permitted" is real too: the child drops
CAP_SYS_NICE and CAP_IPC_LOCK from its capability bounding set (when root) and lowers
RLIMIT_RTPRIO to 0 and RLIMIT_MEMLOCK to 64 KiB before it starts, as an unprivileged service would.
"""

from __future__ import annotations

import ctypes
import json
import os
import resource
import subprocess
import sys
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from deploy.realtime import apply_realtime, current_realtime, pin_to_core, set_fifo

ROOT = Path(__file__).resolve().parents[2]
PIN = ROOT / "deploy" / "pin.sh"
CORE = max(os.sched_getaffinity(0))  # a CPU this process may use
CAP_IPC_LOCK, CAP_SYS_NICE, PR_CAPBSET_DROP = 14, 23, 24

CHILD = r"""
import json, os, sys, threading
from deploy.realtime import apply_realtime, current_realtime
core, prio = int(sys.argv[1]), int(sys.argv[2])
before = threading.Event(); release = threading.Event(); seen = {}
def early():
    seen["early_tid"] = threading.get_native_id(); before.set(); release.wait(10)
t0 = threading.Thread(target=early); t0.start(); before.wait(10)
warnings = apply_realtime(core, prio)
def late():
    seen["late_policy"] = os.sched_getscheduler(0)
    seen["late_affinity"] = sorted(os.sched_getaffinity(0))
t1 = threading.Thread(target=late); t1.start(); t1.join()
seen["early_affinity"] = sorted(os.sched_getaffinity(seen["early_tid"]))
release.set(); t0.join()
print(json.dumps({"warnings": warnings, "state": current_realtime(), **seen}))
"""


def _unprivileged() -> None:
    """preexec_fn: what an unprivileged service has (works as root and as a normal user)."""
    libc = ctypes.CDLL(None, use_errno=True)
    if os.geteuid() == 0:
        for cap in (CAP_SYS_NICE, CAP_IPC_LOCK):
            libc.prctl(PR_CAPBSET_DROP, cap, 0, 0, 0)
    resource.setrlimit(resource.RLIMIT_RTPRIO, (0, 0))
    resource.setrlimit(resource.RLIMIT_MEMLOCK, (64 * 1024, 64 * 1024))


def _child(prio: int, *, unprivileged: bool) -> dict[str, Any]:
    r = subprocess.run(
        [sys.executable, "-c", CHILD, str(CORE), str(prio)],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=ROOT,
        preexec_fn=_unprivileged if unprivileged else None,
    )
    assert r.returncode == 0, r.stderr  # never raises for lack of permission
    return json.loads(r.stdout.strip().splitlines()[-1])


@pytest.fixture
def restore_affinity() -> Iterator[None]:
    saved = os.sched_getaffinity(0)
    yield
    for tid in os.listdir("/proc/self/task"):
        try:
            os.sched_setaffinity(int(tid), saved)
        except OSError:
            pass


def test_pinning_sets_the_affinity_of_every_thread(restore_affinity) -> None:
    started, release = threading.Event(), threading.Event()
    tid: list[int] = []

    def worker() -> None:
        tid.append(threading.get_native_id())
        started.set()
        release.wait(10)

    t = threading.Thread(target=worker)
    t.start()
    started.wait(10)
    try:
        assert apply_realtime(CORE, None) == []
        assert os.sched_getaffinity(0) == {CORE}
        assert os.sched_getaffinity(tid[0]) == {CORE}  # a thread that existed before
        assert current_realtime()["affinity"] == [CORE]
        assert current_realtime()["policy"] == "SCHED_OTHER"  # nothing else was asked for
    finally:
        release.set()
        t.join()


def test_a_core_this_process_may_not_use_is_a_warning(restore_affinity) -> None:
    before = os.sched_getaffinity(0)
    bad = (os.cpu_count() or 1) + 64
    warnings = apply_realtime(bad, None)
    assert len(warnings) == 1 and f"core {bad}" in warnings[0] and "not pinned" in warnings[0]
    assert os.sched_getaffinity(0) == before


def test_impossible_arguments_raise() -> None:
    for prio in (0, 100, -5):
        with pytest.raises(ValueError):
            set_fifo(prio)
    with pytest.raises(ValueError):
        pin_to_core(-1)


@pytest.mark.skipif(os.geteuid() != 0, reason="SCHED_FIFO and mlockall need root here")
def test_fifo_reset_on_fork_and_locked_memory_where_permitted() -> None:
    out = _child(10, unprivileged=False)
    assert out["warnings"] == []
    st = out["state"]
    assert st["policy"] == "SCHED_FIFO" and st["priority"] == 10 and st["reset_on_fork"]
    assert st["locked_kb"] > 0
    assert st["affinity"] == [CORE] and out["early_affinity"] == [CORE]
    assert out["late_affinity"] == [CORE]  # inherited by a thread started afterwards ...
    assert out["late_policy"] == os.SCHED_OTHER  # ... but not the FIFO policy (reset-on-fork)


def test_not_permitted_gives_warnings_and_the_process_carries_on() -> None:
    out = _child(10, unprivileged=True)
    assert len(out["warnings"]) == 2, out["warnings"]
    fifo, mlock = out["warnings"]
    assert "SCHED_FIFO priority 10 not permitted" in fifo and "LimitRTPRIO" in fifo
    assert "mlockall not permitted" in mlock and "LimitMEMLOCK" in mlock
    st = out["state"]
    assert st["policy"] == "SCHED_OTHER" and st["locked_kb"] == 0
    assert st["affinity"] == [CORE]  # pinning needs no privilege and still happened


PROBE = (
    "import os, json; print(json.dumps([sorted(os.sched_getaffinity(0)), "
    "os.sched_getscheduler(0), os.sched_getparam(0).sched_priority]))"
)


def _pin(*args: str, unprivileged: bool = False) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        ["bash", str(PIN), *args],
        capture_output=True,
        text=True,
        timeout=60,
        preexec_fn=_unprivileged if unprivileged else None,
    )


@pytest.mark.skipif(os.geteuid() != 0, reason="SCHED_FIFO needs root here")
def test_pin_sh_pins_and_makes_the_command_fifo() -> None:
    r = _pin("--core", str(CORE), "--fifo", "10", "--", sys.executable, "-c", PROBE)
    assert r.returncode == 0 and "WARNING" not in r.stderr, r.stderr
    affinity, policy, prio = json.loads(r.stdout)
    assert affinity == [CORE] and prio == 10
    assert policy == os.SCHED_FIFO | os.SCHED_RESET_ON_FORK


def test_pin_sh_warns_and_still_runs_where_fifo_is_not_permitted() -> None:
    r = _pin(
        "--core", str(CORE), "--fifo", "10", "--", sys.executable, "-c", PROBE, unprivileged=True
    )
    assert r.returncode == 0, r.stderr
    assert "WARNING: SCHED_FIFO priority 10 not permitted" in r.stderr
    affinity, policy, prio = json.loads(r.stdout)
    assert affinity == [CORE] and policy == os.SCHED_OTHER and prio == 0


def test_pin_sh_passes_the_exit_code_through_and_refuses_bad_arguments() -> None:
    r = _pin("--core", str(CORE), "--", sys.executable, "-c", "raise SystemExit(3)")
    assert r.returncode == 3
    bad_core = (os.cpu_count() or 1) + 64
    r = _pin("--core", str(bad_core), "--", sys.executable, "-c", PROBE)
    assert r.returncode == 0 and "cannot pin" in r.stderr  # warned, ran unpinned
    assert json.loads(r.stdout)[0] == sorted(os.sched_getaffinity(0))
    for args in (["--fifo", "100", "--", "true"], ["--core", "x", "--", "true"], ["--fifo", "5"]):
        assert _pin(*args).returncode == 2
