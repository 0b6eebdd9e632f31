"""Reads a flight log back: typed records per channel, metadata and attachments, also from a log a crash cut off.

A log that was closed cleanly is opened through its MCAP summary (channels, counts and times without reading the
data). A log without a footer (the recorder was killed, the machine lost power) is recovered: the file is walked
record by record up to the last record that is complete, every chunk in that prefix that decompresses and passes
its CRC is read, and a :class:`TruncatedLogWarning` says how much was recovered. Reading never raises for a cut-off
log; it raises :class:`LogError` (one line naming the file) for a file that is missing, empty or not MCAP at all.

Messages come in file order, which is the order the control loop recorded them in: a state is always followed by
the reference, control and setpoint of the same step. Typed records are read through the channel declarations of
:mod:`offboard.log.schema` (and, for logs of the earlier JSON format, :mod:`offboard.log.legacy`), chosen by
each channel's schema name and encoding; chunks are walked here with one ``struct`` call per message. Each call to
:meth:`FlightLog.messages` or :meth:`FlightLog.records` reads the file again, so memory stays flat however long the
flight was.
"""

from __future__ import annotations

import io
import json
import os
import struct
import warnings
import zlib
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import lz4.frame
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.reader import FOOTER_SIZE, SeekingReader
from mcap.records import Attachment as McapAttachment
from mcap.records import Channel, Chunk, Message, Metadata, Schema
from mcap.stream_reader import StreamReader, breakup_chunk

from offboard.log.schema import TYPED_TOPICS, Decoder, LogError, Record, decoder

_MAGIC = b"\x89MCAP0\r\n"
_RECORD_HEADER = struct.Struct("<BQ")
_MESSAGE_HEADER = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time
# What a damaged or cut-off MCAP raises while being parsed (CRC mismatches are ValueErrors, bad LZ4 RuntimeErrors).
_DAMAGED = (McapError, ValueError, struct.error, zstandard.ZstdError, EOFError, RuntimeError)


class TruncatedLogWarning(UserWarning):
    """The log has no footer (the recorder did not close it); what was recovered is readable."""


@dataclass(frozen=True, slots=True)
class ChannelInfo:
    topic: str
    schema_name: str
    message_encoding: str
    message_count: int


@dataclass(frozen=True, slots=True)
class Attachment:
    name: str
    media_type: str
    data: bytes


@dataclass(frozen=True, slots=True)
class LogMessage:
    """One message as stored: ``data`` is its bytes (JSON text on the JSON channels)."""

    topic: str
    log_time_ns: int
    data: bytes

    def json(self) -> Any:
        return json.loads(self.data)


class _Prefix:
    """The first ``limit`` bytes of a file, so a reader sees a clean end instead of a torn record."""

    def __init__(self, file: IO[bytes], limit: int) -> None:
        self._file = file
        self._left = limit

    def read(self, n: int = -1) -> bytes:
        n = self._left if n < 0 else min(n, self._left)
        data = self._file.read(n)
        self._left -= len(data)
        return data


def _complete_prefix(file: IO[bytes], size: int) -> int:
    """End offset of the last whole top-level record: where a file cut off mid-write stops being readable."""
    pos = len(_MAGIC)
    while pos + _RECORD_HEADER.size <= size:
        file.seek(pos)
        opcode, length = _RECORD_HEADER.unpack(file.read(_RECORD_HEADER.size))
        end = pos + _RECORD_HEADER.size + length
        if not Opcode.HEADER <= opcode <= Opcode.DATA_END or end > size:
            break  # a torn record, or zeros/garbage a power loss left behind
        pos = end
        if opcode == Opcode.FOOTER:
            break
    return pos


@dataclass(frozen=True, slots=True)
class _Index:
    channels: dict[str, ChannelInfo]
    metadata: dict[str, dict[str, str]]
    attachments: dict[str, Attachment]
    message_count: int
    start_ns: int | None
    end_ns: int | None


def _read_summary(file: IO[bytes], size: int) -> _Index | None:
    """The index of a cleanly closed log from its summary section, or None if it has none (it was cut off)."""
    if size < 2 * len(_MAGIC) + FOOTER_SIZE:
        return None
    try:
        file.seek(0)
        reader = SeekingReader(file)
        summary = reader.get_summary()
        if summary is None or summary.statistics is None:
            return None
        stats = summary.statistics
        channels = {
            ch.topic: ChannelInfo(
                ch.topic,
                summary.schemas[ch.schema_id].name if ch.schema_id else "",
                ch.message_encoding,
                stats.channel_message_counts.get(ch.id, 0),
            )
            for ch in summary.channels.values()
        }
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        attachments = {a.name: Attachment(a.name, a.media_type, a.data) for a in reader.iter_attachments()}
    except _DAMAGED:
        return None
    count = stats.message_count
    return _Index(
        channels,
        metadata,
        attachments,
        count,
        stats.message_start_time if count else None,
        stats.message_end_time if count else None,
    )


def _records(path: Path, limit: int, strict: bool) -> Iterator[Any]:
    """Every record of the first ``limit`` bytes in file order, chunks opened. A damaged chunk ends the data; for a
    log that claims to be complete (``strict``) it is an error."""
    with open(path, "rb") as file:
        stream = StreamReader(_Prefix(file, limit), emit_chunks=True, validate_crcs=True).records  # type: ignore[arg-type]
        while True:
            try:
                record = next(stream)
                inner = breakup_chunk(record, validate_crc=True) if isinstance(record, Chunk) else (record,)
            except StopIteration:
                return
            except _DAMAGED as exc:
                if strict:
                    raise LogError(f"{path}: damaged MCAP data: {exc}") from None
                return
            yield from inner


_CHUNK_HEADER = struct.Struct("<QQQI")  # message start and end time, uncompressed size, uncompressed CRC
_U32, _U64 = struct.Struct("<I"), struct.Struct("<Q")


def _chunk_records(body: bytes) -> bytes:
    """The records a chunk holds, decompressed and checked against the chunk's CRC."""
    _, _, size, crc = _CHUNK_HEADER.unpack_from(body, 0)
    pos = _CHUNK_HEADER.size
    (n,) = _U32.unpack_from(body, pos)
    compression = body[pos + 4 : pos + 4 + n].decode()
    pos += 4 + n
    (n,) = _U64.unpack_from(body, pos)
    data = body[pos + 8 : pos + 8 + n]
    if len(data) != n:
        raise ValueError("chunk records run past the chunk")
    if compression == "zstd":
        data = zstandard.decompress(data, size)
    elif compression == "lz4":
        data = lz4.frame.decompress(data)
    elif compression:
        raise McapError(f"unsupported chunk compression {compression!r}")
    if crc and zlib.crc32(data) != crc:
        raise ValueError("chunk CRC mismatch")
    return data


_Item = tuple[int, int, bytes] | Channel | Schema
"""A message as (channel id, log time, data), or a channel or schema record."""


def _walk(data: bytes, items: list[_Item]) -> None:
    """The messages, channels and schemas among the MCAP records in ``data``, appended to ``items``, with one struct
    call per message (mcap's readers build an object per message and per index entry, several times the cost)."""
    header, message = _RECORD_HEADER.unpack_from, _MESSAGE_HEADER.unpack_from
    pos, n, skip = 0, len(data), _RECORD_HEADER.size
    while pos + skip <= n:
        opcode, length = header(data, pos)
        pos += skip
        end = pos + length
        if end > n:
            raise ValueError("a record runs past the chunk")
        if opcode == Opcode.MESSAGE:
            channel_id, _, log_time, _ = message(data, pos)
            items.append((channel_id, log_time, data[pos + 22 : end]))
        elif opcode == Opcode.CHANNEL:
            items.append(Channel.read(ReadDataStream(io.BytesIO(data[pos:end]))))
        elif opcode == Opcode.SCHEMA:
            items.append(Schema.read(ReadDataStream(io.BytesIO(data[pos:end]))))
        pos = end


_DATA_RECORDS = frozenset({Opcode.CHUNK, Opcode.MESSAGE, Opcode.CHANNEL, Opcode.SCHEMA})


def _items(path: Path, limit: int, strict: bool) -> Iterator[_Item]:
    """The messages, channels and schemas of the first ``limit`` bytes in file order, chunks opened; index and
    summary records are skipped unread. A damaged chunk ends the data; for a log that claims to be complete
    (``strict``) it is an error."""
    with open(path, "rb") as file:
        pos = len(_MAGIC)
        file.seek(pos)
        while pos + _RECORD_HEADER.size <= limit:
            opcode, length = _RECORD_HEADER.unpack(file.read(_RECORD_HEADER.size))
            pos += _RECORD_HEADER.size
            if opcode == Opcode.DATA_END or opcode == Opcode.FOOTER or pos + length > limit:
                return
            if opcode not in _DATA_RECORDS:
                file.seek(length, os.SEEK_CUR)
                pos += length
                continue
            body = file.read(length)
            pos += length
            items: list[_Item] = []
            try:
                if opcode == Opcode.CHUNK:
                    _walk(_chunk_records(body), items)
                else:
                    _walk(_RECORD_HEADER.pack(opcode, length) + body, items)
            except _DAMAGED as exc:
                if strict:
                    raise LogError(f"{path}: damaged MCAP data: {exc}") from None
                return
            yield from items


def _scan(path: Path, limit: int) -> _Index:
    """The index of a recovered log, by reading everything that survived."""
    schemas: dict[int, str] = {}
    channels: dict[int, Channel] = {}
    counts: dict[int, int] = {}
    metadata: dict[str, dict[str, str]] = {}
    attachments: dict[str, Attachment] = {}
    start = end = None
    for record in _records(path, limit, strict=False):
        kind = type(record)
        if kind is Message:
            counts[record.channel_id] = counts.get(record.channel_id, 0) + 1
            t = record.log_time
            start = t if start is None or t < start else start
            end = t if end is None or t > end else end
        elif kind is Channel:
            channels[record.id] = record
        elif kind is Schema:
            schemas[record.id] = record.name
        elif kind is Metadata:
            metadata[record.name] = dict(record.metadata)
        elif kind is McapAttachment:
            attachments[record.name] = Attachment(record.name, record.media_type, record.data)
    infos = {
        ch.topic: ChannelInfo(ch.topic, schemas.get(ch.schema_id, ""), ch.message_encoding, counts.get(ch.id, 0))
        for ch in channels.values()
    }
    return _Index(infos, metadata, attachments, sum(counts.values()), start, end)


class FlightLog:
    """An opened flight log: see :func:`open_log`."""

    def __init__(self, path: Path, size: int, complete: bool, index: _Index) -> None:
        self.path = path
        self.complete = complete
        """False if the log was cut off and this is what could be recovered."""
        self.channels: Mapping[str, ChannelInfo] = index.channels
        self.metadata: Mapping[str, Mapping[str, str]] = index.metadata
        self.attachments: Mapping[str, Attachment] = index.attachments
        self.message_count = index.message_count
        self.start_ns = index.start_ns
        self.end_ns = index.end_ns
        self._size = size

    @property
    def plan(self) -> str:
        return self.metadata.get("offboard", {}).get("plan", "")

    @property
    def duration_s(self) -> float:
        """Log time from the first message to the last, s (the host clock, so wall time)."""
        if self.start_ns is None or self.end_ns is None:
            return 0.0
        return (self.end_ns - self.start_ns) * 1e-9

    def _raw(self, topics: frozenset[str] | None) -> Iterator[tuple[str, int, bytes]]:
        channel_topic: dict[int, str] = {}
        for item in _items(self.path, self._size, strict=self.complete):
            if type(item) is tuple:
                topic = channel_topic.get(item[0])
                if topic is not None:
                    yield topic, item[1], item[2]
            elif type(item) is Channel and (topics is None or item.topic in topics):
                channel_topic[item.id] = item.topic

    def messages(self, *topics: str) -> Iterator[LogMessage]:
        """The messages of ``topics`` (all if none), in file order, as stored."""
        for topic, t_ns, data in self._raw(frozenset(topics) if topics else None):
            yield LogMessage(topic, t_ns, data)

    def records(self, *topics: str) -> Iterator[Record]:
        """Typed records (see :mod:`offboard.log.schema`) of the flight-data ``topics`` (all of them if none), in file
        order. A topic this log or this version has no typed record for is a ValueError."""
        for topic in topics:
            info = self.channels.get(topic)
            if topic not in TYPED_TOPICS and (
                info is None or decoder(topic, info.schema_name, info.message_encoding) is None
            ):
                raise ValueError(f"no typed records for {topic}; use messages() for Foxglove's channels")
        wanted = frozenset(topics) if topics else None
        schema_names: dict[int, str] = {}
        decoders: dict[int, Decoder] = {}
        for item in _items(self.path, self._size, strict=self.complete):
            if type(item) is tuple:
                read = decoders.get(item[0])
                if read is not None:
                    yield read(item[1], item[2])
            elif type(item) is Schema:
                schema_names[item.id] = item.name
            elif wanted is None or item.topic in wanted:  # a Channel
                read = decoder(item.topic, schema_names.get(item.schema_id, ""), item.message_encoding)
                if read is not None:
                    decoders[item.id] = read


def read_error(path: Path, exc: OSError, what: str) -> LogError:
    """The one line for a file that cannot be read as ``what`` (e.g. "a flight log")."""
    if isinstance(exc, FileNotFoundError):
        return LogError(f"{path}: no such file")
    if isinstance(exc, IsADirectoryError):
        return LogError(f"{path}: is a directory, not {what}")
    return LogError(f"{path}: cannot read: {exc.strerror}")


def open_log(path: str | os.PathLike[str]) -> FlightLog:
    """Open a flight log. A log that was not closed cleanly is recovered up to its last complete chunk, with a
    :class:`TruncatedLogWarning`; a missing, empty or non-MCAP file raises :class:`LogError`."""
    path = Path(path)
    try:
        with open(path, "rb") as file:
            size = os.fstat(file.fileno()).st_size
            if size == 0:
                raise LogError(f"{path}: empty file, not a flight log")
            if file.read(len(_MAGIC)) != _MAGIC:
                raise LogError(f"{path}: not an MCAP file")
            index = _read_summary(file, size)
            limit = size if index is not None else _complete_prefix(file, size)
    except OSError as exc:
        raise read_error(path, exc, "a flight log") from None
    if index is not None:
        return FlightLog(path, size, True, index)
    index = _scan(path, limit)
    log = FlightLog(path, limit, False, index)
    warnings.warn(
        f"{path}: recovered {index.message_count} messages up to t={log.duration_s:.1f} s (log was not closed cleanly)",
        TruncatedLogWarning,
        stacklevel=2,
    )
    return log


__all__ = [
    "Attachment",
    "ChannelInfo",
    "FlightLog",
    "LogError",
    "LogMessage",
    "TruncatedLogWarning",
    "open_log",
    "read_error",
]
