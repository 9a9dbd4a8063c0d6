"""``tracks.geojson`` read back: the flown tracks, the replans' references, the map flown over.

``geotrack simulate`` (:func:`geotrack.closedloop.outputs.tracks_geojson`) and
the paired evaluation (:func:`geotrack.experiments.evaluation.report.tracks_geojson`)
write one 3-D LineString (lon, lat in degrees, z in m AMSL) per run, strategy
and vehicle (``target``, ``uav0``, ...) with one time per vertex (``times_s``);
after several targets (:func:`geotrack.closedloop.targets_outputs.targets_tracks_geojson`)
each target's ``target`` and ``estimate`` carry its id (``target``);
the simulation adds what each replan chose (features with a ``kind``) and both
record the map the missions were flown over (``inputs``). :func:`read_tracks_file`
reads and checks all of it once, for the map of a flown mission
(:meth:`geotrack.maps.steps.MapSteps.of_tracks`) and the report's player
(:mod:`geotrack.report.tracks`).
"""

from __future__ import annotations

import json
import os
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from geotrack.errors import InputError
from geotrack.world.source import WorldSource

if TYPE_CHECKING:
    from geotrack.world import World


@dataclass(frozen=True)
class Flight:
    """One run of one strategy: the target and the UAVs at every logged time.

    Attributes
    ----------
    run : int
        The run (0 for one mission).
    strategy : str
        The strategy flown.
    times_s : ndarray (T,)
        Logged times (s).
    target : ndarray (T, 3)
        Target lon, lat (degrees) and z (m AMSL); after several targets, the first one's.
    uavs : ndarray (T, n, 3)
        Each UAV's lon, lat, z (m AMSL), UAVs in vehicle order.
    target_ids : tuple of str
        After several targets, their ids in file order (empty for one target).
    targets : ndarray (T, K, 3) or None
        After several targets, each one's true track (lon, lat, z AMSL), in ``target_ids`` order.
    estimates : ndarray (T, K, 3) or None
        After several targets, each one's estimate (the last observed position), when written.
    """

    run: int
    strategy: str
    times_s: np.ndarray
    target: np.ndarray
    uavs: np.ndarray
    target_ids: tuple[str, ...] = ()
    targets: np.ndarray | None = None
    estimates: np.ndarray | None = None


@dataclass(frozen=True)
class TracksFile:
    """A ``tracks.geojson`` read back (:func:`read_tracks_file`).

    Attributes
    ----------
    path : Path
        The file.
    flights : tuple of Flight
        Every run and strategy flown, in run then file order.
    references : tuple of dict
        What the replans chose, the GeoJSON Features as written (those with a
        ``kind``: :func:`geotrack.closedloop.outputs.reference_features`).
    inputs : WorldSource or None
        The map the missions were flown over; None when the file records none
        (written before geotrack recorded it, or of a World not built from files).
    """

    path: Path
    flights: tuple[Flight, ...]
    references: tuple[dict, ...]
    inputs: WorldSource | None

    def flight(self, strategy: str) -> Flight:
        """The mission of ``strategy`` (a file of one run).

        Raises
        ------
        InputError
            No flight of ``strategy``, or several runs of it.
        """
        found = [f for f in self.flights if f.strategy == strategy]
        if not found:
            have = ", ".join(sorted({f.strategy for f in self.flights}))
            raise InputError(f"{self.path}: no UAV track of strategy {strategy!r} (has: {have})")
        if len(found) > 1:
            raise InputError(
                f"{self.path}: {len(found)} runs of {strategy!r}; give the tracks of one mission"
            )
        return found[0]


def read_tracks_file(path: str | os.PathLike) -> TracksFile:
    """Read and check a ``tracks.geojson`` of ``geotrack simulate`` or an evaluation.

    Raises
    ------
    InputError
        Missing or malformed file; a run and strategy without the target or a
        UAV, whose vehicles do not share their times, with tracks that are not
        3-D LineStrings or with non-finite coordinates; an ``inputs`` record
        that is not one (the message names the key).
    """
    p = Path(path)
    if not p.is_file():
        raise InputError(f"{p}: tracks file not found")
    groups: dict[tuple[int, str], dict[str, tuple[np.ndarray, np.ndarray]]] = defaultdict(dict)
    references = []
    try:
        doc = json.loads(p.read_text(encoding="utf-8"))
        for f in doc["features"]:
            props = f["properties"]
            if "kind" in props:  # what a replan chose (an orbit or a path), not a flown track
                references.append(f)
                continue
            key = (int(props.get("run", 0)), str(props["strategy"]))
            coords = np.asarray(f["geometry"]["coordinates"], float)
            vehicle = str(props["vehicle"])
            if "target" in props:  # several targets: each one's track and estimate, by its id
                vehicle = f"{vehicle}:{props['target']}"
            groups[key][vehicle] = (np.asarray(props["times_s"], float), coords)
        uav_names = {key: _uav_names(vehicles) for key, vehicles in groups.items()}
        record = doc.get("inputs")
    except (
        OSError,
        UnicodeDecodeError,
        json.JSONDecodeError,
        KeyError,
        TypeError,
        ValueError,
        AttributeError,
    ) as exc:
        raise InputError(f"{p}: not a tracks.geojson of 'geotrack simulate' ({exc})") from None
    flights = []
    for (run, strategy), vehicles in sorted(groups.items(), key=lambda kv: kv[0][0]):
        names, where = uav_names[(run, strategy)], f"{p}: run {run}, {strategy}"
        ids = tuple(v.partition(":")[2] for v in vehicles if v.startswith("target:"))
        first = f"target:{ids[0]}" if ids else "target"
        if first not in vehicles or not names:
            raise InputError(f"{where}: needs the target and at least one UAV")
        times = vehicles[first][0]
        if any(c.ndim != 2 or c.shape[1] != 3 for _, c in vehicles.values()):
            raise InputError(f"{where}: tracks must be 3-D LineStrings (lon, lat, altitude)")
        if any(not np.array_equal(t, times) or len(c) != len(t) for t, c in vehicles.values()):
            raise InputError(f"{where}: the vehicles do not share their times")
        if not all(np.isfinite(c).all() for _, c in vehicles.values()):
            raise InputError(f"{where}: non-finite coordinates")
        uavs = np.stack([vehicles[v][1] for v in names], axis=1)
        targets = estimates = None
        if ids:
            targets = np.stack([vehicles[f"target:{i}"][1] for i in ids], axis=1)
            if all(f"estimate:{i}" in vehicles for i in ids):
                estimates = np.stack([vehicles[f"estimate:{i}"][1] for i in ids], axis=1)
        target = vehicles[first][1]
        flights.append(Flight(run, strategy, times, target, uavs, ids, targets, estimates))
    return TracksFile(p, tuple(flights), tuple(references), _inputs(record, str(p)))


def _uav_names(vehicles: dict[str, tuple[np.ndarray, np.ndarray]]) -> list[str]:
    """The UAVs (``uav0``, ``uav1``, ...) among a flight's vehicles, in vehicle order."""
    return sorted((v for v in vehicles if v.startswith("uav")), key=lambda v: int(v[3:]))


def _inputs(record: object, name: str) -> WorldSource | None:
    """The ``inputs`` record of a tracks file as a :class:`WorldSource` (None without one)."""
    if record is None:
        return None
    if not isinstance(record, dict) or not all(
        isinstance(record.get(k, {}), dict) for k in ("files", "world")
    ):
        raise InputError(f"{name}: inputs must be an object with 'files' and 'world' objects")
    return WorldSource.from_document(record.get("files", {}), record.get("world", {}), name)


def world_xyz(world: World, lonlatz: np.ndarray) -> np.ndarray:
    """Positions ``(..., 3)`` of lon, lat (degrees) and z into the World CRS (m; z kept)."""
    x, y = world.to_local(lonlatz[..., 0], lonlatz[..., 1])
    return np.stack([np.asarray(x, float), np.asarray(y, float), lonlatz[..., 2]], axis=-1)
