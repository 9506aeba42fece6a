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

Faults (issue 17) never hang a run or lose its result:
- every setting of the three processes is checked before any of them starts (`precheck`: the
  flags with `shared.process.check_args`, the `--config` file with the processes' own loaders,
  `deploy.config_check.check_config`, the course): exit 2 and one line naming the field;
- an explicit `--log` that exists already is refused (exit 2: a run never overwrites a log); the
  default `runs/...` name gets a `-2`, `-3`, ... suffix instead, and says so. The log's path is
  reserved (created empty, exclusively) before the processes start, so two runs started at once
  cannot share it either;
- SIGTERM and SIGINT (Ctrl-C) in any phase: the three processes get SIGTERM at once (motion ends
  the walk, closes its log and writes its summary); whoever has not left after `STOP_GRACE_S` is
  killed; then the launcher returns (1). The same when motion has finished by itself;
- a process that exits before motion has finished ends the run at once: `[run] vision exited
  with code N before the walk ended; its last line: "..."`, the summary gets `aborted`, exit 1
  (2 if that process refused its settings);
- motion writes its summary into the run's temporary folder and the launcher writes it to
  `--summary` in one step (a temporary file beside it, renamed): if that fails (a full disk), a
  message naming the path and why and then the summary JSON on one line go to stderr, exit 1,
  and no partial or empty file is left. The temporary folder is removed at the end.
"""

from __future__ import annotations

import argparse
import ctypes
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path

from deploy.config_check import check_config
from shared.bus import free_tcp_port
from shared.host_stalls import Sentinel, Stalls, host_section
from shared.process import check_args, write_json_file
from shared.summary import write_summary
from sim.catalog import load_course

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2
MAX_SENTINELS = 8  # realtime: stall sentinels, one per CPU this process may use, up to this many
STOP_GRACE_S = 5.0  # how long a process gets to exit after SIGINT/SIGTERM before it is killed


def _pump(
    proc: subprocess.Popen, tag: str, quiet: bool, last: dict[str, str] | None = None
) -> threading.Thread:
    """Pass `proc`'s output lines through (tagged "[tag]" unless they are); `last[tag]` is its
    newest non-empty line (for the message when it exits early)."""

    def run() -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            shown = f"[{tag}] {line}" if not line.startswith("[") else line
            if last is not None and line.strip():
                last[tag] = shown.rstrip()
            if not quiet:
                try:
                    sys.stdout.write(shown)
                    sys.stdout.flush()
                except (OSError, ValueError):  # our own reader is gone: keep draining the pipe
                    pass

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


def stop_all(
    procs: dict[str, subprocess.Popen], signals: dict[str, int], grace_s: float = STOP_GRACE_S
) -> list[str]:
    """Signal every running process at once (`signals[name]`, SIGTERM if not named), wait for all
    of them up to `grace_s`, then SIGKILL the rest; the names of those killed."""
    for name, p in procs.items():
        if p.poll() is None:
            try:
                p.send_signal(signals.get(name, signal.SIGTERM))
            except ProcessLookupError:
                pass
    deadline = time.monotonic() + grace_s
    killed = []
    for name, p in procs.items():
        try:
            p.wait(max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            killed.append(name)
            p.kill()
            try:
                p.wait(grace_s)
            except subprocess.TimeoutExpired:
                pass
    return killed


def process_commands(ns: argparse.Namespace, summary: str, log: str | None) -> dict[str, list[str]]:
    """The three command lines, wired to each other on free loopback ports."""
    ports = {name: free_tcp_port() for name in ("motion", "vision", "camera")}
    exe = [sys.executable, "-m", "deploy.cli"]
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
    if getattr(ns, "noise_draw", 0):
        common += ["--noise-draw", str(ns.noise_draw)]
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
    cpu = s.get("cpu") or {}
    if s.get("wall_s") is not None and cpu:
        shares = ", ".join(
            f"{n} {cpu[n]['core_share']:.2f}" if cpu.get(n) else f"{n} -"
            for n in ("motion", "vision", "camera")
        )
        total = cpu.get("total_core_share")
        rtf = s.get("sim_time_s", 0) / s["wall_s"] if s["wall_s"] > 0 else 0.0
        print(
            f"  cpu: {shares} cores; total {total if total is not None else '-'} of "
            f"{os.cpu_count()} over {s['wall_s']:.1f} s wall ({rtf:.2f}x real time)"
        )
        threads = (cpu.get("motion") or {}).get("threads") or {}
        if any(threads.values()):
            print(
                "  motion threads: "
                + ", ".join(
                    f"{n} {t['core_share']:.2f}" if t else f"{n} -" for n, t in threads.items()
                )
                + " cores"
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
        log_error = (s.get("motion") or {}).get("log_error")
        print(f"  log: {s['log']}" + (f" (INCOMPLETE: {log_error})" if log_error else ""))
    if s.get("aborted"):
        a = s["aborted"]
        print(f"  aborted: {a['process']} exited with code {a['exit_code']}: {a['last_line']}")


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


def precheck(ns: argparse.Namespace) -> str | None:
    """Why `stepstone run` refuses these settings (one line naming the flag or the config field),
    or None; before any process starts. The flags with the check every process makes of them
    (`shared.process.check_args`), the course (a bad one raises CourseError: exit 2 in deploy.cli),
    the `--config` file with the three processes' own loaders (`deploy.config_check.check_config`), and
    an explicit `--log` that exists already (a run never overwrites a log)."""
    why = check_args(ns)
    if why:
        return why
    load_course(ns.course, ns.seed)
    if getattr(ns, "config", None):
        why = check_config(ns.config, ns.seed)
        if why:
            return f"--config {ns.config}: {why}"
    log = getattr(ns, "log", None)
    if log and not getattr(ns, "no_log", False) and os.path.lexists(log):
        return (
            f"--log {log}: already exists (a run never overwrites a log: give a new path, "
            "or remove that file)"
        )
    return None


def reserve_log(ns: argparse.Namespace) -> tuple[str | None, str | None]:
    """(the log path, None), or (None, why it cannot be had). The path is created empty and
    exclusively (O_EXCL), so no other run can take it meanwhile; motion then writes it. An
    explicit `--log` must be new; the default `runs/...` name gets `-2`, `-3`, ... if it exists
    (said on stdout)."""
    if getattr(ns, "no_log", False):
        return None, None
    explicit = ns.log is not None
    base = Path(ns.log or default_log_path(ns.course, ns.seed))
    try:
        base.parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        return None, f"--log {base}: cannot create its folder: {e}"
    names = [base]
    if not explicit:
        names += [base.with_name(f"{base.stem}-{k}{base.suffix}") for k in range(2, 100)]
    for name in names:
        try:
            fd = os.open(name, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        except FileExistsError:
            continue
        except OSError as e:
            return None, f"--log {name}: cannot create it: {e}"
        os.close(fd)
        if name != base:
            print(f"[run] {base} exists: this run logs to {name}", flush=True)
        return str(name), None
    if explicit:
        return None, f"--log {base}: already exists (a run never overwrites a log)"
    return None, f"--log: {base} and {len(names) - 1} more such names exist already"


def _drop_if_empty(path: str) -> None:
    """Remove the log's reservation if nothing was ever written to it."""
    try:
        if os.path.getsize(path) == 0:
            os.unlink(path)
    except OSError:
        pass


class _Signals:
    """SIGTERM and SIGINT as a flag while a run is on: the loop then stops the processes
    and the launcher returns (by default SIGTERM would kill the launcher and orphan them, and
    SIGINT raise KeyboardInterrupt at any line). Only in the main thread (Python's rule)."""

    def __init__(self) -> None:
        self.name: str | None = None
        self._old: dict[int, object] = {}

    def _on(self, signum: int, _frame: object) -> None:
        self.name = self.name or signal.Signals(signum).name

    def __enter__(self) -> _Signals:
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGTERM, signal.SIGINT):
                self._old[sig] = signal.signal(sig, self._on)
        return self

    def __exit__(self, *exc: object) -> None:
        for sig, handler in self._old.items():
            signal.signal(sig, handler)  # type: ignore[arg-type]


def _bad(why: str) -> int:
    print(f"stepstone run: {why}", file=sys.stderr, flush=True)
    return EXIT_BAD_INPUT


def run_main(ns: argparse.Namespace) -> int:
    why = precheck(ns)  # every setting, before any process starts
    if why:
        return _bad(why)
    if ns.summary:
        try:
            Path(ns.summary).parent.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            return _bad(f"--summary {ns.summary}: cannot create its folder: {e}")
    log, why = reserve_log(ns)
    if why:
        return _bad(why)
    tmpdir = tempfile.mkdtemp(prefix="stepstone-run-")
    try:
        with _Signals() as sigs:
            return _run(ns, tmpdir, log, sigs)
    finally:
        shutil.rmtree(tmpdir, ignore_errors=True)
        if log:
            _drop_if_empty(log)


def _run(ns: argparse.Namespace, tmpdir: str, log: str | None, sigs: _Signals) -> int:
    summary = os.path.join(tmpdir, "summary.json")  # motion's; the launcher writes --summary
    cmds = process_commands(ns, summary, log)
    env = child_env()
    procs: dict[str, subprocess.Popen] = {}
    pumps: dict[str, threading.Thread] = {}
    last: dict[str, str] = {}  # each process's newest output line
    aborted: dict | None = None
    # one stall sentinel per CPU (at most MAX_SENTINELS): their common stalls are the host's
    cpus = sorted(os.sched_getaffinity(0))[:MAX_SENTINELS] if ns.mode == "realtime" else []
    sentinels = [Sentinel(cpu=c).start() for c in cpus]
    try:
        start_processes(cmds, env, getattr(ns, "vision_core", None), procs)
        for name, p in procs.items():
            pumps[name] = _pump(p, name, ns.quiet and name != "motion", last)
        while procs["motion"].poll() is None and sigs.name is None and aborted is None:
            for name in ("camera", "vision"):
                p = procs[name]
                if p.poll() is not None:  # before motion finished: the run cannot go on
                    pumps[name].join(1.0)  # its last lines
                    aborted = {
                        "process": name,
                        "exit_code": p.returncode,
                        "last_line": last.get(name, ""),
                    }
                    print(
                        f"[run] {name} exited with code {p.returncode} before the walk ended; "
                        f"its last line: {json.dumps(last.get(name, '(none)'))}; stopping the run",
                        flush=True,
                    )
                    break
            else:
                time.sleep(0.05)
        if sigs.name is not None:
            print(f"[run] {sigs.name}: stopping the robot", flush=True)
    finally:
        # SIGTERM to all three at once (motion ends the walk, closes its log and writes its
        # summary; before its handler is installed, e.g. while it imports, the default action
        # ends it without a traceback, as SIGINT's KeyboardInterrupt would not), so the whole run
        # leaves within one grace period
        for name in stop_all(procs, {}):
            print(f"[run] {name} did not stop within {STOP_GRACE_S:g} s: killed", flush=True)
        for t in pumps.values():
            t.join(1.0)
    rc = procs["motion"].returncode
    if sentinels:
        add_host_stalls(summary, [x.stop() for x in sentinels])
    late_bad_input = aborted is not None and aborted["exit_code"] == EXIT_BAD_INPUT
    try:
        s = json.loads(Path(summary).read_text())
    except (OSError, json.JSONDecodeError):
        print(
            f"[run] no summary was written (motion exited with code {rc}; its last line: "
            f"{json.dumps(last.get('motion', '(none)'))})",
            flush=True,
        )
        return EXIT_BAD_INPUT if rc == EXIT_BAD_INPUT or late_bad_input else EXIT_FAILED
    if aborted is not None:
        s["aborted"] = aborted
    if sigs.name is not None:
        s["interrupted"] = sigs.name
    print_summary(s)
    if ns.summary:
        why = write_json_file(ns.summary, s)
        if why is not None:
            print(
                f"stepstone run: cannot write the summary to {ns.summary}: {why}; "
                "the summary JSON follows on stderr",
                file=sys.stderr,
                flush=True,
            )
            print(json.dumps(s), file=sys.stderr, flush=True)
            return EXIT_FAILED
    if late_bad_input:
        return EXIT_BAD_INPUT
    if (sigs.name is not None or aborted is not None) and rc == EXIT_OK:
        rc = EXIT_FAILED
    return rc if rc in (EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT) else EXIT_FAILED
