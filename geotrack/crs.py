"""Choosing and checking coordinate reference systems; boxes between CRSs."""

from __future__ import annotations

from typing import Any

import numpy as np
import shapely
from numpy.typing import ArrayLike
from pyproj import CRS, Proj, Transformer
from pyproj.aoi import AreaOfInterest
from pyproj.database import query_utm_crs_info

from geotrack.errors import InputError, fmt_number

LONLAT = CRS.from_epsg(4326)

#: Largest scale error (fraction) a World CRS may have at the data: 1 %.
MAX_SCALE_ERROR = 0.01
#: A box transformed between CRSs is cut into pieces of 1 / DENSIFY of its longer side.
DENSIFY = 20

BBox = tuple[float, float, float, float]


def parse_crs(value: object, what: str = "crs") -> CRS:
    """A :class:`pyproj.CRS` from anything pyproj accepts ("EPSG:32633", WKT, CRS, int).

    Raises
    ------
    InputError
        When pyproj does not know ``value``; the message names ``what``.
    """
    if isinstance(value, CRS):
        return value
    try:
        return CRS.from_user_input(value)
    except Exception as exc:  # pyproj raises CRSError, a plain Exception subclass
        raise InputError(f"{what}: unknown CRS {value!r} ({exc})") from None


def require_projected(crs: CRS, what: str = "crs") -> CRS:
    """``crs`` itself when it is projected with metre units, else :class:`InputError`."""
    if not crs.is_projected:
        raise InputError(f"{what}: CRS {crs.to_string()} is not projected; give a metric CRS")
    unit = crs.axis_info[0].unit_name if crs.axis_info else "metre"
    if unit not in ("metre", "meter", "m"):
        raise InputError(f"{what}: CRS {crs.to_string()} has units of {unit}; give a metric CRS")
    return crs


def estimate_utm_crs(west: float, south: float, east: float, north: float) -> CRS:
    """The WGS 84 / UTM zone covering the centre of a lon/lat box (degrees)."""
    lon = (west + east) / 2.0
    lat = (south + north) / 2.0
    infos = query_utm_crs_info(
        datum_name="WGS 84",
        area_of_interest=AreaOfInterest(lon, lat, lon, lat),
    )
    if not infos:
        raise InputError(f"no UTM zone covers lon {lon:.4f}, lat {lat:.4f}")
    return CRS.from_epsg(int(infos[0].code))


def lonlat_text(lon: float, lat: float) -> str:
    """A position for messages, as people type it: ``"-119.05,40.85 (lon,lat)"`` (degrees,
    at most 6 decimals: 0.1 m)."""
    return f"{fmt_number(float(lon))},{fmt_number(float(lat))} (lon,lat)"


def crs_label(crs: CRS, *, short: bool = False) -> str:
    """``"EPSG:…"`` where the CRS has an EPSG code, else its WKT (or its name).

    Parameters
    ----------
    crs : pyproj.CRS
        The CRS.
    short : bool
        For messages: the CRS name instead of the (long) WKT when there is no
        EPSG code. The default, the WKT, is what files record (``plan.json``).

    Returns
    -------
    str
        ``"EPSG:32633"``, or the WKT / name of a custom CRS.
    """
    code = crs.to_epsg()
    if code is not None:
        return f"EPSG:{code}"
    return crs.name if short else crs.to_wkt()


def check_scale(crs: CRS, lon: float, lat: float, what: str = "crs") -> None:
    """:class:`InputError` when ``crs`` distorts distances at a place by more than 1 %.

    A World measures everything in CRS units: in Web Mercator at 40° N, or in a
    UTM zone far from the data, a "metre" of the map is 1.3 or more real metres
    while heights stay true, so orbit radii, clearances and lines of sight
    would all be wrong.

    Parameters
    ----------
    crs : pyproj.CRS
        Projected CRS.
    lon, lat : float
        The place (degrees), e.g. the centre of the data.
    what : str
        Name of the CRS in the message.

    Raises
    ------
    InputError
        When the meridional or parallel scale factor differs from 1 by more
        than :data:`MAX_SCALE_ERROR` (or is undefined there); the message
        names the local UTM zone to use instead.
    """
    factors = Proj(crs).get_factors(lon, lat, errcheck=False)
    error = max(abs(factors.meridional_scale - 1.0), abs(factors.parallel_scale - 1.0))
    if not error <= MAX_SCALE_ERROR:  # NaN (outside the projection's domain) fails too
        utm = crs_label(estimate_utm_crs(lon, lat, lon, lat))
        raise InputError(
            f"{what}: {crs_label(crs, short=True)} distorts distances by {100.0 * error:.1f} % "
            f"at lon {lon:.4f}, lat {lat:.4f}; use a local metric CRS such as {utm}"
        )


def transform_xy(
    x: float, y: float, src: object, dst: object, what: str = "crs"
) -> tuple[float, float]:
    """A point from CRS ``src`` into CRS ``dst`` (anything :func:`parse_crs` takes).

    Parameters
    ----------
    x, y : float
        The point, in ``src`` units (degrees lon/lat for EPSG:4326).
    src, dst : CRS-like
        Its CRS and the CRS wanted.
    what : str
        Name of ``src`` in the error message.

    Returns
    -------
    (float, float)
        The point in ``dst`` units.

    Raises
    ------
    InputError
        When pyproj does not know ``src`` or ``dst``.
    """
    tr = Transformer.from_crs(parse_crs(src, what), parse_crs(dst), always_xy=True)
    tx, ty = tr.transform(float(x), float(y))
    return float(tx), float(ty)


def _check_bbox(bbox: Any) -> BBox:
    try:
        west, south, east, north = (float(v) for v in bbox)
    except (TypeError, ValueError):
        raise InputError(
            f"bbox: expected 4 numbers (west, south, east, north), got {bbox!r}"
        ) from None
    if not np.all(np.isfinite([west, south, east, north])) or west >= east or south >= north:
        raise InputError(f"bbox: need west < east and south < north, got {bbox!r}")
    return west, south, east, north


def bbox_polygon(bbox: BBox, bbox_crs: object, crs: object) -> shapely.Polygon:
    """The box ``bbox`` (in ``bbox_crs``) as a polygon in ``crs``, its edges densified.

    Parameters
    ----------
    bbox : (west, south, east, north)
        The box, in the units of ``bbox_crs``.
    bbox_crs, crs : CRS-like
        CRS of ``bbox`` and the CRS wanted (anything :func:`parse_crs` takes).

    Returns
    -------
    shapely.Polygon
        The box itself when the CRSs are equal, else its outline cut into
        pieces of at most 1 / :data:`DENSIFY` of its longer side, transformed
        into ``crs``.

    Raises
    ------
    InputError
        As :func:`bbox_in_crs`.
    """
    west, south, east, north = _check_bbox(bbox)
    src = parse_crs(bbox_crs, "bbox_crs")
    check_units((west, south, east, north), src, "bbox")
    box = shapely.box(west, south, east, north)
    dst = parse_crs(crs, "crs")
    if src == dst:
        return box
    box = shapely.segmentize(box, max(east - west, north - south) / DENSIFY)
    transformer = Transformer.from_crs(src, dst, always_xy=True)
    return shapely.transform(box, lambda xy: np.column_stack(transformer.transform(*xy.T)))


def bbox_in_crs(bbox: BBox, bbox_crs: object, crs: object) -> BBox:
    """The extent in ``crs`` of the box ``bbox`` given in ``bbox_crs``.

    The box edges are densified before transforming, so the result encloses
    the whole transformed box, not only its corners.

    Parameters
    ----------
    bbox : (west, south, east, north)
        The box, in the units of ``bbox_crs`` (degrees for lon/lat, else metres).
    bbox_crs, crs : CRS-like
        CRS of ``bbox`` and the CRS wanted (anything :func:`parse_crs` takes).

    Returns
    -------
    (xmin, ymin, xmax, ymax)
        Extent in ``crs`` units.

    Raises
    ------
    InputError
        ``bbox`` is not 4 finite numbers with west < east, south < north, or
        its values do not fit ``bbox_crs`` (metres given as degrees, ...).
    """
    xmin, ymin, xmax, ymax = (float(v) for v in shapely.bounds(bbox_polygon(bbox, bbox_crs, crs)))
    return xmin, ymin, xmax, ymax


#: Largest coordinate magnitude (m) of a place on Earth in any projected CRS (false
#: eastings and northings included): the equator is 4e7 m long.
MAX_PROJECTED_M = 1e8


def _is_degree_sized(bounds: np.ndarray) -> bool:
    xmin, ymin, xmax, ymax = bounds
    return bool(-180.0 <= xmin and xmax <= 180.0 and -90.0 <= ymin and ymax <= 90.0)


def check_units(bounds: ArrayLike, crs: CRS, what: str) -> None:
    """:class:`InputError` when coordinate magnitudes contradict ``crs`` (degrees vs metres).

    Geographic CRS: every coordinate must lie within +-180 / +-90. Projected
    CRS: coordinates that fit in +-180 / +-90 *and* either span less than 5
    units (a town in degrees; no real set of buildings is 5 m wide) or, read as
    lon/lat, fall inside the CRS's area of use, are degrees mislabelled as metres.
    """
    bounds = np.asarray(bounds, dtype=float).reshape(4)
    if np.isnan(bounds).any():  # an empty layer: nothing to check
        return
    label = crs_label(crs, short=True)
    reach = fmt_number(float(np.abs(bounds).max()), 1)
    if crs.is_geographic and not _is_degree_sized(bounds):
        raise InputError(
            f"{what}: coordinates reach {reach}, too large for degrees, "
            f"but the CRS is {label} (geographic); the CRS is probably wrong (metres?)"
        )
    if not np.abs(bounds).max() <= MAX_PROJECTED_M:
        raise InputError(
            f"{what}: coordinates reach {reach}, beyond any place on Earth in {label} "
            f"(at most {MAX_PROJECTED_M:.0e} m); the file's coordinates or its CRS are wrong"
        )
    if crs.is_projected and _is_degree_sized(bounds):
        area = crs.area_of_use
        tiny = max(bounds[2] - bounds[0], bounds[3] - bounds[1]) < 5.0  # a city in degrees
        in_area = area is not None and (
            area.west <= bounds[0]
            and bounds[2] <= area.east
            and area.south <= bounds[1]
            and bounds[3] <= area.north
        )
        if tiny or in_area:
            raise InputError(
                f"{what}: coordinates {tuple(round(float(b), 4) for b in bounds)} look like "
                f"lon/lat degrees but the CRS is {label} (projected, metres)"
            )
