"""Issue 17: faults must never hang a run or lose its result.

Real `stepstone` processes over real Zenoh on loopback, no mocks. Every wait is bounded (a guard, not
a measurement): the tests check what happened (exit codes, files, output lines, which processes are
left), never how long it took.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from shared.bus import BusConfig, StatusBoard, free_tcp_port, open_session
from shared.keys import Keys
from shared.log_reader import read_log

pytestmark = pytest.mark.slow
from procs import CLI, ENV  # noqa: E402

# ---------------------------------------------------------------------------------------------
# helpers


def _processes_with(marker: str) -> list[int]:
    pids = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit() and int(d.name) != os.getpid():
            try:
                cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
            except OSError:
                continue
            if marker in cmd:
                pids.append(int(d.name))
    return pids


def _all_running(commands: list[str], robot: str) -> bool:
    """Whether, for each of `commands`, a process of `robot` runs whose command line holds it."""
    lines = []
    for pid in _processes_with(f"--robot {robot}"):
        try:
            lines.append(Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode())
        except OSError:
            continue
    return all(any(c in ln for ln in lines) for c in commands)


def _gone(marker: str, within_s: float) -> list[int]:
    """The processes whose command line holds `marker`, after waiting (bounded) for none to be left."""
    end = time.monotonic() + within_s
    while _processes_with(marker) and time.monotonic() < end:
        time.sleep(0.1)
    return _processes_with(marker)


def _kill_all(marker: str) -> None:
    for pid in _processes_with(marker):
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass


def _robot(tag: str) -> str:
    return f"{tag}{os.getpid()}x{time.monotonic_ns() % 1_000_000}"


def _run(args: list[str], robot: str, timeout_s: float, env: dict | None = None):
    """`stepstone run ... --robot ROBOT` to the end (bounded); every process of the run is killed
    afterwards whatever happened, so a failing test leaves nothing behind."""
    try:
        return subprocess.run(
            [*CLI, "run", *args, "--robot", robot],
            capture_output=True,
            text=True,
            timeout=timeout_s,
            env=env or ENV,
        )
    finally:
        left = _gone(f"--robot {robot}", 10)
        _kill_all(f"--robot {robot}")
        assert left == [], f"processes left after the run: {left}"


class _Listener:
    """A Zenoh peer listening on a loopback port, seeing every process's Status."""

    def __init__(self, robot: str):
        self.port = free_tcp_port()
        self.keys = Keys.for_robot(robot)
        self.session = open_session(BusConfig.loopback_listener(self.port))
        self.board = StatusBoard(self.session, self.keys)

    @property
    def endpoint(self) -> str:
        return f"tcp/127.0.0.1:{self.port}"

    def close(self) -> None:
        self.board.close()
        self.session.close()


def _mount_full_tmpfs(where: Path, size: str = "64k") -> None:
    """A tiny tmpfs at `where` (root only); pytest.skip with the reason otherwise."""
    if os.geteuid() != 0:
        pytest.skip("mounting a tmpfs needs root")
    if shutil.which("mount") is None:
        pytest.skip("no mount command")
    where.mkdir()
    r = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(where)],
        capture_output=True,
        text=True,
        timeout=30,
    )
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs: {r.stderr.strip()[:200]}")


def _umount(where: Path) -> None:
    subprocess.run(["umount", "-l", str(where)], capture_output=True, timeout=30)


def _fill(where: Path) -> None:
    """Fill the file system of `where` until it is full."""
    fd = os.open(where / "filler", os.O_WRONLY | os.O_CREAT, 0o644)
    try:
        for size in (4096, 1):  # pages, then what is left below one
            try:
                while True:
                    os.write(fd, b"\0" * size)
            except OSError:
                pass
    finally:
        os.close(fd)


# ---------------------------------------------------------------------------------------------
# 1. a full disk


def test_a_full_disk_for_the_log_ends_the_walk_and_keeps_its_result(tmp_path):
    """The log's disk fills up while the robot walks: one `[motion] warning:` line at the first
    failed write, the walk goes on to its end, the summary (elsewhere) says the log is incomplete
    and why, no traceback, and no process is left."""
    tiny = tmp_path / "tiny"
    _mount_full_tmpfs(tiny)
    robot = _robot("fulllog")
    summary = tmp_path / "s.json"
    try:
        p = _run(
            ["--course", "flat", "--mode", "lockstep", "--timeout", "10"]
            + ["--log", str(tiny / "L.mcap"), "--summary", str(summary)],
            robot,
            300,
        )
    finally:
        _umount(tiny)
    out = p.stdout + p.stderr
    assert "Traceback" not in out, out[-3000:]
    doc = json.loads(summary.read_text())
    assert doc["result"] in ("completed", "stopped", "timeout"), doc.get("motion")
    assert p.returncode == (0 if doc["result"] == "completed" else 1), out[-3000:]
    warnings = [ln for ln in p.stdout.splitlines() if ln.startswith("[motion] warning:")]
    assert len(warnings) == 1 and "log" in warnings[0], warnings
    assert "No space left on device" in doc["motion"]["log_error"], doc["motion"]
    assert doc["motion"]["log_complete"] is False


def test_a_full_disk_for_the_summary_sends_it_to_stderr(tmp_path):
    """`--summary` on a full disk: no 0-byte or partial file left there, the summary JSON on
    stderr with a message naming the path and why, a non-zero exit, no traceback, no process left."""
    tiny = tmp_path / "tiny"
    _mount_full_tmpfs(tiny)
    robot = _robot("fullsum")
    target = tiny / "s.json"
    try:
        _fill(tiny)
        p = _run(
            ["--course", "flat", "--mode", "lockstep", "--timeout", "2"]
            + ["--no-log", "--summary", str(target)],
            robot,
            300,
        )
        left = sorted(x.name for x in tiny.iterdir())
    finally:
        _umount(tiny)
    out = p.stdout + p.stderr
    assert "Traceback" not in out, out[-3000:]
    assert p.returncode not in (0, 2), out[-3000:]
    assert left == ["filler"], left  # no summary, no temporary file
    msgs = [ln for ln in p.stderr.splitlines() if str(target) in ln]
    assert msgs and "No space left on device" in msgs[0], p.stderr[-2000:]
    docs = [json.loads(ln) for ln in p.stderr.splitlines() if ln.startswith("{")]
    assert len(docs) == 1 and docs[0]["course"] == "flat" and docs[0]["result"], p.stderr[-2000:]


# ---------------------------------------------------------------------------------------------
# 2. signals in every phase


def test_motion_alone_stops_on_sigterm_while_it_waits_for_its_peers(tmp_path):
    """No vision, no camera: SIGTERM while motion waits for them. It does not wait the peer wait
    out; it writes its summary ("stopped", the signal named) and a readable log, exit 1."""
    robot = _robot("peerwait")
    lst = _Listener(robot)
    summary, mcap, out = tmp_path / "s.json", tmp_path / "m.mcap", tmp_path / "motion.out"
    cmd = [*CLI, "motion", "--course", "flat", "--mode", "lockstep", "--robot", robot]
    cmd += ["--connect", lst.endpoint, "--listen", "tcp/127.0.0.1:0"]
    cmd += ["--summary", str(summary), "--log", str(mcap), "--wait-peers", "60"]
    proc = subprocess.Popen(cmd, stdout=out.open("w"), stderr=subprocess.STDOUT, env=ENV)
    try:
        assert lst.board.wait_for(["motion"], ["starting"], 120), out.read_text()[-2000:]
        proc.send_signal(signal.SIGTERM)
        rc = proc.wait(90)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
        lst.close()
    text = out.read_text()
    assert "not ready after" not in text, text[-2000:]  # it did not sit out the peer wait
    assert "Traceback" not in text, text[-2000:]
    assert rc == 1, text[-2000:]
    doc = json.loads(summary.read_text())
    assert doc["result"] == "stopped" and "SIGTERM" in doc["motion"]["stop_reason"], doc["motion"]
    assert "/summary" in {m.topic for m in read_log(mcap)}


def test_vision_stops_on_sigterm_during_its_warm_up(tmp_path):
    """SIGTERM while vision compiles its planner (an empty numba cache: the longest start-up; the
    launcher's PR_SET_PDEATHSIG sends exactly this when the launcher dies early). Vision leaves
    without finishing the warm-up or ever reporting ready, exit 0 (a clean shutdown)."""
    robot = _robot("warmup")
    lst = _Listener(robot)
    out = tmp_path / "vision.out"
    env = dict(ENV, NUMBA_CACHE_DIR=str(tmp_path / "numba-cache"))
    cmd = [*CLI, "vision", "--course", "stepping-stones", "--mode", "lockstep", "--robot", robot]
    cmd += ["--connect", lst.endpoint, "--listen", "tcp/127.0.0.1:0"]
    proc = subprocess.Popen(cmd, stdout=out.open("w"), stderr=subprocess.STDOUT, env=env)
    try:
        assert lst.board.wait_for(["vision"], ["starting"], 120), out.read_text()[-2000:]
        proc.send_signal(signal.SIGTERM)
        rc = proc.wait(120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
        lst.close()
    text = out.read_text()
    assert rc == 0 and "Traceback" not in text, text[-2000:]
    assert "ready:" not in text, text[-2000:]  # it did not sit out the warm-up
    assert "SIGTERM" in text, text[-2000:]


@pytest.mark.parametrize("when", ["started", "motion-waiting"])
def test_sigterm_to_the_launcher_early_leaves_no_process(tmp_path, when):
    """SIGTERM to `stepstone run` right after its processes started (all of them still importing),
    or once motion says it waits for its peers (vision still compiling its planner): every child
    exits, the launcher returns 1 (stopped) by itself, no traceback, and no process of the run is
    left; a motion that was waiting wrote its summary ("stopped")."""
    robot = _robot("termrun")
    summary = tmp_path / "s.json"
    env = dict(ENV, NUMBA_CACHE_DIR=str(tmp_path / "numba-cache"))  # a long vision start-up
    launcher = subprocess.Popen(
        [*CLI, "run", "--course", "stepping-stones", "--mode", "lockstep", "--no-log"]
        + ["--robot", robot, "--summary", str(summary)],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=env,
    )
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(launcher.stdout), daemon=True)
    reader.start()
    try:
        end = time.monotonic() + 120
        # each child past its exec: a child between fork and exec shows the launcher's command
        # line, and one in the middle of exec none (a bare count of 4 caught that and saw 3)
        children = [f"deploy.cli {name} " for name in ("camera", "vision", "motion")]
        while not (started := _all_running(children, robot)) and time.monotonic() < end:
            time.sleep(0.05)
        assert started, "".join(lines)[-2000:]
        while when == "motion-waiting" and time.monotonic() < end:
            if any(ln.startswith("[motion] waiting") for ln in list(lines)):
                break
            time.sleep(0.05)
        motion_waiting = any(ln.startswith("[motion] waiting") for ln in list(lines))
        launcher.send_signal(signal.SIGTERM)
        rc = launcher.wait(60)
        left = _gone(f"--robot {robot}", 20)
    finally:
        if launcher.poll() is None:
            launcher.kill()
        _kill_all(f"--robot {robot}")
    reader.join(5)
    text = "".join(lines)
    assert left == [], f"processes left after SIGTERM to the launcher: {left}\n{text[-2000:]}"
    assert rc == 1, text[-2000:]
    assert "Traceback" not in text, text[-2000:]
    if when == "motion-waiting":
        assert motion_waiting, text[-2000:]
        doc = json.loads(summary.read_text())
        assert doc["result"] == "stopped" and "SIGTERM" in doc["motion"]["stop_reason"], text
    elif summary.exists():
        assert json.loads(summary.read_text())["result"] == "stopped"


# ---------------------------------------------------------------------------------------------
# 3. bad settings before any process starts; a dead process ends the run


BAD_TOML = {
    "vision-bogus": ("[vision]\nbogus = 1\n", "[vision] bogus"),
    "motion-type": ('[motion]\nplan_timeout_s = "soon"\n', "[motion] plan_timeout_s"),
    "camera-bogus": ("[camera]\nwidth = 3\n", "[camera] width"),
    "unknown-section": ("[visoin]\nbogus = 1\n", "[visoin]"),
    "not-toml": ("[vision\n", "not valid TOML"),
}


@pytest.mark.parametrize("case", sorted(BAD_TOML))
def test_a_bad_config_is_refused_before_any_process_starts(tmp_path, case):
    text, field = BAD_TOML[case]
    cfg = tmp_path / "bad.toml"
    cfg.write_text(text)
    robot = _robot("badcfg")
    p = _run(
        ["--course", "flat", "--mode", "lockstep", "--config", str(cfg), "--no-log"]
        + ["--summary", str(tmp_path / "s.json")],
        robot,
        60,
    )
    assert p.returncode == 2, p.stdout[-2000:] + p.stderr[-2000:]
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"stepstone run: --config {cfg}: "), p.stderr
    assert field in lines[0], lines[0]
    assert p.stdout.strip() == "", p.stdout  # no process said anything: none started
    assert not (tmp_path / "s.json").exists()


@pytest.mark.parametrize(
    ("flags", "field"),
    [
        (["--config", "missing.toml"], "--config missing.toml"),
        (["--timeout", "-3"], "--timeout"),
        (["--log-rotate-mb", "-1"], "--log-rotate-mb"),
        (["--log-rotate-s", "0"], "--log-rotate-s"),
        (["--log-keep", "1"], "--log-keep"),
        (["--log-depth", "-2"], "--log-depth"),
        (["--seed", "-1"], "--seed"),
        (["--noise-draw", "-1"], "--noise-draw"),
        (["--log", "{tmp}"], "--log {tmp}"),
        (["--log", "{tmp}/exists.mcap"], "--log {tmp}/exists.mcap"),
    ],
)
def test_bad_flags_are_refused_before_any_process_starts(tmp_path, flags, field):
    (tmp_path / "exists.mcap").write_bytes(b"an older run's log")
    flags = [f.replace("{tmp}", str(tmp_path)) for f in flags]
    field = field.replace("{tmp}", str(tmp_path))
    robot = _robot("badflag")
    args = ["--course", "flat", "--mode", "lockstep", "--summary", str(tmp_path / "s.json")]
    if "--log" not in flags:
        args.append("--no-log")
    p = _run([*args, *flags], robot, 60)
    assert p.returncode == 2, p.stdout[-2000:] + p.stderr[-2000:]
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("stepstone run: "), p.stderr
    assert field in lines[0] and "Traceback" not in p.stderr, lines[0]
    assert p.stdout.strip() == "", p.stdout
    assert not (tmp_path / "s.json").exists()
    assert (tmp_path / "exists.mcap").read_bytes() == b"an older run's log"


def test_eval_refuses_a_bad_config_before_any_run(tmp_path):
    cfg = tmp_path / "bad.toml"
    cfg.write_text("[vision]\nbogus = 1\n")
    p = subprocess.run(
        [*CLI, "eval", "--course", "flat", "--seeds", "2", "--config", str(cfg)],
        capture_output=True,
        text=True,
        timeout=60,
        env=ENV,
    )
    assert p.returncode == 2, p.stdout[-2000:] + p.stderr[-2000:]
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "[vision] bogus" in lines[0] and str(cfg) in lines[0], p.stderr


def test_bench_refuses_a_negative_sample_count():
    p = subprocess.run(
        [*CLI, "bench", "loop", "-n", "-5", "--json"],
        capture_output=True,
        text=True,
        timeout=120,
        env=ENV,
    )
    assert p.returncode == 2, p.stdout[-2000:]
    assert "-n" in p.stderr and p.stdout.strip() == ""


def test_a_process_dying_early_ends_the_run_and_is_named(tmp_path):
    """SIGKILL of vision once it is ready: the run does not wait its timeouts out; it ends with a
    non-zero exit, a line naming vision, its exit code and its last output line, and no process
    of the run is left."""
    robot = _robot("earlyexit")
    summary = tmp_path / "s.json"
    launcher = subprocess.Popen(
        [*CLI, "run", "--course", "stepping-stones", "--mode", "lockstep", "--no-log"]
        + ["--robot", robot, "--summary", str(summary)],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=ENV,
    )
    lines: list[str] = []
    killed = threading.Event()

    def read() -> None:
        for line in launcher.stdout:
            lines.append(line)
            if line.startswith("[vision] ready") and not killed.is_set():
                for pid in _processes_with("deploy.cli vision --course stepping-stones"):
                    if f"--robot {robot}" in " ".join(_cmdline(pid)):
                        os.kill(pid, signal.SIGKILL)
                        killed.set()

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    try:
        rc = launcher.wait(240)
        left = _gone(f"--robot {robot}", 20)
    finally:
        if launcher.poll() is None:
            launcher.kill()
        _kill_all(f"--robot {robot}")
    reader.join(5)
    text = "".join(lines)
    assert killed.is_set(), text[-2000:]
    assert left == [], left
    assert rc not in (0, 2), text[-2000:]
    named = [ln for ln in lines if ln.startswith("[run] vision exited")]
    assert named, text[-3000:]
    assert "code -9" in named[0] and "[vision] ready" in named[0], named[0]
    doc = json.loads(summary.read_text())
    assert doc["result"] == "stopped" and doc["aborted"]["process"] == "vision", doc.get("aborted")


def _cmdline(pid: int) -> list[str]:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().decode(errors="replace").split("\0")
    except OSError:
        return []


def test_a_run_refuses_an_existing_log_and_leaves_no_temporary_folder(tmp_path):
    """Two runs with the same `--log`: the second is refused (exit 2, the path named) and the
    first one's log is untouched; a run leaves no `stepstone-run-*` folder in the temp directory."""
    tmpdir = tmp_path / "tmp"
    tmpdir.mkdir()
    env = dict(ENV, TMPDIR=str(tmpdir))
    log = tmp_path / "run.mcap"
    robot = _robot("twice")
    first = _run(
        ["--course", "flat", "--mode", "lockstep", "--timeout", "1", "--quiet"]
        + ["--log", str(log), "--summary", str(tmp_path / "a.json")],
        robot,
        240,
        env,
    )
    assert first.returncode in (0, 1), first.stdout[-2000:] + first.stderr[-2000:]
    assert [x.name for x in tmpdir.iterdir() if x.name.startswith("stepstone-run-")] == []
    before = log.read_bytes()
    assert len(before) > 0
    second = _run(
        ["--course", "flat", "--mode", "lockstep", "--timeout", "1"]
        + ["--log", str(log), "--summary", str(tmp_path / "b.json")],
        robot,
        60,
        env,
    )
    assert second.returncode == 2 and str(log) in second.stderr, second.stderr
    assert log.read_bytes() == before
    assert not (tmp_path / "b.json").exists()


# ---------------------------------------------------------------------------------------------
# 2b. the same through `stepstone motion` on its own


def test_motion_refuses_bad_log_flags_itself(tmp_path):
    p = subprocess.run(
        [*CLI, "motion", "--course", "flat", "--mode", "lockstep", "--log", str(tmp_path)]
        + ["--log-rotate-mb", "-1", "--wait-peers", "1"],
        capture_output=True,
        text=True,
        timeout=120,
        env=ENV,
    )
    assert p.returncode == 2, p.stdout[-2000:] + p.stderr[-2000:]
    assert "Traceback" not in p.stderr and "--log" in p.stderr, p.stderr


if __name__ == "__main__":  # pragma: no cover
    sys.exit(pytest.main([__file__, "-v"]))


def _eval_markers(first_seed: int, n: int) -> list[str]:
    return [f"--seed {s} " for s in range(first_seed, first_seed + n)]


def _left(markers: list[str], within_s: float) -> list[int]:
    end = time.monotonic() + within_s
    while True:
        left = [pid for m in markers for pid in _processes_with(m)]
        if not left or time.monotonic() > end:
            return left
        time.sleep(0.2)


def _eval_with_runs_in_flight(tmp_path, first_seed: int) -> subprocess.Popen:
    """`stepstone eval` of 4 runs, 2 at a time, of a 40 m walk (longer than any wait below: a run
    left behind is still there), once a run's three processes are up."""
    course = tmp_path / "long.json"
    ground = {"id": "ground", "center": [20.0, 0.0, -0.05], "size": [42.0, 2.0, 0.1], "yaw": 0.0}
    course.write_text(json.dumps({"name": "long", "start": {"x": 0.0, "y": 0.0, "yaw": 0.0},
                                  "goal": {"x": 40.0, "y": 0.0}, "blocks": [ground]}))  # fmt: skip
    p = subprocess.Popen(
        [*CLI, "eval", "--course", str(course), "--seeds", "4", "--first-seed", str(first_seed),
         "--jobs", "2", "--report", str(tmp_path / "rep"), "--json"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV,
    )  # fmt: skip
    markers = _eval_markers(first_seed, 4)
    end = time.monotonic() + 120
    while time.monotonic() < end and p.poll() is None:
        if sum(len(_processes_with(m)) for m in markers) >= 4:  # a run and its children
            return p
        time.sleep(0.2)
    p.kill()
    raise AssertionError(f"no run of the eval came up (exit {p.poll()})")


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_an_interrupted_eval_stops_its_runs_and_reports_the_runs_done(tmp_path, sig):
    first = 41000 + os.getpid() % 1000 * 8
    markers = _eval_markers(first, 4)
    p = _eval_with_runs_in_flight(tmp_path, first)
    try:
        p.send_signal(sig)
        out, err = p.communicate(timeout=90)
    finally:
        if p.poll() is None:
            p.kill()
        left = _left(markers, 30)
        for pid in left:
            os.kill(pid, signal.SIGKILL)
    assert p.returncode == 128 + sig, err[-2000:]
    assert not left, f"processes of the eval's runs left: {left}"
    assert "Traceback" not in err, err[-3000:]
    assert f"{sig.name}: stopped after" in err
    rep = json.loads(out)
    assert rep["interrupted"] == sig.name and len(rep["runs"]) < 4
    saved = json.loads((tmp_path / "rep" / "eval.json").read_text())
    assert saved["interrupted"] == sig.name
    assert "Interrupted" in (tmp_path / "rep" / "eval.md").read_text()


def test_a_killed_eval_leaves_no_run_behind(tmp_path):
    first = 42000 + os.getpid() % 1000 * 8
    markers = _eval_markers(first, 4)
    p = _eval_with_runs_in_flight(tmp_path, first)
    p.kill()  # SIGKILL: no handler runs; each run's death signal stops it and its processes
    p.communicate(timeout=30)
    left = _left(markers, 30)
    for pid in left:
        os.kill(pid, signal.SIGKILL)
    assert not left, f"processes of the eval's runs left: {left}"
