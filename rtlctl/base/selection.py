"""Which vehicles a command works on: `--sysid N` (repeatable), `--all`, or the only one there.

Pure: given the system ids that answered, it returns the ids to use or raises the error the
user sees. Several vehicles and no choice is a usage error (exit 2) that lists who answered, so
a crew never commands "whichever answered first".
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

from rtlctl.base.errors import NoVehicleError, UsageError


@dataclass(frozen=True)
class Selection:
    sysids: tuple[int, ...] = ()  # --sysid, in the order given (duplicates dropped)
    all: bool = False  # --all

    @classmethod
    def of(cls, sysids: Iterable[int] | None = None, all_: bool = False) -> Selection:
        """From the CLI options; UsageError for ids outside 1..255 or both forms at once."""
        ids = tuple(dict.fromkeys(sysids or ()))
        for sysid in ids:
            if not 1 <= sysid <= 255:
                raise UsageError(f"--sysid {sysid}: a MAVLink system id is 1..255")
        if ids and all_:
            raise UsageError("--sysid and --all: give one of them (--all takes every vehicle)")
        return cls(ids, all_)



def is_fleet(selection: Selection | None) -> bool:
    """Whether a command gives its fleet output (--all, or more than one --sysid)."""
    return selection is not None and (selection.all or len(selection.sysids) > 1)


def id_list(sysids: Iterable[int]) -> str:
    return ", ".join(str(s) for s in sorted(sysids))


def choose(selection: Selection, heard: Iterable[int], url: str) -> tuple[int, ...]:
    """The system ids to use, in ascending order (the order given for --sysid).

    Raises NoVehicleError (exit 3) when a wanted id did not answer, UsageError (exit 2) when
    several answered and the command was not told which.
    """
    answered = sorted(set(heard))
    if not answered:
        raise NoVehicleError(f"no vehicle heard on {url}")
    if selection.all:
        return tuple(answered)
    if selection.sysids:
        missing = [s for s in selection.sysids if s not in answered]
        if missing:
            raise NoVehicleError(
                f"system {id_list(missing)} not heard on {url}; the ids that answered are "
                f"{id_list(answered)}: pick from those with --sysid, or check the vehicle"
            )
        return selection.sysids
    if len(answered) > 1:
        raise UsageError(
            f"{len(answered)} vehicles answered on {url} (system ids {id_list(answered)}): "
            "pick one with --sysid N (repeatable) or take every one with --all"
        )
    return (answered[0],)
