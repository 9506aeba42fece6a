"""shared.keys, shared.bus, shared.link_bench and deploy/zenoh: real Zenoh sessions on loopback only,
a real echo peer in its own OS process, no mocks, bounded waits, no timing asserts."""

from __future__ import annotations

import argparse
import contextlib
import json
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import zenoh

from shared.bus import (
    QOS_BULK,
    QOS_URGENT,
    TOPIC_MESSAGE,
    TOPIC_QOS,
    BusConfig,
    BusError,
    Mailbox,
    Publisher,
    StatusBoard,
    add_bus_args,
    bus_config_from_args,
    free_tcp_port,
    keys_from_args,
    loopback_endpoints,
    open_session,
    topic_mailbox,
    topic_publisher,
    topic_qos,
    wait_for_peers,
)
from shared.keys import DEFAULT_PREFIX, TOPICS, KeyExprError, Keys
from shared.link_bench import bench_keys, bench_link, wait_ready
from shared.messages import DepthFrame, Footstep, FootstepArray, Intrinsics, Pose, Status

ROOT = Path(__file__).resolve().parents[2]
ZENOH_DIR = ROOT / "deploy" / "zenoh"
WAIT_S = 10.0  # upper bound of every wait; a healthy run needs milliseconds
POSE = Pose(pos=(0.0, 0.0, 0.8), quat=(1.0, 0.0, 0.0, 0.0))


def footsteps(seq: int, n: int = 4) -> FootstepArray:
    steps = tuple(
        Footstep(side=("left", "right")[i % 2], x=0.3 * (i + 1), y=0.1, z=0.0, yaw=0.0)
        for i in range(n)
    )
    return FootstepArray(
        seq=seq,
        stamp_ns=time.monotonic_ns(),
        sim_time_s=0.5 * seq,
        request_seq=seq,
        request_stamp_ns=1,
        request_sim_time_s=0.0,
        frame_seq=None,
        request_to_publish_ns=0,
        planning_ns=0,
        frame_age_ns=None,
        footsteps=steps,
        safety=(0.05,) * n,
        score=1.0,
        samples=10,
        status="ok" if n else "failed",
    )


def depth_frame(seq: int) -> DepthFrame:
    depth = np.full((288, 320), 1000 + seq, dtype=np.uint16)
    return DepthFrame(
        seq=seq,
        stamp_ns=time.monotonic_ns(),
        sim_time_s=0.0,
        intrinsics=Intrinsics(fx=250.0, fy=250.0, cx=160.0, cy=144.0, width=320, height=288),
        camera=POSE,
        base=POSE,
        depth=depth,
    )


def until(cond, timeout_s: float = WAIT_S) -> bool:
    deadline = time.monotonic() + timeout_s
    while not cond():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.002)
    return True


# ---------------------------------------------------------------------------------------------
# Keys
# ---------------------------------------------------------------------------------------------


def test_keys_default_prefix_and_topics() -> None:
    k = Keys()
    assert k.prefix == DEFAULT_PREFIX == "stepstone/gazelle"
    table = k.table()
    assert list(table) == list(TOPICS)
    assert len(set(table.values())) == len(TOPICS)
    for key in table.values():
        assert key.startswith("stepstone/gazelle/")
        zenoh.KeyExpr(key)  # a valid, concrete key expression
    assert k.footsteps == "stepstone/gazelle/vision/footsteps"
    assert k.status_of("vision") == "stepstone/gazelle/status/vision"
    assert zenoh.KeyExpr(k.status_all).intersects(zenoh.KeyExpr(k.status_of("camera")))
    assert zenoh.KeyExpr(k.everything).includes(zenoh.KeyExpr(k.depth_frame))
    assert k.topic_of_key(k.status_of("motion")) == "status"
    assert (
        k.topic_of_key(k.plan_request) == "plan_request" and k.topic_of_key("elsewhere/x") is None
    )


def test_keys_for_other_robots_do_not_overlap() -> None:
    a, b = Keys.for_robot("gazelle"), Keys.for_robot("gazelle2")
    for name in TOPICS:
        assert not zenoh.KeyExpr(a.everything).intersects(zenoh.KeyExpr(b.topic(name)))


@pytest.mark.parametrize(
    "prefix", ["", "/stepstone", "stepstone/", "stepstone/*", "a/**", "a//b", "a/$*", "a?b", "a b"]
)
def test_keys_refuse_wildcards_and_malformed_prefixes(prefix: str) -> None:
    with pytest.raises(KeyExprError):
        Keys(prefix)


def test_keys_refuse_bad_process_and_topic_names() -> None:
    with pytest.raises(KeyExprError):
        Keys().status_of("a/b")
    with pytest.raises(KeyExprError):
        Keys().status_of("*")
    with pytest.raises(KeyExprError):
        Keys().topic("teleport")


def test_every_topic_has_a_message_class_and_a_never_blocking_qos() -> None:
    assert set(TOPIC_QOS) == set(TOPIC_MESSAGE) == set(TOPICS)
    for topic, qos in TOPIC_QOS.items():
        assert qos.congestion_control == zenoh.CongestionControl.DROP
        assert topic_qos(topic) == qos
    # small urgent topics outrank bulk depth frames (lower enum value = higher priority in Zenoh)
    assert TOPIC_QOS["footsteps"].express and TOPIC_QOS["plan_request"].express
    assert int(TOPIC_QOS["footsteps"].priority) < int(TOPIC_QOS["depth_frame"].priority)
    assert TOPIC_QOS["depth_frame"].priority in (zenoh.Priority.DATA_LOW, zenoh.Priority.BACKGROUND)


def test_lockstep_blocks_on_its_chain_of_awaited_samples_and_drops_nothing_else() -> None:
    """Lockstep awaits every world state, request, depth frame and answer: one dropped under load is
    a 15 s wait and a different run. Status, control and map summaries still never block."""
    chain = {"world_state", "plan_request", "depth_frame", "footsteps"}
    for topic in TOPICS:
        qos, rt = topic_qos(topic, lockstep=True), TOPIC_QOS[topic]
        want = zenoh.CongestionControl.BLOCK if topic in chain else zenoh.CongestionControl.DROP
        assert qos.congestion_control == want, topic
        assert (qos.priority, qos.express) == (rt.priority, rt.express), topic


# ---------------------------------------------------------------------------------------------
# Configuration and flags
# ---------------------------------------------------------------------------------------------


def test_bus_config_defaults_peer_without_multicast() -> None:
    cfg = BusConfig().to_zenoh_config()
    assert json.loads(cfg.get_json("mode")) == "peer"
    assert json.loads(cfg.get_json("scouting/multicast/enabled")) is False


def test_bus_config_endpoints_and_mode() -> None:
    cfg = BusConfig(
        mode="client",
        connect=["tcp/127.0.0.1:7000", "tcp/127.0.0.1:7001"],
        listen=["tcp/127.0.0.1:7002"],
    )
    assert cfg.connect == ("tcp/127.0.0.1:7000", "tcp/127.0.0.1:7001")  # lists become tuples
    z = cfg.to_zenoh_config()
    assert json.loads(z.get_json("mode")) == "client"
    assert json.loads(z.get_json("connect/endpoints")) == [
        "tcp/127.0.0.1:7000",
        "tcp/127.0.0.1:7001",
    ]
    assert json.loads(z.get_json("listen/endpoints")) == ["tcp/127.0.0.1:7002"]


@pytest.mark.parametrize(
    "kw", [{"mode": "server"}, {"connect": ("127.0.0.1:7447",)}, {"listen": ("tcp",)}]
)
def test_bus_config_refuses_bad_settings(kw) -> None:
    with pytest.raises(BusError):
        BusConfig(**kw)


def test_bus_config_file_is_the_base_and_flags_override(tmp_path: Path) -> None:
    f = ZENOH_DIR / "vision-connect.json5"
    z = BusConfig(zenoh_config_file=str(f)).to_zenoh_config()
    assert json.loads(z.get_json("connect/endpoints")) == ["tcp/192.0.2.10:7447"]  # from the file
    z = BusConfig(
        zenoh_config_file=str(f), connect=("tcp/127.0.0.1:9",), mode="client"
    ).to_zenoh_config()
    assert json.loads(z.get_json("connect/endpoints")) == ["tcp/127.0.0.1:9"]
    assert json.loads(z.get_json("mode")) == "client"
    assert json.loads(z.get_json("listen/endpoints")) == [
        "tcp/127.0.0.1:7448"
    ]  # kept from the file
    bad = tmp_path / "bad.json5"
    bad.write_text("{ mode: ")
    with pytest.raises(BusError, match="bad.json5"):
        BusConfig(zenoh_config_file=str(bad)).to_zenoh_config()
    with pytest.raises(BusError):
        BusConfig(zenoh_config_file=str(tmp_path / "missing.json5")).to_zenoh_config()


def test_open_session_reports_a_taken_port() -> None:
    port = free_tcp_port()
    with open_session(BusConfig.loopback_listener(port)):
        with pytest.raises(BusError, match="cannot open"):
            open_session(BusConfig.loopback_listener(port))


def test_bus_args_round_trip() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--mode", choices=["realtime", "lockstep"])  # the CLI's own --mode coexists
    add_bus_args(p)
    ns = p.parse_args(
        [
            "--mode",
            "lockstep",
            "--zenoh-config",
            "x.json5",
            "--connect",
            "tcp/127.0.0.1:1",
            "--connect",
            "tcp/127.0.0.1:2",
            "--listen",
            "tcp/127.0.0.1:3",
            "--zenoh-mode",
            "client",
            "--no-multicast-scouting",
            "--robot",
            "gazelle2",
        ]
    )
    cfg = bus_config_from_args(ns)
    assert cfg == BusConfig(
        mode="client",
        connect=("tcp/127.0.0.1:1", "tcp/127.0.0.1:2"),
        listen=("tcp/127.0.0.1:3",),
        multicast_scouting=False,
        zenoh_config_file="x.json5",
    )
    assert keys_from_args(ns) == Keys("stepstone/gazelle2")
    ns = p.parse_args(["--key-prefix", "lab/run7"])
    assert keys_from_args(ns).prefix == "lab/run7"
    assert bus_config_from_args(ns) == BusConfig()
    assert bus_config_from_args(argparse.Namespace()) == BusConfig()  # tolerant of other CLIs


def test_loopback_helpers() -> None:
    port = free_tcp_port()
    assert 0 < port < 65536
    # below the ephemeral range, where no outgoing connection takes it before the listener binds
    lo = int(Path("/proc/sys/net/ipv4/ip_local_port_range").read_text().split()[0])
    ports = {free_tcp_port() for _ in range(20)}
    assert all(1024 <= p < lo for p in ports) and len(ports) > 1
    assert loopback_endpoints(port) == (f"tcp/127.0.0.1:{port}",)
    with pytest.raises(BusError):
        loopback_endpoints(70000)


# ---------------------------------------------------------------------------------------------
# deploy/zenoh/*.json5
# ---------------------------------------------------------------------------------------------

CONFIGS = {
    "one-host.json5": "peer",
    "motion-listen.json5": "peer",
    "vision-connect.json5": "peer",
    "router.json5": "router",
}


@pytest.mark.parametrize("name, mode", CONFIGS.items())
def test_deploy_configs_parse(name: str, mode: str) -> None:
    cfg = zenoh.Config.from_file(ZENOH_DIR / name)
    assert json.loads(cfg.get_json("mode")) == mode
    assert json.loads(cfg.get_json("scouting/multicast/enabled")) is False
    # Only loopback or RFC 5737 documentation addresses ship in the repository.
    for key in ("listen/endpoints", "connect/endpoints"):
        eps = json.loads(cfg.get_json(key)) or []
        if isinstance(eps, dict):  # Zenoh's per-mode default form
            continue
        for ep in eps:
            assert ep.startswith(("tcp/127.0.0.1:", "tcp/192.0.2.")), ep


def test_every_shipped_config_is_tested() -> None:
    """Each shipped config is exercised here (plain ones) or by tests/deploy (auth, ACL, TLS)."""
    deploy_tests = " ".join(
        p.read_text() for p in (Path(__file__).parents[1] / "deploy").glob("test_*.py")
    )
    untested = {p.name for p in ZENOH_DIR.glob("*.json5")} - set(CONFIGS)
    untested = {
        n
        for n in untested
        if n not in deploy_tests and n.removesuffix(".json5") not in deploy_tests
    }
    assert not untested, f"configs no test loads: {sorted(untested)}"


def test_router_config_carries_clients(tmp_path: Path) -> None:
    """router.json5 (listen moved to loopback) runs a router in-process; two clients talk through it."""
    port = free_tcp_port()
    router_cfg = BusConfig(
        zenoh_config_file=str(ZENOH_DIR / "router.json5"), listen=loopback_endpoints(port)
    )
    client = BusConfig(mode="client", connect=loopback_endpoints(port))
    with open_session(router_cfg), open_session(client) as a, open_session(client) as b:
        assert wait_for_peers(a, 1, WAIT_S)
        box = Mailbox(b, "test/router/steps", FootstepArray)
        pub = Publisher(a, "test/router/steps", FootstepArray, QOS_URGENT)
        assert pub.wait_matched(WAIT_S)
        sent = footsteps(1)
        pub.put(sent)
        assert box.wait(WAIT_S)
        assert box.take()[0] == sent


# ---------------------------------------------------------------------------------------------
# Publisher, Mailbox, StatusBoard on loopback (two sessions in this process)
# ---------------------------------------------------------------------------------------------


@pytest.fixture()
def pair() -> Iterator[tuple[zenoh.Session, zenoh.Session]]:
    port = free_tcp_port()
    with (
        open_session(BusConfig.loopback_listener(port)) as a,
        open_session(BusConfig.loopback_connector(port)) as b,
    ):
        assert wait_for_peers(b, 1, WAIT_S)
        yield a, b


def test_mailbox_keeps_only_the_newest(pair) -> None:
    a, b = pair
    key = "test/mailbox/steps"
    box = Mailbox(b, key, FootstepArray)
    pub = Publisher(a, key, FootstepArray, QOS_URGENT)
    assert pub.wait_matched(WAIT_S)
    assert box.take() == (None, 0)
    assert not box.wait(0.01)  # nothing there: returns after the timeout, False

    pub.put(footsteps(0))
    assert box.wait(WAIT_S)
    msg, stamp = box.take()
    assert msg is not None and msg.seq == 0 and stamp > 0
    assert box.take() == (None, 0)  # taken once only

    # a burst within the urgent tx queue (16 batches): congestion control DROP may discard what
    # does not fit, which is the transport's choice, not the mailbox's (50 lost some on a busy host)
    for seq in range(1, 13):
        pub.put(footsteps(seq))
    assert until(lambda: box.received == 13)
    msg, stamp2 = box.take()
    assert msg is not None and msg.seq == 12  # the newest; 1..11 were overwritten
    assert stamp2 >= stamp
    s = box.stats()
    assert (s.received, s.taken, s.dropped, s.decode_failures) == (13, 2, 11, 0)


def test_mailbox_counts_bad_payloads_without_losing_the_newest(pair) -> None:
    a, b = pair
    key = "test/mailbox/bad"
    box = Mailbox(b, key, FootstepArray)
    pub = Publisher(a, key, FootstepArray, QOS_URGENT)
    assert pub.wait_matched(WAIT_S)
    pub.put(footsteps(7))
    pub.put_bytes(b"\x00garbage")
    pub.put_bytes(depth_frame(1).encode())  # a valid message of another type is also refused
    assert until(lambda: box.decode_failures == 2)
    assert "wrong message type 'depth_frame'" in box.last_error
    msg, _ = box.take()
    assert msg is not None and msg.seq == 7
    assert box.received == 1 and box.dropped == 0


def test_mailbox_wait_wakes_a_blocked_reader(pair) -> None:
    a, b = pair
    box = topic_mailbox(b, Keys("test/wake"), "footsteps")
    pub = topic_publisher(a, Keys("test/wake"), "footsteps")
    assert pub.wait_matched(WAIT_S)
    got: list[int] = []

    def reader() -> None:
        if box.wait(WAIT_S):
            msg, _ = box.take()
            got.append(msg.seq)

    t = threading.Thread(target=reader)
    t.start()
    pub.put(footsteps(3))
    t.join(WAIT_S)
    assert got == [3]


def test_topic_qos_travels_with_the_samples(pair) -> None:
    a, b = pair
    keys = Keys("test/qos")
    seen: dict[str, tuple[zenoh.Priority, bool, zenoh.CongestionControl]] = {}
    done = threading.Event()

    def on_sample(sample: zenoh.Sample) -> None:
        seen[str(sample.key_expr)] = (sample.priority, sample.express, sample.congestion_control)
        if len(seen) == 2:
            done.set()

    sub = b.declare_subscriber(keys.everything, on_sample)
    steps = topic_publisher(a, keys, "footsteps")
    depth = topic_publisher(a, keys, "depth_frame")
    assert steps.wait_matched(WAIT_S) and depth.wait_matched(WAIT_S)
    # both topics drop under congestion by design (a 184 kB frame can be): sent again until seen
    deadline = time.monotonic() + WAIT_S
    while not done.is_set() and time.monotonic() < deadline:
        depth.put(depth_frame(1))
        steps.put(footsteps(1))
        done.wait(0.2)
    assert done.is_set()
    assert seen[keys.footsteps] == (
        zenoh.Priority.INTERACTIVE_HIGH,
        True,
        zenoh.CongestionControl.DROP,
    )
    assert seen[keys.depth_frame] == (QOS_BULK.priority, False, zenoh.CongestionControl.DROP)
    sub.undeclare()


def test_a_lockstep_burst_of_depth_frames_arrives_whole_and_in_order(pair) -> None:
    """Lockstep's chain blocks rather than drops: 40 frames of 184 kB put back to back, 7 MB
    faster than the link drains, all arrive, each marked BLOCK."""
    a, b = pair
    keys = Keys("test/lockstep-burst")
    got: list[tuple[int, zenoh.CongestionControl]] = []
    done = threading.Event()

    def on_sample(sample: zenoh.Sample) -> None:
        got.append((DepthFrame.decode(sample.payload.to_bytes()).seq, sample.congestion_control))
        if len(got) == 40:
            done.set()

    sub = b.declare_subscriber(keys.depth_frame, on_sample)
    depth = topic_publisher(a, keys, "depth_frame", lockstep=True)
    assert depth.wait_matched(WAIT_S)
    for seq in range(1, 41):
        depth.put(depth_frame(seq))
    assert done.wait(WAIT_S), f"{len(got)} of 40 frames arrived"
    assert got == [(seq, zenoh.CongestionControl.BLOCK) for seq in range(1, 41)]
    sub.undeclare()


def test_publisher_checks_the_class_and_survives_a_closed_session() -> None:
    port = free_tcp_port()
    session = open_session(BusConfig.loopback_listener(port))
    pub = Publisher(session, "test/closed", FootstepArray, QOS_URGENT)
    with pytest.raises(TypeError):
        pub.put(depth_frame(0))  # type: ignore[arg-type]
    assert pub.put(footsteps(0)) > 0 and pub.sent == 1
    session.close()
    assert pub.put(footsteps(1)) == 0  # counted, not raised: a control loop keeps running
    assert pub.errors == 1 and pub.last_error
    pub.close()


def test_status_board_tracks_every_process(pair) -> None:
    a, b = pair
    keys = Keys("test/status")
    board = StatusBoard(b, keys)
    with pytest.raises(ValueError):
        topic_publisher(a, keys, "status")  # needs the process name
    with pytest.raises(ValueError):
        topic_mailbox(b, keys, "status")
    pubs = {name: topic_publisher(a, keys, "status", process=name) for name in ("vision", "camera")}
    assert all(p.wait_matched(WAIT_S) for p in pubs.values())
    for i, (name, pub) in enumerate(pubs.items()):
        pub.put(Status(seq=i, stamp_ns=time.monotonic_ns(), process=name, state="starting"))
        pub.put(
            Status(seq=i + 10, stamp_ns=time.monotonic_ns(), process=name, state="ready", pid=1)
        )
    assert board.wait_for(["vision", "camera"], ["ready"], WAIT_S)
    latest = board.latest()
    assert {k: v[0].state for k, v in latest.items()} == {"vision": "ready", "camera": "ready"}
    assert not board.wait_for(["motion"], ["ready"], 0.01)
    board.close()


# ---------------------------------------------------------------------------------------------
# Two OS processes: the link-bench echo peer republishes whatever it receives
# ---------------------------------------------------------------------------------------------


@contextlib.contextmanager
def echo_peer(port: int, prefix: str) -> Iterator[subprocess.Popen[str]]:
    cmd = [
        sys.executable,
        "-m",
        "shared.link_bench",
        "--echo",
        "--key-prefix",
        prefix,
        "--connect",
        f"tcp/127.0.0.1:{port}",
        "--listen",
        "tcp/127.0.0.1:0",
        "--max-seconds",
        "60",
    ]
    proc = subprocess.Popen(
        cmd,
        cwd=ROOT,
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        yield proc
    finally:
        try:
            proc.stdin.close()  # type: ignore[union-attr]  # EOF tells the echo to exit
            proc.wait(5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)
        finally:
            if proc.poll() is None:
                proc.kill()


def test_two_processes_pub_sub_over_loopback() -> None:
    port = free_tcp_port()
    prefix = "test/echo"
    ping, pong, _ = bench_keys(prefix)
    with (
        open_session(BusConfig.loopback_listener(port)) as session,
        echo_peer(port, prefix) as proc,
    ):
        assert wait_ready(proc, 30.0), (
            proc.stderr.read() if proc.poll() is not None else "no ready line"
        )
        steps_box = Mailbox(session, pong, FootstepArray)
        out = Publisher(session, ping, FootstepArray, QOS_URGENT)
        assert out.wait_matched(WAIT_S), "the echo peer's subscriber never showed up"
        sent = footsteps(42)
        ok = until(
            lambda: out.put(sent) > 0 and steps_box.wait(0.05)
        )  # first samples may precede routing
        assert ok
        msg, stamp = steps_box.take()
        assert msg == sent and stamp > 0

        # a burst: all arrive in order, the mailbox hands out the newest only. 12 arrays fit the
        # urgent tx queue (16 batches, congestion control DROP); a burst of 20 was lost in part
        # on a loaded machine (once in a fresh-clone CI run), as DROP means it may be
        n = 12
        base = steps_box.received
        for seq in range(100, 100 + n):
            out.put(footsteps(seq))
        assert until(lambda: steps_box.received >= base + n)
        seen: list[int] = []

        def newest_taken() -> bool:
            got, _ = steps_box.take()
            if got is not None:
                seen.append(got.seq)
            return bool(seen) and seen[-1] == 100 + n - 1

        assert until(newest_taken)
        assert seen == sorted(seen) and seen[0] >= 100  # never an older one after a newer one
        assert steps_box.stats().dropped >= n - len(seen)

        # a 184 kB depth frame crosses the process boundary intact
        frames = Mailbox(session, pong, DepthFrame)
        raw_out = Publisher(session, ping, DepthFrame, QOS_BULK)
        frame = depth_frame(5)
        raw_out.put(frame)
        assert frames.wait(WAIT_S)
        got, _ = frames.take()
        assert got == frame
        # the FootstepArray mailbox on the same key refuses the frame (its callback runs on its own
        # Zenoh thread, so the count may land just after the DepthFrame mailbox has the frame)
        assert until(lambda: steps_box.decode_failures >= 1)
    assert proc.returncode is not None


def test_bench_link_runs_against_a_real_echo_process() -> None:
    res = bench_link(n=30, seed=1)
    assert res["n"] + res["lost"] == 30 and res["n"] > 0
    assert 0.0 < res["p50_ms"] <= res["p99_ms"] <= res["max_ms"]
    assert res["rtt_p50_ms"] > 0.0 and res["method"].startswith("one-way = round trip / 2")
    assert 300 < res["payload_bytes"] < 1024 and res["footsteps"] == 4
    assert "tcp loopback" in res["transport"]


def test_bench_link_under_bulk_load() -> None:
    res = bench_link(n=20, seed=2, bulk_hz=100.0)
    assert res["n"] + res["lost"] == 20
    assert res["bulk_sent"] >= 1 and res["bulk_bytes"] > 180_000  # a full 320 x 288 depth frame
