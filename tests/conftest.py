"""Shared by every tier. Its presence puts ``tests/`` on ``sys.path`` (pytest's rootdir-relative import), so the
helpers here (``flight_helpers``, ``fake_autopilot``, ``px4_sitl``) import by name from any tier's folder."""

from __future__ import annotations

import os

import pytest
from px4_sitl import ENV_VAR, SKIP_REASON, Runtime, RuntimeNotFound, find_runtime


@pytest.fixture(scope="session")
def px4_runtime() -> Runtime:
    """The PX4 SITL runtime ``OFFBOARD_PX4_SITL`` names; the test skips (one line saying how to enable it) without
    the variable, and fails if it names no runtime."""
    spec = os.environ.get(ENV_VAR)
    if not spec:
        pytest.skip(SKIP_REASON)
    try:
        return find_runtime(spec)
    except RuntimeNotFound as exc:
        pytest.fail(str(exc))
