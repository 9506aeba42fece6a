"""`stepstone eval`: seeds of one or more courses in lockstep, each a full three-process `stepstone run`.

Every (course, seed) is one task: a `stepstone run --mode lockstep` process tree of its own (its own
free ports and key prefix, so tasks never hear each other), run `--jobs` at a time on this host or as
tasks of a Ray cluster (`--cluster ADDRESS`, the optional extra `stepstone[cluster]`). Lockstep runs
are deterministic, so a seed gives the same result alone, beside another run, or on another machine.

The report (stdout, `--json`, and `--report DIR`: eval.md, eval.json, eval.png) gives per course
family the success rate, the mean speed of the completed runs and the worst edge margin, and every
failure with its cause: the planner's failure reason, a fall (where, which step, which phase), a stop
(why), or a landing off its block. Progress (runs done / total, failures so far, ETA) goes to stderr.
Exit 0 only if every run completed with every landing on a block.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import dataclasses
import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from deploy.config_check import check_config
from deploy.launcher import child_preexec
from sim.catalog import load_course
from sim.course import CourseError

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2
STOP_WAIT_S = 15.0  # how long the runs in flight get to stop after eval is interrupted

# the run processes of this host's tasks in flight, and whether eval is stopping (`interrupt`)
_LIVE: set[subprocess.Popen] = set()
_LIVE_LOCK = threading.Lock()
_STOPPING = threading.Event()


class Interrupted(Exception):
    """SIGTERM or SIGINT during `evaluate`: the runs in flight were stopped."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum
        self.rows: list[dict[str, Any]] = []  # the runs finished before it (`run_local`)


@dataclasses.dataclass(frozen=True)
class Task:
    """One lockstep run: a course (built-in name, random family or file) and a seed."""

    course: str
    seed: int
    timeout_s: float | None = None
    config: str | None = None
    mode: str = "lockstep"  # eval's own runs are lockstep; tests also run realtime ones
    noise_draw: int = 0  # > 0: another draw of the depth noise (`stepstone run --noise-draw`)


def run_task(task: Task, workdir: str | None = None) -> dict[str, Any]:
    """Run `task` as its own `stepstone run` process tree; its summary with `wall_time_s` and
    `exit_code` (a record with result "error" when the run left no summary). Runs on whatever host
    calls it: a thread of this process, or a Ray worker."""
    with tempfile.TemporaryDirectory(prefix="stepstone-eval-", dir=workdir) as d:
        summary = Path(d) / "summary.json"
        cmd = [sys.executable, "-m", "deploy.cli", "run", "--course", task.course]
        cmd += ["--seed", str(task.seed), "--mode", task.mode, "--summary", str(summary)]
        cmd += ["--no-log", "--quiet"]
        if task.timeout_s is not None:
            cmd += ["--timeout", str(task.timeout_s)]
        if task.config is not None:
            cmd += ["--config", task.config]
        if task.noise_draw:
            cmd += ["--noise-draw", str(task.noise_draw)]
        t0 = time.monotonic()
        if _STOPPING.is_set():
            return _record(task, "interrupted before it started", 0.0, None)
        # the run gets SIGTERM if eval dies, even by SIGKILL: no run is left walking on its own
        proc = subprocess.Popen(
            cmd,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            preexec_fn=child_preexec(None, "eval"),
        )
        with _LIVE_LOCK:
            _LIVE.add(proc)
        try:
            out, err = proc.communicate()
        finally:
            with _LIVE_LOCK:
                _LIVE.discard(proc)
        wall = time.monotonic() - t0
        try:
            s = json.loads(summary.read_text())
        except (OSError, json.JSONDecodeError):
            tail = (out + err).strip().splitlines()[-5:]
            return _record(task, " | ".join(tail)[-500:] or "no summary", wall, proc.returncode)
    s["task_course"] = task.course
    s["noise_draw"] = task.noise_draw
    s["wall_time_s"] = round(wall, 2)
    s["exit_code"] = proc.returncode
    return s


def _record(task: Task, reason: str, wall: float, code: int | None) -> dict[str, Any]:
    """The record of a run that left no summary: result "error", the reason."""
    return {
        "course": task.course,
        "seed": task.seed,
        "result": "error",
        "steps": [],
        "mean_speed_mps": 0.0,
        "failure": {"kind": "error", "reason": reason},
        "task_course": task.course,
        "noise_draw": task.noise_draw,
        "wall_time_s": round(wall, 2),
        "exit_code": code,
    }


def interrupt(signum: int, _frame: Any = None) -> None:
    """Signal handler: stop the runs in flight (SIGTERM: each run stops its three processes),
    start no more, and raise `Interrupted` in the main thread, so that `evaluate` reports the runs
    done so far."""
    if _STOPPING.is_set():
        return  # already stopping: the first signal's stop goes on
    _STOPPING.set()
    with _LIVE_LOCK:
        live = list(_LIVE)
    for p in live:
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
    raise Interrupted(signum)


def failure_cause(run: dict[str, Any]) -> str | None:
    """One line saying why `run` did not complete cleanly; None if it did."""
    f = run.get("failure")
    if run.get("result") == "completed" and not f:
        return None
    f = f or {"kind": run.get("result"), "reason": None}
    kind = f.get("kind") or run.get("result")
    where = ""
    if "feet_mid_xy" in f:
        x, y = f["feet_mid_xy"]
        where = f" at step {f.get('step')}, {f.get('phase')} support, feet at ({x:.2f}, {y:.2f}) m"
        if f.get("swing_side"):
            where += f", {f['swing_side']} foot swinging"
    plan = f.get("last_plan_failure")
    planner = f"; planner: {plan['reason']} (t={plan['sim_time_s']:.2f} s)" if plan else ""
    off = f.get("steps_off_block") or []
    offs = f"; landings off their block: steps {off}" if off else ""
    if kind == "fell":
        return f"fell{where}: {f.get('reason')}{planner}{offs}"
    if kind == "stopped":
        return f"stopped{where}: {f.get('reason')}{planner}{offs}"
    if kind == "timeout":
        return f"timeout{where}{planner}{offs}"
    if kind == "off_block":
        return f"completed, but landings off their block: steps {off}"
    return f"{kind}: {f.get('reason')}"


def _worst_margin(runs: Iterable[dict[str, Any]]) -> float | None:
    m = [
        st["edge_margin_m"]
        for r in runs
        for st in r.get("steps", [])
        if st.get("edge_margin_m") is not None
    ]
    return round(min(m), 4) if m else None


def family_table(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """The success table of one course family's runs."""
    counts = {k: 0 for k in ("completed", "fell", "stopped", "timeout", "error")}
    for r in runs:
        counts[r["result"] if r["result"] in counts else "error"] += 1
    done = [r for r in runs if r["result"] == "completed"]
    clean = [r for r in done if failure_cause(r) is None]
    seeds = sorted({r["seed"] for r in runs})
    failed = {r["seed"] for r in runs if failure_cause(r) is not None}
    return {
        "runs": len(runs),
        **counts,
        "success": len(clean),
        "success_rate": round(len(clean) / len(runs), 4) if runs else 0.0,
        "mean_speed_mps": round(sum(r["mean_speed_mps"] for r in done) / len(done), 3)
        if done
        else 0.0,
        "mid_swing_replans": sum(
            sum(1 for st in r.get("steps", []) if st.get("replanned_mid_swing")) for r in runs
        ),
        "runs_with_mid_swing_replan": sum(
            1 for r in runs if any(st.get("replanned_mid_swing") for st in r.get("steps", []))
        ),
        "worst_edge_margin_m": _worst_margin(runs),
        "failures": [
            {"seed": r["seed"], "result": r["result"], "cause": failure_cause(r)}
            | ({"noise_draw": r["noise_draw"]} if r.get("noise_draw") else {})
            for r in runs
            if failure_cause(r) is not None
        ],
        # every draw of the depth noise each seed was run with (one without --noise-draws)
        "seeds": len(seeds),
        "seeds_clean_in_every_draw": len(seeds) - len(failed),
    }


def run_row(r: dict[str, Any]) -> dict[str, Any]:
    """What the report keeps of one run."""
    keys = ("seed", "noise_draw", "result", "mean_speed_mps", "distance_m", "sim_time_s")
    keys += ("wall_time_s",)
    steps = r.get("steps", [])
    return {k: r.get(k) for k in keys} | {
        "course": r.get("task_course", r.get("course")),
        "steps": len(steps),
        "mid_swing_replans": sum(1 for st in steps if st.get("replanned_mid_swing")),
        "worst_edge_margin_m": _worst_margin([r]),
        "cause": failure_cause(r),
        "failure": r.get("failure"),
    }


class Progress:
    """One stderr line per finished run: done / total, failures so far, ETA."""

    def __init__(self, total: int, out: Any = None, clock: Callable[[], float] = time.monotonic):
        self.total, self.done, self.failed = total, 0, 0
        self._out, self._clock = out, clock
        self._t0 = clock()

    def update(self, r: dict[str, Any]) -> str:
        self.done += 1
        cause = failure_cause(r)
        self.failed += cause is not None
        elapsed = self._clock() - self._t0
        left = self.total - self.done
        eta = f"ETA {_mmss(elapsed / self.done * left)}" if left else f"took {_mmss(elapsed)}"
        verdict = "ok" if cause is None else cause
        line = (
            f"[eval] {self.done}/{self.total} done, {self.failed} failed, {eta} | "
            f"{r.get('task_course', r.get('course'))} seed {r.get('seed')}"
            f"{f' draw {d}' if (d := r.get('noise_draw')) else ''}: {verdict}"
        )
        print(line, file=self._out or sys.stderr, flush=True)
        return line


def _mmss(s: float) -> str:
    s = max(0, int(round(s)))
    return f"{s // 60}m{s % 60:02d}s"


def run_local(
    tasks: list[Task], jobs: int, on_done: Callable[[dict[str, Any]], Any]
) -> list[dict[str, Any]]:
    """`jobs` runs at a time on this host; results in task order. On `Interrupted`, the runs
    finished before it, with the exception's `rows`."""
    out: list[dict[str, Any] | None] = [None] * len(tasks)
    pool = concurrent.futures.ThreadPoolExecutor(max_workers=jobs)
    futs = {pool.submit(run_task, t): i for i, t in enumerate(tasks)}
    try:
        for fut in concurrent.futures.as_completed(futs):
            r = fut.result()
            out[futs[fut]] = r
            on_done(r)
    except Interrupted as e:  # `interrupt` stopped the runs in flight; queued ones do not start
        _wait_live(STOP_WAIT_S)
        e.rows = [r for r in out if r is not None]
        raise
    finally:
        pool.shutdown(wait=False, cancel_futures=True)
    return [r for r in out if r is not None]


def _wait_live(timeout_s: float) -> None:
    """Wait for the runs in flight to exit; SIGKILL (of the run and so, by its death signal, of
    its processes) any still there after `timeout_s`."""
    end = time.monotonic() + timeout_s
    with _LIVE_LOCK:
        live = list(_LIVE)
    for p in live:
        try:
            p.wait(max(end - time.monotonic(), 0.01))
        except subprocess.TimeoutExpired:
            p.kill()


def run_cluster(
    tasks: list[Task], address: str, on_done: Callable[[dict[str, Any]], Any]
) -> list[dict[str, Any]]:
    """The same runs as tasks of an existing Ray cluster at `address` (each worker needs stepstone
    installed: `pip install stepstone[cluster]`); results in task order."""
    import ray  # lazy: the optional extra `stepstone[cluster]`

    ray.init(address=address, logging_level="ERROR", log_to_driver=False)
    try:
        remote = ray.remote(num_cpus=1)(run_task)
        refs = [remote.remote(t) for t in tasks]
        index = {r: i for i, r in enumerate(refs)}
        out: list[dict[str, Any] | None] = [None] * len(tasks)
        pending = list(refs)
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            r = ray.get(ready[0])
            out[index[ready[0]]] = r
            on_done(r)
    finally:
        ray.shutdown()
    return [r for r in out if r is not None]


def evaluate(
    courses: list[str],
    seeds: list[int],
    *,
    jobs: int = 1,
    cluster: str | None = None,
    timeout_s: float | None = None,
    config: str | None = None,
    progress_out: Any = None,
    noise_draws: int = 1,
) -> dict[str, Any]:
    """Run every course x seed (x noise draw 0..`noise_draws`-1); the report: per family tables,
    every run, how it was run."""
    tasks = [
        Task(c, s, timeout_s, config, noise_draw=d)
        for d in range(noise_draws)
        for c in courses
        for s in seeds
    ]
    prog = Progress(len(tasks), progress_out)
    t0 = time.monotonic()
    interrupted = None
    try:
        if cluster:
            rows = run_cluster(tasks, cluster, prog.update)
        else:
            rows = run_local(tasks, jobs, prog.update)
    except Interrupted as e:
        rows, interrupted = e.rows, signal.Signals(e.signum).name
    families = {c: family_table([r for r in rows if r["task_course"] == c]) for c in courses}
    rep = {
        "courses": courses,
        "seeds": seeds,
        "noise_draws": noise_draws,
        "jobs": jobs if not cluster else None,
        "cluster": cluster,
        "wall_s": round(time.monotonic() - t0, 2),
        "families": families,
        "runs": [run_row(r) for r in rows],
        # the signal that stopped the sweep early (its report holds the runs done), else None
        "interrupted": interrupted,
    }
    if len(courses) == 1:  # the single-course shape of earlier versions
        rep["course"], rep["table"] = courses[0], families[courses[0]]
    return rep


def text_report(rep: dict[str, Any]) -> str:
    lines = []
    for c, t in rep["families"].items():
        lines.append(
            f"{c}: {t['success']}/{t['runs']} completed cleanly ({t['fell']} fell, "
            f"{t['stopped']} stopped, {t['timeout']} timeout, {t['error']} error); mean speed "
            f"{t['mean_speed_mps']:.2f} m/s; worst edge margin {t['worst_edge_margin_m']} m; "
            f"mid-swing replans {t['mid_swing_replans']} (in {t['runs_with_mid_swing_replan']} runs)"
        )
        if rep.get("noise_draws", 1) > 1:
            lines.append(
                f"  {t['seeds_clean_in_every_draw']}/{t['seeds']} seeds completed cleanly in every "
                f"one of {rep['noise_draws']} noise draws"
            )
        lines += [f"  seed {f['seed']}{_draw(f)}: {f['cause']}" for f in t["failures"]]
    return "\n".join(lines)


def _draw(f: dict[str, Any]) -> str:
    return f" (noise draw {f['noise_draw']})" if f.get("noise_draw") else ""


def markdown_report(rep: dict[str, Any]) -> str:
    seeds = rep["seeds"]
    span = f"seeds {seeds[0]}-{seeds[-1]}" if seeds else "no seeds"
    how = f"cluster {rep['cluster']}" if rep["cluster"] else f"{rep['jobs']} at a time"
    out = [
        "# stepstone eval",
        "",
        f"Lockstep, {span}, {how}, {rep['wall_s']:.0f} s wall.",
        "",
    ]
    if rep.get("interrupted"):
        out += [f"**Interrupted** ({rep['interrupted']}): the {len(rep['runs'])} runs done.", ""]
    out += [
        "| course | success | fell | stopped | timeout | error | mean speed | worst edge margin |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for c, t in rep["families"].items():
        out.append(
            f"| {c} | {t['success']}/{t['runs']} | {t['fell']} | {t['stopped']} | {t['timeout']} "
            f"| {t['error']} | {t['mean_speed_mps']:.3f} m/s | {t['worst_edge_margin_m']} m |"
        )
    fails = [(c, f) for c, t in rep["families"].items() for f in t["failures"]]
    if rep.get("noise_draws", 1) > 1:
        out += ["", f"Every seed with {rep['noise_draws']} draws of the depth noise; seeds that "
                "completed cleanly in every draw:", ""]  # fmt: skip
        out += [
            f"- {c}: {t['seeds_clean_in_every_draw']}/{t['seeds']}"
            for c, t in rep["families"].items()
        ]
    out += ["", "## Failures", ""]
    out += [f"- {c} seed {f['seed']}{_draw(f)}: {f['cause']}" for c, f in fails] or ["None."]
    return "\n".join(out) + "\n"


def write_report(rep: dict[str, Any], folder: str | Path) -> list[Path]:
    """eval.md, eval.json and eval.png (success rate per course family) into `folder`."""
    d = Path(folder)
    d.mkdir(parents=True, exist_ok=True)
    md, js, png = d / "eval.md", d / "eval.json", d / "eval.png"
    md.write_text(markdown_report(rep))
    js.write_text(json.dumps(rep, indent=1) + "\n")
    import matplotlib  # lazy: plotting only when a report is written

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(rep["families"])
    rates = [100.0 * rep["families"][c]["success_rate"] for c in names]
    fig, ax = plt.subplots(figsize=(max(4.0, 1.2 * len(names) + 1.5), 3.2))
    bars = ax.bar(range(len(names)), rates, color="#3a7")
    for b, c in zip(bars, names, strict=True):
        t = rep["families"][c]
        ax.text(b.get_x() + b.get_width() / 2, b.get_height() + 1, f"{t['success']}/{t['runs']}",
                ha="center", fontsize=8)  # fmt: skip
    ax.set_xticks(range(len(names)), names, rotation=20, ha="right", fontsize=8)
    ax.set_ylim(0, 110)
    ax.set_ylabel("completed cleanly [%]")
    ax.set_title("stepstone eval: success per course family (lockstep)", fontsize=9)
    fig.tight_layout()
    fig.savefig(png, dpi=110)
    plt.close(fig)
    return [md, js, png]


def _check(ns: argparse.Namespace) -> tuple[list[str], str | None]:
    """The course list, or why the arguments are refused (exit 2)."""
    courses = [c.strip() for arg in ns.course for c in arg.split(",") if c.strip()]
    if not courses:
        return [], "--course: give at least one course"
    if ns.seeds < 1:
        return [], f"--seeds must be >= 1, got {ns.seeds}"
    if ns.first_seed < 0:
        return [], f"--first-seed must be >= 0, got {ns.first_seed}"
    if ns.jobs < 1:
        return [], f"--jobs must be >= 1, got {ns.jobs}"
    if getattr(ns, "noise_draws", 1) < 1:
        return [], f"--noise-draws must be >= 1, got {ns.noise_draws}"
    if ns.timeout is not None and not (math.isfinite(ns.timeout) and ns.timeout > 0):
        return [], f"--timeout must be > 0 s, got {ns.timeout}"
    for c in courses:
        try:
            load_course(c, ns.first_seed)
        except CourseError as e:
            return [], f"--course {c}: {e}"
    if getattr(ns, "config", None):  # what every run's processes would refuse, refused now
        why = check_config(ns.config, ns.first_seed)
        if why:
            return [], f"--config {ns.config}: {why}"
    if ns.cluster:
        try:
            import ray  # noqa: F401
        except ImportError:
            return [], "--cluster needs Ray: pip install 'stepstone[cluster]'"
    return courses, None


def main(ns: argparse.Namespace) -> int:
    courses, err = _check(ns)
    if err:
        print(f"stepstone eval: {err}", file=sys.stderr)
        return EXIT_BAD_INPUT
    seeds = list(range(ns.first_seed, ns.first_seed + ns.seeds))
    cfg = os.path.abspath(ns.config) if getattr(ns, "config", None) else None
    _STOPPING.clear()
    old = {s: signal.signal(s, interrupt) for s in (signal.SIGTERM, signal.SIGINT)}
    try:
        rep = evaluate(
            courses,
            seeds,
            jobs=ns.jobs,
            cluster=ns.cluster,
            timeout_s=ns.timeout,
            config=cfg,
            noise_draws=getattr(ns, "noise_draws", 1),
        )
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    if rep["interrupted"]:
        done = len(rep["runs"])
        total = len(courses) * len(seeds) * rep["noise_draws"]
        print(f"[eval] {rep['interrupted']}: stopped after {done}/{total} runs", file=sys.stderr)
    if ns.report:
        for p in write_report(rep, ns.report):
            print(f"[eval] wrote {p}", file=sys.stderr)
    if ns.json:
        print(json.dumps(rep, indent=1))
    else:
        print(text_report(rep))
    if rep["interrupted"]:
        return 128 + int(signal.Signals[rep["interrupted"]])
    ok = all(t["success"] == t["runs"] for t in rep["families"].values())
    return EXIT_OK if ok else EXIT_FAILED
