"""One base for every one-line error (offboard.errors.OffboardError), caught once by the command line: each
module's error is one, with the exit code its kind of failure has."""

from __future__ import annotations

import importlib
import inspect
import pkgutil

import pytest

import offboard
from offboard.errors import OffboardError


def _error_classes() -> dict[str, type[BaseException]]:
    found = {}
    for info in pkgutil.walk_packages(offboard.__path__, "offboard."):
        if info.name == "offboard.__main__":  # running the command
            continue
        module = importlib.import_module(info.name)
        for name, obj in vars(module).items():
            if (
                inspect.isclass(obj)
                and issubclass(obj, Exception)
                and not issubclass(obj, Warning)
                and obj.__module__ == info.name
            ):
                found[f"{info.name}.{name}"] = obj
    return found


# Exceptions that are not one-line errors for the user: control flow inside the link and the app.
NOT_USER_ERRORS = {
    "offboard.link.queue.QueueClosed",
    "offboard.vehicle.commands.CommandRefused",
    "offboard.vehicle.telemetry.VehicleTimeout",
}


def test_every_error_of_the_package_is_an_offboard_error():
    classes = _error_classes()
    assert "offboard.log.schema.LogError" in classes and "offboard.plan.errors.PlanError" in classes
    strays = sorted(n for n, c in classes.items() if not issubclass(c, OffboardError) and n not in NOT_USER_ERRORS)
    assert strays == []


@pytest.mark.parametrize(
    ("qualified", "exit_code"),
    [
        ("offboard.plan.errors.PlanError", 2),
        ("offboard.log.schema.LogError", 2),
        ("offboard.link.url.LinkUrlError", 2),
        ("offboard.link.signing.SigningKeyError", 2),
        ("offboard.cli.UserError", 2),
        ("offboard.flight.sequence.FlightError", 1),
        ("offboard.builtin_sim.SimulatorError", 1),
        ("offboard.link.ports.LinkError", 1),
    ],
)
def test_each_kind_has_its_exit_code(qualified, exit_code):
    module, name = qualified.rsplit(".", 1)
    assert getattr(importlib.import_module(module), name).exit_code == exit_code
