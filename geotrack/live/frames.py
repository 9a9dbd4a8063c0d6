"""The map's coordinates in MAVLink's terms: latitude/longitude and an altitude frame.

The World holds heights above mean sea level in its DEM's vertical datum (the
flat ground is z = 0 without a DEM). A vehicle reports, and is commanded in,
one of two frames (``--alt-frame``):

- ``"amsl"``: altitudes above mean sea level, as the map's (``MAV_FRAME_GLOBAL_INT``;
  ``GLOBAL_POSITION_INT.alt``). Right when the map's datum is the autopilot's
  (GPS MSL heights, EGM96 for most receivers) and the map has a DEM.
- ``"relative"``: altitudes above the vehicle's home, counted from *the map's*
  ground at the home's position (``HOME_POSITION`` latitude/longitude):
  ``z - ground(home)`` in ``MAV_FRAME_GLOBAL_RELATIVE_ALT_INT``;
  ``GLOBAL_POSITION_INT.relative_alt + ground(home)`` back. The autopilot adds its
  own home altitude, so the map's datum and the autopilot's need not agree (the
  vehicle must have taken off from the ground at home). ArduPilot only: PX4 reads
  every ``COMMAND_INT`` altitude as AMSL (:mod:`geotrack.live.commands`), so PX4
  vehicles are always commanded and read in ``"amsl"``.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Literal, get_args

import numpy as np

from geotrack.errors import InputError
from geotrack.live.commands import FRAME_AMSL, FRAME_RELATIVE

if TYPE_CHECKING:
    from geotrack.live.vehicles import VehicleState
    from geotrack.world import World

AltFrame = Literal["amsl", "relative"]
ALT_FRAMES: tuple[AltFrame, ...] = get_args(AltFrame)


class MapFrame:
    """Positions of the World (m, its CRS; z AMSL) as a vehicle's latitude, longitude, altitude.

    Parameters
    ----------
    world : World
        The map (CRS, ground heights).
    alt_frame : {"amsl", "relative"}
        The altitude frame of ArduPilot vehicles (PX4: always AMSL).
    """

    def __init__(self, world: World, alt_frame: AltFrame = "amsl") -> None:
        if alt_frame not in ALT_FRAMES:
            raise InputError(f"alt_frame must be one of {', '.join(ALT_FRAMES)}, got {alt_frame!r}")
        self.world = world
        self.alt_frame = alt_frame

    def lonlat(self, x: float, y: float) -> tuple[float, float]:
        """Longitude and latitude (degrees) of a World point."""
        lon, lat = self.world.to_lonlat(float(x), float(y))
        return float(lon), float(lat)

    def xy(self, lon: float, lat: float) -> np.ndarray:
        """World coordinates (m) of a longitude/latitude (degrees)."""
        x, y = self.world.to_local(float(lon), float(lat))
        return np.array([float(x), float(y)])

    def ground(self, x: float, y: float) -> float:
        """The map's ground height (m AMSL) at a World point (NaN off the DEM)."""
        return float(self.world.ground_z(np.float64(x), np.float64(y)))

    def relative(self, firmware: str | None) -> bool:
        """Whether a vehicle of this firmware is commanded above its home."""
        return self.alt_frame == "relative" and firmware != "px4"

    def home_ground(self, vehicle: VehicleState) -> float | None:
        """The map's ground (m AMSL) under the vehicle's home; None while unknown or off the map."""
        if vehicle.home is None:
            return None
        lat, lon, _ = vehicle.home
        x, y = self.xy(lon, lat)
        z = self.ground(x, y)
        return z if math.isfinite(z) else None

    def command_altitude(self, z_amsl: float, vehicle: VehicleState) -> tuple[float, int] | None:
        """The altitude (m) and MAV_FRAME to command ``z_amsl`` in; None while the home is
        unknown."""
        if not self.relative(vehicle.firmware):
            return float(z_amsl), FRAME_AMSL
        home = self.home_ground(vehicle)
        return None if home is None else (float(z_amsl) - home, FRAME_RELATIVE)

    def position(self, vehicle: VehicleState) -> np.ndarray | None:
        """The vehicle's reported position as a World point (m; z AMSL); None while unknown."""
        if not vehicle.located:
            return None
        x, y = self.xy(vehicle.lon_deg, vehicle.lat_deg)
        if not self.relative(vehicle.firmware):
            return np.array([x, y, vehicle.alt_amsl_m])
        home = self.home_ground(vehicle)
        return None if home is None else np.array([x, y, vehicle.relative_alt_m + home])
