"""The vehicle as the app sees it through a MAVLink link, in three parts with one job each.

- :mod:`~offboard.vehicle.telemetry`: what the autopilot says (latest state, control samples, STATUSTEXTs, waits);
- :mod:`~offboard.vehicle.commands`: what the app asks of it (COMMAND_LONGs with acks, telemetry streams);
- :mod:`~offboard.vehicle.setpoints`: the offboard stream (SET_ATTITUDE_TARGET).

The vehicle does not own the link: ``async with MavlinkLink(url) as link: vehicle = Vehicle(link)``.
"""

from __future__ import annotations

from offboard.link.commands import COMMAND_RETRIES, COMMAND_TIMEOUT_S
from offboard.link.telemetry import DEFAULT_MAX_SKEW_S
from offboard.link.transport import MavlinkLink
from offboard.vehicle.commands import (
    CONTROL_STREAMS,
    TELEMETRY_STREAMS,
    CommandRefused,
    Commands,
    StreamRequest,
)
from offboard.vehicle.setpoints import Setpoints
from offboard.vehicle.telemetry import Telemetry, VehicleTimeout


class Vehicle:
    """The autopilot found on ``link``: its telemetry, the commands to it and the setpoints streamed to it."""

    def __init__(
        self,
        link: MavlinkLink,
        *,
        max_skew: float = DEFAULT_MAX_SKEW_S,
        command_timeout: float = COMMAND_TIMEOUT_S,
        command_retries: int = COMMAND_RETRIES,
    ) -> None:
        self.link = link
        self.telemetry = Telemetry(link, max_skew=max_skew)
        self.commands = Commands(link, self.telemetry, timeout=command_timeout, retries=command_retries)
        self.setpoints = Setpoints(link)

    def close(self) -> None:
        """Stop listening to the link and end every sample and STATUSTEXT stream."""
        self.telemetry.close()


__all__ = ["CONTROL_STREAMS", "TELEMETRY_STREAMS", "CommandRefused", "StreamRequest", "Vehicle", "VehicleTimeout"]
