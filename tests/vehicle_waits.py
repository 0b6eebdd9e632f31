"""Waits the tests need on a :class:`~offboard.vehicle.Vehicle` and the app does not: built on its telemetry's
``wait_until``, so they wake on the same changes the app's own waits do."""

from __future__ import annotations

from offboard.link import px4
from offboard.link.telemetry import Heartbeat
from offboard.link.transport import LinkError
from offboard.vehicle import Vehicle, VehicleTimeout


async def wait_heartbeat(vehicle: Vehicle, timeout: float) -> Heartbeat:
    """The autopilot's latest HEARTBEAT, once one has arrived."""
    try:
        await vehicle.link.wait_autopilot(timeout)
    except LinkError as exc:
        raise VehicleTimeout(str(exc)) from None
    telemetry = vehicle.telemetry
    return await telemetry.wait_until(lambda: telemetry.heartbeat, timeout, lambda: "no HEARTBEAT from the autopilot")


async def wait_mode(vehicle: Vehicle, mode: str, timeout: float) -> Heartbeat:
    """The HEARTBEAT that first shows ``mode`` (a PX4 mode name or alias)."""
    name, telemetry = px4.mode_name(mode), vehicle.telemetry

    def matching() -> Heartbeat | None:
        hb = telemetry.heartbeat
        return hb if hb is not None and hb.mode == name else None

    return await telemetry.wait_until(matching, timeout, lambda: f"mode is {telemetry.mode} after {timeout:g} s")
