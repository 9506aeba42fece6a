"""shared/recorder.py, the writer side, when the disk says no (issue 17): /dev/full fails every
write with ENOSPC, as a full disk does. The first failure is reported once, nothing more is tried,
and close() returns its stats instead of raising."""

from __future__ import annotations

import os
import threading

import pytest

from shared.run_logger import open_run_log

pytestmark = pytest.mark.skipif(not os.path.exists("/dev/full"), reason="no /dev/full")


def test_a_full_disk_is_reported_once_and_close_does_not_raise() -> None:
    seen: list[str] = []
    reported = threading.Event()

    def on_error(why: str) -> None:
        seen.append(why)
        reported.set()

    logger = open_run_log("/dev/full", on_write_error=on_error, flush_interval_s=0.01)
    logger.log_config({"motion": {"x": 1}})
    for k in range(2000):  # enough for a chunk and several flushes
        logger.log_tick(k * 0.002, 2.0, 0.3, 1.7, False, k)
        if k % 200 == 0 and reported.wait(0.05):
            break
    assert reported.wait(10), logger.stats()
    for k in range(100):  # after the failure: dropped, not written, not reported again
        assert not logger.log_tick(5 + k * 0.002, 2.0, 0.3, 1.7, False, k)
    st = logger.close()  # must not raise
    assert len(seen) == 1 and "No space left on device" in seen[0], seen
    assert st["write_error"] == seen[0] and st["complete"] is False
    assert st["dropped"] >= 100
    assert logger.close()["write_error"] == seen[0]  # a second close is harmless too


def test_a_healthy_log_says_it_is_complete(tmp_path) -> None:
    logger = open_run_log(tmp_path / "ok.mcap", on_write_error=lambda why: pytest.fail(why))
    logger.log_tick(0.0, 2.0, 0.3, 1.7, False, 0)
    st = logger.close()
    assert st["write_error"] is None and st["complete"] is True
