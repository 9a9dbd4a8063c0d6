"""Target tracks: :class:`TargetTrack` (piecewise-linear motion) and the track files
(:func:`read_track`: a GeoJSON LineString or a GPX track)."""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path

import numpy as np
from pyproj import CRS, Transformer

from geotrack.crs import LONLAT, parse_crs
from geotrack.errors import InputError
from geotrack.io.schema import Arr, Nullable, Num, Obj, Str, Tagged, load_json, validate


@dataclass(frozen=True)
class TargetTrack:
    """Piecewise-linear motion of a ground target.

    Parameters
    ----------
    times_s : ndarray (T,)
        Strictly increasing vertex times (s), starting at 0.
    xy : ndarray (T, 2)
        Vertex positions in the World CRS (m).
    """

    times_s: np.ndarray
    xy: np.ndarray

    def __post_init__(self) -> None:
        t = np.asarray(self.times_s, dtype=float)
        xy = np.asarray(self.xy, dtype=float)
        if t.ndim != 1 or xy.shape != (len(t), 2) or len(t) < 2:
            raise ValueError("a TargetTrack needs T >= 2 times and a (T, 2) array of positions")
        if not np.all(np.diff(t) > 0):
            raise ValueError("TargetTrack times must be strictly increasing")
        object.__setattr__(self, "times_s", t)
        object.__setattr__(self, "xy", xy)

    @classmethod
    def at_speed(cls, xy: np.ndarray, speed_mps: float) -> TargetTrack:
        """A track along a polyline driven at a constant speed.

        Parameters
        ----------
        xy : ndarray (T, 2)
            Polyline vertices (m, World CRS); consecutive duplicates are dropped.
        speed_mps : float
            Speed (m/s).

        Returns
        -------
        TargetTrack
            Vertex times = distance along the polyline / speed (s).
        """
        xy = np.asarray(xy, dtype=float)
        step = np.hypot(*np.diff(xy, axis=0).T)
        keep = np.concatenate([[True], step > 0])
        xy = xy[keep]
        s = np.concatenate([[0.0], np.cumsum(step[step > 0])])
        return cls(s / float(speed_mps), xy)

    @property
    def duration_s(self) -> float:
        """Time of the last vertex (s)."""
        return float(self.times_s[-1])

    @property
    def length_m(self) -> float:
        """Length of the polyline (m)."""
        return float(np.hypot(*np.diff(self.xy, axis=0).T).sum())

    @property
    def max_speed_mps(self) -> float:
        """Highest speed over the track's segments (m/s)."""
        seg = np.hypot(*np.diff(self.xy, axis=0).T) / np.diff(self.times_s)
        return float(seg.max())

    def position(self, t: np.ndarray | float) -> np.ndarray:
        """Positions at times ``t``, linear between vertices.

        Parameters
        ----------
        t : float or ndarray (...)
            Times (s); before the start or after the end the target stands at
            the first or last vertex.

        Returns
        -------
        ndarray (..., 2)
            Positions (m, World CRS).
        """
        t = np.asarray(t, dtype=float)
        return np.stack(
            [np.interp(t, self.times_s, self.xy[:, 0]), np.interp(t, self.times_s, self.xy[:, 1])],
            axis=-1,
        )

    def velocity(self, t: np.ndarray | float) -> np.ndarray:
        """Velocities at times ``t`` (that of the segment each time falls in).

        Parameters
        ----------
        t : float or ndarray (...)
            Times (s); outside the track the velocity is zero.

        Returns
        -------
        ndarray (..., 2)
            Velocities (m/s).
        """
        t = np.asarray(t, dtype=float)
        seg_v = np.diff(self.xy, axis=0) / np.diff(self.times_s)[:, None]
        seg_v = np.vstack([np.zeros((1, 2)), seg_v, np.zeros((1, 2))])
        return seg_v[np.searchsorted(self.times_s, t, side="right")]


def read_track(path: str | os.PathLike, crs: CRS, *, speed_mps: float | None = None) -> TargetTrack:
    """Read a target track from a GeoJSON LineString or a GPX track.

    Times come from the file when it has them: GPX ``<time>`` on every track
    point, or in GeoJSON a ``times_s`` property (seconds, as written by
    ``geotrack simulate``) or a ``coordTimes`` property (ISO 8601 strings, the
    togeojson convention). Otherwise — or when ``speed_mps`` is given — the track
    is driven at the constant ``speed_mps``. A GeoJSON file with several
    LineStrings uses the one whose ``vehicle`` property is ``"target"``, else
    the first.

    Parameters
    ----------
    path : path-like
        ``.geojson`` / ``.json`` or ``.gpx`` file, coordinates in lon/lat unless
        the GeoJSON names another CRS in a ``crs`` member.
    crs : pyproj.CRS
        The World CRS the track is returned in (m).
    speed_mps : float, optional
        Constant speed (m/s); required when the file has no timestamps.

    Returns
    -------
    TargetTrack
        The track in ``crs`` (m), its times starting at 0 (s).

    Raises
    ------
    InputError
        Missing or unreadable file, no line, fewer than two points, times that
        do not increase, or no timestamps and no ``speed_mps``.
    """
    p = Path(path)
    if not p.is_file():
        raise InputError(f"{p}: no such file")
    if p.suffix.lower() == ".gpx":
        lonlat, times, src_crs = *_read_gpx(p), LONLAT
    else:
        lonlat, times, src_crs = _read_geojson_line(p)
    if len(lonlat) < 2:
        raise InputError(f"{p}: the track has fewer than two points")
    tr = Transformer.from_crs(src_crs, crs, always_xy=True)
    xy = np.column_stack(tr.transform(lonlat[:, 0], lonlat[:, 1]))
    if not np.all(np.isfinite(xy)):
        raise InputError(f"{p}: track coordinates cannot be projected into {crs.to_string()}")
    if speed_mps is not None or times is None:
        if speed_mps is None:
            raise InputError(f"{p}: the track has no timestamps; give a constant speed")
        if speed_mps <= 0:
            raise InputError(f"{p}: track speed must be positive, got {speed_mps}")
        if not np.any(np.diff(xy, axis=0)):
            raise InputError(f"{p}: every track point is the same; a constant speed needs a path")
        return TargetTrack.at_speed(xy, speed_mps)
    times = times - times[0]
    if not np.all(np.diff(times) > 0):
        raise InputError(f"{p}: track timestamps do not strictly increase")
    return TargetTrack(times, xy)


def _read_gpx(path: Path) -> tuple[np.ndarray, np.ndarray | None]:
    """Track points (N, 2) lon/lat and their times (s since the epoch) or None."""
    try:
        root = ET.parse(path).getroot()
    except (ET.ParseError, OSError) as exc:
        raise InputError(f"{path}: not a readable GPX file ({exc})") from None
    ns = root.tag.split("}")[0] + "}" if root.tag.startswith("{") else ""
    pts = root.findall(f".//{ns}trkpt") or root.findall(f".//{ns}rtept")
    if not pts:
        raise InputError(f"{path}: GPX file has no track or route points")
    try:
        lonlat = np.array([[float(p.get("lon", "")), float(p.get("lat", ""))] for p in pts])
    except (TypeError, ValueError):
        raise InputError(f"{path}: GPX point without a numeric lat/lon") from None
    stamps = [p.findtext(f"{ns}time") for p in pts]
    if any(s is None for s in stamps):
        return lonlat, None
    return lonlat, _iso_seconds(path, [str(s) for s in stamps])


#: The parts of a GeoJSON track file geotrack reads: a LineString (or a Feature or a
#: FeatureCollection of them; other geometries are passed over), its ``crs`` member (the
#: 2008 GeoJSON form, written by GDAL) and the ``times_s`` / ``coordTimes`` / ``vehicle``
#: properties.
POSITION = Arr(Num(), min_items=2)
LINE = Obj(
    {"type": Str(["LineString"]), "coordinates": Arr(POSITION, min_items=2)},
    required=("type", "coordinates"),
)
GEOMETRY = Tagged("type", {"LineString": LINE}, Obj({"type": Str()}, required=("type",)))
PROPERTIES = Nullable(Obj({"times_s": Arr(Num()), "coordTimes": Arr(Str())}))
NAMED_CRS = Nullable(Obj({"properties": Obj({"name": Str()}, required=("name",))}))
FEATURE = Obj(
    {"type": Str(["Feature"]), "geometry": Nullable(GEOMETRY), "properties": PROPERTIES},
    required=("type",),
)
TRACK_DOCUMENT = Tagged(
    "type",
    {
        "FeatureCollection": Obj(
            {"type": Str(), "features": Arr(FEATURE), "crs": NAMED_CRS}, required=("features",)
        ),
        "Feature": Obj({**FEATURE.fields, "crs": NAMED_CRS}, required=("type",)),
        "LineString": Obj({**LINE.fields, "crs": NAMED_CRS}, required=LINE.required),
    },
    Obj({"type": Str(["FeatureCollection", "Feature", "LineString"])}, required=("type",)),
)


def _read_geojson_line(path: Path) -> tuple[np.ndarray, np.ndarray | None, CRS]:
    """Vertices (N, 2), times (s) or None, and the CRS of a GeoJSON LineString
    (the document checked against :data:`TRACK_DOCUMENT` first)."""
    doc = load_json(path, "a GeoJSON file")
    validate(doc, TRACK_DOCUMENT, path)
    assert isinstance(doc, dict)
    name = ((doc.get("crs") or {}).get("properties") or {}).get("name")
    src_crs = parse_crs(name, str(path)) if name else LONLAT
    if doc["type"] == "FeatureCollection":
        feats = doc["features"]
    elif doc["type"] == "Feature":
        feats = [doc]
    else:
        feats = [{"type": "Feature", "geometry": doc, "properties": {}}]
    lines = [f for f in feats if (f.get("geometry") or {}).get("type") == "LineString"]
    if not lines:
        raise InputError(f"{path}: no LineString feature in the file")
    tagged = [f for f in lines if (f.get("properties") or {}).get("vehicle") == "target"]
    feat = (tagged or lines)[0]
    coords = np.array([c[:2] for c in feat["geometry"]["coordinates"]], dtype=float)
    props = feat.get("properties") or {}
    times = None
    if "times_s" in props:
        times = np.asarray(props["times_s"], dtype=float)
    elif "coordTimes" in props:
        times = _iso_seconds(path, props["coordTimes"])
    if times is not None and len(times) != len(coords):
        raise InputError(f"{path}: {len(times)} timestamps for {len(coords)} vertices")
    return coords, times, src_crs


def _iso_seconds(path: Path, stamps: list[str]) -> np.ndarray:
    """ISO 8601 timestamps as seconds since the epoch."""
    try:
        return np.array([datetime.fromisoformat(s.strip()).timestamp() for s in stamps])
    except (AttributeError, ValueError) as exc:
        raise InputError(f"{path}: unreadable timestamp ({exc})") from None
