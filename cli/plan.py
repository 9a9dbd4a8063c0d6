"""``geotrack plan``: plan an orbit around a target and write the plan's outputs.

A thin layer: parse the options, check and lock the output folder, load the
World, call :func:`geotrack.planner.plan`, write the outputs with
:func:`geotrack.export.write_outputs` and print a short summary (or
``plan.json`` with ``--json``).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import click
from geotrack_cli.options import (
    EXISTING_FILE,
    LONLAT,
    MapFiles,
    echo_json,
    json_option,
    out_option,
    parse_coordinates,
    plan_options,
    progress,
    world_options,
)

from geotrack.config import TARGET_MODELS, PlanConfig, TargetModel
from geotrack.crs import transform_xy
from geotrack.outputs import Inputs, OutputFolder

if TYPE_CHECKING:
    from geotrack.result import Plan
    from geotrack.world import World


def target_xy(world: World, target: str, target_crs: str | None) -> tuple[float, float]:
    """The ``--target`` text as ``(x, y)`` (m) in the World CRS.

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
        Unknown ``--target-crs`` (exit 2).
    """
    if target_crs is None:
        try:
            x, y = LONLAT.convert(target, None, None)
        except click.BadParameter as exc:
            exc.param_hint = "'--target'"
            raise
        return world.to_local(x, y)
    try:
        x, y = parse_coordinates(target, 2, "xy")
    except ValueError as exc:
        raise click.BadParameter(
            f"{exc} (expected X,Y in {target_crs})", param_hint="'--target'"
        ) from None
    return transform_xy(x, y, target_crs, world.crs, "--target-crs")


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
    as_json: bool = False,
) -> Plan:
    """Plan into ``out`` and print the summary (or plan.json); shared by ``plan`` and ``demo``.

    Parameters
    ----------
    map_files : MapFiles
        The map inputs.
    out : Path
        Output folder (its content is replaced as a whole).
    config_options : dict
        PlanConfig fields from the command line.
    target : str or (float, float)
        ``--target`` as typed, or (lon, lat) degrees.
    target_crs : str, optional
        CRS of ``target`` (default lon/lat).
    roads, no_fly : Path, optional
        Road lines (the target stays on them) and no-fly polygons.
    target_model : str, optional
        Law of the target position (default: roads with ``roads``, else paper).
    as_json : bool
        Print ``plan.json`` on stdout instead of the summary.

    Returns
    -------
    Plan
        The plan written.
    """
    from geotrack.export import write_outputs
    from geotrack.gis import read_polygons, read_roads
    from geotrack.planfile import plan_document
    from geotrack.planner import plan as make_plan

    inputs: Inputs = {**map_files.inputs, "roads": roads, "no_fly": no_fly}
    with OutputFolder(out, inputs=inputs) as folder:
        world, load_s = map_files.load()
        road_lines = read_roads(roads, crs=world.crs) if roads is not None else None
        zones = read_polygons(no_fly, crs=world.crs) if no_fly is not None else None
        config = PlanConfig(
            **config_options,
            target_model=target_model or ("roads" if road_lines is not None else "paper"),
            roads=road_lines,
            no_fly=tuple(zones.geometry) if zones is not None else None,
        )
        xy = (
            target_xy(world, target, target_crs)
            if isinstance(target, str)
            else world.to_local(*target)
        )
        with progress(total=2, desc="planning") as bar:
            result = make_plan(world, xy, config, load_s=load_s)
            bar.set_description("writing outputs")
            bar.update()
            files = write_outputs(result, world, folder)
            bar.update()
    if as_json:
        echo_json(plan_document(result))
    else:
        click.echo(format_summary(result, list(files.values())))
    return result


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
    return "\n".join(
        [
            f"target   {plan.target_lonlat[0]:.6f}, {plan.target_lonlat[1]:.6f} (lon, lat)",
            f"centre   {plan.centre_lonlat[0]:.6f}, {plan.centre_lonlat[1]:.6f}"
            f" ({np.hypot(*shift):.1f} m from the target, bearing {bearing:.0f}°)",
            f"orbit    radius {plan.radius_m:.0f} m at {plan.altitude_m:.1f} m AMSL,"
            f" counter-clockwise; clearance {plan.clearance_m:.1f} m",
            f"UAVs     {plan.n_uavs}, phases {phases}",
            f"seen     {plan.visibility_initial:.1%} -> {plan.visibility_optimised:.1%}"
            f" of the target region ({cfg.method}, {cfg.los} line of sight)",
            f"cost     {plan.cost_eq23_initial:.1f} -> {plan.cost_eq23_optimised:.1f} m"
            f" ({plan.cost_change_pct / 100:+.1%}, {plan.cost_definition})",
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
    "--target",
    "target",
    required=True,
    metavar="LON,LAT",
    help="Last known target position, e.g. -73.99,40.735 (or X,Y with --target-crs).",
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
@out_option("geotrack-plan")
@json_option
def plan(
    map_files: MapFiles,
    roads: Path | None,
    target: str,
    target_crs: str | None,
    target_model: TargetModel | None,
    no_fly: Path | None,
    out: Path,
    as_json: bool,
    **options: Any,
) -> None:
    """Plan the orbit of N UAVs keeping a moving target in sight; write the outputs.

    Writes into --out: plan.json, orbits.geojson (EPSG:4326), mission.plan
    (QGroundControl; mission-uavK.plan for each further UAV), plan.png,
    plan.kml (Google Earth) and manifest.json; the folder's earlier content
    is replaced as a whole.
    """
    run_plan(
        map_files, out, options, target, target_crs=target_crs, roads=roads, no_fly=no_fly,
        target_model=target_model, as_json=as_json,
    )  # fmt: skip
