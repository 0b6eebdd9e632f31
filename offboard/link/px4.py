"""What PX4 means by its MAVLink fields: custom flight modes, command results, landed states, pre-arm health.

Pure functions over integers; the tables follow PX4's ``px4_custom_mode.h`` (custom_mode = main << 16 | sub << 24)
and the MAVLink common enums bundled with pymavlink.
"""

from __future__ import annotations

from pymavlink.dialects.v20 import common as mavlink

# name -> (main mode, sub mode), as PX4 (and pymavlink's ``interpret_px4_mode``) spell them.
MODES: dict[str, tuple[int, int]] = {
    "MANUAL": (1, 0),
    "ALTCTL": (2, 0),
    "POSCTL": (3, 0),
    "POSCTL.ORBIT": (3, 1),
    "POSCTL.SLOW": (3, 2),
    "AUTO.READY": (4, 1),
    "AUTO.TAKEOFF": (4, 2),
    "AUTO.LOITER": (4, 3),
    "AUTO.MISSION": (4, 4),
    "AUTO.RTL": (4, 5),
    "AUTO.LAND": (4, 6),
    "AUTO.FOLLOW_TARGET": (4, 8),
    "AUTO.PRECLAND": (4, 9),
    "AUTO.VTOL_TAKEOFF": (4, 10),
    "ACRO": (5, 0),
    "OFFBOARD": (6, 0),
    "STABILIZED": (7, 0),
    "TERMINATION": (10, 0),
}
# Names users and MAVSDK also use for the same modes.
_ALIASES = {"HOLD": "AUTO.LOITER", "LOITER": "AUTO.LOITER", "LAND": "AUTO.LAND", "RTL": "AUTO.RTL",
            "TAKEOFF": "AUTO.TAKEOFF", "MISSION": "AUTO.MISSION", "POSITION": "POSCTL", "ALTITUDE": "ALTCTL",
            "STABILIZE": "STABILIZED"}  # fmt: skip
_NAMES = {main_sub: name for name, main_sub in MODES.items()}

# Only these main modes carry a meaningful sub mode; for the others PX4 leaves it 0 and we ignore it.
_MAIN_AUTO, _MAIN_POSCTL = 4, 3


def mode_name(name: str) -> str:
    """The canonical PX4 name of a mode given by name or alias, case-insensitively; ValueError if unknown."""
    key = name.strip().upper()
    key = _ALIASES.get(key, key)
    if key not in MODES:
        raise ValueError(f"unknown PX4 mode {name!r}; known: {', '.join(MODES)}")
    return key


def decode_mode(base_mode: int, custom: int) -> str:
    """The PX4 mode a HEARTBEAT reports: its name, ``"UNKNOWN(main.sub)"``, or ``"NONE"`` without the custom flag."""
    if not base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        return "NONE"
    main = (custom >> 16) & 0xFF
    sub = (custom >> 24) & 0xFF if main in (_MAIN_AUTO, _MAIN_POSCTL) else 0
    return _NAMES.get((main, sub), f"UNKNOWN({main}.{sub})")


def is_armed(base_mode: int) -> bool:
    return bool(base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)


# MAV_RESULT by value; pymavlink's bundled enum lacks CANCELLED (6) and COMMAND_UNSUPPORTED_MAV_FRAME (9).
_RESULTS = ("ACCEPTED", "TEMPORARILY_REJECTED", "DENIED", "UNSUPPORTED", "FAILED", "IN_PROGRESS", "CANCELLED",
            "COMMAND_LONG_ONLY", "COMMAND_INT_ONLY", "COMMAND_UNSUPPORTED_MAV_FRAME")  # fmt: skip
_RESULT_MEANINGS = {
    1: "the autopilot cannot do it in its current state",
    2: "the autopilot will not do it",
    3: "the autopilot does not support this command",
    4: "the command failed or was not addressed to the autopilot",
    6: "the command was cancelled",
}


def result_name(result: int) -> str:
    """``"TEMPORARILY_REJECTED"`` for MAV_RESULT 1, and so on."""
    return _RESULTS[result] if 0 <= result < len(_RESULTS) else f"MAV_RESULT({result})"


def result_meaning(result: int) -> str:
    """What a refusal means, in words, for when the autopilot gave no reason of its own."""
    return _RESULT_MEANINGS.get(result, "no reason given")


def landed_state_name(state: int) -> str:
    """``"ON_GROUND"`` for MAV_LANDED_STATE 1, and so on."""
    entry = mavlink.enums["MAV_LANDED_STATE"].get(state)
    return entry.name.removeprefix("MAV_LANDED_STATE_") if entry else f"MAV_LANDED_STATE({state})"


def arming_problems(health: int) -> tuple[str, ...]:
    """Why SYS_STATUS says the vehicle cannot arm; empty when it is armable.

    PX4 sets PREARM_CHECK in *health* when its pre-arm checks pass for the current mode, and that bit alone is
    what MAVSDK's ``is_armable`` reads. PX4 v1.15 SIH sends no 3D_ACCEL bit in *present* or *enabled* even when
    ready, so the sensor bits are no arming criterion: PX4's own checks already cover its sensors.
    """
    if health & mavlink.MAV_SYS_STATUS_PREARM_CHECK:
        return ()
    return ("pre-arm checks failing (PREARM_CHECK not set)",)
