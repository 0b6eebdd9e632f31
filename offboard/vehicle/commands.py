"""What the app asks of the autopilot: COMMAND_LONGs with their acks, telemetry stream requests among them.

Commands are retried as MAVSDK does (:mod:`offboard.link.commands`: four tries, 0.5 s apart). If all four go
unanswered while the autopilot is heard all the same, the link is losing datagrams rather than the autopilot ignoring
the command, so the exchange is repeated, up to :data:`LOSSY_LINK_EXCHANGES` in all: on a link that loses 20 % each
way one exchange fails 1.7 % of the time, three fail together 5e-6 of the time. A silent autopilot still fails after
four tries. A refusal raises :class:`CommandRefused` with the autopilot's own words when it said any (PX4 explains
refusals in a STATUSTEXT, which the telemetry keeps).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from offboard.link import px4
from offboard.link.commands import COMMAND_RETRIES, COMMAND_TIMEOUT_S, Ack, CommandSender, CommandTimeout
from offboard.link.telemetry import StatusText
from offboard.link.transport import MavlinkLink
from offboard.vehicle.telemetry import Telemetry, VehicleTimeout

TELEMETRY_STREAMS: tuple[tuple[int, float], ...] = (
    (mavlink.MAVLINK_MSG_ID_SYS_STATUS, 5.0),
    (mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 5.0),
    (mavlink.MAVLINK_MSG_ID_HOME_POSITION, 1.0),
    (mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, 50.0),
)
"""(message id, Hz) asked of the autopilot once it is armable. HEARTBEAT (fixed 1 Hz; PX4 answers FAILED) and
STATUSTEXT (sent on events) are not requested. HIL_STATE_QUATERNION is the simulator's ground truth in PX4 SITL (its
GROUND_TRUTH stream) and in sitl_stub, kept in the log for the error against truth (:mod:`offboard.log.truth`); a
real vehicle accepts it and sends nothing."""
CONTROL_STREAMS: tuple[tuple[int, float], ...] = (
    (mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, 250.0),
    (mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 250.0),
)
"""The control samples' streams, asked for once the estimate has settled, before the prestream. PX4 caps each
stream at its topic's update rate, so 250 Hz means "as fast as you have it". Until then the autopilot's own rates
(PX4's onboard link: 50 and 30 Hz) are plenty for the settle test, and a lockstep simulator has a fifth of the
ticks to wait for."""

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


@dataclass(frozen=True, slots=True)
class StreamRequest:
    """The autopilot's answer to one SET_MESSAGE_INTERVAL: ``result`` is ACCEPTED, a refusal's name, or TIMEOUT."""

    message: str
    message_id: int
    rate_hz: float
    result: str


class Commands:
    """Commands to the autopilot found on ``link``; ``telemetry`` gives its acks, arming state and STATUSTEXTs."""

    def __init__(
        self,
        link: MavlinkLink,
        telemetry: Telemetry,
        *,
        timeout: float = COMMAND_TIMEOUT_S,
        retries: int = COMMAND_RETRIES,
    ) -> None:
        self._link = link
        self._telemetry = telemetry
        self._sender = CommandSender(link, timeout=timeout, retries=retries)
        self._tries = retries + 1
        self._timeout = timeout
        telemetry.handle("COMMAND_ACK", self._sender.handle_ack)

    async def command(self, label: str, command: int, *params: float | None) -> Ack:
        """COMMAND_LONG ``command`` (params 1-7, None or missing = NaN); CommandRefused unless ACCEPTED,
        CommandTimeout if never acknowledged."""
        ack = await self._send(label, command, params)
        if ack.result != mavlink.MAV_RESULT_ACCEPTED:
            raise CommandRefused(label, ack.result, await self._refusal_reason(ack))
        return ack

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
        armed = mavlink.MAV_MODE_FLAG_SAFETY_ARMED if self._telemetry.armed else 0
        return await self.command(
            f"set mode {name}",
            mavlink.MAV_CMD_DO_SET_MODE,
            mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | armed,
            main,
            sub,
        )

    async def hold(self) -> Ack:
        """Switch to AUTO.LOITER (PX4's Hold)."""
        return await self.set_mode("AUTO.LOITER")

    async def land(self) -> Ack:
        """MAV_CMD_NAV_LAND where the vehicle is."""
        return await self.command("land", mavlink.MAV_CMD_NAV_LAND)

    async def request_telemetry(
        self, streams: Iterable[tuple[int, float]] = TELEMETRY_STREAMS
    ) -> tuple[StreamRequest, ...]:
        """MAV_CMD_SET_MESSAGE_INTERVAL for each (message id, Hz) in turn; refusals and timeouts are reported in the
        result, not raised."""
        answers = []
        for message_id, rate_hz in streams:
            name = _message_name(message_id)
            params = (message_id, round(1e6 / rate_hz))  # the interval in µs
            try:
                result = (
                    await self._send(f"set {name} rate", mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, params)
                ).result_name
            except CommandTimeout:
                result = "TIMEOUT"
            answers.append(StreamRequest(name, message_id, rate_hz, result))
        return tuple(answers)

    async def request_message(self, message_id: int) -> str:
        """MAV_CMD_REQUEST_MESSAGE: the autopilot sends ``message_id`` once (PX4: before its ack). The answer's name
        (ACCEPTED, a refusal, or TIMEOUT), not raised: what is asked for this way is kept in the log, not used."""
        try:
            ack = await self._send(
                f"request {_message_name(message_id)}", mavlink.MAV_CMD_REQUEST_MESSAGE, (message_id,)
            )
        except CommandTimeout:
            return "TIMEOUT"
        return ack.result_name

    async def _send(self, label: str, command: int, params: tuple[float | None, ...]) -> Ack:
        """The command's final ack, repeating the whole exchange while the autopilot was heard during it."""
        exchange = 0
        while True:
            exchange += 1
            started = self._link.now()
            try:
                return await self._sender.send(label, command, params)
            except CommandTimeout:
                heard = self._link.last_heard > started
                if exchange == 1 and not heard:
                    raise
                if not heard or exchange == LOSSY_LINK_EXCHANGES:
                    break
        raise CommandTimeout(
            f"{label}: no COMMAND_ACK from the autopilot after {exchange * self._tries} tries of "
            f"{self._timeout:g} s, though it was heard meanwhile (a lossy link?)"
        )

    async def _refusal_reason(self, ack: Ack) -> str:
        def since_sent() -> StatusText | None:
            # The most severe text since the command went out, the latest of those: PX4 sends its reasons as
            # CRITICAL ("Arming denied: ..."), above the INFO chatter that may come with them.
            recent = [s for s in self._telemetry.status_log if s.rx_time >= ack.sent_at]
            return min(reversed(recent), key=lambda s: s.severity) if recent else None

        try:
            text = await self._telemetry.wait_until(since_sent, _REFUSAL_TEXT_WAIT_S, lambda: "")
            return text.text
        except VehicleTimeout:
            return px4.result_meaning(ack.result)


def _message_name(message_id: int) -> str:
    cls = mavlink.mavlink_map.get(message_id)
    return cls.msgname if cls is not None else f"message {message_id}"


__all__ = [
    "CONTROL_STREAMS",
    "LOSSY_LINK_EXCHANGES",
    "TELEMETRY_STREAMS",
    "CommandRefused",
    "Commands",
    "StreamRequest",
]
