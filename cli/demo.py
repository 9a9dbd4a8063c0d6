"""``geotrack demo``: plan two UAVs over the bundled demo city, write the outputs, tell the story.

The demo city (``data/demo_city.geojson`` + ``data/demo_dem.tif``, see
``data/README.md``) sits beside the ``geotrack`` package in a source checkout
(the project is installed in editable mode); the target stands in the open
square at the centre of its downtown. After the plan's summary the demo
prints :class:`geotrack.experiments.demo.DemoStory`: what circling the target sees,
what the plan sees, and — from a few short closed-loop runs of the orbit
circling the target and of the receding-horizon planner, paired on the same
target walks (:func:`geotrack.experiments.demo.track_paired`) — how long each kept
the target in view, with the paired difference's 95 % confidence interval.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import click
from geotrack_cli.console import activity, progress, quiet_option
from geotrack_cli.options import json_option, out_option
from geotrack_cli.params import finite
from geotrack_cli.plan import run_plan
from geotrack_cli.planner_options import plan_options

import geotrack
from geotrack.errors import InputError
from geotrack.experiments.demo import DemoStory, track_paired, write_demo_files
from geotrack.limits import MAX_DURATION_S
from geotrack.report.page import write_report
from geotrack.sensor import Sensor
from geotrack.world.source import WorldSource

#: The demo map, relative to the folder holding the ``geotrack`` package.
DEMO_FILES = ("data/demo_city.geojson", "data/demo_dem.tif")
#: The open square at the centre of the demo town's downtown (lon, lat in degrees).
DEMO_TARGET = (-119.0500, 40.8500)
DEMO_UAVS = 2
#: A realistic camera for the demo: a 400 m slant range.
DEMO_SENSOR = Sensor(max_range_m=400.0)
#: Length (s) of each walk of the demo's closed-loop comparison.
DEMO_LOOP_S = 120.0
#: Number of target walks (paired runs) of the demo's closed-loop comparison.
DEMO_LOOP_RUNS = 10
#: Most target walks the demo flies (each walk costs seconds of CPU per strategy).
MAX_LOOP_RUNS = 1000


def demo_files() -> tuple[Path, Path]:
    """Paths of the demo buildings and DEM in the source checkout.

    Returns
    -------
    (Path, Path)
        ``data/demo_city.geojson`` and ``data/demo_dem.tif``.

    Raises
    ------
    InputError
        When they are missing (e.g. a non-editable install), saying where they
        were expected and how to make them.
    """
    root = Path(geotrack.__file__).resolve().parent.parent
    buildings, dem = (root / name for name in DEMO_FILES)
    missing = [p for p in (buildings, dem) if not p.is_file()]
    if missing:
        raise InputError(
            f"{missing[0]}: demo data not found; it ships in the source checkout's data/ "
            "folder (install with 'pip install -e .' from the checkout, or regenerate it "
            "with 'python data/make_demo_city.py')"
        )
    return buildings, dem


@click.command()
@plan_options(n_uavs=DEMO_UAVS, sensor=DEMO_SENSOR)
@click.option(
    "--loop",
    "loop_s",
    type=finite(0, MAX_DURATION_S),
    default=DEMO_LOOP_S,
    show_default=True,
    metavar="S",
    help="Seconds of each target walk of the closed-loop comparison (0: none).",
)
@click.option(
    "--loop-runs",
    type=click.IntRange(1, MAX_LOOP_RUNS),
    default=DEMO_LOOP_RUNS,
    show_default=True,
    metavar="N",
    help="Target walks of the closed-loop comparison (paired runs: both strategies on each).",
)
@out_option("geotrack-demo")
@json_option
@quiet_option
def demo(out: Path, loop_s: float, loop_runs: int, as_json: bool, **options: Any) -> None:
    """Plan two UAVs over the demo city, write the outputs and tell what the plan gains.

    The target is the open square of the downtown (lon -119.05, lat 40.85);
    the camera sees 400 m (--max-range); every planner option of 'geotrack
    plan' can be changed. Prints what an orbit circling the target sees, what
    the plan sees, and how long circling the target and the receding-horizon
    planner kept a moving target in view over --loop-runs walks of --loop
    seconds (both strategies on every walk, with the same sensor), with the
    paired difference's 95 % confidence interval. Writes the plan's outputs,
    demo.json, the walks' tracks.geojson and report.html (the page to open).
    """
    buildings, dem = demo_files()
    source = WorldSource.of(buildings=buildings, dem=dem)
    run = run_plan(source, out, options, DEMO_TARGET, as_json=as_json)
    plan, world = run.plan, run.world
    tracking, tracks = None, None
    if loop_s > 0 and not as_json:
        with progress(total=round(2 * loop_s * loop_runs), desc="tracking a moving target") as bar:
            tracking, tracks = track_paired(world, plan, loop_s, loop_runs, progress=bar.update)
    story = DemoStory(plan, tracking)
    with activity("writing report.html"):
        write_demo_files(out, world, story, tracks)
        page = write_report(out, world, plan=plan)
    if as_json:
        return
    click.echo("")
    for line in story.lines():
        click.echo(line)
    click.echo(f"report   {page} ({page.stat().st_size / 1e6:.1f} MB): open it in a browser")
