"""The map options of the command line and the World they make.

:func:`world_options` adds the map options (``--buildings``, ``--dem``,
``--dsm``, ``--mesh`` and its georeference, ``--vegetation``, ``--foliage``,
``--lod``, ``--bbox``, ``--crs``, ``--dem-crs``, ...); the decorated command
receives their record, a :class:`geotrack.world.source.WorldSource` (its input
files: ``file_paths()``), and loads the World with :func:`load_world`.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import click
from geotrack_cli.console import activity
from geotrack_cli.options import EXISTING_FILE, POSITIVE
from geotrack_cli.params import BBOX, FOLIAGE, ORIGIN, finite, parse_coordinates

from geotrack.errors import InputError
from geotrack.io.heights import DEFAULT_HEIGHT_M, STOREY_HEIGHT_M
from geotrack.limits import MAX_TARGET_HEIGHT_M
from geotrack.world.source import WorldSource

if TYPE_CHECKING:
    from geotrack.world import World


def load_world(source: WorldSource) -> tuple[World, float]:
    """The World of a command's map options and the wall time (s) its loading took.

    Raises
    ------
    InputError
        No map file given (the message names the options), or anything the
        loaders reject.
    """
    if not source.has_map:
        raise InputError("give --buildings FILE, --dem FILE, --dsm FILE and/or --mesh FILE")
    from geotrack.world import World  # deferred: Open3D is slow to import

    start = time.perf_counter()
    with activity(f"loading {source.describe()}"):
        world = World.from_source(source)
    return world, time.perf_counter() - start


def world_options(command: Callable) -> Callable:
    """Decorator adding the World input options; the command receives ``map_source``.

    Adds ``--buildings FILE`` (GIS, OSM or CityJSON), ``--dem FILE``,
    ``--dsm FILE``, ``--mesh FILE`` (repeatable) with ``--mesh-crs``,
    ``--mesh-origin`` and ``--mesh-up``, ``--vegetation FILE`` (repeatable),
    ``--foliage``, ``--lod``, ``--tunnels``, ``--bbox W,S,E,N``,
    ``--bbox-crs CRS``, ``--crs CRS``, ``--dem-crs CRS``, ``--raster-resolution M``,
    ``--default-height M``, ``--storey-height M`` and ``--coverage FILE``, and
    calls the command
    with ``map_source=<WorldSource>`` in place of those options (the files
    recorded now): the command loads the World when it is ready (after
    checking its outputs, :func:`load_world`). Rasters are read
    around a command's ``--target LON,LAT`` when there is no box and no
    buildings.
    """

    @functools.wraps(command)
    def wrapper(
        *args: Any,
        buildings: Path | None,
        dem: Path | None,
        dsm: Path | None,
        mesh: tuple[Path, ...],
        mesh_crs: str | None,
        mesh_origin: tuple[float, ...] | None,
        mesh_up: str | None,
        vegetation: tuple[Path, ...],
        foliage: str | float,
        lod: str,
        tunnels: bool,
        bbox: tuple[float, float, float, float] | None,
        bbox_crs: str,
        crs: str | None,
        dem_crs: str | None,
        raster_resolution: float | None,
        default_height: float,
        storey_height: float,
        coverage: Path | None,
        **kwargs: Any,
    ) -> Any:
        options = {
            "mesh_crs": mesh_crs,
            "mesh_origin": mesh_origin,
            "mesh_up": mesh_up,
            "foliage": foliage,
            "lod": lod,
            "include_tunnels": tunnels,
            "bbox": bbox,
            "bbox_crs": bbox_crs,
            "crs": crs,
            "dem_crs": dem_crs,
            "around": _lonlat_target(kwargs),
            "raster_resolution": raster_resolution,
            "default_height": default_height,
            "storey_height": storey_height,
        }
        source = WorldSource.of(
            buildings=buildings, dem=dem, dsm=dsm, meshes=mesh, vegetation=vegetation,
            coverage=coverage, **options,
        )  # fmt: skip
        return command(*args, map_source=source, **kwargs)

    decorators = [
        click.option("--buildings", type=EXISTING_FILE,
                     help="Building footprints (any GDAL vector, .osm.pbf, .osm) or a CityJSON "
                          "3-D city model (.city.json, .city.jsonl)."),
        click.option("--dem", type=EXISTING_FILE, help="Terrain GeoTIFF (any CRS)."),
        click.option("--dsm", type=EXISTING_FILE,
                     help="Surface model GeoTIFF (roofs, trees): an obstacle heightfield; without "
                          "--dem also the ground, targets only where it is flat and low."),
        click.option("--mesh", type=EXISTING_FILE, multiple=True,
                     help="Obstacle mesh (.obj, .ply, .glb, .gltf), georeferenced by its .json "
                          "sidecar or --mesh-crs/--mesh-origin. Repeatable."),
        click.option("--mesh-crs", metavar="CRS", help="CRS of --mesh-origin."),
        click.option("--mesh-origin", type=ORIGIN,
                     help="Where mesh vertex (0,0,0) is: X,Y[,Z] in --mesh-crs, or LON,LAT[,Z] "
                          "(a local east-north-up frame)."),
        click.option("--mesh-up", type=click.Choice(["z", "y"]),
                     help="Mesh up axis: z (x east, y north) or y (glTF, OSM2World: x east, "
                          "z south) [default: sidecar, else y for glTF, z otherwise]."),
        click.option("--vegetation", type=EXISTING_FILE, multiple=True,
                     help="Trees and woods: OSM (.osm.pbf, .osm) or a GIS layer of points "
                          "(crowns), lines (tree rows), polygons (canopies). Repeatable."),
        click.option("--foliage", type=FOLIAGE, default="opaque", show_default=True,
                     help="Canopies as solids, or Beer-Lambert foliage with extinction "
                          "coefficient K (1/m): a sight line through L m of canopy is seen "
                          "with probability exp(-K L); beer-lambert = K 0.5 (leaf-on urban "
                          "trees)."),
        click.option("--lod", default="highest", show_default=True, metavar="1.2|2.2|highest",
                     help="CityJSON level of detail."),
        click.option("--tunnels", is_flag=True, help="CityJSON tunnels as obstacles."),
        click.option("--bbox", type=BBOX, help="Read only this box W,S,E,N (see --bbox-crs)."),
        click.option("--bbox-crs", default="EPSG:4326", show_default=True, metavar="CRS",
                     help="CRS of --bbox."),
        click.option("--crs", metavar="CRS",
                     help="World CRS (projected, metres), also the CRS of inputs that have "
                          "none; default: local UTM zone."),
        click.option("--dem-crs", metavar="CRS",
                     help="CRS of a --dem that declares none [default: --crs; else refused]."),
        click.option("--raster-resolution", type=POSITIVE, metavar="M",
                     help="Read --dem/--dsm at this coarser cell size (m; overviews)."),
        click.option("--default-height", type=finite(0, MAX_TARGET_HEIGHT_M, min_open=True),
                     default=DEFAULT_HEIGHT_M, show_default=True, metavar="M",
                     help="Height (m) of buildings with no usable height or levels."),
        click.option("--storey-height", type=finite(0, 100, min_open=True),
                     default=STOREY_HEIGHT_M, show_default=True, metavar="M",
                     help="Height (m) of one storey for building:levels."),
        click.option("--coverage", type=EXISTING_FILE,
                     help="Where the map is known: polygons (any GIS vector file; their "
                          "union) replacing the default, the intersection of the sources' "
                          "extents (the --bbox or the hull of every building read, the valid "
                          "DEM/DSM cells, each layer's)."),
    ]  # fmt: skip
    for decorate in reversed(decorators):
        wrapper = decorate(wrapper)
    return wrapper


def _lonlat_target(options: dict[str, Any]) -> tuple[float, float] | None:
    """A command's ``--target`` as (lon, lat) when it is one lon/lat text, else None (``plan``'s
    repeatable ``--target`` given once counts as one; several read the rasters whole)."""
    target = options.get("target")
    if isinstance(target, tuple) and len(target) == 1:
        target = target[0]
    if not isinstance(target, str) or options.get("target_crs"):
        return None
    try:
        lon, lat = parse_coordinates(target, 2, "xy")
    except ValueError:
        return None
    return (lon, lat) if abs(lon) <= 180.0 and abs(lat) <= 90.0 else None


__all__ = ["load_world", "world_options"]
