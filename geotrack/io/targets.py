"""Several targets from a file: :func:`read_targets` (points, each with an ``id``).

A GIS point layer (GeoJSON, GeoPackage, ... anything GDAL reads): one Point
per target, with an ``id`` property (text or a number; unique) and an
optional ``weight`` (a positive number, default 1: the target's weight in
the fleet's objective). GeoJSON is lon/lat (RFC 7946); another file must say
its CRS.
"""

from __future__ import annotations

import math
import os
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyogrio
import shapely

from geotrack.crs import LONLAT
from geotrack.errors import InputError


@dataclass(frozen=True)
class TargetPoints:
    """Targets read from a file.

    Attributes
    ----------
    ids : tuple of str
        Their ids, in the file's order.
    lonlat : ndarray (K, 2)
        Positions (degrees).
    weights : ndarray (K,)
        Their weights (> 0).
    """

    ids: tuple[str, ...]
    lonlat: np.ndarray
    weights: np.ndarray

    def lonlat_of(self, index: int) -> tuple[float, float]:
        """Target ``index``'s (lon, lat) (degrees)."""
        return float(self.lonlat[index, 0]), float(self.lonlat[index, 1])

    @classmethod
    def from_records(cls, records: Sequence[Mapping[str, object]], name: str) -> TargetPoints:
        """The targets a several-target ``plan.json`` lists (``targets[]``: id, lon, lat,
        weight), for planning them again.

        >>> TargetPoints.from_records([{"id": "a", "lon": 1.0, "lat": 2.0, "weight": 3.0}], "p")
        TargetPoints(ids=('a',), lonlat=array([[1., 2.]]), weights=array([3.]))

        Raises
        ------
        InputError
            Naming ``name``: no targets, or a target without a text id, finite
            lon/lat or a positive weight.
        """
        ids, lonlat, weights = [], [], []
        for i, r in enumerate(records):
            try:
                ids.append(str(r["id"]))
                lonlat.append((float(r["lon"]), float(r["lat"])))  # type: ignore[arg-type]
                weights.append(float(r.get("weight", 1.0)))  # type: ignore[arg-type]
            except (KeyError, TypeError, ValueError):
                raise InputError(f"{name}: targets[{i}] needs an id, lon, lat and weight") from None
        xy, w = np.array(lonlat, float).reshape(-1, 2), np.array(weights, float)
        if not ids or not np.isfinite(xy).all() or not (w > 0).all():
            raise InputError(f"{name}: targets[] must list targets with lon, lat and a weight > 0")
        return cls(tuple(ids), xy, w)


def _id_text(value: object) -> str | None:
    """A feature's id as text (whole numbers without a decimal point), None when missing."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return None
    if isinstance(value, float) and value.is_integer():
        return str(int(value))
    text = str(value).strip()
    return text or None


def read_targets(path: str | os.PathLike) -> TargetPoints:
    """The targets of a point file.

    Parameters
    ----------
    path : path-like
        A vector file of Points with an ``id`` property and, optionally, a
        ``weight``.

    Returns
    -------
    TargetPoints

    Raises
    ------
    InputError
        Naming the file: missing or unreadable, no CRS (other than GeoJSON),
        no features, a feature that is not a Point, without an ``id``, an id
        given twice, a weight that is not a positive number, coordinates
        outside lon/lat once reprojected.
    """
    p = Path(path)
    if not p.is_file():
        raise InputError(f"{p}: no such file")
    try:
        with warnings.catch_warnings():  # a feature-level GeoJSON id: text, as it should be
            warnings.filterwarnings("ignore", "Could not parse column", UserWarning)
            frame = pyogrio.read_dataframe(p)
    except Exception as exc:  # pyogrio's and GDAL's own errors
        reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise InputError(f"{p}: not a vector file GDAL can read ({reason})") from None
    if len(frame) == 0:
        raise InputError(f"{p}: no target in the file")
    if frame.crs is None:
        raise InputError(f"{p}: the file has no CRS; give the targets in GeoJSON (lon/lat)")
    kinds = shapely.get_type_id(frame.geometry.values)
    bad = np.flatnonzero(kinds != shapely.GeometryType.POINT)
    if len(bad):
        raise InputError(
            f"{p}: feature {int(bad[0])} is a {frame.geometry.values[bad[0]].geom_type}, "
            "not a Point (one Point per target)"
        )
    if "id" not in frame.columns:
        raise InputError(f"{p}: the targets need an 'id' property")
    ids = [_id_text(v) for v in frame["id"]]
    missing = [i for i, v in enumerate(ids) if v is None]
    if missing:
        raise InputError(f"{p}: feature {missing[0]} has no 'id'")
    named = [str(v) for v in ids]
    twice = next((v for i, v in enumerate(named) if v in named[:i]), None)
    if twice is not None:
        raise InputError(f"{p}: id {twice!r} is given twice")
    weights = np.ones(len(frame))
    if "weight" in frame.columns:
        try:
            raw = frame["weight"].to_numpy(dtype=float, na_value=1.0)
        except (TypeError, ValueError):
            raise InputError(f"{p}: 'weight' must be a number") from None
        weights = np.where(np.isnan(raw), 1.0, raw)
        wrong = np.flatnonzero(~np.isfinite(weights) | (weights <= 0))
        if len(wrong):
            raise InputError(
                f"{p}: target {named[wrong[0]]!r} has weight {weights[wrong[0]]:g}; "
                "weights are positive numbers"
            )
    lonlat = shapely.get_coordinates(frame.geometry.to_crs(LONLAT).values)
    if not (np.isfinite(lonlat).all() and (np.abs(lonlat) <= (180.0, 90.0)).all()):
        raise InputError(f"{p}: target coordinates are not positions on the Earth in its CRS")
    return TargetPoints(tuple(named), lonlat, weights)
