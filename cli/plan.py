"""``geotrack plan``: plan an orbit around a target and write the plan's outputs.

A thin layer: parse the options, call :func:`geotrack.export.workflow.plan_to_folder`
(check and lock the output folder, load the World, read the roads and no-fly
zones, plan, make the missions, write the outputs with the inputs recorded)
and print the summary (or ``plan.json`` with ``--json``); the plan's and the
missions' warnings go to stderr.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

import click
from geotrack_cli.console import activity, echo_json, progress, quiet_option, warn
from geotrack_cli.map_options import world_options
from geotrack_cli.options import (
    EXISTING_FILE,
    html_option,
    json_option,
    out_option,
    target_option,
)
from geotrack_cli.params import LONLAT, finite, parse_coordinates
from geotrack_cli.planner_options import mission_options, plan_options, shape_options

from geotrack.config import TARGET_MODELS, PlanConfig, TargetModel
from geotrack.crs import transform_xy
from geotrack.export.missions import MissionConfig
from geotrack.export.workflow import FleetRun, PlanRun, Target, fleet_to_folder, plan_to_folder
from geotrack.io.roads import ROAD_TOLERANCE_M
from geotrack.io.targets import TargetPoints, read_targets
from geotrack.limits import MAX_RADIUS_M
from geotrack.outputs import Inputs
from geotrack.planner.checks import check_target
from geotrack.planner.fleet_result import OBJECTIVES, Objective
from geotrack.world.source import WorldSource

if TYPE_CHECKING:
    from geotrack.planner.result import Plan
    from geotrack.planner.targets import Target as FleetTarget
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
    map_source: WorldSource,
    out: Path,
    config_options: dict[str, Any],
    target: str | tuple[float, float],
    *,
    target_crs: str | None = None,
    plan_file: Path | None = None,
    as_json: bool = False,
    html: bool = False,
    extra_inputs: Inputs | None = None,
    echo: bool = True,
    **options: Any,
) -> PlanRun:
    """Plan into ``out`` (:func:`geotrack.export.workflow.plan_to_folder`), print the summary
    (or plan.json); for ``plan``, ``demo``, ``replan``.

    Parameters
    ----------
    map_source : WorldSource
        The map inputs.
    out : Path
        Output folder (its content is replaced as a whole).
    config_options : dict
        PlanConfig fields from the command line (checked before anything is read).
    target : str or (float, float)
        ``--target`` as typed, or coordinates: (lon, lat) degrees, or (x, y)
        in ``target_crs`` when it is given.
    target_crs : str, optional
        CRS of ``target`` (default lon/lat).
    plan_file : Path, optional
        The plan.json planned again (``replan``): an input, so never in ``out``.
    as_json : bool
        Print ``plan.json`` on stdout instead of the summary.
    html : bool
        Also write ``report.html`` (:func:`geotrack.report.page.write_report`).
    extra_inputs : mapping of parameter name to path, optional
        Further input files no output may replace (not recorded: the
        ``--targets`` file of one target).
    echo : bool
        Print the summary or plan.json (``demo --json`` prints its own document).
    **options
        ``roads``, ``no_fly``, ``target_model``, ``mission``, ``off_road``,
        ``road_tolerance_m``, ``basemap`` of :func:`~geotrack.export.workflow.plan_to_folder`.
    """
    config = PlanConfig(**config_options)  # every option checked before anything is read
    located: Target = (
        (lambda world: target_xy(world, target, target_crs)) if isinstance(target, str) else target
    )
    with _steps() as step:
        run = plan_to_folder(
            map_source, located, out, config, target_crs=target_crs,
            inputs={"PLAN_JSON": plan_file, **(extra_inputs or {})}, on_step=step, **options,
        )  # fmt: skip
    if html:
        _write_page(run, out, run.plan, options.get("basemap"))
    _print_run(run, as_json, echo)
    return run


def _write_page(
    run: PlanRun | FleetRun, out: Path, plan: Plan | None, basemap: Path | None
) -> None:
    """``report.html`` into the plan's folder, listed with its files
    (:func:`geotrack.report.page.write_report`)."""
    from geotrack.report.page import write_report

    with activity("writing report.html"):
        run.files["report"] = write_report(out, run.world, plan=plan, basemap=basemap)


def _print_run(run: PlanRun | FleetRun, as_json: bool, echo: bool = True) -> None:
    """A plan's warnings on stderr, then (``echo``) its summary (or its plan.json) on stdout."""
    for message in run.warnings:
        warn(message)
    if not echo:
        return
    if as_json:
        echo_json(run.document())
    else:
        click.echo(run.summary)


@contextlib.contextmanager
def _steps() -> Iterator[Callable[[str], None]]:
    """A workflow's ``on_step``: the loading clock, then a bar of two steps."""
    with contextlib.ExitStack() as stack:

        def step(name: str) -> None:
            stack.close()
            if name.startswith("loading"):
                stack.enter_context(activity(name))
            else:
                bar = stack.enter_context(progress(total=2, desc=name))
                bar.update(int(name == "writing outputs"))

        yield step


def run_fleet_plan(
    map_source: WorldSource,
    out: Path,
    config_options: dict[str, Any],
    targets: tuple[str, ...] | TargetPoints,
    *,
    targets_file: Path | None = None,
    target_crs: str | None = None,
    as_json: bool = False,
    html: bool = False,
    **options: Any,
) -> FleetRun:
    """Plan for several targets into ``out`` (:func:`geotrack.export.workflow.fleet_to_folder`),
    print the summary (or plan.json).

    Parameters
    ----------
    targets : tuple of str or TargetPoints
        ``--target`` texts as typed (each target named by its text), or the
        targets of ``--targets FILE`` (``targets_file``).
    html : bool
        Also write ``report.html`` (:func:`geotrack.report.page.write_report`).
    **options
        ``objective`` and :func:`run_plan`'s options of the workflow.
    """
    from geotrack.planner.targets import Target as FleetTarget

    config = PlanConfig(**config_options)
    if isinstance(targets, TargetPoints):
        given = [
            {"id": i, "lon": lon, "lat": lat, "weight": w}
            for i, (lon, lat), w in zip(
                targets.ids, targets.lonlat.tolist(), targets.weights.tolist(), strict=True
            )
        ]

        def located(world: World) -> list[FleetTarget]:
            return [
                FleetTarget.at(t["id"], world.to_local(t["lon"], t["lat"]), t["weight"])
                for t in given
            ]
    else:
        given = [{"id": text.strip(), "target": text, "target_crs": target_crs} for text in targets]

        def located(world: World) -> list[FleetTarget]:
            return [
                FleetTarget.at(text.strip(), target_xy(world, text, target_crs)) for text in targets
            ]

    with _steps() as step:
        run = fleet_to_folder(
            map_source, located, out, config, targets_file=targets_file, targets_record=given,
            on_step=step, **options,
        )  # fmt: skip
    if html:
        _write_page(run, out, None, options.get("basemap"))
    _print_run(run, as_json)
    return run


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
@shape_options
@mission_options
@click.option(
    "--basemap",
    type=EXISTING_FILE,
    help="Local GeoTIFF (RGB, RGBA or grey; any CRS) drawn under the map of plan.png.",
)
@out_option("geotrack-plan")
@html_option
@json_option
@quiet_option
def plan(
    map_source: WorldSource,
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
    html: bool,
    as_json: bool,
    **options: Any,
) -> None:
    """Plan the orbit of N UAVs keeping a moving target in sight; write the outputs.

    Writes into --out: plan.json (with the inputs it was made from: replay it
    with 'geotrack replan'), orbits.geojson (EPSG:4326), the missions of each
    UAV K (mission-uavK.plan for QGroundControl, PX4 or
    ArduPilot with --firmware; mission-uavK.waypoints for Mission Planner and
    MAVProxy), plan.png, plan.kml (Google Earth) and manifest.json (with
    --html also report.html); the folder's earlier content is replaced as a whole.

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
    workflow: dict[str, Any] = {
        "roads": roads, "no_fly": no_fly, "target_model": target_model, "mission": mission,
        "off_road": off_road, "road_tolerance_m": road_tolerance_m, "basemap": basemap,
    }  # fmt: skip
    if len(points.ids if points is not None else target) == 1:
        one = target[0] if points is None else points.lonlat_of(0)
        run_plan(
            map_source, out, options, one, target_crs=target_crs, as_json=as_json, html=html,
            extra_inputs={"targets": targets_file}, **workflow,
        )  # fmt: skip
        return
    run_fleet_plan(
        map_source, out, options, target if points is None else points,
        targets_file=targets_file, target_crs=target_crs, as_json=as_json, html=html,
        objective=objective, **workflow,
    )  # fmt: skip
