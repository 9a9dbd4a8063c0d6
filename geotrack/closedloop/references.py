"""What a strategy tells the fleet to fly: an :class:`~geotrack.orbit.Orbit` or a FlightPath.

An orbit is flown by the loop's standoff guidance (:func:`geotrack.closedloop.flight.fly`); a
path is each UAV's planned track over the next seconds, built from the vehicle's motion
primitives so that it is flyable as planned (turn radius, airspeed range, climb rate), and is
flown by path following. Everything downstream of a strategy — the loop's flight, the live
MAVLink commands, the logs and the report — takes a :data:`Reference`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TypeAlias

import numpy as np
from numpy.typing import ArrayLike, NDArray

from geotrack.errors import InputError
from geotrack.orbit import Orbit
from geotrack.planner.shapes import Loop


@dataclass(frozen=True)
class FlightPath:
    """Each UAV's planned positions over time: a free-form reference.

    Parameters
    ----------
    times_s : array_like (T,)
        Strictly increasing mission times (s), T >= 2.
    xyz : array_like (T, n_uavs, 3)
        Planned positions (m, World CRS; z above mean sea level) at those times.

    Raises
    ------
    InputError
        Fewer than two times, times not strictly increasing, a shape that does not
        match, or a non-finite value.

    Examples
    --------
    One UAV flying east at 20 m/s, 100 m up, for 10 s:

    >>> path = FlightPath([0.0, 10.0], [[[0.0, 0.0, 100.0]], [[200.0, 0.0, 100.0]]])
    >>> path.n_uavs, path.position(2.5).tolist()
    (1, [[50.0, 0.0, 100.0]])
    >>> path.position(99.0).tolist()  # past its end, a path holds its last point
    [[200.0, 0.0, 100.0]]
    """

    times_s: NDArray[np.float64]
    xyz: NDArray[np.float64]

    def __post_init__(self) -> None:
        t = np.asarray(self.times_s, dtype=float)
        xyz = np.asarray(self.xyz, dtype=float)
        if t.ndim != 1 or len(t) < 2 or not np.all(np.diff(t) > 0):
            raise InputError("a flight path needs T >= 2 strictly increasing times (s)")
        if xyz.ndim != 3 or xyz.shape[0] != len(t) or xyz.shape[2] != 3 or xyz.shape[1] < 1:
            raise InputError(
                f"a flight path's positions must be (T, n_uavs, 3) with T = {len(t)}, "
                f"got {xyz.shape}"
            )
        if not (np.isfinite(t).all() and np.isfinite(xyz).all()):
            raise InputError("a flight path's times and positions must be finite")
        object.__setattr__(self, "times_s", t)
        object.__setattr__(self, "xyz", xyz)

    @property
    def n_uavs(self) -> int:
        """Number of UAVs the path is for."""
        return int(self.xyz.shape[1])

    def position(self, t_s: ArrayLike) -> NDArray[np.float64]:
        """Planned positions at times ``t_s``, linear between the path's samples.

        Parameters
        ----------
        t_s : float or array_like (...)
            Mission times (s); before the first or after the last sample the path
            holds its first or last point.

        Returns
        -------
        ndarray (..., n_uavs, 3)
            Positions (m, World CRS; z AMSL).
        """
        t = np.asarray(t_s, dtype=float)
        flat = self.xyz.reshape(len(self.times_s), -1)
        cols = [np.interp(t, self.times_s, flat[:, j]) for j in range(flat.shape[1])]
        return np.stack(cols, axis=-1).reshape(*t.shape, self.n_uavs, 3)


@dataclass(frozen=True)
class LoopPath(FlightPath):
    """A flight path that flies a loiter shape: the fleet on ``loop``, phased by arc length.

    Flown like any :class:`FlightPath` (path following); ``loop`` says which shape it is
    (``tracks.geojson`` records it). Built by
    :func:`geotrack.closedloop.strategies.planner_orbits.loop_path`.

    Parameters
    ----------
    times_s, xyz
        As :class:`FlightPath`: the fleet's positions along the loop.
    loop : Loop
        The loiter shape (:mod:`geotrack.planner.shapes`), its phases the fleet's.
    """

    loop: Loop


#: What a strategy returns at each replan.
Reference: TypeAlias = Orbit | FlightPath
