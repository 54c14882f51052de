"""The SITL builds the suite flies are there: a missing one fails the sitl suite, never skips."""

from __future__ import annotations

import os

import pytest

from tests.sitl.autopilots import arducopter_start_script, sitl_dir

pytestmark = [pytest.mark.sitl, pytest.mark.timeout(60)]


def test_the_start_scripts_are_there() -> None:
    if not (os.environ.get("RTLCTL_PX4_START") and os.environ.get("RTLCTL_ARDUCOPTER_START")):
        assert sitl_dir().is_dir(), f"no SITL builds at {sitl_dir()} (docs/sitl.md)"
    from tests.sitl.autopilots import _start_script

    px4 = _start_script("RTLCTL_PX4_START", sitl_dir() / "px4" / "start.sh")
    for script in (px4, arducopter_start_script()):
        assert os.access(script, os.X_OK), f"{script} is not executable"
