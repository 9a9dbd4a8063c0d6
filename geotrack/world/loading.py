"""A World from files: every obstacle source read in the window the World needs.

:func:`from_files` is the classmethod :meth:`World.from_files`; rasters are read
in :func:`raster_window` (windowed reads under a memory budget).
"""

from __future__ import annotations

import functools
import os
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import geopandas as gpd
import numpy as np
import rasterio
import rasterio.errors
import shapely
from pyproj import CRS

from geotrack import limits
from geotrack.crs import (
    bbox_in_crs,
    parse_crs,
    require_projected,
)
from geotrack.errors import InputError
from geotrack.io.cityjson import horizontal_crs, is_cityjson_path, read_cityjson
from geotrack.io.cityjson_model import model_ground, model_layers
from geotrack.io.dsm import (
    DSM_LOW_M,
    CellMask,
    check_above_ground,
    dsm_layer,
    no_target_cells,
    node_ground,
    obstacle_footprints,
)
from geotrack.io.heights import DEFAULT_HEIGHT_M, STOREY_HEIGHT_M
from geotrack.io.layers import ObstacleLayer
from geotrack.io.mesh_files import MESH_SUFFIXES, mesh_ground, mesh_layer
from geotrack.io.rasters import RasterRead, read_dem, read_surface, surface_bytes
from geotrack.io.report import LoadReport
from geotrack.io.terrain import Terrain
from geotrack.io.vector import read_buildings
from geotrack.io.vegetation import Foliage, Vegetation, parse_foliage, read_vegetation
from geotrack.world.canopy import Canopy, crown_bytes
from geotrack.world.coverage import read_coverage
from geotrack.world.source import WorldSource

if TYPE_CHECKING:
    from geotrack.world.core import World


#: Margin (m) of the raster window around the buildings (or the ``around`` point) in
#: :meth:`World.from_files`: room for an orbit (default radius 150 m), its centre search
#: (up to one radius) and the target region beyond the last building.
RASTER_MARGIN_M = 1000.0


def raster_window(
    bbox: tuple[float, float, float, float] | None,
    bbox_crs: object,
    buildings: gpd.GeoDataFrame | None,
    around: tuple[float, float] | None,
    margin_m: float,
    what: str = "buildings",
) -> tuple[tuple[float, float, float, float] | None, object, str]:
    """The box in which a World reads its rasters, and why.

    Parameters
    ----------
    bbox : (west, south, east, north) or None
        The requested box (in ``bbox_crs``).
    bbox_crs : CRS-like
        CRS of ``bbox``.
    buildings : GeoDataFrame or None
        The buildings read (projected CRS, m).
    around : (lon, lat) or None
        A point (degrees) to read around when there is neither box nor buildings.
    margin_m : float
        Margin (m) around the buildings' extent or half side of the square
        around ``around``.
    what : str
        What ``buildings`` holds, for messages (``"buildings"``, ``"meshes"``).

    Returns
    -------
    (box, box_crs, why)
        ``bbox`` extended to the buildings read in it (they may reach past
        its edges); else the buildings' extent plus ``margin_m``; else the
        square around ``around`` (in its azimuthal equidistant CRS); else
        ``(None, bbox_crs, "the whole raster")``.
    """
    if bbox is not None and buildings is not None:
        boxes = np.array([bbox_in_crs(bbox, bbox_crs, buildings.crs), buildings.total_bounds])
        west, south = (float(v) for v in boxes[:, :2].min(axis=0))
        east, north = (float(v) for v in boxes[:, 2:].max(axis=0))
        return (west, south, east, north), buildings.crs, f"the bbox {tuple(bbox)}"
    if bbox is not None:
        return bbox, bbox_crs, f"the bbox {tuple(bbox)}"
    if buildings is not None:
        xmin, ymin, xmax, ymax = (float(v) for v in buildings.total_bounds)
        grown = (xmin - margin_m, ymin - margin_m, xmax + margin_m, ymax + margin_m)
        return grown, buildings.crs, f"the {what}' extent + {margin_m:g} m"
    if around is not None:
        lon, lat = (float(v) for v in around)
        if not (np.isfinite([lon, lat]).all() and abs(lon) <= 180.0 and abs(lat) <= 90.0):
            raise InputError(f"around: expected (lon, lat) in degrees, got {around!r}")
        local = CRS.from_proj4(f"+proj=aeqd +lat_0={lat} +lon_0={lon} +datum=WGS84 +units=m")
        box = (-margin_m, -margin_m, margin_m, margin_m)
        return box, local, f"{margin_m:g} m around lon {lon:.5f}, lat {lat:.5f}"
    return None, bbox_crs, "the whole raster"


def _crop(grid: Terrain, rasters: RasterRead) -> Terrain:
    """``grid`` cropped to the raster window of :meth:`World.from_files` (noted when the
    window did not hold the whole file; a window holding it leaves it, and says nothing)."""
    window = rasters["bbox"]
    if window is None:
        return grid
    rows, cols = grid.z.shape
    grid = grid.crop(*bbox_in_crs(window, rasters["bbox_crs"], grid.crs))
    report = rasters.get("report")
    holds = grid.z.shape == (rows, cols) and _window_holds_file(window, rasters["bbox_crs"], grid)
    if not holds and report is not None:
        report.note(
            f"{grid.source}: cropped to {rasters['area']}, {grid.z.shape[1]} x "
            f"{grid.z.shape[0]} of its {cols} x {rows} nodes"
        )
    return grid


def _window_holds_file(window: tuple, window_crs: object, grid: Terrain) -> bool:
    """Whether the raster window holds the whole file ``grid`` was read from (then the
    windowed read and the crop left every cell); False when that cannot be told."""
    try:
        with rasterio.open(grid.source) as src:
            if src.crs is None:
                return False
            w, s, e, n = bbox_in_crs(window, window_crs, src.crs)
            b = src.bounds
    except (OSError, rasterio.errors.RasterioError, InputError, ValueError):
        return False
    return bool(w <= b.left and s <= b.bottom and e >= b.right and n >= b.top)


def _canopy(
    paths: Sequence,
    plants: list[ObstacleLayer],
    model,
    crs: object,
    terrain: Terrain | None,
    foliage: Foliage,
    box: dict,
    report: LoadReport,
    budget: int,
) -> Canopy:
    """The vegetation of :meth:`World.from_files`: files (read in ``box``, the
    ``bbox`` / ``bbox_crs`` keywords) and 3-D model plant covers, placed on ``terrain``;
    no more trees than ``budget`` bytes hold (:func:`geotrack.world.canopy.crown_bytes`)."""
    frame = require_projected(parse_crs(crs))
    flora = Vegetation.empty(frame)
    flora.meshes.extend(plants)
    if plants:
        report.vegetation[f"{Path(model.source).name}: 3-D plant covers"] += len(model.vegetation)
    max_trees = max(budget, 0) // crown_bytes(parse_foliage(foliage))
    for path in paths:
        room = max_trees - len(flora.trees)
        read = read_vegetation(path, crs=frame, report=report, max_trees=room, **box)
        flora = flora.extend(read)
    canopy = Canopy.place(flora, terrain, report)
    k = parse_foliage(foliage)
    mode = "opaque" if k == "opaque" else f"K = {k:g} / m"
    report.note(
        f"vegetation: {len(canopy.centre):,} crowns, {len(canopy.triangles):,} canopy "
        f"triangles, foliage {mode}"
    )
    return canopy


def from_files(
    cls: type[World],
    buildings: str | os.PathLike | None = None,
    dem: str | os.PathLike | None = None,
    *,
    dsm: str | os.PathLike | None = None,
    meshes: Sequence[str | os.PathLike] = (),
    mesh_crs: object | None = None,
    mesh_origin: tuple[float, ...] | None = None,
    mesh_up: str | None = None,
    vegetation: str | os.PathLike | Sequence[str | os.PathLike] | None = None,
    foliage: Foliage = "opaque",
    crs: object | None = None,
    lod: str = "highest",
    include_tunnels: bool = False,
    default_height: float = DEFAULT_HEIGHT_M,
    storey_height: float = STOREY_HEIGHT_M,
    bbox: tuple[float, float, float, float] | None = None,
    bbox_crs: object = "EPSG:4326",
    around: tuple[float, float] | None = None,
    raster_margin_m: float = RASTER_MARGIN_M,
    raster_resolution: float | None = None,
    memory_budget: int | None = None,
    dem_crs: object | None = None,
    coverage: str | os.PathLike | shapely.Geometry | None = None,
) -> World:
    """Build a World from a buildings file, a DEM and/or a DSM GeoTIFF.

    Rasters are read only in the window the World needs (a windowed read,
    see :func:`raster_window`): the ``bbox`` when given, else the
    buildings' extent plus ``raster_margin_m``, else the square of half
    side ``raster_margin_m`` around ``around``, else the whole raster;
    a window over ``memory_budget`` is refused.

    Parameters
    ----------
    buildings : path, optional
        Any vector format GDAL reads, or OpenStreetMap ``.osm.pbf`` / ``.osm``
        (read by :func:`geotrack.io.vector.read_buildings`), or a CityJSON /
        CityJSONSeq 3-D city model (:mod:`geotrack.io.cityjson`: its solids
        go into the scene with their absolute heights, its footprints into
        :attr:`buildings`; without a DEM or DSM the ground is interpolated
        from the model's ground points); or a mesh file (``.obj``, ``.ply``,
        ``.glb``, ``.gltf``), taken as the first of ``meshes``.
    dem : path, optional
        GeoTIFF of ground heights (m), any CRS (read by :func:`geotrack.io.rasters.read_dem`).
    dsm : path, optional
        GeoTIFF of surface heights (m; roofs and trees baked in), any CRS
        (read by :func:`geotrack.io.rasters.read_surface`): an obstacle heightfield in
        the scene. With ``dem`` the DEM is the ground; without it the DSM
        is the ground too and targets stand only where it is locally flat
        and low (:mod:`geotrack.io.dsm`).
    meshes : sequence of paths
        OBJ / PLY / glTF / GLB obstacle meshes (:mod:`geotrack.io.mesh_files`),
        georeferenced by their ``.json`` sidecar or by ``mesh_crs`` /
        ``mesh_origin``. Without a DEM the ground under them is the lowest
        surface a vertical ray meets (not added to the scene); without
        footprints, targets stand only where no surface is above that ground.
    mesh_crs : CRS-like, optional
        CRS of ``mesh_origin``.
    mesh_origin : (X, Y[, Z]), optional
        Where a mesh vertex (0, 0, 0) is: in ``mesh_crs``, or lon/lat
        degrees (a local east-north-up frame) without it.
    mesh_up : {"z", "y"}, optional
        The meshes' up axis (``"y"``: glTF, x east, y up, z south).
    vegetation : path or sequence of paths, optional
        Trees and canopy areas (:func:`geotrack.io.vegetation.read_vegetation`:
        OSM, or any GIS layer of points, lines, polygons), placed on the
        ground. CityJSON plant covers in ``buildings`` join them.
    foliage : "opaque" or float
        Canopies as solids in the scene, or Beer–Lambert foliage with this
        extinction coefficient (1/m; see :meth:`transmittance`;
        :data:`geotrack.io.vegetation.DEFAULT_EXTINCTION_PER_M`).
    crs : CRS-like, optional
        World CRS (projected, metres). Default: the local UTM zone of the
        buildings (a CityJSON file's own projected CRS), else of the DEM,
        else of the DSM, else the meshes' CRS. Also the CRS of input files
        that have none.
    lod : str
        CityJSON level of detail: ``"highest"`` (per object) or e.g. ``"1.2"``, ``"2.2"``.
    include_tunnels : bool
        CityJSON tunnels as obstacles (default: not).
    default_height : float
        Height (m) of buildings without a usable height or level count.
    storey_height : float
        Metres per ``building:levels``.
    bbox : (west, south, east, north), optional
        Read only the buildings intersecting this box (in ``bbox_crs``),
        and keep only the DEM nodes over the box and those buildings.
    bbox_crs : CRS-like
        CRS of ``bbox`` (default lon/lat degrees).
    around : (lon, lat), optional
        Without ``bbox`` and buildings: read the rasters only within
        ``raster_margin_m`` of this point (degrees, WGS 84).
    raster_margin_m : float
        Margin (m) of the raster window around the buildings or ``around``
        (default :data:`RASTER_MARGIN_M`).
    raster_resolution : float, optional
        Read the rasters at this coarser cell size (m); default the file's.
    memory_budget : int, optional
        Bytes the rasters' surfaces may take (default
        :func:`geotrack.limits.memory_budget`: ``GEOTRACK_MEMORY_BUDGET``, else 4 GiB).
    dem_crs : CRS-like, optional
        CRS of a DEM file that declares none; default ``crs`` when given. A
        raster without a CRS is refused otherwise (never taken to be in the
        buildings' CRS); a DSM without one takes ``crs`` only.
    coverage : path or shapely geometry, optional
        Where the map is known, replacing the intersection of the sources'
        extents (:attr:`World.coverage`): any polygon file GDAL reads (several
        polygons allowed: their union), or a geometry in the World CRS.

    Returns
    -------
    World
        Its ``report`` says what was read, kept, skipped and repaired.

    Raises
    ------
    InputError
        Neither file given, a raster window over the memory budget, or any
        problem reading them (message names the file).

    Examples
    --------
    The demo city of ``data/`` (run from the repository's root):

    >>> from geotrack.world import World
    >>> world = World.from_files("data/demo_city.geojson", "data/demo_dem.tif")
    >>> world.crs.to_epsg(), len(world.buildings)
    (32611, 357)
    """
    arguments = {k: v for k, v in locals().items() if k != "cls"}  # recorded once it loaded
    meshes = [meshes] if isinstance(meshes, str | os.PathLike) else list(meshes)
    if buildings is not None and str(buildings).lower().endswith(MESH_SUFFIXES):
        meshes, buildings = [buildings, *meshes], None  # a mesh given as the buildings
    if buildings is None and dem is None and dsm is None and not meshes:
        if vegetation:
            raise InputError("vegetation alone is no map: give buildings, a DEM, a DSM or a mesh")
        raise InputError("no buildings and no DEM (or DSM, mesh): give at least one file")
    report = LoadReport()
    gdf = None
    world_crs = crs
    extents = {}
    model = None
    if buildings is not None and is_cityjson_path(buildings):
        model = read_cityjson(
            buildings, crs=crs, lod=lod, include_tunnels=include_tunnels, report=report
        )
        world_crs = model.crs
        if crs is not None:
            world_crs = require_projected(horizontal_crs(parse_crs(crs)))
        model = model.to_crs(world_crs)
        box = None
        if bbox is not None:
            box = shapely.box(*bbox_in_crs(bbox, bbox_crs, world_crs))
            model = model.clip(box)
            if len(model.footprints) == 0 and len(model.vegetation) == 0:
                raise InputError(f"{buildings}: no city objects inside bbox {tuple(bbox)}")
        gdf = model.footprints if len(model.footprints) else None
    elif buildings is not None:
        gdf = read_buildings(
            buildings,
            crs=crs,
            bbox=bbox,
            bbox_crs=bbox_crs,
            default_height=default_height,
            storey_height=storey_height,
            report=report,
        )
        world_crs = gdf.crs
        if bbox is not None:
            extents["buildings"] = shapely.box(*bbox_in_crs(bbox, bbox_crs, world_crs))
        else:  # every feature read, skipped ones too
            extents["buildings"] = gdf.attrs["read_extent"]
    mesh_layers = []
    for path in meshes:
        frame = None if world_crs is None else require_projected(parse_crs(world_crs))
        layer, world_crs = mesh_layer(
            path, frame, crs=mesh_crs, origin=mesh_origin, up=mesh_up, report=report
        )
        mesh_layers.append(layer)
    placed, what = gdf, "buildings"
    if gdf is None and mesh_layers:
        hull = shapely.union_all([layer.extent for layer in mesh_layers])
        placed, what = gpd.GeoDataFrame(geometry=[hull], crs=world_crs), "meshes"
    window, window_crs, why = raster_window(bbox, bbox_crs, placed, around, raster_margin_m, what)
    rasters: RasterRead = {
        "bbox": window,
        "bbox_crs": window_crs,
        "resolution": raster_resolution,
        "area": None if window is None else why,
        "report": report,
    }
    terrain = None
    budget = limits.memory_budget() if memory_budget is None else memory_budget
    if dem is not None:
        dem_file_crs = dem_crs if dem_crs is not None else crs
        terrain = _crop(
            read_dem(dem, crs=world_crs, dem_crs=dem_file_crs, **(rasters | {"max_bytes": budget})),
            rasters,
        )
        world_crs = terrain.crs
        budget -= surface_bytes(terrain.z.size)
    layers: list[ObstacleLayer] = []
    no_target: list[CellMask] = []
    ground_kind = "DEM"
    plants: list[ObstacleLayer] = []  # 3-D model plant covers: closed canopy volumes
    if model is not None:
        for layer in model_layers(model, box):
            (plants if layer.name == "vegetation" else layers).append(layer)
    if dsm is not None:
        surface = _crop(
            read_surface(
                dsm, kind="DSM", crs=world_crs, file_crs=crs, file_crs_params=("crs",),
                **(rasters | {"max_bytes": budget}),
            ),
            rasters,
        )  # fmt: skip
        world_crs = surface.crs
        budget -= surface_bytes(surface.z.size)
        base = node_ground(surface, terrain)
        if terrain is not None:
            check_above_ground(surface, base, terrain.source, report)
        mask = no_target_cells(surface, terrain, base)
        no_target.append(mask)
        if gdf is None:  # footprints of what stands on the ground: sampling, roofs, plots
            gdf = obstacle_footprints(surface, terrain, "dsm", base)
            report.note(f"DSM {surface.source}: {len(gdf):,} raised areas as footprints")
        if terrain is None:
            terrain, ground_kind = surface, "DSM"
            rule = "flat and low"
        else:
            layers.append(dsm_layer(surface))
            rule = f"at most {DSM_LOW_M:g} m above the DEM"
        report.note(
            f"DSM {surface.source}: targets only where it is {rule} "
            f"({100.0 * (1.0 - mask.fraction):.0f} % of its cells)"
        )
    if model is not None and terrain is None:
        terrain, ground_kind = model_ground(model), "model ground"
        report.note(
            f"{terrain.source}: no DEM, ground interpolated from "
            f"{len(model.ground_points):,} ground points of the model"
        )
    layers += mesh_layers
    in_scene = True
    if mesh_layers and (terrain is None or gdf is None):
        ground, mask, top = mesh_ground(mesh_layers, CRS.from_user_input(world_crs))
        if gdf is None:
            no_target.append(mask)
            gdf = obstacle_footprints(top, ground, "mesh")
        if terrain is None:
            terrain, ground_kind, in_scene = ground, "mesh ground", False
        report.note(
            f"meshes: ground and target cells from vertical rays on a {ground.dx:.3g} m grid "
            f"(targets on {100.0 * (1.0 - mask.fraction):.0f} % of its cells)"
        )
    paths = [vegetation] if isinstance(vegetation, str | os.PathLike) else vegetation
    canopy = None
    if paths or plants:
        where = {"bbox": bbox, "bbox_crs": bbox_crs}
        canopy = _canopy(
            paths or (), plants, model, world_crs, terrain, foliage, where, report, budget
        )
    if isinstance(coverage, str | os.PathLike):
        if world_crs is None:
            raise InputError(f"{coverage}: a coverage file needs a map in a known CRS")
        coverage = read_coverage(coverage, world_crs)
    world = cls.from_geodataframe(
        gdf,
        terrain,
        crs=world_crs,
        report=report,
        layers=layers,
        no_target=no_target,
        extents=extents,
        ground_kind=ground_kind,
        ground_in_scene=in_scene,
        canopy=canopy,
        foliage=foliage,
        coverage=coverage,
    )
    # recorded after the readers, whose messages name a missing or unreadable file best
    world.source = WorldSource.of(**arguments)
    return world


def from_source(cls: type[World], source: WorldSource, *, shared: bool = False) -> World:
    """The World of ``source`` (:attr:`World.source`): :meth:`World.from_files` of its arguments.

    Workers of a batch rebuild the client's World this way (the files as
    given; :meth:`~geotrack.world.source.WorldSource.checked` re-finds and
    checks them first).

    Parameters
    ----------
    source : WorldSource
        The record.
    shared : bool
        Build it once per process and source, and share it (a Dask worker's
        World, used by task after task); the cache holds two Worlds.

    Examples
    --------
    >>> from geotrack.world import World
    >>> world = World.from_files("data/demo_city.geojson", "data/demo_dem.tif")
    >>> again = World.from_source(world.source)
    >>> again.source == world.source, again.n_triangles == world.n_triangles
    (True, True)
    """
    if shared:
        return _shared_world(cls, source)  # type: ignore[arg-type]  # classes hash
    return cls.from_files(**source.arguments())


@functools.lru_cache(maxsize=2)
def _shared_world(cls: type[World], source: WorldSource) -> World:
    return cls.from_files(**source.arguments())
