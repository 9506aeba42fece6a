"""The whole system: motion, vision and camera as real OS processes over real Zenoh on loopback.

No mocks: every test starts `stepstone ...` subprocesses with free ports and no multicast scouting, and
reads what they write (summary JSON, MCAP log, exit codes). Lockstep mode keeps them deterministic.
"""

from __future__ import annotations

import json
import math
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from shared.analysis import analyze
from shared.bus import free_tcp_port
from shared.log_reader import read_log

pytestmark = pytest.mark.slow
from procs import CLI, ENV  # noqa: E402
from procs import mesh as _mesh  # noqa: E402


def run_cli(args: list[str], timeout: float = 240) -> subprocess.CompletedProcess:
    return subprocess.run([*CLI, *args], capture_output=True, text=True, timeout=timeout, env=ENV)


def test_bad_course_is_refused_before_any_process_starts(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text(
        json.dumps(
            {
                "name": "x",
                "start": {"x": 0, "y": 0},
                "goal": {"x": 1},
                "blocks": [{"id": "a", "center": [0, 0, 0], "size": [1, 1, -1]}],
            }
        )
    )
    p = run_cli(
        ["run", "--course", str(bad), "--mode", "lockstep", "--summary", str(tmp_path / "s.json")],
        60,
    )
    assert p.returncode == 2
    assert "blocks[0].size[2]" in p.stderr
    assert not (tmp_path / "s.json").exists()


def _processes_with(marker: str) -> list[int]:
    pids = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                if marker in (d / "cmdline").read_bytes().replace(b"\0", b" ").decode(
                    errors="replace"
                ):
                    pids.append(int(d.name))
            except OSError:
                continue
    return pids


def test_no_process_outlives_a_killed_launcher(tmp_path):
    """SIGKILL of `stepstone run` mid-course: its three processes end on their own (SIGTERM from
    the kernel: PR_SET_PDEATHSIG) instead of walking or waiting on, and none hangs at exit."""
    robot = f"orphan{os.getpid()}"
    launcher = subprocess.Popen(
        [
            *CLI,
            "run",
            "--course",
            "stepping-stones",
            "--mode",
            "lockstep",
            "--no-log",
            "--robot",
            robot,
            "--summary",
            str(tmp_path / "s.json"),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=ENV,
    )
    try:
        deadline = time.monotonic() + 120
        for line in launcher.stdout:  # walking has started
            if line.startswith("[motion] t=") or time.monotonic() > deadline:
                break
        assert len(_processes_with(f"--robot {robot}")) == 4  # launcher + camera, vision, motion
        launcher.kill()
        launcher.wait(10)
        launcher.stdout.close()  # the children's output pipe has no reader any more
        end = time.monotonic() + 30
        while _processes_with(f"--robot {robot}") and time.monotonic() < end:
            time.sleep(0.2)
        left = _processes_with(f"--robot {robot}")
    finally:
        for pid in _processes_with(f"--robot {robot}"):
            os.kill(pid, signal.SIGKILL)
    assert left == [], f"processes left after the launcher was killed: {left}"


def test_lockstep_runs_are_deterministic(tmp_path):
    """Same course and seed twice in lockstep => identical footstep sequences (issue 5)."""
    steps = []
    for k in range(2):
        s = tmp_path / f"s{k}.json"
        p = run_cli(
            [
                "run",
                "--course",
                "stepping-stones",
                "--seed",
                "1",
                "--mode",
                "lockstep",
                "--timeout",
                "3.5",
                "--summary",
                str(s),
                "--quiet",
            ]
        )
        assert p.returncode in (0, 1), p.stdout + p.stderr
        doc = json.loads(s.read_text())
        assert doc["mode"] == "lockstep" and doc["latency_ms"]["planning"]["n"] > 0
        steps.append([(st["foot"], st["block"], st["target"], st["landed"]) for st in doc["steps"]])
    assert len(steps[0]) >= 2, "the robot should have taken steps on planned footholds"
    assert steps[0] == steps[1]


def _start(name: str, args: list[str], log: Path, prefix: tuple[str, ...] = ()) -> subprocess.Popen:
    """`stepstone NAME ARGS` in its own session, output to `log`; `prefix` runs it under another
    command (e.g. unshare)."""
    return subprocess.Popen(
        [*prefix, *CLI, name, *args],
        stdout=log.open("w"),
        stderr=subprocess.STDOUT,
        env=ENV,
        start_new_session=True,
    )


def test_vision_killed_mid_course_motion_stops_safely(tmp_path):
    """SIGKILL the vision process while walking: motion finishes its step, stops in double support
    (no fall), ends `stopped`, and still writes its summary and a readable MCAP log (issue 5)."""
    ports = {n: free_tcp_port() for n in ("motion", "vision", "camera")}
    cfg = tmp_path / "c.toml"
    cfg.write_text(
        "[motion]\nlockstep_lost_timeout_s = 0.5\nlockstep_reply_timeout_s = 3.0\nstop_timeout_s = 1.5\n"
    )

    def bus(me: str) -> list[str]:
        return _mesh(ports, me)

    common = [
        "--course",
        "stepping-stones",
        "--seed",
        "2",
        "--mode",
        "lockstep",
        "--config",
        str(cfg),
    ]
    summary, mcap = tmp_path / "summary.json", tmp_path / "run.mcap"
    logs = {n: tmp_path / f"{n}.out" for n in ports}
    procs = {}
    try:
        procs["camera"] = _start("camera", [*common, *bus("camera")], logs["camera"])
        procs["vision"] = _start("vision", [*common, *bus("vision")], logs["vision"])
        procs["motion"] = _start(
            "motion",
            [
                *common,
                *bus("motion"),
                "--summary",
                str(summary),
                "--log",
                str(mcap),
                "--timeout",
                "40",
            ],
            logs["motion"],
        )
        deadline = time.monotonic() + 150
        killed_at_steps = None
        while time.monotonic() < deadline and procs["motion"].poll() is None:
            text = logs["motion"].read_text()
            m = re.findall(r"steps\s+(\d+)", text)
            if m and int(m[-1]) >= 2 and killed_at_steps is None:
                procs["vision"].send_signal(signal.SIGKILL)
                killed_at_steps = int(m[-1])
            time.sleep(0.2)
        assert killed_at_steps is not None, logs["motion"].read_text()[-2000:]
        assert procs["motion"].wait(120) == 1
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.kill()
                p.wait(10)
    doc = json.loads(summary.read_text())
    assert doc["result"] == "stopped", doc.get("motion")
    assert doc["motion"]["fall_reason"] is None
    assert len(doc["steps"]) <= killed_at_steps + 2 + 1  # the step under way, at most one more
    topics = {m.topic for m in read_log(mcap)}
    assert {"/summary", "/steps/landed", "/loop", "/latency", "/sdb"} <= topics
    # the log explains the run: `stepstone analyze` recomputes the summary's figures from it
    report = analyze(mcap)
    assert report["agreement"]["ok"], report["agreement"]


def _walk(tmp_path, course: str, seed: int) -> dict:
    s = tmp_path / f"{course}-{seed}.json"
    p = run_cli(
        [
            "run",
            "--course",
            course,
            "--seed",
            str(seed),
            "--mode",
            "lockstep",
            "--summary",
            str(s),
            "--no-log",
            "--quiet",
        ],
        400,
    )
    doc = json.loads(s.read_text())
    assert p.returncode == (0 if doc["result"] == "completed" else 1), p.stdout[-2000:]
    return doc


def assert_cpu_section(doc: dict) -> None:
    """Issue 16.1: the walk's wall time and each process's CPU over it, all three on this host."""
    wall, cpu = doc["wall_s"], doc["cpu"]
    assert wall > 0 and cpu["measured"] == ["motion", "vision", "camera"]
    for name in cpu["measured"]:
        c = cpu[name]
        assert c["cpu_s"] > 0 and c["core_share"] == pytest.approx(c["cpu_s"] / wall, abs=1e-4)
    total = sum(cpu[n]["cpu_s"] for n in cpu["measured"])
    assert cpu["total_core_share"] == pytest.approx(total / wall, abs=1e-3)
    # and motion's share by thread: the loop's, and no log writer (these runs have --no-log)
    threads = cpu["motion"]["threads"]
    assert threads["loop"] is not None and threads["log_writer"] is None


def test_stepping_stones_completes_with_every_sole_on_a_stone(tmp_path):
    """Paper VII-A in the closed loop: 3 m of stones, 0.3 m apart per footstep, >= 0.3 m/s."""
    doc = _walk(tmp_path, "stepping-stones", 0)
    assert doc["result"] == "completed", doc.get("motion")
    assert all(st["block"] is not None and st["edge_margin_m"] > 0 for st in doc["steps"]), doc[
        "steps"
    ]
    assert doc["mean_speed_mps"] >= 0.3
    assert doc["latency_ms"]["replan"]["n"] > 0 and doc["latency_ms"]["mapping"]["n"] > 0
    # one host, one clock: the link is each answer's own way, measured, not half a round trip
    link = doc["motion"]["link"]
    assert link["method"] == "one_clock" and link["one_clock_n"] == doc["latency_ms"]["link"]["n"]
    assert_cpu_section(doc)


def test_a_realtime_run_reports_its_latencies_and_the_hosts_stalls(tmp_path):
    """Issue 5's realtime point through `stepstone run`: the course completes, every latency figure
    is there, and the launcher's stall sentinel says how much of the run the host did not run us."""
    s = tmp_path / "rt.json"
    p = run_cli(
        ["run", "--course", "stepping-stones", "--seed", "1", "--mode", "realtime"]
        + ["--summary", str(s), "--no-log", "--quiet"],
        400,
    )
    doc = json.loads(s.read_text())
    assert p.returncode == 0 and doc["result"] == "completed", p.stdout[-2000:]
    assert all(doc["latency_ms"][k]["n"] > 0 for k in ("mapping", "planning", "link", "replan"))
    host = doc["host"]
    assert len(host["sentinels"]) == len(os.sched_getaffinity(0))  # one per CPU
    for x in host["sentinels"]:
        assert x["sentinel"]["policy"] in ("SCHED_FIFO", "SCHED_OTHER")
        assert x["wakeups"] > 0 and x["stalls"] >= 0
        # all CPUs at once: never more stalled time than any one of them saw (an intersection)
        assert host["stalled_fraction"] <= x["stalled_fraction"] + 1e-5
    assert 0.0 <= host["stalled_fraction"] < 1.0
    if all(x["sentinel"]["policy"] == "SCHED_FIFO" for x in host["sentinels"]):  # root here
        model = host["stall_model_p99_ms"]
        assert set(model) == {"link", "replan"}
        assert all(math.isfinite(v) and v >= 0 for v in model.values())
    assert "host: stalled" in p.stdout
    assert_cpu_section(doc)
    assert "  cpu: motion " in p.stdout


def _can_shift_the_clock() -> str | None:
    """Why a time namespace with a shifted monotonic clock cannot be made here (None if it can)."""
    try:
        r = subprocess.run(
            ["unshare", "--time", "--fork", "--monotonic", "100", "true"],
            capture_output=True,
            text=True,
            timeout=10,
        )
    except (OSError, subprocess.TimeoutExpired) as e:
        return f"unshare: {e}"
    return None if r.returncode == 0 else f"unshare --time: {r.stderr.strip()[:200]}"


def test_two_clocks_100_s_apart_still_give_true_latencies(tmp_path):
    """Vision and camera on a "host" whose monotonic clock is 100 s ahead of motion's (a time
    namespace): no stamp of one clock is compared with the other's. Motion sees another clock, measures
    the link as half a round trip, and every latency stays a real transport / processing time. On
    loopback (one clock) the same figures are one-way (test_stepping_stones_... checks the method)."""
    why = _can_shift_the_clock()
    if why:
        pytest.skip(why)
    ports = {n: free_tcp_port() for n in ("motion", "vision", "camera")}
    common = ["--course", "stepping-stones", "--seed", "1", "--mode", "lockstep"]
    summary = tmp_path / "summary.json"
    logs = {n: tmp_path / f"{n}.out" for n in ports}
    ahead = ("unshare", "--time", "--fork", "--monotonic", "100")
    procs: dict[str, subprocess.Popen] = {}

    def start(name: str, args: list[str], prefix: tuple[str, ...]) -> subprocess.Popen:
        return _start(name, [*common, *_mesh(ports, name), *args], logs[name], prefix)

    try:
        procs["camera"] = start("camera", [], ahead)
        procs["vision"] = start("vision", [], ahead)
        procs["motion"] = start("motion", ["--summary", str(summary), "--timeout", "60"], ())
        code = procs["motion"].wait(300)
    finally:
        for p in procs.values():
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGKILL)  # unshare's child too
                p.wait(10)
    assert code == 0, logs["motion"].read_text()[-2000:]
    doc = json.loads(summary.read_text())
    assert doc["result"] == "completed"
    link = doc["motion"]["link"]
    assert link["method"] == "half_round_trip" and link["one_clock_n"] == 0, link
    lat = doc["latency_ms"]
    assert lat["link"]["n"] > 0 and lat["link"] == link["half_round_trip_ms"]
    # 100 s of clock offset would show in any figure that mixed the clocks
    for k in ("mapping", "planning", "link", "replan"):
        assert lat[k]["n"] > 0 and 0 <= lat[k]["max"] < 5_000, (k, lat[k])


def test_a_drifting_vio_frame_is_followed(tmp_path):
    """The map (VIO frame) drifts from motion's frame by ~10 cm over the course (a T265-like random
    walk, 15x the default): vision answers in motion's frame (vision_pc/alignment.py), so every sole
    still lands on a stone. Without the alignment the footsteps are off by the drift and the robot
    steps off the stones."""
    cfg = tmp_path / "drift.toml"
    cfg.write_text(
        "[camera.vio]\npos_drift_m_per_sqrt_s = 0.03\nyaw_drift_rad_per_sqrt_s = 0.005\n"
    )
    s = tmp_path / "drift.json"
    p = run_cli(
        ["run", "--course", "stepping-stones", "--seed", "2", "--mode", "lockstep", "--config",
         str(cfg), "--summary", str(s), "--no-log"],
        400,
    )  # fmt: skip
    doc = json.loads(s.read_text())
    assert doc["result"] == "completed", p.stdout[-3000:]
    assert all(st["block"] is not None and st["edge_margin_m"] > 0 for st in doc["steps"]), doc[
        "steps"
    ]
    apart = [float(v) for v in re.findall(r"map-motion frames ([0-9.]+) cm apart", p.stdout)]
    assert apart and max(apart) > 3.0, p.stdout[-3000:]  # the drift was real


def test_moving_stone_is_followed_mid_swing(tmp_path):
    """Paper VII-B: the stone under the landing foot is pulled 8 cm during the swing; the landing is
    re-planned within that swing and the sole lands on the stone where it now is."""
    doc = _walk(tmp_path, "moving-stone", 1)
    assert doc["result"] == "completed", doc.get("motion")
    on_s5 = [st for st in doc["steps"] if st["block"] == "s5"]
    assert on_s5 and on_s5[0]["replanned_mid_swing"] and on_s5[0]["edge_margin_m"] > 0, doc["steps"]


def test_restarted_vision_lets_walking_resume(tmp_path):
    """Vision killed mid-course: the robot stands in double support; a new vision process on the same
    endpoint brings plans back and the walk resumes and completes (issue 5)."""
    ports = {n: free_tcp_port() for n in ("motion", "vision", "camera")}
    cfg = tmp_path / "c.toml"
    cfg.write_text(
        "[motion]\nlockstep_lost_timeout_s = 0.5\nlockstep_reply_timeout_s = 3.0\nstop_timeout_s = 30.0\n"
    )

    def bus(me: str) -> list[str]:
        return _mesh(ports, me)

    common = [
        "--course",
        "stepping-stones",
        "--seed",
        "3",
        "--mode",
        "lockstep",
        "--config",
        str(cfg),
    ]
    summary = tmp_path / "summary.json"
    logs = {n: tmp_path / f"{n}.out" for n in ("motion", "vision", "vision2", "camera")}
    procs = {}
    try:
        procs["camera"] = _start("camera", [*common, *bus("camera")], logs["camera"])
        procs["vision"] = _start("vision", [*common, *bus("vision")], logs["vision"])
        procs["motion"] = _start(
            "motion",
            [*common, *bus("motion"), "--summary", str(summary), "--timeout", "60"],
            logs["motion"],
        )
        deadline = time.monotonic() + 200
        state = "walking"
        while time.monotonic() < deadline and procs["motion"].poll() is None:
            text = logs["motion"].read_text()
            steps = [int(v) for v in re.findall(r"steps\s+(\d+)", text)]
            if state == "walking" and steps and steps[-1] >= 2:
                procs["vision"].send_signal(signal.SIGKILL)
                procs["vision"].wait(10)
                state = "killed"
            elif state == "killed" and "stopping in double support" in text:
                procs["vision2"] = _start("vision", [*common, *bus("vision")], logs["vision2"])
                state = "restarted"
            time.sleep(0.2)
        assert state == "restarted", logs["motion"].read_text()[-2000:]
        assert procs["motion"].wait(120) == 0, logs["motion"].read_text()[-2000:]
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.kill()
                p.wait(10)
    text = logs["motion"].read_text()
    assert "plans are back" in text
    doc = json.loads(summary.read_text())
    assert doc["result"] == "completed" and doc["motion"]["fall_reason"] is None


def test_rogue_footsteps_and_garbage_never_become_falls(tmp_path):
    """A peer answers every other plan request first, with footsteps beyond the 0.5 m bound and on the
    wrong side, and sprays random bytes on the footsteps key: motion refuses them with a reason, counts
    the garbage, and walks on with vision's valid plans (issue 7: faults never become falls)."""
    ports = {n: free_tcp_port() for n in ("motion", "vision", "camera")}
    common = ["--course", "stepping-stones", "--seed", "1", "--mode", "lockstep"]
    summary = tmp_path / "summary.json"
    logs = {n: tmp_path / f"{n}.out" for n in ("motion", "vision", "camera", "rogue")}
    procs = {}
    try:
        procs["camera"] = _start("camera", [*common, *_mesh(ports, "camera")], logs["camera"])
        procs["vision"] = _start("vision", [*common, *_mesh(ports, "vision")], logs["vision"])
        rogue = [sys.executable, str(Path(__file__).with_name("rogue_peer.py"))]
        for p in ports.values():
            rogue += ["--connect", f"tcp/127.0.0.1:{p}"]
        procs["rogue"] = subprocess.Popen(
            rogue, stdout=logs["rogue"].open("w"), stderr=subprocess.STDOUT, env=ENV
        )
        time.sleep(1.0)
        procs["motion"] = _start(
            "motion",
            [*common, *_mesh(ports, "motion"), "--summary", str(summary), "--timeout", "40"],
            logs["motion"],
        )
        rc = procs["motion"].wait(240)
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.kill()
                p.wait(10)
    doc = json.loads(summary.read_text())
    m = doc["motion"]
    assert rc in (0, 1) and doc["result"] in ("completed", "stopped"), (doc["result"], m)
    assert m["fall_reason"] is None
    assert m["plans_refused"] > 0 and m["footsteps_decode_failures"] > 0, m
    assert "refused" in logs["motion"].read_text()
    assert all(st["block"] is not None and st["edge_margin_m"] > 0 for st in doc["steps"])
