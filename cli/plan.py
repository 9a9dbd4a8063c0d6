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
from geotrack_cli.planner_options import mission_options, plan_options

from geotrack.config import TARGET_MODELS, PlanConfig, TargetModel
from geotrack.crs import transform_xy
from geotrack.export.missions import MissionConfig
from geotrack.io.roads import ROAD_TOLERANCE_M
from geotrack.io.targets import TargetPoints, read_targets
from geotrack.limits import MAX_RADIUS_M
from geotrack.outputs import Inputs, OutputFolder
from geotrack.planner.checks import check_resources, check_target
from geotrack.planner.fleet_result import OBJECTIVES, Objective

if TYPE_CHECKING:
    from geotrack.io.roads import RoadNetwork
    from geotrack.planner.fleet_result import FleetPlan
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
    extra_inputs: Inputs | None = None,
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
    extra_inputs : mapping of parameter name to path, optional
        Further input files no output may replace (not recorded: e.g. the
        ``--targets`` file of one target).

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
    from geotrack.planner import plan as make_plan

    config = PlanConfig(**config_options)  # every option checked before anything is read
    check_resources(config)
    mission = MissionConfig() if mission is None else mission
    files = {**map_files.inputs, "roads": roads, "no_fly": no_fly, "basemap": basemap}
    inputs: Inputs = {**files, "PLAN_JSON": plan_file, **(extra_inputs or {})}
    with OutputFolder(out, inputs=inputs) as folder:
        record = PlanInputs.record(
            files,
            map_files.options,
            {"off_road": off_road, "road_tolerance_m": road_tolerance_m},
        )
        world, load_s = map_files.load()
        config, network = with_map_layers(config, world, roads, no_fly, target_model)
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


def with_map_layers(
    config: PlanConfig,
    world: World,
    roads: Path | None,
    no_fly: Path | None,
    target_model: TargetModel | None,
) -> tuple[PlanConfig, RoadNetwork | None]:
    """``config`` with the road network and no-fly zones read in ``world``'s CRS, and the
    target model (default: roads with ``roads``, else paper); and the network."""
    from geotrack.io.roads import RoadNetwork
    from geotrack.io.vector import read_polygons, read_roads

    network = (
        RoadNetwork.from_lines(read_roads(roads, crs=world.crs)) if roads is not None else None
    )
    zones = read_polygons(no_fly, crs=world.crs) if no_fly is not None else None
    config = config.replace(
        target_model=target_model or ("roads" if network is not None else "paper"),
        roads=network,
        no_fly=tuple(zones.geometry) if zones is not None else None,
    )
    return config, network


def run_fleet_plan(
    map_files: MapFiles,
    out: Path,
    config_options: dict[str, Any],
    targets: tuple[str, ...] | TargetPoints,
    *,
    objective: Objective = "mean",
    target_crs: str | None = None,
    targets_file: Path | None = None,
    roads: Path | None = None,
    no_fly: Path | None = None,
    target_model: TargetModel | None = None,
    mission: MissionConfig | None = None,
    off_road: bool = False,
    road_tolerance_m: float = ROAD_TOLERANCE_M,
    basemap: Path | None = None,
    as_json: bool = False,
) -> FleetPlan:
    """Plan for several targets into ``out`` and print the summary (or plan.json).

    As :func:`run_plan`, with :func:`geotrack.planner.fleet.plan_fleet` and
    :func:`geotrack.export.fleet_outputs.write_fleet_outputs`.

    Parameters
    ----------
    targets : tuple of str or TargetPoints
        ``--target`` texts as typed (each named by its text), or the targets
        of ``--targets FILE``.
    objective : {"mean", "min"}
        The fleet's objective.
    targets_file : Path, optional
        The file the targets came from (an input: never in ``out``).

    The other parameters are :func:`run_plan`'s.
    """
    from geotrack.export.fleet_outputs import fleet_document, fleet_missions, write_fleet_outputs
    from geotrack.export.plan_inputs import PlanInputs
    from geotrack.planner.fleet import plan_fleet
    from geotrack.planner.targets import Target

    config = PlanConfig(**config_options)
    check_resources(config)
    mission = MissionConfig() if mission is None else mission
    files = {**map_files.inputs, "roads": roads, "no_fly": no_fly, "basemap": basemap}
    inputs: Inputs = {**files, "targets": targets_file}
    with OutputFolder(out, inputs=inputs) as folder:
        given = (
            [{"id": i, "lon": float(lon), "lat": float(lat), "weight": float(w)}
             for i, (lon, lat), w in zip(targets.ids, targets.lonlat, targets.weights, strict=True)]
            if isinstance(targets, TargetPoints) else list(targets)
        )  # fmt: skip
        record = PlanInputs.record(
            {**files, "targets": targets_file},
            map_files.options,
            {"off_road": off_road, "road_tolerance_m": road_tolerance_m, "targets": given,
             "target_crs": target_crs, "objective": objective},
        )  # fmt: skip
        world, load_s = map_files.load()
        config, network = with_map_layers(config, world, roads, no_fly, target_model)
        if isinstance(targets, TargetPoints):
            points = [
                Target.at(i, world.to_local(lon, lat), w)
                for i, (lon, lat), w in zip(
                    targets.ids, targets.lonlat, targets.weights, strict=True
                )
            ]
        else:
            points = [
                Target.at(text.strip(), target_xy(world, text, target_crs)) for text in targets
            ]
        if network is not None and not off_road:
            for t in points:
                network.check_near(
                    float(t.xy[0]), float(t.xy[1]), road_tolerance_m, name=str(roads)
                )
        with progress(total=2, desc="planning") as bar:
            fleet = plan_fleet(world, points, config, objective=objective, load_s=load_s)
            bar.set_description("writing outputs")
            bar.update()
            missions = fleet_missions(fleet, world, mission)
            files_written = write_fleet_outputs(
                fleet, world, folder, missions=missions, plan_inputs=record, basemap=basemap
            )
            bar.update()
    doc = fleet_document(fleet, missions=missions, inputs=record)
    for message in doc["warnings"]:
        warn(message)
    if as_json:
        echo_json(doc)
    else:
        click.echo(format_fleet_summary(fleet, list(files_written.values())))
    return fleet


def format_fleet_summary(fleet: FleetPlan, files: list[Path]) -> str:
    """:func:`format_summary` of a several-target plan: each target's group and fraction
    seen (and the split's), each orbit, the objective, the notes, times and ``files``."""
    cfg = fleet.config
    fractions, split = fleet.fractions, fleet.split_fractions
    lines = [
        f"targets  {fleet.n_targets}, UAVs {fleet.n_uavs}, {len(fleet.groups)} orbit(s) "
        f"({cfg.method}, {cfg.los} line of sight; {cfg.sensor.describe()})"
    ]
    for k, (t, ll) in enumerate(zip(fleet.targets, fleet.target_lonlat, strict=True)):
        lines.append(
            f"target   {t.id} at {ll[0]:.6f}, {ll[1]:.6f}: group {fleet.group_of(k)}, "
            f"seen {fractions[k]:.1%} (split {split[k]:.1%})"
        )
    for i, g in enumerate(fleet.groups):
        ll = g.centre_lonlat
        ids = ", ".join(fleet.targets[t].id for t in g.targets)
        uavs = ", ".join(str(u) for u in g.uavs)
        lines.append(
            f"group    {i}: target(s) {ids}; UAV(s) {uavs}; centre {ll[0]:.6f}, {ll[1]:.6f}, "
            f"radius {g.orbit.radius_m:.0f} m at {g.orbit.altitude_m:.1f} m AMSL"
        )
    search = fleet.search
    lines += [
        f"seen     {fleet.objective} over the targets {fleet.value:.1%}, split baseline "
        f"{fleet.split_value:.1%} ({fleet.value - fleet.split_value:+.1%}); layout by "
        f"{search.get('method')} search over {search.get('layouts')} layouts "
        f"({search.get('group_plans')} group plans)",
        *(f"note     {note}" for note in fleet.notes),
        f"time     plan {fleet.timing_s.get('plan', 0.0):.2f} s, "
        f"map load {fleet.timing_s.get('load', 0.0):.2f} s",
        "wrote    " + ", ".join(str(f) for f in files),
    ]
    return "\n".join(lines)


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
            f"orbit    radius {plan.radius_m:.0f} m at {plan.altitude_m:.1f} m AMSL,"
            f" counter-clockwise; clearance {plan.clearance_m:.1f} m",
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
    required=False,
    several=True,
    help="Last known target position, e.g. -73.99,40.735 (or X,Y with --target-crs); "
    "repeat it for several targets.",
)
@click.option("--target-crs", metavar="CRS", help="CRS of --target (default lon/lat).")
@click.option(
    "--targets",
    "targets_file",
    type=EXISTING_FILE,
    help="Several targets: a point file (GeoJSON...) with an 'id' per point and an optional "
    "'weight' (instead of --target).",
)
@click.option(
    "--objective",
    type=click.Choice(OBJECTIVES),
    default=OBJECTIVES[0],
    show_default=True,
    help="With several targets: maximise the weighted mean or the minimum of the fraction "
    "of each target's region seen.",
)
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
    target: tuple[str, ...],
    target_crs: str | None,
    targets_file: Path | None,
    objective: Objective,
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

    Several targets (--target repeated, or --targets FILE): the UAVs are
    assigned to the targets and each group's orbit planned (one orbit may
    watch nearby targets together); the outputs show each group in its own
    colour, and plan.json lists the targets with their group, UAVs and the
    fraction of their region seen, planned and by the split baseline.
    """
    if targets_file is not None and target:
        raise click.UsageError("give the targets with --target or with --targets, not both")
    if targets_file is None and not target:
        raise click.UsageError("give --target (repeat it for several targets) or --targets FILE")
    points = read_targets(targets_file) if targets_file is not None else None
    if points is not None and target_crs is not None:
        raise click.UsageError("--target-crs is for --target; --targets files carry their CRS")
    several = len(points.ids) > 1 if points is not None else len(target) > 1
    if not several:
        one = (
            target[0]
            if points is None
            else (float(points.lonlat[0, 0]), float(points.lonlat[0, 1]))
        )
        run_plan(
            map_files, out, options, one, target_crs=target_crs, roads=roads, no_fly=no_fly,
            target_model=target_model, mission=mission, off_road=off_road,
            road_tolerance_m=road_tolerance_m, basemap=basemap, as_json=as_json,
            extra_inputs={"targets": targets_file},
        )  # fmt: skip
        return
    run_fleet_plan(
        map_files, out, options, target if points is None else points, objective=objective,
        target_crs=target_crs, targets_file=targets_file, roads=roads, no_fly=no_fly,
        target_model=target_model, mission=mission, off_road=off_road,
        road_tolerance_m=road_tolerance_m, basemap=basemap, as_json=as_json,
    )  # fmt: skip
