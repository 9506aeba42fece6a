"""`stepstone eval`: N seeds of a course in lockstep, each a full three-process `stepstone run`.

Prints the success table (completed / fell / stopped / timeout, mean speed, mid-swing replans, worst
edge margin) and exits 0 only if every seed completed.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from sim.course import load_course


def run_seed(course: str, seed: int, workdir: Path, timeout_s: float | None) -> dict:
    """One lockstep run as its own process tree; returns its summary (or a failure record)."""
    summary = workdir / f"summary-{seed}.json"
    cmd = [
        sys.executable,
        "-m",
        "shared.cli",
        "run",
        "--course",
        course,
        "--seed",
        str(seed),
        "--mode",
        "lockstep",
        "--summary",
        str(summary),
        "--log",
        str(workdir / f"run-{seed}.mcap"),
        "--quiet",
    ]
    if timeout_s is not None:
        cmd += ["--timeout", str(timeout_s)]
    t0 = time.monotonic()
    proc = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.monotonic() - t0
    try:
        s = json.loads(summary.read_text())
    except (OSError, json.JSONDecodeError):
        s = {
            "course": course,
            "seed": seed,
            "result": "error",
            "steps": [],
            "mean_speed_mps": 0.0,
            "error": (proc.stdout + proc.stderr)[-2000:],
        }
    s["wall_time_s"] = round(wall, 2)
    s["exit_code"] = proc.returncode
    return s


def table(rows: list[dict]) -> dict:
    counts: dict[str, int] = {}
    for r in rows:
        counts[r["result"]] = counts.get(r["result"], 0) + 1
    done = [r for r in rows if r["result"] == "completed"]
    margins = [
        st["edge_margin_m"]
        for r in rows
        for st in r.get("steps", [])
        if st.get("edge_margin_m") is not None
    ]
    return {
        "runs": len(rows),
        "completed": counts.get("completed", 0),
        "fell": counts.get("fell", 0),
        "stopped": counts.get("stopped", 0),
        "timeout": counts.get("timeout", 0),
        "error": counts.get("error", 0),
        "mean_speed_mps": round(sum(r["mean_speed_mps"] for r in done) / len(done), 3)
        if done
        else 0.0,
        "mid_swing_replans": sum(
            sum(1 for st in r.get("steps", []) if st.get("replanned_mid_swing")) for r in rows
        ),
        "runs_with_mid_swing_replan": sum(
            1 for r in rows if any(st.get("replanned_mid_swing") for st in r.get("steps", []))
        ),
        "worst_edge_margin_m": round(min(margins), 4) if margins else None,
    }


def main(ns: argparse.Namespace) -> int:
    load_course(ns.course, ns.first_seed)  # bad course -> exit 2 before anything runs
    if ns.seeds < 1:
        print("stepstone eval: --seeds must be >= 1", file=sys.stderr)
        return 2
    rows = []
    with tempfile.TemporaryDirectory(prefix="stepstone-eval-") as d:
        for k in range(ns.seeds):
            seed = ns.first_seed + k
            r = run_seed(ns.course, seed, Path(d), ns.timeout)
            rows.append(r)
            if not ns.json:
                print(
                    f"  seed {seed:3d}: {r['result']:9s} {len(r.get('steps', [])):3d} steps "
                    f"{r.get('mean_speed_mps', 0):.2f} m/s  ({r['wall_time_s']:.0f} s wall)",
                    flush=True,
                )
    t = table(rows)
    if ns.json:
        print(
            json.dumps(
                {
                    "course": ns.course,
                    "table": t,
                    "runs": [
                        {
                            k: r.get(k)
                            for k in (
                                "seed",
                                "result",
                                "mean_speed_mps",
                                "distance_m",
                                "sim_time_s",
                                "wall_time_s",
                            )
                        }
                        | {
                            "mid_swing_replans": sum(
                                1 for st in r.get("steps", []) if st.get("replanned_mid_swing")
                            ),
                            "worst_edge_margin_m": min(
                                (
                                    st["edge_margin_m"]
                                    for st in r.get("steps", [])
                                    if st.get("edge_margin_m") is not None
                                ),
                                default=None,
                            ),
                            "worst_step": min(
                                r.get("steps", []) or [{}],
                                key=lambda st: st.get("edge_margin_m") or 9.0,
                            ),
                            "motion": r.get("motion"),
                        }
                        for r in rows
                    ],
                },
                indent=1,
            )
        )
    else:
        print(
            f"{ns.course}: {t['completed']}/{t['runs']} completed, {t['fell']} fell, {t['stopped']} stopped, "
            f"{t['timeout']} timeout, {t['error']} error; mean speed {t['mean_speed_mps']:.2f} m/s; "
            f"mid-swing replans {t['mid_swing_replans']} (in {t['runs_with_mid_swing_replan']} runs); "
            f"worst edge margin {t['worst_edge_margin_m']} m"
        )
    return 0 if t["completed"] == t["runs"] else 1
