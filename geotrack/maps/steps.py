"""Maps of any UAV positions: several orbits, a flown mission; computed in memory or tiled.

A visibility map is a function of the UAV positions at a sequence of steps:
``(n_steps, n_uavs, 3)``. One orbit gives its ``n_theta`` waypoints
(:meth:`geotrack.orbit.Orbit.waypoints`); this module gives

* :func:`fleet_waypoints`: several orbits flown at once (a fleet), step ``k``
  being waypoint ``k`` of every orbit, so that a cell counts as seen at step
  ``k`` when any UAV of any orbit sees it;
* :func:`read_uav_tracks`: the UAV positions of one strategy of a
  ``geotrack simulate`` mission (``tracks.geojson``), one step per logged time,
  so that the map is the fraction of the mission's time steps at which the
  flown UAVs saw each cell.

:class:`MapSteps` holds a map's UAV positions step by step with its lines of
sight (:meth:`MapSteps.of_orbits`: one orbit or a fleet, from
:class:`geotrack.maps.orbits.MapOrbit`; :meth:`MapSteps.of_plans`: plans made in
the library; :meth:`MapSteps.of_tracks`: a mission; :meth:`MapSteps.of_waypoints`:
any positions); :func:`geotrack.maps.visibility.visibility_map` computes its map
and :func:`~geotrack.maps.visibility.write_visibility_map` writes it.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

import numpy as np
from affine import Affine
from numpy.typing import NDArray
from rasterio.transform import array_bounds

from geotrack.closedloop.tracks_file import TracksFile, read_tracks_file, world_xyz
from geotrack.config import PlanConfig, UnknownPolicy
from geotrack.errors import GeotrackWarning, InputError
from geotrack.io.basemap import read_basemap
from geotrack.limits import check_memory, memory_budget
from geotrack.maps.orbits import MapExtent, MapOrbit, sensor_tags
from geotrack.maps.preview import PreviewMarks
from geotrack.maps.raster import BYTES_PER_POSITION, HasSeenOptions, SeenOptions
from geotrack.orbit import Orbit
from geotrack.planner.result import Plan
from geotrack.planner.shapes import Loop, as_loop
from geotrack.sensor import Sensor

if TYPE_CHECKING:
    from geotrack.world import World

_DEFAULTS = PlanConfig()


def fleet_waypoints(orbits: Sequence[MapOrbit]) -> NDArray[np.float64]:
    """The UAV positions of several orbits flown together.

    Parameters
    ----------
    orbits : sequence of MapOrbit
        The orbits (m, World CRS; altitude AMSL), all with the same ``n_theta``.

    Returns
    -------
    ndarray (n_theta, n_uavs, 3)
        Waypoint ``k`` of every UAV of every orbit, orbit after orbit.

    Raises
    ------
    InputError
        No orbit, or orbits with different ``n_theta``.
    """
    if not orbits:
        raise InputError("no orbit given")
    counts = sorted({int(o.n_theta) for o in orbits})
    if len(counts) > 1:
        raise InputError(
            f"orbits have different numbers of waypoints ({', '.join(map(str, counts))}): "
            "a fleet's map needs the same n_theta for every orbit",
            params=("n_theta",),
        )
    n_positions = counts[0] * sum(o.orbit.n_uavs for o in orbits)
    check_memory(
        n_positions * BYTES_PER_POSITION,
        f"a map from {n_positions:,} UAV positions (waypoints x UAVs)",
        f"at most {memory_budget() // BYTES_PER_POSITION:,} positions fit",
    )
    return np.concatenate([o.orbit.waypoints(o.n_theta) for o in orbits], axis=1)


def read_uav_tracks(
    path: str | os.PathLike, world: World, strategy: str
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The UAV positions of one strategy of a simulated mission.

    Parameters
    ----------
    path : path-like
        ``tracks.geojson`` written by ``geotrack simulate``
        (:func:`geotrack.closedloop.tracks_file.read_tracks_file`).
    world : World
        Gives the World CRS the positions are converted into.
    strategy : str
        The strategy whose UAVs are read (``centred``, ``paper``, ``global``).

    Returns
    -------
    times_s : ndarray (n_steps,)
        The logged times (s).
    positions : ndarray (n_steps, n_uavs, 3)
        UAV ``i`` at step ``k`` (m, World CRS; z AMSL), UAVs in vehicle order.

    Raises
    ------
    InputError
        As :func:`~geotrack.closedloop.tracks_file.read_tracks_file` and
        :meth:`~geotrack.closedloop.tracks_file.TracksFile.flight`.
    """
    flight = read_tracks_file(path).flight(strategy)
    return flight.times_s, world_xyz(world, flight.uavs)


def warn_if_other_map(tracks: TracksFile, world: World) -> None:
    """One :class:`~geotrack.errors.GeotrackWarning` when ``world`` is not the map the
    missions of ``tracks`` were flown over
    (:meth:`~geotrack.world.source.WorldSource.differences`)."""
    if tracks.inputs is None or world.source is None:
        return
    changed = tracks.inputs.differences(world.source)
    if changed:
        warnings.warn(
            f"{tracks.path}: the mission was flown over other map inputs ({'; '.join(changed)}); "
            "give no map options to map it over its own",
            GeotrackWarning,
            stacklevel=2,
        )


@dataclass(frozen=True)
class MapSteps(HasSeenOptions, MapExtent):
    """The UAV positions a visibility map is made of, step by step, and its lines of sight.

    Attributes
    ----------
    waypoints : ndarray (n_steps, n_uavs, 3)
        UAV ``i`` at step ``k`` (m, World CRS; z AMSL).
    target_xy : ndarray (2,)
        Where the map is centred by default (m).
    half_side_m : float
        Default half-side (m) of the mapped square.
    target_height_m, sensor, unknown
        The lines of sight's parameters, as :class:`~geotrack.maps.orbits.MapOrbit`'s.
    tags : mapping
        GeoTIFF tags describing the steps.
    orbit : Orbit, Loop or None
        The (first) orbit or loiter shape, drawn on the preview; None for a flown mission.
    step : str
        What a step is, for messages: ``"waypoint"`` or ``"time step"``.
    target_track_xy : ndarray (T, 2) or (T, K, 2) or None
        A flown mission's target track, or each of its K targets' (m, World CRS),
        drawn on the preview.
    """

    waypoints: np.ndarray
    target_xy: np.ndarray
    half_side_m: float
    target_height_m: float = _DEFAULTS.target_height_m
    sensor: Sensor = _DEFAULTS.sensor
    unknown: UnknownPolicy = _DEFAULTS.unknown
    tags: Mapping[str, object] = field(default_factory=dict)
    orbit: Orbit | Loop | None = None
    step: str = "waypoint"
    target_track_xy: np.ndarray | None = None

    @classmethod
    def of_orbits(cls, orbits: Sequence[MapOrbit]) -> MapSteps:
        """One orbit, or a fleet on several flown together (:func:`fleet_waypoints`).

        A cell counts as seen at step ``k`` when any UAV of any orbit sees it
        from its waypoint ``k``. The map is centred on the first orbit's target.

        Raises
        ------
        InputError
            No orbit, different ``n_theta``, or orbits whose target height,
            sensor or unknown policy differ.
        """
        waypoints = fleet_waypoints(orbits)
        first = orbits[0]
        for key in ("target_height_m", "sensor", "unknown"):
            if any(getattr(o, key) != getattr(first, key) for o in orbits):
                raise InputError(
                    f"the plans differ in {key}; give one {key} for all of them", params=(key,)
                )
        tags = first.tags() | ({"orbits": len(orbits)} if len(orbits) > 1 else {})
        return cls(
            waypoints,
            first.target_xy,
            as_loop(first.orbit).half_length_m,
            first.target_height_m,
            first.sensor,
            first.unknown,
            tags,
            first.orbit,
        )

    @classmethod
    def of_plans(cls, plans: Plan | Sequence[Plan], *, n_theta: int | None = None) -> MapSteps:
        """The orbit of a :class:`~geotrack.planner.result.Plan`, or a fleet of several plans'.

        The steps of :meth:`of_orbits` of each plan's orbit and lines of sight
        (:meth:`geotrack.maps.orbits.MapOrbit.of_plan`): the map of a plan made in
        a notebook, the same as ``geotrack visibility --plan`` of its plan.json.
        """
        many = [plans] if isinstance(plans, Plan) else list(plans)
        return cls.of_orbits([MapOrbit.of_plan(p, n_theta=n_theta) for p in many])

    @classmethod
    def of_waypoints(
        cls,
        waypoints: np.ndarray,
        seen: SeenOptions | None = None,
        tags: Mapping[str, object] | None = None,
        step: str = "step",
    ) -> MapSteps:
        """Any UAV positions ``(n_steps, n_uavs, 3)`` (m, World CRS; z AMSL).

        The map is centred on the mean UAV position; its default half-side
        reaches the furthest one. Seen options default: :class:`PlanConfig`'s.
        """
        seen = SeenOptions(_DEFAULTS.target_height_m, _DEFAULTS.sensor, _DEFAULTS.unknown) \
            if seen is None else seen  # fmt: skip
        wp = np.asarray(waypoints, dtype=float)
        flown = wp.reshape(-1, 3)[:, :2]
        centre = flown.mean(axis=0)
        half = float(np.abs(flown - centre).max())
        every = dict(tags or {}) | {"target_height_m": seen.target_height_m}
        every |= sensor_tags(seen.sensor) | {"unknown": seen.unknown}
        return cls(wp, centre, half, seen.target_height_m, seen.sensor, seen.unknown, every,
                   None, step)  # fmt: skip

    def step_tags(self) -> dict[str, object]:
        """GeoTIFF tags of the steps: ``n_steps``, ``n_uavs`` and what a step is (``step``)."""
        n_steps, n_uavs = self.waypoints.shape[:2]
        return {"n_steps": int(n_steps), "n_uavs": int(n_uavs), "step": self.step}

    @classmethod
    def of_tracks(
        cls,
        tracks: str | os.PathLike | TracksFile,
        world: World,
        strategy: str,
        *,
        target_height_m: float | None = None,
        sensor: Sensor | None = None,
        unknown: UnknownPolicy | None = None,
    ) -> MapSteps:
        """The UAVs of one strategy of a simulated mission (a ``tracks.geojson`` or the
        :class:`~geotrack.closedloop.tracks_file.TracksFile` read of it).

        The map is centred on the mean UAV position; its default half-side
        reaches the furthest one. Target height default: :class:`PlanConfig`'s.
        A ``world`` that is not the map the mission was flown over (a file left
        out, another file, another option) is one warning (:func:`warn_if_other_map`).

        Raises
        ------
        InputError
            As :func:`read_uav_tracks`.
        """
        if not isinstance(tracks, TracksFile):
            tracks = read_tracks_file(tracks)
        flight = tracks.flight(strategy)
        waypoints = world_xyz(world, flight.uavs)
        warn_if_other_map(tracks, world)
        seen = SeenOptions(
            _DEFAULTS.target_height_m if target_height_m is None else target_height_m,
            _DEFAULTS.sensor if sensor is None else sensor,
            _DEFAULTS.unknown if unknown is None else unknown,
        )
        tags = {"tracks": str(tracks.path), "strategy": strategy, "steps": len(waypoints)}
        targets = flight.target if flight.targets is None else flight.targets
        return replace(cls.of_waypoints(waypoints, seen, tags, "time step"),
                       target_track_xy=world_xyz(world, targets)[..., :2])  # fmt: skip

    def preview_marks(
        self,
        world: World,
        values_shape: tuple[int, int],
        transform: Affine,
        *,
        basemap: str | os.PathLike | None = None,
    ) -> PreviewMarks | None:
        """What the PNG preview of an orbit's map marks and draws under it.

        Parameters
        ----------
        world : World
            Gives the ground at the map's cells (for the hillshade; none without a DEM).
        values_shape : (rows, cols)
            Shape of the map.
        transform : Affine
            Its pixel -> World CRS transform.
        basemap : path-like, optional
            A local GeoTIFF drawn under the map (:func:`geotrack.io.basemap.read_basemap`).

        Returns
        -------
        PreviewMarks or None
            For orbits: the (first) plan's target, the UAVs at step 0 (UAV 0
            of each orbit at its east point), the ground and the basemap; for
            a flown mission with its target's track: the target's and the UAVs'
            tracks from their starts; None for UAV positions with neither.
        """
        if self.orbit is None and self.target_track_xy is None:
            return None
        rows, cols = values_shape
        cx = transform.c + transform.a * (np.arange(cols) + 0.5)
        cy = transform.f + transform.e * (np.arange(rows) + 0.5)
        ground = None
        if world.terrain is not None:
            gx, gy = np.meshgrid(cx, cy)
            ground = np.asarray(world.ground_z(gx, gy), dtype=float).reshape(rows, cols)
        edges = array_bounds(rows, cols, transform)
        under = None if basemap is None else read_basemap(basemap, world.crs, edges)
        starts = np.asarray(self.waypoints[0, :, :2], float)
        if self.orbit is None:  # a flown mission
            assert self.target_track_xy is not None
            track = np.asarray(self.target_track_xy, float)
            return PreviewMarks(track[0].reshape(-1, 2)[0], starts, ground, under, None, track,
                                np.asarray(self.waypoints[:, :, :2], float))  # fmt: skip
        return PreviewMarks(
            target_xy=np.asarray(self.target_xy, float),
            uav_xy=starts,
            ground=ground,
            basemap=under,
            outline_xy=None if isinstance(self.orbit, Orbit) else self.orbit.outline(721)[:, :2],
        )
