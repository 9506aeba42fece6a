"""README "Running on two hosts" works as written: each of its shell blocks is run as it stands.

The blocks are read from README.md itself. On this one host the Motion PC's address and the
well-known ports are replaced (192.0.2.10:7447 and 7448 by loopback and free ports, in the
commands and in the files make_credentials.sh renders; /etc/stepstone/zenoh by a temporary
directory) and `stepstone` by `python -m deploy.cli`; nothing else is changed or added. The motion
process must walk the course to `[motion] result: completed` (exit 0), in realtime, its default.
"""

from __future__ import annotations

import os
import re
import shlex
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from shared.bus import free_tcp_port

pytestmark = pytest.mark.slow
ROOT = Path(__file__).resolve().parents[2]
ENV = dict(
    os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"), PYTHONUNBUFFERED="1", RUST_LOG="error"
)


def readme_blocks() -> list[list[str]]:
    """The commands of every ```sh block of the README section (continuations joined)."""
    text = (ROOT / "README.md").read_text()
    section = text.split("## Running on two hosts", 1)[1].split("\n## ", 1)[0]
    blocks = []
    for body in re.findall(r"```sh\n(.*?)```", section, re.S):
        joined = body.replace("\\\n", " ")
        cmds = [
            ln.strip()
            for ln in joined.splitlines()
            if ln.strip() and not ln.strip().startswith("#")
        ]
        blocks.append(cmds)
    return blocks


def test_the_section_has_a_plain_and_an_authenticated_block() -> None:
    blocks = readme_blocks()
    assert len(blocks) == 2
    for cmds in blocks:
        subs = [shlex.split(c)[1] for c in cmds if c.startswith("stepstone ")]
        assert subs == ["motion", "vision", "camera"]
    assert blocks[1][0].startswith("deploy/make_credentials.sh ")


def _run_block(cmds: list[str], tmp: Path) -> tuple[int, str]:
    pm, pv = free_tcp_port(), free_tcp_port()
    zdir = tmp / "zenoh"

    def sub(c: str) -> str:
        return (
            c.replace("192.0.2.10:7447", f"127.0.0.1:{pm}")
            .replace("127.0.0.1:7448", f"127.0.0.1:{pv}")
            .replace("/etc/stepstone/zenoh", str(zdir))
        )

    procs: dict[str, subprocess.Popen] = {}
    outs: dict[str, Path] = {}
    try:
        for c in cmds:
            argv = shlex.split(sub(c))
            if argv[0] == "deploy/make_credentials.sh":
                r = subprocess.run(
                    ["bash", *argv], cwd=ROOT, capture_output=True, text=True, timeout=60
                )
                assert r.returncode == 0, r.stderr
                for f in zdir.glob("*.json5"):  # the rendered files name the vision port too
                    f.write_text(f.read_text().replace("127.0.0.1:7448", f"127.0.0.1:{pv}"))
                continue
            assert argv[0] == "stepstone", c
            name = argv[1]
            outs[name] = tmp / f"{name}.out"
            procs[name] = subprocess.Popen(
                [sys.executable, "-m", "deploy.cli", *argv[1:]],
                cwd=ROOT,
                env=ENV,
                stdout=outs[name].open("w"),
                stderr=subprocess.STDOUT,
            )
            time.sleep(0.5)
        rc = procs["motion"].wait(240)
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.terminate()
                try:
                    p.wait(15)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait(10)
    return rc, outs["motion"].read_text()


@pytest.mark.parametrize("which", ["plain", "authenticated"])
def test_readme_block_walks_the_course(which: str, tmp_path: Path) -> None:
    if which == "authenticated" and shutil.which("openssl") is None:
        pytest.skip("openssl not installed")
    cmds = readme_blocks()[0 if which == "plain" else 1]
    rc, out = _run_block(cmds, tmp_path)
    assert rc == 0 and "[motion] result: completed" in out, out[-3000:]
    assert "peers ready" in out
