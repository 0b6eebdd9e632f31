"""The stub's parameter table against the one PX4 v1.15 SITL listed (``sitl_stub/px4_params.csv``)."""

from __future__ import annotations

import csv
import struct
from pathlib import Path

from sitl_stub import params
from sitl_stub.commander import Settings
from sitl_stub.params import ParamType
from sitl_stub.vehicle import VehicleConfig, load_vehicle

TABLE = Path(params.__file__).with_name(params.PX4_TABLE)


def _px4() -> dict[str, tuple[int, str]]:
    lines = [line for line in TABLE.read_text().splitlines() if line and not line.startswith("#")]
    return {name: (int(kind), value) for name, kind, value in csv.reader(lines)}


def _f32(value: float) -> float:
    return struct.unpack("<f", struct.pack("<f", value))[0]


def test_every_parameter_px4_listed_is_there_in_its_type_and_order():
    px4 = _px4()
    assert len(px4) == 905  # PARAM_VALUE.param_count on PX4 v1.15 SIH SITL
    names = [spec.name for spec in params.SPECS]
    assert names == sorted(px4) and len(set(names)) == len(names)
    for spec in params.SPECS:
        assert int(spec.type) == px4[spec.name][0], spec.name
    assert {spec.name for spec in params.ACTED} <= px4.keys()


def test_the_stub_boots_with_px4_sitls_values_but_two():
    """Those it acts on come from its vehicle file and commander, and they are PX4's; the rest are PX4's as listed.
    COM_OF_LOSS_T: PX4's rcS sets 0.5 s times PX4_SIM_SPEED_FACTOR, and the stub keeps the 1 s its offboard-loss
    timing was measured with (at 2x); SYS_FAILURE_EN: the stub injects no failures (docs/fidelity.md)."""
    px4 = _px4()
    vehicle = load_vehicle(Path(params.__file__).with_name("vehicles") / "sih_quadx.toml")
    assert vehicle == VehicleConfig()
    boot = params.Params.defaults(vehicle, Settings())
    differ = {}
    for spec, value in zip(params.SPECS, boot.values, strict=True):
        kind, text = px4[spec.name]
        int32 = kind == ParamType.INT32
        theirs = float(int(text)) if int32 else _f32(float(text))
        if (value if int32 else _f32(value)) != theirs:
            differ[spec.name] = (value, theirs)
    assert differ == {"COM_OF_LOSS_T": (1.0, 0.5), "SYS_FAILURE_EN": (0.0, 1.0)}
