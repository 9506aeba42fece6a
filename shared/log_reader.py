"""Reading run logs back, also truncated or damaged ones and rotated sets (see `shared.recorder`'s
"Crash safety" and "Rotation"): `read_log`, `LogReader`, `recover_log`."""

from __future__ import annotations

import dataclasses
import io
import json
import zlib
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path
from typing import Any, NamedTuple

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.reader import SeekingReader
from mcap.records import (
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Message,
    MessageIndex,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
)
from mcap.stream_reader import MAGIC_SIZE, StreamReader, breakup_chunk
from mcap.writer import Writer

from shared.recorder import (
    COMPRESSION,
    LIBRARY,
    MCAP_MAGIC,
    PROFILE,
    LogError,
    available_compression,
    log_parts,
)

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
    footer = Footer.read(ReadDataStream(io.BytesIO(tail[9:_FOOTER_RECORD])))
    start = footer.summary_start
    if start == 0:
        return None, None
    damaged = LostData(Path(getattr(f, "name", "")), "summary", "", start, footer_pos - start)
    if not MAGIC_SIZE < start <= footer_pos:
        damaged.reason, damaged.offset, damaged.length = "bad summary offset in the footer", 0, 0
        return None, damaged
    f.seek(start)
    body = f.read(footer_pos - start)
    # mcap's get_summary() does not check the summary CRC
    if footer.summary_crc and zlib.crc32(body + tail[:25]) != footer.summary_crc:
        damaged.reason = "bad CRC"
        return None, damaged
    try:
        f.seek(0)
        sm = SeekingReader(f, record_size_limit=size).get_summary()
    except Exception:  # noqa: BLE001 - a summary that does not parse is no summary
        damaged.reason = "unparsable"
        return None, damaged
    if sm is None:
        return None, None
    return _Summary(
        sm.statistics,
        sm.chunk_indexes,
        sm.metadata_indexes,
        sm.schemas,
        sm.channels,
        start,
    ), None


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


# the record types this reader parses itself (a damaged one stops the walk, as before)
_PARSED = {
    Opcode.CHUNK,
    Opcode.MESSAGE,
    Opcode.SCHEMA,
    Opcode.CHANNEL,
    Opcode.METADATA,
    Opcode.HEADER,
}


def _stream_records(f: io.BufferedReader, pos: int, size: int) -> Iterator[Any]:
    """mcap's sequential reader from byte `pos` on (chunks not broken up: a bad one is skipped)."""
    f.seek(pos)
    return StreamReader(f, skip_magic=True, emit_chunks=True, record_size_limit=size).records


def _one_record(raw: bytes) -> tuple[Any, Exception | None]:
    """The record whose bytes (opcode, length, body) are `raw`, parsed by mcap, or the error."""
    try:
        return next(StreamReader(io.BytesIO(raw), skip_magic=True, emit_chunks=True).records), None
    except Exception as e:  # noqa: BLE001 - any parse error: the caller decides
        return None, e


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
        self, chunk: Chunk, pos: int, length: int, part: Path, ok: set[int]
    ) -> tuple[list[Any], LostData | None]:
        """The records of the chunk record at `pos` (`length` bytes), or a `LostData` for it."""
        try:
            recs = breakup_chunk(chunk, validate_crc=True)
        except Exception as e:  # noqa: BLE001 - bad CRC / undecodable: skip this chunk
            return [], self._bad_chunk(e, pos, length, part, chunk)
        ok.add(pos)
        self._part_records += 1
        return recs, None

    def _bad_chunk(
        self, e: Exception, pos: int, length: int, part: Path, chunk: Chunk | None = None
    ) -> LostData:
        self.bad_chunks += 1
        if chunk is not None:
            start_ns, end_ns = chunk.message_start_time, chunk.message_end_time
        else:
            start_ns, end_ns = None, None
        return LostData(part, "chunk", _bad_chunk_reason(e), pos, length, start_ns, end_ns)

    def _records(self, f: io.BufferedReader, size: int, part: Path | None = None) -> Iterator[Any]:
        """The records of one file, in file order; what could not be read goes to `_part_lost`.

        Walks the records from the magic on (mcap's `StreamReader`). A chunk that does not decode
        (bad CRC, bad data) is skipped (the message index records after it count its messages).
        Reading stops at a record that runs past the end of the file (cut off) or does not parse;
        in a finished file (a valid footer and summary section) the summary's chunk and metadata
        indexes then lead to the records after the damage, and say which chunks were lost, when,
        with how many messages."""
        part = self.path if part is None else part
        summary, summary_damage = _read_summary(f, size)
        self._summary = summary
        pos = MAGIC_SIZE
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
        records = _stream_records(f, pos, size)
        while pos < size:
            err: Exception | None = None
            try:
                rec = next(records)
            except Exception as e:  # noqa: BLE001 - the record's framing says what went wrong
                rec, err = None, e
            end = f.tell()
            # the record's own length field: mcap reads a record cut off by the end of the file
            # short without an error, and past its end when a length inside it is damaged
            if pos + 9 > size:
                stop = (pos, "cut off", None)
                break
            f.seek(pos)
            head = f.read(9)
            opcode, length = head[0], int.from_bytes(head[1:9], "little")
            if pos + 9 + length > size:
                stop = (pos, "cut off", opcode)
                break
            at, pos = pos, pos + 9 + length
            if err is None and end == pos:
                f.seek(pos)
            else:  # parse it again from its own bytes only, then go on after it
                rec, err = _one_record(head + f.read(length))
                records = _stream_records(f, pos, size)
            if err is not None:
                if opcode != Opcode.MESSAGE_INDEX:
                    pending = None
                if opcode == Opcode.CHUNK:  # a chunk record that does not parse: skip it
                    f.seek(at + 9)
                    bad = self._bad_chunk(err, at, 9 + length, part)
                    bad.start_ns, bad.end_ns = _chunk_times(f.read(16))
                    f.seek(pos)
                    lost.append(bad)
                    reasons[at] = bad.reason
                    pending = bad
                elif opcode in _PARSED or (opcode == Opcode.MESSAGE_INDEX and pending is not None):
                    stop = (at, "damaged record", opcode)
                    break
                continue  # else: a record this reader has no use for
            if not isinstance(rec, MessageIndex):
                pending = None
            if isinstance(rec, Chunk):
                recs, bad = self._chunk_records(rec, at, pos - at, part, ok)
                if bad is not None:
                    lost.append(bad)
                    reasons[at] = bad.reason
                    pending = bad
                for r in recs:
                    if isinstance(r, Message):
                        self._part_messages += 1
                    yield r
            elif isinstance(rec, MessageIndex):
                if pending is not None:
                    pending.messages = (pending.messages or 0) + len(rec.records)
            elif isinstance(rec, Message):
                self._part_messages += 1
                self._part_records += 1
                yield rec
            elif isinstance(rec, Schema | Channel | Metadata):
                self._part_records += 1
                yield rec
            elif isinstance(rec, Header):
                self._part_records += 1
                if self.header is None:
                    self.header = rec
            elif isinstance(rec, DataEnd):
                data_end = True
                self._part_records += 1
            elif isinstance(rec, Footer):
                self._part_complete = True
                self._part_records += 1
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
            is_chunk = ci is not None
            if head[0] != (Opcode.CHUNK if is_chunk else Opcode.METADATA):
                continue
            try:
                rec = next(_stream_records(f, at, size))
            except Exception as e:  # noqa: BLE001 - a damaged record: skip it
                if is_chunk:
                    self._bad_chunk(e, at, n, part)
                continue
            if isinstance(rec, Chunk):
                recs, _ = self._chunk_records(rec, at, n, part, ok)
                for r in recs:
                    if isinstance(r, Message):
                        self._part_messages += 1
                    yield r
            elif isinstance(rec, Metadata):
                self._part_records += 1
                yield rec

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
        w = Writer(f, compression=COMPRESSION[available_compression()])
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
