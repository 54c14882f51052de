"""`judge_return_support`: the mode list decides when it can, else the identity heuristic."""

from __future__ import annotations

import pytest

from rtlctl.checklist.return_checks import (
    EVIDENCE_IDENTITY,
    EVIDENCE_MODES,
    ModeListing,
    ReturnSupport,
    judge_return_support,
)

HEURISTIC = ReturnSupport(True, "PX4 1.16.0 with RTL_RETURN_ALT", True, "PX4 accepts Offboard")


def test_listed_return_wins_even_if_the_list_is_incomplete() -> None:
    got = judge_return_support(ModeListing(10, 25, True, False), HEURISTIC)
    assert got.has_return is True and got.evidence == EVIDENCE_MODES
    assert got.return_basis == "AVAILABLE_MODES lists Return (25 modes)"


@pytest.mark.parametrize("offboard", [True, False])
def test_complete_list_without_return_overrides_the_heuristic(offboard: bool) -> None:
    got = judge_return_support(ModeListing(24, 24, False, offboard), HEURISTIC)
    assert got.has_return is False and got.offboard is offboard
    assert got.evidence == EVIDENCE_MODES
    assert "does not list Return" in got.return_basis


@pytest.mark.parametrize(("listing", "why"), [
    (None, "no AVAILABLE_MODES (protocol not supported)"),
    (ModeListing(0, 0, False, False), "AVAILABLE_MODES accepted but none arrived"),
    (ModeListing(20, 25, False, True), "AVAILABLE_MODES incomplete (20 of 25"),
])
def test_no_usable_list_falls_back_to_the_heuristic(listing: ModeListing | None, why: str) -> None:
    got = judge_return_support(listing, HEURISTIC)
    assert (got.has_return, got.offboard) == (True, True)
    assert got.evidence == EVIDENCE_IDENTITY
    assert got.return_basis.startswith(why) and got.return_basis.endswith(HEURISTIC.return_basis)
