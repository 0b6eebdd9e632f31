"""The UDP MAVLink 2 endpoint, behaving as PX4's ``mavlink`` UDP instance (``Mavlink::init_udp`` and the receiver's
peer handling) on the offboard link:

* it sends from its own bound socket to a default remote (127.0.0.1:14540 in PX4 SITL) before hearing anything;
* the first datagram it receives fixes the peer: from then on it answers that address, from the same socket (so a
  ``udpin`` client such as MAVSDK learns where the vehicle is); datagrams from anyone are parsed, as PX4 does;
* each datagram is parsed whole (``parse_buffer``, robust parsing): bad CRCs, garbage and unknown messages are
  counted and dropped, and a frame cut off at the end of a datagram is discarded instead of swallowing the next one.

Messages go out as sysid/compid of the vehicle, several per datagram when sent together (as PX4 fills its network
buffer), split before 1400 bytes.

Three optional layers sit between the socket and the parser (docs/faults.md):

* **Flood limit** (:class:`FloodLimit`, on by default): parsing costs CPU, so each source may make the endpoint parse
  only so many datagrams and bytes per simulated second; the rest is dropped unread and counted. The peer has its own
  allowance, so a flood from anyone else never starves it.
* **Link faults** (:mod:`sitl_stub.faults`): loss, latency, jitter, duplication, reordering, corruption, applied
  to what arrives before it is parsed (uplink) and to what is sent before the socket (downlink), on the clock the
  endpoint is given (the simulated one). Without faults nothing of this runs.
* **Signing** (:mod:`sitl_stub.signing`): everything sent is signed, and only frames signed with the key, in order,
  are accepted.
"""

from __future__ import annotations

import asyncio
import logging
import math
import socket
import time
import typing
from collections.abc import Callable, Iterable
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from sitl_stub.faults import ChannelStats, DuplexFaults, FaultyChannel
from sitl_stub.signing import LinkSigning, Verdict

MAX_DATAGRAM = 1400
_RECV_SIZE = 65536  # above UDP's largest payload (65507 bytes over IPv4)
_MAX_MARKS = 1024  # marked datagrams remembered while they cross a faulty downlink
_CLOCK_SLACK = 5e-7  # s: the simulated clock counts whole µs, and a time plus a latency in float can land a hair
# past the tick it belongs to (0.224 + 0.06 > 0.284)

_log = logging.getLogger(__name__)

Address = tuple[str, int]


@dataclass(slots=True)
class LinkCounters:
    """What the endpoint has seen and sent.

    ``datagrams_in`` counts everything read from the socket; of that, ``flood_dropped`` was never parsed (over the
    flood limit). Of the frames parsed, each is one of ``messages_in`` (handed on), ``bad_data``, ``unknown``,
    ``unsigned``, ``bad_signature`` or ``replayed``; ``bad_data`` also counts a frame left unfinished at the end of a
    datagram. The link-fault counters are the channels' own (``Simulator.fault_stats``).
    """

    datagrams_in: int = 0
    bytes_in: int = 0
    flood_dropped: int = 0  # datagrams over the flood limit, dropped unparsed
    messages_in: int = 0
    bad_data: int = 0  # bad CRC, bad length, bytes that are no MAVLink, frames cut off at a datagram's end
    unknown: int = 0  # well-formed messages of ids the dialect does not know
    unsigned: int = 0  # signed link: unsigned or MAVLink 1 frames
    bad_signature: int = 0  # signed link: a signature that is not the key's
    replayed: int = 0  # signed link: a timestamp not newer than its stream's, or a new stream over a minute old
    rejected: int = 0  # valid messages whose handling failed (logged): one bad message never stops the link
    datagrams_out: int = 0
    messages_out: int = 0
    send_errors: int = 0  # e.g. ICMP port unreachable while nobody listens yet


@dataclass(frozen=True, slots=True)
class FloodLimit:
    """The most parsing one source may cause, per simulated second, as a token bucket holding ``burst_s`` seconds'
    worth: a datagram is parsed while both its datagram and byte allowances are positive, and then takes one datagram
    and its size (so one big datagram always gets through, and is paid back before the next).

    The peer (the locked client) has one allowance and everybody else shares another. The defaults are about three
    times what a client streaming signed setpoints at 250 Hz, plus heartbeats and commands, sends. Parsing and
    answering cost up to about 0.8 µs a byte (valid commands for another system, each answered FAILED), so at real
    time a flood costs at most a tenth of a core in parsing, on top of reading it (docs/faults.md, "Floods").
    """

    datagrams_per_s: float = 1000.0
    bytes_per_s: float = 64_000.0
    burst_s: float = 1.0

    def __post_init__(self) -> None:
        for name in ("datagrams_per_s", "bytes_per_s", "burst_s"):
            value = getattr(self, name)
            if not 0.0 < value < math.inf:
                raise ValueError(f"flood limit {name} must be a finite number > 0, got {value}")


DEFAULT_FLOOD_LIMIT = FloodLimit()


class _Allowance:
    """One source's token bucket of datagrams and bytes."""

    __slots__ = ("_limit", "bytes", "datagrams")

    def __init__(self, limit: FloodLimit) -> None:
        self._limit = limit
        self.datagrams = limit.datagrams_per_s * limit.burst_s
        self.bytes = limit.bytes_per_s * limit.burst_s

    def take(self, size: int) -> bool:
        if self.datagrams <= 0.0 or self.bytes <= 0.0:
            return False
        self.datagrams -= 1.0
        self.bytes -= size
        return True

    def refill(self, elapsed: float) -> None:
        limit = self._limit
        self.datagrams = min(limit.datagrams_per_s * limit.burst_s, self.datagrams + limit.datagrams_per_s * elapsed)
        self.bytes = min(limit.bytes_per_s * limit.burst_s, self.bytes + limit.bytes_per_s * elapsed)


class Endpoint(asyncio.DatagramProtocol):
    """One UDP MAVLink link. ``on_message(msg, address)`` is called for every valid message received.

    ``clock`` (s) times the flood limit and the link faults: the simulator passes its simulated time. :meth:`service`
    must be called regularly (each tick): it refills the flood allowances and releases delayed datagrams.
    ``on_arrival(datagram)``, given with uplink faults, sees each datagram as it arrives, before the faults.
    """

    def __init__(
        self,
        remote: Address,
        on_message: Callable[[mavlink.MAVLink_message, Address], None],
        sysid: int = 1,
        compid: int = 1,
        *,
        clock: Callable[[], float] = time.monotonic,
        signing: LinkSigning | None = None,
        faults: DuplexFaults | None = None,
        seed: int = 0,
        flood_limit: FloodLimit | None = DEFAULT_FLOOD_LIMIT,
        on_arrival: Callable[[bytes], None] | None = None,
    ) -> None:
        self.remote = remote
        self.peer: Address | None = None
        self.counters = LinkCounters()
        self._on_message = on_message
        self._on_arrival = on_arrival
        self._clock = clock
        self._packer = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self._parser = self._new_parser()
        self._signing = signing
        self._allowances: tuple[_Allowance, _Allowance] | None = None  # (the peer's, everybody else's)
        if flood_limit is not None:
            self._allowances = (_Allowance(flood_limit), _Allowance(flood_limit))
        self._serviced_at = clock()
        self._uplink: FaultyChannel | None = None
        self._downlink: FaultyChannel | None = None
        if faults is not None and faults.active:
            uplink, downlink = faults.channels(seed)
            self._uplink = uplink if faults.uplink.active else None
            self._downlink = downlink if faults.downlink.active else None
        self._marks: dict[bytes, None] = {}  # marked datagrams inside the faulty downlink
        self._marked_out = 0
        self.heartbeat_out = False
        """A HEARTBEAT has left the socket (a lossy downlink may lose the first ones): a client can have found the
        vehicle."""
        self._transport: asyncio.DatagramTransport | None = None
        self._sock: socket.socket | None = None

    async def open(self, host: str, port: int) -> None:
        """Bind ``host:port`` (0: any free port) and start receiving."""
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.bind((host, port))
            sock.setblocking(False)
            await asyncio.get_running_loop().create_datagram_endpoint(lambda: self, sock=sock)
        except BaseException:
            sock.close()
            raise
        self._sock = sock

    def close(self) -> None:
        if self._transport is not None:
            self._transport.close()

    def poll(self) -> bool:
        """Handle one datagram waiting in the socket, if there is one, without going through the event loop (the
        lockstep clock's fast path; the order of datagrams is the socket's either way)."""
        if self._sock is None or self._transport is None:
            return False
        try:
            data, addr = self._sock.recvfrom(_RECV_SIZE)
        except (BlockingIOError, InterruptedError):
            return False
        except OSError:
            self.counters.send_errors += 1  # a pending ICMP error surfaces here
            return True
        self.datagram_received(data, addr)
        return True

    def service(self) -> None:
        """Refill the flood allowances for the time passed, and deliver what the faulty channels have due."""
        now = self._clock()
        if self._allowances is not None:
            elapsed = now - self._serviced_at
            for allowance in self._allowances:
                allowance.refill(elapsed)
        self._serviced_at = now
        if self._uplink is not None:
            for data in self._uplink.due(now + _CLOCK_SLACK):
                self._parse(data, self.peer or self.remote)
        if self._downlink is not None:
            self._flush(now + _CLOCK_SLACK)

    def take_marked(self) -> int:
        """How many datagrams sent with ``mark=True`` have left the socket, unchanged, since the last call (a
        jittery downlink may release two at once)."""
        marked, self._marked_out = self._marked_out, 0
        return marked

    @property
    def fault_stats(self) -> tuple[ChannelStats, ChannelStats] | None:
        """``(uplink, downlink)`` counters of the link faults (a direction without faults counts nothing), or None
        without faults."""
        if self._uplink is None and self._downlink is None:
            return None
        return (
            self._uplink.stats if self._uplink is not None else ChannelStats(),
            self._downlink.stats if self._downlink is not None else ChannelStats(),
        )

    @staticmethod
    def _new_parser() -> mavlink.MAVLink:
        parser = mavlink.MAVLink(None)
        parser.robust_parsing = True
        return parser

    # --- asyncio protocol ----------------------------------------------------------------------------------------
    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self._transport = typing.cast(asyncio.DatagramTransport, transport)

    def connection_lost(self, exc: Exception | None) -> None:
        self._transport = None
        self._sock = None

    def error_received(self, exc: Exception) -> None:
        self.counters.send_errors += 1

    def datagram_received(self, data: bytes, addr: Address) -> None:
        counters = self.counters
        counters.datagrams_in += 1
        counters.bytes_in += len(data)
        if self.peer is None:
            self.peer = self.remote = addr
        allowances = self._allowances
        if allowances is not None:
            allowance = allowances[0] if addr == self.peer else allowances[1]
            if not allowance.take(len(data)):
                counters.flood_dropped += 1
                return
        uplink = self._uplink
        if uplink is None:
            self._parse(data, addr)
            return
        if self._on_arrival is not None:
            self._on_arrival(data)
        now = self._clock()
        uplink.submit(now, data)
        for delivered in uplink.due(now + _CLOCK_SLACK):
            self._parse(delivered, addr)

    def _parse(self, data: bytes, addr: Address) -> None:
        counters = self.counters
        parser = self._parser
        try:
            messages = parser.parse_buffer(data) or ()
        except mavlink.MAVError:  # robust parsing reports problems as BAD_DATA; this is belt and braces
            messages = ()
            counters.bad_data += 1
        if parser.buf_len():
            counters.bad_data += 1
            self._parser = self._new_parser()
        signing = self._signing
        for msg in messages:
            msg_id = msg.get_msgId()
            if msg_id == mavlink.MAVLINK_MSG_ID_BAD_DATA:
                counters.bad_data += 1
                continue
            if msg_id == mavlink.MAVLINK_MSG_ID_UNKNOWN:
                counters.unknown += 1
                continue
            if signing is not None:
                verdict = signing.check(msg.get_msgbuf(), msg_id, msg.get_srcSystem(), msg.get_srcComponent())
                if verdict is not Verdict.ACCEPTED:
                    if verdict is Verdict.UNSIGNED:
                        counters.unsigned += 1
                    elif verdict is Verdict.BAD_SIGNATURE:
                        counters.bad_signature += 1
                    else:
                        counters.replayed += 1
                    continue
            counters.messages_in += 1
            try:
                self._on_message(msg, addr)
            except Exception:
                counters.rejected += 1
                _log.exception("could not handle %s from %s:%d", msg.get_type(), *addr)

    # --- sending -------------------------------------------------------------------------------------------------
    @property
    def local_address(self) -> Address:
        assert self._transport is not None, "endpoint not open"
        return self._transport.get_extra_info("sockname")[:2]

    def send(self, messages: Iterable[mavlink.MAVLink_message], mark: bool = False) -> None:
        """Pack ``messages`` in order and send them to the peer (the default remote until one is heard). ``mark``
        tags the last datagram for :meth:`take_marked`."""
        if self._transport is None:
            return
        packer = self._packer
        if self._signing is not None:
            self._signing.arm(packer)
        datagrams: list[bytes] = []
        chunk = bytearray()
        sent = 0
        for msg in messages:
            frame = msg.pack(packer)
            packer.seq = (packer.seq + 1) & 0xFF
            if len(chunk) + len(frame) > MAX_DATAGRAM and chunk:
                datagrams.append(bytes(chunk))
                chunk = bytearray()
            chunk += frame
            sent += 1
        if chunk:
            datagrams.append(bytes(chunk))
        self.counters.messages_out += sent
        downlink = self._downlink
        if downlink is None:
            for data in datagrams:
                self._sendto(data)
            self._marked_out += mark and bool(datagrams)
            return
        now = self._clock()
        if mark and datagrams:
            marks = self._marks
            marks[datagrams[-1]] = None
            if len(marks) > _MAX_MARKS:
                del marks[next(iter(marks))]
        for data in datagrams:
            downlink.submit(now, data)
        self._flush(now + _CLOCK_SLACK)

    def _flush(self, now: float) -> None:
        """Send what the faulty downlink has delivered by ``now``."""
        downlink = self._downlink
        assert downlink is not None
        marks = self._marks
        for data in downlink.due(now):
            if marks and data in marks:
                del marks[data]
                self._marked_out += 1
            self._sendto(data)
        if marks and not downlink.pending:
            marks.clear()  # marked datagrams the link lost

    def _sendto(self, data: bytes) -> None:
        transport = self._transport
        if transport is None:
            return
        try:
            transport.sendto(data, self.remote)
            self.counters.datagrams_out += 1
            if not self.heartbeat_out:
                self.heartbeat_out = _holds_heartbeat(data)
        except OSError:
            self.counters.send_errors += 1


def _holds_heartbeat(data: bytes) -> bool:
    """Whether a datagram the endpoint packed holds a HEARTBEAT frame (by the frames' headers)."""
    i, n = 0, len(data)
    while i + 10 <= n and data[i] == mavlink.PROTOCOL_MARKER_V2:
        if data[i + 7] | data[i + 8] << 8 | data[i + 9] << 16 == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
            return True
        i += 12 + data[i + 1] + (13 if data[i + 2] & mavlink.MAVLINK_IFLAG_SIGNED else 0)
    return False
