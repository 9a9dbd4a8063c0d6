"""Shared test helpers: the real-data folder and small fixture builders.

``../shared/data`` (beside the repository) holds real open data; tests that
need it use the ``shared_data`` fixture (or :func:`shared_file`) and are
skipped when it is absent. Everything else builds its inputs in ``tmp_path``
with the writers below, which other test modules may import
(``from conftest import write_box_city``) or use through the
``box_city`` / ``dem_file`` fixtures.

Coordinates given to the writers are *local* metres relative to ``origin`` in
a projected ``crs`` (default: a UTM 33N point), so tests can state their
geometry in hand-computable numbers.
"""

from __future__ import annotations

import functools
import hashlib
import os
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

import geopandas as gpd
import numpy as np
import pytest
import shapely
from hypothesis import settings
from rasterio.transform import Affine

from geotrack.closedloop.flight import FixedWing
from geotrack.io.geotiff import write_geotiff
from geotrack.maps.raster import MapGrid, SeenOptions
from geotrack.maps.steps import MapSteps
from geotrack.maps.visibility import visibility_map
from geotrack.orbit import Orbit
from geotrack.sensor import Sensor
from geotrack.world import World

#: Property tests draw the same examples on every run (``derandomize``), so a CI
#: result can be reproduced; ``HYPOTHESIS_PROFILE=explore`` draws new ones.
settings.register_profile("repeatable", derandomize=True, database=None)
settings.register_profile("explore")
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "repeatable"))

REPO_ROOT = Path(__file__).resolve().parents[1]
SHARED_DATA = REPO_ROOT.parent / "shared" / "data"
DEMO_CITY = REPO_ROOT / "data" / "demo_city.geojson"
DEMO_DEM = REPO_ROOT / "data" / "demo_dem.tif"
DEFAULT_CRS = "EPSG:32633"
DEFAULT_ORIGIN = (500_000.0, 4_500_000.0)  # (easting, northing) in m


def shared_file(name: str) -> Path:
    """Path of ``../shared/data/<name>``; skips the calling test when it is absent."""
    path = SHARED_DATA / name
    if not path.is_file():
        pytest.skip(f"{path} not available")
    return path


@pytest.fixture
def shared_data() -> Path:
    """The ``../shared/data`` folder; skips the test when it is absent."""
    if not SHARED_DATA.is_dir():
        pytest.skip(f"{SHARED_DATA} not available")
    return SHARED_DATA


def box_polygons(boxes: np.ndarray, origin: tuple[float, float] = DEFAULT_ORIGIN) -> np.ndarray:
    """Shapely rectangles from local ``(xmin, ymin, xmax, ymax)`` rows (m), shifted by ``origin``.

    Parameters
    ----------
    boxes : array_like, shape (N, 4) or (N, >=4)
        Local extents in metres; extra columns are ignored.
    origin : (float, float)
        Easting and northing (m) added to the local coordinates.

    Returns
    -------
    ndarray of shapely.Polygon, shape (N,)
    """
    b = np.asarray(boxes, dtype=float)[:, :4]
    ox, oy = origin
    return shapely.box(b[:, 0] + ox, b[:, 1] + oy, b[:, 2] + ox, b[:, 3] + oy)


def whole_map(
    origin: tuple[float, float] = DEFAULT_ORIGIN, half_m: float = 50_000.0
) -> shapely.Polygon:
    """A coverage far beyond every fixture: the square of half-side ``half_m`` (m) around
    ``origin``. A hand-built map whose surroundings are empty by construction is known
    everywhere (the default coverage of a World is only where its data is)."""
    ox, oy = origin
    return shapely.box(ox - half_m, oy - half_m, ox + half_m, oy + half_m)


def write_coverage(
    directory: str | os.PathLike,
    polygon: shapely.Geometry | None = None,
    name: str = "known.geojson",
) -> Path:
    """Write a coverage polygon file (default :func:`whole_map`, in :data:`DEFAULT_CRS`) for
    ``--coverage``; return its path."""
    path = Path(directory) / name
    known = whole_map() if polygon is None else polygon
    gpd.GeoDataFrame(geometry=[known], crs=DEFAULT_CRS).to_file(path)
    return path


def known_by_shapely(coverage: shapely.Geometry, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Whether the ground track of each segment ``a[i] -> b[i]`` ((N, 3) or broadcast) stays
    in ``coverage``: shapely's ``covers`` of the 2-D segment, an independent reference for
    :meth:`World.unknown` (which is its negation)."""
    a, b = np.broadcast_arrays(np.asarray(a, float), np.asarray(b, float))
    shape = a.shape[:-1]
    pairs = np.stack([a.reshape(-1, 3)[:, :2], b.reshape(-1, 3)[:, :2]], axis=1)
    return np.asarray(shapely.covers(coverage, shapely.linestrings(pairs))).reshape(shape)


def in_range_by_numpy(uav: np.ndarray, targets: np.ndarray, r2: float) -> np.ndarray:
    """The range-and-horizon rule of a sensor without elevation limits written out with
    numpy (UAV not below the target, squared slant range at most ``r2``; ``r2 < 0``:
    unlimited): an independent reference for the compiled tests."""
    dx, dy, dz = (np.asarray(uav, float) - targets).T
    ok = dz >= 0.0
    return ok if r2 < 0 else ok & (dx * dx + dy * dy + dz * dz <= r2)


def assert_flyable(
    uav_xyz: np.ndarray, aircraft: FixedWing, dt_s: float, wind_xy: Sequence[float] = (0.0, 0.0)
) -> float:
    """Assert that logged tracks (m, n, 3), one exact arc per ``dt_s`` step (``substeps=1``),
    keep the aircraft's limits: speed, climb and turn radius recomputed from the positions
    alone, in the air mass (the wind taken out). Returns the tightest turn radius (m)."""
    ac = aircraft
    air = np.diff(uav_xyz, axis=0) - np.array([*wind_xy, 0.0]) * dt_s
    horiz = np.linalg.norm(air[..., :2], axis=2)
    assert (horiz / dt_s).max() <= ac.v_max + 1e-9
    x = ac.v_max * dt_s / (2 * ac.min_turn_radius_m)
    assert (horiz / dt_s).min() >= ac.v_min * np.sin(x) / x - 1e-9
    assert (np.abs(air[..., 2]) / dt_s).max() <= ac.climb_rate_mps + 1e-9
    heading = np.arctan2(air[..., 1], air[..., 0])
    turn = np.abs((np.diff(heading, axis=0) + np.pi) % (2 * np.pi) - np.pi)
    radius = 0.5 * (horiz[1:] + horiz[:-1]) / np.maximum(turn, 1e-12)
    assert radius.min() >= ac.min_turn_radius_m * (1 - 1e-3)
    return float(radius.min())


def box_world(
    boxes: Sequence[Sequence[float]],
    terrain: object = None,
    *,
    coverage: shapely.Geometry | None = None,
    **kwargs: object,
) -> World:
    """A World of box buildings ``(xmin, ymin, xmax, ymax, height)`` (local m, height above
    ground) around :data:`DEFAULT_ORIGIN` in :data:`DEFAULT_CRS`, known everywhere
    (:func:`whole_map`) unless ``coverage`` is given; ``kwargs`` go to
    :meth:`World.from_geodataframe`."""
    b = np.asarray(boxes, dtype=float).reshape(len(boxes), 5)
    gdf = gpd.GeoDataFrame({"height_m": b[:, 4]}, geometry=box_polygons(b), crs=DEFAULT_CRS)
    known = whole_map() if coverage is None else coverage
    return World.from_geodataframe(gdf, terrain, coverage=known, **kwargs)  # type: ignore[arg-type]


def write_box_city(
    directory: str | os.PathLike,
    boxes: np.ndarray,
    *,
    name: str = "city.geojson",
    crs: str = DEFAULT_CRS,
    origin: tuple[float, float] = DEFAULT_ORIGIN,
    out_crs: str | None = None,
    properties: Mapping[str, Sequence] | None = None,
    geometries: Sequence | None = None,
) -> Path:
    """Write a vector file of box buildings and return its path.

    Parameters
    ----------
    directory : path
        Folder to write into (usually ``tmp_path``).
    boxes : array_like, shape (N, 5)
        Rows ``(xmin, ymin, xmax, ymax, height)`` in local metres; ``height``
        (m) goes into a numeric ``height`` column. Pass shape (N, 4) to write
        no ``height`` column (give heights through ``properties`` instead,
        e.g. ``{"height": ["12 m", "40 ft"]}``).
    name : str
        File name; the suffix chooses the format (``.geojson``, ``.gpkg``,
        ``.shp``, ``.fgb``, ``.parquet`` for GeoParquet).
    crs : str
        Projected CRS of the local coordinates.
    origin : (float, float)
        Easting and northing (m) of local ``(0, 0)`` in ``crs``.
    out_crs : str or None
        CRS of the written file (e.g. ``"EPSG:4326"``); default ``crs``.
    properties : mapping of column name to sequence, optional
        Extra attribute columns, one value per feature (the boxes, then
        ``geometries``).
    geometries : sequence of shapely geometries, optional
        Extra features (in ``crs``, absolute coordinates) appended after the
        boxes, e.g. points or invalid polygons for bad-input tests; their
        ``height`` is missing.

    Returns
    -------
    Path
        The written file.
    """
    b = np.asarray(boxes, dtype=float).reshape(len(boxes), -1) if len(boxes) else np.empty((0, 5))
    geoms = list(box_polygons(b, origin)) + list(geometries or [])
    columns: dict[str, Sequence] = {}
    if b.shape[1] >= 5:
        columns["height"] = list(b[:, 4]) + [np.nan] * (len(geoms) - len(b))
    columns.update(properties or {})
    gdf = gpd.GeoDataFrame(columns, geometry=geoms, crs=crs)
    if out_crs is not None:
        gdf = gdf.to_crs(out_crs)
    path = Path(directory) / name
    if path.suffix == ".parquet":
        gdf.to_parquet(path)
    else:
        gdf.to_file(path)
    return path


def write_dem(
    directory: str | os.PathLike,
    func: Callable[[np.ndarray, np.ndarray], np.ndarray],
    bounds: tuple[float, float, float, float],
    *,
    res: float = 10.0,
    name: str = "dem.tif",
    crs: str = DEFAULT_CRS,
    origin: tuple[float, float] = DEFAULT_ORIGIN,
    nodata: float = -9999.0,
    dtype: str = "float32",
) -> Path:
    """Write a single-band GeoTIFF DEM sampled from a height function; return its path.

    Parameters
    ----------
    directory : path
        Folder to write into (usually ``tmp_path``).
    func : callable ``(x, y) -> z``
        Vectorised ground height (m) at local coordinates (m) of the cell
        centres; it receives broadcastable arrays (``x`` shape (1, ncols),
        ``y`` shape (nrows, 1)). NaN values are written as ``nodata``.
    bounds : (xmin, ymin, xmax, ymax)
        Local extent (m); each side is rounded outwards to a multiple of ``res``.
    res : float
        Cell size (m).
    name : str
        File name.
    crs : str
        CRS of the raster (anything rasterio accepts, WKT included).
    origin : (float, float)
        Easting and northing (m) of local ``(0, 0)``.
    nodata : float
        Nodata value written to the file.
    dtype : str
        Raster data type.

    Returns
    -------
    Path
        The written file.
    """
    xmin, ymin = (np.floor(np.asarray(bounds[:2]) / res) * res).tolist()
    xmax, ymax = (np.ceil(np.asarray(bounds[2:]) / res) * res).tolist()
    ncols, nrows = round((xmax - xmin) / res), round((ymax - ymin) / res)
    x = xmin + res * (np.arange(ncols) + 0.5)
    y = ymax - res * (np.arange(nrows) + 0.5)
    z = np.broadcast_to(func(x[None, :], y[:, None]), (nrows, ncols)).astype(float)
    z = np.where(np.isnan(z), nodata, z).astype(dtype)
    transform = Affine(res, 0.0, origin[0] + xmin, 0.0, -res, origin[1] + ymax)
    return write_geotiff(Path(directory) / name, z, transform, crs, nodata=nodata, dtype=dtype)


@pytest.fixture
def box_city(tmp_path: Path) -> Callable[..., Path]:
    """:func:`write_box_city` bound to ``tmp_path``: ``box_city(boxes, **kw) -> Path``."""
    return functools.partial(write_box_city, tmp_path)


@pytest.fixture
def dem_file(tmp_path: Path) -> Callable[..., Path]:
    """:func:`write_dem` bound to ``tmp_path``: ``dem_file(func, bounds, **kw) -> Path``."""
    return functools.partial(write_dem, tmp_path)


def sha256_of(*paths: str | os.PathLike) -> dict[str, str]:
    """SHA-256 of each file's bytes, by path: compare before and after a run (inputs unchanged)."""
    return {str(p): hashlib.sha256(Path(p).read_bytes()).hexdigest() for p in paths}


def one_error_line(result: object, code: int = 2) -> str:
    """The one stderr line of a failed CliRunner run (``geotrack: error: ...``), checked.

    Asserts the exit status ``code``, exactly one line on stderr, that it is an
    error line and that no traceback was printed.
    """
    assert result.exit_code == code, result.output
    lines = result.stderr.splitlines()
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith("geotrack: error: "), lines[0]
    assert "Traceback" not in result.output
    return lines[0]


def waypoints_map(
    world: World,
    waypoints: np.ndarray,
    *,
    area: Sequence[float],
    resolution_m: float = 1.0,
    target_height_m: float = 1.5,
    sensor: Sensor | None = None,
    unknown: str = "blocked",
    **options: object,
) -> tuple[np.ndarray, Affine]:
    """The map of any UAV positions (:func:`geotrack.maps.visibility.visibility_map`)."""
    seen = SeenOptions(target_height_m, Sensor() if sensor is None else sensor, unknown)  # type: ignore[arg-type]
    steps = MapSteps.of_waypoints(np.asarray(waypoints, float), seen)
    return visibility_map(world, steps, MapGrid(tuple(area), resolution_m), **options)  # type: ignore[arg-type]


def orbit_map(
    world: World,
    centre_xy: Sequence[float],
    radius_m: float,
    altitude_m: float,
    *,
    phases_rad: Sequence[float] = (0.0,),
    n_theta: int = 72,
    **options: object,
) -> tuple[np.ndarray, Affine]:
    """The map of an orbit (its ``n_theta`` waypoints; :func:`waypoints_map`)."""
    orbit = Orbit(np.asarray(centre_xy, float), radius_m, altitude_m, np.asarray(phases_rad, float))
    return waypoints_map(world, orbit.waypoints(n_theta), **options)  # type: ignore[arg-type]
