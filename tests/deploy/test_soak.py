"""`stepstone soak`: the report's arithmetic, the course it walks, and a short real soak.

The short soak (about 25 s of realtime walking, all three processes) proves the machinery: the
memory sampler reads every process, the motion's tick/overrun counters arrive over the bus, the
log rotates into complete MCAP files and stays within its bound, and nothing falls. The
10-minute soak itself is run by hand (`stepstone soak --minutes 10`); no timing or memory bound
is asserted here.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from mcap.reader import make_reader

from deploy.soak import build_report, log_files, soak_course
from shared.log_reader import read_log
from sim.course import parse_course
from sim.courses import MIN_GAP_M, _obb_gap

ROOT = Path(__file__).resolve().parents[2]


def _sample(t: float, rss_mb: dict[str, float], ticks: int, overruns: int) -> dict:
    return {
        "t_s": t,
        "rss_kb": {k: int(v * 1024) for k, v in rss_mb.items()},
        "motion": {"ticks": float(ticks), "overruns": float(overruns), "skipped": 0.0},
        "alive": {"camera": True, "vision": True, "motion": True},
        "log_bytes": 1000,
        "log_files": 1,
    }


def test_report_compares_the_first_and_last_minute_and_rates_each_minute(tmp_path: Path) -> None:
    # 3 minutes, a sample every 10 s; motion grows 100 -> 110 MB linearly, vision flat at 200;
    # 30000 ticks a minute with 30, 60, 90 overruns in minutes 1, 2, 3
    samples = []
    for k in range(19):
        t = 10.0 * k
        over = sum(30 * (m + 1) * min(max(t - 60 * m, 0), 60) / 60 for m in range(3))
        samples.append(
            _sample(
                t,
                {"camera": 150, "vision": 200, "motion": 100 + t / 18},
                int(500 * t),
                int(round(over)),
            )
        )
    log = tmp_path / "x.mcap"
    rep = build_report(
        samples,
        180.0,
        summary={"result": "stopped", "steps": [{"index": 0}]},
        log_first=log,
        bound_bytes=2000,
        max_growth_pct=5.0,
        exits={},
        course={"name": "c", "blocks": [1, 2, 3], "goal": {"x": 1.0}},
    )
    mot = rep["memory"]["motion"]
    assert mot["first_window_mb"] == pytest.approx(100 + 30 / 18, abs=0.1)  # mean of t = 0..60
    assert mot["last_window_mb"] == pytest.approx(100 + 150 / 18, abs=0.1)  # mean of t = 120..180
    assert mot["growth_pct"] == pytest.approx(100 * (120 / 18) / (100 + 30 / 18), abs=0.05)
    assert rep["memory"]["vision"]["growth_pct"] == 0.0
    assert not rep["checks"]["memory_growth_within_pct"]  # motion grew 6.6 % > 5 %
    assert [m["overruns"] for m in rep["overruns_per_minute"]] == [30, 60, 90]
    assert [m["ticks"] for m in rep["overruns_per_minute"]] == [30000] * 3
    assert rep["overrun_rate"]["max_minute"] == pytest.approx(90 / 30000)
    assert rep["checks"]["no_fall"] and rep["checks"]["log_within_bound"] and not rep["ok"]


def test_soak_course_is_valid_and_long_enough() -> None:
    doc = soak_course(10.0, seed=3)
    course = parse_course(doc)
    assert course.goal[0] > 10 * 60 * 0.375  # the nominal speed for the whole soak, and more
    stones = [b for b in course.blocks if b.id[0] == "s" and b.id[1:].isdigit()]
    assert len(stones) == len(course.blocks) - 2
    for a, b in zip(stones, stones[1:], strict=False):
        assert _obb_gap(a, b) >= MIN_GAP_M
    for a, b in zip(stones, stones[2:], strict=False):
        assert _obb_gap(a, b) >= MIN_GAP_M
    assert _obb_gap(course.blocks[0], stones[0]) >= MIN_GAP_M
    assert _obb_gap(stones[-1], course.blocks[-1]) >= MIN_GAP_M
    flat = parse_course(soak_course(10.0, terrain="flat"))
    assert len(flat.blocks) == 1 and flat.goal[0] > 10 * 60 * 0.6
    assert flat.block_under(flat.goal[0] + 0.5, 0.0) is not None  # ground beyond the goal
    with pytest.raises(ValueError):
        soak_course(1.0, terrain="ice")


@pytest.mark.slow
def test_short_soak_rotates_a_bounded_log_and_samples_every_process(tmp_path: Path) -> None:
    out = tmp_path / "soak"
    env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"), PYTHONUNBUFFERED="1")
    p = subprocess.run(
        [
            sys.executable,
            "-m",
            "deploy.cli",
            "soak",
            "--minutes",
            "0.4",
            "--sample-s",
            "1",
            "--log-rotate-mb",
            "0.25",
            "--log-keep",
            "3",
            "--out",
            str(out),
            "--quiet",
        ],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=ROOT,
        env=env,
    )
    assert p.returncode in (0, 1), p.stdout[-3000:] + p.stderr[-3000:]
    rep = json.loads((out / "soak-report.json").read_text())
    assert "[soak] done" in p.stdout
    assert not (out / "soak-config.toml").exists()  # the VIO drift stays on (--no-vio-drift: off)
    # the sampler: every process, every second, resident memory read
    assert len(rep["samples"]) >= 15
    for name in ("camera", "vision", "motion"):
        assert rep["memory"][name]["samples"] == len(rep["samples"])
        assert rep["memory"][name]["max_mb"] > 50
    assert rep["checks"]["processes_alive_throughout"]
    ticks = [s["motion"]["ticks"] for s in rep["samples"]]
    assert ticks == sorted(ticks) and ticks[-1] > 1000  # the motion loop's counters, over the bus
    assert rep["overruns_per_minute"] and rep["overruns_per_minute"][0]["ticks"] > 1000
    # the walk: real steps, no fall
    assert rep["checks"]["no_fall"] and rep["walk"]["steps"] >= 3, rep["walk"]
    # rotation: the first file kept, the oldest parts deleted, at most 3 files, within the bound
    files = [Path(f) for f in rep["log"]["files"]]
    assert files == log_files(out / "soak.mcap") and files[0] == out / "soak.mcap"
    assert len(files) == 3 and files[-1].name > "soak.0002.mcap"  # parts were deleted
    assert rep["checks"]["log_within_bound"]
    assert rep["log"]["bytes_on_disk_max_sampled"] <= rep["log"]["bound_bytes"]
    for f in files:  # each a complete, indexed MCAP with every channel
        with open(f, "rb") as fh:
            summary = make_reader(fh, validate_crcs=True).get_summary()
        assert summary is not None and len(summary.channels) >= 16, f
    topics = {m.topic for m in read_log(files[0])}
    assert {"/config", "/summary", "/loop", "/steps/landed"} <= topics  # the set reads as one log
