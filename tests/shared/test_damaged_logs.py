"""Damaged and truncated logs (issue 17): `stepstone analyze` and `stepstone replay` say what was lost
(`INCOMPLETE: ...`: chunks, messages where the file says how many, time ranges) and exit 1; a file
with nothing readable after the MCAP magic is an unreadable log (exit 2); `--plots` on a file is
bad input (exit 2). Logs are small real ones written by the recorder (`write_fake_walk`)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
from mcap.opcode import Opcode
from test_recorder import write_fake_walk

from deploy.cli import main as cli_main
from shared.log_reader import LogReader, recover_log
from shared.recorder import MCAP_MAGIC
from shared.run_logger import open_run_log

T0_NS = 1_700_000_000_000_000_000  # write_fake_walk's t0


def records(data: bytes) -> list[tuple[int, int, int]]:
    """(opcode, offset, body length) of the top-level records after the magic."""
    out, pos = [], len(MCAP_MAGIC)
    while pos + 9 <= len(data):
        op, n = data[pos], int.from_bytes(data[pos + 1 : pos + 9], "little")
        if pos + 9 + n > len(data):
            break
        out.append((op, pos, n))
        pos += 9 + n
    return out


def chunks(data: bytes) -> list[tuple[int, int]]:
    return [(pos, n) for op, pos, n in records(data) if op == Opcode.CHUNK]


def chunk_at_middle(data: bytes) -> tuple[int, int]:
    """The chunk record holding the file's middle byte, or the one nearest it (offset, body
    length). The middle byte itself can fall on a message index between chunks: the fake walk's
    sizes follow its clock stamps, so the damage is always placed by the chunks, never by offset."""
    mid = len(data) // 2
    found = chunks(data)
    assert found, "the log has no chunk"
    return min(
        found, key=lambda c: 0 if c[0] <= mid < c[0] + 9 + c[1] else abs(c[0] + c[1] // 2 - mid)
    )


def flipped(data: bytes, at: int) -> bytes:
    b = bytearray(data)
    b[at] ^= 0xFF
    return bytes(b)


@pytest.fixture(scope="module")
def good(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("damaged") / "walk.mcap"
    write_fake_walk(path, seed=5, duration_s=2.0)
    assert len(chunks(path.read_bytes())) >= 6
    return path


@pytest.fixture(scope="module")
def n_good(good: Path) -> int:
    r = LogReader(good).scan()
    assert r.complete and r.bad_chunks == 0 and not r.lost
    return r.message_count


@pytest.fixture()
def variants(good: Path, tmp_path: Path) -> dict[str, Path]:
    data = good.read_bytes()
    pos, n = chunk_at_middle(data)
    out = {
        "truncated": data[: pos + 9 + n // 2],  # cut in the middle of a chunk
        "flipped": flipped(data, pos + 9 + n // 2),  # in that chunk's body
        "junk": MCAP_MAGIC + bytes(np.random.default_rng(1).integers(0, 256, 4000, np.uint8)),
        "text_junk": MCAP_MAGIC + b"garbage, not a log" * 50,
        "magic_only": MCAP_MAGIC,
    }
    paths = {}
    for k, v in out.items():
        p = tmp_path / f"{k}.mcap"
        p.write_bytes(v)
        paths[k] = p
    return paths


def run_cli(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    capsys.readouterr()
    rc = cli_main(list(argv))
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def incomplete_line(text: str) -> str:
    lines = [ln for ln in text.splitlines() if "INCOMPLETE:" in ln]
    assert lines, text[-2000:]
    return lines[0]


# ------------------------------------------------------------------------------ the reader


def test_a_flipped_byte_loses_one_chunk_and_the_reader_says_which(
    good: Path, n_good: int, variants: dict[str, Path]
) -> None:
    r = LogReader(variants["flipped"]).scan()
    assert r.bad_chunks == 1 and len(r.lost) == 1
    (lost,) = r.lost
    assert lost.messages is not None and lost.messages > 0
    assert r.expected_messages == n_good
    assert r.message_count == n_good - lost.messages and r.lost_messages == lost.messages
    assert lost.start_ns is not None and T0_NS <= lost.start_ns <= lost.end_ns
    assert r.incomplete


def test_a_cut_log_says_where_it_was_cut(good: Path, variants: dict[str, Path]) -> None:
    r = LogReader(variants["truncated"]).scan()
    assert not r.complete and r.incomplete and r.lost
    tail = r.lost[-1]
    assert tail.start_ns is not None and tail.start_ns >= T0_NS  # the partly written chunk's
    assert r.expected_messages is None  # a cut file has no summary: how many is unknown


def test_a_damaged_record_length_does_not_hide_the_rest(good: Path, n_good: int, tmp_path) -> None:
    """A flipped byte in a chunk record's length: the summary's chunk index leads past it."""
    data = good.read_bytes()
    pos, _ = chunk_at_middle(data)
    p = tmp_path / "length.mcap"
    p.write_bytes(flipped(data, pos + 6))  # a high byte of the length: runs past the end
    r = LogReader(p).scan()
    assert r.incomplete and len(r.lost) == 1
    assert r.lost[0].messages is not None
    assert r.message_count == n_good - r.lost[0].messages > n_good // 2


def test_losing_the_first_chunk_keeps_the_later_channels(good: Path, n_good: int, tmp_path) -> None:
    """The first chunk holds the channel definitions: later messages are still read (the summary
    has the channels) and the loss is counted exactly."""
    data = good.read_bytes()
    pos, n = chunks(data)[0]
    p = tmp_path / "first.mcap"
    p.write_bytes(flipped(data, pos + 9 + n - 100))
    r = LogReader(p).scan()
    assert r.bad_chunks == 1 and len(r.lost) == 1
    assert r.message_count == n_good - r.lost[0].messages > n_good // 2
    assert r.lost_messages == r.lost[0].messages
    # recover_log keeps them too
    assert recover_log(p, tmp_path / "fixed.mcap") == r.message_count
    assert LogReader(tmp_path / "fixed.mcap").scan().message_count == r.message_count


# ------------------------------------------------------------------------ stepstone analyze


def test_analyze_a_good_log_exits_0_without_incomplete(
    good: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rc, out, err = run_cli(capsys, "analyze", str(good))
    assert rc == 0 and "INCOMPLETE" not in out + err


def test_analyze_a_flipped_byte_says_what_was_lost(
    good: Path, n_good: int, variants: dict[str, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    lost = LogReader(variants["flipped"]).scan().lost[0]
    rc, out, err = run_cli(capsys, "analyze", str(variants["flipped"]))
    assert rc == 1, out + err
    line = incomplete_line(out)
    assert "1 chunk" in line and f"{lost.messages} of {n_good} messages" in line, line
    t0, t1 = (lost.start_ns - T0_NS) / 1e9, (lost.end_ns - T0_NS) / 1e9
    assert f"t={t0:.3f}-{t1:.3f} s" in line, line
    # --json: the JSON on stdout stays JSON, the INCOMPLETE line goes to stderr
    rc, out, err = run_cli(capsys, "analyze", str(variants["flipped"]), "--json")
    assert rc == 1
    rep = json.loads(out)
    assert rep["bad_chunks"] == 1 and rep["incomplete"]["messages_lost"] == lost.messages
    assert rep["incomplete"]["lost"][0]["messages"] == lost.messages
    assert "INCOMPLETE:" in err


def test_analyze_a_truncated_log_exits_1(
    variants: dict[str, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    rc, out, err = run_cli(capsys, "analyze", str(variants["truncated"]))
    assert rc == 1, out + err
    line = incomplete_line(out)
    assert "cut off" in line and re.search(r"t=\d+\.\d{3}", line), line
    rc, out, err = run_cli(capsys, "analyze", str(variants["truncated"]), "--json")
    assert rc == 1 and json.loads(out)["complete"] is False and "INCOMPLETE:" in err


@pytest.mark.parametrize("kind", ["junk", "text_junk", "magic_only"])
def test_analyze_nothing_readable_after_the_magic_exits_2(
    kind: str, variants: dict[str, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    rc, out, err = run_cli(capsys, "analyze", str(variants[kind]))
    assert rc == 2 and "Traceback" not in err and "0 messages" not in out
    assert "stepstone analyze" in err and "nothing readable" in err


def test_analyze_plots_into_a_file_exits_2(
    good: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    f = tmp_path / "afile"
    f.write_text("x")
    for d in (f, f / "sub"):
        rc, out, err = run_cli(capsys, "analyze", str(good), "--plots", str(d))
        assert rc == 2 and "--plots" in err and "Traceback" not in err, err
        assert len(err.strip().splitlines()) == 1


# ------------------------------------------------------------------------- stepstone replay


def test_replay_a_good_log_exits_0_without_incomplete(
    good: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rc, out, err = run_cli(capsys, "replay", str(good))
    assert rc == 0 and "INCOMPLETE" not in out + err


@pytest.mark.parametrize("kind", ["truncated", "flipped"])
def test_replay_a_damaged_log_says_so_and_exits_1(
    kind: str, n_good: int, variants: dict[str, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    rc, out, err = run_cli(capsys, "replay", str(variants[kind]))
    assert rc == 1, out + err
    line = incomplete_line(out)
    if kind == "flipped":
        assert "1 chunk" in line and f"of {n_good} messages" in line, line
    else:
        assert "cut off" in line
    rc, out, err = run_cli(capsys, "replay", str(variants[kind]), "--json")
    assert rc == 1 and json.loads(out)["incomplete"] and "INCOMPLETE:" in err


@pytest.mark.parametrize("kind", ["junk", "text_junk", "magic_only"])
def test_replay_nothing_readable_after_the_magic_exits_2(
    kind: str, variants: dict[str, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    rc, _, err = run_cli(capsys, "replay", str(variants[kind]))
    assert rc == 2 and "Traceback" not in err and "nothing readable" in err


def test_replay_a_damaged_log_without_depth_frames(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """No depth frames: exit 2 as before, and the loss is still reported."""
    path = tmp_path / "nodepth.mcap"
    lg = open_run_log(path, t0_ns=T0_NS, depth_every=0)
    for k in range(3000):
        lg.log_latency("planning", float(k % 7), sim_time_s=k * 0.002)
    lg.close()
    data = path.read_bytes()
    cut = tmp_path / "nodepth_cut.mcap"
    cut.write_bytes(data[: len(data) * 2 // 3])
    rc, out, err = run_cli(capsys, "replay", str(cut))
    assert rc == 2 and "no /depth channel" in err and "INCOMPLETE:" in out + err
