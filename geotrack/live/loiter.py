"""A loiter in either direction, flown with the closed loop's flight model.

An autopilot told "go to this point and loiter at radius r" flies the standoff
circle of :func:`geotrack.closedloop.flight.fly` centred on the point. That model
circles counter-clockwise; a clockwise loiter is the mirror image of a
counter-clockwise one about the north-south line through its centre, so it is
flown mirrored (positions, headings and the wind mirrored, then mirrored back).
The simulated vehicle flies with :func:`fly_loiter`, and the live loop predicts
where its vehicles will be with it.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from geotrack.closedloop.flight import FixedWing, FlightLog, FlightState, Guidance, fly
from geotrack.orbit import Orbit


def mirrored(state: FlightState, cx: float) -> FlightState:
    """A fleet mirrored about the north-south line ``x = cx`` (m), headings mirrored too.

    >>> s = FlightState(np.array([[10.0, 5.0, 100.0]]), np.array([0.0]), np.ones(1), np.zeros(1))
    >>> m = mirrored(s, 0.0)
    >>> m.xyz.tolist(), round(float(m.heading_rad[0]), 6)
    ([[-10.0, 5.0, 100.0]], 3.141593)
    """
    xyz = state.xyz.copy()
    xyz[..., 0] = 2.0 * cx - xyz[..., 0]
    return FlightState(xyz, np.pi - state.heading_rad, state.airspeed_mps.copy(),
                       state.distance_m.copy())  # fmt: skip


def fly_loiter(
    state: FlightState, centre_xy: ArrayLike, radius_m: float, altitude_m: float, ccw: bool,
    duration_s: float, aircraft: FixedWing, *, guidance: Guidance | None = None,
    wind_xy: ArrayLike = (0.0, 0.0), dt_s: float = 0.5, substeps: int = 5, t0_s: float = 0.0,
) -> tuple[FlightState, FlightLog]:  # fmt: skip
    """Fly the fleet onto a loiter circle (either direction) for ``duration_s`` seconds.

    Parameters
    ----------
    state : FlightState
        The fleet (every UAV flies the same circle; one UAV: no phase keeping).
    centre_xy : array_like (2,)
        The circle's centre (m).
    radius_m, altitude_m : float
        Its radius (m) and altitude (m AMSL).
    ccw : bool
        Counter-clockwise (else clockwise).
    duration_s : float
        Flight time (s), a whole number of ``dt_s``.
    aircraft, guidance, wind_xy, dt_s, substeps, t0_s
        As for :func:`geotrack.closedloop.flight.fly` (``guidance`` default ``Guidance()``).

    Returns
    -------
    FlightState, FlightLog
        As :func:`~geotrack.closedloop.flight.fly` returns them.
    """
    guidance = Guidance() if guidance is None else guidance
    centre = np.asarray(centre_xy, float)
    wind = np.asarray(wind_xy, float)
    orbit = Orbit(centre, radius_m, altitude_m, np.zeros(len(state.heading_rad)))
    if ccw:
        return fly(state, orbit, duration_s, aircraft, guidance=guidance, wind_xy=wind,
                   dt_s=dt_s, substeps=substeps, t0_s=t0_s)  # fmt: skip
    cx = float(centre[0])
    end, log = fly(mirrored(state, cx), orbit, duration_s, aircraft, guidance=guidance,
                   wind_xy=wind * np.array([-1.0, 1.0]), dt_s=dt_s, substeps=substeps,
                   t0_s=t0_s)  # fmt: skip
    xyz = log.xyz.copy()
    xyz[..., 0] = 2.0 * cx - xyz[..., 0]
    return mirrored(end, cx), FlightLog(log.times_s, xyz, np.pi - log.heading_rad,
                                        log.airspeed_mps)  # fmt: skip
