"""Two Linux network namespaces joined by a veth link, with optional delay, jitter and loss.

    ok, why = available()
    with NetnsPair(Impairment(delay_ms=20, jitter_ms=5, loss_pct=5)) as net:
        echo = net.popen("a", [sys.executable, "-m", "deploy.probe", "echo",
                               "--listen", f"tcp/{net.addr_a}:7447"])
        out = net.run("b", [sys.executable, "-m", "deploy.probe", "ping",
                            "--connect", f"tcp/{net.addr_a}:7447"], timeout_s=60)
    # both namespaces (and every interface in them) are gone here, whatever happened inside

Namespace "a" holds 10.77.0.1/24, namespace "b" 10.77.0.2/24 (addresses inside namespaces this
module creates itself; nothing is added to the host's own network namespace). Processes started
with `popen`/`run` see only their namespace's loopback and the link, so two of them really talk
across two network stacks.

The link impairment, per direction (like `tc netem` on both ends of the link):
- `method="netem"`: a direct veth pair `a <-> b` with `tc qdisc ... netem delay D J loss L` on both
  ends (kernel `sch_netem`).
- `method="userspace"`: for kernels without `sch_netem` (this project's CI VM has none): a third
  namespace "m" in the middle, `a <-veth-> m <-veth-> b`, where a small Python process
  (`python -m deploy.netns shape`) bridges the two interfaces through AF_PACKET sockets, dropping
  each frame with probability L and releasing the others after D +- J (uniform, as netem's default
  distribution; frames may reorder, as with netem). GSO frames and checksum offload are carried
  through `PACKET_VNET_HDR`, so TCP works unchanged.
- `method="auto"` (default): netem if the kernel has it, else userspace. No impairment: a direct
  veth pair.

Cleanup: `close()` (the context manager, a `finally`) kills the emulator and deletes every
namespace, which deletes its interfaces; `cleanup_stale()` removes namespaces left by a process
that was killed (their names carry the creating PID).
"""

from __future__ import annotations

import argparse
import heapq
import json
import os
import random
import re
import select
import shutil
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

ADDR_A = "10.77.0.1"
ADDR_B = "10.77.0.2"
PREFIX_LEN = 24
NAME_PREFIX = "stepstone-"  # namespaces are "stepstone-<pid>-<n>-a|b|m"
IP_TIMEOUT_S = 10.0  # any single `ip`/`tc` command
STOP_TIMEOUT_S = 3.0  # a child process after SIGTERM, then SIGKILL

_ETH_P_ALL = 0x0003
_SOL_PACKET = 263
_PACKET_VNET_HDR = 15
_PACKET_OUTGOING = 4
_FRAME_MAX = 262144  # a GSO frame is at most 64 KiB + headers

_counter = 0


class NetnsError(RuntimeError):
    """A namespace, link or qdisc could not be made; the message carries the command's stderr."""


@dataclass(frozen=True)
class Impairment:
    """What the link does to every frame, in each direction."""

    delay_ms: float = 0.0  # mean one-way added delay [ms]
    jitter_ms: float = 0.0  # added delay is uniform in delay_ms +- jitter_ms [ms]
    loss_pct: float = 0.0  # probability a frame is dropped [%]
    seed: int = 0  # userspace emulator's random stream (netem has its own)

    def __post_init__(self) -> None:
        if self.delay_ms < 0 or self.jitter_ms < 0 or not 0 <= self.loss_pct <= 100:
            raise ValueError(f"{self}: need delay_ms >= 0, jitter_ms >= 0, 0 <= loss_pct <= 100")
        if self.jitter_ms > self.delay_ms:
            raise ValueError(f"{self}: jitter_ms larger than delay_ms would mean negative delays")

    @property
    def active(self) -> bool:
        return self.delay_ms > 0 or self.jitter_ms > 0 or self.loss_pct > 0

    def netem_args(self) -> list[str]:
        """The `tc qdisc add dev X root netem ...` arguments."""
        args = ["netem", "delay", f"{self.delay_ms:g}ms"]
        if self.jitter_ms > 0:
            args.append(f"{self.jitter_ms:g}ms")
        if self.loss_pct > 0:
            args += ["loss", f"{self.loss_pct:g}%"]
        return args

    def describe(self) -> str:
        return f"delay {self.delay_ms:g} ms +- {self.jitter_ms:g} ms, loss {self.loss_pct:g} %"


# ---------------------------------------------------------------------------------------------
# Capability checks
# ---------------------------------------------------------------------------------------------


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess[str]:
    try:
        r = subprocess.run(
            ["ip", *args], capture_output=True, text=True, timeout=IP_TIMEOUT_S, check=False
        )
    except (OSError, subprocess.TimeoutExpired) as e:
        raise NetnsError(f"ip {' '.join(args)}: {e}") from None
    if check and r.returncode != 0:
        raise NetnsError(f"ip {' '.join(args)}: {r.stderr.strip() or f'exit {r.returncode}'}")
    return r


def _unique(tag: str) -> str:
    global _counter
    _counter += 1
    return f"{NAME_PREFIX}{os.getpid()}-{_counter}-{tag}"


def available() -> tuple[bool, str]:
    """Whether namespaces can be made here: (True, "") or (False, the reason)."""
    if shutil.which("ip") is None:
        return False, "the `ip` command (iproute2) is not installed"
    name = _unique("probe")
    r = _ip("netns", "add", name, check=False)
    if r.returncode != 0:
        return False, f"`ip netns add` failed: {r.stderr.strip() or f'exit {r.returncode}'}"
    try:
        r = _ip("-n", name, "link", "add", "p0", "type", "veth", "peer", "name", "p1", check=False)
        if r.returncode != 0:
            return False, f"cannot make a veth pair: {r.stderr.strip()}"
        return True, ""
    finally:
        _ip("netns", "del", name, check=False)


def netem_available() -> tuple[bool, str]:
    """Whether the kernel has `sch_netem` (and `tc` is installed): (True, "") or (False, why)."""
    if shutil.which("tc") is None:
        return False, "the `tc` command (iproute2) is not installed"
    ok, why = available()
    if not ok:
        return False, why
    name = _unique("probe")
    _ip("netns", "add", name)
    try:
        _ip("-n", name, "link", "add", "p0", "type", "veth", "peer", "name", "p1")
        r = subprocess.run(
            ["ip", "netns", "exec", name, "tc", "qdisc", "add", "dev", "p0", "root", "netem"],
            capture_output=True,
            text=True,
            timeout=IP_TIMEOUT_S,
            check=False,
        )
        if r.returncode != 0:
            return False, f"tc netem unavailable: {r.stderr.strip() or f'exit {r.returncode}'}"
        return True, ""
    finally:
        _ip("netns", "del", name, check=False)


def cleanup_stale() -> list[str]:
    """Delete namespaces made by this module in processes that no longer exist; their names."""
    r = _ip("netns", "list", check=False)
    removed = []
    for line in r.stdout.splitlines():
        name = line.split()[0] if line.split() else ""
        if not name.startswith(NAME_PREFIX):
            continue
        pid = name[len(NAME_PREFIX) :].split("-", 1)[0]
        if pid.isdigit() and int(pid) != os.getpid() and not _pid_alive(int(pid)):
            if _ip("netns", "del", name, check=False).returncode == 0:
                removed.append(name)
    return removed


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


# ---------------------------------------------------------------------------------------------
# The namespace pair
# ---------------------------------------------------------------------------------------------


class NetnsPair:
    """Namespaces "a" (10.77.0.1/24) and "b" (10.77.0.2/24) joined by a link; see the module doc.

    `method` is "auto", "netem" or "userspace" (ignored without an active impairment). The
    namespaces exist from construction until `close()`; a failure while building them deletes
    what was made before raising `NetnsError`.
    """

    addr_a = ADDR_A
    addr_b = ADDR_B

    def __init__(
        self,
        impairment: Impairment | None = None,
        *,
        method: str = "auto",
        python: str = sys.executable,
    ):
        if method not in ("auto", "netem", "userspace"):
            raise ValueError(f"method {method!r}: expected auto, netem or userspace")
        self.impairment = impairment or Impairment()
        self.python = python
        self.ns: dict[str, str] = {}
        self._children: list[subprocess.Popen[Any]] = []
        self._shaper: subprocess.Popen[str] | None = None
        self.shaper_stats: dict[str, Any] = {}
        self.closed = False
        if not self.impairment.active:
            self.method = "none"
        elif method == "auto":
            self.method = "netem" if netem_available()[0] else "userspace"
        else:
            self.method = method
        try:
            self._build()
        except BaseException:
            self.close()
            raise

    # -- construction -------------------------------------------------------------------------

    def _build(self) -> None:
        for side in ("a", "b") + (("m",) if self.method == "userspace" else ()):
            name = _unique(side)
            _ip("netns", "add", name)
            self.ns[side] = name
        a, b = self.ns["a"], self.ns["b"]
        if self.method == "userspace":
            m = self.ns["m"]
            _ip("-n", a, "link", "add", "veth0", "type", "veth", "peer", "name", "ma", "netns", m)
            _ip("-n", b, "link", "add", "veth0", "type", "veth", "peer", "name", "mb", "netns", m)
            self._sysctl(m, "net.ipv6.conf.all.disable_ipv6=1")
            self._sysctl(m, "net.ipv6.conf.default.disable_ipv6=1")
            for dev in ("ma", "mb"):
                _ip("-n", m, "link", "set", "dev", dev, "promisc", "on")
                _ip("-n", m, "link", "set", "dev", dev, "up")
        else:
            _ip(
                "-n", a, "link", "add", "veth0", "type", "veth", "peer", "name", "veth0", "netns", b
            )
        for side, addr in (("a", ADDR_A), ("b", ADDR_B)):
            ns = self.ns[side]
            _ip("-n", ns, "addr", "add", f"{addr}/{PREFIX_LEN}", "dev", "veth0")
            _ip("-n", ns, "link", "set", "dev", "veth0", "up")
            _ip("-n", ns, "link", "set", "dev", "lo", "up")
        if self.method == "netem":
            for side in ("a", "b"):
                self._tc(
                    side, ["qdisc", "add", "dev", "veth0", "root", *self.impairment.netem_args()]
                )
        elif self.method == "userspace":
            self._start_shaper()

    def _sysctl(self, ns: str, setting: str) -> None:
        r = subprocess.run(
            ["ip", "netns", "exec", ns, "sysctl", "-qw", setting],
            capture_output=True,
            text=True,
            timeout=IP_TIMEOUT_S,
            check=False,
        )
        if r.returncode != 0:
            raise NetnsError(f"sysctl {setting} in {ns}: {r.stderr.strip()}")

    def _tc(self, side: str, args: list[str]) -> None:
        r = subprocess.run(
            ["ip", "netns", "exec", self.ns[side], "tc", *args],
            capture_output=True,
            text=True,
            timeout=IP_TIMEOUT_S,
            check=False,
        )
        if r.returncode != 0:
            raise NetnsError(f"tc {' '.join(args)} in {self.ns[side]}: {r.stderr.strip()}")

    def _start_shaper(self) -> None:
        imp = self.impairment
        cmd = [
            "ip", "netns", "exec", self.ns["m"], self.python, "-m", "deploy.netns", "shape",
            "ma", "mb",
            "--delay-ms", str(imp.delay_ms),
            "--jitter-ms", str(imp.jitter_ms),
            "--loss-pct", str(imp.loss_pct),
            "--seed", str(imp.seed),
        ]  # fmt: skip
        self._shaper = subprocess.Popen(
            cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, stdin=subprocess.PIPE, text=True
        )
        assert self._shaper.stdout is not None
        ready, _, _ = select.select([self._shaper.stdout], [], [], IP_TIMEOUT_S)
        line = self._shaper.stdout.readline() if ready else ""
        if line.strip() != "ready":
            err = ""
            if self._shaper.poll() is not None and self._shaper.stderr is not None:
                err = self._shaper.stderr.read()
            raise NetnsError(f"link emulator did not start: {line.strip()} {err.strip()}")

    # -- running commands ---------------------------------------------------------------------

    def command(self, side: str, argv: Sequence[str]) -> list[str]:
        """`argv` prefixed to run inside namespace `side` ("a" or "b")."""
        if side not in ("a", "b"):
            raise ValueError(f"side {side!r}: expected 'a' or 'b'")
        if self.closed:
            raise NetnsError("the namespaces are already deleted")
        return ["ip", "netns", "exec", self.ns[side], *argv]

    def addr(self, side: str) -> str:
        """The IPv4 address of namespace `side` on the link."""
        return {"a": ADDR_A, "b": ADDR_B}[side]

    def popen(self, side: str, argv: Sequence[str], **kw: Any) -> subprocess.Popen[Any]:
        """Start `argv` inside `side`; it is terminated (then killed) by `close()`."""
        proc = subprocess.Popen(self.command(side, argv), **kw)
        self._children.append(proc)
        return proc

    def run(
        self, side: str, argv: Sequence[str], timeout_s: float, **kw: Any
    ) -> subprocess.CompletedProcess[str]:
        """Run `argv` inside `side` to completion (bounded by `timeout_s`), capturing text output."""
        kw.setdefault("capture_output", True)
        kw.setdefault("text", True)
        return subprocess.run(self.command(side, argv), timeout=timeout_s, check=False, **kw)

    def link_stats(self) -> dict[str, Any]:
        """Frames the impairment dropped and passed so far, both directions, and the impairment
        the link itself says it applies: {"dropped", "sent", "impairment"}.

        netem: from `tc -s qdisc` of both ends (`impairment`: each end's netem line); userspace: from
        the emulator (`impairment`: its own Impairment.describe()); no impairment: zeros, None.
        """
        if self.method == "netem":
            dropped = sent = 0
            lines = []
            for side in ("a", "b"):
                r = subprocess.run(
                    [
                        "ip",
                        "netns",
                        "exec",
                        self.ns[side],
                        "tc",
                        "-s",
                        "qdisc",
                        "show",
                        "dev",
                        "veth0",
                    ],
                    capture_output=True,
                    text=True,
                    timeout=IP_TIMEOUT_S,
                    check=False,
                )
                m = re.search(r"Sent \d+ bytes (\d+) pkt \(dropped (\d+)", r.stdout)
                if m:
                    sent += int(m.group(1))
                    dropped += int(m.group(2))
                lines += [ln.strip() for ln in r.stdout.splitlines() if "netem" in ln]
            return {"dropped": dropped, "sent": sent, "impairment": lines}
        if self.method == "userspace" and self._shaper is not None:
            assert self._shaper.stdin is not None and self._shaper.stdout is not None
            try:
                self._shaper.stdin.write("stats\n")
                self._shaper.stdin.flush()
            except OSError as e:
                raise NetnsError(f"link emulator gone: {e}") from None
            ready, _, _ = select.select([self._shaper.stdout], [], [], IP_TIMEOUT_S)
            line = self._shaper.stdout.readline() if ready else ""
            try:
                c = json.loads(line)
            except ValueError:
                raise NetnsError(f"link emulator answered {line!r}") from None
            return {
                "dropped": int(c["dropped"]),
                "sent": int(c["forwarded"]),
                "impairment": c.get("impairment"),
            }
        return {"dropped": 0, "sent": 0, "impairment": None}

    # -- teardown -----------------------------------------------------------------------------

    def close(self) -> None:
        """Stop every child and the emulator, delete every namespace (idempotent)."""
        for proc in self._children:
            _stop(proc)
        self._children.clear()
        if self._shaper is not None:
            _stop(self._shaper)
            try:
                out = self._shaper.stdout.read() if self._shaper.stdout else ""
            except (OSError, ValueError):
                out = ""
            for line in out.splitlines():
                if line.startswith("{"):
                    try:
                        self.shaper_stats = json.loads(line)
                    except ValueError:
                        pass
            self._shaper = None
        for name in self.ns.values():
            _ip("netns", "del", name, check=False)
        self.closed = True

    def __enter__(self) -> NetnsPair:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:  # last resort; close() is the contract
        if not getattr(self, "closed", True):
            try:
                self.close()
            except Exception:  # interpreter shutdown: nothing more can be done here
                pass


def _stop(proc: subprocess.Popen[Any]) -> None:
    if proc.poll() is not None:
        return
    try:
        proc.terminate()
        proc.wait(STOP_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(STOP_TIMEOUT_S)
    except ProcessLookupError:
        pass


# ---------------------------------------------------------------------------------------------
# The userspace link emulator (runs inside namespace "m")
# ---------------------------------------------------------------------------------------------


def shape(
    if_a: str,
    if_b: str,
    imp: Impairment,
    max_seconds: float | None = None,
) -> dict[str, int]:
    """Bridge `if_a` <-> `if_b` (frames in, impaired frames out) until SIGTERM/SIGINT/stdin EOF.

    Returns counts: frames forwarded, dropped (loss), send errors, frames in flight at exit."""
    stop = [False]

    def on_signal(*_: object) -> None:
        stop[0] = True

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    socks = []
    for name in (if_a, if_b):
        s = socket.socket(socket.AF_PACKET, socket.SOCK_RAW, socket.htons(_ETH_P_ALL))
        s.setsockopt(_SOL_PACKET, _PACKET_VNET_HDR, 1)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        s.bind((name, _ETH_P_ALL))
        s.setblocking(False)
        socks.append(s)
    peer = {socks[0]: socks[1], socks[1]: socks[0]}
    rng = random.Random(imp.seed)
    loss = imp.loss_pct / 100.0
    lo_s = (imp.delay_ms - imp.jitter_ms) / 1e3
    hi_s = (imp.delay_ms + imp.jitter_ms) / 1e3
    heap: list[tuple[float, int, socket.socket, bytes]] = []
    counts = {"forwarded": 0, "dropped": 0, "send_errors": 0, "in_flight": 0}
    n = 0
    watch: list[Any] = [*socks]
    stdin_open = True
    try:
        watch.append(sys.stdin)
    except (AttributeError, ValueError):
        stdin_open = False
    end = None if max_seconds is None else time.monotonic() + max_seconds
    print("ready", flush=True)
    while not stop[0]:
        now = time.monotonic()
        if end is not None and now >= end:
            break
        timeout = 0.5 if not heap else max(0.0, heap[0][0] - now)
        try:
            ready, _, _ = select.select(watch, [], [], timeout)
        except InterruptedError:
            continue
        for s in ready:
            if s is sys.stdin:
                line = sys.stdin.readline()
                if not line:  # the parent went away
                    stop[0] = True
                    if stdin_open:
                        watch.remove(sys.stdin)
                        stdin_open = False
                elif line.strip() == "stats":
                    reply = {**counts, "in_flight": len(heap), "impairment": imp.describe()}
                    print(json.dumps(reply), flush=True)
                continue
            while True:
                try:
                    data, addr = s.recvfrom(_FRAME_MAX)
                except BlockingIOError:
                    break
                except OSError:  # the interface is gone: the namespace was deleted
                    stop[0] = True
                    break
                if addr[2] == _PACKET_OUTGOING:
                    continue  # our own transmission, seen on the way out
                if loss > 0 and rng.random() < loss:
                    counts["dropped"] += 1
                    continue
                n += 1
                heapq.heappush(heap, (time.monotonic() + rng.uniform(lo_s, hi_s), n, peer[s], data))
        now = time.monotonic()
        while heap and heap[0][0] <= now:
            _, _, out, data = heapq.heappop(heap)
            try:
                out.send(data)
                counts["forwarded"] += 1
            except OSError:
                counts["send_errors"] += 1
    counts["in_flight"] = len(heap)
    for s in socks:
        s.close()
    return counts


# ---------------------------------------------------------------------------------------------
# `python -m deploy.netns up|shape|check`
# ---------------------------------------------------------------------------------------------


def _impairment_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--delay-ms", type=float, default=0.0, help="one-way added delay [ms]")
    p.add_argument("--jitter-ms", type=float, default=0.0, help="+- jitter on the delay [ms]")
    p.add_argument("--loss-pct", type=float, default=0.0, help="frame loss per direction [%%]")
    p.add_argument("--seed", type=int, default=0, help="userspace emulator's random seed")


def main(argv: list[str] | None = None) -> int:
    """`check`: can namespaces / netem be made here; `up`: make a pair and keep it until Ctrl-C,
    printing the `ip netns exec` prefixes; `shape`: the userspace link emulator (internal)."""
    p = argparse.ArgumentParser(prog="python -m deploy.netns", description=main.__doc__)
    sub = p.add_subparsers(dest="command", required=True)
    sub.add_parser("check", help="report whether namespaces and netem work here")
    up = sub.add_parser("up", help="make the pair, print how to use it, wait for Ctrl-C")
    _impairment_args(up)
    up.add_argument("--method", choices=["auto", "netem", "userspace"], default="auto")
    up.add_argument("--max-seconds", type=float, default=None, help="delete after this long [s]")
    sh = sub.add_parser("shape", help="(internal) bridge two interfaces with impairment")
    sh.add_argument("if_a")
    sh.add_argument("if_b")
    _impairment_args(sh)
    sh.add_argument("--max-seconds", type=float, default=None)
    ns = p.parse_args(argv)
    if ns.command == "check":
        ok, why = available()
        print(f"namespaces: {'yes' if ok else 'no: ' + why}")
        ok2, why2 = netem_available() if ok else (False, why)
        print(f"tc netem:   {'yes' if ok2 else 'no: ' + why2}")
        print(f"stale namespaces removed: {cleanup_stale() if ok else []}")
        return 0 if ok else 1
    imp = Impairment(ns.delay_ms, ns.jitter_ms, ns.loss_pct, ns.seed)
    if ns.command == "shape":
        counts = shape(ns.if_a, ns.if_b, imp, ns.max_seconds)
        print(json.dumps(counts), flush=True)
        return 0
    stop = [False]
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.__setitem__(0, True))
    with NetnsPair(imp, method=ns.method) as net:
        print(f"link: {net.method} ({imp.describe()})")
        for side in ("a", "b"):
            print(f"  {side}: {net.addr(side)}  run: ip netns exec {net.ns[side]} <command>")
        print("Ctrl-C deletes both namespaces.", flush=True)
        end = None if ns.max_seconds is None else time.monotonic() + ns.max_seconds
        while not stop[0] and (end is None or time.monotonic() < end):
            time.sleep(0.2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
