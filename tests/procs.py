"""What the cross-process tests share: how to start the CLI, its bus flags on loopback, how to stop it."""

from __future__ import annotations

import os
import signal
import subprocess
import sys

CLI = [sys.executable, "-m", "shared.cli"]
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
