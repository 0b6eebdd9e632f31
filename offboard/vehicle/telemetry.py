"""What the autopilot says: its latest telemetry, the control samples made from it, its STATUSTEXTs, and waits on them.

Each message keeps its vehicle timestamp and receive time; control samples pair attitude with position by the rule
in :mod:`offboard.link.telemetry`, per datagram. Only the autopilot's own component is listened to. The ``wait_*``
helpers raise :class:`VehicleTimeout` naming what was still missing.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import TypeVar

from pymavlink.dialects.v20.common import MAVLink_message

from offboard.link.queue import DropOldestQueue
from offboard.link.telemetry import (
    DEFAULT_MAX_SKEW_S,
    Attitude,
    ControlSample,
    ExtendedSysState,
    Heartbeat,
    HomePosition,
    LocalPosition,
    Pairing,
    StatusText,
    SysStatus,
    Verdict,
    decode_attitude,
    decode_extended_sys_state,
    decode_heartbeat,
    decode_home_position,
    decode_local_position,
    decode_status_text,
    decode_sys_status,
    pair_attitude,
    pair_position,
)
from offboard.link.transport import MavlinkLink

T = TypeVar("T")
Handler = Callable[[MAVLink_message, float], None]

_STATUS_TEXT_CHUNK = 50  # STATUSTEXT.text length; a shorter chunk ends a multi-chunk text
_TEXT_CHUNKS_MAX = 8  # chunks joined into one text at most (PX4's texts are up to 127 characters: 3 chunks)
_TEXTS_PENDING = 4  # unfinished multi-chunk texts held at once; the oldest is given up for a new one
_UNIT_TOLERANCE = 0.1  # largest |q·q - 1| taken for a unit quaternion (float32 rounding is 1e-7)
_STATUS_LOG = 32  # STATUSTEXTs kept for explaining refusals and timeouts


class VehicleTimeout(TimeoutError):
    """A ``wait_*`` helper gave up; the message says what was still missing."""


@dataclass(slots=True)
class VehicleCounters:
    """Live counts of the telemetry the vehicle used or rejected."""

    attitudes: int = 0
    positions: int = 0
    samples: int = 0
    old: int = 0  # delayed or out-of-order attitude / position, dropped
    superseded: int = 0  # attitudes followed by a newer one in the same datagram (only the newest is paired)
    unpaired: int = 0  # attitudes with no position within max_skew
    non_finite: int = 0  # attitude / position messages with NaN or infinite values or no unit quaternion, dropped
    status_texts: int = 0

    def as_dict(self) -> dict[str, int]:
        return dataclasses.asdict(self)


class Telemetry:
    """The latest telemetry of the autopilot found on ``link``, its control samples and its STATUSTEXTs."""

    def __init__(self, link: MavlinkLink, *, max_skew: float = DEFAULT_MAX_SKEW_S) -> None:
        self._link = link
        self.counters = VehicleCounters()
        self.heartbeat: Heartbeat | None = None
        self.attitude: Attitude | None = None
        self.position: LocalPosition | None = None
        self.sample: ControlSample | None = None
        self.sys_status: SysStatus | None = None
        self.extended_sys_state: ExtendedSysState | None = None
        self.home: HomePosition | None = None
        self.status_log: deque[StatusText] = deque(maxlen=_STATUS_LOG)
        self._max_skew = max_skew
        self._pairing = Pairing()
        self._datagram_attitude: Attitude | None = None  # the newest attitude of the datagram being handled
        self._sample_queues: list[DropOldestQueue[ControlSample]] = []
        self._text_queues: list[DropOldestQueue[StatusText]] = []
        self._text_chunks: dict[int, list[str]] = {}
        self._changed = asyncio.Event()
        self._dispatch: dict[str, Handler] = {
            "ATTITUDE_QUATERNION": self._on_attitude,
            "LOCAL_POSITION_NED": self._on_position,
            "HEARTBEAT": self._keep("heartbeat", decode_heartbeat),
            "SYS_STATUS": self._keep("sys_status", decode_sys_status),
            "EXTENDED_SYS_STATE": self._keep("extended_sys_state", decode_extended_sys_state),
            "HOME_POSITION": self._keep("home", decode_home_position),
            "STATUSTEXT": self._on_status_text,
        }
        self._unsubscribers = (
            link.subscribe(self._on_messages),
            link.on_connection_change(self._on_connection_change),
        )

    def handle(self, message_type: str, handler: Handler) -> None:
        """Give the autopilot's messages of ``message_type`` to ``handler`` too (the commands take COMMAND_ACK)."""
        self._dispatch[message_type] = handler

    def close(self) -> None:
        """Stop listening to the link and end every sample and STATUSTEXT stream."""
        for unsubscribe in self._unsubscribers:
            unsubscribe()
        for queue in (*self._sample_queues, *self._text_queues):
            queue.close()

    # -- state ------------------------------------------------------------------------------------------------

    @property
    def armed(self) -> bool:
        return self.heartbeat is not None and self.heartbeat.armed

    @property
    def mode(self) -> str | None:
        return self.heartbeat.mode if self.heartbeat is not None else None

    @property
    def on_ground(self) -> bool:
        """The autopilot's land detector says ON_GROUND (False before any EXTENDED_SYS_STATE)."""
        state = self.extended_sys_state
        return state is not None and state.landed == "ON_GROUND"

    def samples(self, maxsize: int = 1) -> DropOldestQueue[ControlSample]:
        """A new stream of control samples (``async for sample in telemetry.samples(): ...``). With the default
        ``maxsize`` 1 a slow consumer gets the newest sample and ``dropped`` counts the ones it missed."""
        return self._register(self._sample_queues, maxsize)

    def status_texts(self, maxsize: int = 64) -> DropOldestQueue[StatusText]:
        """A new stream of the autopilot's STATUSTEXT messages (multi-chunk texts joined)."""
        return self._register(self._text_queues, maxsize)

    @staticmethod
    def _register(queues: list[DropOldestQueue[T]], maxsize: int) -> DropOldestQueue[T]:
        queue: DropOldestQueue[T] = DropOldestQueue(maxsize)
        queues.append(queue)
        return queue

    # -- waiting ------------------------------------------------------------------------------------------------

    async def wait_armable(self, timeout: float = 60.0) -> SysStatus:
        """SYS_STATUS once pre-arm checks pass and gyro, accel and GPS are healthy (stock PX4 SITL: ~35 s)."""

        def armable() -> SysStatus | None:
            status = self.sys_status
            return status if status is not None and not status.arming_problems else None

        def failure() -> str:
            status = self.sys_status
            why = "; ".join(status.arming_problems) if status is not None else "no SYS_STATUS received"
            last = self.status_log[-1].text if self.status_log else None
            return f"not armable after {timeout:g} s: {why}" + (f"; last message: {last!r}" if last else "")

        return await self.wait_until(armable, timeout, failure)

    async def wait_disarmed(self, timeout: float = 10.0) -> Heartbeat:
        """The first HEARTBEAT that shows the vehicle disarmed."""

        def disarmed() -> Heartbeat | None:
            hb = self.heartbeat
            return hb if hb is not None and not hb.armed else None

        return await self.wait_until(disarmed, timeout, lambda: f"still armed after {timeout:g} s")

    async def wait_until(self, value: Callable[[], T | None], timeout: float, failure: Callable[[], str]) -> T:
        """``value()`` once it is not None, re-checked whenever non-sample state changes; VehicleTimeout after
        ``timeout`` s of the link's timeout clock (the vehicle's when stepping a lockstep simulator) with ``failure()``
        as the message."""
        clock = self._link.timeout_clock
        deadline = clock() + timeout
        while (result := value()) is None:
            remaining = deadline - clock()
            if remaining <= 0:
                raise VehicleTimeout(failure())
            with contextlib.suppress(TimeoutError):
                await self._link.wait_for(self._changed.wait(), remaining)
        return result

    def _notify(self) -> None:
        self._changed.set()
        self._changed = asyncio.Event()

    # -- message handling ---------------------------------------------------------------------------------------

    def _on_messages(self, messages: list[MAVLink_message], rx_time: float) -> None:
        """One datagram's messages: positions are taken as they come, and the newest attitude is paired once they
        are all in, so data the autopilot sent together is used together whatever its order."""
        autopilot = self._link.autopilot
        if autopilot is None:
            return
        self._datagram_attitude = None
        for msg in messages:
            if msg.get_srcComponent() == autopilot.component_id:
                handler = self._dispatch.get(msg.get_type())
                if handler is not None:
                    handler(msg, rx_time)
        if self._datagram_attitude is not None:
            self._pair(self._datagram_attitude)

    def _on_attitude(self, msg: MAVLink_message, rx_time: float) -> None:
        c = self.counters
        c.attitudes += 1
        att = decode_attitude(msg, rx_time)
        if att is None:
            c.non_finite += 1
            return
        if abs(sum(v * v for v in att.q) - 1.0) > _UNIT_TOLERANCE:
            # MAVLink sends unit quaternions; one far from unit (or whose norm over- or underflows) says nothing
            # trustworthy about the attitude.
            c.non_finite += 1
            return
        held = self._datagram_attitude
        if held is None or att.t > held.t:
            if held is not None:
                c.superseded += 1
            self._datagram_attitude = att
        else:
            c.old += 1

    def _pair(self, att: Attitude) -> None:
        c = self.counters
        self._pairing, sample, verdict = pair_attitude(self._pairing, att, self._max_skew)
        if verdict is Verdict.OLD:
            c.old += 1
            return
        self.attitude = att
        if sample is None:
            c.unpaired += 1
            return
        c.samples += 1
        self.sample = sample
        self._publish(self._sample_queues, sample)

    def _on_position(self, msg: MAVLink_message, rx_time: float) -> None:
        c = self.counters
        c.positions += 1
        pos = decode_local_position(msg, rx_time)
        if pos is None:
            c.non_finite += 1
            return
        self._pairing, verdict = pair_position(self._pairing, pos)
        if verdict is Verdict.OLD:
            c.old += 1
            return
        self.position = pos

    def _keep(self, attribute: str, decode: Callable[[MAVLink_message, float], object]) -> Handler:
        """The handler that decodes a message into ``attribute`` and wakes the waits: the state they watch."""

        def handle(msg: MAVLink_message, rx_time: float) -> None:
            setattr(self, attribute, decode(msg, rx_time))
            self._notify()

        return handle

    def _on_status_text(self, msg: MAVLink_message, rx_time: float) -> None:
        if msg.id:
            # A multi-chunk text: chunks share ``id``; a chunk shorter than the field ends it. Both the texts held
            # and their length are bounded, so an endless text or a stream of new ids cannot grow memory.
            chunks = self._text_chunks.get(msg.id)
            if chunks is None:
                if len(self._text_chunks) >= _TEXTS_PENDING:
                    del self._text_chunks[next(iter(self._text_chunks))]
                chunks = self._text_chunks[msg.id] = []
            chunks.append(msg.text)
            if len(msg.text) == _STATUS_TEXT_CHUNK and len(chunks) < _TEXT_CHUNKS_MAX:
                return
            text = decode_status_text(msg, rx_time, "".join(self._text_chunks.pop(msg.id)))
        else:
            text = decode_status_text(msg, rx_time)
        self.counters.status_texts += 1
        self.status_log.append(text)
        self._publish(self._text_queues, text)
        self._notify()

    @staticmethod
    def _publish(queues: list[DropOldestQueue[T]], item: T) -> None:
        for queue in queues:
            queue.put(item)
        if any(queue.closed for queue in queues):
            queues[:] = [queue for queue in queues if not queue.closed]

    def _on_connection_change(self, connected: bool) -> None:
        if connected and self._link.counters.link_losses:
            # After a loss the autopilot may have rebooted and restarted its clock: old times are no guide.
            self._pairing = Pairing()
        self._notify()


__all__ = ["Telemetry", "VehicleCounters", "VehicleTimeout"]
