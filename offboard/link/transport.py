"""The MAVLink 2 link on asyncio: find the autopilot, keep it alive with heartbeats, notice when it goes.

The bytes travel over a port (:mod:`offboard.link.ports`): UDP (``udpin``, ``udpout``), where one socket both
receives and sends, so a peer that replies to a datagram's source (PX4, MAVSDK) reaches us; or a byte stream, TCP
(``tcpout``, ``tcpin``) or a serial line (``serial``). A datagram is cut into frames by
:mod:`offboard.link.framing` on its own; a byte stream's reads go through a :class:`~offboard.link.framing.FrameStream`,
which holds back a frame that a read cut off until the next read completes it. Each frame is decoded by pymavlink:
garbage, bad checksums and truncated frames are counted as bad data and never an exception. Everything after the
framing is the same on every port.

The autopilot is the first system whose HEARTBEAT comes from component 1 with a vehicle type (not a GCS, onboard
controller, gimbal or ADS-B receiver) and a real autopilot (not MAV_AUTOPILOT_INVALID), the rule of pymavlink's
``mavutil`` and of MAVSDK's ``has_autopilot``; with ``autopilot_system_id`` it is the one with that system id, and
the heartbeats of other autopilots are counted and ignored (several vehicles on one link). Its system id is
remembered for the life of the link; messages from other systems are counted and dropped. Replies go to the address
the autopilot component last spoke from (on a stream, to its one connection). The link is lost when nothing has come
from the autopilot component for ``link_timeout`` (3 s, MAVSDK's heartbeat timeout) on the injected monotonic clock,
and recovered by the next message. Any message counts, not only the 1 Hz HEARTBEAT: on a lossy link (20 % loss)
three heartbeats in a row go missing every 125 s on average while hundreds of telemetry messages a second still
prove the autopilot is there, and a flight must not be ended for that.

With a ``signing_key`` (MAVLink 2 signing, :mod:`offboard.link.signing`) everything sent is signed, and whatever
is not signed with that key, or replays an older timestamp, is counted (``unsigned``, ``bad_signature``,
``replayed``) and ignored before anything else looks at it: it discovers nothing, keeps nothing alive, and never
reaches a subscriber.

A flood cannot take the control loop's turns: asyncio reads one datagram (or one stream read) per event-loop turn
(so no budget of our own is needed), and :mod:`~offboard.link.framing` rejects garbage at C speed, so the socket's
queue drains fast and genuine telemetry behind a flood is not held up for long.

The app identifies itself as system 1, component 191 (MAV_COMP_ID_ONBOARD_COMPUTER), type ONBOARD_CONTROLLER,
autopilot INVALID: a companion computer is a component *of the vehicle*, and PX4 only records onboard-controller
heartbeats from its own system id (``MavlinkReceiver::handle_message_heartbeat``: ``same_system``). Component 191
never clashes with the autopilot (1), whose own sysid/compid is the only source PX4 ignores commands from. MAVSDK's
companion-computer default is the same idea (1/195). A vehicle with another MAV_SYS_ID should get a matching
``system_id``; commands work either way, since PX4 checks only their target.

``forward`` endpoints (:mod:`offboard.link.forward`) relay ground stations to the autopilot through the link, frame
by frame and byte for byte, while the app flies.

Every datagram in and out is also handed to ``on_frame`` with its receive or send time, so a recorder can log the
exact bytes; on a byte stream each piece a read completes (a frame, or a run of bad bytes) is handed over on its own,
so that every record is whole frames as on UDP, and what the pieces hold, in order, is every byte received (but a
frame still unfinished when the link closes).
"""

from __future__ import annotations

import asyncio
import dataclasses
import time
from collections.abc import Awaitable, Callable, Sequence
from dataclasses import dataclass
from typing import Literal, Self, TypeVar

from pymavlink.dialects.v20 import common as mavlink
from pymavlink.dialects.v20.common import MAVLink_message

from offboard.link.forward import Forward
from offboard.link.framing import FrameStream, deframe
from offboard.link.lockstep import NOOP_TYPE_MASK, Stepper
from offboard.link.ports import Address, Handlers, LinkError, make_port
from offboard.link.signing import Check, MessageSigning
from offboard.link.url import AnyUrl, parse_link_url

T = TypeVar("T")
DEFAULT_SYSTEM_ID = 1
DEFAULT_COMPONENT_ID = mavlink.MAV_COMP_ID_ONBOARD_COMPUTER
HEARTBEAT_PERIOD_S = 1.0
LINK_TIMEOUT_S = 3.0
_TICK_S = 0.1  # how often heartbeat due-ness and link loss are checked

# HEARTBEAT types that are not a vehicle (pymavlink's mavutil list).
_NOT_VEHICLE_TYPES = frozenset(
    (mavlink.MAV_TYPE_GCS, mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_TYPE_GIMBAL, mavlink.MAV_TYPE_ADSB)
)

Clock = Callable[[], float]
MessageHandler = Callable[[list[MAVLink_message], float], None]


class NoPeerError(LinkError):
    """Nothing to send to yet: a udpin link learns its peer from the autopilot's first datagram, a TCP link needs
    its connection."""


@dataclass(frozen=True, slots=True)
class Frame:
    """One datagram (or, on a byte stream, one frame or run of bad bytes) exactly as it crossed the port; ``time``
    is the link clock at receive or send (s); ``address`` the peer's (a serial device's is ``(path, baud)``)."""

    time: float
    direction: Literal["rx", "tx"]
    data: bytes
    address: Address


@dataclass(frozen=True, slots=True)
class Autopilot:
    """The autopilot the link locked onto, from its first HEARTBEAT."""

    system_id: int
    component_id: int
    type: int
    autopilot: int


@dataclass(slots=True)
class LinkCounters:
    """Live counts of what the link saw and did. On a byte stream a "datagram" is one read or one write."""

    datagrams_in: int = 0
    datagrams_out: int = 0
    bytes_in: int = 0
    bytes_out: int = 0
    messages_in: int = 0  # decoded messages of any origin
    messages_out: int = 0
    bad_data: int = 0  # garbage, bad CRC or length, truncated frames
    unsigned: int = 0  # messages without a signature on a keyed link, dropped
    bad_signature: int = 0  # messages signed with another key (or forged) on a keyed link, dropped
    replayed: int = 0  # correctly signed messages not newer than their stream's newest, dropped
    unknown_messages: int = 0  # valid frames of message ids the dialect does not know
    before_discovery: int = 0  # messages dropped because no autopilot heartbeat had been seen yet
    foreign_system: int = 0  # messages from systems other than the autopilot's (other autopilots' heartbeats too)
    echoes: int = 0  # messages carrying our own sysid/compid
    socket_errors: int = 0  # e.g. ICMP port unreachable while the peer is down, a serial read error
    send_dropped: int = 0  # messages a backed-up byte stream could not take, not sent
    connections: int = 0  # byte-stream connections made (a reconnect or a new tcpin client adds one)
    link_losses: int = 0
    link_recoveries: int = 0

    def as_dict(self) -> dict[str, int]:
        return dataclasses.asdict(self)


def is_autopilot_heartbeat(msg: MAVLink_message) -> bool:
    """A HEARTBEAT from component 1 of a vehicle with a real autopilot."""
    return (
        msg.get_srcSystem() != 0
        and msg.get_srcComponent() == mavlink.MAV_COMP_ID_AUTOPILOT1
        and msg.type not in _NOT_VEHICLE_TYPES
        and msg.autopilot != mavlink.MAV_AUTOPILOT_INVALID
    )


class MavlinkLink:
    """``async with MavlinkLink("udpin://0.0.0.0:14540") as link: await link.wait_autopilot(10)``.

    ``url``: any form of :func:`~offboard.link.url.parse_link_url`. ``autopilot_system_id`` (1-255): fly the
    autopilot with that system id among several on the link (default: the first one heard). ``forward``: URLs of
    ground stations to relay (:mod:`offboard.link.forward`). ``clock`` (monotonic seconds) stamps every frame and
    message and drives heartbeats and link loss; tests inject one and call :meth:`poll` after moving it.
    ``lockstep``: the autopilot is a strict-lockstep simulator, stepped as :mod:`offboard.link.lockstep` says once
    :meth:`start_stepping` is called.
    """

    def __init__(
        self,
        url: AnyUrl | str,
        *,
        system_id: int = DEFAULT_SYSTEM_ID,
        component_id: int = DEFAULT_COMPONENT_ID,
        autopilot_system_id: int | None = None,
        forward: Sequence[AnyUrl | str] = (),
        clock: Clock = time.monotonic,
        heartbeat_period: float = HEARTBEAT_PERIOD_S,
        link_timeout: float = LINK_TIMEOUT_S,
        on_frame: Callable[[Frame], None] | None = None,
        signing_key: bytes | None = None,
        lockstep: bool = False,
    ) -> None:
        if autopilot_system_id is not None and not 1 <= autopilot_system_id <= 255:
            raise ValueError(f"autopilot_system_id {autopilot_system_id} is not 1-255")
        self.url = parse_link_url(url) if isinstance(url, str) else url
        self.system_id = system_id
        self.component_id = component_id
        self.autopilot_system_id = autopilot_system_id
        self.counters = LinkCounters()
        self.codec = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        """Builds outgoing messages (``link.codec.command_long_encode(...)``) and numbers them (and signs them)."""
        self._signing = MessageSigning(signing_key) if signing_key is not None else None
        if self._signing is not None:
            self._signing.attach(self.codec)
        self._decoder = mavlink.MAVLink(None)
        self._clock = clock
        self._heartbeat_period = heartbeat_period
        self._link_timeout = link_timeout
        self._on_frame = on_frame
        self._handlers: list[MessageHandler] = []
        self._connection_listeners: list[Callable[[bool], None]] = []
        self._port = make_port(self.url, Handlers(self.handle_datagram, self._error_received, self._stream_connection))
        self._stream = FrameStream() if self._port.stream else None
        self.forwards: tuple[Forward, ...] = tuple(
            Forward(parse_link_url(f) if isinstance(f, str) else f, self._relay_to_autopilot, self.now) for f in forward
        )
        """The forward endpoints, in the order given; each has its ``url`` and ``counters``."""
        self._ticker: asyncio.Task[None] | None = None
        self._peer: Address | None = None  # UDP: where the autopilot last spoke from (udpout: the URL's address)
        self._autopilot: Autopilot | None = None
        self._other_autopilots: set[int] = set()
        self._discovered = asyncio.Event()
        self._connected = False
        self._last_heard = -float("inf")
        self._next_heartbeat = -float("inf")
        self._stepper = (
            Stepper(self._handle_datagram, self._transmit, self._noop_setpoint, self._lockstep_heartbeat)
            if lockstep
            else None
        )
        if self._stepper is not None:
            self._handlers.append(self._stepper.on_messages)

    # -- lifecycle -------------------------------------------------------------------------------------------

    async def start(self) -> Self:
        """Open each forward endpoint, then the port (udpin, tcpin: listen on the URL's address; udpout: an
        ephemeral port; tcpout: start connecting; serial: open the device), and start heartbeats. The endpoints
        come first so that what the autopilot has already queued (a serial line's buffer) reaches them too."""
        opened = []
        try:
            for port in (*self.forwards, self._port):
                await port.open()
                opened.append(port)
        except LinkError:
            for port in reversed(opened):
                await port.close()
            raise
        if not self._port.stream:
            self._peer = self._port.peer
        self._ticker = asyncio.create_task(self._tick(), name=f"mavlink-link {self.url}")
        return self

    async def close(self) -> None:
        if self._stepper is not None:
            self._stepper.close()
        if self._ticker is not None:
            self._ticker.cancel()
            await asyncio.gather(self._ticker, return_exceptions=True)
            self._ticker = None
        for forward in self.forwards:
            await forward.close()
        await self._port.close()

    async def __aenter__(self) -> Self:
        return await self.start()

    async def __aexit__(self, *exc_info: object) -> None:
        await self.close()

    # -- what the link knows -----------------------------------------------------------------------------------

    @property
    def local_address(self) -> Address:
        """The bound address (UDP, tcpin), the connected socket's (tcpout), or ``(path, baud)`` (serial)."""
        return self._port.local_address

    @property
    def peer_address(self) -> Address | None:
        """Where messages go: on UDP the udpout address, then wherever the autopilot last spoke from; on a byte
        stream the connected peer (None while not connected)."""
        return self._port.peer if self._port.stream else self._peer

    @property
    def autopilot(self) -> Autopilot | None:
        return self._autopilot

    @property
    def other_autopilots(self) -> frozenset[int]:
        """System ids of the other autopilots whose heartbeats were heard and ignored."""
        return frozenset(self._other_autopilots)

    @property
    def connected(self) -> bool:
        """The autopilot component was heard within ``link_timeout`` (as of the last :meth:`poll` or message)."""
        return self._connected

    @property
    def last_heard(self) -> float:
        """Link-clock time of the last message from the autopilot component (-inf before the first)."""
        return self._last_heard

    @property
    def signed(self) -> bool:
        """MAVLink 2 signing is on: everything sent is signed and only correctly signed messages are used."""
        return self._signing is not None

    def now(self) -> float:
        """The link clock, s."""
        return self._clock()

    def heard(self) -> str:
        """What the link has heard, in words, for an error saying why no autopilot was found."""
        c = self.counters
        wanted = self.autopilot_system_id
        if wanted is not None and self._other_autopilots:
            others = ", ".join(str(s) for s in sorted(self._other_autopilots))
            return f"heard autopilot system ids {others}, not {wanted}"
        if c.datagrams_in:
            heard = f"{c.datagrams_in} datagrams, {c.messages_in} messages, none an autopilot HEARTBEAT"
            if c.bad_signature or c.unsigned:  # only counted on a keyed link
                heard += f"; {c.bad_signature + c.unsigned} were unsigned or signed with another key (check the key)"
            return heard
        return self._port.status() or "nothing received"

    async def wait_autopilot(self, timeout: float) -> Autopilot:
        """The autopilot, once its first heartbeat has arrived; LinkError after ``timeout`` s."""
        try:
            await asyncio.wait_for(self._discovered.wait(), timeout)
        except TimeoutError:
            which = "autopilot" if self.autopilot_system_id is None else f"autopilot {self.autopilot_system_id}"
            raise LinkError(f"no {which} on {self.url} within {timeout:g} s ({self.heard()})") from None
        assert self._autopilot is not None
        return self._autopilot

    def subscribe(self, handler: MessageHandler) -> Callable[[], None]:
        """Call ``handler(messages, rx_time)`` with each datagram's (each stream read's) messages from the
        autopilot's system, in order; returns an unsubscriber. A datagram is delivered whole so that what the
        autopilot sent together (a simulator's tick) can be used together."""
        self._handlers.append(handler)
        return lambda: self._handlers.remove(handler)

    def on_connection_change(self, listener: Callable[[bool], None]) -> Callable[[], None]:
        """Call ``listener(connected)`` when the link is lost or recovered (and on first discovery); returns an
        unsubscriber."""
        self._connection_listeners.append(listener)
        return lambda: self._connection_listeners.remove(listener)

    # -- sending -------------------------------------------------------------------------------------------------

    def start_stepping(self) -> None:
        """With ``lockstep``: the app is ready to step the simulator (:class:`~offboard.link.lockstep.Stepper`);
        otherwise nothing."""
        if self._stepper is not None:
            self._stepper.start()

    def send(self, msg: MAVLink_message) -> float:
        """Pack ``msg`` from our sysid/compid and send it to the peer; returns the send time (link clock). A byte
        stream that is backed up drops it (``send_dropped``). With ``lockstep`` a SET_ATTITUDE_TARGET goes out as
        the answer to the tick it is for, once the app has done everything else that tick caused."""
        if self._stepper is not None and self._stepper.hold(msg):  # held only for a tick the autopilot sent
            return self._clock()
        return self._transmit(msg)

    def _noop_setpoint(self) -> MAVLink_message | None:
        autopilot = self._autopilot
        if autopilot is None:
            return None
        return self.codec.set_attitude_target_encode(
            0, autopilot.system_id, autopilot.component_id, NOOP_TYPE_MASK, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, 0.0
        )

    def _transmit(self, msg: MAVLink_message) -> float:
        peer = self.peer_address
        if peer is None:
            if self._port.stream:
                raise NoPeerError(f"{self.url} is not connected: nothing to send to")
            raise NoPeerError(f"no autopilot has spoken on {self.url} yet: nothing to send to")
        if self._signing is not None:
            self._signing.stamp(self.codec)
        data = msg.pack(self.codec)
        self.codec.seq = (self.codec.seq + 1) % 256
        t = self._clock()
        c = self.counters
        if not self._port.write(data, peer):
            c.send_dropped += 1
            return t
        c.datagrams_out += 1
        c.bytes_out += len(data)
        c.messages_out += 1
        if self._on_frame is not None:
            self._on_frame(Frame(t, "tx", data, peer))
        return t

    def timeout_clock(self) -> float:
        """The clock the app's timeouts run on (s): the vehicle's with ``lockstep`` (:meth:`Stepper.now`), the event
        loop's otherwise."""
        if self._stepper is not None:
            return self._stepper.now()
        return asyncio.get_running_loop().time()

    async def wait_for(self, awaitable: Awaitable[T], timeout: float) -> T:
        """``asyncio.wait_for`` on :meth:`timeout_clock` (with ``lockstep``, :meth:`Stepper.wait_for`): what the
        app does after a timeout (a command's retry) then happens at the same tick at any speed."""
        if self._stepper is not None:
            return await self._stepper.wait_for(awaitable, timeout)
        return await asyncio.wait_for(awaitable, timeout)

    def poll(self) -> None:
        """Send the heartbeat if it is due (with ``lockstep``, the stepper sends it on the vehicle's clock) and
        check for link loss, on the link clock (run every 0.1 s)."""
        now = self._clock()
        if self._stepper is None and self.peer_address is not None and now >= self._next_heartbeat:
            self._send_heartbeat(now)
        if self._connected and now - self._last_heard > self._link_timeout:
            self.counters.link_losses += 1
            self._set_connected(False)

    def _lockstep_heartbeat(self) -> None:
        if self.peer_address is not None:
            self._send_heartbeat(self._clock())

    def _send_heartbeat(self, now: float) -> None:
        self._next_heartbeat = now + self._heartbeat_period
        self.send(
            self.codec.heartbeat_encode(
                mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE
            )
        )

    async def _tick(self) -> None:
        while True:
            self.poll()
            await asyncio.sleep(_TICK_S)

    def _relay_to_autopilot(self, data: bytes) -> bool:
        """A forward endpoint's frames, to the autopilot as they are (not recorded: they are not the app's)."""
        peer = self.peer_address
        return peer is not None and self._port.write(data, peer)

    # -- receiving -----------------------------------------------------------------------------------------------

    def handle_datagram(self, data: bytes, address: Address) -> None:
        """Take one datagram (on a byte stream: one read) as if it had just arrived from ``address`` (what the port
        calls); never raises for anything in ``data``. With ``lockstep``, in turn, once the app is done with the
        ones before it."""
        if self._stepper is not None:
            self._stepper.arrive(data, address)
        else:
            self._handle_datagram(data, address)

    def _handle_datagram(self, data: bytes, address: Address) -> None:
        now = self._clock()
        c = self.counters
        c.datagrams_in += 1
        c.bytes_in += len(data)
        pieces, frames, bad = deframe(self._stream, data)
        if self._on_frame is not None:
            for piece in pieces:
                self._on_frame(Frame(now, "rx", piece, address))
        c.bad_data += bad
        if frames:
            for forward in self.forwards:
                forward.to_gcs(frames)
        accepted = []
        for frame in frames:
            try:
                msg = self._decoder.decode(bytearray(frame))
            except mavlink.MAVError:  # a checksummed frame whose payload still does not decode
                c.bad_data += 1
                continue
            if self._accept(msg, address, now):
                accepted.append(msg)
        if accepted:
            for handler in self._handlers:
                handler(accepted, now)

    def _accept(self, msg: MAVLink_message, address: Address, now: float) -> bool:
        """Count ``msg``, learn from it (discovery, peer address, liveness), and say whether it is the autopilot's."""
        c = self.counters
        kind = msg.get_type()
        c.messages_in += 1
        sysid = msg.get_srcSystem()
        compid = msg.get_srcComponent()
        if self._signing is not None and not self._authentic(msg, sysid, compid):
            return False
        if kind.startswith("UNKNOWN_"):
            c.unknown_messages += 1
            return False
        if sysid == self.system_id and compid == self.component_id:
            c.echoes += 1
            return False
        autopilot = self._autopilot
        if autopilot is None:
            wanted = self.autopilot_system_id
            if wanted is not None and sysid != wanted:
                return self._foreign(msg, kind, sysid)
            if kind != "HEARTBEAT" or not is_autopilot_heartbeat(msg):
                c.before_discovery += 1
                return False
            autopilot = self._autopilot = Autopilot(sysid, compid, msg.type, msg.autopilot)
            self._discovered.set()
        elif sysid != autopilot.system_id:
            return self._foreign(msg, kind, sysid)
        if compid == autopilot.component_id:
            self._peer = address
            self._last_heard = now
            if not self._connected:
                if self.counters.link_losses:
                    self.counters.link_recoveries += 1
                # Answer at once so that an autopilot waiting for a partner (PX4 locks onto its first sender)
                # does not wait for the next tick.
                self._send_heartbeat(now)
                self._set_connected(True)
        return True

    def _foreign(self, msg: MAVLink_message, kind: str, sysid: int) -> bool:
        """Count a message of another system (and note it if it is another autopilot); it is not ours."""
        self.counters.foreign_system += 1
        if kind == "HEARTBEAT" and is_autopilot_heartbeat(msg):
            self._other_autopilots.add(sysid)
        return False

    def _authentic(self, msg: MAVLink_message, sysid: int, compid: int) -> bool:
        assert self._signing is not None
        verdict = self._signing.check(msg.get_msgbuf(), sysid, compid)
        if verdict is Check.OK:
            return True
        c = self.counters
        if verdict is Check.UNSIGNED:
            c.unsigned += 1
        elif verdict is Check.BAD_SIGNATURE:
            c.bad_signature += 1
        else:
            c.replayed += 1
        return False

    def _set_connected(self, connected: bool) -> None:
        self._connected = connected
        for listener in self._connection_listeners:
            listener(connected)

    def _error_received(self, exc: OSError) -> None:
        self.counters.socket_errors += 1

    def _stream_connection(self, address: Address | None) -> None:
        """A byte stream's connection came up (``address``) or went (None): a frame the old one left half sent
        must not be completed by the new one's bytes."""
        assert self._stream is not None
        self._stream.reset()
        if address is not None:
            self.counters.connections += 1
            self._next_heartbeat = -float("inf")  # introduce ourselves on the new connection at the next tick


__all__ = ["Autopilot", "Frame", "LinkCounters", "LinkError", "MavlinkLink", "NoPeerError", "is_autopilot_heartbeat"]
