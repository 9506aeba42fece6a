"""The `stepstone` command line (INTERFACES.md §1). Each subcommand is a thin shell over a package.

Every project import here is lazy, inside the subcommand that needs it: `stepstone --help` and a
bad flag answer without loading MuJoCo or numba.

Exit codes: 0 success, 1 fell / timeout / stopped, 2 bad input.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2


def _courses(ns: argparse.Namespace) -> int:
    """List the built-in courses and random families; with --course/--out, write one as JSON."""
    from pathlib import Path

    from sim.catalog import load_course
    from sim.course import Course
    from sim.courses import BUILTIN, RANDOM_FAMILIES
    from sim.courses.random_families import DESCRIPTIONS

    def bad(msg: str) -> int:
        print(f"stepstone courses: {msg}", file=sys.stderr)
        return EXIT_BAD_INPUT

    if ns.seed < 0:
        return bad(f"--seed must be >= 0, got {ns.seed}")
    if ns.course is None and ns.out is None:
        for name, fn in BUILTIN.items():
            c = fn(0)
            print(
                f"{name:18s} {len(c.blocks):3d} blocks  goal x={c.goal[0]:.2f} m  {len(c.events)} events"
            )
        for name in RANDOM_FAMILIES:
            print(f"{name:18s} random family: {DESCRIPTIONS[name]}")
        return EXIT_OK
    if ns.course is None:
        return bad("--course NAME is needed with --out")
    if ns.course not in BUILTIN and ns.course not in RANDOM_FAMILIES:
        return bad(
            f"--course: unknown course {ns.course!r} (built-in: {', '.join(BUILTIN)}; random "
            f"families: {', '.join(RANDOM_FAMILIES)})"
        )
    course = load_course(ns.course, ns.seed)
    doc = course.to_json()
    doc["name"] = f"{ns.course}-seed{ns.seed}"
    default = Course("", (), (0.0, 0.0, 0.0), (0.0, 0.0))
    hints = {
        k: getattr(course, k)
        for k in ("stride_m", "step_time_s", "step_width_m")
        if getattr(course, k) != getattr(default, k)
    }
    if hints:  # a built-in's own cadence
        doc["hints"] = hints
    text = json.dumps(doc, indent=1) + "\n"
    if ns.out is None or ns.out == "-":
        sys.stdout.write(text)
        return EXIT_OK
    try:
        Path(ns.out).write_text(text)
    except OSError as e:
        return bad(f"--out: cannot write {ns.out}: {e}")
    print(f"wrote {ns.course} (seed {ns.seed}): {len(course.blocks)} blocks -> {ns.out}")
    return EXIT_OK


BENCHES: dict[str, tuple[str, str]] = {
    "planner": ("vision_pc.planner_bench", "bench_planner"),
    "mapping": ("vision_pc.mapping_bench", "bench_mapping"),
    "loop": ("motion_pc.loop_bench", "bench_loop"),
    "link": ("shared.link_bench", "bench_link"),
    "logging": ("shared.recorder_bench", "bench_logging_overhead"),
    "host": ("shared.host_stalls", "bench_host"),
}


def _bench(ns: argparse.Namespace) -> int:
    import importlib

    if ns.n is not None and ns.n < 1:
        print(f"stepstone bench: -n must be >= 1 (samples), got {ns.n}", file=sys.stderr)
        return EXIT_BAD_INPUT
    if ns.seed < 0:
        print(f"stepstone bench: --seed must be >= 0, got {ns.seed}", file=sys.stderr)
        return EXIT_BAD_INPUT
    names = list(BENCHES) if ns.which == "all" else [ns.which]
    out: dict[str, object] = {}
    for name in names:
        mod, fn = BENCHES[name]
        kwargs = {"seed": ns.seed}
        if ns.n:
            kwargs["n"] = ns.n
        if name == "mapping" and ns.reference:
            kwargs["reference"] = True
        if not ns.json:
            print(f"bench {name} ...", file=sys.stderr, flush=True)
        out[name] = getattr(importlib.import_module(mod), fn)(**kwargs)
        if not ns.json:
            print(f"  {name}: {json.dumps(out[name])}", flush=True)
    if ns.json:
        print(json.dumps(out, indent=1))
    return EXIT_OK


def _motion(ns: argparse.Namespace) -> int:
    """`stepstone motion`, given the realtime hook for its loop thread (motion imports no deploy)."""
    from deploy.realtime import apply_realtime_flags
    from motion_pc.node import main

    return main(ns, apply_realtime=apply_realtime_flags)


def _lazy(module: str, func: str = "main") -> Callable[[argparse.Namespace], int]:
    def run(ns: argparse.Namespace) -> int:
        import importlib

        return getattr(importlib.import_module(module), func)(ns)

    return run


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="stepstone", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)

    s = sub.add_parser(
        "courses", help="list built-in courses and random families; write one as course JSON"
    )
    s.add_argument("--course", default=None, help="a built-in course or random family name")
    s.add_argument("--seed", type=int, default=0, help="the course's seed (>= 0)")
    s.add_argument("--out", default=None, help="write the course JSON here (- or none: stdout)")
    s.set_defaults(func=_courses)

    s = sub.add_parser("walk", help="motion side alone: walk fixed footsteps without vision")
    s.add_argument("--course", required=True, help="built-in course name or course JSON file")
    s.add_argument(
        "--steps",
        type=int,
        default=None,
        help="walk N straight footsteps instead of the course's footholds",
    )
    s.add_argument("--stride", type=float, default=None, help="forward advance per footstep [m]")
    s.add_argument(
        "--step-time",
        type=float,
        default=None,
        help="duration of one step, single + double support [s]",
    )
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--summary", default=None, help="write the summary JSON here")
    s.add_argument("--timeout", type=float, default=None, help="sim-time limit [s]")
    s.add_argument("--mode", choices=["lockstep", "realtime"], default="lockstep")
    s.add_argument("--config", default=None, help="controller config TOML")
    s.add_argument("--viewer", action="store_true", help="open the MuJoCo viewer (needs a display)")
    s.set_defaults(func=_lazy("motion_pc.walk"))

    def bus_args(sp: argparse.ArgumentParser) -> None:
        from shared.bus import add_bus_args

        add_bus_args(sp)

    def realtime_args(sp: argparse.ArgumentParser) -> None:
        g = sp.add_argument_group(
            "real-time (deploy/realtime.py; a warning, never an error, where not permitted)"
        )
        g.add_argument(
            "--core",
            type=int,
            default=None,
            metavar="N",
            help="pin every thread of the motion process to CPU N",
        )
        g.add_argument(
            "--fifo",
            type=int,
            default=None,
            metavar="PRIO",
            help="run the 500 Hz loop's thread SCHED_FIFO at PRIO (1..99), memory locked",
        )
        g.add_argument("--no-mlock", action="store_true", help="with --fifo: do not mlockall()")

    def log_rotation_args(sp: argparse.ArgumentParser) -> None:
        g = sp.add_argument_group(
            "log rotation (each file a complete MCAP: LOG, LOG-stem.0001.mcap, ...)"
        )
        g.add_argument(
            "--log-rotate-mb",
            type=float,
            default=None,
            metavar="MB",
            help="start a new log file when the current one reaches MB megabytes",
        )
        g.add_argument(
            "--log-rotate-s",
            type=float,
            default=None,
            metavar="S",
            help="start a new log file every S seconds (wall clock)",
        )
        g.add_argument(
            "--log-keep",
            type=int,
            default=None,
            metavar="N",
            help="keep at most N log files: the first one and the newest N-1",
        )

    def run_args(sp: argparse.ArgumentParser, default_mode: str) -> None:
        sp.add_argument("--course", required=True, help="built-in course name or course JSON file")
        sp.add_argument("--mode", choices=["realtime", "lockstep"], default=default_mode)
        sp.add_argument("--seed", type=int, default=0)
        sp.add_argument("--config", default=None, help="config TOML")
        sp.add_argument(
            "--noise-draw",
            type=int,
            default=0,
            metavar="K",
            help="another draw of the camera's depth noise, K > 0 (0: the seed's own)",
        )

    s = sub.add_parser(
        "run", help="motion, vision and camera processes on this host, walking a course"
    )
    run_args(s, "realtime")
    s.add_argument(
        "--log", default=None, help="MCAP log path (default runs/<course>-seed<N>-<time>.mcap)"
    )
    s.add_argument("--no-log", action="store_true", help="write no MCAP log")
    s.add_argument(
        "--log-depth", type=int, default=0, metavar="N", help="log every N-th depth frame (replay)"
    )
    s.add_argument("--summary", default=None, help="summary JSON path")
    s.add_argument("--timeout", type=float, default=None, help="sim-time limit [s]")
    s.add_argument("--viewer", action="store_true")
    s.add_argument("--robot", default="gazelle")
    s.add_argument("--quiet", action="store_true", help="only the motion process's progress")
    s.add_argument(
        "--motion-core",
        type=int,
        default=None,
        metavar="N",
        help="pin the motion process to CPU N (stepstone motion --core)",
    )
    s.add_argument(
        "--vision-core",
        type=int,
        default=None,
        metavar="N",
        help="pin the vision and camera processes to CPU N",
    )
    s.add_argument(
        "--fifo",
        type=int,
        default=None,
        metavar="PRIO",
        help="the motion loop SCHED_FIFO at PRIO (stepstone motion --fifo)",
    )
    log_rotation_args(s)
    s.set_defaults(func=_lazy("deploy.launcher", "run_main"))

    s = sub.add_parser("motion", help="the Motion PC process: MuJoCo world + 500 Hz loop")
    run_args(s, "realtime")
    s.add_argument("--log", default=None)
    s.add_argument("--summary", default=None)
    s.add_argument("--timeout", type=float, default=None)
    s.add_argument("--viewer", action="store_true")
    s.add_argument(
        "--wait-peers", type=float, default=30.0, help="wait this long for vision and camera [s]"
    )
    s.add_argument(
        "--log-depth",
        type=int,
        default=0,
        metavar="N",
        help="also log every N-th depth frame (for `stepstone replay`); 0 = none",
    )
    log_rotation_args(s)
    realtime_args(s)
    bus_args(s)
    s.set_defaults(func=_motion)

    s = sub.add_parser("vision", help="the Vision PC process: depth -> map -> footstep planner")
    run_args(s, "realtime")
    s.add_argument("--no-replan", action="store_true", help="plan at single-support start only")
    bus_args(s)
    s.set_defaults(func=_lazy("vision_pc.node"))

    s = sub.add_parser("camera", help="the simulated depth camera + VIO process")
    run_args(s, "realtime")
    bus_args(s)
    s.set_defaults(func=_lazy("sim.camera_node"))

    s = sub.add_parser("stop", help="an operator's stop: motion finishes its step and stands")
    s.add_argument("--reason", default="operator stop", help="logged with the stop")
    s.add_argument("--sender", default=None, help="the name logged (default operator@user@host)")
    bus_args(s)
    s.set_defaults(func=_lazy("deploy.operator"))

    s = sub.add_parser("soak", help="long realtime walk: memory growth, overrun rate, log rotation")
    s.add_argument("--minutes", type=float, default=10.0, help="wall-clock walking time [min]")
    s.add_argument(
        "--terrain",
        choices=["stones", "flat"],
        default="stones",
        help="a long stepping-stone course, or a long flat slab",
    )
    s.add_argument("--out", default=None, help="folder for the report, logs and outputs")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--config", default=None, help="config TOML")
    s.add_argument("--robot", default=None, help="robot name (default: soak<pid>)")
    s.add_argument("--sample-s", type=float, default=5.0, help="sampling period [s]")
    s.add_argument("--log-rotate-mb", type=float, default=10.0, metavar="MB")
    s.add_argument("--log-keep", type=int, default=4, metavar="N")
    s.add_argument(
        "--max-growth-pct",
        type=float,
        default=5.0,
        help="memory growth allowed, last window vs first [%%]",
    )
    s.add_argument("--motion-core", type=int, default=None, metavar="N")
    s.add_argument("--vision-core", type=int, default=None, metavar="N")
    s.add_argument("--fifo", type=int, default=None, metavar="PRIO")
    s.add_argument(
        "--no-vio-drift",
        action="store_true",
        help="walk with the simulated VIO's drift off (default: the camera's configured VIO, drift on)",
    )
    s.add_argument(
        "--vio-drift",
        action="store_true",
        help="keep the simulated VIO's drift (the default; kept for older scripts)",
    )
    s.add_argument("--quiet", action="store_true")
    s.set_defaults(func=_lazy("deploy.soak"))

    s = sub.add_parser("eval", help="run N seeds in lockstep and print the success table")
    s.add_argument(
        "--course",
        required=True,
        action="append",
        help="course name, random family or file; repeat it or separate with commas",
    )
    s.add_argument("--seeds", type=int, default=5)
    s.add_argument("--first-seed", type=int, default=0)
    s.add_argument(
        "--noise-draws",
        type=int,
        default=1,
        metavar="K",
        help="run every seed with K draws of the depth noise (0..K-1) and count the seeds that "
        "walk in all of them",
    )
    s.add_argument("--jobs", type=int, default=1, help="runs at once on this host")
    s.add_argument(
        "--cluster",
        default=None,
        metavar="ADDRESS",
        help="run on a Ray cluster (stepstone[cluster])",
    )
    s.add_argument("--report", default=None, metavar="DIR", help="write eval.md/.json/.png here")
    s.add_argument("--config", default=None, help="config TOML for every run")
    s.add_argument("--json", action="store_true")
    s.add_argument("--timeout", type=float, default=None)
    s.set_defaults(func=_lazy("deploy.evaluate"))

    s = sub.add_parser("analyze", help="latency and gait analysis of a log")
    s.add_argument("log")
    s.add_argument("--json", action="store_true")
    s.add_argument("--plots", default=None, help="write PNG plots into this folder")
    s.set_defaults(func=_lazy("deploy.analyze"))

    s = sub.add_parser("replay", help="re-run the vision pipeline on a log's depth frames")
    s.add_argument("log")
    s.add_argument("--json", action="store_true")
    s.set_defaults(func=_lazy("vision_pc.replay"))

    s = sub.add_parser(
        "map",
        help="a depth recording (16-bit PNG + intrinsics, or a PLY/PCD cloud) -> the steppable "
        "map as a coloured point cloud",
    )
    from deploy.map_command import add_map_args

    add_map_args(s)
    s.set_defaults(func=_lazy("deploy.map_command"))

    s = sub.add_parser("bench", help="micro-benchmarks (INTERFACES.md §4)")
    s.add_argument("which", nargs="?", default="all", choices=[*BENCHES, "all"])
    s.add_argument("--json", action="store_true")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("-n", type=int, default=None, help="samples (default: each benchmark's own)")
    s.add_argument(
        "--reference",
        action="store_true",
        help="mapping: also run the plain open3d pipeline on the same frames, and the ratio",
    )
    s.set_defaults(func=_bench)
    return p


def main(argv: list[str] | None = None) -> int:
    import os

    os.environ.setdefault("MUJOCO_GL", "egl")  # offscreen GL for the depth camera (no display here)
    parser = build_parser()
    ns = parser.parse_args(argv)
    from sim.course import CourseError

    try:
        return int(ns.func(ns) or 0)
    except CourseError as e:
        print(f"stepstone: bad course: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("stepstone: interrupted", file=sys.stderr)
        return EXIT_FAILED
    except BrokenPipeError:  # whoever read our output is gone (a launcher killed with SIGKILL)
        sys.stdout = sys.stderr = open(os.devnull, "w")  # noqa: SIM115 - until the process ends
        return EXIT_FAILED


def entry() -> None:
    """The `stepstone` executable and `python -m deploy.cli`: `main`, then leave the process even if
    foreign threads linger (`_leave`). In-process callers (tests) call `main` and are not exited."""
    sys.exit(_leave(main()))


def _leave(code: int, grace_s: float = 2.0) -> int:
    """`code`, once the non-daemon threads have ended; if some are still alive after `grace_s`, exit
    at once with `code` (os._exit, after flushing stdout/stderr).

    zenoh-python runs Python callbacks on its own non-daemon threads, which end only when their
    subscriber is dropped: a process whose shutdown path was cut short (e.g. its stdout pipe closed
    when the launcher was SIGKILLed) would otherwise hang at interpreter exit forever (seen: a
    motion process alive 40 min after its run)."""
    import os
    import threading
    import time

    main = threading.main_thread()
    others = [t for t in threading.enumerate() if t is not main and not t.daemon]
    deadline = time.monotonic() + grace_s
    for t in others:
        t.join(max(0.0, deadline - time.monotonic()))
    if any(t.is_alive() for t in others):
        for f in (sys.stdout, sys.stderr):
            try:
                f.flush()
            except (OSError, ValueError):
                pass
        os._exit(code)
    return code


if __name__ == "__main__":
    entry()
