"""MCAP flight recorder: one chunked, compressed log per run that Foxglove opens natively.

`Recorder` owns the file. `record()` is what a real-time thread calls: it appends a small tuple to a
bounded in-memory queue and returns (O(1), never blocks, never raises; a full queue counts a drop).
A background thread turns queued items into JSON, writes them as MCAP messages, and every
`flush_interval_s` finishes the chunk in progress and flushes it to the operating system.
`close()` drains the queue and writes the summary section (statistics, chunk and message indexes).

`RunLogger` is the typed facade the processes call, one method per channel (see `CHANNELS`);
`read_log` / `LogReader` read a log back, also one whose writer was killed.

Crash safety (how a SIGKILLed run's log is read back)
-----------------------------------------------------
The data section of an MCAP file is a sequence of self-delimiting records (opcode, length, body);
the summary and footer come only at `close()`. The recorder writes small chunks (64 KiB) and
flushes the chunk in progress every `flush_interval_s` (0.1 s), so a killed writer leaves a file
whose data section is complete up to the last flushed chunk, followed perhaps by a partly written
record, and no footer. `read_log(path)` walks the records from the start (like mcap's non-seeking
`StreamReader`, without needing the summary), decodes every complete chunk (checking its CRC),
and stops quietly at the first record that runs past the end of the file. What is lost is what had
not been flushed: at most the last `flush_interval_s` of messages plus whatever was still queued.
`recover_log(src, dst)` rewrites the recovered messages into a finished, indexed file for tools that
need the index (the Go `mcap recover` CLI does the same job).

Rotation (long runs)
--------------------
With `max_file_bytes` and/or `max_file_s` the recorder closes the current file (summary section and
footer: a finished, indexed MCAP) when it reaches that size or age, and goes on in the next part:
`run.mcap`, `run.0001.mcap`, `run.0002.mcap`, ... Every part is self-contained: the header, every
schema and channel, the metadata records and the newest message of each *latched* channel
(`/config`, and the course, planned and landed entities of `/scene`) are written again at its
start, with their original log times and sequence numbers. `max_files` bounds the disk use: beyond
it the oldest part after the first is deleted (the first keeps the run's start; the newest hold its
end). `read_log(path)` / `LogReader(path)` on the first file read the whole set, in order (parts
of the same run are recognised by the `run_id` in their metadata); latched copies are skipped when
the part they repeat was read, so each message comes once. A part file given alone reads alone.
"""

from __future__ import annotations

import atexit
import base64
import collections
import dataclasses
import io
import json
import math
import os
import re
import secrets
import threading
import time
import zlib
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import (
    Channel,
    Chunk,
    ChunkIndex,
    Header,
    Message,
    MessageIndex,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
)
from mcap.stream_reader import MAGIC_SIZE, breakup_chunk
from mcap.writer import CompressionType, Writer

from robot import SOLE_LENGTH_M, SOLE_WIDTH_M
from robot.side import LEFT
from shared import foxglove as fg
from shared.stats import summarize_ms

MCAP_MAGIC = b"\x89MCAP0\r\n"
PROFILE = ""  # no ROS profile: JSON messages with JSON-schema schemas
LIBRARY = "stepstone-recorder"


class LogError(Exception):
    """A log cannot be read at all (missing, not MCAP, empty); the message says why."""


def available_compression() -> str:
    """The best chunk compression this environment can write: "zstd", "lz4" or "none"."""
    try:
        import zstandard  # noqa: F401

        return "zstd"
    except ImportError:
        pass
    try:
        import lz4.frame  # noqa: F401

        return "lz4"
    except ImportError:
        return "none"


_COMPRESSION = {
    "zstd": CompressionType.ZSTD,
    "lz4": CompressionType.LZ4,
    "none": CompressionType.NONE,
}


def _json_default(o: Any) -> Any:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, bytes | bytearray | memoryview):
        return base64.b64encode(bytes(o)).decode("ascii")
    if dataclasses.is_dataclass(o) and not isinstance(o, type):
        return dataclasses.asdict(o)
    if isinstance(o, set | frozenset):
        return sorted(o)
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"{type(o).__name__} is not JSON serialisable")


def json_safe(o: Any) -> Any:
    """Copy of a JSON-able value with NaN/inf replaced by None (JSON has no NaN)."""
    if isinstance(o, float):
        return o if math.isfinite(o) else None
    if isinstance(o, dict):
        return {k: json_safe(v) for k, v in o.items()}
    if isinstance(o, list | tuple):
        return [json_safe(v) for v in o]
    if isinstance(o, np.ndarray):
        return json_safe(o.tolist())
    if isinstance(o, np.generic):
        return json_safe(o.item())
    if dataclasses.is_dataclass(o) and not isinstance(o, type):
        return json_safe(dataclasses.asdict(o))
    return o


def encode_json(obj: Any) -> bytes:
    """Compact UTF-8 JSON; numpy values become numbers/lists, NaN and inf become null."""
    try:
        return json.dumps(
            obj, separators=(",", ":"), default=_json_default, allow_nan=False
        ).encode()
    except ValueError:  # a NaN or inf somewhere: take the slow path
        return json.dumps(
            json_safe(obj), separators=(",", ":"), default=_json_default, allow_nan=False
        ).encode()


@dataclasses.dataclass
class _Chan:
    id: int
    topic: str
    schema_name: str
    to_dict: Callable[[Any], Any] | None
    encoding: str
    count: int = 0
    metadata: dict[str, str] = dataclasses.field(default_factory=dict)
    latch: Callable[[Any], str | None] | None = None  # payload -> latch key (None: not latched)


PART_RE = re.compile(r"^(?P<stem>.+)\.(?P<k>\d{4,})\.mcap$")


def part_path(first: str | Path, k: int) -> Path:
    """Path of part `k` of a rotated log whose first file is `first` (k = 0: `first` itself)."""
    first = Path(first)
    return first if k == 0 else first.with_name(f"{first.stem}.{k:04d}{first.suffix or '.mcap'}")


def _part_meta(path: Path) -> dict[str, str]:
    """The "stepstone" metadata record near the start of an MCAP file ({} if none or unreadable)."""
    try:
        with open(path, "rb") as f:
            if f.read(MAGIC_SIZE) != MCAP_MAGIC:
                return {}
            for _ in range(8):  # header, then the metadata records written at start
                head = f.read(9)
                if len(head) < 9:
                    return {}
                opcode, length = head[0], int.from_bytes(head[1:9], "little")
                if length > 1 << 20:
                    return {}
                body = f.read(length)
                if opcode == Opcode.METADATA:
                    md = Metadata.read(ReadDataStream(io.BytesIO(body)))
                    if md.name == "stepstone":
                        return dict(md.metadata)
    except (OSError, ValueError, EOFError):
        return {}
    return {}


def log_parts(path: str | Path) -> list[Path]:
    """The files of the log whose first file is `path`: [path, part 1, part 2, ...] in order, the
    parts that still exist and carry the same `run_id`; [path] for an unrotated log or a part."""
    path = Path(path)
    if PART_RE.match(path.name) or not path.is_file():
        return [path]
    run_id = _part_meta(path).get("run_id")
    if not run_id:
        return [path]
    found = []
    for p in path.parent.glob(f"{path.stem}.*{path.suffix or '.mcap'}"):
        m = PART_RE.match(p.name)
        if m and m["stem"] == path.stem and _part_meta(p).get("run_id") == run_id:
            found.append((int(m["k"]), p))
    return [path, *(p for _, p in sorted(found))]


class Recorder:
    """One MCAP file, written on a background thread fed by a bounded queue.

    `chunk_size` [bytes] bounds a chunk; `flush_interval_s` [s] bounds how long a message can sit in
    an unflushed chunk (the crash-safety window); `queue_size` [items] bounds memory (beyond it
    `record` drops and counts). `compression` is "zstd", "lz4", "none" or "auto" (the best
    available).
    GIL etiquette: the writer thread holds the GIL for at most about `max_hold_s` [s] of writing,
    then sleeps `yield_s` [s], so a real-time thread waiting for the GIL gets it within that time.
    Idle, it looks for messages every `poll_s` [s] (sooner when a flush is due): every wake-up
    costs CPU, and a message waits at most `poll_s + flush_interval_s` before it is on disk.
    Rotation (module doc): `max_file_bytes` [bytes] and/or `max_file_s` [s, wall] per file,
    `max_files` files kept at most (None: no bound); `files` lists the parts on disk.
    Write errors (a full disk, an I/O error): the first one is kept in `write_error` and passed to
    `on_write_error` (called once, from the writer thread; it must not block); from then on
    nothing more is written (the file's tail is broken: later messages are dropped and counted)
    and `close()` still returns its stats instead of raising. `complete` in the stats says
    whether the file was finished without one.
    """

    def __init__(
        self,
        path: str | Path,
        *,
        chunk_size: int = 64 * 1024,
        compression: str = "auto",
        flush_interval_s: float = 0.1,
        queue_size: int = 200_000,
        profile: str = PROFILE,
        metadata: Mapping[str, str] | None = None,
        max_hold_s: float = 5e-5,
        yield_s: float = 1e-4,
        poll_s: float = 0.05,
        max_file_bytes: int | None = None,
        max_file_s: float | None = None,
        max_files: int | None = None,
        on_write_error: Callable[[str], None] | None = None,
    ) -> None:
        self.write_error: str | None = None  # the first write error; nothing is written after it
        self._on_write_error = on_write_error
        comp = available_compression() if compression == "auto" else compression
        if comp not in _COMPRESSION:
            raise ValueError(f"compression must be zstd, lz4, none or auto, got {compression!r}")
        if max_file_bytes is not None and max_file_bytes <= 0:
            raise ValueError(f"max_file_bytes must be > 0, got {max_file_bytes}")
        if max_file_s is not None and not max_file_s > 0:
            raise ValueError(f"max_file_s must be > 0, got {max_file_s}")
        if max_files is not None and max_files < 2:
            raise ValueError(
                f"max_files must be >= 2 (the first part and the newest), got {max_files}"
            )
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.compression = comp
        self.max_file_bytes, self.max_file_s, self.max_files = max_file_bytes, max_file_s, max_files
        self._chunk_size, self._profile = chunk_size, profile
        self.run_id = secrets.token_hex(8)
        self._meta_base = {
            "started_unix_ns": str(time.time_ns()),
            "run_id": self.run_id,
            **{str(k): str(v) for k, v in (metadata or {}).items()},
        }
        self._meta_records: list[tuple[str, dict[str, str]]] = []  # repeated in every part
        self._file_schema: dict[str, int] = {}  # schema name -> id in the current file
        self._file_cid: dict[int, int] = {}  # channel id (first file's) -> id in the current file
        self._latched: dict[tuple[int, str], tuple[int, bytes, int]] = {}
        self.part = 0
        self.files: list[Path] = []  # parts on disk, in order
        self.parts_deleted = 0
        self._open_part(self.path)
        self._lock = threading.Lock()  # guards the mcap Writer (not thread-safe)
        self._q: collections.deque = collections.deque()
        self._cap = int(queue_size)
        self._flush_interval_s = float(flush_interval_s)
        self._max_hold_s, self._yield_s, self._poll_s = (
            float(max_hold_s),
            float(yield_s),
            float(poll_s),
        )
        self._topics: dict[str, int] = {}
        self._chans: dict[int, _Chan] = {}
        self._schemas: dict[str, int] = {}
        self._closing = False
        self._closed = False
        self.dropped = 0  # record() calls refused because the queue was full or the file closed
        self.unknown = 0  # record() calls for a topic without a channel
        self.errors = 0  # items the writer thread could not encode or write
        self.written = 0  # messages written to the file
        self.flushes = 0
        self.last_error = ""
        self._holds_ms = np.zeros(4096)  # ring of the writer's last busy stretches [ms]
        self._n_holds = 0
        self._thread = threading.Thread(target=self._run, name="mcap-recorder", daemon=True)
        self._thread.start()
        atexit.register(self.close)  # a normal interpreter exit still finishes the file

    # -- set-up (not real-time) -----------------------------------------------------------------

    def add_channel(
        self,
        topic: str,
        schema_name: str,
        schema: Mapping[str, Any] | None,
        *,
        to_dict: Callable[[Any], Any] | None = None,
        message_encoding: str = "json",
        metadata: Mapping[str, str] | None = None,
        latch: Callable[[Any], str | None] | None = None,
    ) -> int:
        """Register `topic` with a JSON schema (or reuse it if already registered); its channel id.

        `to_dict`, if given, runs on the writer thread and turns the queued payload (e.g. a tuple
        captured cheaply on the real-time thread) into the JSON object to write. `latch`, if given,
        maps a written object to a key (or None): the newest message of each key is written again
        at the start of every rotated part.
        """
        if topic in self._topics:
            return self._topics[topic]
        with self._lock:
            if schema_name not in self._schemas:
                data = (
                    json.dumps(schema, separators=(",", ":")).encode()
                    if schema is not None
                    else b""
                )
                self._schemas[schema_name] = (
                    "jsonschema" if schema is not None else "",
                    data,
                )  # type: ignore[assignment]
            cid = len(self._chans) + 1
            self._chans[cid] = _Chan(
                cid, topic, schema_name, to_dict, message_encoding, 0, dict(metadata or {}), latch
            )
            self._register(self._chans[cid])
            self._topics[topic] = cid
        return cid

    def _register(self, ch: _Chan) -> None:
        """Schema (once per file) and channel `ch` in the current file (lock held)."""
        if ch.schema_name not in self._file_schema:
            enc, data = self._schemas[ch.schema_name]  # type: ignore[misc]
            self._file_schema[ch.schema_name] = self._writer.register_schema(
                ch.schema_name, enc, data
            )
        self._file_cid[ch.id] = self._writer.register_channel(
            ch.topic, ch.encoding, self._file_schema[ch.schema_name], ch.metadata
        )

    def _open_part(self, path: Path) -> None:
        """Start the MCAP file `path` as the current part: header, metadata, schemas, channels,
        latched messages (lock held, or in __init__)."""
        self._file = open(path, "wb")  # noqa: SIM115 - closed in close() / _rotate()
        self._writer = Writer(
            self._file, chunk_size=self._chunk_size, compression=_COMPRESSION[self.compression]
        )
        self._writer.start(profile=self._profile, library=LIBRARY)
        self._writer.add_metadata(
            "stepstone", {**self._meta_base, "part": str(self.part), "first_file": self.path.name}
        )
        for name, data in self._meta_records:
            self._writer.add_metadata(name, data)
        self._file_schema, self._file_cid = {}, {}
        for ch in getattr(self, "_chans", {}).values():
            self._register(ch)
        for (cid, _key), (t, data, seq) in self._latched.items():
            self._writer.add_message(self._file_cid[cid], t, data, t, seq)
        self.files.append(path)
        self._part_started = time.monotonic()

    def _rotate(self) -> None:
        """Finish the current part and open the next; delete old parts beyond `max_files`
        (lock held, writer thread)."""
        self._writer.finish()
        self._file.close()
        self.part += 1
        self._open_part(part_path(self.path, self.part))
        while self.max_files is not None and len(self.files) > self.max_files:
            old = self.files.pop(1)  # the oldest after the first
            try:
                old.unlink()
            except OSError as e:
                self.errors += 1
                self.last_error = f"rotate: cannot delete {old}: {e}"
            self.parts_deleted += 1

    def _rotation_due(self) -> bool:
        if self.max_file_bytes is not None and self._file.tell() >= self.max_file_bytes:
            return True
        return (
            self.max_file_s is not None and time.monotonic() - self._part_started >= self.max_file_s
        )

    def bytes_on_disk(self) -> int:
        """Total size of the parts on disk [bytes]."""
        total = 0
        for p in self.files:
            try:
                total += p.stat().st_size
            except OSError:
                pass
        return total

    def add_metadata(self, name: str, data: Mapping[str, Any]) -> None:
        """Write an MCAP metadata record (string key/values) now (and again at the start of every
        rotated part); not for the real-time thread."""
        rec = {str(k): str(v) for k, v in data.items()}
        with self._lock:
            self._meta_records.append((name, rec))
            if self.write_error is None:
                try:
                    self._writer.add_metadata(name, rec)
                except OSError as e:
                    self._write_failed("metadata", e)

    def channel_id(self, topic: str) -> int | None:
        return self._topics.get(topic)

    # -- real-time side -------------------------------------------------------------------------

    def record(self, topic: str, log_time_ns: int, payload: Any) -> bool:
        """Queue one message for `topic` (O(1); never blocks or raises). False if it was dropped."""
        try:
            cid = self._topics.get(topic)
        except TypeError:  # an unhashable "topic"
            cid = None
        if cid is None:
            self.unknown += 1
            return False
        return self.record_id(cid, log_time_ns, payload)

    def record_id(self, channel_id: int, log_time_ns: int, payload: Any) -> bool:
        """`record` by channel id (skips the topic lookup)."""
        q = self._q
        if len(q) >= self._cap or self._closing or self.write_error is not None:
            self.dropped += 1
            return False
        q.append((channel_id, log_time_ns, payload))
        return True

    # -- writer thread --------------------------------------------------------------------------

    def _write_failed(self, where: str, e: BaseException) -> None:
        """An I/O error: counted; the first one is kept and reported (`on_write_error`), and nothing
        is written after it (lock held)."""
        self.errors += 1
        self.last_error = f"{where}: {type(e).__name__}: {e}"
        if self.write_error is not None:
            return
        part = self.files[-1] if self.files else self.path
        self.write_error = f"{type(e).__name__}: {e} ({where}, {part.name})"
        if self._on_write_error is not None:
            try:
                self._on_write_error(self.write_error)
            except Exception:  # noqa: BLE001 - a reporting problem must not stop the writer
                pass

    def _write_one(self, item: tuple[int, int, Any]) -> None:
        if self.write_error is not None:
            self.dropped += 1
            return
        cid, t, payload = item
        try:
            ch = self._chans[cid]
            obj = ch.to_dict(payload) if ch.to_dict is not None else payload
            data = obj if isinstance(obj, bytes) else encode_json(obj)
            t = max(int(t), 0)
            self._writer.add_message(self._file_cid[cid], t, data, t, ch.count)
            if ch.latch is not None:
                key = ch.latch(obj)
                if key is not None:
                    self._latched[(cid, key)] = (t, data, ch.count)
            ch.count += 1
            self.written += 1
        except OSError as e:  # the file cannot be written (a full disk): the log ends here
            self._write_failed("message", e)
        except Exception as e:  # noqa: BLE001 - one bad payload must not stop the log
            self.errors += 1
            self.last_error = f"{type(e).__name__}: {e}"

    def _flush(self) -> None:
        if self.write_error is not None:
            return
        try:
            self._writer.flush()  # finishes the chunk in progress and flushes the file object
            self.flushes += 1
            if self._rotation_due():
                self._rotate()
        except OSError as e:
            self._write_failed("flush", e)
        except Exception as e:  # noqa: BLE001
            self.errors += 1
            self.last_error = f"flush: {type(e).__name__}: {e}"

    def _busy(self, t_start: float) -> None:
        self._holds_ms[self._n_holds % self._holds_ms.size] = (time.perf_counter() - t_start) * 1e3
        self._n_holds += 1

    def _run(self) -> None:
        """Writer loop: short busy stretches (a batch of messages, or a flush), each followed by
        a sleep that releases the GIL."""
        q, pop = self._q, self._q.popleft
        next_flush = time.monotonic() + self._flush_interval_s
        dirty = False
        while True:
            if time.monotonic() >= next_flush:
                if dirty:
                    t0 = time.perf_counter()
                    with self._lock:
                        self._flush()
                    self._busy(t0)
                    dirty = False
                    time.sleep(self._yield_s)
                next_flush = time.monotonic() + self._flush_interval_s
            if q:
                t0 = time.perf_counter()
                with self._lock:
                    until = time.monotonic() + self._max_hold_s
                    while q:
                        self._write_one(pop())
                        if time.monotonic() >= until:
                            break
                self._busy(t0)
                dirty = True
                time.sleep(self._yield_s)  # hand the GIL to a waiting real-time thread
            elif self._closing:
                return
            else:  # idle: until the next poll, or the flush due sooner
                wait = self._poll_s
                if dirty:
                    wait = min(wait, max(next_flush - time.monotonic(), 0.0))
                time.sleep(wait)

    # -- shutdown -------------------------------------------------------------------------------

    def writer_busy_ms(self) -> dict[str, float | int]:
        """p50/p99/max of the writer thread's last (up to 4096) busy stretches [ms]: how long a
        real-time thread could have waited for the GIL because of the recorder (an upper bound)."""
        return summarize_ms(self._holds_ms[: min(self._n_holds, self._holds_ms.size)])

    def stats(self) -> dict[str, Any]:
        return {
            "written": self.written,
            "dropped": self.dropped,
            "unknown_topic": self.unknown,
            "errors": self.errors,
            "queued": len(self._q),
            "flushes": self.flushes,
            "last_error": self.last_error,
            "compression": self.compression,
            "per_topic": {c.topic: c.count for c in self._chans.values()},
            "files": [str(p) for p in self.files],
            "parts_written": self.part + 1,
            "parts_deleted": self.parts_deleted,
            "bytes_on_disk": self.bytes_on_disk(),
            "write_error": self.write_error,
            "complete": self.write_error is None,
        }

    def close(self) -> dict[str, Any]:
        """Drain the queue, write the summary section and close the file; the final stats. Never
        raises for a write error (a full disk): the stats' `write_error` says what happened."""
        if self._closed:
            return self.stats()
        self._closing = True
        self._thread.join()
        self.dropped += len(self._q)  # appended by a racing producer after the final drain
        self._q.clear()
        with self._lock:
            st = self.stats()
            if self.write_error is None:
                try:
                    self._writer.add_metadata(
                        "recorder",
                        {k: str(v) for k, v in st.items() if k not in ("per_topic", "files")},
                    )
                    self._writer.finish()
                except OSError as e:
                    self._write_failed("close", e)
            try:
                self._file.close()  # after a failed write: closes the descriptor, then raises
            except OSError as e:
                self._write_failed("close", e)
            st.update(
                errors=self.errors,
                last_error=self.last_error,
                write_error=self.write_error,
                complete=self.write_error is None,
                dropped=self.dropped,
                bytes_on_disk=self.bytes_on_disk(),
            )
        self._closed = True
        atexit.unregister(self.close)
        return st

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# ---------------------------------------------------------------------------------------------
# Reading (also truncated files)


class LogMessage(NamedTuple):
    topic: str
    log_time_ns: int
    data: Any  # the decoded JSON object for "json" channels, else the raw bytes
    schema_name: str
    sequence: int


@dataclasses.dataclass
class LostData:
    """A stretch of a log file that could not be read (`LogReader.lost`)."""

    part: Path  # the file
    what: str  # "chunk": one chunk skipped; "tail": unreadable from `offset` to the end of the file
    reason: str  # e.g. "bad CRC", "cut off" (a record runs past the end of the file)
    offset: int  # [byte] where it starts in the file
    length: int  # [bytes]
    start_ns: int | None = None  # log times of the first / last message it held, where known
    end_ns: int | None = None
    messages: int | None = None  # messages it held, where the file says (message indexes)

    def to_json(self) -> dict[str, Any]:
        return {**dataclasses.asdict(self), "part": str(self.part)}


@dataclasses.dataclass
class _Summary:
    """What a part's summary section (found from its footer) says."""

    statistics: Statistics | None
    chunk_indexes: list[ChunkIndex]
    metadata_indexes: list[MetadataIndex]
    schemas: dict[int, Schema]
    channels: dict[int, Channel]
    start: int  # [byte] offset of the summary section


_FOOTER_RECORD = 9 + 20  # opcode, length, summary_start, summary_offset_start, summary_crc


def _read_summary(f: io.BufferedReader, size: int) -> tuple[_Summary | None, LostData | None]:
    """The summary section of a finished MCAP file (None: no footer or no summary), and a
    `LostData` when the footer points at a summary that is damaged (bad CRC, unparsable)."""
    footer_pos = size - MAGIC_SIZE - _FOOTER_RECORD
    if footer_pos < 2 * MAGIC_SIZE:
        return None, None
    f.seek(footer_pos)
    tail = f.read(_FOOTER_RECORD + MAGIC_SIZE)
    if (
        tail[-MAGIC_SIZE:] != MCAP_MAGIC
        or tail[0] != Opcode.FOOTER
        or int.from_bytes(tail[1:9], "little") != 20
    ):
        return None, None
    start = int.from_bytes(tail[9:17], "little")
    crc = int.from_bytes(tail[25:29], "little")
    if start == 0:
        return None, None
    damaged = LostData(Path(getattr(f, "name", "")), "summary", "", start, footer_pos - start)
    if not MAGIC_SIZE < start <= footer_pos:
        damaged.reason, damaged.offset, damaged.length = "bad summary offset in the footer", 0, 0
        return None, damaged
    f.seek(start)
    body = f.read(footer_pos - start)
    if crc and zlib.crc32(body + tail[:25]) != crc:
        damaged.reason = "bad CRC"
        return None, damaged
    out = _Summary(None, [], [], {}, {}, start)
    pos = 0
    try:
        while pos + 9 <= len(body):
            opcode, length = body[pos], int.from_bytes(body[pos + 1 : pos + 9], "little")
            stream = ReadDataStream(io.BytesIO(body[pos + 9 : pos + 9 + length]))
            pos += 9 + length
            if opcode == Opcode.STATISTICS:
                out.statistics = Statistics.read(stream)
            elif opcode == Opcode.CHUNK_INDEX:
                out.chunk_indexes.append(ChunkIndex.read(stream))
            elif opcode == Opcode.METADATA_INDEX:
                out.metadata_indexes.append(MetadataIndex.read(stream))
            elif opcode == Opcode.SCHEMA:
                sc = Schema.read(stream)
                out.schemas.setdefault(sc.id, sc)
            elif opcode == Opcode.CHANNEL:
                ch = Channel.read(stream)
                out.channels.setdefault(ch.id, ch)
    except Exception:  # noqa: BLE001 - a summary that does not parse is no summary
        damaged.reason = "unparsable"
        return None, damaged
    return out, None


def _indexed_messages(f: io.BufferedReader, size: int, ci: ChunkIndex) -> int | None:
    """How many messages the chunk of `ci` held, from its message index records (None: unknown)."""
    n = 0
    for off in ci.message_index_offsets.values():
        if not MAGIC_SIZE <= off <= size - 15:
            return None
        f.seek(off)
        head = f.read(15)  # opcode, length, channel id (2), records length (4)
        if head[0] != Opcode.MESSAGE_INDEX:
            return None
        length, rec_len = int.from_bytes(head[1:9], "little"), int.from_bytes(head[11:15], "little")
        if rec_len % 16 or rec_len + 6 != length:
            return None
        n += rec_len // 16
    return n


def _chunk_times(body: bytes) -> tuple[int | None, int | None]:
    """Log times of a chunk record's first and last message from its (possibly partial) body."""
    if len(body) < 16:
        return None, None
    return int.from_bytes(body[0:8], "little"), int.from_bytes(body[8:16], "little")


def _bad_chunk_reason(e: Exception) -> str:
    return (
        "bad CRC"
        if "crc" in type(e).__name__.lower() or "crc" in str(e).lower()
        else (f"undecodable ({type(e).__name__})")
    )


@dataclasses.dataclass
class ChannelInfo:
    id: int
    topic: str
    message_encoding: str
    schema_name: str
    schema_encoding: str
    schema: Any  # the parsed JSON schema (None when the channel has none)
    count: int = 0


class LogReader:
    """Sequential reader of an MCAP log that needs neither the summary nor the footer.

    `path` is one file, the first file of a rotated set (every part of the set is read, in order:
    `log_parts`), or a list of files read as one log. After (or during) `messages()`: `channels`
    (by id, one per topic), `metadata` (name -> dict; the first occurrence), `complete` (every
    part's footer was reached), `truncated_bytes` (bytes after the last complete record, summed),
    `bad_chunks` (chunks skipped for a bad CRC or undecodable data), `parts` (the files) and
    `skipped_latched` (latched copies skipped because their original was read).

    What was lost: `lost` (`LostData`: each skipped chunk, and the cut-off or unreadable tail of a
    file, with its log-time range and message count where the file says), `expected_messages`
    (what the files' summary statistics count, None if a file has no summary), `lost_messages`
    (expected minus read, None when unknown), `orphan_messages` (messages whose channel
    definition was lost); `incomplete` (anything lost or a footer missing) and `incomplete_line()`
    say it in one line. A finished file whose data section is damaged is read on past the damage
    with its summary's chunk index. `unreadable()` says why a log with nothing readable after the
    magic (junk, or cut inside its header) is no usable log (tools refuse it).
    """

    def __init__(self, path: str | Path | Sequence[str | Path]) -> None:
        if isinstance(path, str | Path):
            self.path = Path(path)
            self._check(self.path)
            self.parts = log_parts(self.path)
        else:
            self.parts = [Path(p) for p in path]
            if not self.parts:
                raise LogError("no log files given")
            self.path = self.parts[0]
        for p in self.parts:
            self._check(p)
        self.channels: dict[int, ChannelInfo] = {}
        self.schemas: dict[int, Schema] = {}
        self.metadata: dict[str, dict[str, str]] = {}
        self.header: Header | None = None
        self.complete = False
        self.truncated_bytes = 0
        self.bad_chunks = 0
        self.message_count = 0
        self.skipped_latched = 0
        self._by_topic: dict[str, ChannelInfo] = {}
        self._truncated = 0
        self._part_complete = False
        self.lost: list[LostData] = []
        self.expected_messages: int | None = None
        self.lost_messages: int | None = None
        self.orphan_messages = 0
        self._summary: _Summary | None = None
        self._part_lost: list[LostData] = []
        self._part_messages = 0  # message records decoded in the current part (latched copies too)
        self._part_data_whole = False  # the current part's data section was read to its end
        self._part_records = 0  # records decoded in the current part
        self.first_part_records: int | None = None  # records read in the first file (after a read)

    @staticmethod
    def _check(path: Path) -> None:
        if not path.exists():
            raise LogError(f"{path}: no such file")
        if not path.is_file():
            raise LogError(f"{path}: not a file")
        with open(path, "rb") as f:
            magic = f.read(MAGIC_SIZE)
        if len(magic) < MAGIC_SIZE:
            raise LogError(f"{path}: empty or too short to be an MCAP file ({len(magic)} bytes)")
        if magic != MCAP_MAGIC:
            raise LogError(f"{path}: not an MCAP file (bad magic)")

    def _chunk_records(
        self, body: bytes, pos: int, part: Path, ok: set[int]
    ) -> tuple[list[Any], LostData | None]:
        """The records of the chunk record at `pos` (body `body`), or a `LostData` for it."""
        start_ns, end_ns = _chunk_times(body)
        try:
            chunk = Chunk.read(ReadDataStream(io.BytesIO(body)))
            recs = breakup_chunk(chunk, validate_crc=True)
        except Exception as e:  # noqa: BLE001 - bad CRC / undecodable: skip this chunk
            self.bad_chunks += 1
            return [], LostData(
                part, "chunk", _bad_chunk_reason(e), pos, 9 + len(body), start_ns, end_ns
            )
        ok.add(pos)
        self._part_records += 1
        return recs, None

    def _records(self, f: io.BufferedReader, size: int, part: Path | None = None) -> Iterator[Any]:
        """The records of one file, in file order; what could not be read goes to `_part_lost`.

        Walks the records from the magic on. A chunk that does not decode (bad CRC, bad data) is
        skipped (the message index records after it count its messages). Reading stops at a
        record that runs past the end of the file (cut off) or does not parse; in a finished file
        (a valid footer and summary section) the summary's chunk and metadata indexes then lead to
        the records after the damage, and say which chunks were lost, when, with how many
        messages."""
        part = self.path if part is None else part
        summary, summary_damage = _read_summary(f, size)
        self._summary = summary
        pos = MAGIC_SIZE
        f.seek(pos)
        self._part_complete = False
        self._truncated = 0
        self._part_lost = lost = []
        self._part_messages = 0
        self._part_data_whole = False
        self._part_records = 0
        ok: set[int] = set()  # offsets of the chunks decoded
        reasons: dict[int, str] = {}  # offset -> why a chunk was skipped
        pending: LostData | None = None  # a lost chunk whose message indexes follow it
        stop: tuple[int, str, int | None] | None = None  # where reading stopped, why, the opcode
        data_end = False
        while pos + 9 <= size:
            head = f.read(9)
            opcode, length = head[0], int.from_bytes(head[1:9], "little")
            if pos + 9 + length > size:
                stop = (pos, "cut off", opcode)
                break
            body = f.read(length)
            at, pos = pos, pos + 9 + length
            stream = ReadDataStream(io.BytesIO(body))
            if opcode != Opcode.MESSAGE_INDEX:
                pending = None
            try:
                if opcode == Opcode.CHUNK:
                    recs, bad = self._chunk_records(body, at, part, ok)
                    if bad is not None:
                        lost.append(bad)
                        reasons[at] = bad.reason
                        pending = bad
                    for rec in recs:
                        if isinstance(rec, Message):
                            self._part_messages += 1
                        yield rec
                elif opcode == Opcode.MESSAGE_INDEX:
                    if pending is not None:
                        mi = MessageIndex.read(stream)
                        pending.messages = (pending.messages or 0) + len(mi.records)
                elif opcode == Opcode.MESSAGE:
                    msg = Message.read(stream, length)
                    self._part_messages += 1
                    self._part_records += 1
                    yield msg
                elif opcode == Opcode.SCHEMA:
                    sc = Schema.read(stream)
                    self._part_records += 1
                    yield sc
                elif opcode == Opcode.CHANNEL:
                    ch = Channel.read(stream)
                    self._part_records += 1
                    yield ch
                elif opcode == Opcode.METADATA:
                    md = Metadata.read(stream)
                    self._part_records += 1
                    yield md
                elif opcode == Opcode.HEADER:
                    header = Header.read(stream)
                    self._part_records += 1
                    if self.header is None:
                        self.header = header
                elif opcode == Opcode.DATA_END:
                    data_end = True
                    self._part_records += 1
                elif opcode == Opcode.FOOTER:
                    self._part_complete = True
                    self._part_records += 1
                    break
            except Exception:  # noqa: BLE001 - a malformed record body: stop reading here
                stop = (at, "damaged record", opcode)
                break
        if not self._part_complete:
            self._truncated = max(size - pos, 0)
            if stop is None and pos < size:
                stop = (pos, "cut off", None)
        in_data = stop is not None and (summary is None or stop[0] < summary.start)
        if in_data and summary is not None:
            # a finished file damaged in its data section: its indexes lead past the damage
            yield from self._resume(f, size, part, summary, stop[0], ok)
            self._part_complete = True  # the footer is there (and valid): only the walk stopped
        if summary is not None:
            # the chunk index says exactly which chunks were not read, when and how many messages
            lost.clear()
            for ci in summary.chunk_indexes:
                at = ci.chunk_start_offset
                if at in ok:
                    continue
                lost.append(
                    LostData(
                        part,
                        "chunk",
                        reasons.get(at, "damaged record"),
                        at,
                        ci.chunk_length,
                        ci.message_start_time,
                        ci.message_end_time,
                        _indexed_messages(f, size, ci),
                    )
                )
            if in_data and stop is not None and not any(x.offset == stop[0] for x in lost):
                nxt = min((c for c in ok if c > stop[0]), default=summary.start)
                lost.append(
                    LostData(part, "gap", "damaged records skipped", stop[0], max(nxt - stop[0], 0))
                )
            lost.sort(key=lambda x: x.offset)
        elif in_data and stop is not None and not data_end:
            start_ns = end_ns = None
            if stop[2] == Opcode.CHUNK:  # a partly written chunk: its header says when
                f.seek(stop[0] + 9)
                start_ns, end_ns = _chunk_times(f.read(16))
            lost.append(LostData(part, "tail", stop[1], stop[0], size - stop[0], start_ns, end_ns))
        if stop is not None and (data_end or not in_data):
            lost.append(
                LostData(part, "summary", f"{stop[1]} at byte {stop[0]}", stop[0], size - stop[0])
            )
        elif summary_damage is not None and not any(x.what == "summary" for x in lost):
            summary_damage.part = part
            lost.append(summary_damage)
        self._part_data_whole = data_end and not any(x.what != "summary" for x in lost)

    def _resume(
        self,
        f: io.BufferedReader,
        size: int,
        part: Path,
        summary: _Summary,
        after: int,
        ok: set[int],
    ) -> Iterator[Any]:
        """The chunks and metadata records after byte `after`, found by the summary's indexes."""
        todo = [(ci.chunk_start_offset, ci.chunk_length, ci) for ci in summary.chunk_indexes]
        todo += [(mi.offset, mi.length, None) for mi in summary.metadata_indexes]
        for at, n, ci in sorted(todo, key=lambda x: x[0]):
            if at <= after or at in ok or at + n > size or n < 9:
                continue
            f.seek(at)
            head = f.read(9)
            length = int.from_bytes(head[1:9], "little")
            if 9 + length != n:
                continue
            body = f.read(length)
            if ci is not None and head[0] == Opcode.CHUNK:
                recs, _ = self._chunk_records(body, at, part, ok)
                for rec in recs:
                    if isinstance(rec, Message):
                        self._part_messages += 1
                    yield rec
            elif ci is None and head[0] == Opcode.METADATA:
                try:
                    md = Metadata.read(ReadDataStream(io.BytesIO(body)))
                except Exception:  # noqa: BLE001 - a damaged metadata record: skip it
                    continue
                self._part_records += 1
                yield md

    def _channel(self, rec: Channel, schemas: dict[int, Schema]) -> ChannelInfo:
        ci = self._by_topic.get(rec.topic)
        if ci is not None:
            return ci
        sc = schemas.get(rec.schema_id)
        parsed = None
        if sc is not None and sc.encoding == "jsonschema" and sc.data:
            try:
                parsed = json.loads(sc.data)
            except ValueError:
                parsed = None
        cid = rec.id
        while cid in self.channels:  # another topic had this id in an earlier part
            cid += 1 << 16
        ci = ChannelInfo(
            cid,
            rec.topic,
            rec.message_encoding,
            sc.name if sc else "",
            sc.encoding if sc else "",
            parsed,
        )
        self.channels[cid] = ci
        self._by_topic[rec.topic] = ci
        return ci

    def messages(
        self, topics: Iterable[str] | None = None, decode: bool = True
    ) -> Iterator[LogMessage]:
        """Messages in file order (the order they were written, part after part), optionally
        only some topics."""
        want = set(topics) if topics is not None else None
        last_seq: dict[str, int] = {}  # topic -> highest sequence read (latched copies repeat one)
        complete = True
        truncated = 0
        self.lost, self.orphan_messages = [], 0
        expected: int | None = 0
        read = 0
        whole = True
        for k, part in enumerate(self.parts):
            size = part.stat().st_size
            schemas: dict[int, Schema] = {}
            chans: dict[int, ChannelInfo] = {}
            with open(part, "rb") as f:
                for rec in self._records(f, size, part):
                    if isinstance(rec, Message):
                        ch = chans.get(rec.channel_id)
                        if ch is None:
                            ch = self._summary_channel(rec.channel_id, schemas)
                            if ch is None:
                                self.orphan_messages += 1
                                continue
                            chans[rec.channel_id] = ch
                        if k > 0 and rec.sequence <= last_seq.get(ch.topic, -1):
                            self.skipped_latched += 1
                            continue
                        last_seq[ch.topic] = max(rec.sequence, last_seq.get(ch.topic, -1))
                        ch.count += 1
                        self.message_count += 1
                        if want is not None and ch.topic not in want:
                            continue
                        data: Any = rec.data
                        if decode and ch.message_encoding == "json":
                            try:
                                data = json.loads(rec.data)
                            except ValueError:
                                data = rec.data
                        yield LogMessage(ch.topic, rec.log_time, data, ch.schema_name, rec.sequence)
                    elif isinstance(rec, Schema):
                        schemas.setdefault(rec.id, rec)
                        self.schemas.setdefault(rec.id, rec)
                    elif isinstance(rec, Channel) and rec.id not in chans:
                        chans[rec.id] = self._channel(rec, schemas)
                    elif isinstance(rec, Metadata):
                        self.metadata.setdefault(rec.name, dict(rec.metadata))
            complete = complete and self._part_complete
            truncated += self._truncated
            self.lost.extend(self._part_lost)
            read += self._part_messages
            whole = whole and self._part_data_whole
            if k == 0:
                self.first_part_records = self._part_records
            stats = self._summary.statistics if self._summary is not None else None
            expected = None if stats is None or expected is None else expected + stats.message_count
        self.complete = complete
        self.truncated_bytes = truncated
        self.expected_messages = expected
        self.lost_messages = None if expected is None else max(expected - read, 0)
        if expected is None and whole:
            self.lost_messages = 0  # no summary to count, but every data section was read whole
        elif (
            expected is None
            and self.lost
            and all(x.messages is not None for x in self.lost if x.what != "summary")
        ):
            self.lost_messages = sum(x.messages or 0 for x in self.lost)  # what the indexes say

    def _summary_channel(self, channel_id: int, schemas: dict[int, Schema]) -> ChannelInfo | None:
        """A channel whose definition was lost with its chunk, from the part's summary section."""
        sm = self._summary
        if sm is None or channel_id not in sm.channels:
            return None
        return self._channel(sm.channels[channel_id], {**sm.schemas, **schemas})

    def unreadable(self) -> str | None:
        """Why the log is no usable log at all (after a read): nothing after the magic of its first
        file could be read (junk, or a file cut inside its header); None otherwise."""
        if self.first_part_records != 0:
            return None
        size = self.parts[0].stat().st_size
        return (
            f"{self.parts[0]}: nothing readable after the MCAP magic ({size - MAGIC_SIZE} bytes "
            "of junk or nothing): not a usable log"
        )

    @property
    def incomplete(self) -> bool:
        """Something of the log was lost, or a file ends without its footer (after a read)."""
        return (
            not self.complete
            or self.bad_chunks > 0
            or bool(self.lost)
            or self.orphan_messages > 0
            or bool(self.lost_messages)
        )

    def loss(self) -> dict[str, Any]:
        """What was lost, JSON-able (after a read)."""
        return {
            "incomplete": self.incomplete,
            "complete": self.complete,
            "bad_chunks": self.bad_chunks,
            "truncated_bytes": self.truncated_bytes,
            "messages_read": self.message_count + self.skipped_latched,
            "messages_expected": self.expected_messages,
            "messages_lost": self.lost_messages,
            "orphan_messages": self.orphan_messages,
            "lost": [x.to_json() for x in self.lost],
        }

    def incomplete_line(self) -> str | None:
        """`INCOMPLETE: ...`, one line saying what was lost, or None for a whole log. Times are
        seconds of the run (log time minus the run logger's t0), where known."""
        if not self.incomplete:
            return None
        t0 = 0
        try:
            t0 = int(self.metadata.get("run_logger", {}).get("t0_ns", 0))
        except (TypeError, ValueError):
            t0 = 0

        def span(x: LostData) -> str:
            if x.start_ns is None or x.end_ns is None:
                return ""
            return f" t={(x.start_ns - t0) / 1e9:.3f}-{(x.end_ns - t0) / 1e9:.3f} s"

        many = len(self.parts) > 1
        where = (lambda x: f" in {x.part.name}") if many else (lambda x: "")
        parts: list[str] = []
        chunks = [x for x in self.lost if x.what == "chunk"]
        if chunks:

            def one(x: LostData) -> str:
                bits = [span(x).strip()] if span(x) else []
                if x.messages is not None:
                    bits.append(f"{x.messages} messages")
                return ", ".join([*bits, x.reason]) + where(x)

            shown = "; ".join(one(x) for x in chunks[:5])
            more = f"; and {len(chunks) - 5} more" if len(chunks) > 5 else ""
            parts.append(
                f"{len(chunks)} chunk{'s' if len(chunks) != 1 else ''} lost: {shown}{more}"
            )
        elif self.bad_chunks:
            parts.append(f"{self.bad_chunks} chunk{'s' if self.bad_chunks != 1 else ''} lost")
        for x in self.lost:
            size = x.offset + x.length
            if x.what == "tail":
                chunk = f"; a partly written chunk{span(x)}" if x.start_ns is not None else ""
                verb = "cut off" if x.reason == "cut off" else f"{x.reason}, reading stopped"
                parts.append(
                    f"{verb} at byte {x.offset} of {size}{where(x)} ({x.length} bytes unread"
                    f"{chunk})"
                )
            elif x.what == "gap":
                parts.append(f"{x.reason}: bytes {x.offset}-{size}{where(x)}")
            elif x.what == "summary":
                parts.append(f"summary section damaged ({x.reason}){where(x)}")
        if not self.complete and not any(x.what in ("tail", "summary") for x in self.lost):
            parts.append("no footer (the writer did not finish)")
        if self.orphan_messages:
            parts.append(f"{self.orphan_messages} messages of channels whose definition was lost")
        if self.lost_messages is not None and self.expected_messages is not None:
            parts.append(f"{self.lost_messages} of {self.expected_messages} messages lost")
        elif self.lost_messages == 0:
            parts.append("no messages lost (the data section was read whole)")
        elif self.lost_messages is not None:
            parts.append(f"{self.lost_messages} messages lost (what the file's indexes say)")
        else:
            parts.append("how many messages were lost is unknown (no summary to count them)")
        return "INCOMPLETE: " + "; ".join(parts)

    def scan(self) -> LogReader:
        """Read through the whole log (counts, channels, metadata); returns self."""
        for _ in self.messages(decode=False):
            pass
        return self

    def counts(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for c in self.channels.values():
            out[c.topic] = out.get(c.topic, 0) + c.count
        return out


def read_log(
    path: str | Path | Sequence[str | Path],
    topics: Iterable[str] | None = None,
    decode: bool = True,
) -> Iterator[LogMessage]:
    """Every readable message of an MCAP log, in file order, also from a truncated file.

    Works without the summary section: records are walked from the start, every complete chunk is
    decoded (CRC checked), and reading stops at the first record cut off by the end of the file, so
    a log whose writer was SIGKILLed yields every message flushed before the kill. The first file
    of a rotated set reads the whole set (`LogReader`). Raises `LogError` only if a file is missing
    or not MCAP at all.
    """
    return LogReader(path).messages(topics, decode)


def recover_log(src: str | Path, dst: str | Path) -> int:
    """Rewrite the readable messages of `src` (e.g. a killed run) into a finished, indexed `dst`.

    Channels, schemas, log times and sequences are kept; returns the number of messages written.
    """
    reader = LogReader(src)
    size = reader.path.stat().st_size
    schema_ids: dict[int, int] = {}
    chan_ids: dict[int, int] = {}
    n = 0
    with open(dst, "wb") as f, open(reader.path, "rb") as fin:
        w = Writer(f, compression=_COMPRESSION[available_compression()])
        w.start(profile=PROFILE, library=LIBRARY)
        for rec in reader._records(fin, size):
            if isinstance(rec, Schema) and rec.id not in schema_ids:
                schema_ids[rec.id] = w.register_schema(rec.name, rec.encoding, rec.data)
            elif isinstance(rec, Channel) and rec.id not in chan_ids:
                chan_ids[rec.id] = w.register_channel(
                    rec.topic, rec.message_encoding, schema_ids.get(rec.schema_id, 0), rec.metadata
                )
            elif isinstance(rec, Message) and rec.channel_id not in chan_ids:
                # its channel's definition was lost with a damaged chunk: the summary may have it
                sm = reader._summary
                ch = sm.channels.get(rec.channel_id) if sm is not None else None
                if ch is not None:
                    sc = sm.schemas.get(ch.schema_id)
                    if sc is not None and sc.id not in schema_ids:
                        schema_ids[sc.id] = w.register_schema(sc.name, sc.encoding, sc.data)
                    chan_ids[ch.id] = w.register_channel(
                        ch.topic, ch.message_encoding, schema_ids.get(ch.schema_id, 0), ch.metadata
                    )
                    w.add_message(
                        chan_ids[ch.id], rec.log_time, rec.data, rec.publish_time, rec.sequence
                    )
                    n += 1
            elif isinstance(rec, Message) and rec.channel_id in chan_ids:
                w.add_message(
                    chan_ids[rec.channel_id], rec.log_time, rec.data, rec.publish_time, rec.sequence
                )
                n += 1
            elif isinstance(rec, Metadata):
                w.add_metadata(rec.name, dict(rec.metadata))
        w.add_metadata(
            "recovered",
            {"source": str(src), "messages": str(n), "source_complete": str(reader.complete)},
        )
        w.finish()
    return n


# ---------------------------------------------------------------------------------------------
# Channel schemas of the run log

_SCHEMA_URI = "https://json-schema.org/draft/2020-12/schema"
_NUM = {"type": "number"}
_NUM_OR_NULL = {"type": ["number", "null"]}
_INT = {"type": "integer"}
_STR = {"type": "string"}
_BOOL = {"type": "boolean"}
_SIDE = {"type": "string", "enum": ["left", "right"]}


def _vecn(n: int | None, nullable: bool = True) -> dict[str, Any]:
    d: dict[str, Any] = {"type": "array", "items": _NUM_OR_NULL if nullable else _NUM}
    if n is not None:
        d["minItems"] = d["maxItems"] = n
    return d


def _schema(
    title: str,
    props: dict[str, Any],
    required: Sequence[str] | None = None,
    description: str = "",
    additional: bool = True,
) -> dict[str, Any]:
    d: dict[str, Any] = {
        "$schema": _SCHEMA_URI,
        "title": title,
        "type": "object",
        "properties": props,
        "required": list(props if required is None else required),
    }
    if description:
        d["description"] = description
    if not additional:
        d["additionalProperties"] = False
    return d


_FOOTSTEP = {
    "type": "array",
    "prefixItems": [_SIDE, _NUM, _NUM, _NUM, _NUM],
    "minItems": 5,
    "maxItems": 5,
    "description": "[side, x, y, z, yaw] in the world frame [m, rad]",
}
_FOOTSTEPS = {"type": "array", "items": _FOOTSTEP}
_MS_OR_NULL = {"type": ["number", "null"], "minimum": 0}

SCHEMAS: dict[str, dict[str, Any]] = {
    "stepstone.LoopTick": _schema(
        "stepstone.LoopTick",
        {
            "tick": _INT,
            "sim_time_s": _NUM,
            "period_ms": _NUM,
            "compute_ms": _NUM,
            "slack_ms": _NUM,
            "overrun": _BOOL,
        },
        description="One 500 Hz motion-loop tick: measured period, compute, slack",
    ),
    "stepstone.RobotState": _schema(
        "stepstone.RobotState",
        {
            "sim_time_s": _NUM,
            "phase": _STR,
            "com_ref": _vecn(3),
            "com": _vecn(3),
            "zmp_ref": _vecn(2),
            "zmp": _vecn(2),
            "cp_ref": _vecn(2),
            "cp": _vecn(2),
            "swing_ref": {"type": ["array", "null"], "items": _NUM_OR_NULL},
            "q": _vecn(None),
            "q_ref": _vecn(None),
        },
        description="CoM, ZMP, capture point (reference and measured) [m], swing-foot reference, "
        "joint positions and targets [rad]",
    ),
    "stepstone.SdbWrite": _schema(
        "stepstone.SdbWrite",
        {
            "sim_time_s": _NUM,
            "source": _STR,
            "ok": _BOOL,
            "reason": _STR,
            "index0_changed": _BOOL,
            "mid_swing": _BOOL,
            "footsteps": _FOOTSTEPS,
            "attempted": _FOOTSTEPS,
            "index0_shift_m": _NUM_OR_NULL,
            "plan_seq": {"type": ["integer", "null"]},
            "request_seq": {"type": ["integer", "null"]},
        },
        description="One Step Data Buffer write; `footsteps` is the content after it; "
        "`plan_seq` / `request_seq`: the footstep array it came from (null if none)",
    ),
    "stepstone.FootstepsReceived": _schema(
        "stepstone.FootstepsReceived",
        {
            "sim_time_s": _NUM,
            "seq": _INT,
            "request_seq": _INT,
            "status": _STR,
            "footsteps": _FOOTSTEPS,
            "scores": _vecn(None),
            "stamps": _schema(
                "stepstone.FootstepStamps",
                {
                    "mapping_ms": _MS_OR_NULL,
                    "planning_ms": _MS_OR_NULL,
                    "link_ms": _MS_OR_NULL,
                    "replan_ms": _MS_OR_NULL,
                    "frame_age_ms": _MS_OR_NULL,
                },
            ),
        },
        description="A footstep array received by motion, with its stage stamps [ms]",
    ),
    "stepstone.Latency": _schema(
        "stepstone.Latency",
        {
            "sim_time_s": _NUM,
            "kind": {"type": "string", "minLength": 1},
            "ms": {"type": "number", "minimum": 0},
        },
        description="One latency sample [ms]: mapping, planning, link, replan (INTERFACES §3)",
    ),
    "stepstone.StepLanded": _schema(
        "stepstone.StepLanded",
        {
            "index": _INT,
            "foot": _SIDE,
            "block": {"type": ["string", "null"]},
            "target": _vecn(4),
            "landed": _vecn(4),
            "edge_margin_m": _NUM_OR_NULL,
            "replanned_mid_swing": _BOOL,
            "landing_error_m": _NUM_OR_NULL,
            "sim_time_s": _NUM,
        },
        description="A touchdown: the summary's step record plus landing error [m]",
    ),
    "stepstone.MapSummary": _schema(
        "stepstone.MapSummary",
        {
            "sim_time_s": _NUM,
            "frame_seq": _INT,
            "n_regions": _INT,
            "timings": {"type": "object", "additionalProperties": _NUM},
            "regions": {
                "type": "array",
                "items": _schema(
                    "stepstone.Region",
                    {
                        "id": _INT,
                        "height_m": _NUM,
                        "outline": {"type": "array", "items": _vecn(2, nullable=False)},
                    },
                ),
            },
        },
        description="What mapping made of one depth frame: regions and stage timings [ms]",
    ),
    "stepstone.Config": {
        "$schema": _SCHEMA_URI,
        "title": "stepstone.Config",
        "type": "object",
        "description": "The full configuration of the run",
    },
    "stepstone.RunSummary": _schema(
        "stepstone.RunSummary",
        {
            "result": {"type": "string", "enum": ["completed", "fell", "timeout", "stopped"]},
            "course": _STR,
            "seed": _INT,
            "mode": _STR,
            "sim_time_s": _NUM,
            "steps": {"type": "array"},
            "latency_ms": {"type": "object"},
            "loop": {"type": "object"},
        },
        required=["result"],
        description="The run's summary JSON (INTERFACES.md §3)",
    ),
    "stepstone.DepthInfo": _schema(
        "stepstone.DepthInfo",
        {
            "sim_time_s": _NUM,
            "frame_seq": _INT,
            "width": _INT,
            "height": _INT,
            "depth_scale_m": {"type": "number", "exclusiveMinimum": 0},
            "fx": _NUM,
            "fy": _NUM,
            "cx": _NUM,
            "cy": _NUM,
            "camera_pos": _vecn(3, nullable=False),
            "camera_quat_wxyz": _vecn(4, nullable=False),
            # motion's own torso pose at capture (its footstep frame; vision_pc/alignment.py)
            "odom_base_pos": {
                "type": ["array", "null"],
                "items": _NUM,
                "minItems": 3,
                "maxItems": 3,
            },
            "odom_base_quat_wxyz": {
                "type": ["array", "null"],
                "items": _NUM,
                "minItems": 4,
                "maxItems": 4,
            },
        },
        required=[
            "sim_time_s",
            "frame_seq",
            "width",
            "height",
            "depth_scale_m",
            "fx",
            "fy",
            "cx",
            "cy",
            "camera_pos",
            "camera_quat_wxyz",
        ],  # fmt: skip
        description="Metadata of the /depth image with the same log time: uint16 depth * scale = m",
    ),
}

# topic -> schema name: the run log's channels (the contract the processes call through RunLogger)
CHANNELS: dict[str, str] = {
    "/loop": "stepstone.LoopTick",
    "/robot/state": "stepstone.RobotState",
    "/sdb": "stepstone.SdbWrite",
    "/footsteps/received": "stepstone.FootstepsReceived",
    "/footsteps/poses": "foxglove.PosesInFrame",
    "/latency": "stepstone.Latency",
    "/steps/landed": "stepstone.StepLanded",
    "/map/summary": "stepstone.MapSummary",
    "/map/grid": "foxglove.Grid",
    "/scene": "foxglove.SceneUpdate",
    "/tf": "foxglove.FrameTransform",
    "/events": "foxglove.Log",
    "/config": "stepstone.Config",
    "/summary": "stepstone.RunSummary",
    "/depth": "foxglove.CompressedImage",
    "/depth/info": "stepstone.DepthInfo",
}

EVENT_NAMES = (
    "start",
    "stop",
    "fall",
    "block_moved",
    "sdb_rejected",
    "vision_lost",
    "vision_back",
    "footsteps_rejected",
    "bad_input",
    "internal_error",
)
LANDED_CUBES_MAX = 256  # landed soles drawn in /scene (the newest; bounds a long run's messages)


def _scene_latch(obj: Any) -> str | None:
    """/scene: one latch slot per entity set (course, planned, landed)."""
    try:
        return ",".join(str(e["id"]) for e in obj["entities"]) or None
    except (KeyError, TypeError):
        return None


# channels whose newest message (per key) starts every rotated part again
LATCHED: dict[str, Callable[[Any], str | None]] = {
    "/config": lambda _obj: "config",
    "/scene": _scene_latch,
}

# colours (r, g, b, a) of the scene
RGBA_BLOCK = (0.55, 0.55, 0.6, 1.0)
RGBA_MOVABLE = (0.75, 0.62, 0.4, 1.0)
RGBA_PLANNED = (0.2, 0.45, 0.95, 0.6)
RGBA_NEXT = (0.1, 0.8, 0.95, 0.8)
RGBA_LANDED = (0.15, 0.75, 0.2, 0.9)
RGBA_LANDED_BAD = (0.9, 0.15, 0.15, 0.9)
_RATE_EPS_S = 1e-6  # [s] tolerance of the rate decimation against float drift of sim time
FOOT_MARK_H_M = 0.01  # height of the footstep boxes drawn in the scene [m]


def schema_of(topic: str) -> dict[str, Any]:
    name = CHANNELS[topic]
    return fg.SCHEMAS[name] if name.startswith("foxglove.") else SCHEMAS[name]


# ---------------------------------------------------------------------------------------------
# Small converters (writer-thread side unless noted)


def _side_name(s: Any) -> str:
    if isinstance(s, str):
        return "left" if s.lower().startswith("l") else "right"
    return "left" if int(s) == LEFT else "right"


def footstep_rows(steps: Any) -> list[list[Any]]:
    """Footsteps as [[side, x, y, z, yaw], ...] from tuples, `Footstep`-like objects or an
    (n, >= 5) array whose column 0 is the side (0 left, 1 right). Called on the caller's thread
    (copies, so later mutation of the caller's buffers does not change the log)."""
    if steps is None:
        return []
    if isinstance(steps, np.ndarray):
        a = np.atleast_2d(np.asarray(steps, dtype=float))
        if a.size == 0:
            return []
        return [[_side_name(r[0]), float(r[1]), float(r[2]), float(r[3]), float(r[4])] for r in a]
    out = []
    for s in steps:
        if hasattr(s, "as_tuple"):
            s = s.as_tuple()
        elif hasattr(s, "side") and hasattr(s, "x"):
            s = (s.side, s.x, s.y, s.z, s.yaw)
        out.append([_side_name(s[0]), float(s[1]), float(s[2]), float(s[3]), float(s[4])])
    return out


def _copy_vec(v: Any) -> Any:
    """A cheap snapshot of a vector for the queue (real-time side)."""
    if v is None:
        return None
    if type(v) is np.ndarray:
        return v.tolist()
    return list(v)


def _loop_dict(p: tuple) -> dict[str, Any]:
    return {
        "tick": int(p[0]),
        "sim_time_s": float(p[1]),
        "period_ms": float(p[2]),
        "compute_ms": float(p[3]),
        "slack_ms": float(p[4]),
        "overrun": bool(p[5]),
    }


_STATE_KEYS = (
    "sim_time_s",
    "phase",
    "com_ref",
    "com",
    "zmp_ref",
    "zmp",
    "cp_ref",
    "cp",
    "swing_ref",
    "q",
    "q_ref",
)


def _state_dict(p: tuple) -> dict[str, Any]:
    d = dict(zip(_STATE_KEYS, p, strict=True))
    d["sim_time_s"] = float(d["sim_time_s"])
    d["phase"] = str(d["phase"])
    return d


def _latency_dict(p: tuple) -> dict[str, Any]:
    return {"sim_time_s": float(p[0]), "kind": str(p[1]), "ms": float(p[2])}


def _tf_dict(p: tuple) -> dict[str, Any]:
    return fg.frame_transform(p[0], p[1], p[2], p[3], p[4])


def _depth_png(p: tuple) -> dict[str, Any]:
    t_ns, depth_m, scale = p
    d = np.nan_to_num(np.asarray(depth_m, dtype=float) / scale, nan=0.0, posinf=0.0, neginf=0.0)
    img = np.clip(np.rint(d), 0, 65535).astype(np.uint16)
    return fg.compressed_image(t_ns, fg.encode_png16(img, level=1), "png", frame_id="camera")


def _as_dict(obj: Any) -> Any:
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return dataclasses.asdict(obj)
    if isinstance(obj, Mapping):
        return {str(k): _as_dict(v) for k, v in obj.items()}
    return obj


def _region_row(r: Any) -> dict[str, Any]:
    if isinstance(r, Mapping):
        rid, h, outline = (
            r.get("id", 0),
            r.get("height_m", r.get("height", 0.0)),
            r.get("outline", []),
        )
    else:
        rid, h = getattr(r, "id", 0), getattr(r, "height_m", getattr(r, "height", 0.0))
        outline = getattr(r, "outline", [])
    pts = np.asarray(outline, dtype=float).reshape(
        -1, np.asarray(outline).shape[-1] if len(outline) else 2
    )
    return {"id": int(rid), "height_m": float(h), "outline": pts[:, :2].tolist()}


# ---------------------------------------------------------------------------------------------
# The typed facade


class RunLogger:
    """One method per channel of the run log: the contract the motion and vision sides call.

    Time axis: every message's log time is `t0_ns + sim_time_s * 1e9` (sim time, so lockstep and
    realtime runs plot alike; `t0_ns` defaults to the wall clock at creation so Foxglove shows a
    date). Methods whose `sim_time_s` is omitted use the latest sim time seen (from `log_tick`).
    Every method returns whether the message was queued and never raises: a bad argument counts
    as an error in `stats()`. The 500 Hz methods (`log_tick`, `log_state`, `log_tf`) only snapshot
    their arguments and queue a tuple; JSON encoding happens on the recorder's thread.
    `state_rate_hz` decimates `log_state` and `log_tf`; `depth_every` keeps every Nth depth frame
    (0 = depth logging off, the default).
    """

    def __init__(
        self,
        recorder: Recorder,
        *,
        t0_ns: int | None = None,
        state_rate_hz: float = 100.0,
        depth_every: int = 0,
    ) -> None:
        self.rec = recorder
        self.t0_ns = time.time_ns() if t0_ns is None else int(t0_ns)
        self._state_period_s = 1.0 / state_rate_hz if state_rate_hz > 0 else 0.0
        self._next_state_s = -math.inf
        self._next_tf_s = -math.inf
        self.depth_every = int(depth_every)
        self._depth_calls = 0
        self._t_s = 0.0
        self.errors = 0
        self._blocks: dict[str, dict[str, Any]] = {}
        self._block_home: dict[str, tuple[float, float, float]] = {}
        self._landed_cubes: collections.deque = collections.deque(maxlen=LANDED_CUBES_MAX)
        self._last_sdb: list[list[Any]] = []
        conv: dict[str, Callable[[Any], Any]] = {
            "/loop": _loop_dict,
            "/robot/state": _state_dict,
            "/latency": _latency_dict,
            "/tf": _tf_dict,
            "/depth": _depth_png,
        }
        self._cid = {
            topic: recorder.add_channel(
                topic,
                CHANNELS[topic],
                schema_of(topic),
                to_dict=conv.get(topic),
                latch=LATCHED.get(topic),
            )
            for topic in CHANNELS
        }
        self._c_loop, self._c_state, self._c_tf = (
            self._cid["/loop"],
            self._cid["/robot/state"],
            self._cid["/tf"],
        )
        recorder.add_metadata(
            "run_logger",
            {
                "t0_ns": self.t0_ns,
                "time_axis": "sim",
                "state_rate_hz": state_rate_hz,
                "depth_every": self.depth_every,
            },
        )

    def _t(self, sim_time_s: float | None) -> int:
        if sim_time_s is not None:
            self._t_s = sim_time_s
        return self.t0_ns + int(self._t_s * 1e9 + 0.5)

    def _put(self, topic: str, sim_time_s: float | None, payload: Any) -> bool:
        return self.rec.record_id(self._cid[topic], self._t(sim_time_s), payload)

    def _fail(self) -> bool:
        self.errors += 1
        return False

    # -- 500 Hz ---------------------------------------------------------------------------------

    def log_tick(
        self,
        sim_time_s: float,
        period_ms: float,
        compute_ms: float,
        slack_ms: float,
        overrun: bool,
        tick: int,
    ) -> bool:
        """`/loop`: one motion-loop tick (period, compute, slack [ms], overrun flag, tick count)."""
        try:
            self._t_s = sim_time_s
            return self.rec.record_id(
                self._c_loop,
                self.t0_ns + int(sim_time_s * 1e9 + 0.5),
                (tick, sim_time_s, period_ms, compute_ms, slack_ms, overrun),
            )
        except Exception:  # noqa: BLE001
            return self._fail()

    def log_state(
        self,
        sim_time_s: float,
        *,
        com_ref: Any,
        com: Any,
        zmp_ref: Any,
        zmp: Any,
        cp_ref: Any,
        cp: Any,
        swing_ref: Any,
        phase: str,
        q: Any,
        q_ref: Any,
        force: bool = False,
    ) -> bool:
        """`/robot/state` at `state_rate_hz`: CoM (3), ZMP (2), capture point (2), reference and
        measured [m]; swing-foot reference (3, or None in double support); gait phase; joint
        positions and targets [rad]. Calls between two rate ticks return False at once."""
        try:
            if not force and sim_time_s < self._next_state_s - _RATE_EPS_S:
                return False
            nxt = self._next_state_s + self._state_period_s  # keeps the rate free of drift
            self._next_state_s = nxt if nxt > sim_time_s else sim_time_s + self._state_period_s
            self._t_s = sim_time_s
            cp_ = _copy_vec
            return self.rec.record_id(
                self._c_state,
                self.t0_ns + int(sim_time_s * 1e9 + 0.5),
                (
                    sim_time_s,
                    phase,
                    cp_(com_ref),
                    cp_(com),
                    cp_(zmp_ref),
                    cp_(zmp),
                    cp_(cp_ref),
                    cp_(cp),
                    cp_(swing_ref),
                    cp_(q),
                    cp_(q_ref),
                ),
            )
        except Exception:  # noqa: BLE001
            return self._fail()

    def log_tf(
        self,
        sim_time_s: float,
        torso_pos: Any,
        torso_quat_wxyz: Any,
        camera_pos_in_torso: Any = None,
        camera_quat_in_torso_wxyz: Any = None,
        force: bool = False,
    ) -> bool:
        """`/tf`: world -> torso and (if given) torso -> camera, at `state_rate_hz`."""
        try:
            if not force and sim_time_s < self._next_tf_s - _RATE_EPS_S:
                return False
            nxt = self._next_tf_s + self._state_period_s
            self._next_tf_s = nxt if nxt > sim_time_s else sim_time_s + self._state_period_s
            t = self._t(sim_time_s)
            ok = self.rec.record_id(
                self._c_tf,
                t,
                (t, "world", "torso", _copy_vec(torso_pos), _copy_vec(torso_quat_wxyz)),
            )
            if camera_pos_in_torso is not None:
                qc = (
                    camera_quat_in_torso_wxyz
                    if camera_quat_in_torso_wxyz is not None
                    else (1, 0, 0, 0)
                )
                ok &= self.rec.record_id(
                    self._c_tf,
                    t,
                    (t, "torso", "camera", _copy_vec(camera_pos_in_torso), _copy_vec(qc)),
                )
            return ok
        except Exception:  # noqa: BLE001
            return self._fail()

    # -- event-rate -----------------------------------------------------------------------------

    def log_sdb(
        self,
        source: str,
        ok: bool,
        reason: str,
        index0_changed: bool,
        footsteps: Any,
        mid_swing: bool,
        sim_time_s: float | None = None,
        *,
        attempted: Any = None,
        previous_index0: Sequence[Any] | None = None,
        plan_seq: int | None = None,
        request_seq: int | None = None,
    ) -> bool:
        """`/sdb`: one Step Data Buffer write. `footsteps` = buffer content after the write
        ([[side, x, y, z, yaw], ...], `Footstep`s or the SDB's (n, 7) array); `attempted` = what was
        offered (for a rejected write); `plan_seq` / `request_seq` = the footstep array written. `index0_shift_m` is the xy distance the landing target
        moved: from `previous_index0` if given (preferred), else from the nearest footstep of the
        same side in the previous accepted content. A rejected write also logs an `sdb_rejected`
        event; an accepted one updates the planned footsteps in `/scene`."""
        try:
            rows = footstep_rows(footsteps)
            shift = None
            if index0_changed and rows:
                if previous_index0 is not None:
                    prev = [footstep_rows([previous_index0])[0]]
                else:  # the previous content's nearest footstep of the same side
                    prev = [r for r in self._last_sdb if r[0] == rows[0][0]]
                if prev:
                    shift = min(math.hypot(rows[0][1] - r[1], rows[0][2] - r[2]) for r in prev)
            t = self._t(sim_time_s)
            msg = {
                "sim_time_s": self._t_s,
                "source": str(source),
                "ok": bool(ok),
                "reason": str(reason),
                "index0_changed": bool(index0_changed),
                "mid_swing": bool(mid_swing),
                "footsteps": rows,
                "attempted": footstep_rows(attempted),
                "index0_shift_m": shift,
                "plan_seq": None if plan_seq is None else int(plan_seq),
                "request_seq": None if request_seq is None else int(request_seq),
            }
            queued = self.rec.record_id(self._cid["/sdb"], t, msg)
            if ok:
                self._last_sdb = rows
                self._scene_planned(t, rows)
            else:
                self.log_event(
                    "sdb_rejected", f"SDB write from {source} rejected: {reason}", level="warning"
                )
            return queued
        except Exception:  # noqa: BLE001
            return self._fail()

    def log_footsteps_received(
        self,
        seq: int,
        request_seq: int,
        footsteps: Any,
        scores: Any,
        *,
        mapping_ms: float | None = None,
        planning_ms: float | None = None,
        link_ms: float | None = None,
        replan_ms: float | None = None,
        frame_age_ms: float | None = None,
        status: str = "ok",
        sim_time_s: float | None = None,
    ) -> bool:
        """`/footsteps/received` (and `/footsteps/poses` for Foxglove): one footstep array."""
        try:
            rows = footstep_rows(footsteps)
            t = self._t(sim_time_s)

            def ms(v: float | None) -> float | None:
                return None if v is None else float(v)

            msg = {
                "sim_time_s": self._t_s,
                "seq": int(seq),
                "request_seq": int(request_seq),
                "status": str(status),
                "footsteps": rows,
                "scores": [float(s) for s in (scores if scores is not None else [])],
                "stamps": {
                    "mapping_ms": ms(mapping_ms),
                    "planning_ms": ms(planning_ms),
                    "link_ms": ms(link_ms),
                    "replan_ms": ms(replan_ms),
                    "frame_age_ms": ms(frame_age_ms),
                },
            }
            ok = self.rec.record_id(self._cid["/footsteps/received"], t, msg)
            poses = [fg.pose((r[1], r[2], r[3]), fg.quat_yaw(r[4])) for r in rows]
            self.rec.record_id(self._cid["/footsteps/poses"], t, fg.poses_in_frame(t, poses))
            return ok
        except Exception:  # noqa: BLE001
            return self._fail()

    def log_latency(self, kind: str, ms: float, sim_time_s: float | None = None) -> bool:
        """`/latency`: one sample [ms] of a stage (mapping, planning, link, replan)."""
        try:
            return self._put(
                "/latency", sim_time_s, (self._t_s if sim_time_s is None else sim_time_s, kind, ms)
            )
        except Exception:  # noqa: BLE001
            return self._fail()

    def log_step_landed(self, step: Mapping[str, Any], sim_time_s: float | None = None) -> bool:
        """`/steps/landed`: the summary's step record (index, foot, block, target, landed,
        edge_margin_m, replanned_mid_swing) plus `landing_error_m` (xy distance target -> landed,
        computed if absent) and sim time; also adds the landed sole to `/scene` (which shows the
        newest `LANDED_CUBES_MAX`)."""
        try:
            target, landed = [float(v) for v in step["target"]], [float(v) for v in step["landed"]]
            err = step.get("landing_error_m")
            if err is None:
                err = math.hypot(landed[0] - target[0], landed[1] - target[1])
            margin = step.get("edge_margin_m")
            t = self._t(sim_time_s)
            msg = {
                "index": int(step["index"]),
                "foot": _side_name(step["foot"]),
                "block": None if step.get("block") is None else str(step["block"]),
                "target": target,
                "landed": landed,
                "edge_margin_m": None if margin is None else float(margin),
                "replanned_mid_swing": bool(step.get("replanned_mid_swing", False)),
                "landing_error_m": float(err),
                "sim_time_s": self._t_s,
            }
            ok = self.rec.record_id(self._cid["/steps/landed"], t, msg)
            rgba = RGBA_LANDED if (margin is None or margin >= 0) else RGBA_LANDED_BAD
            self._landed_cubes.append(
                fg.cube(
                    (landed[0], landed[1], landed[2] + FOOT_MARK_H_M / 2),
                    (SOLE_LENGTH_M, SOLE_WIDTH_M, FOOT_MARK_H_M),
                    landed[3],
                    rgba,
                )
            )
            self.rec.record_id(
                self._cid["/scene"],
                t,
                fg.scene_update([fg.scene_entity("landed", t, cubes=list(self._landed_cubes))]),
            )
            return ok
        except Exception:  # noqa: BLE001
            return self._fail()

    def log_map_summary(
        self,
        frame_seq: int,
        timings_ms: Mapping[str, float],
        regions: Iterable[Any],
        sim_time_s: float | None = None,
    ) -> bool:
        """`/map/summary`: one mapped frame: stage timings [ms] and regions (id, height_m, outline
        [[x, y], ...]) from dicts or `shared.messages.Region`-like objects."""
        try:
            rows = [_region_row(r) for r in regions]
            msg = {
                "sim_time_s": self._t_s if sim_time_s is None else float(sim_time_s),
                "frame_seq": int(frame_seq),
                "n_regions": len(rows),
                "timings": {str(k): float(v) for k, v in timings_ms.items()},
                "regions": rows,
            }
            return self._put("/map/summary", sim_time_s, msg)
        except Exception:  # noqa: BLE001
            return self._fail()

    def log_grid(
        self,
        heights_xy: Any,
        origin_xy: Sequence[float],
        resolution_m: float,
        sim_time_s: float | None = None,
    ) -> bool:
        """`/map/grid` (`foxglove.Grid`): steppable heights [m], NaN = not steppable; cell (i, j)
        centred at origin + (i + 0.5, j + 0.5) * resolution (the MapSummary convention)."""
        try:
            t = self._t(sim_time_s)
            return self.rec.record_id(
                self._cid["/map/grid"],
                t,
                fg.grid(t, np.array(heights_xy, dtype=np.float32), origin_xy, resolution_m),
            )
        except Exception:  # noqa: BLE001
            return self._fail()

    # -- scene ----------------------------------------------------------------------------------

    def _course_entity(self, t: int) -> dict[str, Any]:
        cubes, texts = [], []
        for bid, b in self._blocks.items():
            cubes.append(
                fg.cube(
                    b["center"], b["size"], b["yaw"], RGBA_MOVABLE if b["movable"] else RGBA_BLOCK
                )
            )
            top = (b["center"][0], b["center"][1], b["center"][2] + b["size"][2] / 2 + 0.03)
            texts.append(fg.text(top, bid, (1.0, 1.0, 1.0, 0.9)))
        movable = ",".join(bid for bid, b in self._blocks.items() if b["movable"])
        return fg.scene_entity(
            "course",
            t,
            cubes=cubes,
            texts=texts,
            metadata={"blocks": ",".join(self._blocks), "movable": movable},
        )

    def log_course(self, course: Any, sim_time_s: float | None = None) -> bool:
        """`/scene`: the course's blocks as cubes (movable ones orange), from a `sim.course.Course`,
        a list of `Block`s or of dicts with id, center, size[, yaw, movable]."""
        try:
            blocks = getattr(course, "blocks", course)
            for b in blocks:
                get = b.get if isinstance(b, Mapping) else lambda k, d=None, b=b: getattr(b, k, d)
                bid = str(get("id"))
                self._blocks[bid] = {
                    "center": [float(v) for v in get("center")],
                    "size": [float(v) for v in get("size")],
                    "yaw": float(get("yaw", 0.0) or 0.0),
                    "movable": bool(get("movable", False)),
                }
                self._block_home[bid] = tuple(self._blocks[bid]["center"])
            t = self._t(sim_time_s)
            return self.rec.record_id(
                self._cid["/scene"], t, fg.scene_update([self._course_entity(t)])
            )
        except Exception:  # noqa: BLE001
            return self._fail()

    def log_block_moved(
        self,
        block_id: str,
        center: Sequence[float],
        yaw: float | None = None,
        sim_time_s: float | None = None,
        *,
        event: bool = True,
    ) -> bool:
        """A block's new pose: republishes the course in `/scene` and (if `event`) logs a
        `block_moved` event with the displacement from its start pose."""
        try:
            b = self._blocks[block_id]
            b["center"] = [float(v) for v in center]
            if yaw is not None:
                b["yaw"] = float(yaw)
            t = self._t(sim_time_s)
            ok = self.rec.record_id(
                self._cid["/scene"], t, fg.scene_update([self._course_entity(t)])
            )
            if event:
                home = self._block_home[block_id]
                d = [b["center"][i] - home[i] for i in range(3)]
                self.log_event(
                    "block_moved",
                    f"block {block_id} moved by [{d[0]:.3f}, {d[1]:.3f}, {d[2]:.3f}] m",
                )
            return ok
        except Exception:  # noqa: BLE001
            return self._fail()

    def _scene_planned(self, t: int, rows: list[list[Any]]) -> None:
        cubes = [
            fg.cube(
                (r[1], r[2], r[3] + FOOT_MARK_H_M / 2),
                (SOLE_LENGTH_M, SOLE_WIDTH_M, FOOT_MARK_H_M),
                r[4],
                RGBA_NEXT if i == 0 else RGBA_PLANNED,
            )
            for i, r in enumerate(rows)
        ]
        path = (
            [fg.line([(r[1], r[2], r[3] + FOOT_MARK_H_M) for r in rows], RGBA_PLANNED, 0.01)]
            if len(rows) > 1
            else []
        )
        self.rec.record_id(
            self._cid["/scene"],
            t,
            fg.scene_update([fg.scene_entity("planned", t, cubes=cubes, lines=path)]),
        )

    # -- once / rare ----------------------------------------------------------------------------

    def log_event(
        self, name: str, message: str = "", *, level: str = "info", sim_time_s: float | None = None
    ) -> bool:
        """`/events` (`foxglove.Log`): `name` is one of `EVENT_NAMES` (start, stop, fall,
        block_moved, sdb_rejected, vision_lost, vision_back) or any other short word."""
        try:
            t = self._t(sim_time_s)
            return self.rec.record_id(
                self._cid["/events"], t, fg.log(t, level, message or name, name)
            )
        except Exception:  # noqa: BLE001
            return self._fail()

    def log_config(self, config: Any, sim_time_s: float | None = 0.0) -> bool:
        """`/config`: the whole configuration (a mapping or dataclass tree), once at the start."""
        try:
            return self._put("/config", sim_time_s, _as_dict(config))
        except Exception:  # noqa: BLE001
            return self._fail()

    def log_summary(self, summary: Mapping[str, Any], sim_time_s: float | None = None) -> bool:
        """`/summary`: the run's summary JSON (INTERFACES.md §3), once at the end."""
        try:
            return self._put("/summary", sim_time_s, _as_dict(summary))
        except Exception:  # noqa: BLE001
            return self._fail()

    def log_depth(
        self,
        depth_m: Any,
        *,
        frame_seq: int,
        intrinsics: Sequence[float],
        camera_pos: Sequence[float],
        camera_quat_wxyz: Sequence[float],
        sim_time_s: float | None = None,
        depth_scale_m: float = 0.001,
        odom_base_pos: Sequence[float] | None = None,
        odom_base_quat_wxyz: Sequence[float] | None = None,
    ) -> bool:
        """`/depth` (`foxglove.CompressedImage`, 16-bit PNG of depth / `depth_scale_m`) and
        `/depth/info` (scale, intrinsics fx, fy, cx, cy [px], camera pose in world, and motion's
        torso pose at capture when the frame carries it: `DepthFrame.odom_base`). Off unless
        `depth_every` > 0; then every `depth_every`-th call is kept. The PNG is encoded on the
        recorder's thread from a copy of `depth_m`."""
        try:
            if self.depth_every <= 0:
                return False
            self._depth_calls += 1
            if (self._depth_calls - 1) % self.depth_every:
                return False
            img = np.array(depth_m, dtype=np.float32)
            t = self._t(sim_time_s)
            fx, fy, cx, cy = (float(v) for v in intrinsics[:4])
            info = {
                "sim_time_s": self._t_s,
                "frame_seq": int(frame_seq),
                "width": int(img.shape[1]),
                "height": int(img.shape[0]),
                "depth_scale_m": float(depth_scale_m),
                "fx": fx,
                "fy": fy,
                "cx": cx,
                "cy": cy,
                "camera_pos": [float(v) for v in camera_pos],
                "camera_quat_wxyz": [float(v) for v in camera_quat_wxyz],
                "odom_base_pos": None,
                "odom_base_quat_wxyz": None,
            }
            if odom_base_pos is not None and odom_base_quat_wxyz is not None:
                info["odom_base_pos"] = [float(v) for v in odom_base_pos]
                info["odom_base_quat_wxyz"] = [float(v) for v in odom_base_quat_wxyz]
            ok = self.rec.record_id(self._cid["/depth"], t, (t, img, float(depth_scale_m)))
            return self.rec.record_id(self._cid["/depth/info"], t, info) and ok
        except Exception:  # noqa: BLE001
            return self._fail()

    def stats(self) -> dict[str, Any]:
        return {**self.rec.stats(), "logger_errors": self.errors}

    def close(self) -> dict[str, Any]:
        """Close the recorder (drain, index, footer); the final stats."""
        st = self.rec.close()
        return {**st, "logger_errors": self.errors}


def open_run_log(
    path: str | Path,
    *,
    state_rate_hz: float = 100.0,
    depth_every: int = 0,
    t0_ns: int | None = None,
    **recorder_kw: Any,
) -> RunLogger:
    """A `RunLogger` on a new `Recorder` at `path` (keyword arguments go to `Recorder`)."""
    return RunLogger(
        Recorder(path, **recorder_kw),
        t0_ns=t0_ns,
        state_rate_hz=state_rate_hz,
        depth_every=depth_every,
    )


# ---------------------------------------------------------------------------------------------
# Benchmark: what logging costs the 500 Hz loop


def bench_logging_overhead(
    n: int = 2500,
    seed: int = 0,
    rate_hz: float = 500.0,
    body_solves: int = 40,
    block: int = 50,
    path: str | Path | None = None,
) -> dict[str, Any]:
    """What `log_tick` + `log_state` cost a paced synthetic 500 Hz tick, recorder thread live.

    One paced run of 2 * `n` ticks of the same synthetic tick body (small numpy linear algebra of
    a 12-joint controller's size), alternating blocks of `block` ticks without and with the two
    logging calls (`log_state` decimated to 100 Hz) on a recorder writing a temporary file.
    Interleaving exposes both halves to the same machine noise. Reports p50/p99 of the calls
    themselves (`p50_ms`, `p99_ms`) and of the whole tick in both halves; `added_p50_ms` /
    `added_p99_ms` are the differences, which include the writer thread's GIL interference.
    """
    import tempfile

    rng = np.random.default_rng(seed)
    a = rng.standard_normal((12, 12))
    m = a @ a.T + 12 * np.eye(12)
    q, q_ref = rng.standard_normal(12), np.zeros(12)
    com, com_ref = np.array([0.0, 0.0, 0.8]), np.array([0.0, 0.0, 0.8])
    zmp, zmp_ref, cp, cp_ref = np.zeros(2), np.zeros(2), np.zeros(2), np.zeros(2)
    swing = np.zeros(3)
    period = 1.0 / rate_hz

    def body(k: int) -> None:
        nonlocal q
        for _ in range(body_solves):
            q = np.linalg.solve(m, q + 0.01 * k % 1.0)
        q_ref[:] = 0.5 * q
        com[0] += 1e-4
        com_ref[0] = com[0] + 1e-3
        zmp[:] = com[:2]
        cp[:] = com[:2]
        swing[:] = com

    without, with_, calls = [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        p = Path(path) if path is not None else Path(tmp) / "bench.mcap"
        logger = open_run_log(p)
        t_next = time.perf_counter()
        for k in range(2 * n):
            t_next += period
            on = (k // block) % 2 == 1
            t0 = time.perf_counter_ns()
            body(k)
            t1 = time.perf_counter_ns()
            if on:
                st = k * period
                logger.log_tick(st, 2.0, (t1 - t0) / 1e6, 1.5, False, k)
                logger.log_state(
                    st,
                    com_ref=com_ref,
                    com=com,
                    zmp_ref=zmp_ref,
                    zmp=zmp,
                    cp_ref=cp_ref,
                    cp=cp,
                    swing_ref=swing,
                    phase="single_left",
                    q=q,
                    q_ref=q_ref,
                )
            t2 = time.perf_counter_ns()
            if on:
                with_.append((t2 - t0) / 1e6)
                calls.append((t2 - t1) / 1e6)
            else:
                without.append((t2 - t0) / 1e6)
            while True:  # sleep, then spin to the next tick
                rem = t_next - time.perf_counter()
                if rem <= 0:
                    break
                if rem > 3e-4:
                    time.sleep(rem - 2e-4)
        busy = logger.rec.writer_busy_ms()
        st = logger.close()
        size = os.path.getsize(p)
    b, w, c = summarize_ms(without), summarize_ms(with_), summarize_ms(calls)
    return {
        "p50_ms": c["p50"],
        "p99_ms": c["p99"],
        "max_ms": c["max"],
        "n": c["n"],
        "tick_without_ms": b,
        "tick_with_ms": w,
        "added_p50_ms": round(w["p50"] - b["p50"], 4),
        "added_p99_ms": round(w["p99"] - b["p99"], 4),
        "writer_busy_ms": busy,
        "messages": st["written"],
        "dropped": st["dropped"],
        "file_bytes": size,
        "compression": st["compression"],
        "rate_hz": rate_hz,
        "block_ticks": block,
        "what": "log_tick + log_state (100 Hz) in a paced 500 Hz tick; p50/p99 = the calls",
    }
