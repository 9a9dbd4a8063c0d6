"""``geotrack visibility``: a visibility map as a GeoTIFF (+ PNG preview).

A thin layer over :mod:`geotrack.maps.orbits` and :mod:`geotrack.maps.steps`:
the orbit comes from a ``plan.json`` (``--plan``; repeated: a fleet on
several orbits) or from ``--centre/--radius/--altitude``; or the map is of
the UAVs of one strategy of a simulated mission (``--tracks tracks.geojson
--strategy S``). The map covers ``--area W,S,E,N`` (degrees) or a square of
half-side ``--around M`` metres around the (first) plan's target (the orbit
centre without a plan, the mean UAV position of a mission; default half-side:
the orbit radius, the tracks' extent). City-wide maps are computed in tiles
on Dask (``--scheduler``, ``--workers``).
"""

from __future__ import annotations

import math
import time
from dataclasses import replace
from pathlib import Path

import click
from geotrack_cli.console import (
    activity,
    echo_json,
    progress_enabled,
    quiet_option,
    seconds_since_start,
)
from geotrack_cli.map_options import load_world, world_options
from geotrack_cli.options import (
    EXISTING_FILE,
    POSITIVE,
    RADIUS,
    html_option,
    json_option,
    out_option,
)
from geotrack_cli.params import BBOX, LONLAT, finite
from geotrack_cli.planner_options import changed_sensor, sensor_options

from geotrack.closedloop.tracks_file import read_tracks_file
from geotrack.config import ALTITUDE_REFS, UNKNOWN_POLICIES, AltitudeRef, UnknownPolicy
from geotrack.crs import crs_label
from geotrack.errors import InputError
from geotrack.export.plan_inputs import PlanInputs
from geotrack.export.plan_json import read_plan_documents
from geotrack.limits import MAX_ALTITUDE_M, MAX_N_THETA, MAX_TARGET_HEIGHT_M
from geotrack.maps.files import map_outputs
from geotrack.maps.orbits import MapOrbit, map_summary_lines
from geotrack.maps.raster import MapGrid, Method, Mode
from geotrack.maps.steps import MapSteps
from geotrack.maps.visibility import write_visibility_map
from geotrack.outputs import check_not_inputs, listing
from geotrack.sensor import DEFAULT_SENSOR
from geotrack.world.source import WorldSource


def parse_phases(text: str | None) -> list[float] | None:
    """``"0,120,240"`` -> ``[0.0, 120.0, 240.0]`` (degrees); ``None`` passes through."""
    if text is None:
        return None
    try:
        phases = [float(p) for p in text.split(",")]
    except ValueError:
        phases = [math.nan]
    if not all(math.isfinite(p) for p in phases):
        raise click.BadParameter(
            f"{text!r} is not a list of finite degrees like 0,120,240", param_hint="'--phases'"
        )
    return phases


def timing_parts(summary: dict) -> str:
    """The parts of a map's time, the map's own with its method and rays, e.g.
    ``start-up 0.50 s, reading inputs 0.20 s, map 0.12 s (shadows: 9 rays for 10
    cell-waypoint pairs), writing 0.05 s``."""
    rays = (
        f" ({summary['method']}: {summary['rays']:,} rays for {summary['pairs']:,} "
        "cell-waypoint pairs)"
    )
    return ", ".join(
        f"{part} {seconds:.2f} s" + (rays if part.startswith("map") else "")
        for part, seconds in summary["timings_s"].items()
    )


@click.command("visibility")
@click.option(
    "--plan",
    "plan_files",
    multiple=True,
    type=click.Path(dir_okay=False, path_type=Path),
    help="plan.json written by 'geotrack plan' (orbit, target height); without map options, "
    "the map files the (first) plan records, checked. Repeat for a fleet on several orbits "
    "(same number of waypoints): a cell is seen at a step when any UAV of any orbit sees it; "
    "a plan for several targets maps all its groups' orbits together.",
)
@click.option(
    "--plan-target",
    "plan_target",
    metavar="ID",
    help="With --plan of several targets: map only the orbit of the group watching target ID "
    "(one map per target; without it, their combination).",
)
@click.option(
    "--tracks",
    type=click.Path(dir_okay=False, path_type=Path),
    help="tracks.geojson of 'geotrack simulate': map the fraction of the mission's time steps "
    "at which the UAVs of --strategy saw each cell; without map options, over the map files "
    "the mission was flown over (checked); with others, one warning naming the difference.",
)
@click.option("--strategy", help="The strategy of --tracks whose UAVs are mapped (e.g. global).")
@click.option("--centre", type=LONLAT, help="Orbit centre LON,LAT (without --plan).")
@click.option("--radius", type=RADIUS, metavar="M", help="Orbit radius (m).")
@click.option(
    "--altitude",
    type=finite(-MAX_ALTITUDE_M, MAX_ALTITUDE_M),
    metavar="M",
    help="Orbit altitude (m), see --altitude-ref.",
)
@click.option(
    "--altitude-ref",
    type=click.Choice(ALTITUDE_REFS),
    default="agl",
    show_default=True,
    help="--altitude above the ground at the centre, or sea level.",
)
@click.option(
    "--uavs",
    type=click.IntRange(min=1),
    metavar="N",
    help="Number of UAVs, evenly spaced unless --phases is given.",
)
@click.option("--phases", metavar="DEG,...", help="Phase of each UAV (degrees, CCW).")
@world_options
@click.option("--area", type=BBOX, help="Map extent W,S,E,N in degrees.")
@click.option(
    "--around",
    type=POSITIVE,
    metavar="M",
    help="Map a square of half-side M metres around the target (default: the radius).",
)
@click.option(
    "--resolution",
    type=POSITIVE,
    default=1.0,
    show_default=True,
    metavar="M",
    help="Cell size (m).",
)
@click.option(
    "--n-theta",
    type=click.IntRange(1, MAX_N_THETA),
    metavar="K",
    help="Orbit waypoints (default: the plan's, else 72).",
)
@click.option(
    "--target-height",
    type=finite(0, MAX_TARGET_HEIGHT_M),
    metavar="M",
    help="Target height above the ground (m; default: the plan's, else 1.5).",
)
@sensor_options(DEFAULT_SENSOR, plan_default=True)
@click.option(
    "--unknown",
    type=click.Choice(UNKNOWN_POLICIES),
    help="A line of sight leaving the map's coverage: not seen (blocked) or as the ray cast "
    "says (open) [default: the plan's, else blocked].",
)
@click.option(
    "--count",
    is_flag=True,
    help="Cells hold the mean number of UAVs seeing them, not the fraction of waypoints.",
)
@click.option(
    "--method",
    type=click.Choice(["shadows", "rays"]),
    default="shadows",
    show_default=True,
    help="shadows: building shadows, rays only where they cannot decide; rays: one ray per "
    "cell and waypoint. Both give the same map.",
)
@click.option(
    "--scheduler",
    metavar="ADDRESS",
    help="Dask scheduler for a city-wide map (more than 4 million cells, computed in tiles); "
    "default: a local cluster.",
)
@click.option(
    "--workers",
    type=click.IntRange(min=1),
    metavar="N",
    help="Workers of the local Dask cluster of a city-wide map (default: the CPU count).",
)
@out_option(
    file=True,
    help="Output GeoTIFF (.tif); its preview OUT.png (e.g. map.tif.png) is written beside it. "
    "A city-wide map is a "
    "COG; its finished tiles wait in OUT.parts/ and are reused by a rerun after an interruption.",
)
@click.option(
    "--basemap",
    type=EXISTING_FILE,
    help="Local GeoTIFF (RGB, RGBA or grey; any CRS) drawn under the .png preview.",
)
@html_option
@json_option
@quiet_option
def visibility(
    map_source: WorldSource,
    plan_files: tuple[Path, ...],
    plan_target: str | None,
    tracks: Path | None,
    strategy: str | None,
    centre: tuple[float, float] | None,
    radius: float | None,
    altitude: float | None,
    altitude_ref: AltitudeRef,
    uavs: int | None,
    phases: str | None,
    area: tuple[float, float, float, float] | None,
    around: float | None,
    resolution: float,
    n_theta: int | None,
    target_height: float | None,
    sensor_changes: dict,
    unknown: UnknownPolicy | None,
    count: bool,
    method: Method,
    scheduler: str | None,
    workers: int | None,
    basemap: Path | None,
    out: Path,
    html: bool,
    as_json: bool,
) -> None:
    """Map where on the ground an orbit (or a flown mission) keeps a target in line of sight.

    Each cell of the float32 GeoTIFF (World CRS, nodata inside buildings)
    holds the fraction of the orbit waypoints at which at least one UAV sees
    a target standing in the cell (--count: the mean number of UAVs seeing it).
    --html adds OUT.html beside it: the map over the buildings in 3-D.
    """
    if out.suffix.lower() not in (".tif", ".tiff"):
        raise InputError(f"{out}: --out must be a GeoTIFF file name ending in .tif")
    if area is not None and around is not None:
        raise click.UsageError("give --area or --around, not both")
    orbit_given = any(v is not None for v in (centre, radius, altitude, uavs, phases))
    if tracks is not None:
        if plan_files or orbit_given or n_theta is not None:
            raise click.UsageError("--tracks maps a flown mission: no --plan, orbit or --n-theta")
        if strategy is None:
            raise click.UsageError("--tracks needs --strategy (the strategy whose UAVs flew)")
    elif strategy is not None:
        raise click.UsageError("--strategy goes with --tracks")
    elif plan_files and orbit_given:
        raise click.UsageError(
            "give either --plan or --centre/--radius/--altitude/--uavs/--phases, not both"
        )
    elif not plan_files and (centre is None or radius is None or altitude is None):
        raise click.UsageError("give --plan FILE, or --centre, --radius and --altitude")
    # a plan for several targets gives one orbit per group
    if plan_target is not None and not plan_files:
        raise click.UsageError("--plan-target goes with --plan")
    named = [(doc, str(p)) for p in plan_files for doc in read_plan_documents(p, plan_target)]
    if named and not map_source.has_map:  # the map files of the (first) plan, checked
        name = str(plan_files[0])
        map_source = PlanInputs.from_document(named[0][0], name).world.checked(name)
    flown = None if tracks is None else read_tracks_file(tracks)
    if flown is not None and not map_source.has_map:  # the map the mission was flown over
        if flown.inputs is None:
            raise InputError(f"{tracks}: records no map (give --buildings / --dem ...)")
        map_source = flown.inputs.checked(str(tracks))
    files = map_source.file_paths()
    inputs = {**files, "plan": list(plan_files), "tracks": tracks, "basemap": basemap}
    map_outputs(out, inputs).check()  # before the (long) load
    if html:
        check_not_inputs([out.with_suffix(".html")], inputs)
    timings = {"start-up": seconds_since_start()}
    loading = time.perf_counter()
    world, _ = load_world(map_source)
    if flown is not None:
        assert strategy is not None
        steps = MapSteps.of_tracks(
            flown, world, strategy, target_height_m=target_height,
            sensor=changed_sensor(DEFAULT_SENSOR, sensor_changes), unknown=unknown,
        )  # fmt: skip
    else:
        if plan_files:
            orbits = [
                MapOrbit.from_plan(doc, world, name, n_theta=n_theta,
                                   target_height_m=target_height)
                for doc, name in named
            ]  # fmt: skip
        else:
            assert centre is not None and radius is not None and altitude is not None
            orbits = [MapOrbit.from_centre(
                world, centre, radius, altitude, altitude_ref=altitude_ref, n_uavs=uavs,
                phases_deg=parse_phases(phases), n_theta=n_theta, target_height_m=target_height,
            )]  # fmt: skip
        steps = MapSteps.of_orbits(
            [
                replace(
                    o,
                    sensor=changed_sensor(o.sensor, sensor_changes),
                    unknown=o.unknown if unknown is None else unknown,
                )
                for o in orbits
            ]  # fmt: skip
        )
    mode: Mode = "count" if count else "fraction"
    timings["reading inputs"] = time.perf_counter() - loading
    start = time.perf_counter()
    grid = MapGrid(steps.extent(world, area_lonlat=area, around_m=around), resolution)
    summary = write_visibility_map(
        world, steps, out, grid, mode=mode, method=method, scheduler=scheduler,
        n_workers=workers, inputs=inputs, progress=progress_enabled(), basemap=basemap,
    )  # fmt: skip
    summary = {"crs": crs_label(world.crs), "resolution_m": resolution, "mode": mode, **summary}
    summary["seconds"] = time.perf_counter() - start
    if html:
        from geotrack.report.page import write_report

        with activity(f"writing {out.with_suffix('.html').name}"):
            page = time.perf_counter()
            summary["html"] = str(write_report(out, world, basemap=basemap, inputs=inputs))
            timings["page"] = time.perf_counter() - page
    timings |= {k.replace("_", " "): v for k, v in summary["timings_s"].items()}
    summary["timings_s"] = timings
    summary["seconds_total"] = seconds_since_start()
    if as_json:
        echo_json(summary)
        return
    lines = map_summary_lines(summary, {**steps.tags, **steps.step_tags()})  # the GeoTIFF's
    click.echo(
        "\n".join(lines) + "\n"
        f"time     {summary['seconds_total']:.2f} s in all: {timing_parts(summary)}\n"
        f"wrote    {listing([summary[k] for k in ('tif', 'png', 'html') if k in summary])}"
    )
