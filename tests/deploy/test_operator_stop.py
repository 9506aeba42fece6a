"""Issue 17: an operator's Control "stop", and who may publish what on the authenticated bus.

Real processes over real Zenoh on loopback, no mocks, bounded waits, no timing asserts:
- a Control(command="stop") sent mid-walk by a test process makes motion finish its step and stand
  in double support: the run ends `stopped`, the summary names the sender, nobody fell; vision
  and camera keep running until a Control "shutdown";
- with the shipped files (deploy/make_credentials.sh): only the operator user's Control reaches the
  Motion PC (acl-motion-listen.json5), and a read-only observer linked to the vision process's
  loopback listener cannot feed vision depth frames (auth-vision-connect.json5) while the camera
  user can.
"""

from __future__ import annotations

import json
import re
import shutil
import socket
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
from procs import CLI, ENV  # noqa: E402
from procs import mesh as _mesh  # noqa: E402
from procs import stop as _stop  # noqa: E402
from test_auth import (  # noqa: E402 - the credentials fixture and the listener of test_auth
    GRACE_S,
    WAIT_S,
    Listener,
    _robot,
    creds,  # noqa: F401 - a fixture
    fences,
    listeners,  # noqa: F401 - a fixture
)

from shared import messages as m
from shared.bus import (
    QOS_CONTROL,
    BusConfig,
    Publisher,
    StatusBoard,
    free_tcp_port,
    open_session,
    topic_publisher,
    wait_for_peers,
)
from shared.keys import Keys

ROOT = Path(__file__).resolve().parents[2]

needs_openssl = pytest.mark.skipif(shutil.which("openssl") is None, reason="openssl not installed")


def _wait_port(port: int, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return True
        time.sleep(0.1)
    return False


def _control(seq: int, sender: str, command: str = "stop") -> m.Control:
    return m.Control(
        seq=seq, stamp_ns=time.monotonic_ns(), sender=sender, command=command, reason="test"
    )


@pytest.mark.slow
def test_an_operator_stop_mid_walk_stands_the_robot_and_names_the_sender(tmp_path):
    ports = {n: free_tcp_port() for n in ("motion", "vision", "camera")}
    robot = _robot()
    common = ["--course", "stepping-stones", "--mode", "lockstep", "--robot", robot]
    summary, mcap = tmp_path / "summary.json", tmp_path / "run.mcap"
    logs = {n: tmp_path / f"{n}.out" for n in ports}
    procs: dict[str, subprocess.Popen] = {}

    def start(name: str, args: list[str]) -> None:
        procs[name] = subprocess.Popen(
            [*CLI, name, *common, *_mesh(ports, name), *args],
            stdout=logs[name].open("w"),
            stderr=subprocess.STDOUT,
            env=ENV,
            cwd=ROOT,
        )

    keys = Keys.for_robot(robot)
    session = open_session(BusConfig.loopback_connector(ports["motion"]))
    ctl = topic_publisher(session, keys, "control")
    try:
        start("camera", [])
        start("vision", [])
        start("motion", ["--summary", str(summary), "--log", str(mcap), "--timeout", "40"])
        deadline = time.monotonic() + 240
        stepped = None
        while time.monotonic() < deadline and procs["motion"].poll() is None:
            steps = re.findall(r"steps\s+(\d+)", logs["motion"].read_text())
            if steps and int(steps[-1]) >= 2:
                stepped = int(steps[-1])
                break
            time.sleep(0.2)
        assert stepped is not None, logs["motion"].read_text()[-2000:]
        # the operator's command line (deploy/operator.py), linked to motion's listener
        stop = subprocess.run(
            [*CLI, "stop", "--connect", f"tcp/127.0.0.1:{ports['motion']}", "--robot", robot]
            + ["--sender", "operator-test", "--reason", "test"],
            capture_output=True,
            text=True,
            env=ENV,
            cwd=ROOT,
            timeout=60,
        )
        assert stop.returncode == 0 and "sent a stop" in stop.stdout, stop.stderr[-2000:]
        rc = procs["motion"].wait(120)
        # the stop is motion's: vision and camera wait for a shutdown
        alive = {n: procs[n].poll() is None for n in ("vision", "camera")}
        ctl.put(_control(10, "operator-test", "shutdown"))
        codes = {n: procs[n].wait(WAIT_S) for n in ("vision", "camera")}
    finally:
        ctl.close()
        session.close()
        for p in procs.values():
            _stop(p)
    text = logs["motion"].read_text()
    assert rc == 1, text[-2000:]
    doc = json.loads(summary.read_text())
    assert doc["result"] == "stopped", doc["motion"]
    assert "operator-test" in doc["motion"]["stop_reason"], doc["motion"]
    assert doc["motion"]["fall_reason"] is None
    assert doc["failure"]["phase"] == "standing", doc["failure"]  # in double support, at rest
    assert "Traceback" not in text
    assert alive == {"vision": True, "camera": True}
    assert codes == {"vision": 0, "camera": 0}


# ---------------------------------------------------------------------------------------------
# who may publish what


def _session(config: Path, connect: str, *, peer: bool) -> object:
    listen = ("tcp/127.0.0.1:0",) if peer else ()
    return open_session(BusConfig(zenoh_config_file=str(config), connect=(connect,), listen=listen))


@needs_openssl
def test_only_the_operator_user_may_send_control_to_the_motion_pc(creds, listeners) -> None:  # noqa: F811
    d, robot, port = creds["dir"], _robot(), free_tcp_port()
    ep = f"tcp/127.0.0.1:{port}"
    lst = Listener(
        ["--zenoh-config", str(d / "acl-motion-listen.json5"), "--listen", ep],
        robot,
        topics=("control", "status"),
    )
    listeners.append(lst)
    keys = Keys.for_robot(robot)
    senders = {  # user: (rendered file, peer?, first control seq)
        "operator": ("auth-operator.json5", False, 1),
        "observer": ("auth-observer.json5", False, 100),
        "vision": ("auth-vision-connect.json5", True, 200),
        "camera": ("auth-camera.json5", True, 300),
    }
    sessions = []
    try:
        for user, (file, peer, first) in senders.items():
            s = _session(d / file, ep, peer=peer)
            sessions.append(s)
            assert wait_for_peers(s, 1, WAIT_S), user
            ctl = Publisher(s, keys.control, m.Control, QOS_CONTROL)
            fence = Publisher(s, keys.status_of(user), m.Status, QOS_CONTROL)
            ctl.wait_matched(WAIT_S)
            for k in range(3):
                ctl.put(_control(first + k, user))
                time.sleep(0.05)
            fence.put(
                m.Status(
                    seq=1,
                    stamp_ns=time.monotonic_ns(),
                    sim_time_s=None,
                    process=user,
                    state="running",
                    pid=0,
                    detail="fence",
                )
            )
        # every identity's fence (its own status, which it may put) on the same link and priority
        want = {"operator", "observer", "vision", "camera"}
        assert lst.wait_for(lambda ls: want <= fences(ls)), fences(lst.snapshot())
        time.sleep(GRACE_S)
    finally:
        for s in sessions:
            s.close()
    got = {ln["seq"] for ln in lst.snapshot() if ln.get("topic") == "control" and ln.get("ok")}
    assert got == {1, 2, 3}, got


def _depth_frame(seq: int) -> m.DepthFrame:
    pose = m.Pose(pos=(0.0, 0.0, 0.8), quat=(1.0, 0.0, 0.0, 0.0))
    return m.DepthFrame(
        seq=seq,
        stamp_ns=time.monotonic_ns(),
        sim_time_s=0.0,
        world_seq=None,
        intrinsics=m.Intrinsics(fx=10.0, fy=10.0, cx=4.0, cy=4.0, width=8, height=8),
        camera=pose,
        base=pose,
        depth=np.full((8, 8), 1000, np.uint16),
        odom_base=None,
    )


def _frames_seen(board: StatusBoard) -> int | None:
    st = board.latest().get("vision")
    if st is None:
        return None
    hit = re.search(r"frames (\d+)", st[0].detail)
    return int(hit.group(1)) if hit else None


@needs_openssl
@pytest.mark.slow
def test_an_observer_linked_to_vision_cannot_feed_it_depth_frames(creds, tmp_path) -> None:  # noqa: F811
    d, robot = creds["dir"], _robot()
    pv = free_tcp_port()
    vision_ep = f"tcp/127.0.0.1:{pv}"
    out = tmp_path / "vision.out"
    vision = subprocess.Popen(
        [*CLI, "vision", "--course", "flat", "--mode", "realtime", "--robot", robot,
         "--zenoh-config", str(d / "auth-vision-connect.json5"),
         "--connect", f"tcp/127.0.0.1:{free_tcp_port()}", "--listen", vision_ep],
        stdout=out.open("w"), stderr=subprocess.STDOUT, env=ENV, cwd=ROOT,
    )  # fmt: skip
    keys = Keys.for_robot(robot)
    sessions = []
    try:
        assert _wait_port(pv, 120), out.read_text()[-2000:]
        observer = _session(d / "auth-observer.json5", vision_ep, peer=False)
        sessions.append(observer)
        board = StatusBoard(observer, keys)
        assert board.wait_for(["vision"], ["ready"], 120), out.read_text()[-2000:]
        assert _frames_seen(board) == 0
        pub = topic_publisher(observer, keys, "depth_frame")
        pub.wait_matched(WAIT_S)
        for k in range(5):
            pub.put(_depth_frame(1000 + k))
            time.sleep(0.2)
        time.sleep(2.0)  # a few of vision's heartbeats
        from_observer = _frames_seen(board)
        camera = _session(d / "auth-camera.json5", vision_ep, peer=True)
        sessions.append(camera)
        assert wait_for_peers(camera, 1, WAIT_S)
        cam = topic_publisher(camera, keys, "depth_frame")
        cam.wait_matched(WAIT_S)
        end = time.monotonic() + WAIT_S
        k = 0
        while (_frames_seen(board) or 0) < 1 and time.monotonic() < end:
            k += 1
            cam.put(_depth_frame(k))
            time.sleep(0.2)
        from_camera = _frames_seen(board)
        board.close()
    finally:
        for s in sessions:
            s.close()
        _stop(vision)
    assert from_observer == 0, f"vision took {from_observer} depth frame(s) from the observer"
    assert from_camera and from_camera >= 1, out.read_text()[-2000:]  # the camera user still can
