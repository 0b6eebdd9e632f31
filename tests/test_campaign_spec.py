"""The campaign file (offboard.campaign.spec), what its parameters do to a flight (offboard.campaign.apply), and
the command's refusals of bad input: pure code and the command line without flying."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import pytest

from offboard.campaign.apply import controller_for, faults_for, plan_for, vehicle_for, vehicle_toml
from offboard.campaign.spec import CampaignError, expand, parse_campaign
from offboard.cli import main
from offboard.plan.load import load_plan
from sitl_stub.vehicle import VehicleConfig, load_vehicle

ROOT = Path(__file__).parent.parent
SAMPLES = ROOT / "flightplans" / "campaigns"
CIRCLE = ROOT / "flightplans" / "circle.toml"

GRID = """
name = "g"
plans = ["a.toml", "b.toml"]
[axes]
output = ["attitude", "rates"]
wind_speed = { min = 0.0, max = 1.0, steps = 3 }
"""
RANDOM = """
plans = ["a.toml"]
sample = "random"
count = 20
seed = 5
[axes]
mass_scale = { min = 0.8, max = 1.2 }
loss = [0.0, 0.1]
seed = { min = 0, max = 99 }
"""


def test_a_grid_is_every_combination_in_order_with_the_last_axis_fastest():
    campaign = parse_campaign(GRID, "g.toml")
    flights = expand(campaign)
    assert campaign.size == len(flights) == 12
    assert [f.id for f in flights] == [f"{i:04d}" for i in range(12)]
    assert [f.params["wind_speed"] for f in flights[:3]] == [0.0, 0.5, 1.0]
    assert flights[0].params == {"plan": "a.toml", "output": "attitude", "wind_speed": 0.0, "seed": 0}
    assert flights[3].params["output"] == "rates" and flights[6].params["plan"] == "b.toml"
    assert campaign.parameters == ("plan", "output", "wind_speed", "seed")
    assert campaign.heatmap == ("output", "wind_speed")


def test_a_random_sample_is_the_same_for_the_same_seed_and_stays_in_its_ranges():
    campaign = parse_campaign(RANDOM, "r.toml")
    first, again = expand(campaign), expand(parse_campaign(RANDOM, "r.toml"))
    assert first == again and len(first) == 20
    assert expand(parse_campaign(RANDOM.replace("seed = 5", "seed = 6"), "r.toml")) != first
    for f in first:
        assert 0.8 <= f.params["mass_scale"] <= 1.2 and f.params["mass_scale"] == round(f.params["mass_scale"], 6)
        assert f.params["loss"] in (0.0, 0.1)
        assert isinstance(f.params["seed"], int) and 0 <= f.params["seed"] <= 99
    assert len({f.params["mass_scale"] for f in first}) == 20
    assert campaign.parameters == ("plan", "mass_scale", "loss", "seed")


def test_ids_widen_past_ten_thousand_flights():
    campaign = parse_campaign('plans = ["a.toml"]\nsample = "random"\ncount = 10001\n[axes]\nloss = [0.0]\n', "x")
    flights = expand(campaign)
    assert flights[0].id == "00000" and flights[-1].id == "10000"
    assert sorted(f.id for f in flights) == [f.id for f in flights]


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("plans = 3", "x.toml: plans = 3: must be a non-empty array of plan file paths"),
        ('plans = ["a"]\nsampel = "grid"', "x.toml: unknown key 'sampel' (expected one of:"),
        ('plans = ["a"]\nsample = "lhs"', "x.toml: sample = 'lhs': must be 'grid' or 'random'"),
        ('plans = ["a"]\nsample = "random"', "x.toml: count = None: must be a positive integer"),
        ('plans = ["a"]\ncount = 4', "x.toml: count = 4: applies to sample = 'random' only"),
        ('plans = ["a"]\n[axes]\nwind = [1.0]', "x.toml: unknown key 'axes.wind' (expected one of: output,"),
        ('plans = ["a"]\n[axes]\nloss = [1.5]', "x.toml: axes.loss = 1.5: must be at most 1"),
        ('plans = ["a"]\n[axes]\nmass_scale = [0.0]', "x.toml: axes.mass_scale = 0.0: must be above 0"),
        ('plans = ["a"]\n[axes]\nlatency = ["20"]', "x.toml: axes.latency = '20': must be a finite number"),
        ('plans = ["a"]\n[axes]\noutput = ["rate"]', "x.toml: axes.output = 'rate': must be one of 'attitude'"),
        ('plans = ["a"]\n[axes]\nk_x = { min = 1.0, max = 2.0 }', "a grid over a range needs 'steps'"),
        ('plans = ["a"]\n[axes]\nk_x = { min = 2.0, max = 1.0, steps = 2 }', "needs min < max"),
        ('plans = ["a"]\n[axes]\nk_x = []', "x.toml: axes.k_x = []: must list at least one value"),
        ('plans = ["a"]\n[axes]\nk_x = [1.0, 1.0]', "lists a value twice"),
        ('plans = ["a"]\n[axes]\nseed = [1.5]', "x.toml: axes.seed = 1.5: must be an integer"),
        ('plans = ["a"]\n[axes]\nloss = [0.1]\n[report]\nheatmap = ["loss", "k_x"]', "report.heatmap ="),
        ('plans = ["a"\n', "x.toml: TOML syntax error:"),
    ],
)
def test_a_bad_campaign_is_one_line_naming_the_file_the_field_and_the_value(text, message):
    with pytest.raises(CampaignError) as info:
        parse_campaign(text, "x.toml")
    assert message in str(info.value)
    assert "\n" not in str(info.value)


def test_the_samples_parse_and_have_the_sizes_the_docs_give():
    robust = parse_campaign((SAMPLES / "circle-robustness.toml").read_text(), "c")
    assert robust.size == 100 and {a.name for a in robust.axes} >= {"output", "wind_speed", "mass_scale", "loss"}
    outputs = {f.params["output"] for f in expand(robust)}
    assert outputs == {"attitude", "rates"}
    assert parse_campaign((SAMPLES / "gain-sweep.toml").read_text(), "g").size == 12


def test_parameters_reach_the_simulated_vehicle_and_leave_the_plans_belief_alone():
    base = VehicleConfig()
    params = {
        "mass_scale": 1.2,
        "inertia_scale": 2.0,
        "hover_thrust_scale": 1.1,
        "drag_scale": 0.5,
        "rotor_time_constant_scale": 2.0,
        "wind_speed": 3.0,
        "wind_direction": 90.0,
        "gust_std": 0.5,
    }
    v = vehicle_for(base, params)
    assert v.airframe.mass == pytest.approx(1.2) and v.airframe.inertia == pytest.approx((0.05, 0.05, 0.06))
    assert v.airframe.linear_drag == 0.5 and v.rotors.time_constant == pytest.approx(0.1)
    # hover thrust: 1.1 times what the same (heavier) vehicle would need with the stock rotors
    assert v.hover_thrust == pytest.approx(1.1 * 1.2 * base.hover_thrust)
    assert v.wind.velocity == pytest.approx((0.0, -3.0, 0.0), abs=1e-12)  # from the east, blowing west
    assert v.wind.gust_std == 0.5 and v.wind.gust_time_constant == base.wind.gust_time_constant
    assert vehicle_for(base, {}) == base
    plan = load_plan(CIRCLE)
    assert plan_for(plan, params).vehicle == plan.vehicle


def test_the_vehicle_file_gives_back_the_same_vehicle(tmp_path):
    v = vehicle_for(load_vehicle(ROOT / "sitl_stub" / "vehicles" / "lee2010.toml"), {"mass_scale": 0.9})
    path = tmp_path / "v.toml"
    path.write_text(vehicle_toml(v))
    assert load_vehicle(path) == v
    tomllib.loads(path.read_text())


def test_gains_and_output_go_into_the_plan():
    plan = load_plan(CIRCLE)
    swept = plan_for(plan, {"output": "rates", "k_x": 6.0, "k_v": 3.5, "k_i": 0.5, "c_i": 2.0})
    assert swept.controller.output == "rates" and all(s.output is None for s in swept.segments)
    assert swept.controller.gains.k_x == (6.0,) * 3 and swept.controller.gains.k_v == (3.5,) * 3
    assert swept.controller.gains.k_R == plan.controller.gains.k_R
    assert swept.controller.integral.k_i == (0.5,) * 3 and swept.controller.integral.c1 == 2.0
    assert swept.controller.integral.max_force == plan.controller.integral.max_force
    assert controller_for(plan, {"k_i": 0.0}).integral is None
    assert plan_for(plan, {}) == plan


def test_link_faults_are_spelled_exactly_for_the_simulator():
    assert faults_for({"loss": 0.1, "latency": 20.0, "jitter": 5, "wind_speed": 2.0}) == {
        "loss": "0.1",
        "latency": "20.0",
        "jitter": "5.0",
    }
    assert float(faults_for({"loss": 0.123456789})["loss"]) == 0.123456789
    assert not math.isnan(float(faults_for({"loss": 0.0})["loss"]))


def _campaign(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "c.toml"
    path.write_text(text)
    return path


@pytest.mark.parametrize(
    ("text", "extra", "message"),
    [
        ('plans = ["missing.toml"]', [], "plans: 'missing.toml': no such file"),
        (f'plans = ["{CIRCLE}"]\nvehicle = "nope.toml"', [], "vehicle:"),
        (f'plans = ["{CIRCLE}"]\n[axes]\nloss = [2.0]', [], "axes.loss = 2.0: must be at most 1"),
        (f'plans = ["{CIRCLE}"]', ["--workers", "0"], "--workers 0: expected at least 1"),
        (f'plans = ["{CIRCLE}"]', ["--limit", "0"], "--limit 0: expected at least 1"),
        (f'plans = ["{CIRCLE}"]', ["--resume"], "--resume continues a campaign's folder: give it with --out DIR"),
    ],
)
def test_the_command_refuses_bad_input_in_one_line_with_exit_2(tmp_path, capsys, text, extra, message):
    path = _campaign(tmp_path, text)
    code = main(["campaign", str(path), *(["--out", str(tmp_path / "out")] if "--resume" not in extra else []), *extra])
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1 and message in err and "Traceback" not in err
    assert not (tmp_path / "out" / "flights.jsonl").exists()


def test_a_missing_campaign_file_and_an_unknown_option_are_exit_2(tmp_path, capsys):
    assert main(["campaign", str(tmp_path / "none.toml")]) == 2
    assert "none.toml: cannot read" in capsys.readouterr().err
    with pytest.raises(SystemExit) as info:
        main(["campaign", "x.toml", "--keep-logs", "some"])
    assert info.value.code == 2


def test_best_needs_a_campaign_folder(tmp_path, capsys):
    assert main(["campaign", "best", str(tmp_path), "--by", "rms_position_error_m"]) == 2
    assert "no campaign here" in capsys.readouterr().err


def test_a_missing_extra_is_refused_before_anything_flies(tmp_path, capsys, monkeypatch):
    import importlib.util

    find_spec = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name: None if name == "pyarrow" else find_spec(name))
    code = main(["campaign", str(_campaign(tmp_path, f'plans = ["{CIRCLE}"]')), "--out", str(tmp_path / "out")])
    assert code == 2
    assert (
        capsys.readouterr().err
        == "offboard: error: offboard campaign needs pyarrow: pip install 'offboard[campaign]'\n"
    )


def test_the_exit_code_is_1_when_a_flight_could_not_be_run(tmp_path, capsys, monkeypatch):
    from offboard.campaign import runner
    from offboard.campaign.results import error_row

    rows = [error_row("0000", {"plan": "p.toml", "seed": 0}, "the built-in simulator started but sent no heartbeat")]
    monkeypatch.setattr(runner, "run", lambda path, options: runner.Outcome(tmp_path, rows, 1, 1))
    assert main(["campaign", "c.toml", "--out", str(tmp_path)]) == 1
    assert "1 flights (1 flown now), 0 failed their plan, 1 could not be run" in capsys.readouterr().out
