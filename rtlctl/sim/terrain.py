"""`rtlctl sim --terrain FILE`: the simulated ground is the DEM's.

The flight model asks `floor_m(n, e)` for the ground under the vehicle, in its own frame
(metres above home's altitude); home's altitude becomes the DEM's ground at home, so a vehicle
on the ground at home sits on it. Where the DEM has no data the ground is home's level.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

from rtlctl.base.errors import UsageError
from rtlctl.core.groundwatch import PointSampler
from rtlctl.core.returnlogic import offset_deg

# The ground under (north, east) from home, metres above home's altitude.
Floor = Callable[[float, float], float]


@dataclass(frozen=True)
class SimGround:
    sampler: PointSampler
    source: str

    def floor_for(self, lat0: float, lon0: float, alt0: float) -> Floor:
        ground_m = self.sampler.ground_m

        def floor_m(north: float, east: float) -> float:
            lat, lon = offset_deg(lat0, lon0, north, east)
            g = ground_m(lat, lon)
            return 0.0 if g is None else g - alt0

        return floor_m


def open_ground(paths: Sequence[str]) -> SimGround:
    """The DEM read whole (a sim flies anywhere over it); ValueError (exit 2) for a bad file."""
    from rtlctl.base.dem import open_dem

    try:
        dem = open_dem(list(paths))
        return SimGround(dem.whole(), dem.source)
    except UsageError as exc:
        raise ValueError(exc.message) from None


def home_on_ground(
    home: tuple[float, float, float], ground: SimGround
) -> tuple[float, float, float]:
    """Home's altitude set to the DEM's ground there (PX4 sets home where it stands)."""
    g = ground.sampler.ground_m(home[0], home[1])
    if g is None:
        raise ValueError(
            f"--terrain {ground.source}: home ({home[0]:.6f}, {home[1]:.6f}) is not over the "
            "DEM's data; give a DEM that covers home (or --home inside it)"
        )
    return home[0], home[1], g


def check_starts(
    starts: Sequence[tuple[float, float, float]], home: tuple[float, float, float],
    ground: SimGround,
) -> None:
    """An airborne start must be above the DEM's ground (ValueError, exit 2, otherwise)."""
    floor_m = ground.floor_for(*home)
    for north, east, up in starts:
        floor = floor_m(north, east)
        if up > 0 and up <= floor:
            raise ValueError(
                f"--start {north:g},{east:g},{up:g}: {up:g} m above home is inside the terrain "
                f"there (the DEM's ground is {floor:.1f} m above home); start higher"
            )
