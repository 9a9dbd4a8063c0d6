"""``geotrack plan``: plan an orbit around a target and write the plan's outputs.

A thin layer: parse the options, call :func:`geotrack.export.workflow.plan_to_folder`
(check and lock the output folder, load the World, read the roads and no-fly
zones, plan, make the missions, write the outputs with the inputs recorded)
and print the summary (or ``plan.json`` with ``--json``); the plan's and the
missions' warnings go to stderr.
"""

from __future__ import annotations

import contextlib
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
from geotrack.export.workflow import PlanRun, Target, plan_to_folder
from geotrack.io.roads import ROAD_TOLERANCE_M
from geotrack.limits import MAX_RADIUS_M
from geotrack.planner.checks import check_target
from geotrack.world.source import WorldSource

if TYPE_CHECKING:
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
    **options
        ``roads``, ``no_fly``, ``target_model``, ``mission``, ``off_road``,
        ``road_tolerance_m``, ``basemap`` of :func:`~geotrack.export.workflow.plan_to_folder`.
    """
    config = PlanConfig(**config_options)  # every option checked before anything is read
    located: Target = (
        (lambda world: target_xy(world, target, target_crs)) if isinstance(target, str) else target
    )
    with contextlib.ExitStack() as stack:

        def step(name: str) -> None:  # the loading clock, then a bar of two steps
            stack.close()
            if name.startswith("loading"):
                stack.enter_context(activity(name))
            else:
                bar = stack.enter_context(progress(total=2, desc=name))
                bar.update(int(name == "writing outputs"))

        run = plan_to_folder(
            map_source, located, out, config, target_crs=target_crs,
            inputs={"PLAN_JSON": plan_file}, on_step=step, **options,
        )  # fmt: skip
    if html:
        from geotrack.report.page import write_report

        with activity("writing report.html"):
            run.files["report"] = write_report(
                out, run.world, plan=run.plan, basemap=options.get("basemap")
            )
    for message in run.warnings:
        warn(message)
    if as_json:
        echo_json(run.document())
    else:
        click.echo(run.summary)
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
@html_option
@json_option
@quiet_option
def plan(
    map_source: WorldSource,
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
    html: bool,
    as_json: bool,
    **options: Any,
) -> None:
    """Plan the orbit of N UAVs keeping a moving target in sight; write the outputs.

    Writes into --out: plan.json (with the inputs it was made from: replay it
    with 'geotrack replan'), orbits.geojson (EPSG:4326), the missions of each
    UAV K (mission.plan / mission-uavK.plan for QGroundControl, PX4 or
    ArduPilot with --firmware; mission-uavK.waypoints for Mission Planner and
    MAVProxy), plan.png, plan.kml (Google Earth) and manifest.json (with
    --html also report.html); the folder's earlier content is replaced as a whole.
    """
    run_plan(
        map_source, out, options, target, target_crs=target_crs, roads=roads, no_fly=no_fly,
        target_model=target_model, mission=mission, off_road=off_road,
        road_tolerance_m=road_tolerance_m, basemap=basemap, as_json=as_json, html=html,
    )  # fmt: skip
