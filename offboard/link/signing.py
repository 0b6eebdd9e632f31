"""MAVLink 2 message signing: the secret key, outgoing timestamps, and the check of every incoming frame.

The MAVLink 2 signing spec (mavlink.io, guide/message_signing): a signed frame has incompat flag 0x01 and 13 more
bytes, ``link_id`` (1), ``timestamp`` (6, little endian, 10 µs units since 2015-01-01 00:00 UTC) and
``signature`` (6) = the first 6 bytes of SHA-256(secret key + every byte of the frame before the signature).

Outgoing: pymavlink's codec signs (``codec.signing``); before every send :meth:`MessageSigning.stamp` moves the
codec's timestamp up to the later of the wall clock and the newest timestamp accepted from the peer, and pymavlink
adds one per frame, so timestamps never repeat, never go back and are never behind anything seen on the link.

Incoming (:meth:`MessageSigning.check`): this module checks signatures itself rather than giving pymavlink the
key, because pymavlink (2.4.50, ``MAVLink.check_signature``) records a frame's timestamp for replay protection
*before* it checks the signature: one forged frame with a far-future timestamp would then make every genuine frame
of that stream look replayed. Here the replay state changes only for frames whose signature is right. A frame is

- ``OK``: signed with the key, and newer than anything seen on its stream ``(link_id, sysid, compid)``; a stream
  seen for the first time must be at most one minute behind the local timestamp (the spec's rule);
- ``UNSIGNED``: no signature (every MAVLink 1 frame);
- ``BAD_SIGNATURE``: signed, but not with this key;
- ``REPLAYED``: signed with the key but not newer than its stream's newest (a replay, a duplicate, a datagram
  overtaken on the way, or a new stream too far in the past).

Keys: 32 bytes, written as 64 hex digits on the command line (``--signing-key``) or in a file
(``--signing-key-file``, the hex text alone, whitespace ignored). One text form for both, so a key can be pasted
between them and a binary file is never mistaken for one. A key never appears in an error message or a repr.
"""

from __future__ import annotations

import enum
import hashlib
import hmac
import string
import time
from collections.abc import Callable
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

from offboard.errors import OffboardError

KEY_BYTES = 32
SIGNING_EPOCH_UNIX_S = 1_420_070_400
"""2015-01-01 00:00:00 UTC in Unix seconds: the zero of signing timestamps."""
TICKS_PER_S = 100_000
"""Signing timestamps count 10 µs."""
NEW_STREAM_WINDOW = 60 * TICKS_PER_S
"""How far behind the local timestamp a stream's first frame may be (the spec's one minute)."""
SIGNATURE_BLOCK = 13  # link_id, timestamp, signature
_SIGNATURE_BYTES = 6
_MAX_TIMESTAMP = (1 << 48) - 1
_MAX_KEY_FILE_BYTES = 4096
_HEX = frozenset(string.hexdigits)
_EXPECTED = f"expected {2 * KEY_BYTES} hex digits ({KEY_BYTES} bytes)"


class SigningKeyError(OffboardError, ValueError):
    """A signing key that cannot be used; the message is one line that names the source, never the key."""


def parse_key_hex(text: str, source: str = "signing key") -> bytes:
    """The 32-byte key written as 64 hex digits (surrounding whitespace ignored); SigningKeyError otherwise.
    ``source`` names where the text came from in the error (an option or a file)."""
    digits = "".join(text.split())
    if not digits:
        raise SigningKeyError(f"{source} is empty: {_EXPECTED}")
    if not _HEX.issuperset(digits):
        raise SigningKeyError(f"{source} is not hexadecimal: {_EXPECTED}")
    if len(digits) != 2 * KEY_BYTES:
        raise SigningKeyError(f"{source} has {len(digits)} hex digits: {_EXPECTED}")
    key = bytes.fromhex(digits)
    if not any(key):
        raise SigningKeyError(f"{source} is all zeros, which MAVLink takes for signing turned off")
    return key


def read_key_file(path: str | Path) -> bytes:
    """The key in a text file holding its 64 hex digits; SigningKeyError naming the file and the cause otherwise."""
    try:
        with open(path, "rb") as f:
            data = f.read(_MAX_KEY_FILE_BYTES + 1)
    except OSError as exc:
        raise SigningKeyError(f"{path}: cannot read the signing key file: {exc.strerror or exc}") from None
    if len(data) > _MAX_KEY_FILE_BYTES:
        raise SigningKeyError(f"{path}: too large for a signing key file: {_EXPECTED}")
    text = data.decode("ascii", "replace")
    if len(data) == KEY_BYTES and not _HEX.issuperset(text):
        raise SigningKeyError(
            f"{path}: 32 bytes, not hex digits: write a binary key as hex (xxd -p -c 32): {_EXPECTED}"
        )
    return parse_key_hex(text, f"{path}: the signing key")


def signing_timestamp(unix_time: float) -> int:
    """``unix_time`` (s) in signing units: 10 µs since 2015-01-01 UTC."""
    return max(0, int((unix_time - SIGNING_EPOCH_UNIX_S) * TICKS_PER_S))


def signature(key: bytes, signed_part: bytes | bytearray) -> bytes:
    """The 6-byte signature of a frame: SHA-256 over the key and the frame up to and including its timestamp."""
    return hashlib.sha256(key + signed_part).digest()[:_SIGNATURE_BYTES]


def is_signed(frame: bytes | bytearray) -> bool:
    """A MAVLink 2 frame with the signed incompat flag and room for its signature block."""
    return (
        len(frame) > SIGNATURE_BLOCK + 2
        and frame[0] == mavlink.PROTOCOL_MARKER_V2
        and bool(frame[2] & mavlink.MAVLINK_IFLAG_SIGNED)
    )


def frame_timestamp(frame: bytes | bytearray) -> tuple[int, int]:
    """``(link_id, timestamp)`` of a signed frame."""
    block = frame[-SIGNATURE_BLOCK:]
    return block[0], int.from_bytes(block[1:7], "little")


class Check(enum.Enum):
    """What :meth:`MessageSigning.check` made of a frame."""

    OK = "ok"
    UNSIGNED = "unsigned"
    BAD_SIGNATURE = "bad_signature"
    REPLAYED = "replayed"


Stream = tuple[int, int, int]  # link_id, system id, component id


class MessageSigning:
    """The signing state of one link: the key (kept out of every repr), the replay state of each incoming stream,
    and the newest timestamp accepted. ``wall_clock`` gives Unix seconds (default ``time.time``)."""

    __slots__ = ("_key", "_newest", "_streams", "_wall_clock", "link_id")

    def __init__(self, key: bytes, *, link_id: int = 0, wall_clock: Callable[[], float] = time.time) -> None:
        if len(key) != KEY_BYTES:
            raise SigningKeyError(f"a MAVLink signing key has {KEY_BYTES} bytes, not {len(key)}")
        if not 0 <= link_id <= 255:
            raise ValueError(f"link_id {link_id} is not 0-255")
        self._key = bytes(key)
        self.link_id = link_id
        self._streams: dict[Stream, int] = {}
        self._newest = 0
        self._wall_clock = wall_clock

    def __repr__(self) -> str:
        return f"MessageSigning(link_id={self.link_id}, key=<hidden>)"

    @property
    def newest_seen(self) -> int:
        """The newest timestamp of any frame accepted so far (0 before the first)."""
        return self._newest

    def now(self) -> int:
        """The local timestamp: the wall clock, or the newest accepted timestamp if that is later."""
        return max(signing_timestamp(self._wall_clock()), self._newest)

    def attach(self, codec: mavlink.MAVLink) -> None:
        """Make ``codec`` sign everything it packs with this key and link id."""
        codec.signing.secret_key = self._key
        codec.signing.link_id = self.link_id
        codec.signing.sign_outgoing = True
        self.stamp(codec)

    def stamp(self, codec: mavlink.MAVLink) -> None:
        """Before packing: the codec's timestamp becomes at least :meth:`now` (pymavlink adds 1 per frame)."""
        codec.signing.timestamp = min(max(codec.signing.timestamp, self.now()), _MAX_TIMESTAMP)

    def check(self, frame: bytes | bytearray, system_id: int, component_id: int) -> Check:
        """Whether ``frame`` (one whole frame, as decoded) from ``system_id``/``component_id`` is signed with the key
        and new; only an OK frame changes the replay state."""
        if not is_signed(frame):
            return Check.UNSIGNED
        if not hmac.compare_digest(signature(self._key, frame[:-_SIGNATURE_BYTES]), bytes(frame[-_SIGNATURE_BYTES:])):
            return Check.BAD_SIGNATURE
        link_id, timestamp = frame_timestamp(frame)
        stream = (link_id, system_id, component_id)
        last = self._streams.get(stream)
        stale = timestamp <= last if last is not None else timestamp + NEW_STREAM_WINDOW < self.now()
        if stale:
            return Check.REPLAYED
        self._streams[stream] = timestamp
        self._newest = max(self._newest, timestamp)
        return Check.OK


__all__ = [
    "KEY_BYTES",
    "Check",
    "MessageSigning",
    "SigningKeyError",
    "parse_key_hex",
    "read_key_file",
    "signing_timestamp",
]
