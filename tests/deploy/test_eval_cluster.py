"""`stepstone eval --cluster ADDRESS` (issue 16.6): a 4-seed sweep as tasks of a local Ray cluster
started for the test gives the same per-seed results as the same sweep run `--jobs 2` on this host."""

from __future__ import annotations

import json
import os
import secrets
import shutil
import socket
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow
ray = pytest.importorskip("ray", reason="the optional extra stepstone[cluster] is not installed")

SEEDS = 4
COURSE = "stepping-stones"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


# Ray >= 2.61 wants a token on every cluster: one for this test, given to the cluster and to eval
ENV = dict(
    os.environ,
    RAY_USAGE_STATS_ENABLED="0",
    RAY_AUTH_MODE="token",
    RAY_AUTH_TOKEN=secrets.token_hex(32),
)


def _eval(*extra: str) -> dict:
    cmd = [sys.executable, "-m", "deploy.cli", "eval", "--course", COURSE, "--seeds", str(SEEDS)]
    p = subprocess.run(
        [*cmd, *extra, "--json"], capture_output=True, text=True, timeout=900, env=ENV
    )
    assert p.returncode in (0, 1), p.stderr[-2000:]
    assert f"[eval] {SEEDS}/{SEEDS} done" in p.stderr  # progress, run by run
    return json.loads(p.stdout)


def _per_seed(rep: dict) -> dict[int, tuple]:
    return {
        r["seed"]: (r["result"], r["steps"], r["distance_m"], r["sim_time_s"], r["cause"])
        for r in rep["runs"]
    }


@pytest.fixture(scope="module")
def cluster():
    ray_cli = Path(sys.executable).with_name("ray")
    # a short absolute path: Ray's unix sockets live under it
    tmp = tempfile.mkdtemp(prefix="rt-", dir="/tmp")
    port = _free_port()
    start = [str(ray_cli), "start", "--head", "--port", str(port), "--num-cpus", "2"]
    start += ["--include-dashboard=false", "--disable-usage-stats", "--temp-dir", tmp]
    p = subprocess.run(start, capture_output=True, text=True, env=ENV, timeout=180)
    try:
        assert p.returncode == 0, (p.stdout + p.stderr)[-2000:]
        yield f"127.0.0.1:{port}"
    finally:
        subprocess.run([str(ray_cli), "stop", "--force"], capture_output=True, env=ENV, timeout=120)
        shutil.rmtree(tmp, ignore_errors=True)


def test_a_cluster_sweep_gives_the_local_sweeps_results(cluster: str) -> None:
    remote = _eval("--cluster", cluster)
    local = _eval("--jobs", "2")
    assert remote["cluster"] == cluster and remote["jobs"] is None and local["jobs"] == 2
    assert sorted(_per_seed(remote)) == list(range(SEEDS))
    assert _per_seed(remote) == _per_seed(local)  # lockstep: the same runs wherever they ran
    assert remote["families"][COURSE]["runs"] == SEEDS
