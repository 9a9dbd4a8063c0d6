"""``geotrack mesh``: the World (buildings + terrain) as a 3-D mesh file.

A thin layer over :func:`geotrack.export.world_mesh.write_world_mesh`: ``.ply``,
``.obj`` or ``.glb``, local coordinates by default, with a ``<file>.json``
sidecar giving the CRS and the origin to add.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import click
from geotrack_cli.console import echo_json, quiet_option
from geotrack_cli.map_options import load_world, world_options
from geotrack_cli.options import json_option, out_option

from geotrack.export.world_mesh import FORMATS, FRAMES, mesh_outputs, write_world_mesh
from geotrack.io.mesh_files import sidecar_path
from geotrack.outputs import listing
from geotrack.world.source import WorldSource

if TYPE_CHECKING:
    from geotrack.export.world_mesh import Frame


@click.command("mesh")
@world_options
@out_option(
    file=True,
    help=f"Output mesh ({', '.join(FORMATS)}); a <file>.json sidecar (e.g. city.glb.json) "
    "is written beside it.",
)
@click.option(
    "--frame",
    type=click.Choice(FRAMES),
    default="local",
    show_default=True,
    help="Vertices relative to the World origin (in the sidecar), or CRS coordinates "
    "(.ply/.obj only).",
)
@json_option
@quiet_option
def mesh(map_source: WorldSource, out: Path, frame: Frame, as_json: bool) -> None:
    """Export the buildings and terrain as a triangle mesh for a 3-D viewer or GIS."""
    sidecar = sidecar_path(out)
    inputs = map_source.file_paths()
    mesh_outputs(out, inputs).check()  # before the (long) load
    world, _ = load_world(map_source)
    path = write_world_mesh(world, out, frame=frame, inputs=inputs)
    summary = {
        "mesh": str(path),
        "sidecar": str(sidecar),
        "frame": frame,
        "n_triangles": int(world.n_triangles),
        "n_buildings": len(world.buildings),
        "origin": [float(v) for v in world.origin],
    }
    if as_json:
        echo_json(summary)
        return
    origin = ", ".join(f"{v:.3f}" for v in world.origin)
    where = "CRS coordinates" if frame == "absolute" else f"relative to origin ({origin})"
    click.echo(
        f"mesh     {world.n_triangles:,} triangles ({len(world.buildings)} buildings"
        f"{', terrain' if world.terrain is not None else ''}), {where}\n"
        f"wrote    {listing([path, sidecar])}"
    )
