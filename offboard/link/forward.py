"""Relaying a ground station to the autopilot through the app's link (``offboard fly --forward URL``).

Every MAVLink frame that comes from the autopilot's side of the link goes out to each forward endpoint, and every
frame that comes in from an endpoint goes to the autopilot, byte for byte: nothing is decoded, re-encoded, re-signed
or filtered by system, so a ground station sees every vehicle on the link and signs its own traffic with its own
key. The app's own traffic (heartbeats, commands, setpoints) is not sent to the endpoints, and the ground station's
traffic is not read by the app: an ack the autopilot sends for a ground station's command comes back through the
link like any other message, and :mod:`offboard.link.commands` tells it apart by its target.

What is relayed is whole frames (:mod:`offboard.link.framing`), in the order they came: a datagram's frames go out
together as one datagram, a byte stream's as each read completes them. Bytes that are not a frame (line noise, a
frame cut off at the end of a datagram) are counted and not relayed, because on a byte stream a piece of a frame
written between two of the app's frames would cost the receiver the next whole frame.

An endpoint is any link URL. ``udpout://GCS_HOST:14550`` sends to a ground station listening there (QGroundControl's
default); ``udpin://0.0.0.0:14550`` waits for one to speak and answers wherever it last spoke from; ``tcpin`` takes a
ground station connecting over TCP; ``serial`` a radio. Until an endpoint has somebody to send to (udpin before the
ground station spoke, tcpin without a client) what it would send is counted as dropped, as it is when the autopilot
is not known yet for what comes from the endpoint.

``ForwardCounters`` per endpoint, for the flight summary: frames and bytes each way, frames dropped each way, bad
stretches from the endpoint, socket errors. The one thing read of the ground station's traffic is who sent the last
command (:class:`CommandSeen`, from the frame's header alone): when the vehicle is taken from the app, that says
which ground station did it.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass

from offboard.link.framing import FrameStream, deframe
from offboard.link.ports import Address, Handlers, Port, make_port
from offboard.link.url import AnyUrl


@dataclass(slots=True)
class ForwardCounters:
    """What one endpoint relayed; "to_gcs" is autopilot -> endpoint, "from_gcs" endpoint -> autopilot."""

    to_gcs_frames: int = 0
    to_gcs_bytes: int = 0
    to_gcs_dropped: int = 0  # frames with nobody to send them to (or a backed-up stream)
    from_gcs_frames: int = 0
    from_gcs_bytes: int = 0
    from_gcs_dropped: int = 0  # frames that could not go to the autopilot (not known yet, or a backed-up stream)
    from_gcs_bad: int = 0  # stretches of bytes from the endpoint that were no frame, not relayed
    errors: int = 0  # socket errors (e.g. ICMP port unreachable: no ground station listening)

    def as_dict(self) -> dict[str, int]:
        return dataclasses.asdict(self)


_COMMAND_IDS = {76: "COMMAND_LONG", 75: "COMMAND_INT", 11: "SET_MODE"}


@dataclass(frozen=True, slots=True)
class CommandSeen:
    """A command frame relayed from the ground station: its source system and component, message name, and when
    (the link clock, s)."""

    system: int
    component: int
    message: str
    at: float


def command_source(frame: bytes) -> tuple[int, int, str] | None:
    """(system, component, message) of a MAVLink 1 or 2 frame carrying a command (COMMAND_LONG, COMMAND_INT,
    SET_MODE), read from its header; None for any other frame."""
    if frame[0] == 0xFD and len(frame) >= 10:
        sysid, compid, msgid = frame[5], frame[6], frame[7] | frame[8] << 8 | frame[9] << 16
    elif frame[0] == 0xFE and len(frame) >= 6:
        sysid, compid, msgid = frame[3], frame[4], frame[5]
    else:
        return None
    name = _COMMAND_IDS.get(msgid)
    return None if name is None else (sysid, compid, name)


class Forward:
    """One forward endpoint. ``to_autopilot(data)`` sends whole frames to the autopilot and says whether they went;
    ``now`` is the link clock, for :attr:`last_command`."""

    def __init__(self, url: AnyUrl, to_autopilot: Callable[[bytes], bool], now: Callable[[], float]) -> None:
        self.url = url
        self.counters = ForwardCounters()
        self.last_command: CommandSeen | None = None
        self._now = now
        self._to_autopilot = to_autopilot
        self._port: Port = make_port(url, Handlers(self._received, self._error, self._connection))
        self._stream = FrameStream() if self._port.stream else None
        self._gcs: Address | None = None  # udpin: where the ground station last spoke from

    async def open(self) -> None:
        await self._port.open()

    async def close(self) -> None:
        await self._port.close()

    @property
    def local_address(self) -> Address:
        return self._port.local_address

    def to_gcs(self, frames: list[bytes]) -> None:
        """Send ``frames`` (from the autopilot's side) to the endpoint, as one write."""
        c = self.counters
        data = b"".join(frames)
        if self._port.write(data, self._gcs or self._port.peer):
            c.to_gcs_frames += len(frames)
            c.to_gcs_bytes += len(data)
        else:
            c.to_gcs_dropped += len(frames)

    def _received(self, data: bytes, address: Address) -> None:
        if not self._port.stream:
            self._gcs = address
        _, frames, bad = deframe(self._stream, data)
        c = self.counters
        c.from_gcs_bad += bad
        if not frames:
            return
        for frame in frames:
            source = command_source(frame)
            if source is not None:
                self.last_command = CommandSeen(*source, self._now())
        joined = b"".join(frames)
        if self._to_autopilot(joined):
            c.from_gcs_frames += len(frames)
            c.from_gcs_bytes += len(joined)
        else:
            c.from_gcs_dropped += len(frames)

    def _error(self, exc: OSError) -> None:
        self.counters.errors += 1

    def _connection(self, address: Address | None) -> None:
        if self._stream is not None:
            self._stream.reset()


__all__ = ["CommandSeen", "Forward", "ForwardCounters", "command_source"]
