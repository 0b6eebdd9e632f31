"""PX4 SITL's simulated battery (its ``battery_simulator``, v1.15) as the telemetry reports it.

Full while disarmed. Armed, the charge drains linearly over SIM_BAT_DRAIN (60 s of vehicle time) down to
SIM_BAT_MIN_PCT (50 %), where it stays; the voltage interpolates each cell between BAT1_V_EMPTY (3.6 V) and
BAT1_V_CHARGED (4.05 V), four cells; there is no current sensor (PX4 reports -1 A). The remaining charge PX4 sends
is its battery library's estimate from that voltage, each cell raised by BAT1_V_LOAD_DROP (0.1 V) times the
throttle to undo the sag a load would cause, which the simulated battery has not got.

Measured on PX4 v1.15 SIH flying the app's circle (SYS_STATUS): 16.20 V, 100 % until arming; 15.75 V, 86 % 15.8 s
after it; 15.30 V, 61 % at the 50 % floor from 60 s x 50 % = 30 s on; 51 % once landing had taken the throttle off.
"""

from __future__ import annotations

from dataclasses import dataclass

DRAIN_S = 60.0  # SIM_BAT_DRAIN
MIN_CHARGE = 0.5  # SIM_BAT_MIN_PCT
CELLS = 4  # BAT1_N_CELLS
CELL_EMPTY_V = 3.6  # BAT1_V_EMPTY
CELL_FULL_V = 4.05  # BAT1_V_CHARGED
LOAD_DROP_V = 0.1  # BAT1_V_LOAD_DROP, per cell at full throttle
CURRENT_CA = -100  # -1 A: no current sensor in simulation


@dataclass(frozen=True, slots=True)
class BatteryReading:
    voltage_mv: int
    remaining_pct: int


def battery_reading(armed_for_s: float | None, throttle: float) -> BatteryReading:
    """What PX4 reports ``armed_for_s`` seconds after arming (None: disarmed) at collective ``throttle`` (0-1)."""
    charge = 1.0 if armed_for_s is None else max(MIN_CHARGE, 1.0 - armed_for_s / DRAIN_S)
    cell = CELL_EMPTY_V + (CELL_FULL_V - CELL_EMPTY_V) * charge
    estimate = (cell + LOAD_DROP_V * throttle - CELL_EMPTY_V) / (CELL_FULL_V - CELL_EMPTY_V)
    return BatteryReading(round(CELLS * cell * 1000.0), round(100.0 * min(1.0, max(0.0, estimate))))
