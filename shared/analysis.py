"""Latency and gait analysis of a run log (the data behind `stepstone analyze`, deploy/analyze.py).

Reads a log written through `shared.run_logger.RunLogger` (also a truncated one, see
`shared.log_reader.read_log`, and a rotated set given by its first file: every part is read, in
order) and reports: per-stage latency percentiles (from `/latency`, with
`shared.stats.summarize_ms`, the function the run's summary uses on the same samples, so the
figures agree exactly), the end-to-end replan latency distribution (paper §VII: the pipeline
replans within 0.12 s), the motion loop's period and compute histograms with overruns, the
mid-swing landing changes (paper §VII-B, Fig. 9 and 10), landing errors and edge margins per
step, and the run's result from `/summary`.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np

from shared.log_reader import LogReader
from shared.recorder import LogError
from shared.stats import summarize_ms

LATENCY_KINDS = ("mapping", "planning", "link", "replan")
NOMINAL_PERIOD_MS = 2.0  # the motion loop's 500 Hz period
HIST_BINS = 40


@dataclasses.dataclass
class RunData:
    """A run log's messages, by channel (JSON payloads; `t` = sim time [s] of the log time)."""

    path: Path
    files: list[Path] = dataclasses.field(default_factory=list)  # the parts read (rotated logs)
    complete: bool = False
    truncated_bytes: int = 0
    bad_chunks: int = 0
    loss: dict[str, Any] = dataclasses.field(default_factory=dict)  # LogReader.loss()
    incomplete_line: str | None = None  # LogReader.incomplete_line(): None for a whole log
    counts: dict[str, int] = dataclasses.field(default_factory=dict)
    schemas: dict[str, str] = dataclasses.field(default_factory=dict)  # topic -> schema name
    metadata: dict[str, dict[str, str]] = dataclasses.field(default_factory=dict)
    t0_ns: int = 0
    loop: list[dict] = dataclasses.field(default_factory=list)
    state: list[dict] = dataclasses.field(default_factory=list)
    sdb: list[dict] = dataclasses.field(default_factory=list)
    received: list[dict] = dataclasses.field(default_factory=list)
    latency: list[dict] = dataclasses.field(default_factory=list)
    steps: list[dict] = dataclasses.field(default_factory=list)
    map_summaries: list[dict] = dataclasses.field(default_factory=list)
    last_grid: dict | None = None
    course_versions: list[tuple[float, dict]] = dataclasses.field(default_factory=list)
    events: list[dict] = dataclasses.field(default_factory=list)
    config: dict | None = None
    summary: dict | None = None


def load_run(path: str | Path) -> RunData:
    """Read a run log into a `RunData` (raises `LogError` if it is missing, not MCAP, or has
    nothing readable after the MCAP magic). What a damaged log lost is in `loss` /
    `incomplete_line`."""
    reader = LogReader(path)
    run = RunData(Path(path), files=list(reader.parts))
    first = True
    for m in reader.messages():
        if first:
            run.t0_ns = int(reader.metadata.get("run_logger", {}).get("t0_ns", 0))
            first = False
        d = m.data
        if not isinstance(d, dict):
            continue
        topic = m.topic
        if topic == "/loop":
            run.loop.append(d)
        elif topic == "/robot/state":
            run.state.append(d)
        elif topic == "/sdb":
            run.sdb.append(d)
        elif topic == "/footsteps/received":
            run.received.append(d)
        elif topic == "/latency":
            run.latency.append(d)
        elif topic == "/steps/landed":
            run.steps.append(d)
        elif topic == "/map/summary":
            run.map_summaries.append(d)
        elif topic == "/map/grid":
            run.last_grid = d
        elif topic == "/scene":
            t = (m.log_time_ns - run.t0_ns) / 1e9
            for e in d.get("entities", []):
                if e.get("id") == "course":
                    run.course_versions.append((t, e))
        elif topic == "/events":
            run.events.append(
                {
                    "sim_time_s": round((m.log_time_ns - run.t0_ns) / 1e9, 6),
                    "name": d.get("name", ""),
                    "level": d.get("level", 0),
                    "message": d.get("message", ""),
                }
            )
        elif topic == "/config":
            run.config = d
        elif topic == "/summary":
            run.summary = d
    run.complete, run.truncated_bytes, run.bad_chunks = (
        reader.complete,
        reader.truncated_bytes,
        reader.bad_chunks,
    )
    why = reader.unreadable()
    if why:
        raise LogError(why)
    run.loss, run.incomplete_line = reader.loss(), reader.incomplete_line()
    run.counts = reader.counts()
    run.schemas = {c.topic: c.schema_name for c in reader.channels.values()}
    run.metadata = reader.metadata
    return run


def histogram(values: list[float] | np.ndarray, hi: float, bins: int = HIST_BINS) -> dict[str, Any]:
    """Bin edges and counts on [0, hi]; values above `hi` are counted in the last bin and in
    `overflow`."""
    a = np.asarray(values, dtype=float)
    a = a[np.isfinite(a)]
    hi = float(hi) if hi > 0 else 1.0
    edges = np.linspace(0.0, hi, bins + 1)
    counts, _ = np.histogram(np.clip(a, 0.0, hi), bins=edges)
    return {
        "edges": [round(float(e), 6) for e in edges],
        "counts": [int(c) for c in counts],
        "overflow": int(np.count_nonzero(a > hi)),
        "n": int(a.size),
    }


def _hist_hi(values: np.ndarray, floor: float) -> float:
    if values.size == 0:
        return floor
    return max(floor, float(np.percentile(values, 99.5)) * 1.25)


def _col(rows: list[dict], key: str) -> np.ndarray:
    return np.array([r[key] if r.get(key) is not None else np.nan for r in rows], dtype=float)


def _loop_report(run: RunData) -> dict[str, Any]:
    period, compute = _col(run.loop, "period_ms"), _col(run.loop, "compute_ms")
    slack = _col(run.loop, "slack_ms")
    ticks = [int(r["tick"]) for r in run.loop]
    p = summarize_ms(period)
    return {
        "ticks": len(run.loop),
        "tick_span": (max(ticks) - min(ticks) + 1) if ticks else 0,
        "overruns": sum(1 for r in run.loop if r.get("overrun")),
        "rate_hz": round(1000.0 / p["p50"], 3) if p["p50"] > 0 else 0.0,
        "period_ms": p,
        "compute_ms": summarize_ms(compute),
        "slack_ms": summarize_ms(slack),
        "period_hist": histogram(
            period, _hist_hi(period[np.isfinite(period)], 2.5 * NOMINAL_PERIOD_MS)
        ),
        "compute_hist": histogram(
            compute, _hist_hi(compute[np.isfinite(compute)], 1.25 * NOMINAL_PERIOD_MS)
        ),
    }


def _mid_swing_changes(run: RunData) -> list[dict[str, Any]]:
    out = []
    for w in run.sdb:
        if w.get("ok") and w.get("index0_changed") and w.get("mid_swing"):
            fs = w.get("footsteps") or []
            out.append(
                {
                    "sim_time_s": w["sim_time_s"],
                    "source": w.get("source", ""),
                    "shift_m": w.get("index0_shift_m"),
                    "new_target": fs[0] if fs else None,
                }
            )
    return out


def _agreement(report: dict[str, Any], summary: dict[str, Any]) -> dict[str, Any]:
    """Figures of the log that differ from the summary's (latency keys present in both, loop)."""
    diffs = []
    for kind, s in (summary.get("latency_ms") or {}).items():
        mine = report["latency_ms"].get(kind, summarize_ms([]))
        for key, v in s.items():
            if key in mine and mine[key] != v:
                diffs.append({"what": f"latency_ms.{kind}.{key}", "log": mine[key], "summary": v})
    loop = summary.get("loop") or {}
    mine_loop = report["loop"]
    for key in ("overruns", "ticks"):
        if key in loop and loop[key] != mine_loop[key]:
            diffs.append({"what": f"loop.{key}", "log": mine_loop[key], "summary": loop[key]})
    for series in ("period_ms", "compute_ms"):
        for key, v in (loop.get(series) or {}).items():
            if key in mine_loop[series] and mine_loop[series][key] != v:
                diffs.append(
                    {"what": f"loop.{series}.{key}", "log": mine_loop[series][key], "summary": v}
                )
    n_steps = len(summary.get("steps") or [])
    if "steps" in summary and n_steps != len(report["steps"]):
        diffs.append({"what": "steps", "log": len(report["steps"]), "summary": n_steps})
    return {"ok": not diffs, "differences": diffs}


def analyze_run(run: RunData) -> dict[str, Any]:
    """The analysis report (a JSON-able dict) of loaded run data."""
    by_kind: dict[str, list[float]] = {}
    for r in run.latency:
        by_kind.setdefault(str(r["kind"]), []).append(float(r["ms"]))
    kinds = [k for k in LATENCY_KINDS] + sorted(k for k in by_kind if k not in LATENCY_KINDS)
    latency = {k: summarize_ms(by_kind.get(k, [])) for k in kinds}
    replan = np.asarray(by_kind.get("replan", []), dtype=float)
    steps = [
        {
            k: s.get(k)
            for k in (
                "index",
                "foot",
                "block",
                "target",
                "landed",
                "landing_error_m",
                "edge_margin_m",
                "replanned_mid_swing",
                "sim_time_s",
            )
        }
        for s in run.steps
    ]
    errors = [s["landing_error_m"] for s in steps if s.get("landing_error_m") is not None]
    margins = [s["edge_margin_m"] for s in steps if s.get("edge_margin_m") is not None]
    rejected: dict[str, int] = {}
    for w in run.sdb:
        if not w.get("ok"):
            rejected[w.get("reason", "")] = rejected.get(w.get("reason", ""), 0) + 1
    mid = _mid_swing_changes(run)
    shifts = [c["shift_m"] for c in mid if c["shift_m"] is not None]
    report: dict[str, Any] = {
        "log": str(run.path),
        "files": [str(p) for p in run.files],
        "complete": run.complete,
        "truncated_bytes": run.truncated_bytes,
        "bad_chunks": run.bad_chunks,
        "incomplete": run.loss if run.incomplete_line else None,
        "incomplete_line": run.incomplete_line,
        "messages": sum(run.counts.values()),
        "topics": dict(sorted(run.counts.items())),
        "recorder": run.metadata.get("recorder"),
        "latency_ms": latency,
        "replan": {
            "latency_ms": latency["replan"],
            "hist": histogram(replan, _hist_hi(replan, 1.0)),
            "within_120ms": (float(np.mean(replan <= 120.0)) if replan.size else None),
        },
        "loop": _loop_report(run),
        "mid_swing_changes": mid,
        "mid_swing": {"n": len(mid), "max_shift_m": max(shifts) if shifts else None},
        "steps": steps,
        "landing_error_m": {
            "p50": float(np.median(errors)) if errors else None,
            "max": max(errors) if errors else None,
            "n": len(errors),
        },
        "edge_margin_m": {
            "min": min(margins) if margins else None,
            "p50": float(np.median(margins)) if margins else None,
            "n": len(margins),
        },
        "sdb": {
            "writes": len(run.sdb),
            "rejected": sum(rejected.values()),
            "rejected_reasons": rejected,
        },
        "footsteps_received": len(run.received),
        "maps": len(run.map_summaries),
        "events": run.events,
        "result": (run.summary or {}).get("result"),
        "wall_s": (run.summary or {}).get("wall_s"),
        "cpu": (run.summary or {}).get("cpu"),
        "summary": run.summary,
    }
    if run.summary is not None:
        report["agreement"] = _agreement(report, run.summary)
    return report


def analyze(path: str | Path) -> dict[str, Any]:
    """Analyse the log at `path` (raises `shared.recorder.LogError` if it cannot be read)."""
    return analyze_run(load_run(path))


def _fmt(v: Any, nd: int = 3) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.{nd}f}"
    return str(v)


def _cpu_lines(wall_s: float | None, cpu: dict | None) -> list[str]:
    """The summary's `wall_s` and `cpu` (user + system CPU over the walk, per process)."""
    if wall_s is None or not cpu:
        return []
    lines = [
        f"cpu over the walk ({wall_s:.2f} s wall): total {_fmt(cpu.get('total_core_share'))} cores"
    ]
    for name, c in cpu.items():
        if isinstance(c, dict):
            lines.append(f"  {name:8s} {c['cpu_s']:8.2f} s  {c['core_share']:.3f} cores")
            for tname, t in (c.get("threads") or {}).items():  # motion's: loop, log writer
                if t:
                    lines.append(
                        f"    {tname:10s} {t['cpu_s']:6.2f} s  {t['core_share']:.3f} cores"
                    )
        elif c is None:
            lines.append(f"  {name:8s} not measured (another host)")
    return lines


def format_report(r: dict[str, Any]) -> str:
    """The human-readable report."""
    parts = len(r.get("files") or []) > 1
    lines = [
        f"log {r['log']}"
        + (f" (+ {len(r['files']) - 1} rotated parts)" if parts else "")
        + f": {r['messages']} messages on {len(r['topics'])} channels"
    ]
    if r.get("incomplete_line"):
        lines.append(r["incomplete_line"])
    if r.get("recorder"):
        rec = r["recorder"]
        lines.append(
            f"  recorder: written {rec.get('written')}, dropped {rec.get('dropped')}, "
            f"errors {rec.get('errors')}, compression {rec.get('compression')}"
        )
    lines.append(f"result: {r['result'] or '(no /summary)'}")
    lines.append("latency [ms]        p50      p95      p99      max      n")
    for k, s in r["latency_ms"].items():
        lines.append(
            f"  {k:14s} {s['p50']:8.2f} {s['p95']:8.2f} {s['p99']:8.2f} {s['max']:8.2f} {s['n']:6d}"
        )
    w = r["replan"]["within_120ms"]
    if w is not None:
        lines.append(f"  replan within 120 ms (paper §VII): {100 * w:.1f} %")
    lp = r["loop"]
    lines.append(
        f"loop: {lp['ticks']} ticks (span {lp['tick_span']}), {lp['overruns']} overruns, "
        f"rate {lp['rate_hz']:.1f} Hz"
    )
    for key in ("period_ms", "compute_ms", "slack_ms"):
        s = lp[key]
        lines.append(f"  {key:12s} p50 {s['p50']:.3f}  p99 {s['p99']:.3f}  max {s['max']:.3f}")
    lines.extend(_cpu_lines(r.get("wall_s"), r.get("cpu")))
    ms = r["mid_swing"]
    lines.append(
        f"mid-swing landing changes: {ms['n']}"
        + (f" (largest {ms['max_shift_m']:.3f} m)" if ms["max_shift_m"] is not None else "")
    )
    for c in r["mid_swing_changes"]:
        lines.append(f"  t={c['sim_time_s']:.3f} s  moved {_fmt(c['shift_m'])} m  ({c['source']})")
    lines.append(
        f"steps: {len(r['steps'])} landed; "
        f"landing error p50 {_fmt(r['landing_error_m']['p50'])} m, "
        f"max {_fmt(r['landing_error_m']['max'])} m; worst edge margin "
        f"{_fmt(r['edge_margin_m']['min'])} m"
    )
    for s in r["steps"]:
        lines.append(
            f"  #{s['index']:<3} {s['foot']:5s} on {str(s['block']):10s} error "
            f"{_fmt(s['landing_error_m'])} m  margin {_fmt(s['edge_margin_m'])} m"
            + ("  replanned mid-swing" if s.get("replanned_mid_swing") else "")
        )
    sdb = r["sdb"]
    lines.append(
        f"SDB writes: {sdb['writes']} ({sdb['rejected']} rejected"
        + (f": {sdb['rejected_reasons']}" if sdb["rejected"] else "")
        + ")"
    )
    if r["events"]:
        lines.append("events:")
        for e in r["events"]:
            lines.append(f"  t={e['sim_time_s']:.3f} s  {e['name']}: {e['message']}")
    ag = r.get("agreement")
    if ag is not None:
        lines.append(
            "agrees with /summary: "
            + ("yes" if ag["ok"] else f"NO, {len(ag['differences'])} differences")
            + (" (the log is incomplete)" if r.get("incomplete_line") and not ag["ok"] else "")
        )
        for d in ag["differences"][:10]:
            lines.append(f"  {d['what']}: log {d['log']} vs summary {d['summary']}")
    return "\n".join(lines)
