"""`stepstone run`: the three processes on this host over Zenoh on loopback (INTERFACES.md §1).

Starts `stepstone camera`, `stepstone vision` and `stepstone motion` as separate OS processes, each
listening on its own free loopback port and connecting to the other two (no multicast scouting), passes
through their progress output, and stops them cleanly when the motion process ends (completion, fall,
timeout, safe stop) or on Ctrl-C. The motion process owns the result: it writes the summary and the log;
the launcher prints a short human summary and returns motion's exit code. `--motion-core` /
`--fifo` go to `stepstone motion --core / --fifo`; `--vision-core` pins vision and camera from their
start; the `--log-rotate-*` / `--log-keep` flags go to the motion process's recorder.

In realtime the launcher also runs stall sentinels (`shared/host_stalls.py`: a SCHED_FIFO thread
pinned to each CPU, waking every 2 ms) from the start of the processes to motion's exit, and adds
what they saw to the summary as `host`: how often and how long the host did not run this machine,
and the p99 link and replan latencies those stalls alone would give operations at random instants,
so a latency tail can be told apart from the host's.
"""

from __future__ import annotations

import argparse
import ctypes
import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path

from shared.bus import free_tcp_port
from shared.host_stalls import Sentinel, Stalls, host_section
from shared.summary import write_summary
from sim.course import load_course

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2
MAX_SENTINELS = 8  # realtime: stall sentinels, one per CPU this process may use, up to this many
STOP_GRACE_S = 5.0  # how long a process gets to exit after SIGINT/SIGTERM before it is killed


def _pump(proc: subprocess.Popen, tag: str, quiet: bool) -> threading.Thread:
    def run() -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            if not quiet:
                sys.stdout.write(f"[{tag}] {line}" if not line.startswith("[") else line)
                sys.stdout.flush()

    t = threading.Thread(target=run, daemon=True)
    t.start()
    return t


def _stop(proc: subprocess.Popen, sig: int = signal.SIGTERM) -> None:
    if proc.poll() is not None:
        return
    try:
        proc.send_signal(sig)
        proc.wait(STOP_GRACE_S)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(STOP_GRACE_S)
    except ProcessLookupError:
        pass


def process_commands(ns: argparse.Namespace, summary: str, log: str | None) -> dict[str, list[str]]:
    """The three command lines, wired to each other on free loopback ports."""
    ports = {name: free_tcp_port() for name in ("motion", "vision", "camera")}
    exe = [sys.executable, "-m", "shared.cli"]
    common = [
        "--course",
        str(ns.course),
        "--seed",
        str(ns.seed),
        "--mode",
        ns.mode,
        "--robot",
        ns.robot,
    ]
    if getattr(ns, "config", None):
        common += ["--config", ns.config]
    cmds: dict[str, list[str]] = {}
    for name, port in ports.items():
        bus = ["--listen", f"tcp/127.0.0.1:{port}"]
        for other, op in ports.items():
            if other != name:
                bus += ["--connect", f"tcp/127.0.0.1:{op}"]
        cmds[name] = [*exe, name, *common, *bus]
    cmds["motion"] += ["--summary", summary]
    if log:
        cmds["motion"] += ["--log", log]
        if getattr(ns, "log_depth", 0):
            cmds["motion"] += ["--log-depth", str(ns.log_depth)]
    if ns.timeout is not None:
        cmds["motion"] += ["--timeout", str(ns.timeout)]
    if ns.viewer:
        cmds["motion"] += ["--viewer"]
    if getattr(ns, "replan", None) is False:
        cmds["vision"] += ["--no-replan"]
    if getattr(ns, "motion_core", None) is not None:
        cmds["motion"] += ["--core", str(ns.motion_core)]
    if getattr(ns, "fifo", None) is not None:
        cmds["motion"] += ["--fifo", str(ns.fifo)]
    for flag, attr in (
        ("--log-rotate-mb", "log_rotate_mb"),
        ("--log-rotate-s", "log_rotate_s"),
        ("--log-keep", "log_keep"),
    ):
        if log and getattr(ns, attr, None) is not None:
            cmds["motion"] += [flag, str(getattr(ns, attr))]
    return cmds


def pin_preexec(core: int | None, tag: str = "run") -> Callable[[], None] | None:
    """A Popen `preexec_fn` pinning the child (and every thread it will start) to CPU `core`; None
    (with a warning line) when `core` is not among this process's CPUs, or when no core is given."""
    if core is None:
        return None
    allowed = os.sched_getaffinity(0)
    if core not in allowed:
        print(
            f"[{tag}] warning: core {core} is not among the CPUs this process may use "
            f"{sorted(allowed)}: not pinned",
            flush=True,
        )
        return None

    def pin() -> None:
        try:
            os.sched_setaffinity(0, {core})
        except OSError:
            pass  # the child runs unpinned rather than not at all

    return pin


PR_SET_PDEATHSIG = 1


def child_preexec(core: int | None, tag: str = "run") -> Callable[[], None]:
    """A Popen `preexec_fn`: the child gets SIGTERM if the launcher dies (even by SIGKILL: Linux
    PR_SET_PDEATHSIG), so no process is left walking or waiting on its own; pinned to `core` if
    given (`pin_preexec`)."""
    pin = pin_preexec(core, tag)
    libc = ctypes.CDLL(None, use_errno=True)

    def preexec() -> None:
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
        if pin is not None:
            pin()

    return preexec


def child_env() -> dict[str, str]:
    """The environment of the three processes: offscreen MuJoCo rendering, unbuffered output."""
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    env.setdefault("MUJOCO_GL", "egl")
    return env


def start_processes(
    cmds: dict[str, list[str]],
    env: dict[str, str],
    vision_core: int | None,
    procs: dict[str, subprocess.Popen],
    tag: str = "run",
) -> None:
    """Start camera and vision, then motion (which waits, bounded, for both to report ready), each
    in its own session with stdout piped, ending with the launcher (`child_preexec`); camera and
    vision pinned to `vision_core` if given. Fills `procs` as it goes, so a caller's cleanup sees
    every process started before a failure."""
    vision_pre, motion_pre = child_preexec(vision_core, tag), child_preexec(None, tag)
    for name in ("camera", "vision", "motion"):
        procs[name] = subprocess.Popen(
            cmds[name],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            env=env,
            start_new_session=True,
            preexec_fn=vision_pre if name != "motion" else motion_pre,
        )


def print_summary(s: dict) -> None:
    lat = s.get("latency_ms", {})
    loop = s.get("loop", {})
    print(
        f"{s.get('course')} seed {s.get('seed')} ({s.get('mode')}): {s.get('result').upper()} — "
        f"{len(s.get('steps', []))} steps, {s.get('distance_m', 0):.2f} m in {s.get('sim_time_s', 0):.1f} s sim, "
        f"{s.get('mean_speed_mps', 0):.2f} m/s, {sum(1 for st in s.get('steps', []) if st.get('replanned_mid_swing'))} mid-swing replans"
    )
    for k in ("mapping", "planning", "link", "replan"):
        e = lat.get(k, {})
        if e.get("n"):
            print(
                f"  {k:9s} p50 {e['p50']:7.2f} ms  p99 {e['p99']:7.2f} ms  max {e['max']:7.2f} ms  (n={e['n']})"
            )
    if loop:
        pm, cm = loop.get("period_ms", {}), loop.get("compute_ms", {})
        print(
            f"  loop {loop.get('rate_hz')} Hz: period p50 {pm.get('p50', 0):.3f} p99 {pm.get('p99', 0):.3f} ms, "
            f"compute p50 {cm.get('p50', 0):.3f} p99 {cm.get('p99', 0):.3f} ms, overruns {loop.get('overruns')} / {loop.get('ticks')}"
        )
    host = s.get("host")
    if host:
        policies = {x.get("sentinel", {}).get("policy", "?") for x in host.get("sentinels", [])}
        print(
            f"  host: stalled {100 * host['stalled_fraction']:.1f} % of the run, "
            f"{host['stalls']} stalls > {host['stall_threshold_ms']:g} ms "
            f"({host['stalls_per_s']:.1f}/s, longest {host['longest_stall_ms']:.1f} ms; "
            f"all CPUs at once; sentinels {', '.join(sorted(policies))})"
        )
        model = host.get("stall_model_p99_ms") or {}
        if model:
            print(
                "  those stalls alone, at random instants, would give: "
                + ", ".join(f"{k} p99 {v:.2f} ms" for k, v in model.items())
            )
    if s.get("log"):
        print(f"  log: {s['log']}")


def add_host_stalls(summary_path: str | Path, seen: Sequence[Stalls]) -> None:
    """Add the sentinels' `host` section (`shared.host_stalls.host_section`) to the summary motion
    wrote; an unreadable or missing summary is left as it is."""
    path = Path(summary_path)
    try:
        s = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return
    medians = {  # the model's operation lengths: this run's median link and replan
        k: float(e["p50"])
        for k, e in (s.get("latency_ms") or {}).items()
        if k in ("link", "replan") and isinstance(e, dict) and e.get("n")
    }
    s["host"] = host_section(seen, medians)
    tmp = path.with_suffix(path.suffix + ".tmp")
    write_summary(tmp, s)
    os.replace(tmp, path)


def default_log_path(course: str, seed: int) -> str:
    """runs/<course>-seed<N>-<UTC time>.mcap: every run leaves its log unless --no-log."""
    name = Path(course).stem if course.endswith(".json") else course
    return str(
        Path("runs") / f"{name}-seed{seed}-{time.strftime('%Y%m%dT%H%M%S', time.gmtime())}.mcap"
    )


def run_main(ns: argparse.Namespace) -> int:
    load_course(
        ns.course, ns.seed
    )  # refuse a bad course before any process starts (CourseError -> 2)
    tmpdir = tempfile.mkdtemp(prefix="stepstone-run-")
    summary = ns.summary or os.path.join(tmpdir, "summary.json")
    if ns.summary:
        Path(ns.summary).parent.mkdir(parents=True, exist_ok=True)
    log = None if ns.no_log else (ns.log or default_log_path(ns.course, ns.seed))
    if log:
        Path(log).parent.mkdir(parents=True, exist_ok=True)
    cmds = process_commands(ns, summary, log)
    env = child_env()
    procs: dict[str, subprocess.Popen] = {}
    pumps = []
    interrupted = False
    # one stall sentinel per CPU (at most MAX_SENTINELS): their common stalls are the host's
    cpus = sorted(os.sched_getaffinity(0))[:MAX_SENTINELS] if ns.mode == "realtime" else []
    sentinels = [Sentinel(cpu=c).start() for c in cpus]
    try:
        start_processes(cmds, env, getattr(ns, "vision_core", None), procs)
        for name, p in procs.items():
            pumps.append(_pump(p, name, ns.quiet and name != "motion"))
        while procs["motion"].poll() is None:
            for name in ("camera", "vision"):
                p = procs[name]
                if p.poll() is not None and not getattr(p, "_reported", False):
                    print(f"[run] {name} process exited with code {p.returncode}", flush=True)
                    p._reported = True  # type: ignore[attr-defined]
            time.sleep(0.05)
    except KeyboardInterrupt:
        interrupted = True
        print("[run] interrupted: stopping the robot", flush=True)  # `finally` stops motion first
    finally:
        if "motion" in procs:
            _stop(procs["motion"], signal.SIGINT)
        for name in ("vision", "camera"):
            if name in procs:
                _stop(procs[name], signal.SIGTERM)
        for t in pumps:
            t.join(1.0)
    rc = procs["motion"].returncode if "motion" in procs else EXIT_FAILED
    if sentinels:
        add_host_stalls(summary, [x.stop() for x in sentinels])
    try:
        s = json.loads(Path(summary).read_text())
        print_summary(s)
    except (OSError, json.JSONDecodeError):
        print("[run] no summary was written", flush=True)
        return EXIT_FAILED
    if interrupted and rc == EXIT_OK:
        rc = EXIT_FAILED
    return rc if rc in (EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT) else EXIT_FAILED
