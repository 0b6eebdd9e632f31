"""sitl_stub's estimate errors (``[estimator]``), on by default: a seeded start-up offset that resets onto the truth
at the end of the warm-up (counted in ODOMETRY.reset_counter), correlated position and velocity errors apart from
each other, white noise and a slowly wandering height; ``--perfect-state`` reports the truth.
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import math
import statistics
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink
from test_stub_pymavlink import is_type, stub

from sitl_stub import cli
from sitl_stub.estimator import Estimator
from sitl_stub.rigid_body import BodyState
from sitl_stub.vehicle import Estimator as EstimatorConfig
from sitl_stub.vehicle import VehicleConfig, VehicleFileError, load_vehicle

ON = EstimatorConfig(enabled=True)
STILL = BodyState()


def test_on_by_default():
    assert VehicleConfig().estimator.enabled


def test_startup_offset_is_seeded_and_reset_once_at_the_end_of_warm_up():
    est = Estimator(ON, seed=3, ready_at=5.0)
    offset = est.offset
    assert offset == Estimator(ON, seed=3, ready_at=5.0).offset != Estimator(ON, seed=4, ready_at=5.0).offset
    assert math.hypot(*offset) > 0.0
    before = [est.step(k * 0.004, STILL) for k in range(1250)]  # 0 .. 4.996 s
    assert est.reset_counter == 0
    assert all(math.dist(b.p, offset) < 2.0 for b in before)  # offset, plus a bias and noise well under it
    after = est.step(5.0, STILL)
    assert est.reset_counter == 1 and est.offset == (0.0, 0.0, 0.0) and math.hypot(*after.p[:2]) < 0.1
    for k in range(1, 250):
        est.step(5.0 + k * 0.004, STILL)
    assert est.reset_counter == 1


def test_no_warm_up_no_offset_and_no_reset():
    est = Estimator(ON, seed=3, ready_at=0.0)
    assert est.offset == (0.0, 0.0, 0.0)
    est.step(0.0, STILL)
    assert est.reset_counter == 0


def _autocorrelation(x: list[float], lag: int) -> float:
    m = statistics.fmean(x)
    d = [v - m for v in x]
    return sum(a * b for a, b in zip(d, d[lag:], strict=False)) / sum(v * v for v in d)


def test_errors_have_the_configured_size_and_correlation():
    config = dataclasses.replace(ON, vertical_bias_std=0.0)
    est = Estimator(config, seed=1, ready_at=0.0)
    dt = 0.1
    samples = [est.step(k * dt, STILL) for k in range(40_000)]  # 4000 s: over 3000 correlation times
    for axis in range(3):
        p = [s.p[axis] for s in samples]
        v = [s.v[axis] for s in samples]
        sp = math.hypot(config.position_error_std[axis], config.position_noise_std)
        sv = math.hypot(config.velocity_error_std[axis], config.velocity_noise_std)
        assert 0.93 * sp < statistics.pstdev(p) < 1.07 * sp
        assert 0.93 * sv < statistics.pstdev(v) < 1.07 * sv
        # Gauss-Markov: correlation exp(-lag/tau) one time constant apart
        lag = round(config.position_error_time_constant / dt)
        assert 0.3 < _autocorrelation(p, lag) < 0.44
        lag = round(config.velocity_error_time_constant / dt)
        assert 0.3 < _autocorrelation(v, lag) < 0.44
        # the velocity error is not the position error's rate: the two are uncorrelated
        assert abs(statistics.correlation(p, v)) < 0.05


def test_the_height_wanders_slowly():
    config = dataclasses.replace(ON, position_error_std=(0.0, 0.0, 0.0), position_noise_std=0.0)
    est = Estimator(config, seed=1, ready_at=0.0)
    biases = [est.step(float(k), STILL).p[2] for k in range(20_000)]  # 1 Hz over 1000 correlation times
    assert 0.9 * config.vertical_bias_std < statistics.pstdev(biases) < 1.1 * config.vertical_bias_std
    assert abs(statistics.fmean(biases)) < 0.05
    # slow: a second apart, the height error has barely moved (0.16 m std over 20 s correlation: 0.04 m mean step)
    steps = [abs(b - a) for a, b in itertools.pairwise(biases)]
    assert statistics.fmean(steps) < 0.07


PX4_IN_FLIGHT = {
    ("position horizontal", 30.0): (0.058, 0.19),
    ("position down", 30.0): (0.107, 0.35),
    ("position down", 11.0): (0.059, 0.29),
    ("velocity horizontal", 11.0): (0.094, 0.22),
    ("velocity down", 11.0): (0.070, 0.14),
}
"""(Geometric mean, log standard deviation) of PX4 v1.15 SIH's estimate minus its truth with the PX4 tier's EKF2
parameters, RMS less its mean over a window of the given length (s), in flight: over 30 s, whole flights of the app
(25-50 s: hover on three boots, circle on two, figure-8, waypoints) read from their logs' truth, north and east
pooled; over 11 s, the climb and hover of ``conformance/test_flight.py`` in twelve flights. docs/fidelity.md has
the figures."""


@functools.cache
def _standing_still(seed: int) -> np.ndarray:
    """The default estimate's (x, y, z, vx, vy, vz) at 50 Hz of a vehicle standing still, from 20 s after start
    (the processes near their stationary spread, as after a warm-up) for 30 s."""
    est, dt = Estimator(ON, seed=seed, ready_at=0.0), 0.02
    samples = [est.step(k * dt, STILL) for k in range(round(50.0 / dt))][round(20.0 / dt) :]
    return np.asarray([(*s.p, *s.v) for s in samples])


def _window_error(name: str, seed: int, window_s: float) -> float:
    """RMS less the mean of ``name`` over the first ``window_s`` of :func:`_standing_still`."""
    sd = _standing_still(seed)[: round(window_s / 0.02)].std(axis=0)
    if name.endswith("horizontal"):
        k = 0 if name.startswith("position") else 3
        return float(np.hypot(sd[k], sd[k + 1]) / math.sqrt(2.0))
    return float(sd[{"position down": 2, "velocity down": 5}[name]])


@pytest.mark.parametrize(("name", "window_s"), list(PX4_IN_FLIGHT), ids=lambda v: str(v).replace(" ", "_"))
def test_the_estimate_errs_as_px4s_does_in_flight(name: str, window_s: float):
    """Over forty seeds, the stub's error has PX4's typical size within PX4's own flight-to-flight spread (one
    log standard deviation): the size of one flight is a draw, so the model is held to PX4 by its mean."""
    figures = [_window_error(name, seed, window_s) for seed in range(40)]
    stub = math.exp(statistics.fmean(math.log(f) for f in figures))
    px4, spread = PX4_IN_FLIGHT[name, window_s]
    assert px4 / math.exp(spread) < stub < px4 * math.exp(spread), (stub, px4)


def test_attitude_and_rates_are_reported_true():
    truth = BodyState((1.0, 2.0, -3.0), (0.1, 0.2, 0.3), (0.9, 0.1, 0.3, 0.3), (0.4, 0.5, 0.6))
    est = Estimator(ON, seed=0, ready_at=0.0).step(0.0, truth)
    assert (est.q, est.w) == (truth.q, truth.w)


async def test_on_the_wire_the_estimate_jumps_onto_the_truth_and_odometry_counts_it():
    vehicle = VehicleConfig(estimator=dataclasses.replace(ON, startup_offset_std=(20.0, 20.0, 2.0)))
    async with stub(10.0, vehicle=vehicle, warmup=1.0, seed=5) as (sim, client):
        offset = Estimator(vehicle.estimator, seed=5, ready_at=1.0).offset  # the draw for seed 5
        assert math.hypot(*offset[:2]) > 1.0
        odometry = []
        while not odometry or odometry[-1].time_usec < 1_200_000:
            msg, _ = await client.receive(is_type("ODOMETRY"))
            odometry.append(msg)
        early = [m for m in odometry if m.time_usec < 1_000_000]
        late = [m for m in odometry if m.time_usec >= 1_000_000]
        assert early and late
        assert all(m.reset_counter == 0 and math.dist((m.x, m.y, m.z), offset) < 1.5 for m in early)
        assert all(m.reset_counter == 1 and math.hypot(m.x, m.y) < 0.2 for m in late)
        assert sim.plant.state.p == (0.0, 0.0, 0.0)  # the truth never moved
        position, _ = await client.receive(is_type("LOCAL_POSITION_NED"))
        assert math.hypot(position.x, position.y) < 0.2


def test_vehicle_file_table_and_cli_switch(tmp_path: Path):
    good = tmp_path / "est.toml"
    good.write_text("[estimator]\nenabled = false\nvertical_bias_std = 0.5\n")
    config = load_vehicle(good).estimator
    assert not config.enabled and config.vertical_bias_std == 0.5 and config.startup_offset_std == (5.0, 5.0, 1.0)
    bad = tmp_path / "bad.toml"
    bad.write_text("[estimator]\nenabled = 1\n")
    with pytest.raises(VehicleFileError, match=r"estimator\.enabled: expected true or false, got int$"):
        load_vehicle(bad)
    assert cli.build_parser().parse_args(["--perfect-state"]).perfect_state
    assert not cli.build_parser().parse_args([]).perfect_state


async def test_the_truth_on_request_as_px4s_ground_truth_stream_and_the_estimate_beside_it():
    """HIL_STATE_QUATERNION (off until asked for, as on PX4) carries the plant's truth with PX4's encoding (no
    time, cm/s, whole m/s²), in the frame of GPS_GLOBAL_ORIGIN; the estimate differs from it unless perfect."""
    for perfect in (False, True):
        vehicle = VehicleConfig(estimator=dataclasses.replace(ON, enabled=not perfect))
        async with stub(10.0, vehicle=vehicle, warmup=0.0, seed=2) as (sim, client):
            client.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN)
            origin, _ = await client.receive(is_type("GPS_GLOBAL_ORIGIN"))
            assert (origin.latitude, origin.longitude, origin.altitude) == (454671160, -737578370, 32340)
            _, before = await client.receive(is_type("LOCAL_POSITION_NED"))
            assert not any(m.get_type() == "HIL_STATE_QUATERNION" for m in before)  # off by default
            client.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, 20_000)
            await client.receive(lambda m: m.get_type() == "COMMAND_ACK" and m.result == 0)
            truth, _ = await client.receive(is_type("HIL_STATE_QUATERNION"))
            position, _ = await client.receive(is_type("LOCAL_POSITION_NED"))
            assert truth.time_usec == 0 and list(truth.attitude_quaternion) == [1.0, 0.0, 0.0, 0.0]
            assert (truth.lat, truth.lon, truth.alt, truth.vx, truth.zacc) == (454671160, -737578370, 32340, 0, 0)
            off = math.dist((position.x, position.y, position.z), sim.plant.state.p)
            assert off == 0.0 if perfect else off > 1e-3
