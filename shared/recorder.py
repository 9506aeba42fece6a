"""MCAP flight recorder: one chunked, compressed log per run that Foxglove opens natively.

`Recorder` owns the file. `record()` is what a real-time thread calls: it appends a small tuple to a
bounded in-memory queue and returns (O(1), never blocks, never raises; a full queue counts a drop).
A background thread turns queued items into JSON, writes them as MCAP messages, and every
`flush_interval_s` finishes the chunk in progress and flushes it to the operating system.
`close()` drains the queue and writes the summary section (statistics, chunk and message indexes).

`shared.run_logger.RunLogger` is the typed facade the processes call, one method per channel
(`shared.log_schemas.CHANNELS`); `shared.log_reader.read_log` / `LogReader` read a log back, also
one whose writer was killed; `shared.recorder_bench` measures what logging costs the loop.

Crash safety (how a SIGKILLed run's log is read back)
-----------------------------------------------------
The data section of an MCAP file is a sequence of self-delimiting records (opcode, length, body);
the summary and footer come only at `close()`. The recorder writes small chunks (64 KiB) and
flushes the chunk in progress every `flush_interval_s` (0.1 s), so a killed writer leaves a file
whose data section is complete up to the last flushed chunk, followed perhaps by a partly written
record, and no footer. `read_log(path)` walks the records from the start with mcap's non-seeking
`StreamReader` (without needing the summary), checking each record against its length field,
decodes every complete chunk (checking its CRC), and stops quietly at the first record that runs
past the end of the file. What is lost is what had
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
import itertools
import json
import math
import re
import secrets
import struct
import threading
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
from mcap.exceptions import McapError
from mcap.records import Metadata
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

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


COMPRESSION = {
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
            reader = StreamReader(f, emit_chunks=True, record_size_limit=1 << 20)
            for rec in itertools.islice(reader.records, 8):  # the header, the start's metadata
                if isinstance(rec, Metadata) and rec.name == "stepstone":
                    return dict(rec.metadata)
    except (OSError, ValueError, EOFError, McapError, struct.error):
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
        if comp not in COMPRESSION:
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
        self.writer_tid = self._thread.native_id  # its CPU share in the run summary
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
            self._file, chunk_size=self._chunk_size, compression=COMPRESSION[self.compression]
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
