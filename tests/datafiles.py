"""The data the tests need, kept in tests/data (see its README for where the numbers come from).

A missing file is a failure, never a skip: the PX4 vectors and flights are the only checks that
do not share rtlctl's own return logic, so a run without them must not pass.
"""

from __future__ import annotations

from pathlib import Path

DATA = Path(__file__).resolve().parent / "data"
FLIGHT_NAMES = ("quad", "plane", "vtol")


def data_file(name: str) -> Path:
    path = DATA / name
    assert path.is_file(), f"tests/data/{name} is missing: it is part of the repository"
    return path


def vectors_file() -> Path:
    return data_file("return_altitude.csv")


def flight_file(name: str) -> Path:
    """One of the real PX4 1.16 SITL flights: "quad", "plane" or "vtol"."""
    return data_file(f"px4-1.16-sih-{name}.csv")
