"""shared/cpu_usage.py: CPU seconds of this process and of a peer named by its pid and role."""

from __future__ import annotations

import subprocess
import sys
import threading

import pytest

from shared.cpu_usage import cpu_section, process_cpu_s, thread_cpu_s, thread_shares

SPIN = "import sys\nx = 0\nfor i in range(3_000_000): x += i\nprint('done', flush=True)\nsys.stdin.read()"


def test_a_peer_is_counted_only_under_its_role():
    p = subprocess.Popen(
        [sys.executable, "-c", SPIN, "vision"],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert p.stdout.readline().strip() == "done"  # it has spent CPU on its loop
        used = process_cpu_s(p.pid, "vision")
        assert used is not None and used > 0
        assert process_cpu_s(p.pid) >= used  # without a role: any pid
        assert process_cpu_s(p.pid, "camera") is None  # that pid is not a camera
    finally:
        p.communicate("")
    assert process_cpu_s(p.pid, "vision") is None  # gone
    assert process_cpu_s(0) is None and process_cpu_s(-4) is None


def test_this_process_counts_its_own_work():
    a = process_cpu_s()
    sum(i * i for i in range(2_000_000))
    assert process_cpu_s() > a


def test_cpu_section_divides_by_the_walls_time_and_skips_the_unmeasured():
    s = cpu_section(
        4.0,
        {"motion": 1.0, "vision": 10.0, "camera": None},
        {"motion": 2.0, "vision": 12.0, "camera": 3.0},
    )
    assert s["motion"] == {"cpu_s": 1.0, "core_share": 0.25}
    assert s["vision"] == {"cpu_s": 2.0, "core_share": 0.5}
    assert s["camera"] is None and s["measured"] == ["motion", "vision"]
    assert s["total_core_share"] == pytest.approx(0.75)
    # a pid whose counter went backwards (reused) is not a measurement
    s = cpu_section(4.0, {"motion": 5.0}, {"motion": 1.0})
    assert s["motion"] is None and s["total_core_share"] is None
    assert cpu_section(0.0, {"motion": 1.0}, {"motion": 2.0})["motion"] is None
    # a run stopped before it walked: 20 ms of CPU over 1 ms of walk is not 20 cores
    s = cpu_section(0.001, {"motion": 1.0}, {"motion": 1.02})
    assert s["motion"] is None and s["total_core_share"] is None


def test_a_thread_counts_its_own_work_and_an_unknown_one_is_none():
    go, done = threading.Event(), threading.Event()
    tid: list[int] = []

    def spin() -> None:
        tid.append(threading.get_native_id())
        go.wait()
        sum(i * i for i in range(3_000_000))
        done.set()
        go.clear()
        go.wait()  # parked until the test has read it

    t = threading.Thread(target=spin)
    t.start()
    while not tid:
        pass
    before = thread_cpu_s(tid[0])
    go.set()
    done.wait()
    after = thread_cpu_s(tid[0])
    assert before is not None and after > before
    go.set()
    t.join()
    assert thread_cpu_s(2**22 + 7) is None  # no such thread (above Linux's largest pid_max, 2**22)
    assert thread_cpu_s(None) is None
    assert thread_cpu_s(threading.get_native_id()) is not None  # this (main) thread


def test_thread_shares_name_only_the_threads():
    s = thread_shares(2.0, {"loop": 1.0, "log_writer": None}, {"loop": 2.0, "log_writer": None})
    assert s == {"loop": {"cpu_s": 1.0, "core_share": 0.5}, "log_writer": None}
