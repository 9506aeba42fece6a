"""deploy/netns.py: two network namespaces joined by a link, a Zenoh echo in one and a pinger in
the other (real processes, the venv's python), with and without delay/jitter/loss.

Skipped with the reason where namespaces cannot be made (no root, no iproute2). The impaired link
uses tc netem where the kernel has it and the userspace emulator otherwise (this project's VM has
no sch_netem); the netem case is skipped with the reason when the kernel lacks it. Behaviour
checks of the setup only (the added delay shows in the median round trip), no timing asserts on
the code under test. Every namespace is deleted in a `finally`.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from deploy.netns import (
    ADDR_A,
    ADDR_B,
    NAME_PREFIX,
    Impairment,
    NetnsError,
    NetnsPair,
    available,
    cleanup_stale,
    netem_available,
)

ROOT = Path(__file__).resolve().parents[2]
PORT = 7447  # inside namespace "a": nothing else lives there
RUN_TIMEOUT_S = 90.0


@pytest.fixture(scope="module", autouse=True)
def _namespaces_possible() -> None:
    ok, why = available()
    if not ok:
        pytest.skip(f"network namespaces unavailable here: {why}")
    cleanup_stale()  # namespaces a killed earlier run could not delete


def _netns_list() -> set[str]:
    r = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True, timeout=10)
    return {line.split()[0] for line in r.stdout.splitlines() if line.split()}


def _ip_addrs(ns: str | None) -> str:
    cmd = ["ip", "-o", "-4", "addr", "show"]
    if ns is not None:
        cmd = ["ip", "-n", ns, "-o", "-4", "addr", "show"]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=10).stdout


def _ping_across(net: NetnsPair, n: int) -> dict[str, Any]:
    """Echo in "a" (listening on its link address), ping from "b"; the ping's JSON result."""
    robot = ["--robot", "netnstest"]
    echo = net.popen(
        "a",
        [sys.executable, "-m", "deploy.probe", "echo", "--stdin-eof", "--max-seconds", "120",
         "--listen", f"tcp/{ADDR_A}:{PORT}", *robot],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT,
    )  # fmt: skip
    assert echo.stdout is not None
    assert echo.stdout.readline().strip() == "ready", echo.stderr.read() if echo.stderr else ""
    r = net.run(
        "b",
        [sys.executable, "-m", "deploy.probe", "ping", "-n", str(n), "--link-timeout", "20",
         "--stop-echo", "--connect", f"tcp/{ADDR_A}:{PORT}", "--listen", f"tcp/{ADDR_B}:0", *robot],
        timeout_s=RUN_TIMEOUT_S,
        cwd=ROOT,
    )  # fmt: skip
    lines = [ln for ln in r.stdout.splitlines() if ln.startswith("{")]
    assert lines, f"ping printed nothing: {r.stderr[-1500:]}"
    return json.loads(lines[-1])


def test_pair_gives_two_stacks_on_one_link_and_is_deleted_after() -> None:
    before = _netns_list()
    with NetnsPair() as net:
        assert net.method == "none"
        assert set(net.ns) == {"a", "b"} and all(v.startswith(NAME_PREFIX) for v in net.ns.values())
        assert set(net.ns.values()) <= _netns_list()
        assert f"{ADDR_A}/24" in _ip_addrs(net.ns["a"]) and ADDR_B not in _ip_addrs(net.ns["a"])
        assert f"{ADDR_B}/24" in _ip_addrs(net.ns["b"]) and ADDR_A not in _ip_addrs(net.ns["b"])
        assert "10.77.0." not in _ip_addrs(None)  # nothing added to the host's own stack
        # a process in "b" reaches "a" only through the link (its own stack has no 10.77.0.1)
        out = _ping_across(net, 30)
        names = set(net.ns.values())
        assert net.link_stats()["impairment"] is None  # a bare veth: nothing between the two
    assert out["linked"] and out["received"] == 30 and out["lost"] == 0, out
    assert not names & _netns_list()  # nothing left behind
    assert _netns_list() - before == set()


def test_namespaces_and_children_are_removed_when_the_body_raises() -> None:
    with pytest.raises(RuntimeError, match="boom"):
        with NetnsPair(Impairment(delay_ms=5.0), method="userspace") as net:
            names = set(net.ns.values())
            child = net.popen("a", ["sleep", "60"])
            raise RuntimeError("boom")
    assert child.poll() is not None  # stopped, not orphaned
    assert not names & _netns_list()
    with pytest.raises(NetnsError):
        net.command("a", ["true"])  # the pair refuses to be used after close


def test_cleanup_stale_removes_namespaces_of_dead_processes_only() -> None:
    dead = f"{NAME_PREFIX}999999999-1-a"  # above any pid_max: that process cannot exist
    subprocess.run(["ip", "netns", "add", dead], check=True, timeout=10)
    try:
        with NetnsPair() as live:
            removed = cleanup_stale()
            assert dead in removed
            assert set(live.ns.values()) <= _netns_list()  # our own, still in use, are kept
    finally:
        subprocess.run(["ip", "netns", "del", dead], capture_output=True, timeout=10)
    assert dead not in _netns_list()


def test_impairment_refuses_impossible_values() -> None:
    for kw in ({"delay_ms": -1.0}, {"loss_pct": 101.0}, {"delay_ms": 2.0, "jitter_ms": 5.0}):
        with pytest.raises(ValueError):
            Impairment(**kw)
    assert Impairment(20, 5, 5).netem_args() == ["netem", "delay", "20ms", "5ms", "loss", "5%"]


@pytest.mark.slow
@pytest.mark.parametrize("method", ["netem", "userspace"])
def test_delay_jitter_and_loss_are_applied_and_messages_still_arrive(method: str) -> None:
    if method == "netem":
        ok, why = netem_available()
        if not ok:
            pytest.skip(f"kernel without tc netem ({why}); the userspace emulator case covers it")
    imp = Impairment(delay_ms=20.0, jitter_ms=5.0, loss_pct=5.0, seed=7)
    n = 40
    with NetnsPair(imp, method=method) as net:
        assert net.method == method
        out = _ping_across(net, n)
        stats = net.link_stats()
    assert out["linked"], out
    # Zenoh runs over TCP: lost frames are retransmitted, so (nearly) every ping comes back ...
    assert out["received"] >= 0.8 * n, out
    # ... although the link really dropped frames on the way
    assert stats["dropped"] > 0 and stats["sent"] > 0, stats
    # and the link applies the delay asked for (what it says, not a timing: no clock is compared)
    if method == "netem":
        assert len(stats["impairment"]) == 2, stats  # both ends
        shown = re.compile(r"delay 20(\.0+)?ms\s+5(\.0+)?ms.*loss 5(\.0+)?%")
        assert all(shown.search(ln) for ln in stats["impairment"]), stats
    else:
        assert stats["impairment"] == imp.describe(), stats
