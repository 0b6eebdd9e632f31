"""COMMAND_LONG with acknowledgement, retried the way MAVSDK does it.

Each try waits ``timeout`` (0.5 s) for a COMMAND_ACK of the same command id from the autopilot; up to ``retries``
(3) more tries follow, so a lost datagram in either direction costs 0.5 s, and silence fails after about 2 s. Unused
parameters are NaN, which PX4 reads as "not set". ``confirmation`` counts the tries, as the MAVLink spec asks. An
IN_PROGRESS ack stops the retries and extends the wait to ``in_progress_timeout`` (3 s) for the final result.

An ack answers our command when it comes from the autopilot (its system and component), has the command's id, and,
if it names a requester (COMMAND_ACK's MAVLink 2 extension fields ``target_system``/``target_component``, which PX4
fills with the command's sender), names us. Zero means "not said" (a MAVLink 1 ack, or an autopilot that leaves the
extensions out) and is taken as ours. So on a link shared with a ground station (``--forward``, or a radio with
several senders) the autopilot's answer to the ground station's command of the same id is never taken for ours.
Acks carry no sequence number, so commands with the same id are sent one at a time.
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import Sequence
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink
from pymavlink.dialects.v20.common import MAVLink_message

from offboard.link import px4
from offboard.link.transport import LinkError, MavlinkLink

COMMAND_TIMEOUT_S = 0.5
COMMAND_RETRIES = 3
IN_PROGRESS_TIMEOUT_S = 3.0


class CommandTimeout(LinkError):
    """No COMMAND_ACK arrived for any try."""


@dataclass(frozen=True, slots=True)
class Ack:
    command: int
    result: int
    tries: int
    sent_at: float  # link clock of the first try
    rx_time: float

    @property
    def result_name(self) -> str:
        return px4.result_name(self.result)


class CommandSender:
    """Sends commands to the link's autopilot; feed it every COMMAND_ACK through :meth:`handle_ack`."""

    def __init__(
        self,
        link: MavlinkLink,
        *,
        timeout: float = COMMAND_TIMEOUT_S,
        retries: int = COMMAND_RETRIES,
        in_progress_timeout: float = IN_PROGRESS_TIMEOUT_S,
    ) -> None:
        self._link = link
        self._timeout = timeout
        self._retries = retries
        self._in_progress_timeout = in_progress_timeout
        self._pending: dict[int, asyncio.Queue[tuple[MAVLink_message, float]]] = {}
        self._locks: dict[int, asyncio.Lock] = {}

    def handle_ack(self, msg: MAVLink_message, rx_time: float) -> None:
        link = self._link
        autopilot = link.autopilot
        if (
            autopilot is None
            or (msg.get_srcSystem(), msg.get_srcComponent()) != (autopilot.system_id, autopilot.component_id)
            or (msg.target_system and msg.target_system != link.system_id)
            or (msg.target_component and msg.target_component != link.component_id)
        ):
            return
        queue = self._pending.get(msg.command)
        if queue is not None:
            queue.put_nowait((msg, rx_time))

    async def send(self, label: str, command: int, params: Sequence[float | None] = ()) -> Ack:
        """Send ``command`` with up to 7 ``params`` (None or missing -> NaN) and return its final ack, whatever
        the result; CommandTimeout if none came. ``label`` names the command in errors."""
        if len(params) > 7:
            raise ValueError(f"{label}: COMMAND_LONG has 7 parameters, not {len(params)}")
        values = [math.nan if p is None else float(p) for p in params] + [math.nan] * (7 - len(params))
        autopilot = self._link.autopilot
        if autopilot is None:
            raise LinkError(f"{label}: no autopilot found yet on {self._link.url}")
        lock = self._locks.setdefault(command, asyncio.Lock())
        async with lock:
            queue: asyncio.Queue[tuple[MAVLink_message, float]] = asyncio.Queue()
            self._pending[command] = queue
            try:
                return await self._exchange(label, command, values, autopilot.system_id, autopilot.component_id, queue)
            finally:
                del self._pending[command]

    async def _exchange(
        self,
        label: str,
        command: int,
        values: list[float],
        target_system: int,
        target_component: int,
        queue: asyncio.Queue[tuple[MAVLink_message, float]],
    ) -> Ack:
        codec = self._link.codec
        sent_at = math.nan
        tries = 0
        in_progress = False
        while True:
            if not in_progress:
                if tries > self._retries:
                    raise CommandTimeout(
                        f"{label}: no COMMAND_ACK from the autopilot after {tries} tries of {self._timeout:g} s"
                    )
                msg = codec.command_long_encode(target_system, target_component, command, tries & 0xFF, *values)
                t = self._link.send(msg)
                sent_at = t if tries == 0 else sent_at
                tries += 1
            try:
                ack, rx_time = await self._link.wait_for(
                    queue.get(), self._in_progress_timeout if in_progress else self._timeout
                )
            except TimeoutError:
                if in_progress:
                    # Re-sending a command that is running would start it again: give up instead.
                    raise CommandTimeout(
                        f"{label}: IN_PROGRESS, then no final COMMAND_ACK within {self._in_progress_timeout:g} s"
                    ) from None
                continue
            if ack.result == mavlink.MAV_RESULT_IN_PROGRESS:
                in_progress = True
                continue
            return Ack(command, ack.result, tries, sent_at, rx_time)
