"""`stepstone motion --core N --fifo PRIO [--no-mlock]` on real motion processes.

The affinity is read the way an operator would, from /proc/<pid>/task/*/status
(Cpus_allowed_list) of the running process, for every thread it has; the scheduling policy with
sched_getscheduler on the loop's thread. Impossible or unpermitted settings must give one
`[motion] warning: ...` line each and a normal run (summary written), never a crash. The motion
processes run alone (no peers): they stand, ask for plans, and end at their --timeout.
"""

from __future__ import annotations

import ctypes
import json
import os
import resource
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow
ROOT = Path(__file__).resolve().parents[2]
CORE = min(os.sched_getaffinity(0))
WAIT_S = 60.0


CAP_IPC_LOCK, CAP_SYS_NICE, PR_CAPBSET_DROP = 14, 23, 24


def _unprivileged() -> None:
    """preexec_fn: what an unprivileged service has (as tests/deploy/test_realtime.py does)."""
    libc = ctypes.CDLL(None, use_errno=True)
    if os.geteuid() == 0:
        for cap in (CAP_SYS_NICE, CAP_IPC_LOCK):
            libc.prctl(PR_CAPBSET_DROP, cap, 0, 0, 0)
    resource.setrlimit(resource.RLIMIT_RTPRIO, (0, 0))
    resource.setrlimit(resource.RLIMIT_MEMLOCK, (64 * 1024, 64 * 1024))


def _motion(
    tmp_path: Path, *args: str, preexec=None, wait_peers: float = 0.5, timeout_s: float = 1.0
) -> tuple[subprocess.Popen, Path]:
    summary = tmp_path / f"summary-{time.monotonic_ns()}.json"
    cmd = [
        sys.executable,
        "-m",
        "deploy.cli",
        "motion",
        "--course",
        "flat",
        "--mode",
        "realtime",
        "--wait-peers",
        str(wait_peers),
        "--timeout",
        str(timeout_s),
        "--summary",
        str(summary),
        "--listen",
        "tcp/127.0.0.1:0",
        "--robot",
        f"rt{os.getpid()}",
        *args,
    ]
    env = dict(os.environ, PYTHONUNBUFFERED="1", MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    p = subprocess.Popen(
        cmd,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        cwd=ROOT,
        env=env,
        preexec_fn=preexec,
    )
    return p, summary


def _read_until(p: subprocess.Popen, marker: str, lines: list[str]) -> bool:
    assert p.stdout is not None
    deadline = time.monotonic() + WAIT_S
    while time.monotonic() < deadline:
        ready, _, _ = select.select([p.stdout], [], [], 1.0)
        if not ready:
            continue
        line = p.stdout.readline()
        if not line:
            return False
        lines.append(line)
        if marker in line:
            return True
    return False


def _thread_cpus(pid: int) -> dict[int, set[int]]:
    """{tid: CPUs allowed} of every thread of `pid`, from /proc/<pid>/task/*/status."""
    out = {}
    for tid in os.listdir(f"/proc/{pid}/task"):
        try:
            text = Path(f"/proc/{pid}/task/{tid}/status").read_text()
        except OSError:
            continue  # the thread ended meanwhile
        spec = next(
            ln.split(":", 1)[1].strip()
            for ln in text.splitlines()
            if ln.startswith("Cpus_allowed_list:")
        )
        cpus: set[int] = set()
        for part in spec.split(","):
            lo, _, hi = part.partition("-")
            cpus.update(range(int(lo), int(hi or lo) + 1))
        out[int(tid)] = cpus
    return out


def _finish(p: subprocess.Popen, lines: list[str]) -> str:
    try:
        rest, _ = p.communicate(timeout=WAIT_S)
    except subprocess.TimeoutExpired:
        p.kill()
        rest, _ = p.communicate()
    return "".join(lines) + (rest or "")


def test_core_pins_every_thread_of_a_running_motion_process(tmp_path: Path) -> None:
    p, summary = _motion(tmp_path, "--core", str(CORE), timeout_s=30.0)
    lines: list[str] = []
    try:
        assert _read_until(p, "[motion] realtime:", lines), "".join(lines)
        early = _thread_cpus(p.pid)
        assert _read_until(p, "mode realtime", lines), "".join(lines)  # the loop is running
        time.sleep(0.5)
        running = _thread_cpus(p.pid)
        p.send_signal(signal.SIGTERM)
        out = _finish(p, lines)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait(10)
    assert len(early) > 3 and len(running) > 3  # MuJoCo/Zenoh/recorder threads, not just main
    assert all(c == {CORE} for c in early.values()), early
    assert all(c == {CORE} for c in running.values()), running
    assert "warning" not in out, out
    doc = json.loads(summary.read_text())
    assert doc["motion"]["realtime"]["affinity"] == [CORE]
    assert doc["motion"]["realtime"]["warnings"] == []
    assert doc["loop"]["ticks"] > 0 and doc["motion"]["stop_reason"] == "signal SIGTERM"


def test_impossible_core_and_priority_are_warnings_not_crashes(tmp_path: Path) -> None:
    bad_core = max(os.cpu_count() or 1, max(os.sched_getaffinity(0)) + 1) + 64
    p, summary = _motion(tmp_path, "--core", str(bad_core), "--fifo", "0")
    out = _finish(p, [])
    assert p.returncode == 1, out  # the run ends at its --timeout ("timeout"), as without flags
    warnings = [ln for ln in out.splitlines() if ln.startswith("[motion] warning:")]
    assert len(warnings) == 2, out
    assert any(f"core {bad_core} is not among the CPUs" in w for w in warnings), warnings
    assert any("--fifo 0" in w and "SCHED_OTHER" in w for w in warnings), warnings
    doc = json.loads(summary.read_text())
    assert doc["result"] == "timeout" and doc["loop"]["ticks"] > 0
    assert doc["motion"]["realtime"]["policy"] == "SCHED_OTHER"
    assert len(doc["motion"]["realtime"]["warnings"]) == 2
    p, summary = _motion(tmp_path, "--core", "-2")
    out = _finish(p, [])
    assert p.returncode == 1 and "[motion] warning: --core -2: must be >= 0" in out, out


def test_fifo_without_permission_warns_and_runs_on(tmp_path: Path) -> None:
    p, summary = _motion(tmp_path, "--core", str(CORE), "--fifo", "10", preexec=_unprivileged)
    out = _finish(p, [])
    assert p.returncode == 1, out
    warnings = [ln for ln in out.splitlines() if ln.startswith("[motion] warning:")]
    assert any("SCHED_FIFO priority 10 not permitted" in w for w in warnings), out
    assert any("mlockall not permitted" in w for w in warnings), out
    doc = json.loads(summary.read_text())
    rt = doc["motion"]["realtime"]
    assert rt["policy"] == "SCHED_OTHER" and rt["affinity"] == [CORE]
    assert doc["result"] == "timeout" and doc["loop"]["ticks"] > 0


@pytest.mark.skipif(os.geteuid() != 0, reason="SCHED_FIFO needs root (or CAP_SYS_NICE) here")
def test_fifo_as_root_makes_the_loop_thread_fifo_and_only_it(tmp_path: Path) -> None:
    p, summary = _motion(tmp_path, "--core", str(CORE), "--fifo", "5", "--no-mlock", timeout_s=30.0)
    lines: list[str] = []
    try:
        assert _read_until(p, "mode realtime", lines), "".join(lines)
        policies = {
            int(t): os.sched_getscheduler(int(t)) & ~os.SCHED_RESET_ON_FORK
            for t in os.listdir(f"/proc/{p.pid}/task")
        }
        p.send_signal(signal.SIGTERM)
        out = _finish(p, lines)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait(10)
    assert policies[p.pid] == os.SCHED_FIFO  # the main thread runs the 500 Hz loop
    assert all(v == os.SCHED_OTHER for t, v in policies.items() if t != p.pid), policies
    assert "warning" not in out, out
    rt = json.loads(summary.read_text())["motion"]["realtime"]
    assert rt["policy"] == "SCHED_FIFO" and rt["priority"] == 5 and rt["reset_on_fork"]


def test_run_passes_the_core_fifo_and_rotation_flags_through(capsys) -> None:
    import argparse

    from deploy.cli import build_parser
    from deploy.launcher import pin_preexec, process_commands

    ns = build_parser().parse_args(
        [
            "run",
            "--course",
            "flat",
            "--motion-core",
            "1",
            "--vision-core",
            "0",
            "--fifo",
            "80",
            "--log-rotate-mb",
            "5",
            "--log-keep",
            "3",
        ]
    )
    assert isinstance(ns, argparse.Namespace)
    cmds = process_commands(ns, "/tmp/s.json", "/tmp/l.mcap")
    m = cmds["motion"]
    assert m[m.index("--core") + 1] == "1" and m[m.index("--fifo") + 1] == "80"
    assert m[m.index("--log-rotate-mb") + 1] == "5.0" and m[m.index("--log-keep") + 1] == "3"
    assert "--core" not in cmds["vision"] and "--fifo" not in cmds["camera"]
    # vision and camera are pinned from their start (a preexec_fn); an impossible core warns
    assert callable(pin_preexec(CORE))
    assert pin_preexec(None) is None
    assert pin_preexec(10_000) is None and "warning: core 10000" in capsys.readouterr().out
    motion = build_parser().parse_args(
        ["motion", "--course", "flat", "--core", "0", "--fifo", "5", "--no-mlock"]
    )
    assert (motion.core, motion.fifo, motion.no_mlock) == (0, 5, True)
