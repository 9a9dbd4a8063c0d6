"""``geotrack info``: what a World built from the given files contains."""

from __future__ import annotations

from typing import Any

import click
from geotrack_cli.console import echo_json, quiet_option
from geotrack_cli.map_options import load_world, world_options
from geotrack_cli.options import json_option

from geotrack.world.source import WorldSource
from geotrack.world.summary import world_summary


def _format_box(e: dict[str, float]) -> str:
    """``lon W .. E, lat S .. N`` with 6 decimals (~0.1 m)."""
    return f"lon {e['west']:.6f} .. {e['east']:.6f}, lat {e['south']:.6f} .. {e['north']:.6f}"


def format_summary(summary: dict[str, Any]) -> str:
    """Human-readable text of :func:`world_summary` (plus ``load_time_s`` when present)."""
    rep = summary["report"]
    lines = [f"sources: {', '.join(rep['sources']) or '-'}"]
    lines.append(f"read {rep['read']} features, kept {rep['kept']} building polygons")
    for title, key in (
        ("skipped", "skipped"),
        ("repaired", "repaired"),
        ("height from", "height_sources"),
        ("height fallbacks", "height_fallbacks"),
        ("vegetation", "vegetation"),
        ("vegetation heights", "vegetation_heights"),
        ("warnings", "warnings"),
    ):
        if rep[key]:
            parts = ", ".join(f"{n} {reason}" for reason, n in rep[key].items())
            lines.append(f"{title}: {parts}")
    lines.extend(f"note: {note}" for note in rep["notes"])
    crs = summary["crs"] if summary["crs"].startswith("EPSG:") else "custom WKT"
    lines.append(f"CRS: {summary['crs_name']} ({crs})")
    b = summary["bounds_m"]
    lines.append(
        f"extent: {_format_box(summary['extent_lonlat'])}"
        f" ({b['xmax'] - b['xmin']:.0f} m x {b['ymax'] - b['ymin']:.0f} m)"
    )
    if summary["buildings_extent_lonlat"] is not None:
        lines.append(f"buildings: {_format_box(summary['buildings_extent_lonlat'])}")
    if summary["heights_m"] is not None:
        h = summary["heights_m"]
        lines.append(
            f"heights: {h['min']:.1f} .. {h['max']:.1f} m above ground"
            f" (median {h['median']:.1f} m), highest roof {summary['top_m_max']:.1f} m AMSL"
        )
    parts = ", ".join(f"{n:,} {name}" for name, n in summary["parts"].items())
    lines.append(f"triangles: {summary['n_triangles']:,} ({parts})")
    foliage = summary["foliage"]
    if summary["n_crowns"] or "vegetation" in summary["parts"] or foliage != "opaque":
        how = "opaque" if foliage == "opaque" else f"Beer-Lambert, K = {foliage:g} / m"
        lines.append(f"foliage: {how}, {summary['n_crowns']:,} tree crowns")
    lines.append(f"ground: {summary['ground']}")
    cov = summary["coverage"]
    where = (
        "given (--coverage)"
        if cov["given"]
        else "intersection of " + (", ".join(cov["sources"]) or "no source")
    )
    box = "empty" if cov["extent_lonlat"] is None else _format_box(cov["extent_lonlat"])
    lines.append(f"coverage: {cov['area_m2'] / 1e6:.3f} km², {box} ({where})")
    timing = f"scene build: {summary['build_time_s']:.3f} s"
    if "load_time_s" in summary:
        timing += f", total load: {summary['load_time_s']:.3f} s"
    lines.append(timing)
    return "\n".join(lines)


@click.command()
@world_options
@json_option
@quiet_option
def info(map_source: WorldSource, as_json: bool) -> None:
    """Load the map (buildings, DEM, DSM, meshes, vegetation) and report what the World holds.

    Counts read, kept, skipped and repaired by reason, height sources,
    vegetation by source and rule, extent (lon/lat), CRS, the ground, triangle
    counts by part and build time, and the coverage: where the map is known
    (area, extent; --json gives it as GeoJSON in lon/lat).
    """
    world, load_s = load_world(map_source)
    summary = world_summary(world)
    summary["load_time_s"] = load_s
    if as_json:
        echo_json(summary)
    else:
        click.echo(format_summary(summary))
