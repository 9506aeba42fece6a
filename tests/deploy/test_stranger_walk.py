"""A walking robot on the authenticated bus: strangers on the same network cannot make it step.

Real processes over real Zenoh on loopback, lockstep, with the shipped files rendered by
deploy/make_credentials.sh: motion listens with acl-motion-listen.json5 (user/password + the ACL),
vision connects with auth-vision-connect.json5 (and listens for the camera), camera with
auth-camera.json5. Beside them, `tests/rogue_peer.py --mode stranger` processes answer every plan
request they can see at once, with a perfect echo and footsteps 0.4 m to the outside of the
landing the robot holds (into the pit), and flood guessed answers at 200 Hz; every array they
build has seq >= MARKER:
- no credentials, connecting to motion and to vision;
- the vision user with a wrong password;
- the observer user (valid credentials, read-only in the ACL) as a client of motion: it sees the
  plan requests, its footsteps must be dropped by the ACL;
- the observer user as a client of the vision process's listener (the camera's port): before
  auth-vision-connect.json5 had its deny list, vision routed this client's footsteps on to motion
  over its own link, as user "vision", past motion's ACL (the robot took a stranger's footstep).
The course must be completed, and nothing a stranger sent may reach the motion process: no array
with seq >= MARKER in any SDB write, received array or rejection, no decode failure, no rejection
at all.
"""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from shared.bus import free_tcp_port
from shared.log_reader import read_log

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(shutil.which("openssl") is None, reason="openssl not installed"),
]
ROOT = Path(__file__).resolve().parents[2]
MARKER = 10**9
ENV = dict(
    os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"), PYTHONUNBUFFERED="1", RUST_LOG="error"
)
from procs import CLI  # noqa: E402
from procs import stop as _stop  # noqa: E402


def _wait_port(port: int, timeout_s: float = 60.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return True
        time.sleep(0.1)
    return False


@pytest.fixture(scope="module")
def guarded_walk(tmp_path_factory: pytest.TempPathFactory) -> dict:
    tmp = tmp_path_factory.mktemp("stranger")
    creds = tmp / "zenoh"
    r = subprocess.run(
        ["bash", str(ROOT / "deploy" / "make_credentials.sh"), str(creds)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 0, r.stderr
    pw = dict(ln.split(":", 1) for ln in (creds / "users.txt").read_text().splitlines())
    wrong = tmp / "wrong-password.json5"
    wrong.write_text(
        (creds / "auth-vision-connect.json5").read_text().replace(pw["vision"], "0" * 32)
    )
    pm, pv = free_tcp_port(), free_tcp_port()
    motion_ep, vision_ep = f"tcp/127.0.0.1:{pm}", f"tcp/127.0.0.1:{pv}"
    robot = f"guarded{os.getpid()}"
    common = ["--course", "stepping-stones", "--seed", "2", "--mode", "lockstep", "--robot", robot]
    summary, mcap = tmp / "summary.json", tmp / "run.mcap"
    outs: dict[str, Path] = {}
    procs: dict[str, subprocess.Popen] = {}

    def start(name: str, cmd: list[str]) -> None:
        outs[name] = tmp / f"{name}.out"
        procs[name] = subprocess.Popen(
            cmd, env=ENV, cwd=ROOT, stdout=outs[name].open("w"), stderr=subprocess.STDOUT
        )

    peer = [
        sys.executable,
        str(ROOT / "tests" / "rogue_peer.py"),
        "--mode",
        "stranger",
        "--robot",
        robot,
        "--max-s",
        "300",
        "--rate",
        "200",
    ]
    try:
        start(
            "motion",
            [
                *CLI,
                "motion",
                *common,
                "--zenoh-config",
                str(creds / "acl-motion-listen.json5"),
                "--listen",
                motion_ep,
                "--summary",
                str(summary),
                "--log",
                str(mcap),
                "--timeout",
                "40",
            ],
        )
        assert _wait_port(pm), outs["motion"].read_text()
        start(
            "vision",
            [
                *CLI,
                "vision",
                *common,
                "--zenoh-config",
                str(creds / "auth-vision-connect.json5"),
                "--connect",
                motion_ep,
                "--listen",
                vision_ep,
            ],
        )
        start(
            "camera",
            [
                *CLI,
                "camera",
                *common,
                "--zenoh-config",
                str(creds / "auth-camera.json5"),
                "--connect",
                motion_ep,
                "--connect",
                vision_ep,
            ],
        )
        assert _wait_port(pv), outs["vision"].read_text()
        start(
            "nocreds",
            [*peer, "--connect", motion_ep, "--connect", vision_ep, "--listen", "tcp/127.0.0.1:0"],
        )
        start(
            "wrongpw",
            [
                *peer,
                "--zenoh-config",
                str(wrong),
                "--connect",
                motion_ep,
                "--connect",
                vision_ep,
                "--listen",
                "tcp/127.0.0.1:0",
            ],
        )
        start(
            "observer",
            [*peer, "--zenoh-config", str(creds / "auth-observer.json5"), "--connect", motion_ep],
        )
        start(
            "observer_via_vision",
            [*peer, "--zenoh-config", str(creds / "auth-observer.json5"), "--connect", vision_ep],
        )
        rc = procs["motion"].wait(300)
    finally:
        for name in (
            "nocreds",
            "wrongpw",
            "observer",
            "observer_via_vision",
            "motion",
            "vision",
            "camera",
        ):
            if name in procs:
                _stop(procs[name])
    strangers = {}
    for name in ("nocreds", "wrongpw", "observer", "observer_via_vision"):
        lines = [ln for ln in outs[name].read_text().splitlines() if ln.startswith("{")]
        assert lines, (name, outs[name].read_text()[-2000:])
        strangers[name] = json.loads(lines[-1])
    return {
        "rc": rc,
        "summary": json.loads(summary.read_text()),
        "strangers": strangers,
        "log": list(read_log(mcap)),
        "stdout": outs["motion"].read_text(),
    }


def test_strangers_tried_hard(guarded_walk) -> None:
    s = guarded_walk["strangers"]
    for name, rep in s.items():
        assert rep["sent"].get("guess", 0) > 0, (name, rep)  # they flooded during the walk
    assert not s["nocreds"]["linked"] and not s["wrongpw"]["linked"], s  # refused at the handshake
    assert s["nocreds"]["requests_seen"] == 0 and s["wrongpw"]["requests_seen"] == 0
    # the observer identity is on the bus (at motion, and at vision's listener): it saw the plan
    # requests and answered each at once, with a perfect echo
    for name in ("observer", "observer_via_vision"):
        assert s[name]["linked"] and s[name]["requests_seen"] > 20, (name, s[name])
        assert s[name]["sent"].get("answer", 0) == s[name]["requests_seen"]


def test_the_course_is_completed_on_vision_s_footsteps_only(guarded_walk) -> None:
    doc = guarded_walk["summary"]
    m = doc["motion"]
    assert guarded_walk["rc"] == 0 and doc["result"] == "completed", (doc["result"], m)
    assert m["fall_reason"] is None
    assert all(st["block"] is not None and st["edge_margin_m"] > 0 for st in doc["steps"])
    # nothing a stranger sent reached the motion process at all
    assert m["footsteps_decode_failures"] == 0
    assert sum(m["footsteps_rejected"].values()) == 0, m["footsteps_rejected"]
    assert m["footsteps_received"] == m["requests"] and m["requests_unanswered"] == 0
    log = guarded_walk["log"]
    sdb = [x.data for x in log if x.topic == "/sdb" and x.data["source"] == "planner"]
    assert sdb and all(w["plan_seq"] is not None and w["plan_seq"] < MARKER for w in sdb)
    assert all(w["request_seq"] <= m["requests"] for w in sdb)
    received = [x.data for x in log if x.topic == "/footsteps/received"]
    assert received and all(r["seq"] < MARKER for r in received)
    assert not [
        x
        for x in log
        if x.topic == "/events" and x.data.get("name") in ("footsteps_rejected", "bad_input")
    ]
    assert str(MARKER)[:4] not in guarded_walk["stdout"]
