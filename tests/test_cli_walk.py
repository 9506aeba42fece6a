"""`stepstone walk` and `stepstone bench loop` through the real command line (INTERFACES.md §1, §3, §4)."""

import json
import math

import pytest

from deploy.cli import main as cli_main

pytestmark = pytest.mark.slow


def test_walk_writes_the_summary_of_interfaces_3(tmp_path, capsys):
    path = tmp_path / "s.json"
    rc = cli_main(
        [
            "walk",
            "--course",
            "flat",
            "--steps",
            "6",
            "--stride",
            "0.25",
            "--step-time",
            "0.5",
            "--summary",
            str(path),
        ]
    )
    out = capsys.readouterr().out
    assert rc == 0, out
    assert "result: completed" in out
    d = json.loads(path.read_text())
    assert {
        "course",
        "seed",
        "mode",
        "result",
        "sim_time_s",
        "distance_m",
        "mean_speed_mps",
        "steps",
        "latency_ms",
        "loop",
        "log",
    } <= set(d)
    assert (
        d["course"] == "flat"
        and d["seed"] == 0
        and d["mode"] == "lockstep"
        and d["result"] == "completed"
    )
    assert d["distance_m"] == pytest.approx(1.25, abs=0.03)
    assert 0.4 < d["mean_speed_mps"] < 0.5
    assert [s["index"] for s in d["steps"]] == list(range(6))
    for s in d["steps"]:
        assert s["foot"] in ("left", "right") and s["block"] == "ground"
        assert len(s["target"]) == len(s["landed"]) == 4
        assert math.hypot(s["landed"][0] - s["target"][0], s["landed"][1] - s["target"][1]) < 0.02
        # motion's own estimate of the landing (the frame of `target`): on flat ground the leg
        # odometry and the world agree to millimetres
        lm = s["landed_motion"]
        assert len(lm) == 4 and math.hypot(lm[0] - s["target"][0], lm[1] - s["target"][1]) < 0.02
        assert max(abs(a - b) for a, b in zip(lm, s["landed"], strict=True)) < 0.01
        assert s["edge_margin_m"] > 0 and s["replanned_mid_swing"] is False
    for k in ("mapping", "planning", "link", "replan"):
        assert d["latency_ms"][k] == {"p50": 0.0, "p99": 0.0, "max": 0.0, "n": 0}
    lp = d["loop"]
    assert lp["rate_hz"] == 500 and lp["ticks"] == round(d["sim_time_s"] / 0.002)
    assert 0 < lp["compute_ms"]["p50"] <= lp["compute_ms"]["p99"] <= lp["compute_ms"]["max"]
    assert {"p50", "p99", "max"} <= set(lp["period_ms"]) and lp["overruns"] >= 0


def test_walk_on_a_course_foothold_list(tmp_path):
    path = tmp_path / "s.json"
    assert cli_main(["walk", "--course", "narrow-path", "--seed", "2", "--summary", str(path)]) == 0
    d = json.loads(path.read_text())
    assert d["course"] == "narrow-path" and d["seed"] == 2
    assert {s["block"] for s in d["steps"]} >= {"beam", "end"}


@pytest.mark.parametrize(
    "args",
    [
        ["--steps", "0"],
        ["--stride", "0.9", "--steps", "3"],
        ["--step-time", "0.1", "--steps", "3"],
        ["--timeout", "-1", "--steps", "3"],
    ],
)
def test_bad_walk_arguments_exit_2(args, capsys):
    assert cli_main(["walk", "--course", "flat", *args]) == 2
    assert "stepstone walk:" in capsys.readouterr().err


def test_bad_config_exits_2(tmp_path, capsys):
    p = tmp_path / "c.toml"
    p.write_text("[controller.stabilizer]\ncp_gian = 2.0\n")
    assert cli_main(["walk", "--course", "flat", "--steps", "2", "--config", str(p)]) == 2
    assert "cp_gian" in capsys.readouterr().err


def test_timeout_is_exit_1(capsys):
    assert cli_main(["walk", "--course", "flat", "--steps", "8", "--timeout", "1.0"]) == 1
    assert "result: timeout" in capsys.readouterr().out


def test_bench_loop_json(capsys):
    assert cli_main(["bench", "loop", "--json", "-n", "400"]) == 0
    d = json.loads(capsys.readouterr().out)
    e = d["loop"]
    assert e["n"] == 400 and 0 < e["p50_ms"] <= e["p99_ms"]


def test_bench_mapping_reference_times_both_pipelines_on_the_same_frames(capsys):
    """Issue 16.5: `bench mapping --reference` gives the open3d pipeline's p50 and the ratio."""
    assert cli_main(["bench", "mapping", "--reference", "--json", "-n", "3"]) == 0
    e = json.loads(capsys.readouterr().out)["mapping"]
    assert e["n"] == 3 and e["reference_p50_ms"] > 0 and "segment_plane" in e["reference"]
    assert e["ratio_to_reference"] == round(e["p50_ms"] / e["reference_p50_ms"], 4)
    # without the flag the reference is not run
    assert cli_main(["bench", "mapping", "--json", "-n", "2"]) == 0
    assert "reference_p50_ms" not in json.loads(capsys.readouterr().out)["mapping"]
