"""The vehicle as the app sees it through a MAVLink link: latest telemetry, control samples, commands with acks.

Telemetry keeps each message's vehicle timestamp and receive time; control samples pair attitude with position by
the rule in :mod:`offboard.link.telemetry`. Commands are COMMAND_LONGs retried as MAVSDK does
(:mod:`offboard.link.commands`: four tries, 0.5 s apart). If all four go unanswered while the autopilot is heard all
the same, the link is losing datagrams rather than the autopilot ignoring the command, so the exchange is repeated,
up to :data:`LOSSY_LINK_EXCHANGES` in all: on a link that loses 20 % each way one exchange fails 1.7 % of the time,
three fail together 5e-6 of the time. A silent autopilot still fails after four tries. A refusal raises
:class:`CommandRefused` with the autopilot's own words when it said any (PX4 explains refusals in a STATUSTEXT). The
``wait_*`` helpers raise :class:`VehicleTimeout` naming what was still missing.

The vehicle does not own the link: ``async with MavlinkLink(url) as link: vehicle = Vehicle(link)``.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import math
from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import TypeVar

from pymavlink.dialects.v20 import common as mavlink
from pymavlink.dialects.v20.common import MAVLink_message

from offboard.geometry import Quat, Vec3
from offboard.link import px4
from offboard.link.commands import COMMAND_RETRIES, COMMAND_TIMEOUT_S, Ack, CommandSender, CommandTimeout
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
    TelemetryRecord,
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
from offboard.link.transport import Autopilot, LinkError, MavlinkLink

T = TypeVar("T")

TELEMETRY_STREAMS: tuple[tuple[int, float], ...] = (
    (mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, 250.0),
    (mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 250.0),
    (mavlink.MAVLINK_MSG_ID_SYS_STATUS, 5.0),
    (mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 5.0),
    (mavlink.MAVLINK_MSG_ID_HOME_POSITION, 1.0),
    (mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, 50.0),
)
"""(message id, Hz) asked of the autopilot. PX4 caps each stream at its topic's update rate, so 250 Hz means "as
fast as you have it". HEARTBEAT (fixed 1 Hz; PX4 answers FAILED) and STATUSTEXT (sent on events) are not requested.
HIL_STATE_QUATERNION is the simulator's ground truth in PX4 SITL (its GROUND_TRUTH stream) and in sitl_stub, kept
in the log for the error against truth (:mod:`offboard.log.truth`); a real vehicle accepts it and sends nothing."""

_STATUS_TEXT_CHUNK = 50  # STATUSTEXT.text length; a shorter chunk ends a multi-chunk text
_TEXT_CHUNKS_MAX = 8  # chunks joined into one text at most (PX4's texts are up to 127 characters: 3 chunks)
_TEXTS_PENDING = 4  # unfinished multi-chunk texts held at once; the oldest is given up for a new one
_UNIT_TOLERANCE = 0.1  # largest |q·q - 1| taken for a unit quaternion (float32 rounding is 1e-7)
_STATUS_LOG = 32  # STATUSTEXTs kept for explaining refusals and timeouts
_REFUSAL_TEXT_WAIT_S = 0.3  # PX4 may send its STATUSTEXT reason just after the ack
LOSSY_LINK_EXCHANGES = 3
"""Exchanges of four tries each a command gets while the autopilot is heard during every one of them."""


class CommandRefused(Exception):
    """The autopilot acknowledged a command with anything but ACCEPTED: ``"arm: TEMPORARILY_REJECTED (why)"``."""

    def __init__(self, label: str, result: int, reason: str) -> None:
        super().__init__(f"{label}: {px4.result_name(result)} ({reason})")
        self.label = label
        self.result = result
        self.reason = reason


class VehicleTimeout(TimeoutError):
    """A ``wait_*`` helper gave up; the message says what was still missing."""


@dataclass(frozen=True, slots=True)
class StreamRequest:
    """The autopilot's answer to one SET_MESSAGE_INTERVAL: ``result`` is ACCEPTED, a refusal's name, or TIMEOUT."""

    message: str
    message_id: int
    rate_hz: float
    result: str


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


class Vehicle:
    """Telemetry state, control samples and commands of the autopilot found on ``link``."""

    def __init__(
        self,
        link: MavlinkLink,
        *,
        max_skew: float = DEFAULT_MAX_SKEW_S,
        command_timeout: float = COMMAND_TIMEOUT_S,
        command_retries: int = COMMAND_RETRIES,
    ) -> None:
        self.link = link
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
        self._commands = CommandSender(link, timeout=command_timeout, retries=command_retries)
        self._command_tries = command_retries + 1
        self._command_timeout = command_timeout
        self._pairing = Pairing()
        self._datagram_attitude: Attitude | None = None  # the newest attitude of the datagram being handled
        self._sample_queues: list[DropOldestQueue[ControlSample]] = []
        self._text_queues: list[DropOldestQueue[StatusText]] = []
        self._text_chunks: dict[int, list[str]] = {}
        self._changed = asyncio.Event()
        self._dispatch: dict[str, Callable[[MAVLink_message, float], None]] = {
            "ATTITUDE_QUATERNION": self._on_attitude,
            "LOCAL_POSITION_NED": self._on_position,
            "HEARTBEAT": self._on_heartbeat,
            "SYS_STATUS": self._on_sys_status,
            "EXTENDED_SYS_STATE": self._on_extended_sys_state,
            "HOME_POSITION": self._on_home_position,
            "STATUSTEXT": self._on_status_text,
            "COMMAND_ACK": self._commands.handle_ack,
        }
        self._unsubscribers = (
            link.subscribe(self._on_messages),
            link.on_connection_change(self._on_connection_change),
        )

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

    def age(self, record: TelemetryRecord) -> float:
        """Seconds since ``record`` arrived, on the link clock."""
        return self.link.now() - record.rx_time

    def samples(self, maxsize: int = 1) -> DropOldestQueue[ControlSample]:
        """A new stream of control samples (``async for sample in vehicle.samples(): ...``). With the default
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

    # -- telemetry ----------------------------------------------------------------------------------------------

    async def set_message_interval(self, message_id: int, rate_hz: float | None) -> Ack:
        """Ask for ``message_id`` at ``rate_hz`` (None: the autopilot's default; 0: stop it); CommandRefused if
        the autopilot says no (PX4: FAILED for HEARTBEAT or an unknown id)."""
        return await self.command(*_interval_command(message_id, rate_hz))

    async def request_telemetry(
        self, streams: Iterable[tuple[int, float]] = TELEMETRY_STREAMS
    ) -> tuple[StreamRequest, ...]:
        """Ask for each (message id, Hz) in turn; refusals and timeouts are reported in the result, not raised."""
        answers = []
        for message_id, rate_hz in streams:
            label, command, *params = _interval_command(message_id, rate_hz)
            try:
                result = (await self._send_command(label, command, params)).result_name
            except CommandTimeout:
                result = "TIMEOUT"
            answers.append(StreamRequest(_message_name(message_id), message_id, rate_hz, result))
        return tuple(answers)

    async def request_message(self, message_id: int) -> str:
        """MAV_CMD_REQUEST_MESSAGE: the autopilot sends ``message_id`` once (PX4: before its ack). The answer's name
        (ACCEPTED, a refusal, or TIMEOUT), not raised: what is asked for this way is kept in the log, not used."""
        try:
            ack = await self._send_command(
                f"request {_message_name(message_id)}", mavlink.MAV_CMD_REQUEST_MESSAGE, (message_id,)
            )
        except CommandTimeout:
            return "TIMEOUT"
        return ack.result_name

    # -- commands -----------------------------------------------------------------------------------------------

    async def command(self, label: str, command: int, *params: float | None) -> Ack:
        """COMMAND_LONG ``command`` (params 1-7, None or missing = NaN); CommandRefused unless ACCEPTED,
        CommandTimeout if never acknowledged."""
        ack = await self._send_command(label, command, params)
        if ack.result != mavlink.MAV_RESULT_ACCEPTED:
            raise CommandRefused(label, ack.result, await self._refusal_reason(ack))
        return ack

    async def _send_command(self, label: str, command: int, params: tuple[float | None, ...]) -> Ack:
        """The command's final ack, repeating the whole exchange while the autopilot was heard during it."""
        exchange = 0
        while True:
            exchange += 1
            started = self.link.now()
            try:
                return await self._commands.send(label, command, params)
            except CommandTimeout:
                heard = self.link.last_heard > started
                if exchange == 1 and not heard:
                    raise
                if not heard or exchange == LOSSY_LINK_EXCHANGES:
                    break
        raise CommandTimeout(
            f"{label}: no COMMAND_ACK from the autopilot after {exchange * self._command_tries} tries of "
            f"{self._command_timeout:g} s, though it was heard meanwhile (a lossy link?)"
        )

    async def arm(self, *, force: bool = False) -> Ack:
        """MAV_CMD_COMPONENT_ARM_DISARM 1; ``force`` (param2 21196) skips PX4's pre-arm checks."""
        return await self.command("arm", mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, 21196 if force else None)

    async def disarm(self, *, force: bool = False) -> Ack:
        """MAV_CMD_COMPONENT_ARM_DISARM 0; ``force`` (param2 21196) disarms even in the air."""
        return await self.command("disarm", mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196 if force else None)

    async def set_mode(self, mode: str) -> Ack:
        """MAV_CMD_DO_SET_MODE to a PX4 mode by name (``"OFFBOARD"``, ``"AUTO.LOITER"``, alias ``"HOLD"``...);
        param1 = CUSTOM_MODE_ENABLED | SAFETY_ARMED if armed, as MAVSDK sends it. ValueError for an unknown name."""
        name = px4.mode_name(mode)
        main, sub = px4.MODES[name]
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mavlink.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0)
        return await self.command(f"set mode {name}", mavlink.MAV_CMD_DO_SET_MODE, base, main, sub)

    async def hold(self) -> Ack:
        """Switch to AUTO.LOITER (PX4's Hold)."""
        return await self.set_mode("AUTO.LOITER")

    async def takeoff(self, altitude_amsl: float | None = None) -> Ack:
        """MAV_CMD_NAV_TAKEOFF; without an altitude PX4 climbs MIS_TAKEOFF_ALT (2.5 m) above home."""
        return await self.command("takeoff", mavlink.MAV_CMD_NAV_TAKEOFF, *([None] * 6), altitude_amsl)

    async def land(self) -> Ack:
        """MAV_CMD_NAV_LAND where the vehicle is."""
        return await self.command("land", mavlink.MAV_CMD_NAV_LAND)

    def send_attitude_target(self, time_boot_ms: int, q: Quat, rates: Vec3, thrust: float, type_mask: int) -> float:
        """SET_ATTITUDE_TARGET to the autopilot; returns the send time (link clock). ``q`` (w, x, y, z) body FRD ->
        NED, ``rates`` body FRD rad/s, ``thrust`` normalised; ``type_mask`` bits mark fields to ignore (7: attitude
        + thrust, 128: rates + thrust). ValueError if a field that is not ignored is not finite."""
        if not 0 <= type_mask <= 0xFF:
            raise ValueError(f"type_mask {type_mask} is not a uint8")
        used = [] if type_mask & mavlink.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE else list(q)
        used += [r for bit, r in zip((1, 2, 4), rates, strict=True) if not type_mask & bit]
        if not type_mask & mavlink.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE:
            used.append(thrust)
        if not all(math.isfinite(v) for v in used):
            raise ValueError(f"SET_ATTITUDE_TARGET with non-finite values: q={q}, rates={rates}, thrust={thrust}")
        autopilot = self._require_autopilot("SET_ATTITUDE_TARGET")
        msg = self.link.codec.set_attitude_target_encode(
            int(time_boot_ms) & 0xFFFFFFFF,
            autopilot.system_id,
            autopilot.component_id,
            type_mask,
            list(q),
            rates[0],
            rates[1],
            rates[2],
            thrust,
        )
        return self.link.send(msg)

    def _require_autopilot(self, what: str) -> Autopilot:
        autopilot = self.link.autopilot
        if autopilot is None:
            raise LinkError(f"{what}: no autopilot found yet on {self.link.url}")
        return autopilot

    async def _refusal_reason(self, ack: Ack) -> str:
        def since_sent() -> StatusText | None:
            # The most severe text since the command went out, the latest of those: PX4 sends its reasons as
            # CRITICAL ("Arming denied: ..."), above the INFO chatter that may come with them.
            recent = [s for s in self.status_log if s.rx_time >= ack.sent_at]
            return min(reversed(recent), key=lambda s: s.severity) if recent else None

        try:
            text = await self._wait_until(since_sent, _REFUSAL_TEXT_WAIT_S, lambda: "")
            return text.text
        except VehicleTimeout:
            return px4.result_meaning(ack.result)

    # -- waiting ------------------------------------------------------------------------------------------------

    async def wait_heartbeat(self, timeout: float = 10.0) -> Heartbeat:
        """The autopilot's latest HEARTBEAT, once one has arrived."""
        try:
            await self.link.wait_autopilot(timeout)
        except LinkError as exc:
            raise VehicleTimeout(str(exc)) from None
        return await self._wait_until(lambda: self.heartbeat, timeout, lambda: "no HEARTBEAT from the autopilot")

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

        return await self._wait_until(armable, timeout, failure)

    async def wait_mode(self, mode: str, timeout: float = 5.0) -> Heartbeat:
        """The HEARTBEAT that first shows ``mode`` (a PX4 mode name or alias)."""
        name = px4.mode_name(mode)
        return await self._wait_heartbeat_where(
            lambda hb: hb.mode == name, timeout, lambda: f"mode is {self.mode} after {timeout:g} s, not {name}"
        )

    async def wait_armed(self, timeout: float = 5.0) -> Heartbeat:
        return await self._wait_heartbeat_where(
            lambda hb: hb.armed, timeout, lambda: f"still disarmed after {timeout:g} s"
        )

    async def wait_disarmed(self, timeout: float = 10.0) -> Heartbeat:
        return await self._wait_heartbeat_where(
            lambda hb: not hb.armed, timeout, lambda: f"still armed after {timeout:g} s"
        )

    async def wait_landed(self, timeout: float = 60.0) -> ExtendedSysState:
        """EXTENDED_SYS_STATE once it says ON_GROUND."""

        def landed() -> ExtendedSysState | None:
            state = self.extended_sys_state
            return state if state is not None and state.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND else None

        def failure() -> str:
            state = self.extended_sys_state
            return f"not landed after {timeout:g} s: " + (state.landed if state else "no EXTENDED_SYS_STATE received")

        return await self._wait_until(landed, timeout, failure)

    async def _wait_heartbeat_where(
        self, predicate: Callable[[Heartbeat], bool], timeout: float, failure: Callable[[], str]
    ) -> Heartbeat:
        def matching() -> Heartbeat | None:
            hb = self.heartbeat
            return hb if hb is not None and predicate(hb) else None

        return await self._wait_until(matching, timeout, failure)

    async def _wait_until(self, value: Callable[[], T | None], timeout: float, failure: Callable[[], str]) -> T:
        """``value()`` once it is not None, re-checked whenever non-sample state changes; VehicleTimeout after
        ``timeout`` s with ``failure()`` as the message."""
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout
        while (result := value()) is None:
            remaining = deadline - loop.time()
            if remaining <= 0:
                raise VehicleTimeout(failure())
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self._changed.wait(), remaining)
        return result

    def _notify(self) -> None:
        self._changed.set()
        self._changed = asyncio.Event()

    # -- message handling ---------------------------------------------------------------------------------------

    def _on_messages(self, messages: list[MAVLink_message], rx_time: float) -> None:
        """One datagram's messages: positions are taken as they come, and the newest attitude is paired once they
        are all in, so data the autopilot sent together is used together whatever its order."""
        autopilot = self.link.autopilot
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

    def _on_heartbeat(self, msg: MAVLink_message, rx_time: float) -> None:
        self.heartbeat = decode_heartbeat(msg, rx_time)
        self._notify()

    def _on_sys_status(self, msg: MAVLink_message, rx_time: float) -> None:
        self.sys_status = decode_sys_status(msg, rx_time)
        self._notify()

    def _on_extended_sys_state(self, msg: MAVLink_message, rx_time: float) -> None:
        self.extended_sys_state = decode_extended_sys_state(msg, rx_time)
        self._notify()

    def _on_home_position(self, msg: MAVLink_message, rx_time: float) -> None:
        self.home = decode_home_position(msg, rx_time)
        self._notify()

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
        if connected and self.link.counters.link_losses:
            # After a loss the autopilot may have rebooted and restarted its clock: old times are no guide.
            self._pairing = Pairing()
        self._notify()


def _interval_command(message_id: int, rate_hz: float | None) -> tuple[str, int, int, int]:
    """(label, command, params) of MAV_CMD_SET_MESSAGE_INTERVAL: interval µs, 0 = default, -1 = stop."""
    interval_us = 0 if rate_hz is None else -1 if rate_hz == 0 else round(1e6 / rate_hz)
    return f"set {_message_name(message_id)} rate", mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, message_id, interval_us


def _message_name(message_id: int) -> str:
    cls = mavlink.mavlink_map.get(message_id)
    return cls.msgname if cls is not None else f"message {message_id}"
