"""The offboard stream: SET_ATTITUDE_TARGET to the autopilot, checked field by field before it goes out."""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import common as mavlink

from offboard.geometry import Quat, Vec3
from offboard.link.transport import LinkError, MavlinkLink


class Setpoints:
    """The attitude and rate setpoints the app streams to the autopilot found on ``link`` in OFFBOARD."""

    def __init__(self, link: MavlinkLink) -> None:
        self._link = link

    def send_attitude_target(self, time_boot_ms: int, q: Quat, rates: Vec3, thrust: float, type_mask: int) -> float:
        """SET_ATTITUDE_TARGET to the autopilot; returns the send time (link clock). ``q`` (w, x, y, z) body FRD ->
        NED, ``rates`` body FRD rad/s, ``thrust`` normalised; ``type_mask`` bits mark fields to ignore (7: attitude
        + thrust, 128: rates + thrust). ValueError if a field that is not ignored is not finite, LinkError before
        an autopilot is found."""
        if not 0 <= type_mask <= 0xFF:
            raise ValueError(f"type_mask {type_mask} is not a uint8")
        used = [] if type_mask & mavlink.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE else list(q)
        used += [r for bit, r in zip((1, 2, 4), rates, strict=True) if not type_mask & bit]
        if not type_mask & mavlink.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE:
            used.append(thrust)
        if not all(math.isfinite(v) for v in used):
            raise ValueError(f"SET_ATTITUDE_TARGET with non-finite values: q={q}, rates={rates}, thrust={thrust}")
        autopilot = self._link.autopilot
        if autopilot is None:
            raise LinkError(f"SET_ATTITUDE_TARGET: no autopilot found yet on {self._link.url}")
        msg = self._link.codec.set_attitude_target_encode(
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
        return self._link.send(msg)


__all__ = ["Setpoints"]
