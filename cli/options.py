"""Reusable pieces of the ``geotrack`` command line.

- ``LONLAT``, ``BBOX``, ``ORIGIN``, ``FOLIAGE``, :func:`finite`: the click
  parameter types of :mod:`geotrack_cli.params`, re-exported here; ``FINITE``,
  ``POSITIVE``, ``RADIUS`` (finite numbers: NaN and infinities are refused),
  ``SEED``.
- :func:`world_options`: the map options (``--buildings``, ``--dem``,
  ``--dsm``, ``--mesh`` and its georeference, ``--vegetation``, ``--foliage``,
  ``--lod``, ``--bbox``, ``--crs``, ``--dem-crs``, ...); the decorated command receives a
  :class:`MapFiles` (its input files, and ``load()`` for the World).
- :func:`plan_options`: the planner options (PlanConfig fields), the
  sensor's included.
- :func:`sensor_options`: ``--max-range``, ``--min-elevation``,
  ``--max-elevation``; the command receives the limits given
  (``sensor_changes``) to apply to a :class:`~geotrack.sensor.Sensor`.
- :func:`mission_options`: ``--home/--altitude-step/--firmware``; the
  command receives a :class:`~geotrack.autopilot.MissionConfig`.
- :func:`target_option`: ``--target LON,LAT``, given at most once.
- :func:`out_option`: ``--out`` (a folder, or a file).
- :func:`json_option` / :func:`echo_json`: ``--json`` machine-readable stdout.
- :func:`progress`: a tqdm progress bar on stderr, off when stderr is not a
  terminal (pipes, CI) or with ``--quiet`` (:func:`quiet_option`);
  :func:`activity`: a bar whose clock ticks through one long step.
- :func:`warn`: one ``geotrack: warning:`` line on stderr.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import sys
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import click
import numpy as np
from tqdm import tqdm

from geotrack.errors import InputError
from geotrack.heights import DEFAULT_HEIGHT_M, STOREY_HEIGHT_M
from geotrack.limits import (
    MAX_AIRSPEED_MPS,
    MAX_ALTITUDE_M,
    MAX_CLEARANCE_M,
    MAX_N_THETA,
    MAX_RADIUS_M,
    MAX_SAMPLES,
    MAX_SENSOR_RANGE_M,
    MAX_TARGET_HEIGHT_M,
    MIN_RADIUS_M,
)

if TYPE_CHECKING:
    from geotrack.sensor import Sensor
    from geotrack.world import World
from geotrack_cli.params import BBOX, FOLIAGE, INTERVAL, LONLAT, ORIGIN, finite, parse_coordinates

#: Click type of an input file that must exist (a :class:`~pathlib.Path`).
EXISTING_FILE = click.Path(exists=True, dir_okay=False, path_type=Path)
#: Click type of any finite number.
FINITE = finite()
#: Click type of a finite, strictly positive number (metres, seconds, m/s).
POSITIVE = finite(0, min_open=True)
#: Click type of an orbit radius (m), within :mod:`geotrack.limits`.
RADIUS = finite(MIN_RADIUS_M, MAX_RADIUS_M)
#: Click type of a random seed: numpy's seeds are non-negative integers.
SEED = click.IntRange(min=0)


@dataclass(frozen=True)
class MapFiles:
    """The map inputs of a command (``--buildings``, ``--dem``, ...) and how to load them.

    Attributes
    ----------
    buildings, dem, dsm : Path or None
        Building file (GIS, OSM or CityJSON), DEM and DSM GeoTIFFs.
    meshes, vegetation : tuple of Path
        Obstacle meshes and vegetation files.
    options : dict
        The other keyword arguments of :meth:`geotrack.world.World.from_files`
        (``mesh_crs``, ``mesh_origin``, ``mesh_up``, ``foliage``, ``lod``,
        ``include_tunnels``, ``bbox``, ``bbox_crs``, ``crs``, ``dem_crs``, ``around``,
        ``raster_resolution``, ``default_height``, ``storey_height``).
    """

    buildings: Path | None
    dem: Path | None
    options: dict = field(default_factory=dict)
    dsm: Path | None = None
    meshes: tuple[Path, ...] = ()
    vegetation: tuple[Path, ...] = ()
    coverage: Path | None = None

    @classmethod
    def recorded(cls, files: dict[str, Any], world_options: dict[str, Any]) -> MapFiles:
        """The map files among a plan's checked input files, with its World options.

        Parameters
        ----------
        files : dict
            :meth:`geotrack.planfile.PlanInputs.checked_files`.
        world_options : dict
            :meth:`geotrack.planfile.PlanInputs.world_options`.
        """
        return cls(
            files.get("buildings"), files.get("dem"), world_options, files.get("dsm"),
            tuple(files.get("meshes") or ()), tuple(files.get("vegetation") or ()),
            files.get("coverage"),
        )  # fmt: skip

    @classmethod
    def of_plan(cls, doc: dict, name: str) -> MapFiles:
        """The map files a ``plan.json`` records, re-opened and checked, with its World options.

        Raises
        ------
        InputError
            The plan records no inputs, or a file is missing or has changed.
        """
        from geotrack.planfile import PlanInputs

        recorded = PlanInputs.from_document(doc, name)
        return cls.recorded(recorded.checked_files(name), recorded.world_options())

    @property
    def given(self) -> bool:
        """Whether a map file (buildings, DEM, DSM or mesh) is given."""
        return any(p is not None for p in (self.buildings, self.dem, self.dsm)) or bool(self.meshes)

    @property
    def inputs(self) -> dict[str, Path | list[Path] | None]:
        """The input files by library parameter name (no output may replace them)."""
        return {
            "buildings": self.buildings,
            "dem": self.dem,
            "dsm": self.dsm,
            "meshes": list(self.meshes),
            "vegetation": list(self.vegetation),
            "coverage": self.coverage,
        }

    def world_arguments(self) -> dict[str, Any]:
        """The keyword arguments of :meth:`geotrack.world.World.from_files` for these files."""
        return {**self.inputs, **self.options}  # the input files are arguments of the same name

    def load(self) -> tuple[World, float]:
        """The World of these files and the wall time (s) its loading took.

        Raises
        ------
        InputError
            No map file given (the message names the options), or anything the
            loaders reject.
        """
        if not self.given:
            raise InputError("give --buildings FILE, --dem FILE, --dsm FILE and/or --mesh FILE")
        from geotrack.world import World  # deferred: Open3D is slow to import

        files = [self.buildings, self.dem, self.dsm, *self.meshes, *self.vegetation]
        names = ", ".join(p.name for p in files if p is not None)
        start = time.perf_counter()
        with activity(f"loading {names}"):
            world = World.from_files(**self.world_arguments())
        return world, time.perf_counter() - start


def world_options(command: Callable) -> Callable:
    """Decorator adding the World input options; the command receives ``map_files``.

    Adds ``--buildings FILE`` (GIS, OSM or CityJSON), ``--dem FILE``,
    ``--dsm FILE``, ``--mesh FILE`` (repeatable) with ``--mesh-crs``,
    ``--mesh-origin`` and ``--mesh-up``, ``--vegetation FILE`` (repeatable),
    ``--foliage``, ``--lod``, ``--tunnels``, ``--bbox W,S,E,N``,
    ``--bbox-crs CRS``, ``--crs CRS``, ``--dem-crs CRS``, ``--raster-resolution M``,
    ``--default-height M``, ``--storey-height M`` and ``--coverage FILE``, and
    calls the command
    with ``map_files=<MapFiles>`` in place of those options: the command loads
    the World when it is ready (after checking its outputs). Rasters are read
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
        map_files = MapFiles(buildings, dem, options, dsm, tuple(mesh), tuple(vegetation), coverage)
        return command(*args, map_files=map_files, **kwargs)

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
    """A command's ``--target`` as (lon, lat) when it is lon/lat text, else None."""
    target = options.get("target")
    if not isinstance(target, str) or options.get("target_crs"):
        return None
    try:
        lon, lat = parse_coordinates(target, 2, "xy")
    except ValueError:
        return None
    return (lon, lat) if abs(lon) <= 180.0 and abs(lat) <= 90.0 else None


#: The sensor's default, said loudly wherever it is offered.
NO_RANGE_HELP = (
    "DEFAULT: NO RANGE LIMIT, the target counts as seen at any distance; "
    "give your camera's range for figures that mean something"
)


def sensor_options(default: Sensor | None = None, *, plan_default: bool = False) -> Callable:
    """Decorator adding the sensor options; the command receives ``sensor_changes``.

    Adds ``--max-range M``, ``--min-elevation DEG`` and ``--max-elevation DEG``
    and calls the command with ``sensor_changes``, a dict of the
    :class:`~geotrack.sensor.Sensor` fields given (empty when none was), in
    place of them: :func:`changed_sensor` applies them to the sensor they
    change (the command's default, or a plan's).

    Parameters
    ----------
    default : Sensor, optional
        The command's default sensor, for the help texts (default ``Sensor()``).
    plan_default : bool
        Help texts say the default is the plan's (``visibility --plan``).
    """
    from geotrack.sensor import Sensor

    d = Sensor() if default is None else default
    where = "the plan's, else " if plan_default else ""
    if d.max_range_m is None:
        range_help = f"{where}{NO_RANGE_HELP}"
    else:
        range_help = f"[default: {where}{d.max_range_m:g} m]"

    def decorate(command: Callable) -> Callable:
        @functools.wraps(command)
        def wrapper(
            *args: Any,
            max_range_m: float | None,
            min_elevation_deg: float | None,
            max_elevation_deg: float | None,
            **kwargs: Any,
        ) -> Any:
            given = {
                "max_range_m": max_range_m,
                "min_elevation_deg": min_elevation_deg,
                "max_elevation_deg": max_elevation_deg,
            }
            changes = {k: v for k, v in given.items() if v is not None}
            return command(*args, sensor_changes=changes, **kwargs)

        decorators = [
            click.option("--max-range", "max_range_m",
                         type=finite(0, MAX_SENSOR_RANGE_M, min_open=True), metavar="M",
                         help=f"Sensor range (m): a longer line of sight is not seen. "
                              f"{range_help}."),
            click.option("--min-elevation", "min_elevation_deg",
                         type=finite(-90, 90), metavar="DEG",
                         help="Lowest elevation (deg) of the UAV seen from the target "
                              f"(grazing limit, inclusive) [default: {where}"
                              f"{d.min_elevation_deg:g}]."),
            click.option("--max-elevation", "max_elevation_deg",
                         type=finite(-90, 90), metavar="DEG",
                         help="Highest elevation (deg, inclusive; < 90: the gimbal cannot look "
                              f"straight down) [default: {where}{d.max_elevation_deg:g}]."),
        ]  # fmt: skip
        for add in reversed(decorators):
            wrapper = add(wrapper)
        return wrapper

    return decorate


def plan_options(*, exclude: tuple[str, ...] = (), **defaults: Any) -> Callable:
    """Decorator adding the planner options shared by ``plan``, ``demo`` and ``simulate``.

    Parameters
    ----------
    exclude : tuple of str
        PlanConfig fields not offered (``simulate`` chooses the optimiser
        with ``--strategies``, so it leaves out ``method``).
    **defaults
        PlanConfig fields whose command-line default differs from
        PlanConfig's own (``geotrack demo`` uses a 400 m sensor range:
        ``sensor=Sensor(400.0)``).

    Returns
    -------
    callable
        The decorator; the command receives PlanConfig keyword arguments
        (``sensor`` included: the default sensor when no sensor option was given).
    """
    from geotrack.config import ALTITUDE_REFS, LOS_MODES, METHODS, UNKNOWN_POLICIES, PlanConfig

    d = PlanConfig(**defaults)
    options = {
        "n_uavs": click.option("--uavs", "n_uavs", type=click.IntRange(1, MAX_N_THETA),
                               default=d.n_uavs, show_default=True, metavar="N",
                               help="Number of UAVs on the orbit (at most --n-theta)."),
        "radius_m": click.option("--radius", "radius_m", type=RADIUS, default=d.radius_m,
                                 show_default=True, metavar="M",
                                 help="Orbit radius (m): minimum turn radius."),
        "altitude_m": click.option("--altitude", "altitude_m",
                                   type=finite(-MAX_ALTITUDE_M, MAX_ALTITUDE_M),
                                   default=d.altitude_m, show_default=True, metavar="M",
                                   help="Orbit altitude (m), see --altitude-ref."),
        "altitude_ref": click.option(
            "--altitude-ref", type=click.Choice(ALTITUDE_REFS), default=d.altitude_ref,
            show_default=True,
            help="--altitude above the target's ground (agl) or sea level (amsl)."),
        "target_speed_mps": click.option("--target-speed", "target_speed_mps", type=POSITIVE,
                                         default=d.target_speed_mps, show_default=True,
                                         metavar="MPS", help="Maximum target speed (m/s)."),
        "t_opt_s": click.option("--t-opt", "t_opt_s", type=POSITIVE, default=d.t_opt_s,
                                show_default=True, metavar="S",
                                help="Planning horizon (s); target region radius t_opt x speed."),
        "n_theta": click.option("--n-theta", type=click.IntRange(4, MAX_N_THETA),
                                default=d.n_theta, show_default=True, metavar="K",
                                help="Orbit waypoints."),
        "n_ground": click.option("--n-ground", type=click.IntRange(1, MAX_SAMPLES),
                                 default=d.n_ground, show_default=True, metavar="N",
                                 help="Target-region samples (with --n-theta, within the "
                                      "memory budget: GEOTRACK_MEMORY_BUDGET, default 4 GiB)."),
        "method": click.option("--method", type=click.Choice(METHODS), default=d.method,
                               show_default=True, help="Orbit-centre optimiser."),
        "los": click.option("--los", type=click.Choice(LOS_MODES), default=d.los,
                            show_default=True,
                            help="Exact ray casting or the paper's roof-sample approximation."),
        "clearance_m": click.option(
            "--clearance", "clearance_m", type=finite(0, MAX_CLEARANCE_M), default=d.clearance_m,
            show_default=True, metavar="M",
            help="Minimum clearance of the orbit over buildings and terrain (m)."),
        "radius_range_m": click.option(
            "--radius-range", "radius_range_m", type=INTERVAL,
            help="Radii (m) the global method may choose from [default: --radius only]."),
        "altitude_range_m": click.option(
            "--altitude-range", "altitude_range_m", type=INTERVAL,
            help="Altitudes (m, see --altitude-ref) the global method may choose from "
                 "[default: --altitude only]."),
        "unknown": click.option(
            "--unknown", type=click.Choice(UNKNOWN_POLICIES), default=d.unknown,
            show_default=True,
            help="A line of sight leaving the known map (its coverage): not seen (blocked), "
                 "or as the ray cast says (open: the space beyond the data is empty)."),
        "min_separation_deg": click.option(
            "--min-separation", "min_separation_deg", type=finite(0, 360, min_open=True),
            metavar="DEG",
            help="Smallest phase difference between two UAVs (degrees) "
                 "[default: 360 / (4 x --uavs)]."),
        "seed": click.option("--seed", type=SEED, default=d.seed, show_default=True,
                             help="Seed of every random draw (same seed, same plan)."),
        "airspeed_mps": click.option(
            "--airspeed", "airspeed_mps", type=finite(0, MAX_AIRSPEED_MPS, min_open=True),
            default=d.airspeed_mps,
            show_default=True, metavar="MPS",
            help="UAV cruise airspeed (m/s): the missions' speed and the closed loop's."),
    }  # fmt: skip
    decorators = [add for name, add in options.items() if name not in exclude]

    def decorate(command: Any) -> Any:
        @functools.wraps(command)
        def wrapper(*args: Any, sensor_changes: dict, **kwargs: Any) -> Any:
            return command(*args, sensor=changed_sensor(d.sensor, sensor_changes), **kwargs)

        wrapped = sensor_options(d.sensor)(wrapper)
        for add in reversed(decorators):
            wrapped = add(wrapped)
        return wrapped

    return decorate


def changed_sensor(sensor: Sensor, changes: dict) -> Sensor:
    """``sensor`` with the limits of ``changes`` (from :func:`sensor_options`) replaced.

    Raises
    ------
    InputError
        Limits that do not make a sensor (e.g. ``--min-elevation`` above
        ``--max-elevation``): exit 2.
    """
    return dataclasses.replace(sensor, **changes)


def mission_options(command: Callable) -> Callable:
    """Decorator adding the mission options; the command receives ``mission``.

    Adds ``--home LON,LAT``, ``--altitude-step M`` and ``--firmware
    px4|ardupilot`` and calls the command with
    ``mission=<geotrack.autopilot.MissionConfig>`` in place of those options.
    """
    from geotrack.autopilot import FIRMWARES, MissionConfig

    @functools.wraps(command)
    def wrapper(
        *args: Any,
        home: tuple[float, float] | None,
        altitude_step: float,
        firmware: Any,
        **kwargs: Any,
    ) -> Any:
        mission = MissionConfig(firmware=firmware, altitude_step_m=altitude_step, home_lonlat=home)
        return command(*args, mission=mission, **kwargs)

    decorators = [
        click.option("--home", type=LONLAT,
                     help="Home / launch point LON,LAT [default: the open ground nearest the "
                          "orbit centre, clear of buildings and no-fly zones]."),
        click.option("--altitude-step", type=finite(0, MAX_ALTITUDE_M), default=0.0,
                     show_default=True, metavar="M",
                     help="Vertical separation: UAV k flies k x M metres higher."),
        click.option("--firmware", type=click.Choice(FIRMWARES), default=FIRMWARES[0],
                     show_default=True, help="Autopilot of the QGroundControl missions."),
    ]  # fmt: skip
    for decorate in reversed(decorators):
        wrapper = decorate(wrapper)
    return wrapper


def _one_target(ctx: click.Context, param: click.Parameter, value: tuple[str, ...]) -> str | None:
    """The one ``--target`` given (None when absent); several are a usage error."""
    if len(value) > 1:
        raise click.BadParameter(
            f"given {len(value)} times: planning for several targets is not supported yet, "
            "give one",
            ctx,
            param,
        )
    return value[0] if value else None


def target_option(*, required: bool, help: str) -> Callable:
    """Decorator adding ``--target LON,LAT`` (parameter ``target``, a str or None).

    A repeated ``--target`` is a usage error (exit 2): one target per run
    until several can be planned for.
    """
    return click.option(
        "--target",
        "target",
        multiple=True,
        required=required,
        metavar="LON,LAT",
        callback=_one_target,
        help=help,
    )


def out_option(
    default: str | None = None, *, file: bool = False, help: str | None = None
) -> Callable:
    """Decorator adding ``--out`` (a :class:`~pathlib.Path`): an output folder, or a file.

    Parameters
    ----------
    default : str, optional
        Default folder; None makes ``--out`` required.
    file : bool
        ``--out`` names a file (``visibility``, ``mesh``), not a folder.
    help : str, optional
        Help text (default: the folder's).
    """
    return click.option(
        "--out",
        "out",
        type=click.Path(file_okay=file, dir_okay=not file, path_type=Path),
        default=default,
        required=default is None,
        show_default=default is not None,
        help=help or "Output folder (created if missing; its content is replaced as a whole).",
    )


def warn(message: str) -> None:
    """Print ``geotrack: warning: <message>`` (one line) on stderr."""
    click.echo(f"geotrack: warning: {message}", err=True)


def json_option(command: Callable) -> Callable:
    """Decorator adding the ``--json`` flag (parameter ``as_json``)."""
    return click.option(
        "--json", "as_json", is_flag=True, help="Print machine-readable JSON on stdout."
    )(command)


def _jsonable(obj: Any) -> Any:
    """``json.dumps`` fallback for NumPy scalars/arrays, paths, sets and counters."""
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    if isinstance(obj, set | frozenset):
        return sorted(obj)
    raise TypeError(f"{type(obj).__name__} is not JSON serialisable")


def to_json(obj: Any) -> str:
    """Indented JSON text of ``obj`` (NumPy values converted; NaN/inf rejected)."""
    return json.dumps(obj, indent=2, allow_nan=False, default=_jsonable)


def echo_json(obj: Any) -> None:
    """Print ``obj`` as indented JSON on stdout."""
    click.echo(to_json(obj))


#: Key of the ``--quiet`` flag in the click context's ``meta``.
QUIET = "geotrack.quiet"
#: Seconds between two redraws of an :func:`activity` bar.
ACTIVITY_REFRESH_S = 0.5


def _set_quiet(ctx: click.Context, param: click.Parameter, value: bool) -> None:
    if value:
        ctx.meta[QUIET] = True


def quiet_option(command: Callable) -> Callable:
    """Decorator adding ``--quiet`` / ``-q``: no progress bars (kept in the click context)."""
    return click.option(
        "--quiet",
        "-q",
        is_flag=True,
        expose_value=False,
        callback=_set_quiet,
        help="No progress bars (they are shown only on a terminal anyway).",
    )(command)


def progress_enabled() -> bool:
    """Whether progress bars are shown: stderr is a terminal and ``--quiet`` was not given."""
    ctx = click.get_current_context(silent=True)
    quiet = ctx is not None and bool(ctx.meta.get(QUIET))
    return sys.stderr.isatty() and not quiet


def progress(iterable: Iterable | None = None, *, total: int | None = None, desc: str = "") -> tqdm:
    """A tqdm progress bar on stderr, shown only when :func:`progress_enabled`.

    Parameters
    ----------
    iterable : iterable, optional
        Items to iterate over; or use the bar manually with ``update(n)``.
    total : int, optional
        Number of steps (default ``len(iterable)`` when available).
    desc : str
        Label shown before the bar.

    Returns
    -------
    tqdm
        Iterate over it, or use it as a context manager and call ``update``.
    """
    return tqdm(
        iterable,
        total=total,
        desc=desc,
        file=sys.stderr,
        disable=not progress_enabled(),
        dynamic_ncols=True,
        leave=False,
    )


@contextmanager
def activity(desc: str) -> Iterator[tqdm]:
    """A bar for one long step of unknown length: its label and a clock that ticks.

    The bar is redrawn every :data:`ACTIVITY_REFRESH_S` seconds by a helper
    thread (the step itself reports nothing) and removed when the step ends.
    """
    with progress(total=1, desc=desc) as bar:
        done = threading.Event()

        def tick() -> None:
            while not done.wait(ACTIVITY_REFRESH_S):
                bar.refresh()

        clock = threading.Thread(target=tick, daemon=True)
        if not bar.disable:
            clock.start()
        try:
            yield bar
        finally:
            done.set()
            if clock.is_alive():
                clock.join()
        bar.update(1)


def frame_counter(bar: tqdm) -> Callable[[int, int], None]:
    """A ``progress_callback(i, n)`` (matplotlib's animation writers) advancing ``bar``."""

    def advance(i: int, n: int) -> None:
        bar.total = n
        bar.update(1)

    return advance


__all__ = [
    "BBOX",
    "EXISTING_FILE",
    "FOLIAGE",
    "LONLAT",
    "ORIGIN",
    "POSITIVE",
    "MapFiles",
    "activity",
    "echo_json",
    "frame_counter",
    "json_option",
    "mission_options",
    "out_option",
    "parse_coordinates",
    "plan_options",
    "progress",
    "progress_enabled",
    "quiet_option",
    "target_option",
    "to_json",
    "world_options",
]
