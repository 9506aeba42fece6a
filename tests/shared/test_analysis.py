"""`stepstone analyze`: its figures against the samples written into a synthetic run log, against
the run's summary JSON, on truncated and unreadable logs; the plots are produced."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np
import pytest
from test_recorder import MOVE_DY_M, write_fake_walk

from deploy.analyze import main
from shared.analysis import analyze, histogram
from shared.plots import make_plots
from shared.stats import summarize_ms


@pytest.fixture(scope="module")
def walk(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    path = tmp_path_factory.mktemp("ana") / "walk.mcap"
    return path, write_fake_walk(path, seed=3)


@pytest.fixture(scope="module")
def report(walk: tuple[Path, dict]) -> dict:
    return analyze(walk[0])


def test_latency_figures_equal_summarize_ms_of_the_samples(
    walk: tuple[Path, dict], report: dict
) -> None:
    _, truth = walk
    for kind, samples in truth["latency"].items():
        assert report["latency_ms"][kind] == summarize_ms(samples)
        assert report["latency_ms"][kind]["n"] == len(samples) > 10
    assert report["replan"]["latency_ms"] == summarize_ms(truth["latency"]["replan"])
    h = report["replan"]["hist"]
    assert (
        sum(h["counts"]) == len(truth["latency"]["replan"])
        and len(h["edges"]) == len(h["counts"]) + 1
    )
    assert report["replan"]["within_120ms"] == 1.0  # the fake replans all take < 120 ms


def test_loop_figures(walk: tuple[Path, dict], report: dict) -> None:
    _, truth = walk
    lp = report["loop"]
    assert lp["ticks"] == lp["tick_span"] == truth["ticks"]
    assert lp["overruns"] == truth["overruns"] == 4
    assert lp["period_ms"] == summarize_ms(truth["period_ms"])
    assert lp["compute_ms"] == summarize_ms(truth["compute_ms"])
    for key in ("period_hist", "compute_hist"):
        assert sum(lp[key]["counts"]) == truth["ticks"]
    # the four 2.4 ms compute spikes are past 2 ms, in the compute histogram's upper bins
    edges, counts = np.array(lp["compute_hist"]["edges"]), np.array(lp["compute_hist"]["counts"])
    assert counts[edges[:-1] >= 2.0].sum() == 4
    assert lp["rate_hz"] == pytest.approx(500, rel=0.01)


def test_mid_swing_change_is_found_with_its_shift(walk: tuple[Path, dict], report: dict) -> None:
    _, truth = walk
    changes = report["mid_swing_changes"]
    assert len(changes) == len(truth["mid_swing"]) == 1
    assert changes[0]["sim_time_s"] == pytest.approx(truth["mid_swing"][0]["sim_time_s"])
    assert changes[0]["shift_m"] == pytest.approx(MOVE_DY_M)
    assert report["sdb"]["rejected"] == 1
    assert [e["name"] for e in report["events"]] == ["start", "block_moved", "sdb_rejected", "stop"]


def test_steps_landing_errors_and_edge_margins(walk: tuple[Path, dict], report: dict) -> None:
    _, truth = walk
    assert len(report["steps"]) == len(truth["steps"]) == 5
    for got, want in zip(report["steps"], truth["steps"], strict=True):
        err = math.hypot(
            want["landed"][0] - want["target"][0], want["landed"][1] - want["target"][1]
        )
        assert got["landing_error_m"] == pytest.approx(err)
        assert got["edge_margin_m"] == want["edge_margin_m"]
        assert got["replanned_mid_swing"] == want["replanned_mid_swing"]
    assert report["edge_margin_m"]["min"] == min(s["edge_margin_m"] for s in truth["steps"])


def test_result_and_agreement_with_the_summary(walk: tuple[Path, dict], report: dict) -> None:
    _, truth = walk
    assert report["result"] == "completed" and report["summary"] == json.loads(
        json.dumps(truth["summary"])
    )
    assert report["agreement"] == {"ok": True, "differences": []}
    assert report["complete"] and report["recorder"]["dropped"] == "0"


def test_agreement_reports_a_summary_that_differs(tmp_path: Path) -> None:
    from shared.run_logger import open_run_log

    lg = open_run_log(tmp_path / "x.mcap", t0_ns=0)
    for v in (1.0, 2.0, 3.0):
        lg.log_latency("planning", v, sim_time_s=v)
    lg.log_summary({"result": "fell", "latency_ms": {"planning": {"p50": 2.0, "p99": 9.0, "n": 3}}})
    lg.close()
    r = analyze(tmp_path / "x.mcap")
    assert r["result"] == "fell" and not r["agreement"]["ok"]
    assert r["agreement"]["differences"] == [
        {"what": "latency_ms.planning.p99", "log": summarize_ms([1, 2, 3])["p99"], "summary": 9.0}
    ]


def test_histogram_counts_overflow_in_the_last_bin() -> None:
    h = histogram([0.5, 1.5, 2.5, 99.0, float("nan")], hi=3.0, bins=3)
    assert (
        h["edges"] == [0.0, 1.0, 2.0, 3.0]
        and h["counts"] == [1, 1, 2]
        and h["overflow"] == 1
        and h["n"] == 4
    )


def test_truncated_log_is_analysed(walk: tuple[Path, dict], tmp_path: Path) -> None:
    data = walk[0].read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    r = analyze(cut)
    assert not r["complete"] and 0 < r["loop"]["ticks"] < walk[1]["ticks"]
    assert r["result"] is None and "agreement" not in r


def _ns(log: Path, **kw: object) -> argparse.Namespace:
    return argparse.Namespace(log=str(log), json=kw.get("json", False), plots=kw.get("plots"))


@pytest.mark.parametrize("content", [None, b"", b"\x89MCAP0\r\n", b"garbage, not a log"])
def test_unreadable_log_exits_2_with_a_message(
    tmp_path: Path, capsys: pytest.CaptureFixture, content: bytes | None
) -> None:
    log = tmp_path / "bad.mcap"
    if content is not None:
        log.write_bytes(content)
    code = main(_ns(log))
    err = capsys.readouterr().err
    # just the magic: nothing readable after it, an unreadable log too (issue 17)
    assert code == 2 and "stepstone analyze" in err and "Traceback" not in err


def test_main_json_and_text(walk: tuple[Path, dict], capsys: pytest.CaptureFixture) -> None:
    assert main(_ns(walk[0], json=True)) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["latency_ms"]["planning"] == summarize_ms(walk[1]["latency"]["planning"])
    assert main(_ns(walk[0])) == 0
    text = capsys.readouterr().out
    assert "mid-swing landing changes: 1" in text and "agrees with /summary: yes" in text
    # issue 16.1: the walk's wall time and CPU per process, as the summary gives them
    assert out["wall_s"] == 2.0 and out["cpu"]["total_core_share"] == 0.625
    assert "cpu over the walk (2.00 s wall): total 0.625 cores" in text
    assert "vision       0.75 s  0.375 cores" in text and "camera   not measured" in text
    assert "loop         0.40 s  0.200 cores" in text and "log_writer" not in text


def test_plots_are_produced(walk: tuple[Path, dict], tmp_path: Path) -> None:
    paths = make_plots(walk[0], tmp_path / "plots")
    names = {p.name for p in paths}
    assert names == {"com_zmp.png", "swing.png", "latency.png", "loop.png", "course_top.png"}
    for p in paths:
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and p.stat().st_size > 20_000


def test_cli_analyze_with_plots(
    walk: tuple[Path, dict], tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    from deploy.cli import build_parser

    ns = build_parser().parse_args(
        ["analyze", str(walk[0]), "--json", "--plots", str(tmp_path / "p")]
    )
    assert ns.func(ns) == 0
    out = json.loads(capsys.readouterr().out)
    assert len(out["plots"]) == 5 and all(Path(p).exists() for p in out["plots"])
