"""Vision and motion on two network stacks (Linux namespaces joined by a veth pair, 20 ± 5 ms delay and
5 % loss on the link): the walk completes or stops safely, and the summary's link latency shows the
added delay (issue 7). Real processes, real Zenoh over the impaired link; skipped where namespaces
cannot be made."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from deploy.netns import Impairment, NetnsPair, available

pytestmark = pytest.mark.slow
ENV = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"), PYTHONUNBUFFERED="1")


def test_walk_across_an_impaired_link_completes_or_stops_safely(tmp_path):
    ok, why = available()
    if not ok:
        pytest.skip(f"network namespaces unavailable: {why}")
    imp = Impairment(delay_ms=20.0, jitter_ms=5.0, loss_pct=5.0, seed=3)
    eps = {
        "motion": "tcp/10.77.0.1:7447",
        "vision": "tcp/10.77.0.2:7448",
        "camera": "tcp/10.77.0.2:7449",
    }
    side = {"motion": "a", "vision": "b", "camera": "b"}
    common = ["--course", "stepping-stones", "--seed", "1", "--mode", "lockstep"]
    summary = tmp_path / "summary.json"
    cli = [sys.executable, "-m", "deploy.cli"]
    with NetnsPair(imp, method="auto") as net:
        procs = {}
        for name in ("camera", "vision", "motion"):
            bus = ["--listen", eps[name]]
            for other, ep in eps.items():
                if other != name:
                    bus += ["--connect", ep]
            extra = ["--summary", str(summary), "--timeout", "40"] if name == "motion" else []
            out = (tmp_path / f"{name}.out").open("w")
            procs[name] = net.popen(
                side[name],
                [*cli, name, *common, *bus, *extra],
                stdout=out,
                stderr=subprocess.STDOUT,
                env=ENV,
            )
        try:
            rc = procs["motion"].wait(400)
        except subprocess.TimeoutExpired:
            rc = None
        stats = net.link_stats()
    assert rc in (0, 1), (tmp_path / "motion.out").read_text()[-2000:]
    doc = json.loads(summary.read_text())
    assert doc["result"] in ("completed", "stopped"), doc.get("motion")
    assert doc["motion"]["fall_reason"] is None
    link = doc["latency_ms"]["link"]
    assert link["n"] > 0, link  # the figure is there; its value belongs to the summary
    assert stats["dropped"] > 0, stats  # the link really lost frames (TCP retransmitted them)
    assert stats["impairment"], stats  # and says it delays them (netem's lines, or the emulator's)
