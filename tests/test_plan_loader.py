"""The TOML plan format: what a written plan becomes (units, defaults, per-mode fields), and the rules the malformed
corpus does not already pin down."""

import math
import textwrap

import pytest

from offboard.control.lee import VehicleParams
from offboard.plan import PlanError, parse_toml
from offboard.plan.model import (
    BoxFence,
    CircleRef,
    CylinderFence,
    FlipRef,
    Heading,
    LandRef,
    Reached,
    TakeoffRef,
    Until,
    VelocityRef,
    default_gains,
)


def load(text):
    return parse_toml(textwrap.dedent(text), "p.toml")


def fails(text):
    with pytest.raises(PlanError) as exc:
        load(text)
    return str(exc.value).removeprefix("p.toml: ")


FULL = """
    name = "full"
    description = "every section"
    frame = "local"

    [vehicle]
    mass = 2.0
    inertia = [0.05, 0.05, 0.08]
    hover_thrust = 0.4
    thr_mdl_fac = 0.3
    drag = 0.6

    [controller]
    output = "rates"
    k_x = [6.0, 6.0, 8.0]
    k_v = 4.0

    [limits]
    max_speed = 3.0
    max_tilt = 30.0
    max_rate = [600.0, 600.0, 300.0]
    geofence = { north = [-5.0, 5.0], east = [-4.0, 6.0] }

    [[segment]]
    mode = "takeoff"
    altitude = 2.5
    heading = 90.0

    [[segment]]
    name = "round"
    mode = "position"
    trajectory = "circle"
    radius = 2.0
    rate = 45.0
    phase = 90.0
    center = [1.0, 1.0, -2.5]
    heading = "velocity"
    output = "attitude"
    until = { after = 8, timeout = 12 }

    [[segment]]
    mode = "velocity"
    velocity = [1.0, 0.0, -0.1]
    ramp = [0.5, 0.0, 0.0]
    amplitude = [0.0, 0.2, 0.0]
    rate = [0.0, 360.0, 0.0]
    heading = { rate = 30.0 }
    until = { after = 4 }

    [[segment]]
    mode = "attitude"
    attitude = "flip"
    axis = [0.0, 1.0, 0.0]
    angle = 720
    duration = 2.0
    shape = "constant_rate"
    thrust = "hover"
    on_timeout = "abort"

    [[segment]]
    mode = "land"
    method = "descend"
    speed = 0.3
"""


def test_a_full_plan_in_si_units_and_radians():
    plan = load(FULL)
    assert (plan.name, plan.description, plan.frame, plan.source) == ("full", "every section", "local", "p.toml")
    v = plan.vehicle
    assert (v.mass, v.inertia, v.thrust.curve) == (2.0, (0.05, 0.05, 0.08), 0.3)
    assert v.hover_thrust == pytest.approx(0.4)
    assert v.max_thrust == pytest.approx(2.0 * 9.81 / (0.3 * 0.16 + 0.7 * 0.4))
    assert v.drag == 0.6 and v.params() == VehicleParams(2.0, (0.05, 0.05, 0.08), 9.81, drag=0.6)
    g = plan.controller.gains
    assert plan.controller.output == "rates"
    assert g.k_x == (6.0, 6.0, 8.0) and g.k_v == (4.0, 4.0, 4.0)
    assert g.k_R == default_gains(2.0, (0.05, 0.05, 0.08)).k_R  # not given: scaled to this vehicle
    lim = plan.limits
    assert lim.max_tilt == pytest.approx(math.radians(30.0))
    assert lim.max_rate == pytest.approx(tuple(math.radians(r) for r in (600.0, 600.0, 300.0)))
    assert lim.geofence == BoxFence((-5.0, 5.0), (-4.0, 6.0))
    takeoff, circle, velocity, flip, land = plan.segments
    assert takeoff.reference == TakeoffRef(2.5, heading=Heading("fixed", math.radians(90.0)))
    assert takeoff.until == Until(reached=Reached(0.2, 0.3))  # a takeoff ends when it gets there
    assert circle.reference == CircleRef(
        2.0, math.radians(45.0), (1.0, 1.0, -2.5), math.radians(90.0), Heading("velocity")
    )
    assert circle.until == Until(after=8.0, timeout=12.0)
    assert plan.output_of(circle) == "attitude" and plan.output_of(takeoff) == "rates"
    assert velocity.reference == VelocityRef(
        (1.0, 0.0, -0.1),
        (0.5, 0.0, 0.0),
        (0.0, 0.2, 0.0),
        (0.0, 2 * math.pi, 0.0),
        (0.0, 0.0, 0.0),
        Heading("rate", None, math.radians(30.0)),
    )
    assert flip.reference == FlipRef((0.0, 1.0, 0.0), 4 * math.pi, 2.0, "constant_rate")
    assert flip.thrust == pytest.approx(2.0 * 9.81) and flip.until == Until(after=2.0) and flip.on_timeout == "abort"
    assert land.reference == LandRef("descend", 0.3) and land.until == Until(reached=Reached(0.2, 0.3))


def test_defaults_are_the_sih_quadrotor():
    plan = load('name = "d"\n[[segment]]\nmode = "takeoff"\naltitude = 1.0\n')
    v = plan.vehicle
    assert (v.mass, v.inertia, v.max_thrust) == (1.0, (0.025, 0.025, 0.030), pytest.approx(20.02, abs=0.01))
    assert v.hover_thrust == pytest.approx(0.49)
    assert v.drag == 1.0 and v.params().drag == 1.0  # SIH_KDV: what the controller feeds forward
    g = plan.controller.gains
    assert g.k_x == (4.0, 4.0, 4.0) and g.k_v == (2.8, 2.8, 2.8)  # 2 rad/s, damping 0.7, per kg
    i = plan.controller.integral
    assert i is not None and i.k_i == (1.5, 1.5, 1.5) and i.c1 == 1.0
    assert i.max_force == pytest.approx((0.3 * 9.81,) * 3) and i.bound == pytest.approx((0.3 * 9.81 / 1.5,) * 3)
    # The papers' attitude loop (k_R = 8.81, k_Omega = 2.54 on J = diag(0.0820, 0.0845, 0.1377)) per unit inertia.
    assert g.k_R[0] / 0.025 == pytest.approx(8.81 / 0.0820) and g.k_Omega[2] / 0.030 == pytest.approx(2.54 / 0.1377)
    assert plan.frame == "relative" and plan.controller.output == "attitude" and plan.limits.geofence is None


def test_a_drag_free_vehicle_is_the_papers_model():
    plan = load('name = "p"\n[vehicle]\ndrag = 0\n[[segment]]\nmode = "takeoff"\naltitude = 1.0\n')
    assert plan.vehicle.drag == 0.0 and plan.vehicle.params().drag == 0.0


def test_max_thrust_instead_of_hover_thrust():
    plan = load('name = "m"\n[vehicle]\nmax_thrust = 30.0\n[[segment]]\nmode = "takeoff"\naltitude = 1.0\n')
    assert plan.vehicle.max_thrust == 30.0 and plan.vehicle.hover_thrust == pytest.approx(9.81 / 30.0)
    assert plan.segments[0].reference.speed == 1.5  # PX4's MPC_TKO_SPEED


UP = '[[segment]]\nmode = "takeoff"\naltitude = 1\n'
CIRCLE = 'name = "c"\n[[segment]]\nmode = "position"\ntrajectory = "circle"\nradius = 1.0\n{}until = {{ after = 5 }}\n'


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (
            'name = "x"\n[vehicle]\nhover_thrust = 0.5\nmax_thrust = 20.0\n' + UP,
            "[vehicle]: give hover_thrust or max_thrust, not both (each fixes the other through the mass)",
        ),
        (
            'name = "x"\n[vehicle]\nmax_thrust = 9.0\n[[segment]]\nmode = "takeoff"\naltitude = 1\n',
            "[vehicle]: the maximum thrust 9.0 N does not lift the 1 kg vehicle",
        ),
        ('name = "x"\n[vehicle]\ndrag = -0.5\n' + UP, "[vehicle]: drag must not be negative, got -0.5"),
        ('name = "x"\n[vehicle]\ndrag = inf\n' + UP, "[vehicle]: drag must be finite, got inf"),
        ('name = "x"\n[vehicle]\ndrag = "1"\n' + UP, "[vehicle]: drag must be a number, got a string '1'"),
        (
            CIRCLE.format("speed = 1.0\nrate = 57.3\n"),
            "segment 'position' (#1): circle needs either rate (deg/s) or speed (m/s)",
        ),
        (
            'name = "x"\n[[segment]]\nmode = "land"\nuntil = { after = 3 }\n',
            "segment 'land' (#1): until does not apply to land with method 'auto' (PX4 lands on its own)",
        ),
        (
            'name = "x"\n[[segment]]\nmode = "land"\n[[segment]]\nmode = "takeoff"\naltitude = 1\n',
            "segment 'takeoff' (#2): comes after segment 'land' (#1), a land with method 'auto' (PX4 lands and the "
            "plan ends there), so it never flies",
        ),
        (
            'name = "x"\n[[segment]]\nmode = "velocity"\nvelocity = [1, 0, 0]\n'
            "until = { reached = { position = 1 } }\n",
            "segment 'velocity' (#1): until.reached.position does not apply to a velocity segment "
            "(its position is not controlled)",
        ),
        (
            'name = "x"\n[[segment]]\nmode = "velocity"\nvelocity = [1, 0]\nuntil = { after = 1 }\n',
            "segment 'velocity' (#1): velocity must be an array of 3 numbers, got an array [1, 0]",
        ),
        (
            'name = "x"\n[[segment]]\nmode = "hover"\nuntil = { timeout = 5 }\n',
            "segment 'hover' (#1): until needs after (seconds) or reached (tolerances), or both",
        ),
        (
            'name = "x"\n[limits]\nmin_altitude = 40.0\n[[segment]]\nmode = "takeoff"\naltitude = 1\n',
            "[limits]: min_altitude 40 m must be below max_altitude 30 m",
        ),
        (
            'name = "x"\n[limits]\ngeofence = { radius = 5, north = [0, 1] }\n' + UP,
            "[limits]: geofence is either a cylinder (radius, center) or a box (north, east), not both",
        ),
        (
            'name = "x"\n[[segment]]\nmode = "hover"\nheading = "north"\nuntil = { after = 1 }\n',
            "segment 'hover' (#1): unknown heading 'north' (expected one of: hold, velocity)",
        ),
        (
            'name = "x"\n[[segment]]\nmode = "takeoff"\naltitude = true\n',
            "segment 'takeoff' (#1): altitude must be a number, got a boolean True",
        ),
    ],
)
def test_rules(text, message):
    assert fails(text) == message


def test_cylinder_fence_and_circle_by_rate():
    plan = load(
        'name = "c"\n[limits]\ngeofence = { radius = 7.5, center = [1, 2] }\n'
        + CIRCLE.split("\n", 1)[1].format("rate = 90\n")
    )
    assert plan.limits.geofence == CylinderFence(7.5, (1.0, 2.0))
    assert plan.segments[0].reference.rate == pytest.approx(math.pi / 2)
