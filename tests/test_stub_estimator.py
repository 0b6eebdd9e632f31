"""sitl_stub's estimate errors (``[estimator]``): off by default; on, a seeded start-up offset that resets onto the
truth at the end of the warm-up (counted in ODOMETRY.reset_counter), white noise and a slowly wandering height.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import statistics
from pathlib import Path

import pytest
from test_stub_pymavlink import is_type, stub

from sitl_stub import cli
from sitl_stub.estimator import Estimator
from sitl_stub.rigid_body import BodyState
from sitl_stub.vehicle import Estimator as EstimatorConfig
from sitl_stub.vehicle import VehicleConfig, VehicleFileError, load_vehicle

ON = EstimatorConfig(enabled=True)
STILL = BodyState()


def test_off_by_default():
    assert not VehicleConfig().estimator.enabled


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


def test_noise_and_vertical_wander_have_the_configured_size():
    est = Estimator(ON, seed=1, ready_at=0.0)
    samples = [est.step(float(k), STILL) for k in range(20_000)]  # 1 Hz over 1000 correlation times
    biases = [s.p[2] for s in samples]
    assert 0.25 < statistics.pstdev(biases) < 0.35  # vertical_bias_std 0.3 m (plus 0.02 m of noise)
    assert abs(statistics.fmean(biases)) < 0.05
    assert 0.018 < statistics.pstdev(s.p[0] for s in samples) < 0.022  # position_noise_std
    assert 0.018 < statistics.pstdev(s.v[2] for s in samples) < 0.022  # velocity_noise_std
    # slow: a second apart, the height error has barely moved (0.3 m std over 20 s correlation: 0.075 m mean step)
    steps = [abs(b - a) for a, b in itertools.pairwise(biases)]
    assert statistics.fmean(steps) < 0.1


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
    good.write_text("[estimator]\nenabled = true\nvertical_bias_std = 0.5\n")
    config = load_vehicle(good).estimator
    assert config.enabled and config.vertical_bias_std == 0.5 and config.startup_offset_std == (5.0, 5.0, 1.0)
    bad = tmp_path / "bad.toml"
    bad.write_text("[estimator]\nenabled = 1\n")
    with pytest.raises(VehicleFileError, match=r"estimator\.enabled: expected true or false, got int$"):
        load_vehicle(bad)
    assert cli.build_parser().parse_args(["--estimator"]).estimator
    assert not cli.build_parser().parse_args([]).estimator
