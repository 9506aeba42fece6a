"""deploy/zenoh auth-*/acl-*/tls-* files, make_credentials.sh, make_certs.sh and deploy/probe.py.

Real Zenoh, real processes, loopback only, no mocks, bounded waits, no timing asserts. The Motion
PC's side is a `deploy.probe listen` process started with the file under test; every client is a
`deploy.probe publish` process with its own identity. A client's footsteps are followed on the
same link, at the same priority, by a "fence" Status: when the fence arrives and the footsteps
sent before it did not, the ACL dropped them (and a grace wait afterwards catches stragglers).
Each test also shows the authorised client's footsteps arriving in the same setup, so a test
cannot pass because nothing works at all.
"""

from __future__ import annotations

import json
import os
import re
import select
import shutil
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
import zenoh

from shared.bus import free_tcp_port

ROOT = Path(__file__).resolve().parents[2]
DEPLOY = ROOT / "deploy"
ZENOH_DIR = DEPLOY / "zenoh"
WAIT_S = 15.0  # upper bound of every wait; a healthy run needs well under a second
GRACE_S = 0.5  # after the fences: time for a wrongly delivered message to show up anyway
USERS = ("motion", "vision", "camera", "observer", "operator")

pytestmark = pytest.mark.skipif(shutil.which("openssl") is None, reason="openssl not installed")


# ---------------------------------------------------------------------------------------------
# Processes
# ---------------------------------------------------------------------------------------------


def _robot() -> str:
    return f"authtest{os.getpid()}x{time.monotonic_ns() % 1_000_000}"


def _probe(*args: str) -> list[str]:
    return [sys.executable, "-m", "deploy.probe", *args]


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONUNBUFFERED"] = "1"
    env.setdefault("RUST_LOG", "error")
    return env


class Listener:
    """A `deploy.probe listen` process (the Motion PC's side); collects its JSON lines."""

    def __init__(
        self, bus_args: list[str], robot: str, topics: tuple[str, ...] = ("footsteps", "status")
    ):
        cmd = _probe("listen", "--stdin-eof", "--max-seconds", "120", "--robot", robot, *bus_args)
        for t in topics:
            cmd += ["--topic", t]
        self.proc = subprocess.Popen(
            cmd,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            cwd=ROOT,
            env=_env(),
        )
        self.lines: list[dict[str, Any]] = []
        self._cond = threading.Condition()
        self._ready = threading.Event()
        threading.Thread(target=self._read, daemon=True).start()
        if not self._ready.wait(WAIT_S):
            self.close()
            raise AssertionError(f"listener did not start: {self.stderr()}")

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            line = line.strip()
            if line == "ready":
                self._ready.set()
                continue
            if line.startswith("{"):
                with self._cond:
                    self.lines.append(json.loads(line))
                    self._cond.notify_all()

    def wait_for(
        self, pred: Callable[[list[dict[str, Any]]], bool], timeout_s: float = WAIT_S
    ) -> bool:
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while not pred(self.lines):
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._cond.wait(left)
            return True

    def snapshot(self) -> list[dict[str, Any]]:
        with self._cond:
            return list(self.lines)

    def stderr(self) -> str:
        if self.proc.poll() is None:
            return "(still running)"
        return (self.proc.stderr.read() if self.proc.stderr else "")[-2000:]

    def close(self) -> None:
        if self.proc.poll() is None:
            try:
                assert self.proc.stdin is not None
                self.proc.stdin.close()  # stdin EOF: the listener exits by itself
                self.proc.wait(5)
            except (OSError, subprocess.TimeoutExpired):
                self.proc.kill()
                self.proc.wait(5)


@pytest.fixture
def listeners() -> Iterator[list[Listener]]:
    made: list[Listener] = []
    yield made
    for lst in made:
        lst.close()


def start_publishers(specs: list[dict[str, Any]], robot: str) -> list[subprocess.Popen[str]]:
    """One `deploy.probe publish` process per spec: bus args, process name, first seq."""
    procs = []
    for s in specs:
        cmd = _probe(
            "publish",
            "--robot", robot,
            "--process", s["process"],
            "--first-seq", str(s["first_seq"]),
            "--count", str(s.get("count", 5)),
            "--wait", str(s.get("wait", 5.0)),
            *s["bus"],
        )  # fmt: skip
        procs.append(
            subprocess.Popen(
                cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT, env=_env()
            )
        )
    return procs


def finish(procs: list[subprocess.Popen[str]]) -> list[dict[str, Any]]:
    """Each publisher's final JSON line (bounded wait)."""
    out = []
    for p in procs:
        try:
            stdout, stderr = p.communicate(timeout=WAIT_S + 10)
        except subprocess.TimeoutExpired:
            p.kill()
            stdout, stderr = p.communicate()
        lines = [ln for ln in stdout.splitlines() if ln.startswith("{")]
        assert lines, f"publisher printed no result: {stderr[-1500:]}"
        out.append(json.loads(lines[-1]))
    return out


def footsteps_seqs(lines: list[dict[str, Any]]) -> set[int]:
    return {ln["seq"] for ln in lines if ln.get("topic") == "footsteps" and ln.get("ok")}


def fences(lines: list[dict[str, Any]]) -> set[str]:
    return {ln["process"] for ln in lines if ln.get("detail") == "fence"}


# ---------------------------------------------------------------------------------------------
# Credentials and certificates
# ---------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def creds(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    out = tmp_path_factory.mktemp("zenoh-creds")
    r = subprocess.run(
        ["bash", str(DEPLOY / "make_credentials.sh"), str(out)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 0, r.stderr
    pw = dict(line.split(":", 1) for line in (out / "users.txt").read_text().splitlines())
    return {"dir": out, "passwords": pw}


@pytest.fixture(scope="module")
def certs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """CA + motion/vision/camera/intruder certificates, a rogue CA's "vision", rendered tls files."""
    base = tmp_path_factory.mktemp("zenoh-tls")
    tls, rogue, cfg = base / "tls", base / "rogue", base / "cfg"
    for d, names in ((tls, ["motion", "vision", "camera", "intruder"]), (rogue, ["vision"])):
        r = subprocess.run(
            ["bash", str(DEPLOY / "make_certs.sh"), str(d), *names],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert r.returncode == 0, r.stderr
    cfg.mkdir()
    for f in ZENOH_DIR.glob("tls-*.json5"):
        (cfg / f.name).write_text(f.read_text().replace("/etc/stepstone/tls/", f"{tls}/"))
    camera = (cfg / "tls-camera.json5").read_text()
    (cfg / "tls-intruder.json5").write_text(camera.replace(f"{tls}/camera", f"{tls}/intruder"))
    (cfg / "tls-rogue.json5").write_text(
        camera.replace(f"{tls}/camera", f"{rogue}/vision").replace(
            f"{tls}/ca.pem", f"{rogue}/ca.pem"
        )
    )
    return {"tls": tls, "rogue": rogue, "cfg": cfg}


def test_make_credentials_renders_every_file_with_its_users_password(creds) -> None:
    d, pw = creds["dir"], creds["passwords"]
    assert set(pw) == set(USERS)
    assert len(set(pw.values())) == len(USERS) and all(
        re.fullmatch(r"[0-9a-f]{32}", p) for p in pw.values()
    )
    assert (d / "users.txt").stat().st_mode & 0o077 == 0  # private
    templates = sorted(p.name for p in ZENOH_DIR.glob("auth-*.json5")) + sorted(
        p.name for p in ZENOH_DIR.glob("acl-*.json5")
    )
    assert len(templates) >= 6
    for name in templates:
        rendered = d / name
        assert rendered.stat().st_mode & 0o077 == 0
        text = rendered.read_text()
        assert "_password@" not in text and "/etc/stepstone/zenoh/" not in text
        cfg = zenoh.Config.from_file(str(rendered))
        usrpwd = json.loads(cfg.get_json("transport/auth/usrpwd"))
        if usrpwd["user"] is not None:
            assert usrpwd["password"] == pw[usrpwd["user"]]
        if usrpwd["dictionary_file"] is not None:
            assert Path(usrpwd["dictionary_file"]) == d / "users.txt"
    # a second run keeps the passwords
    r = subprocess.run(
        ["bash", str(DEPLOY / "make_credentials.sh"), str(d)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 0
    again = dict(line.split(":", 1) for line in (d / "users.txt").read_text().splitlines())
    assert again == pw


def test_committed_files_load_hold_no_secrets_and_share_one_acl() -> None:
    files = sorted(ZENOH_DIR.glob("*.json5"))
    acls: dict[str, dict[str, Any]] = {}
    deny_lists: dict[str, dict[str, Any]] = {}
    for f in files:
        cfg = zenoh.Config.from_file(str(f))  # Zenoh itself accepts the layout
        usrpwd = json.loads(cfg.get_json("transport/auth/usrpwd"))
        if usrpwd["password"] is not None:
            assert re.fullmatch(r"@[a-z]+_password@", usrpwd["password"]), f.name
        acl = json.loads(cfg.get_json("access_control"))
        if acl["enabled"] and acl["default_permission"] == "deny":
            acls[f.name] = acl
        elif acl["enabled"]:
            deny_lists[f.name] = acl
    assert {"acl-motion-listen.json5", "acl-router.json5", "tls-camera.json5",
            "tls-motion-listen.json5", "tls-vision-connect.json5"} <= set(acls)  # fmt: skip
    # the user/password processes that listen for others (vision, camera) route for their clients:
    # a deny list keeps what a linked user sends from leaving as the vision's or camera's own
    assert set(deny_lists) == {"auth-vision-connect.json5", "auth-camera.json5"}
    for name, acl in deny_lists.items():
        assert all(r["permission"] == "deny" for r in acl["rules"]), name  # deny lists only
        rule = acl["rules"][0]
        assert (
            rule["permission"] == "deny"
            and rule["flows"] == ["ingress"]
            and "put" in rule["messages"]
        )
        assert zenoh.KeyExpr("stepstone/*/vision/**") in [
            zenoh.KeyExpr(k) for k in rule["key_exprs"]
        ]
        assert "stepstone/*/control" in rule["key_exprs"]
        subject = acl["subjects"][0]  # every listed user (vision's file: depth from camera only)
        assert set(subject["usernames"]) == set(USERS), name
    assert not list(ZENOH_DIR.glob("*.pem")) and not list(ZENOH_DIR.glob("users*"))

    def normalised(acl: dict[str, Any]) -> tuple[Any, ...]:
        subjects = [
            (s["id"], tuple(s.get("usernames") or s.get("cert_common_names") or ()))
            for s in acl["subjects"]
        ]
        return (
            json.dumps(acl["rules"], sort_keys=True),
            subjects,
            json.dumps(acl["policies"], sort_keys=True),
        )

    ref = normalised(acls["acl-motion-listen.json5"])
    for name, acl in acls.items():
        assert acl["default_permission"] == "deny", name
        assert normalised(acl) == ref, f"{name}: ACL differs from acl-motion-listen.json5"
    footstep_rules = [
        r["id"] for r in acls["acl-motion-listen.json5"]["rules"]
        if r["permission"] == "allow" and "ingress" in r["flows"] and "put" in r["messages"]
        and any(zenoh.KeyExpr(k).intersects(zenoh.KeyExpr("stepstone/gazelle/vision/footsteps"))
                for k in r["key_exprs"])
    ]  # fmt: skip
    assert footstep_rules == ["vision-publishes"]
    pols = [
        p for p in acls["acl-motion-listen.json5"]["policies"] if "vision-publishes" in p["rules"]
    ]
    assert [p["subjects"] for p in pols] == [["vision"]]


# ---------------------------------------------------------------------------------------------
# User/password authentication
# ---------------------------------------------------------------------------------------------


def test_without_valid_credentials_no_link_and_no_footstep_arrives(
    creds, listeners, tmp_path
) -> None:
    d, robot, port = creds["dir"], _robot(), free_tcp_port()
    ep = f"tcp/127.0.0.1:{port}"
    lst = Listener(["--zenoh-config", str(d / "auth-motion-listen.json5"), "--listen", ep], robot)
    listeners.append(lst)
    vision_cfg = (d / "auth-vision-connect.json5").read_text()
    wrong = tmp_path / "wrong-password.json5"
    wrong.write_text(vision_cfg.replace(creds["passwords"]["vision"], "0" * 32))
    stranger = tmp_path / "unknown-user.json5"
    stranger.write_text(
        vision_cfg.replace('user: "vision"', 'user: "stranger"').replace(
            creds["passwords"]["vision"], creds["passwords"]["camera"]
        )
    )
    own = ["--listen", "tcp/127.0.0.1:0", "--connect", ep]
    bad = [
        {"process": "nocreds", "first_seq": 100, "bus": own, "wait": 2.0},
        {"process": "wrongpw", "first_seq": 200, "bus": ["--zenoh-config", str(wrong), *own], "wait": 2.0},
        {"process": "stranger", "first_seq": 300, "bus": ["--zenoh-config", str(stranger), *own], "wait": 2.0},
    ]  # fmt: skip
    good = {
        "process": "vision",
        "first_seq": 1,
        "bus": ["--zenoh-config", str(d / "auth-vision-connect.json5"), *own],
    }
    results = finish(start_publishers([*bad, good], robot))
    assert results[-1]["linked"] and results[-1]["matched"] and results[-1]["sent"] == 5
    assert lst.wait_for(lambda ls: {1, 2, 3, 4, 5} <= footsteps_seqs(ls) and "vision" in fences(ls))
    for r in results[:-1]:
        assert r["linked"] is False and r["matched"] is False, r  # refused at the handshake
        assert r["sent"] == 5  # they did try
    time.sleep(GRACE_S)
    lines = lst.snapshot()
    assert footsteps_seqs(lines) == {1, 2, 3, 4, 5}, lines
    assert fences(lines) == {"vision"}


def test_authenticated_peers_exchange_footstep_payloads_both_ways(creds) -> None:
    d, robot, port = creds["dir"], _robot(), free_tcp_port()
    ep = f"tcp/127.0.0.1:{port}"
    echo = subprocess.Popen(
        _probe("echo", "--stdin-eof", "--max-seconds", "60", "--robot", robot,
               "--zenoh-config", str(d / "acl-motion-listen.json5"), "--listen", ep),
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        cwd=ROOT, env=_env(),
    )  # fmt: skip
    try:
        assert echo.stdout is not None
        ready, _, _ = select.select([echo.stdout], [], [], WAIT_S)
        assert ready and echo.stdout.readline().strip() == "ready"
        own = ["--listen", "tcp/127.0.0.1:0", "--connect", ep, "--robot", robot]
        r = subprocess.run(
            _probe("ping", "-n", "20", "--link-timeout", "10",
                   "--zenoh-config", str(d / "auth-vision-connect.json5"), *own),
            capture_output=True, text=True, timeout=60, cwd=ROOT, env=_env(),
        )  # fmt: skip
        out = json.loads(r.stdout.strip().splitlines()[-1])
        assert out["linked"] and out["received"] == 20 and out["lost"] == 0, out
        assert out["payload_bytes"] > 200  # a real 4-footstep FootstepArray, not a token
        r = subprocess.run(
            _probe("ping", "-n", "5", "--link-timeout", "2", *own),
            capture_output=True, text=True, timeout=60, cwd=ROOT, env=_env(),
        )  # fmt: skip
        out = json.loads(r.stdout.strip().splitlines()[-1])
        assert out["linked"] is False and out["received"] == 0, out
    finally:
        if echo.stdin:
            echo.stdin.close()
        try:
            echo.wait(5)
        except subprocess.TimeoutExpired:
            echo.kill()
            echo.wait(5)


# ---------------------------------------------------------------------------------------------
# Access control
# ---------------------------------------------------------------------------------------------


def _acl_case(lst: Listener, specs: list[dict[str, Any]], robot: str) -> list[dict[str, Any]]:
    results = finish(start_publishers(specs, robot))
    for r in results:
        assert r["linked"] and r["matched"] and r["sent"] == 5, r  # authenticated, subscriber known
    want = {s["process"] for s in specs}
    ok = lst.wait_for(lambda ls: want <= fences(ls) and {1, 2, 3, 4, 5} <= footsteps_seqs(ls))
    got = lst.snapshot()
    assert ok, f"fences {fences(got)}, footsteps {footsteps_seqs(got)}, publishers {results}"
    time.sleep(GRACE_S)
    return lst.snapshot()


def test_acl_only_the_vision_identity_makes_footsteps_arrive(creds, listeners) -> None:
    d, robot, port = creds["dir"], _robot(), free_tcp_port()
    ep = f"tcp/127.0.0.1:{port}"
    lst = Listener(["--zenoh-config", str(d / "acl-motion-listen.json5"), "--listen", ep], robot)
    listeners.append(lst)
    own = ["--listen", "tcp/127.0.0.1:0", "--connect", ep]
    specs = [
        {"process": "vision", "first_seq": 1, "bus": ["--zenoh-config", str(d / "auth-vision-connect.json5"), *own]},
        {"process": "camera", "first_seq": 100, "bus": ["--zenoh-config", str(d / "auth-camera.json5"), *own]},
        {"process": "observer", "first_seq": 200, "bus": ["--zenoh-config", str(d / "auth-observer.json5"), "--connect", ep]},
    ]  # fmt: skip
    lines = _acl_case(lst, specs, robot)
    # camera's and observer's own status (an allowed key) arrived; their footsteps did not
    assert fences(lines) == {"vision", "camera", "observer"}
    assert footsteps_seqs(lines) == {1, 2, 3, 4, 5}, lines
    assert all(ln["ok"] for ln in lines)


@pytest.mark.slow
def test_acl_holds_when_the_motion_side_starts_last(creds, listeners) -> None:
    """The order of a real start-up: vision (listening for the camera) and camera come up first
    and retry their connects; when motion appears, the camera's gossip tells it where vision
    listens. If motion dialled vision itself, motion would be the opener of that link, would never
    learn vision's user name, and its ACL would deny vision everything. The Motion PC file
    therefore never dials out (gossip autoconnect off); vision's footsteps must arrive."""
    d, robot = creds["dir"], _robot()
    pm, pv = free_tcp_port(), free_tcp_port()
    motion_ep, vision_ep = f"tcp/127.0.0.1:{pm}", f"tcp/127.0.0.1:{pv}"
    procs = start_publishers(
        [
            {"process": "vision", "first_seq": 1, "wait": 20.0,
             "bus": ["--zenoh-config", str(d / "auth-vision-connect.json5"),
                     "--connect", motion_ep, "--listen", vision_ep]},
            {"process": "camera", "first_seq": 100, "wait": 20.0,
             "bus": ["--zenoh-config", str(d / "auth-camera.json5"), "--connect", motion_ep,
                     "--connect", vision_ep, "--listen", "tcp/127.0.0.1:0"]},
        ],
        robot,
    )  # fmt: skip
    time.sleep(2.0)  # both are up and linked to each other before motion exists
    lst = Listener(
        ["--zenoh-config", str(d / "acl-motion-listen.json5"), "--listen", motion_ep], robot
    )
    listeners.append(lst)
    results = finish(procs)
    assert all(r["linked"] and r["matched"] for r in results), results
    ok = lst.wait_for(lambda ls: {1, 2, 3, 4, 5} <= footsteps_seqs(ls) and "vision" in fences(ls))
    got = lst.snapshot()
    assert ok, f"fences {fences(got)}, footsteps {footsteps_seqs(got)}"
    time.sleep(GRACE_S)
    assert footsteps_seqs(lst.snapshot()) == {1, 2, 3, 4, 5}


def test_every_shipped_file_loads_with_the_urgent_tx_queues_of_the_bus() -> None:
    """The files replace shared/bus.py's programmatic settings, so they carry its tx queue size
    for the urgent priorities (footsteps, plan requests, control) themselves."""
    from shared.bus import URGENT_TX_QUEUE_BATCHES

    default = json.loads(zenoh.Config().get_json("transport/link/tx/queue/size"))
    files = sorted(ZENOH_DIR.glob("*.json5"))
    assert len(files) >= 13
    for f in files:
        cfg = zenoh.Config.from_file(str(f))
        size = json.loads(cfg.get_json("transport/link/tx/queue/size"))
        assert size["real_time"] == size["interactive_high"] == URGENT_TX_QUEUE_BATCHES, f.name
        others = {k: v for k, v in size.items() if k not in ("real_time", "interactive_high")}
        assert others == {k: v for k, v in default.items() if k in others}, f.name
        if f.name.startswith("tls-"):  # the queue section sits beside the link's TLS settings
            assert json.loads(cfg.get_json("transport/link/protocols")) == ["tls"], f.name
            assert json.loads(cfg.get_json("transport/link/tls/enable_mtls")) is True, f.name


def test_the_motion_side_files_never_dial_out() -> None:
    for name in ("acl-motion-listen.json5", "auth-motion-listen.json5", "acl-router.json5"):
        cfg = zenoh.Config.from_file(str(ZENOH_DIR / name))
        assert json.loads(cfg.get_json("scouting/gossip/autoconnect")) == [], name
        assert json.loads(cfg.get_json("connect/endpoints")) in ([], None), name


@pytest.mark.slow
def test_acl_router_checks_every_client(creds, listeners) -> None:
    d, robot, port = creds["dir"], _robot(), free_tcp_port()
    ep = f"tcp/127.0.0.1:{port}"
    router = subprocess.Popen(
        [sys.executable, "-m", "shared.bus", "router", "--max-seconds", "60",
         "--zenoh-config", str(d / "acl-router.json5"), "--listen", ep],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT, env=_env(),
    )  # fmt: skip
    try:
        assert router.stdout is not None
        ready, _, _ = select.select([router.stdout], [], [], WAIT_S)
        assert ready and "router up" in router.stdout.readline()
        client = ["--zenoh-mode", "client", "--connect", ep, "--listen", "tcp/127.0.0.1:0"]
        lst = Listener(["--zenoh-config", str(d / "auth-motion-listen.json5"), *client], robot)
        listeners.append(lst)
        specs = [
            {"process": "vision", "first_seq": 1, "bus": ["--zenoh-config", str(d / "auth-vision-connect.json5"), *client]},
            {"process": "camera", "first_seq": 100, "bus": ["--zenoh-config", str(d / "auth-camera.json5"), *client]},
        ]  # fmt: skip
        lines = _acl_case(lst, specs, robot)
        assert fences(lines) == {"vision", "camera"}
        assert footsteps_seqs(lines) == {1, 2, 3, 4, 5}, lines
        # a client without credentials is refused by the router: its session does not even open
        r = finish(
            start_publishers(
                [{"process": "nocreds", "first_seq": 300, "bus": client, "wait": 2.0}], robot
            )
        )
        assert r[0]["linked"] is False and "error" in r[0]
        time.sleep(GRACE_S)
        assert footsteps_seqs(lst.snapshot()) == {1, 2, 3, 4, 5}
    finally:
        router.terminate()
        try:
            router.wait(5)
        except subprocess.TimeoutExpired:
            router.kill()
            router.wait(5)


# ---------------------------------------------------------------------------------------------
# Mutual TLS
# ---------------------------------------------------------------------------------------------


@pytest.mark.slow
def test_mtls_only_the_ca_signed_vision_certificate_makes_footsteps_arrive(
    certs, listeners
) -> None:
    cfg, robot, port = certs["cfg"], _robot(), free_tcp_port()
    ep = f"tls/127.0.0.1:{port}"
    lst = Listener(["--zenoh-config", str(cfg / "tls-motion-listen.json5"), "--listen", ep], robot)
    listeners.append(lst)
    own = ["--listen", "tls/127.0.0.1:0", "--connect", ep]

    def spec(process: str, seq: int, file: str, wait: float = 5.0) -> dict[str, Any]:
        return {
            "process": process,
            "first_seq": seq,
            "bus": ["--zenoh-config", str(cfg / file), *own],
            "wait": wait,
        }

    procs = start_publishers(
        [
            spec("vision", 1, "tls-vision-connect.json5"),
            spec("camera", 100, "tls-camera.json5"),
            spec("intruder", 200, "tls-intruder.json5", 2.0),  # our CA, unknown CN
            spec("vision", 300, "tls-rogue.json5", 2.0),  # CN=vision, another CA
            {"process": "vision", "first_seq": 400, "bus": ["--connect", ep, "--listen", "tcp/127.0.0.1:0"], "wait": 2.0},
        ],
        robot,
    )  # fmt: skip
    vision, camera, intruder, rogue, nocert = finish(procs)
    assert vision["linked"] and vision["matched"] and camera["linked"] and camera["matched"]
    assert (
        intruder["linked"] and not intruder["matched"]
    )  # TLS accepted it, the ACL hides everything
    assert not rogue["linked"] and not nocert["linked"]  # refused at the TLS handshake
    assert lst.wait_for(
        lambda ls: {"vision", "camera"} <= fences(ls) and {1, 2, 3, 4, 5} <= footsteps_seqs(ls)
    )
    time.sleep(GRACE_S)
    lines = lst.snapshot()
    assert footsteps_seqs(lines) == {1, 2, 3, 4, 5}, lines
    assert fences(lines) == {"vision", "camera"}


def test_tls_files_refuse_plain_tcp_endpoints(certs) -> None:
    cfg = certs["cfg"]
    r = subprocess.run(
        _probe("publish", "--wait", "0.5", "--zenoh-config", str(cfg / "tls-vision-connect.json5"),
               "--listen", "tcp/127.0.0.1:0", "--connect", f"tcp/127.0.0.1:{free_tcp_port()}"),
        capture_output=True, text=True, timeout=60, cwd=ROOT, env=_env(),
    )  # fmt: skip
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert r.returncode == 2 and out["linked"] is False and "tcp" in out["error"].lower()


def test_make_certs_names_sans_and_never_overwrites(certs) -> None:
    tls = certs["tls"]
    text = subprocess.run(
        ["openssl", "x509", "-in", str(tls / "vision.pem"), "-noout", "-subject", "-ext", "subjectAltName"],
        capture_output=True, text=True, timeout=30, check=True,
    ).stdout  # fmt: skip
    assert "CN = vision" in text and "DNS:vision" in text and "IP Address:127.0.0.1" in text
    ok = subprocess.run(
        ["openssl", "verify", "-CAfile", str(tls / "ca.pem"), str(tls / "vision.pem")],
        capture_output=True, text=True, timeout=30,
    )  # fmt: skip
    assert ok.returncode == 0
    bad = subprocess.run(
        ["openssl", "verify", "-CAfile", str(tls / "ca.pem"), str(certs["rogue"] / "vision.pem")],
        capture_output=True, text=True, timeout=30,
    )  # fmt: skip
    assert bad.returncode != 0
    assert (tls / "vision-key.pem").stat().st_mode & 0o077 == 0
    before = (tls / "vision.pem").read_bytes()
    r = subprocess.run(
        ["bash", str(DEPLOY / "make_certs.sh"), str(tls), "vision"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 0 and "kept" in r.stdout
    assert (tls / "vision.pem").read_bytes() == before
