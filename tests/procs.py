"""What the cross-process tests share: how to start the CLI, its bus flags on loopback, how to stop it."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

CLI = [sys.executable, "-m", "deploy.cli"]
ENV = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"), PYTHONUNBUFFERED="1")


def mesh(ports: dict[str, int], me: str) -> list[str]:
    """Bus flags of process `me`: listen on its own loopback port, connect to the others'."""
    out = ["--listen", f"tcp/127.0.0.1:{ports[me]}"]
    for other, p in ports.items():
        if other != me:
            out += ["--connect", f"tcp/127.0.0.1:{p}"]
    return out


def stop(p: subprocess.Popen, grace_s: float = 15.0) -> None:
    """SIGTERM, then SIGKILL if it has not exited within `grace_s`."""
    if p.poll() is None:
        p.send_signal(signal.SIGTERM)
        try:
            p.wait(grace_s)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(10)


def young_clock(seconds: float = 30.0) -> tuple[list[str] | None, str]:
    """(command prefix, why not): run a command as on a machine booted `seconds` ago.

    `unshare --time` with monotonic and boot-clock offsets that make both clocks read about
    `seconds`. Offsets are relative to the host's clocks, not to the namespace this process is in,
    so the host's reading is taken as ours less our own namespace's offsets. (None, reason) where a
    time namespace cannot be made (not root, an old kernel, no `unshare`)."""
    offsets = {"monotonic": 0, "boottime": 0}
    try:
        with open("/proc/self/timens_offsets") as fh:
            for line in fh:
                name, sec, _ns = line.split()
                offsets[name] = int(sec)
    except OSError:
        pass  # no time namespaces at all: the host's clocks are ours
    mono = int(time.clock_gettime(time.CLOCK_MONOTONIC)) - offsets["monotonic"]
    boot = int(time.clock_gettime(time.CLOCK_BOOTTIME)) - offsets["boottime"]
    prefix = [
        "unshare",
        "--time",
        "--fork",
        f"--monotonic={int(seconds) - mono}",
        f"--boottime={int(seconds) - boot}",
    ]
    try:
        r = subprocess.run([*prefix, "true"], capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.TimeoutExpired) as e:
        return None, f"unshare: {e}"
    if r.returncode != 0:
        return None, f"unshare --time: {r.stderr.strip()[:200]}"
    return prefix, ""
