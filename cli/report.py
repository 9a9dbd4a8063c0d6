"""``geotrack report``: the interactive page (report.html) of an output set already written.

A thin layer: read the set (:func:`geotrack.report.folder.read_output_set`),
load its map — the map options given, else the files the set records
(:func:`geotrack.report.folder.recorded_world`: a plan's ``inputs``, an
evaluation's map) — and write the page
(:func:`geotrack.report.page.write_report`) into the set.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import click
from geotrack_cli.console import activity, quiet_option
from geotrack_cli.map_options import load_world, world_options
from geotrack_cli.options import EXISTING_FILE

from geotrack.report.folder import read_output_set, recorded_world

if TYPE_CHECKING:
    from geotrack.world import World
    from geotrack.world.source import WorldSource


@click.command("report")
@click.argument("path", type=click.Path(exists=True, path_type=Path), metavar="DIR")
@world_options
@click.option(
    "--basemap",
    type=EXISTING_FILE,
    help="Local GeoTIFF (RGB, RGBA or grey; any CRS) drawn as the ground instead of the hillshade.",
)
@quiet_option
def report(path: Path, map_source: WorldSource, basemap: Path | None) -> None:
    """Write report.html into an output set: one page that opens from disk, offline.

    DIR is the --out folder of 'geotrack plan', 'simulate' (one mission or
    --runs; one target or several), 'montecarlo' or 'demo', or the .tif of
    'geotrack visibility' (its page is written beside it, MAP.html). The page shows the buildings
    in 3-D, the ground, the orbits, samples and visibility map, the flown
    tracks played back with their lines of sight, and the tables and figures
    of the set, with the headline numbers the command printed. The map is the
    one the set records (a plan's inputs, an evaluation's map) unless map
    options are given; a single mission or a visibility map records none:
    give its map options to draw the buildings.
    """
    out = read_output_set(path)
    from geotrack.report.page import write_report

    world: World | None
    if map_source.has_map:
        world, _ = load_world(map_source)
    else:
        with activity("loading the recorded map"):
            world = recorded_world(out)
    with activity(f"writing {out.report_path.name}"):
        page = write_report(path, world, basemap=basemap, inputs=map_source.file_paths())
    click.echo(f"wrote    {page} ({page.stat().st_size / 1e6:.1f} MB)")
