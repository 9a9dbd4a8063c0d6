"""``geotrack demo``: plan two UAVs over the bundled demo city, write the outputs, tell the story.

The demo city (``data/demo_city.geojson`` + ``data/demo_dem.tif``, see
``data/README.md``) sits beside the ``geotrack`` package in a source checkout
(the project is installed in editable mode); the target stands in the open
square at the centre of its downtown. After the plan's summary the demo
prints :class:`geotrack.demo_story.DemoStory`: what circling the target sees,
what the plan sees, and — from a short closed loop of both on one target walk
(:func:`geotrack.demo_story.track_both`) — how long each kept the target in view.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import click
from geotrack_cli.options import (
    MapFiles,
    json_option,
    out_option,
    plan_options,
    progress,
    quiet_option,
)
from geotrack_cli.plan import run_plan

import geotrack
from geotrack.demo_story import DemoStory, track_both
from geotrack.errors import InputError

#: The demo map, relative to the folder holding the ``geotrack`` package.
DEMO_FILES = ("data/demo_city.geojson", "data/demo_dem.tif")
#: The open square at the centre of the demo town's downtown (lon, lat in degrees).
DEMO_TARGET = (-119.0500, 40.8500)
DEMO_UAVS = 2
#: Sensor range of the demo (m): a realistic camera's.
DEMO_RANGE_M = 400.0
#: Length (s) of the demo's closed-loop comparison.
DEMO_LOOP_S = 120.0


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
@plan_options(n_uavs=DEMO_UAVS, max_range_m=DEMO_RANGE_M)
@click.option(
    "--loop",
    "loop_s",
    type=click.FloatRange(min=0),
    default=DEMO_LOOP_S,
    show_default=True,
    metavar="S",
    help="Seconds of the closed-loop comparison (0: none).",
)
@out_option("geotrack-demo")
@json_option
@quiet_option
def demo(out: Path, loop_s: float, as_json: bool, **options: Any) -> None:
    """Plan two UAVs over the demo city, write the outputs and tell what the plan gains.

    The target is the open square of the downtown (lon -119.05, lat 40.85);
    every planner option of 'geotrack plan' can be changed. Prints what an
    orbit circling the target sees, what the plan sees, and how long each kept
    a moving target in view over a --loop seconds walk (the same walk for both).
    """
    buildings, dem = demo_files()
    plan, world = run_plan(MapFiles(buildings, dem), out, options, DEMO_TARGET, as_json=as_json)
    if as_json:
        return
    simulation = None
    if loop_s > 0:
        with progress(total=round(2 * loop_s), desc="tracking a moving target") as bar:
            simulation = track_both(world, plan, loop_s, progress=bar.update)
    click.echo("")
    for line in DemoStory(plan, simulation).lines():
        click.echo(line)
