"""Fault injection into a walking motion process (issue 7): bad footstep arrays never become falls.

Real processes over real Zenoh on loopback, lockstep (deterministic walking): camera, vision and
motion walk stepping-stones while `tests/rogue_peer.py --mode faults` injects one fault per plan
request, cycling through its `FAULTS` table: undecodable payloads (random bytes, wrong schema
version, a missing field, NaN, inf, more than MAX_FOOTSTEPS footsteps, 10 MB, negative stamps),
answers the motion process must refuse before its Step Data Buffer (an unknown request, echo stamps
forged far into the future / past, exact duplicates, out-of-order, stale and second answers, frame
sim time ahead of the simulation or going backwards, vision "holding" a request longer than the
round trip, a map from a 1000 s old frame, a plan naming no depth frame) and answers the SDB must refuse (out of reach, wrong
side, overlapping). For every kind injected the motion process must leave a log entry with the
expected reason (stdout line and MCAP /events or /sdb record), nothing the peer built may ever be
applied, the loop must keep ticking, and the course must be completed without a fall.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest

from shared.bus import free_tcp_port
from shared.log_reader import read_log

pytestmark = pytest.mark.slow
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
from procs import CLI, ENV  # noqa: E402
from procs import mesh as _mesh  # noqa: E402
from procs import stop as _stop  # noqa: E402
from rogue_peer import FAULTS, MARKER  # noqa: E402


@pytest.fixture(scope="module", params=["lockstep", "realtime"])
def faulted_run(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> dict:
    mode = request.param
    tmp = tmp_path_factory.mktemp(f"faults-{mode}")
    ports = {n: free_tcp_port() for n in ("motion", "vision", "camera")}
    robot = f"faults{os.getpid()}{mode}"
    common = ["--course", "stepping-stones", "--seed", "1", "--mode", mode, "--robot", robot]
    summary, mcap = tmp / "summary.json", tmp / "run.mcap"
    outs = {n: tmp / f"{n}.out" for n in ("motion", "vision", "camera", "peer")}
    procs: dict[str, subprocess.Popen] = {}
    try:
        for name in ("camera", "vision"):
            procs[name] = subprocess.Popen(
                [*CLI, name, *common, *_mesh(ports, name)],
                env=ENV,
                stdout=outs[name].open("w"),
                stderr=subprocess.STDOUT,
            )
        peer = [
            sys.executable,
            str(ROOT / "tests" / "rogue_peer.py"),
            "--mode",
            "faults",
            "--robot",
            robot,
            "--max-s",
            "300",
        ]
        for p in ports.values():
            peer += ["--connect", f"tcp/127.0.0.1:{p}"]
        procs["peer"] = subprocess.Popen(
            peer, env=ENV, stdout=outs["peer"].open("w"), stderr=subprocess.STDOUT
        )
        time.sleep(1.0)
        procs["motion"] = subprocess.Popen(
            [
                *CLI,
                "motion",
                *common,
                *_mesh(ports, "motion"),
                "--summary",
                str(summary),
                "--log",
                str(mcap),
                "--timeout",
                "40",
            ],
            env=ENV,
            stdout=outs["motion"].open("w"),
            stderr=subprocess.STDOUT,
        )
        rc = procs["motion"].wait(300)
    finally:
        for name in ("peer", "motion", "vision", "camera"):
            if name in procs:
                _stop(procs[name])
    lines = [ln for ln in outs["peer"].read_text().splitlines() if ln.startswith("{")]
    assert lines, outs["peer"].read_text()[-2000:]
    return {
        "rc": rc,
        "summary": json.loads(summary.read_text()),
        "peer": json.loads(lines[-1]),
        "stdout": outs["motion"].read_text(),
        "log": list(read_log(mcap)),
    }


def test_every_fault_was_injected_and_the_course_completed_without_a_fall(faulted_run) -> None:
    doc, peer = faulted_run["summary"], faulted_run["peer"]
    assert set(peer["sent"]) == set(FAULTS), peer  # every kind at least once
    assert faulted_run["rc"] == 0 and doc["result"] == "completed", (doc["result"], doc["motion"])
    m = doc["motion"]
    assert m["fall_reason"] is None and m["stop_reason"] is None
    assert all(st["block"] is not None and st["edge_margin_m"] > 0 for st in doc["steps"])
    # the loop kept ticking through all of it: every tick of the run's sim time is there
    assert doc["loop"]["ticks"] >= int(doc["sim_time_s"] / 0.002) - 2 and "overruns" in doc["loop"]
    ticks = [msg.data["tick"] for msg in faulted_run["log"] if msg.topic == "/loop"]
    assert ticks == list(range(ticks[0], ticks[0] + len(ticks))) and ticks[0] <= 1  # no gap
    assert len(ticks) == doc["loop"]["ticks"]


def test_undecodable_payloads_are_counted_and_logged_with_their_reason(faulted_run) -> None:
    doc, peer = faulted_run["summary"], faulted_run["peer"]
    decode = {k: v.split(":", 1)[1] for k, (_, v) in FAULTS.items() if v.startswith("decode:")}
    injected = sum(peer["sent"][k] for k in decode)
    # the subscriber counts every payload it could not decode (none of vision's are among them)
    assert doc["motion"]["footsteps_decode_failures"] == injected, (doc["motion"], peer["sent"])
    events = [
        msg.data["message"]
        for msg in faulted_run["log"]
        if msg.topic == "/events" and msg.data.get("name") == "bad_input"
    ]
    for kind, text in decode.items():
        assert any(text in e for e in events), (kind, text, events[:5])
    assert "undecodable footstep payload" in faulted_run["stdout"]


def test_refused_answers_name_their_reason_before_the_sdb(faulted_run) -> None:
    doc, peer = faulted_run["summary"], faulted_run["peer"]
    rejected = doc["motion"]["footsteps_rejected"]
    events = [
        msg.data["message"]
        for msg in faulted_run["log"]
        if msg.topic == "/events" and msg.data.get("name") == "footsteps_rejected"
    ]
    screen = {k: v.split(":", 1)[1] for k, (_, v) in FAULTS.items() if v.startswith("screen:")}
    for kind, expect in screen.items():
        assert rejected[expect] >= 1, (kind, rejected)
        assert any(f"[{expect}]" in e for e in events), (kind, expect)
    # each injection is refused (or was overwritten in the newest-only mailbox before motion
    # looked, which the summary counts); vision's answers to hijacked requests come on top
    n_screen = sum(peer["sent"][k] for k in screen)
    assert sum(rejected.values()) + doc["motion"]["footsteps_overwritten"] >= n_screen, rejected
    assert len(events) == sum(rejected.values())  # one event each (below the per-kind cap)
    printed = re.findall(r"refused \[(\w+)\]", faulted_run["stdout"])
    assert set(printed) == {k for k, v in rejected.items() if v}


def test_sdb_refuses_bad_footsteps_and_nothing_the_peer_built_is_applied(faulted_run) -> None:
    sdb = [msg.data for msg in faulted_run["log"] if msg.topic == "/sdb"]
    # (a "deadband snap refused" record is an intermediate try; the write after it is the verdict)
    planner = [
        w for w in sdb if w["source"] == "planner" and not w["reason"].startswith("deadband")
    ]
    assert planner and all(w["plan_seq"] is not None for w in planner)
    assert all(w["plan_seq"] < MARKER for w in planner if w["ok"]), "a peer's array was applied"
    refused = [w for w in planner if not w["ok"] and w["plan_seq"] >= MARKER]
    for kind, (_, v) in FAULTS.items():
        if v.startswith("sdb:"):
            assert any(v[4:] in w["reason"] for w in refused), (
                kind,
                [w["reason"] for w in refused],
            )
    assert all(w["ok"] for w in planner if w["plan_seq"] < MARKER)  # vision's own never refused
    received = [msg.data for msg in faulted_run["log"] if msg.topic == "/footsteps/received"]
    assert received and all(r["seq"] < MARKER for r in received)
    assert faulted_run["summary"]["motion"]["plans_refused"] == len(refused)
