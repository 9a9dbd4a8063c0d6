"""``geotrack plan``: plan an orbit around a target and write the plan's outputs.

A thin layer: parse the options, check and lock the output folder, record
the inputs (:class:`geotrack.export.plan_inputs.PlanInputs`), load the World, call
:func:`geotrack.planner.plan`, make the missions
(:func:`geotrack.export.missions.plan_missions`), write the outputs with
:func:`geotrack.export.plan_outputs.write_outputs` and print a short summary (or
``plan.json`` with ``--json``); the missions' warnings go to stderr.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import click
from geotrack_cli.console import echo_json, progress, quiet_option, warn
from geotrack_cli.map_options import MapFiles, world_options
from geotrack_cli.options import EXISTING_FILE, json_option, out_option, target_option
from geotrack_cli.params import LONLAT, finite, parse_coordinates
from geotrack_cli.planner_options import mission_options, plan_options, shape_options

from geotrack.config import TARGET_MODELS, PlanConfig, TargetModel
from geotrack.crs import transform_xy
from geotrack.export.missions import MissionConfig
from geotrack.io.roads import ROAD_TOLERANCE_M
from geotrack.limits import MAX_RADIUS_M
from geotrack.outputs import Inputs, OutputFolder
from geotrack.planner.checks import check_resources, check_target

if TYPE_CHECKING:
    from geotrack.planner.result import Plan
    from geotrack.world import World


def target_xy(world: World, target: str, target_crs: str | None) -> tuple[float, float]:
    """The ``--target`` text as ``(x, y)`` (m) in the World CRS, checked against the map.

    Parameters
    ----------
    world : World
        Gives the CRS.
    target : str
        ``LON,LAT`` in degrees (western and southern values negative, or with
        hemisphere letters), or ``X,Y`` in ``target_crs`` units.
    target_crs : str or None
        CRS of ``target``; ``None`` for lon/lat (EPSG:4326).

    Returns
    -------
    (float, float)
        Target position (m, World CRS).

    Raises
    ------
    click.BadParameter
        Unparsable coordinates (exit 2).
    InputError
        Unknown ``--target-crs``; a target outside the map or the DEM, or
        inside a building (the message echoes ``--target`` as typed; exit 2).
    """
    if target_crs is None:
        try:
            lon, lat = LONLAT.convert(target, None, None)
        except click.BadParameter as exc:
            exc.param_hint = "'--target'"
            raise
        xy = world.to_local(lon, lat)
    else:
        try:
            x, y = parse_coordinates(target, 2, "xy")
        except ValueError as exc:
            raise click.BadParameter(
                f"{exc} (expected X,Y in {target_crs})", param_hint="'--target'"
            ) from None
        xy = transform_xy(x, y, target_crs, world.crs, "--target-crs")
    units = f"in {target_crs}" if target_crs is not None else "lon,lat"
    check_target(world, xy, label=f"--target {target.strip()} ({units})")
    return float(xy[0]), float(xy[1])


def run_plan(
    map_files: MapFiles,
    out: Path,
    config_options: dict[str, Any],
    target: str | tuple[float, float],
    *,
    target_crs: str | None = None,
    roads: Path | None = None,
    no_fly: Path | None = None,
    target_model: TargetModel | None = None,
    mission: MissionConfig | None = None,
    off_road: bool = False,
    road_tolerance_m: float = ROAD_TOLERANCE_M,
    basemap: Path | None = None,
    plan_file: Path | None = None,
    as_json: bool = False,
) -> tuple[Plan, World]:
    """Plan into ``out``, print the summary (or plan.json); for ``plan``, ``demo``, ``replan``.

    Parameters
    ----------
    map_files : MapFiles
        The map inputs.
    out : Path
        Output folder (its content is replaced as a whole).
    config_options : dict
        PlanConfig fields from the command line.
    target : str or (float, float)
        ``--target`` as typed, or coordinates: (lon, lat) degrees, or (x, y)
        in ``target_crs`` when it is given.
    target_crs : str, optional
        CRS of ``target`` (default lon/lat).
    roads, no_fly : Path, optional
        Road lines (the target stays on them) and no-fly polygons.
    target_model : str, optional
        Law of the target position (default: roads with ``roads``, else paper).
    mission : MissionConfig, optional
        Home, altitude step and firmware of the missions.
    off_road : bool
        Plan on ``roads`` even for a target farther than ``road_tolerance_m``
        from them.
    road_tolerance_m : float
        Farthest a target may stand from the roads (m).
    basemap : Path, optional
        Local GeoTIFF drawn under the map of ``plan.png``.
    plan_file : Path, optional
        The plan.json planned again (``replan``): an input, so never in ``out``.
    as_json : bool
        Print ``plan.json`` on stdout instead of the summary.

    Returns
    -------
    plan : Plan
        The plan written.
    world : World
        The World it was made in.
    """
    from geotrack.export.missions import plan_missions
    from geotrack.export.plan_inputs import PlanInputs
    from geotrack.export.plan_json import plan_document
    from geotrack.export.plan_outputs import write_outputs
    from geotrack.io.roads import RoadNetwork
    from geotrack.io.vector import read_polygons, read_roads
    from geotrack.planner import plan as make_plan

    config = PlanConfig(**config_options)  # every option checked before anything is read
    check_resources(config)
    mission = MissionConfig() if mission is None else mission
    files = {**map_files.inputs, "roads": roads, "no_fly": no_fly, "basemap": basemap}
    inputs: Inputs = {**files, "PLAN_JSON": plan_file}
    with OutputFolder(out, inputs=inputs) as folder:
        record = PlanInputs.record(
            files,
            map_files.options,
            {"off_road": off_road, "road_tolerance_m": road_tolerance_m},
        )
        world, load_s = map_files.load()
        network = (
            RoadNetwork.from_lines(read_roads(roads, crs=world.crs)) if roads is not None else None
        )
        zones = read_polygons(no_fly, crs=world.crs) if no_fly is not None else None
        config = config.replace(
            target_model=target_model or ("roads" if network is not None else "paper"),
            roads=network,
            no_fly=tuple(zones.geometry) if zones is not None else None,
        )
        xy = _target_in_world(world, target, target_crs)
        if network is not None and not off_road:
            network.check_near(*xy, road_tolerance_m, name=str(roads))
        with progress(total=2, desc="planning") as bar:
            result = make_plan(world, xy, config, load_s=load_s)
            bar.set_description("writing outputs")
            bar.update()
            missions = plan_missions(result, world, mission)
            files_written = write_outputs(
                result, world, folder, missions=missions, plan_inputs=record, basemap=basemap
            )
            bar.update()
    for message in [*result.extra.get("warnings", []), *missions.warnings]:
        warn(message)
    if as_json:
        echo_json(plan_document(result, missions=missions, inputs=record))
    else:
        click.echo(format_summary(result, list(files_written.values())))
    return result, world


def _target_in_world(
    world: World, target: str | tuple[float, float], target_crs: str | None
) -> tuple[float, float]:
    """The target (typed text, lon/lat, or x/y in ``target_crs``) in the World CRS (m)."""
    if isinstance(target, str):
        return target_xy(world, target, target_crs)
    if target_crs is None:
        return world.to_local(*target)
    return transform_xy(*target, target_crs, world.crs, "target_crs")


def format_summary(plan: Plan, files: list[Path]) -> str:
    """A few lines for people: centre, phases, visibility and cost, clearance, times, files.

    Parameters
    ----------
    plan : Plan
        The plan.
    files : list of Path
        Files written.

    Returns
    -------
    str
        The summary (no trailing newline).
    """
    import numpy as np

    cfg = plan.config
    shift = plan.centre_xy - plan.target_xy
    bearing = np.degrees(np.arctan2(shift[0], shift[1])) % 360.0  # clockwise from north
    phases = ", ".join(f"{p:.0f}°" for p in np.degrees(plan.phases_rad))
    t = plan.timing_s
    coverage = plan.extra.get("coverage", {"area_m2": float("nan")})
    return "\n".join(
        [
            f"target   {plan.target_lonlat[0]:.6f}, {plan.target_lonlat[1]:.6f} (lon, lat)",
            f"centre   {plan.centre_lonlat[0]:.6f}, {plan.centre_lonlat[1]:.6f}"
            f" ({np.hypot(*shift):.1f} m from the target, bearing {bearing:.0f}°)",
            f"orbit    {_path_text(plan)}; clearance {plan.clearance_m:.1f} m",
            f"UAVs     {plan.n_uavs}, phases {phases}",
            f"seen     {plan.visibility_initial:.1%} -> {plan.visibility_optimised:.1%}"
            f" of the target region, initial -> optimised orbit ({cfg.method},"
            f" {cfg.los} line of sight; plan.json visibility)",
            f"cost     {plan.cost_eq23_initial:.1f} -> {plan.cost_eq23_optimised:.1f} m"
            f" ({plan.cost_change_pct / 100:+.1%}, {plan.cost_definition})",
            f"sensor   {cfg.sensor.describe()}",
            f"unknown  {plan.unknown_initial:.1%} -> {plan.unknown_optimised:.1%} of the sight"
            f" lines leave the map's coverage ({coverage['area_m2'] / 1e6:.3g} km²), counted as"
            f" {'not seen' if cfg.unknown == 'blocked' else 'open sky'} (--unknown {cfg.unknown})",
            *(f"note     {note}" for note in plan.notes),
            f"time     plan {t.get('plan', 0.0):.2f} s, map load {t.get('load', 0.0):.2f} s",
            "wrote    " + ", ".join(str(f) for f in files),
        ]
    )


def _path_text(plan: Plan) -> str:
    """The orbit's radius, or the loiter shape and its tightest turn; altitude, direction."""
    altitude = f"at {plan.altitude_m:.1f} m AMSL"
    if plan.shape is None:
        return f"radius {plan.radius_m:.0f} m {altitude}, counter-clockwise"
    turn = plan.shape.min_radius_of_curvature_m
    way = "one lobe counter-clockwise, the other clockwise"
    if plan.shape.kind != "figure-eight":
        way = "counter-clockwise"
    return f"{plan.shape.describe()}, tightest turn {turn:.0f} m, {altitude}, {way}"


@click.command()
@world_options
@click.option(
    "--roads",
    type=EXISTING_FILE,
    help="Road lines (GIS file or OSM highways): the target stays on them.",
)
@click.option(
    "--off-road",
    is_flag=True,
    help="With --roads: plan even for a target farther than --road-tolerance from every road.",
)
@click.option(
    "--road-tolerance",
    "road_tolerance_m",
    type=finite(0, MAX_RADIUS_M),
    default=ROAD_TOLERANCE_M,
    show_default=True,
    metavar="M",
    help="With --roads: farthest (m) the target may stand from a road.",
)
@target_option(
    required=True,
    help="Last known target position, e.g. -73.99,40.735 (or X,Y with --target-crs); once.",
)
@click.option("--target-crs", metavar="CRS", help="CRS of --target (default lon/lat).")
@click.option(
    "--target-model",
    type=click.Choice(TARGET_MODELS),
    help="Law of the target position [default: roads with --roads, else paper].",
)
@click.option(
    "--no-fly",
    "no_fly",
    type=EXISTING_FILE,
    help="Polygons (any GIS vector file) the orbit must not cross.",
)
@plan_options()
@shape_options
@mission_options
@click.option(
    "--basemap",
    type=EXISTING_FILE,
    help="Local GeoTIFF (RGB, RGBA or grey; any CRS) drawn under the map of plan.png.",
)
@out_option("geotrack-plan")
@json_option
@quiet_option
def plan(
    map_files: MapFiles,
    roads: Path | None,
    off_road: bool,
    road_tolerance_m: float,
    target: str,
    target_crs: str | None,
    target_model: TargetModel | None,
    no_fly: Path | None,
    mission: MissionConfig,
    basemap: Path | None,
    out: Path,
    as_json: bool,
    **options: Any,
) -> None:
    """Plan the orbit of N UAVs keeping a moving target in sight; write the outputs.

    Writes into --out: plan.json (with the inputs it was made from: replay it
    with 'geotrack replan'), orbits.geojson (EPSG:4326), the missions of each
    UAV K (mission.plan / mission-uavK.plan for QGroundControl, PX4 or
    ArduPilot with --firmware; mission-uavK.waypoints for Mission Planner and
    MAVProxy), plan.png, plan.kml (Google Earth) and manifest.json; the
    folder's earlier content is replaced as a whole.
    """
    run_plan(
        map_files, out, options, target, target_crs=target_crs, roads=roads, no_fly=no_fly,
        target_model=target_model, mission=mission, off_road=off_road,
        road_tolerance_m=road_tolerance_m, basemap=basemap, as_json=as_json,
    )  # fmt: skip
