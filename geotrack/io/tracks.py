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
    return _projected_track(str(p), lonlat, times, src_crs, crs, speed_mps)


def read_tracks(
    path: str | os.PathLike, crs: CRS, *, speed_mps: float | None = None
) -> list[tuple[str, TargetTrack]]:
    """Read several target tracks, each with an id: GeoJSON LineStrings or GPX tracks.

    GeoJSON: every LineString feature is a target, its id the ``id`` property
    (or the feature's ``id``); times as :func:`read_track` (``times_s`` or
    ``coordTimes`` per feature). GPX: every ``<trk>`` is a target, its id its
    ``<name>``; times from its points' ``<time>``. Either: ``speed_mps``, or no
    times, drives every track at that constant speed.

    Parameters
    ----------
    path : path-like
        ``.geojson`` / ``.json`` or ``.gpx`` file (lon/lat unless the GeoJSON names a CRS).
    crs : pyproj.CRS
        The World CRS the tracks are returned in (m).
    speed_mps : float, optional
        Constant speed (m/s) along every track.

    Returns
    -------
    list of (str, TargetTrack)
        The ids and tracks, in the file's order.

    Raises
    ------
    InputError
        One line naming the file and the track: missing or unreadable file, no
        track, a track without an id, the same id twice, an empty track (fewer
        than two points), or any error :func:`read_track` reports for one track.
    """
    p = Path(path)
    if not p.is_file():
        raise InputError(f"{p}: no such file")
    found: list[tuple[str, np.ndarray, np.ndarray | None, CRS]] = []
    if p.suffix.lower() == ".gpx":
        found = [(name, lonlat, times, LONLAT) for name, lonlat, times in _gpx_tracks(p)]
    else:
        feats, src_crs = _geojson_lines(p, TRACKS_DOCUMENT)
        for k, feat in enumerate(feats):
            props = feat.get("properties") or {}
            name = props.get("id", feat.get("id"))
            if name is None or str(name).strip() == "":
                raise InputError(f"{p}: LineString {k} has no id (an 'id' property)")
            lonlat, times = _line_vertices(p, feat)
            found.append((str(name), lonlat, times, src_crs))
    out: list[tuple[str, TargetTrack]] = []
    for name, lonlat, times, line_crs in found:
        if any(name == other for other, _ in out):
            raise InputError(f"{p}: target id {name!r} given twice")
        if len(lonlat) < 2:
            raise InputError(f"{p}: track {name!r} is empty (fewer than two points)")
        out.append(
            (
                name,
                _projected_track(f"{p}: track {name!r}", lonlat, times, line_crs, crs, speed_mps),
            )
        )
    return out


def _projected_track(
    label: str,
    lonlat: np.ndarray,
    times: np.ndarray | None,
    src_crs: CRS,
    crs: CRS,
    speed_mps: float | None,
) -> TargetTrack:
    """A track's vertices (``src_crs``) as a :class:`TargetTrack` in ``crs``; errors name
    ``label``."""
    if len(lonlat) < 2:
        raise InputError(f"{label}: the track has fewer than two points")
    tr = Transformer.from_crs(src_crs, crs, always_xy=True)
    xy = np.column_stack(tr.transform(lonlat[:, 0], lonlat[:, 1]))
    if not np.all(np.isfinite(xy)):
        raise InputError(f"{label}: track coordinates cannot be projected into {crs.to_string()}")
    if speed_mps is not None or times is None:
        if speed_mps is None:
            raise InputError(f"{label}: the track has no timestamps; give a constant speed")
        if speed_mps <= 0:
            raise InputError(f"{label}: track speed must be positive, got {speed_mps}")
        if not np.any(np.diff(xy, axis=0)):
            raise InputError(
                f"{label}: every track point is the same; a constant speed needs a path"
            )
        return TargetTrack.at_speed(xy, speed_mps)
    times = times - times[0]
    if not np.all(np.diff(times) > 0):
        raise InputError(f"{label}: track timestamps do not strictly increase")
    return TargetTrack(times, xy)


def _gpx_root(path: Path) -> tuple[ET.Element, str]:
    """The GPX document's root and its namespace prefix (``"{...}"`` or ``""``)."""
    try:
        root = ET.parse(path).getroot()
    except (ET.ParseError, OSError) as exc:
        raise InputError(f"{path}: not a readable GPX file ({exc})") from None
    return root, root.tag.split("}")[0] + "}" if root.tag.startswith("{") else ""


def _gpx_points(path: Path, pts: list[ET.Element], ns: str) -> tuple[np.ndarray, np.ndarray | None]:
    """GPX points (N, 2) lon/lat and their times (s since the epoch), or None without times."""
    try:
        lonlat = np.array([[float(p.get("lon", "")), float(p.get("lat", ""))] for p in pts])
    except (TypeError, ValueError):
        raise InputError(f"{path}: GPX point without a numeric lat/lon") from None
    stamps = [p.findtext(f"{ns}time") for p in pts]
    if not pts or any(s is None for s in stamps):
        return lonlat.reshape(-1, 2), None
    return lonlat, _iso_seconds(path, [str(s) for s in stamps])


def _read_gpx(path: Path) -> tuple[np.ndarray, np.ndarray | None]:
    """Track points (N, 2) lon/lat and their times (s since the epoch) or None."""
    root, ns = _gpx_root(path)
    pts = root.findall(f".//{ns}trkpt") or root.findall(f".//{ns}rtept")
    if not pts:
        raise InputError(f"{path}: GPX file has no track or route points")
    return _gpx_points(path, pts, ns)


def _gpx_tracks(path: Path) -> list[tuple[str, np.ndarray, np.ndarray | None]]:
    """Each ``<trk>``'s name, points (lon/lat) and times (or None)."""
    root, ns = _gpx_root(path)
    trks = root.findall(f".//{ns}trk")
    if not trks:
        raise InputError(f"{path}: GPX file has no track (<trk>)")
    out = []
    for k, trk in enumerate(trks):
        name = (trk.findtext(f"{ns}name") or "").strip()
        if not name:
            raise InputError(f"{path}: GPX track {k} has no id (a <name>)")
        out.append((name, *_gpx_points(path, trk.findall(f".//{ns}trkpt"), ns)))
    return out


#: The parts of a GeoJSON track file geotrack reads: a LineString (or a Feature or a
#: FeatureCollection of them; other geometries are passed over), its ``crs`` member (the
#: 2008 GeoJSON form, written by GDAL) and the ``times_s`` / ``coordTimes`` / ``vehicle``
#: properties.
POSITION = Arr(Num(), min_items=2)
PROPERTIES = Nullable(Obj({"times_s": Arr(Num()), "coordTimes": Arr(Str())}))
NAMED_CRS = Nullable(Obj({"properties": Obj({"name": Str()}, required=("name",))}))


def _track_document(min_points: int) -> Tagged:
    """The schema of a track file whose LineStrings have at least ``min_points`` positions."""
    line = Obj(
        {"type": Str(["LineString"]), "coordinates": Arr(POSITION, min_items=min_points)},
        required=("type", "coordinates"),
    )
    geometry = Tagged("type", {"LineString": line}, Obj({"type": Str()}, required=("type",)))
    feature = Obj(
        {"type": Str(["Feature"]), "geometry": Nullable(geometry), "properties": PROPERTIES},
        required=("type",),
    )
    return Tagged(
        "type",
        {
            "FeatureCollection": Obj(
                {"type": Str(), "features": Arr(feature), "crs": NAMED_CRS},
                required=("features",),
            ),
            "Feature": Obj({**feature.fields, "crs": NAMED_CRS}, required=("type",)),
            "LineString": Obj({**line.fields, "crs": NAMED_CRS}, required=line.required),
        },
        Obj({"type": Str(["FeatureCollection", "Feature", "LineString"])}, required=("type",)),
    )


#: One track (:func:`read_track`): its line has two positions or more.
TRACK_DOCUMENT = _track_document(2)
#: Several tracks (:func:`read_tracks`): a shorter line is refused naming its target.
TRACKS_DOCUMENT = _track_document(0)


def _geojson_lines(path: Path, schema: Tagged = TRACK_DOCUMENT) -> tuple[list[dict], CRS]:
    """The LineString features of a GeoJSON track file (checked against ``schema``) and its
    CRS."""
    doc = load_json(path, "a GeoJSON file")
    validate(doc, schema, path)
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
    return lines, src_crs


def _line_vertices(path: Path, feat: dict) -> tuple[np.ndarray, np.ndarray | None]:
    """A LineString feature's vertices (N, 2) and times (s) or None."""
    coords = np.array([c[:2] for c in feat["geometry"]["coordinates"]], dtype=float)
    props = feat.get("properties") or {}
    times = None
    if "times_s" in props:
        times = np.asarray(props["times_s"], dtype=float)
    elif "coordTimes" in props:
        times = _iso_seconds(path, props["coordTimes"])
    if times is not None and len(times) != len(coords):
        raise InputError(f"{path}: {len(times)} timestamps for {len(coords)} vertices")
    return coords.reshape(-1, 2), times


def _read_geojson_line(path: Path) -> tuple[np.ndarray, np.ndarray | None, CRS]:
    """Vertices (N, 2), times (s) or None, and the CRS of a GeoJSON LineString: the one
    tagged ``vehicle: target``, else the first."""
    lines, src_crs = _geojson_lines(path)
    tagged = [f for f in lines if (f.get("properties") or {}).get("vehicle") == "target"]
    return (*_line_vertices(path, (tagged or lines)[0]), src_crs)


def _iso_seconds(path: Path, stamps: list[str]) -> np.ndarray:
    """ISO 8601 timestamps as seconds since the epoch."""
    try:
        return np.array([datetime.fromisoformat(s.strip()).timestamp() for s in stamps])
    except (AttributeError, ValueError) as exc:
        raise InputError(f"{path}: unreadable timestamp ({exc})") from None
