"""`stepstone eval --noise-draws K`: every seed run with K draws of the depth noise, and per family
the seeds that walk in every one of them (docs/2026-12-21-knife-edge-seeds.md: a seed that walks in
some draws only passes or fails by the machine's floating point, not by the code)."""

from __future__ import annotations

import json
import subprocess
import sys

from deploy.cli import build_parser
from deploy.evaluate import family_table, markdown_report, run_row, text_report
from deploy.launcher import process_commands
from sim.camera_node import load_camera_config

CLI = [sys.executable, "-m", "deploy.cli"]


def _run(seed: int, draw: int, ok: bool) -> dict:
    failure = None if ok else {"kind": "stopped", "reason": "no accepted plan for 3.0 s"}
    return {"course": "c", "task_course": "c", "seed": seed, "noise_draw": draw,
            "result": "completed" if ok else "stopped", "mean_speed_mps": 0.3, "steps": [],
            "failure": failure}  # fmt: skip


def test_a_seed_counts_as_clean_only_if_every_draw_walks_it() -> None:
    runs = [_run(0, 0, True), _run(0, 1, True), _run(1, 0, True), _run(1, 1, False)]
    t = family_table(runs)
    assert (t["runs"], t["success"], t["seeds"], t["seeds_clean_in_every_draw"]) == (4, 3, 2, 1)
    (f,) = t["failures"]
    assert f["seed"] == 1 and f["noise_draw"] == 1
    assert run_row(runs[3])["noise_draw"] == 1
    rep = {"families": {"c": t}, "seeds": [0, 1], "noise_draws": 2, "cluster": None, "jobs": 2,
           "wall_s": 1.0, "runs": [run_row(r) for r in runs]}  # fmt: skip
    assert "1/2 seeds completed cleanly in every one of 2 noise draws" in text_report(rep)
    md = markdown_report(rep)
    assert "- c: 1/2" in md and "seed 1 (noise draw 1): stopped" in md


def test_the_draw_reaches_the_camera_process_only_when_asked_for() -> None:
    ns = build_parser().parse_args(["run", "--course", "flat", "--noise-draw", "3"])
    for cmd in process_commands(ns, "/tmp/s.json", None).values():
        assert cmd[cmd.index("--noise-draw") + 1] == "3"
    plain = build_parser().parse_args(["run", "--course", "flat"])
    assert all(
        "--noise-draw" not in c for c in process_commands(plain, "/tmp/s.json", None).values()
    )
    assert load_camera_config(None, 5, 3).noise_draw == 3
    assert load_camera_config(None, 5).noise_draw == 0


def test_no_noise_draws_is_refused_before_any_run(tmp_path) -> None:
    p = subprocess.run([*CLI, "eval", "--course", "flat", "--noise-draws", "0"],
                       capture_output=True, text=True, timeout=120)  # fmt: skip
    assert p.returncode == 2 and "--noise-draws must be >= 1" in p.stderr
    assert "Traceback" not in p.stderr


def test_an_eval_with_two_draws_runs_each_seed_twice(tmp_path) -> None:
    p = subprocess.run(
        [*CLI, "eval", "--course", "flat", "--seeds", "1", "--noise-draws", "2", "--jobs", "2",
         "--json"],
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert p.returncode == 0, p.stderr[-3000:]
    rep = json.loads(p.stdout)
    assert rep["noise_draws"] == 2
    assert sorted((r["seed"], r["noise_draw"], r["result"]) for r in rep["runs"]) == [
        (0, 0, "completed"),
        (0, 1, "completed"),
    ]
    t = rep["families"]["flat"]
    assert (t["runs"], t["seeds"], t["seeds_clean_in_every_draw"]) == (2, 1, 1)
    assert "draw 1: ok" in p.stderr
