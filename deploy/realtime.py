"""Real-time settings for the motion process: pin to a core, SCHED_FIFO, locked memory.

    warnings = apply_realtime(core=1, fifo_priority=80)   # early, from the thread that runs the loop
    for w in warnings:
        log.warning(w)                                     # never raises for lack of permission

What each setting does, and what happens where it is not permitted:
- `core`: every thread of the process that exists now is pinned to that CPU
  (`os.sched_setaffinity` per thread of /proc/self/task); threads started later inherit it. A core
  outside the CPUs this process may use (cgroup cpuset, `taskset` of the parent) is a warning.
- `fifo_priority` (1..99): the *calling thread* becomes SCHED_FIFO at that priority, with
  SCHED_RESET_ON_FORK, so threads it starts afterwards (Zenoh's, a logger's) stay SCHED_OTHER and
  cannot starve the loop's core. Needs root, CAP_SYS_NICE, or RLIMIT_RTPRIO >= priority
  (systemd `LimitRTPRIO=`, shell `ulimit -r`); otherwise a warning and the thread stays SCHED_OTHER.
- `lock_memory` (default: when `fifo_priority` is given): `mlockall(MCL_CURRENT | MCL_FUTURE)`, so
  the loop never waits on a page fault. Needs root, CAP_IPC_LOCK, or a large enough
  RLIMIT_MEMLOCK (systemd `LimitMEMLOCK=infinity`); otherwise a warning.

Linux's RT throttling (/proc/sys/kernel/sched_rt_runtime_us, 950000 of 1000000 us by default) still
leaves 5 % of the core to other tasks, so a runaway FIFO loop cannot lock the machine up.
"""

from __future__ import annotations

import argparse
import ctypes
import ctypes.util
import errno
import logging
import os
from typing import Any

log = logging.getLogger("stepstone.realtime")

MCL_CURRENT = 1
MCL_FUTURE = 2


def _why(err: int) -> str:
    return f"{errno.errorcode.get(err, str(err))}: {os.strerror(err)}"


def _thread_ids() -> list[int]:
    try:
        return sorted(int(t) for t in os.listdir("/proc/self/task"))
    except OSError:
        return [0]  # no /proc: the calling thread only


def _libc() -> ctypes.CDLL | None:
    name = ctypes.util.find_library("c")
    try:
        return ctypes.CDLL(name or None, use_errno=True)
    except OSError:
        return None


def pin_to_core(core: int) -> list[str]:
    """Pin every current thread of this process to CPU `core`; warnings instead of errors."""
    if core < 0:
        raise ValueError(f"core {core}: must be >= 0")
    allowed = os.sched_getaffinity(0)
    if core not in allowed:
        return [
            f"core {core} is not among the CPUs this process may use {sorted(allowed)} "
            "(cgroup cpuset or the parent's affinity): not pinned"
        ]
    warnings = []
    failed = []
    for tid in _thread_ids():
        try:
            os.sched_setaffinity(tid, {core})
        except ProcessLookupError:
            continue  # the thread ended meanwhile
        except OSError as e:
            failed.append(f"{tid} ({_why(e.errno or 0)})")
    if failed:
        warnings.append(f"could not pin threads {', '.join(failed)} to core {core}")
    return warnings


def set_fifo(priority: int) -> list[str]:
    """SCHED_FIFO at `priority` with reset-on-fork for the calling thread; warnings if refused."""
    lo, hi = os.sched_get_priority_min(os.SCHED_FIFO), os.sched_get_priority_max(os.SCHED_FIFO)
    if not lo <= priority <= hi:
        raise ValueError(f"SCHED_FIFO priority {priority}: must be in {lo}..{hi}")
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO | os.SCHED_RESET_ON_FORK, os.sched_param(priority))
    except OSError as e:
        return [
            f"SCHED_FIFO priority {priority} not permitted ({_why(e.errno or 0)}): run as root, "
            f"grant CAP_SYS_NICE, or raise RLIMIT_RTPRIO to >= {priority} (systemd "
            f"LimitRTPRIO={priority}, shell `ulimit -r {priority}`); the loop runs SCHED_OTHER "
            "and will see more overruns"
        ]
    return []


def lock_memory() -> list[str]:
    """mlockall(MCL_CURRENT | MCL_FUTURE); warnings if refused."""
    libc = _libc()
    if libc is None or not hasattr(libc, "mlockall"):
        return ["mlockall is not available (no libc found): memory not locked"]
    if libc.mlockall(MCL_CURRENT | MCL_FUTURE) != 0:
        err = ctypes.get_errno()
        return [
            f"mlockall not permitted ({_why(err)}): run as root, grant CAP_IPC_LOCK, or raise "
            "RLIMIT_MEMLOCK (systemd LimitMEMLOCK=infinity, shell `ulimit -l unlimited`); "
            "page faults can stall the loop"
        ]
    return []


def unlock_memory() -> None:
    """munlockall(): undo `lock_memory` (errors ignored)."""
    libc = _libc()
    if libc is not None and hasattr(libc, "munlockall"):
        libc.munlockall()


def apply_realtime(
    core: int | None, fifo_priority: int | None, *, lock_memory_pages: bool | None = None
) -> list[str]:
    """Pin to `core`, SCHED_FIFO at `fifo_priority`, lock memory (see the module doc).

    None skips a setting; `lock_memory_pages` None means "when `fifo_priority` is given". Returns
    the warnings (also logged on "stepstone.realtime") for every setting that was not permitted;
    raises ValueError only for impossible arguments (negative core, priority outside 1..99).
    """
    warnings: list[str] = []
    if core is not None:
        warnings += pin_to_core(int(core))
    if fifo_priority is not None:
        warnings += set_fifo(int(fifo_priority))
    if lock_memory_pages is None:
        lock_memory_pages = fifo_priority is not None
    if lock_memory_pages:
        warnings += lock_memory()
    for w in warnings:
        log.warning(w)
    return warnings


def current_realtime() -> dict[str, Any]:
    """What this process and the calling thread run with, for logs and summaries."""
    policy = os.sched_getscheduler(0)
    names = {os.SCHED_OTHER: "SCHED_OTHER", os.SCHED_FIFO: "SCHED_FIFO", os.SCHED_RR: "SCHED_RR"}
    base = policy & ~os.SCHED_RESET_ON_FORK
    locked_kb = 0
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmLck:"):
                    locked_kb = int(line.split()[1])
    except (OSError, ValueError, IndexError):
        pass
    return {
        "affinity": sorted(os.sched_getaffinity(0)),
        "policy": names.get(base, str(base)),
        "reset_on_fork": bool(policy & os.SCHED_RESET_ON_FORK),
        "priority": os.sched_getparam(0).sched_priority,
        "locked_kb": locked_kb,
    }


def apply_realtime_flags(ns: argparse.Namespace) -> dict:
    """`stepstone motion --core --fifo --no-mlock` for the calling thread (the loop's).

    Every setting that is impossible or not permitted becomes one `[motion] warning: ...` line,
    never an error; returns what the process then runs with (affinity, policy, locked memory) and
    the warnings, for the summary. Nothing is changed without --core or --fifo."""
    core, fifo = getattr(ns, "core", None), getattr(ns, "fifo", None)
    if core is None and fifo is None:
        return {}
    warnings: list[str] = []
    if core is not None and core < 0:
        warnings.append(f"--core {core}: must be >= 0; not pinned")
        core = None
    lo, hi = os.sched_get_priority_min(os.SCHED_FIFO), os.sched_get_priority_max(os.SCHED_FIFO)
    if fifo is not None and not lo <= fifo <= hi:
        warnings.append(
            f"--fifo {fifo}: SCHED_FIFO priorities are {lo}..{hi}; the loop stays SCHED_OTHER"
        )
        fifo = None
    lock = False if getattr(ns, "no_mlock", False) else None
    try:
        warnings += apply_realtime(core, fifo, lock_memory_pages=lock)
    except (ValueError, OSError) as e:  # belt and braces: never fail for a realtime setting
        warnings.append(f"realtime settings not applied: {e}")
    for w in warnings:
        print(f"[motion] warning: {w}", flush=True)
    state = current_realtime()
    print(
        f"[motion] realtime: affinity {state['affinity']}, {state['policy']} priority {state['priority']}, "
        f"{state['locked_kb']} kB locked",
        flush=True,
    )
    return {
        **state,
        "requested": {"core": getattr(ns, "core", None), "fifo": getattr(ns, "fifo", None)},
        "warnings": warnings,
    }
