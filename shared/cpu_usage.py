"""CPU seconds of the pipeline's processes over a walk, and the summary's `cpu` section (issue 16).

A process's user + system CPU seconds come from `time.process_time()` for itself and from
`/proc/<pid>/stat` for a peer on the same host (its heartbeat names its pid); a peer on another
host, or whose pid no longer shows its role, is `None`."""

from __future__ import annotations

import os
import time
from collections.abc import Mapping
from pathlib import Path

_CLK_TCK = os.sysconf("SC_CLK_TCK")
# [s] shorter walks get no shares: CPU seconds come in 1/CLK_TCK steps (10 ms), so a run stopped
# before walking read 21.9 cores over its 1 ms (a fresh-clone test log)
MIN_WALL_S = 100.0 / _CLK_TCK


def process_cpu_s(pid: int | None = None, role: str | None = None) -> float | None:
    """User + system CPU seconds of `pid` (None: this process). With `role`, None unless the
    pid's command line names it (a pid on another host's numbering, or reused, is not counted)."""
    if pid is None:
        return time.process_time()
    if pid <= 0:
        return None
    try:
        if role is not None:
            argv = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
            if role.encode() not in argv:
                return None
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    return _stat_cpu_s(stat)


def _stat_cpu_s(stat: str) -> float:
    """utime + stime [s] of a `/proc/.../stat` line."""
    fields = stat.rsplit(")", 1)[1].split()  # after the command name, which may hold spaces
    return (int(fields[11]) + int(fields[12])) / _CLK_TCK  # utime, stime: fields 14 and 15


def thread_cpu_s(native_id: int | None) -> float | None:
    """User + system CPU seconds of one thread of this process (`threading.get_native_id()` or
    `Thread.native_id`); None when unknown or gone."""
    if native_id is None:
        return None
    try:
        stat = Path(f"/proc/self/task/{native_id}/stat").read_text()
    except OSError:
        return None
    return _stat_cpu_s(stat)


def cpu_section(
    wall_s: float, start: Mapping[str, float | None], end: Mapping[str, float | None]
) -> dict:
    """{"<process>": {"cpu_s", "core_share"} or None, ..., "total_core_share"}: each process's CPU
    seconds between `start` and `end` over the walk's wall time (None for a walk shorter than
    `MIN_WALL_S`); the total counts the processes measured (`"measured"` lists them)."""
    out: dict = {}
    measured: list[str] = []
    for name in start:
        a, b = start[name], end.get(name)
        if a is None or b is None or b < a or wall_s < MIN_WALL_S:
            out[name] = None
            continue
        out[name] = {"cpu_s": round(b - a, 4), "core_share": round((b - a) / wall_s, 4)}
        measured.append(name)
    total = sum(out[n]["cpu_s"] for n in measured)
    out["total_core_share"] = round(total / wall_s, 4) if measured else None
    out["measured"] = measured
    return out


def thread_shares(
    wall_s: float, start: Mapping[str, float | None], end: Mapping[str, float | None]
) -> dict:
    """{"<thread>": {"cpu_s", "core_share"} or None}: as `cpu_section`, for threads of one process."""
    out = cpu_section(wall_s, start, end)
    return {k: v for k, v in out.items() if k in start}
