"""The stall sentinel, the stall model and the summary's `host` section (shared/host_stalls.py)."""

from __future__ import annotations

import dataclasses
import json
import math
import threading
import time

import numpy as np
import pytest

from deploy.cli import main as cli_main
from deploy.launcher import add_host_stalls
from shared.host_stalls import (
    Sentinel,
    Stalls,
    common_stalls,
    stall_model_p99_ms,
)


def _stalls(starts: list[float], lengths_ms: list[float], wall_s: float = 10.0) -> Stalls:
    return Stalls(
        t0_s=0.0,
        wall_s=wall_s,
        period_s=0.001,
        policy="SCHED_FIFO",
        cpu=None,
        lateness_ms=np.array([0.05] * 100 + list(lengths_ms)),
        starts_s=np.array(starts, float),
        lengths_ms=np.array(lengths_ms, float),
    )


def test_no_stalls_leave_the_work_itself_as_the_figure():
    assert stall_model_p99_ms(np.zeros(0), np.zeros(0), (0.0, 10.0), 0.5) == pytest.approx(0.5)


def test_the_model_counts_a_stall_only_where_it_hits_more_than_one_percent_of_operations():
    # a 10 ms stall every 100 ms: a 30 ms operation meets one in a third of the cases, a 0.5 ms one
    # in 0.56 % (< 1 %: its p99 is untouched)
    starts = np.arange(0.0, 100.0, 0.1)
    lengths = np.full(starts.size, 10.0)
    assert stall_model_p99_ms(starts, lengths, (0.0, 100.0), 30.0) == pytest.approx(40.0)
    assert stall_model_p99_ms(starts, lengths, (0.0, 100.0), 0.5) == pytest.approx(0.5)
    # twice as often (every 50 ms): a 45 ms operation always meets one and often two
    starts2 = np.arange(0.0, 100.0, 0.05)
    f2 = stall_model_p99_ms(starts2, np.full(starts2.size, 10.0), (0.0, 100.0), 45.0)
    assert f2 == pytest.approx(65.0)


def test_the_model_is_seeded():
    starts = np.sort(np.random.default_rng(1).uniform(0, 10, 50))
    lengths = np.random.default_rng(2).uniform(2, 40, 50)
    a = stall_model_p99_ms(starts, lengths, (0.0, 10.0), 30.0, seed=3)
    assert a == stall_model_p99_ms(starts, lengths, (0.0, 10.0), 30.0, seed=3)
    assert a > 30.0
    with pytest.raises(ValueError):
        stall_model_p99_ms(starts, lengths, (0.0, 10.0), -1.0)


def test_common_stalls_are_the_time_every_cpu_was_stalled():
    a = _stalls([1.0, 2.0, 5.0], [10.0, 5.0, 3.0])  # [1.000, 1.010] [2.000, 2.005] [5.000, 5.003]
    b = _stalls([1.005, 3.0, 4.999], [20.0, 5.0, 2.0])  # [1.005, 1.025] ... [4.999, 5.001]
    s, ms = common_stalls([a, b])
    assert s == pytest.approx([1.005, 5.0])
    assert ms == pytest.approx([5.0, 1.0])
    alone_s, alone_ms = common_stalls([a])
    assert alone_s == pytest.approx([1.0, 2.0, 5.0]) and alone_ms == pytest.approx([10, 5, 3])


def test_summary_rates_and_shares():
    s = _stalls([1.0, 2.0], [100.0, 300.0], wall_s=20.0).summary()
    assert s["stalls"] == 2 and s["stalls_per_s"] == pytest.approx(0.1)
    assert s["stalled_fraction"] == pytest.approx(0.02)
    assert s["longest_stall_ms"] == pytest.approx(300.0)
    assert s["lateness_ms"]["max"] == pytest.approx(300.0)


class _FrozenHost:
    """A simulated clock for the sentinel: each sleep takes exactly its period, except the ones
    during which the simulated host stops the machine, which come back `stall_s` late. The last
    sleep tells the test that the scripted wake-ups are done."""

    def __init__(self, stalls: dict[int, float], wakeups: int):
        self.t, self.n, self.stalls, self.wakeups = 1.0, 0, stalls, wakeups
        self.done = threading.Event()

    def clock(self) -> float:
        return self.t

    def sleep(self, s: float) -> None:
        if self.n >= self.wakeups:
            self.done.set()
            time.sleep(0.001)  # scripted wake-ups over: let the test stop the thread
            return
        self.t += s + self.stalls.get(self.n, 0.0)
        self.n += 1


def test_the_sentinel_sees_each_stall_of_the_host_with_its_length_and_start():
    """A wake-up that comes back late by more than the threshold is one stall, of that length,
    starting when the wake-up was due; on-time wake-ups are none (simulated clock: exact)."""
    host = _FrozenHost({100: 0.150, 250: 0.0015, 400: 0.030}, wakeups=500)
    sen = Sentinel(period_s=0.002, fifo_priority=None, clock=host.clock, sleep=host.sleep).start()
    assert host.done.wait(30)
    seen = sen.stop()
    assert seen.policy == "SCHED_OTHER"
    assert seen.lateness_ms.size >= 500
    assert seen.n_stalls == 2  # the 1.5 ms one is under the 2 ms threshold
    assert seen.lengths_ms == pytest.approx([150.0, 30.0])
    due = [1.0 + 0.002 * (k + 1) for k in (100, 400)]
    due[1] += 0.150 + 0.0015  # the wake-ups before it came back late
    assert seen.starts_s == pytest.approx(due)


def test_the_sentinel_thread_records_its_wake_ups():
    """The real thread on the real clock: it runs, wakes up, and reports its policy."""
    sen = Sentinel(period_s=0.002, fifo_priority=None).start()
    deadline = time.monotonic() + 30
    while len(sen._late) < 20 and time.monotonic() < deadline:
        time.sleep(0.01)
    seen = sen.stop()
    assert seen.lateness_ms.size >= 20 and seen.policy == "SCHED_OTHER"
    assert seen.n_stalls == seen.starts_s.size == seen.lengths_ms.size


def test_bad_sentinel_settings_are_refused():
    with pytest.raises(ValueError):
        Sentinel(period_s=0.0)
    with pytest.raises(ValueError):
        Sentinel(threshold_ms=0.0)


def test_the_launcher_adds_the_host_section_and_keeps_the_rest(tmp_path):
    p = tmp_path / "summary.json"
    lat = {
        "link": {"p50": 0.4, "n": 300},
        "replan": {"p50": 30.0, "n": 90},
        "mapping": {"p50": 9.0},
    }
    p.write_text(json.dumps({"result": "completed", "steps": [1, 2], "latency_ms": lat}))
    # a 40 ms stall every 200 ms: a 30 ms replan meets one in 19 % of the cases, a link in 0.3 %
    starts = list(np.arange(0.1, 10.0, 0.2))
    cpu0 = _stalls(starts, [40.0] * len(starts))
    cpu1 = _stalls(starts + [5.55], [40.0] * len(starts) + [10.0])  # and one stall of its own
    add_host_stalls(p, [cpu0, cpu1])
    s = json.loads(p.read_text())
    assert s["result"] == "completed" and s["steps"] == [1, 2] and s["latency_ms"] == lat
    host = s["host"]
    assert [x["stalls"] for x in host["sentinels"]] == [len(starts), len(starts) + 1]
    assert host["stalls"] == len(starts)  # cpu1's own stall did not stop the whole machine
    assert host["stalled_fraction"] == pytest.approx(len(starts) * 0.040 / 10.0)
    assert host["stall_model_p99_ms"] == pytest.approx({"link": 0.4, "replan": 70.0})
    # a sentinel the guest could delay (SCHED_OTHER) sees more than the host: no model from it
    add_host_stalls(p, [cpu0, dataclasses.replace(cpu1, policy="SCHED_OTHER")])
    assert "stall_model_p99_ms" not in json.loads(p.read_text())["host"]
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    add_host_stalls(bad, [_stalls([], [])])  # an unreadable summary is left as it is
    assert bad.read_text() == "{not json"
    add_host_stalls(tmp_path / "missing.json", [_stalls([], [])])
    assert not (tmp_path / "missing.json").exists()


def test_bench_host_json(capsys):
    assert cli_main(["bench", "host", "--json", "-n", "200"]) == 0
    e = json.loads(capsys.readouterr().out)["host"]
    assert e["n"] >= 200 and 0 <= e["p50_ms"] <= e["p99_ms"] <= e["max_ms"]
    assert len(e["stalls_per_cpu"]) == len(e["cpus"]) >= 1
    if e["policy"] == ["SCHED_FIFO"]:  # root here
        assert set(e["stall_model_p99_ms"]) == {"0.5", "30"}
        assert all(math.isfinite(v) for v in e["stall_model_p99_ms"].values())
    else:
        assert e["stall_model_p99_ms"] == {}
