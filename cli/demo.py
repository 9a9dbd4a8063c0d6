"""``geotrack demo``: plan two UAVs over the bundled demo city and write the outputs.

The demo city (``data/demo_city.geojson`` + ``data/demo_dem.tif``, see
``data/README.md``) sits beside the ``geotrack`` package in a source checkout
(the project is installed in editable mode); the target stands in the open
square at the town centre.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import click
from geotrack_cli.options import MapFiles, json_option, out_option, plan_options
from geotrack_cli.plan import run_plan

import geotrack
from geotrack.errors import InputError

#: The demo map, relative to the folder holding the ``geotrack`` package.
DEMO_FILES = ("data/demo_city.geojson", "data/demo_dem.tif")
#: The open square at the demo town's centre (lon, lat in degrees).
DEMO_TARGET = (-119.0500, 40.8500)
DEMO_UAVS = 2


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
@plan_options(n_uavs=DEMO_UAVS)
@out_option("geotrack-demo")
@json_option
def demo(out: Path, as_json: bool, **options: Any) -> None:
    """Plan two UAVs over the demo city; write plan.json, orbits, missions, plan.png, plan.kml.

    The target is the open square at the town centre (lon -119.05, lat 40.85);
    every planner option of 'geotrack plan' can be changed.
    """
    buildings, dem = demo_files()
    run_plan(MapFiles(buildings, dem), out, options, DEMO_TARGET, as_json=as_json)
