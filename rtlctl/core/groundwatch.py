"""In flight, the vehicle's clearance over the DEM's ground (the monitor's terrain warning).

Apart from core/terrain so that watching without --terrain loads neither numpy nor rasterio.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

DEFAULT_MARGIN_M = 15.0  # --terrain-margin: the clearance over the ground a return must keep


class PointSampler(Protocol):
    """One point's ground, metres AMSL; None outside the cover or over a hole."""

    def ground_m(self, lat: float, lon: float) -> float | None: ...


@dataclass(frozen=True)
class GroundWatch:
    sampler: PointSampler
    margin_m: float

    def clearance_m(self, lat_deg: float, lon_deg: float, alt_amsl_m: float) -> float | None:
        ground = self.sampler.ground_m(lat_deg, lon_deg)
        return None if ground is None else alt_amsl_m - ground
