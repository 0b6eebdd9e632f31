"""Cutting datagrams and byte streams into MAVLink frames, at C speed for the bytes that are not MAVLink.

pymavlink's parser looks at garbage one byte at a time in Python and checks each candidate frame's CRC in Python,
so a flood of random datagrams costs it about 100 µs each; here start markers are found with ``bytes.find`` and
checksums computed with ``binascii.crc_hqx``, so a datagram that holds no valid frame costs a few µs, and a flood
cannot keep the genuine telemetry queued behind it for long. Only frames that pass their checksum go on to
pymavlink's ``decode``.

The rules are pymavlink's robust parsing, with one difference: after a false start (a start marker whose frame is
cut off by the end of the datagram, has unknown incompat flags or a wrong checksum) the search goes on from the
next byte rather than from the end of the would-be frame, so a real frame right after garbage is still found. A
frame of a message id the dialect does not know cannot be checked (its CRC_EXTRA is unknown) and is passed on as it
is, as pymavlink does; the caller counts it as unknown. A datagram is complete in itself: a frame cut off at its end
is bad, never completed by the next datagram (:func:`split_frames`). A byte stream (TCP, serial) is not: there a
frame cut off at the end of a read waits for the next one (:class:`FrameStream`).
"""

from __future__ import annotations

from binascii import crc_hqx

from pymavlink.dialects.v20 import common as mavlink

_V1, _V2 = mavlink.PROTOCOL_MARKER_V1, mavlink.PROTOCOL_MARKER_V2
_V1_HEADER, _V2_HEADER = mavlink.HEADER_LEN_V1, mavlink.HEADER_LEN_V2
_SIGNED = mavlink.MAVLINK_IFLAG_SIGNED
_SIGNATURE_BLOCK = mavlink.MAVLINK_SIGNATURE_BLOCK_LEN
_CRC_EXTRA = {msg_id: cls.crc_extra for msg_id, cls in mavlink.mavlink_map.items()}
_REVERSED = bytes(int(f"{b:08b}"[::-1], 2) for b in range(256))


def x25_crc(data: bytes) -> int:
    """MAVLink's checksum (CRC-16/MCRF4XX: X.25 polynomial, reflected, initial 0xFFFF). ``crc_hqx`` is the same CRC
    unreflected, so it runs on the bytes bit-reversed and its result is reversed back."""
    r = crc_hqx(data.translate(_REVERSED), 0xFFFF)
    return _REVERSED[r & 0xFF] << 8 | _REVERSED[r >> 8]


def _next_marker(data: bytes, start: int) -> int:
    v2 = data.find(_V2, start)
    v1 = data.find(_V1, start, v2 if v2 >= 0 else len(data))
    return v1 if v1 >= 0 else v2


_INVALID, _INCOMPLETE = -1, -2
Span = tuple[int, int, bool]  # start, end, a frame (True) or bad bytes (False)


def _frame_end(data: bytes, i: int) -> int:
    """Where the frame starting at ``i`` ends; _INVALID if no valid frame starts there, _INCOMPLETE if ``data`` ends
    before it could tell."""
    n = len(data)
    if data[i] == _V2:
        if i + 2 < n and data[i + 2] & ~_SIGNED:
            return _INVALID
        if i + _V2_HEADER > n:
            return _INCOMPLETE
        header = _V2_HEADER
        msg_id = data[i + 7] | data[i + 8] << 8 | data[i + 9] << 16
        end = i + header + data[i + 1] + 2 + (_SIGNATURE_BLOCK if data[i + 2] & _SIGNED else 0)
    else:
        if i + _V1_HEADER > n:
            return _INCOMPLETE
        header = _V1_HEADER
        msg_id = data[i + 5]
        end = i + header + data[i + 1] + 2
    if end > n:
        return _INCOMPLETE
    extra = _CRC_EXTRA.get(msg_id)
    if extra is None:
        return end
    crc_at = i + header + data[i + 1]
    crc = x25_crc(data[i + 1 : crc_at] + bytes((extra,)))
    return end if crc == data[crc_at] | data[crc_at + 1] << 8 else _INVALID


def _scan(data: bytes, *, final: bool) -> tuple[list[Span], int]:
    """The frames and runs of bad bytes in ``data`` in order, and how far they reach. ``final``: nothing follows
    ``data`` (a datagram), so a frame cut off at its end is bad; otherwise the scan stops at a frame that may still
    be completed by the bytes to come, and the spans reach up to it."""
    spans: list[Span] = []
    bad_from: int | None = None
    i, n = 0, len(data)
    while i < n:
        j = _next_marker(data, i)
        end = _frame_end(data, j) if j >= 0 else _INVALID
        if j < 0 or (end == _INCOMPLETE and not final):
            stop = n if j < 0 else j
            if stop > i and bad_from is None:
                bad_from = i
            i = stop
            break
        if end < 0:  # a false start: bad bytes, and the search goes on from the next byte
            if bad_from is None:
                bad_from = i
            i = j + 1
            continue
        if j > i and bad_from is None:
            bad_from = i
        if bad_from is not None:
            spans.append((bad_from, j, False))
            bad_from = None
        spans.append((j, end, True))
        i = end
    if bad_from is not None:
        spans.append((bad_from, i, False))
    return spans, i


def split_frames(data: bytes) -> tuple[list[bytes], int]:
    """The frames in ``data`` that pass their checksum (or have an id the dialect does not know), in order, and how
    many stretches of bad bytes lie around them (garbage and false starts up to the next good frame count once)."""
    spans, _ = _scan(data, final=True)
    return [data[a:b] for a, b, good in spans if good], sum(not good for _, _, good in spans)


def frame_ids(data: bytes) -> list[int]:
    """The message ids of the complete MAVLink 1 or 2 frames a datagram holds, in order, by their headers alone (no
    checksum: for labelling recorded datagrams); stops at the first byte that does not start a frame or at a
    truncated frame."""
    ids = []
    i, n = 0, len(data)
    while i < n:
        stx = data[i]
        if stx == _V2 and i + _V2_HEADER <= n:
            msg_id = data[i + 7] | data[i + 8] << 8 | data[i + 9] << 16
            size = _V2_HEADER + data[i + 1] + 2 + (_SIGNATURE_BLOCK if data[i + 2] & _SIGNED else 0)
        elif stx == _V1 and i + _V1_HEADER <= n:
            msg_id, size = data[i + 5], _V1_HEADER + data[i + 1] + 2
        else:
            break
        if i + size > n:
            break
        ids.append(msg_id)
        i += size
    return ids


class FrameStream:
    """Frames out of a byte stream (TCP, a serial line), whose reads may cut a frame anywhere.

    :meth:`feed` takes each read and returns what it completed: the *pieces* (every byte, in order, cut into frames
    and runs of bad bytes), the frames among them, and how many new runs of bad bytes began. A frame still cut off
    at the end is held back until the next read completes it (or shows it was a false start), so the held tail is
    never longer than one frame (280 bytes). The rules are those of :func:`split_frames`; a run of bad bytes that
    goes on over several reads counts once. :meth:`reset` forgets the held tail (a new connection).
    """

    __slots__ = ("_in_bad", "_tail")

    def __init__(self) -> None:
        self._tail = b""
        self._in_bad = False

    @property
    def pending(self) -> int:
        """Bytes held back as the start of a frame not yet complete."""
        return len(self._tail)

    def reset(self) -> None:
        self._tail = b""
        self._in_bad = False

    def feed(self, data: bytes) -> tuple[list[bytes], list[bytes], int]:
        buf = self._tail + data if self._tail else data
        spans, reach = _scan(buf, final=False)
        self._tail = buf[reach:]
        pieces = [buf[a:b] for a, b, _ in spans]
        frames = [piece for piece, (_, _, good) in zip(pieces, spans, strict=True) if good]
        bad = len(pieces) - len(frames)
        if spans:
            if self._in_bad and spans[0][0] == 0 and not spans[0][2]:
                bad -= 1  # the run of bad bytes the last read ended with goes on
            self._in_bad = not spans[-1][2]
        return pieces, frames, bad


def deframe(stream: FrameStream | None, data: bytes) -> tuple[list[bytes], list[bytes], int]:
    """What one read holds, as :meth:`FrameStream.feed` says it: from ``stream``, or (None) from a datagram, which
    is complete in itself and so one piece."""
    if stream is not None:
        return stream.feed(data)
    frames, bad = split_frames(data)
    return [data], frames, bad


__all__ = ["FrameStream", "deframe", "frame_ids", "split_frames", "x25_crc"]
