"""`stepstone soak --minutes 10`: long realtime walking, watched for memory growth, overrun rate and
log size (issue 7).

The three processes (`deploy.launcher.process_commands`, the wiring of `stepstone run`) walk in
realtime for `--minutes` of wall clock on a long periodic course built for the duration
(`soak_course`, written beside the report; long enough at the course's nominal speed with a 1.5x
margin): `--terrain stones` (default) stones alternating left / right 0.30 m apart per footstep,
`--terrain flat` one long slab, with the motion process's MCAP log rotated (`--log-rotate-mb`,
`--log-keep`), with the simulated VIO's drift (`--no-vio-drift`: without it, `NO_DRIFT_TOML`). Every
`--sample-s` the soak reads each process's resident memory (/proc/<pid>/status VmRSS) and the motion
process's tick and overrun counters from its Status heartbeat (`ticks=... overruns=...`, over the
bus), and the log's bytes on disk; it prints one progress line per sample. At the end the motion
process is stopped with SIGINT (it writes its summary and closes its log), the others with SIGTERM.

The JSON report (`--out DIR`/soak-report.json): per process RSS in the first and in the last window
(window = min(60 s, duration / 3)), growth in %, max; overruns and ticks per minute with the rate
per minute; log bytes on disk (max sampled and final), files, the rotation bound; the walk (steps,
distance, result, falls); and `checks` (memory growth <= `--max-growth-pct`, no fall, log within
its bound, the processes alive throughout). Exit 0 when every check holds.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from deploy.launcher import STOP_GRACE_S, child_env, process_commands, start_processes
from shared.bus import BusConfig, StatusBoard, open_session
from shared.keys import Keys
from shared.recorder import PART_RE
from sim.catalog import load_course

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2
NOMINAL_SPEED_MPS = 0.375  # 0.30 m per footstep, 0.8 s per step
STONE_SPACING_M = 0.30
PROCESSES = ("camera", "vision", "motion")
# the simulated VIO's drift is a random walk with no loop closure: the map (VIO frame) and motion's
# frame part by ~1 cm per 10 s (up to 30 cm in a 10-minute soak). Vision answers in motion's frame
# (vision_pc/alignment.py), so the soak walks with it; before that, a fall after 13 m.
# `--no-vio-drift` walks without it
NO_DRIFT_TOML = """# stepstone soak: the simulated VIO without drift (its white noise stays)
[camera.vio]
pos_drift_m_per_sqrt_s = 0.0
yaw_drift_rad_per_sqrt_s = 0.0
"""
_DETAIL = re.compile(r"(\w+)=(-?[0-9.]+)")


FLAT_SPEED_MPS = 0.6  # the built-in flat course's hints: 0.30 m per footstep, 0.5 s per step


def soak_course(
    minutes: float, seed: int = 0, margin: float = 1.5, terrain: str = "stones"
) -> dict[str, Any]:
    """A course (course JSON, INTERFACES.md §2) long enough for `minutes` of walking.

    `terrain` "flat": one slab 2 m wide (the built-in flat course, lengthened; 0.5 s steps).
    "stones": stones alternate left/right at y = ±0.125 m, 0.30 m apart per footstep, 0.30-0.32 x 0.20 m,
    yaw ±0.03 rad, tops ±2 cm, x ±1 cm, y ±3 mm (per `seed`): every gap >= 3 cm, within the ranges of the
    built-in stepping-stones. A pit floor 0.6 m below; start and end slabs."""
    if terrain == "flat":
        length = max(4.0, minutes * 60.0 * FLAT_SPEED_MPS * margin)
        return {
            "name": f"soak-flat-{minutes:g}min",
            "start": {"x": 0.0, "y": 0.0, "yaw": 0.0},
            "goal": {"x": length - 2.0, "y": 0.0},  # 1 m before the end of the slab
            "blocks": [
                {
                    "id": "ground",
                    "center": [length / 2 - 1.0, 0.0, -0.05],
                    "size": [length, 2.0, 0.1],
                }
            ],
            "hints": {"stride_m": STONE_SPACING_M, "step_time_s": 0.5},
        }
    if terrain != "stones":
        raise ValueError(f"terrain must be 'stones' or 'flat', got {terrain!r}")
    rng = np.random.default_rng(seed)
    n = max(8, int(math.ceil(minutes * 60.0 * NOMINAL_SPEED_MPS * margin / STONE_SPACING_M)))
    blocks: list[dict[str, Any]] = [
        {"id": "start", "center": [-0.235, 0.0, -0.05], "size": [0.73, 0.8, 0.1]}
    ]
    x_first = 0.34
    for i in range(n):
        y = 0.125 if i % 2 == 0 else -0.125
        top = float(rng.uniform(-0.02, 0.02))
        blocks.append(
            {
                "id": f"s{i + 1}",
                "center": [
                    x_first + STONE_SPACING_M * i + float(rng.uniform(-0.01, 0.01)),
                    y + float(rng.uniform(-0.003, 0.003)),
                    top - 0.05,
                ],
                "size": [float(rng.uniform(0.30, 0.32)), 0.20, 0.1],
                "yaw": float(rng.uniform(-0.03, 0.03)),
            }
        )
    x_end = x_first + STONE_SPACING_M * (n - 1) + 0.22
    blocks.append({"id": "end", "center": [x_end + 0.45, 0.0, -0.05], "size": [0.9, 0.8, 0.1]})
    return {
        "name": f"soak-{minutes:g}min",
        "floor_z": -0.6,
        "start": {"x": 0.0, "y": 0.0, "yaw": 0.0},
        "goal": {"x": x_end + 0.2, "y": 0.0},
        "blocks": blocks,
        "hints": {"stride_m": STONE_SPACING_M, "step_time_s": 0.8},
    }


def rss_kb(pid: int) -> int | None:
    """Resident set size of `pid` [kB] from /proc/<pid>/status (None if it is gone)."""
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1])
    except (OSError, ValueError, IndexError):
        return None
    return None


def log_files(first: Path) -> list[Path]:
    """The rotated set of `first` on disk, in order (first file, then its numbered parts)."""
    if not first.exists():
        return []
    parts = []
    for p in first.parent.glob(f"{first.stem}.*{first.suffix}"):
        m = PART_RE.match(p.name)
        if m and m["stem"] == first.stem:
            parts.append((int(m["k"]), p))
    return [first, *(p for _, p in sorted(parts))]


def _bytes(files: list[Path]) -> int:
    total = 0
    for p in files:
        try:
            total += p.stat().st_size
        except OSError:
            pass
    return total


class MotionWatch:
    """The motion process's newest Status detail (ticks, overruns, steps, ...) over the bus."""

    def __init__(self, ports: dict[str, int], robot: str):
        eps = tuple(f"tcp/127.0.0.1:{p}" for p in ports.values())
        self.session = open_session(
            BusConfig(mode="peer", connect=eps, listen=("tcp/127.0.0.1:0",))
        )
        self.board = StatusBoard(self.session, Keys.for_robot(robot))

    def counters(self) -> dict[str, float]:
        st = self.board.latest().get("motion")
        if st is None:
            return {}
        return {k: float(v) for k, v in _DETAIL.findall(st[0].detail)}

    def close(self) -> None:
        self.board.close()
        self.session.close()


def _window_mean(ts: np.ndarray, vs: np.ndarray, lo: float, hi: float) -> float | None:
    m = (ts >= lo) & (ts <= hi) & np.isfinite(vs)
    return float(vs[m].mean()) if m.any() else None


def build_report(
    samples: list[dict[str, Any]],
    duration_s: float,
    *,
    summary: dict | None,
    log_first: Path,
    bound_bytes: int | None,
    max_growth_pct: float,
    exits: dict[str, int | None],
    course: dict[str, Any],
) -> dict[str, Any]:
    """The soak report from the samples (pure: numbers in, JSON-able dict out)."""
    ts = np.array([s["t_s"] for s in samples], dtype=float)
    window = min(60.0, duration_s / 3.0)
    memory: dict[str, Any] = {}
    for name in PROCESSES:
        vs = np.array([s["rss_kb"].get(name) or np.nan for s in samples], dtype=float) / 1024.0
        first = _window_mean(ts, vs, 0.0, window)
        last = _window_mean(ts, vs, duration_s - window, duration_s)
        memory[name] = {
            "first_window_mb": None if first is None else round(first, 1),
            "last_window_mb": None if last is None else round(last, 1),
            "growth_pct": None
            if not first or last is None
            else round(100.0 * (last - first) / first, 2),
            "max_mb": None if not np.isfinite(vs).any() else round(float(np.nanmax(vs)), 1),
            "samples": int(np.isfinite(vs).sum()),
        }
    # overruns per minute from the motion's cumulative counters
    per_min = []
    cum = [
        (
            s["t_s"],
            s["motion"].get("ticks"),
            s["motion"].get("overruns"),
            s["motion"].get("skipped"),
        )
        for s in samples
        if s["motion"].get("ticks") is not None
    ]
    n_min = int(math.ceil(duration_s / 60.0 - 1e-9))
    for k in range(n_min):
        lo, hi = 60.0 * k, min(60.0 * (k + 1), duration_s)
        inside = [c for c in cum if lo < c[0] <= hi + 1e-6]
        before = [c for c in cum if c[0] <= lo]
        if not inside:
            continue
        a = before[-1] if before else (lo, 0.0, 0.0, 0.0)
        b = inside[-1]
        ticks, over, skipped = b[1] - a[1], b[2] - a[2], b[3] - a[3]
        per_min.append(
            {
                "minute": k + 1,
                "seconds": round(b[0] - a[0], 1),
                "ticks": int(ticks),
                "overruns": int(over),
                "skipped_ticks": int(skipped),
                "overrun_rate": round(over / ticks, 5) if ticks else None,
            }
        )
    rates = [m["overrun_rate"] for m in per_min if m["overrun_rate"] is not None]
    half = len(rates) // 2
    files = log_files(log_first)
    log_bytes_max = max((s["log_bytes"] for s in samples), default=0)
    steps = (summary or {}).get("steps", [])
    fell = (summary or {}).get("result") == "fell"
    growths = [m["growth_pct"] for m in memory.values()]
    checks = {
        "memory_growth_within_pct": all(g is not None and g <= max_growth_pct for g in growths),
        "no_fall": summary is not None and not fell,
        "log_within_bound": bound_bytes is None or log_bytes_max <= bound_bytes,
        "processes_alive_throughout": all(all(s["alive"].values()) for s in samples),
        "walked": len(steps) > 0,
    }
    return {
        "duration_s": round(duration_s, 1),
        "window_s": round(window, 1),
        "course": {
            "name": course["name"],
            "blocks": len(course["blocks"]),
            "goal_x_m": course["goal"]["x"],
        },
        "memory": memory,
        "max_growth_pct": max_growth_pct,
        "overruns_per_minute": per_min,
        "overrun_rate": {
            "mean": round(float(np.mean(rates)), 5) if rates else None,
            "first_half_mean": round(float(np.mean(rates[:half])), 5) if half else None,
            "second_half_mean": round(float(np.mean(rates[half:])), 5) if half else None,
            "max_minute": round(max(rates), 5) if rates else None,
        },
        "log": {
            "first_file": str(log_first),
            "files": [str(p) for p in files],
            "bytes_on_disk_final": _bytes(files),
            "bytes_on_disk_max_sampled": log_bytes_max,
            "bound_bytes": bound_bytes,
            "files_at_end_of_run": ((summary or {}).get("motion") or {}).get("log_files"),
        },
        "walk": {
            "result": (summary or {}).get("result"),
            "steps": len(steps),
            "distance_m": (summary or {}).get("distance_m"),
            "mean_speed_mps": (summary or {}).get("mean_speed_mps"),
            "loop": (summary or {}).get("loop"),
            "latency_ms": (summary or {}).get("latency_ms"),
            "motion": {
                k: v
                for k, v in ((summary or {}).get("motion") or {}).items()
                if k
                in (
                    "plans_received",
                    "plans_refused",
                    "plans_failed",
                    "requests",
                    "requests_unanswered",
                    "stop_reason",
                    "fall_reason",
                    "skipped_ticks",
                    "footsteps_rejected",
                    "footsteps_decode_failures",
                    "log_bytes",
                )
            },
        },
        "exit_codes": exits,
        "samples": samples,
        "checks": checks,
        "ok": all(checks.values()),
    }


def _pump(proc: subprocess.Popen, path: Path, quiet: bool) -> threading.Thread:
    def run() -> None:
        assert proc.stdout is not None
        with open(path, "w") as f:
            for line in proc.stdout:
                f.write(line)
                f.flush()
                if not quiet and line.startswith("[motion]") and "warning" in line:
                    sys.stdout.write(line)
                    sys.stdout.flush()

    t = threading.Thread(target=run, daemon=True)
    t.start()
    return t


def _stop(proc: subprocess.Popen, sig: int) -> int | None:
    if proc.poll() is None:
        try:
            proc.send_signal(sig)
            proc.wait(STOP_GRACE_S * 4)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(STOP_GRACE_S)
        except ProcessLookupError:
            pass
    return proc.returncode


def main(ns: argparse.Namespace) -> int:
    """Entry point of `stepstone soak` (arguments: deploy/cli.py)."""
    if not (ns.minutes > 0 and math.isfinite(ns.minutes)) or ns.sample_s <= 0:
        print("stepstone soak: --minutes and --sample-s must be > 0", file=sys.stderr)
        return EXIT_BAD_INPUT
    out = Path(ns.out or f"runs/soak-{time.strftime('%Y%m%dT%H%M%S', time.gmtime())}")
    out.mkdir(parents=True, exist_ok=True)
    course = soak_course(ns.minutes, ns.seed, terrain=getattr(ns, "terrain", "stones"))
    course_path = out / "soak-course.json"
    course_path.write_text(json.dumps(course, indent=1))
    load_course(str(course_path), ns.seed)  # refuse a bad course before anything starts
    config = ns.config
    if config is None and getattr(ns, "no_vio_drift", False):
        config = str(out / "soak-config.toml")
        Path(config).write_text(NO_DRIFT_TOML)
    duration_s = ns.minutes * 60.0
    log_first = out / "soak.mcap"
    for old in log_files(log_first):
        old.unlink()
    summary_path = out / "summary.json"
    robot = ns.robot or f"soak{os.getpid()}"
    run_ns = argparse.Namespace(
        course=str(course_path),
        seed=ns.seed,
        mode="realtime",
        robot=robot,
        config=config,
        log_depth=0,
        timeout=duration_s * 3 + 60.0,
        viewer=False,
        motion_core=ns.motion_core,
        fifo=ns.fifo,
        log_rotate_mb=ns.log_rotate_mb,
        log_rotate_s=None,
        log_keep=ns.log_keep,
    )
    cmds = process_commands(run_ns, str(summary_path), str(log_first))
    ports = {n: int(c[c.index("--listen") + 1].rsplit(":", 1)[1]) for n, c in cmds.items()}
    env = child_env()
    bound = None
    if ns.log_rotate_mb and ns.log_keep:
        bound = int(ns.log_keep * (ns.log_rotate_mb * 1e6 + 256 * 1024))  # + one chunk and index
    procs: dict[str, subprocess.Popen] = {}
    pumps = []
    samples: list[dict[str, Any]] = []
    watch = None
    exits: dict[str, int | None] = {}
    try:
        start_processes(cmds, env, ns.vision_core, procs, "soak")
        for name, p in procs.items():
            pumps.append(_pump(p, out / f"{name}.out", ns.quiet))
        watch = MotionWatch(ports, robot)
        print(
            f"[soak] {duration_s / 60:.1f} min of realtime walking on {course['name']} "
            f"({len(course['blocks'])} blocks); log {log_first} rotated at "
            f"{ns.log_rotate_mb} MB, {ns.log_keep} files kept; report in {out}",
            flush=True,
        )
        t_walk = None
        deadline_start = time.monotonic() + 120.0
        while t_walk is None:  # the clock starts when the motion loop runs
            c = watch.counters()
            if c.get("ticks", 0) > 0:
                t_walk = time.monotonic()
            elif time.monotonic() > deadline_start or procs["motion"].poll() is not None:
                print("[soak] the motion process did not start walking", flush=True)
                return EXIT_FAILED
            else:
                time.sleep(0.2)
        next_sample = t_walk
        while True:
            now = time.monotonic()
            t = now - t_walk
            if now >= next_sample:
                next_sample += ns.sample_s
                alive = {n: p.poll() is None for n, p in procs.items()}
                s = {
                    "t_s": round(t, 2),
                    "rss_kb": {n: rss_kb(p.pid) for n, p in procs.items()},
                    "motion": watch.counters(),
                    "alive": alive,
                    "log_bytes": _bytes(log_files(log_first)),
                    "log_files": len(log_files(log_first)),
                }
                samples.append(s)
                m, r = s["motion"], s["rss_kb"]
                print(
                    f"[soak] {t / 60:5.2f}/{ns.minutes:g} min  steps {int(m.get('steps', 0)):4d}  "
                    f"x={m.get('x', 0):6.2f} m  overruns {int(m.get('overruns', 0))} / "
                    f"{int(m.get('ticks', 0))} ticks  RSS MB "
                    + " ".join(f"{n} {(r[n] or 0) / 1024:.0f}" for n in PROCESSES)
                    + f"  log {s['log_bytes'] / 1e6:.1f} MB in {s['log_files']} files",
                    flush=True,
                )
                if not all(alive.values()):
                    print(f"[soak] a process exited: {alive}", flush=True)
                    break
            if t >= duration_s:
                break
            time.sleep(max(0.0, min(next_sample - time.monotonic(), duration_s - t, 1.0)))
        duration_s = min(duration_s, time.monotonic() - t_walk)
    except KeyboardInterrupt:
        print("[soak] interrupted", flush=True)
    finally:
        if "motion" in procs:
            exits["motion"] = _stop(procs["motion"], signal.SIGINT)
        for name in ("vision", "camera"):
            if name in procs:
                exits[name] = _stop(procs[name], signal.SIGTERM)
        if watch is not None:
            watch.close()
        for t_ in pumps:
            t_.join(2.0)
    try:
        summary = json.loads(summary_path.read_text())
    except (OSError, json.JSONDecodeError):
        summary = None
    report = build_report(
        samples,
        duration_s,
        summary=summary,
        log_first=log_first,
        bound_bytes=bound,
        max_growth_pct=ns.max_growth_pct,
        exits=exits,
        course=course,
    )
    (out / "soak-report.json").write_text(json.dumps(report, indent=1))
    mem = " ".join(
        f"{n} {v['first_window_mb']}->{v['last_window_mb']} MB ({v['growth_pct']:+.1f} %)"
        if v["growth_pct"] is not None
        else f"{n} -"
        for n, v in report["memory"].items()
    )
    orate = report["overrun_rate"]
    print(
        f"[soak] done: {report['duration_s'] / 60:.1f} min, {report['walk']['steps']} steps, "
        f"result {report['walk']['result']}; memory {mem}; overrun rate/min mean {orate['mean']} "
        f"(first half {orate['first_half_mean']}, second {orate['second_half_mean']}); log "
        f"{report['log']['bytes_on_disk_final'] / 1e6:.1f} MB in {len(report['log']['files'])} files"
        f" (bound {None if bound is None else round(bound / 1e6, 1)} MB); checks "
        f"{'OK' if report['ok'] else report['checks']}",
        flush=True,
    )
    print(f"[soak] report: {out / 'soak-report.json'}", flush=True)
    return EXIT_OK if report["ok"] else EXIT_FAILED
