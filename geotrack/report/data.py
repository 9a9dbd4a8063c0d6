"""What the report shows of an output set: the page's data, assembled per kind of folder.

:func:`report_data` reads the set's files (:mod:`geotrack.report.folder`) and,
with the World of its map, adds the map: the buildings and ground
(:mod:`geotrack.report.scene`), a plan's orbits, samples and visibility map
(:mod:`geotrack.report.plan_layers`), a visibility GeoTIFF as a raster, the
flown tracks with their lines of sight (:mod:`geotrack.report.tracks`). The
headline is what the console printed, made by the same functions of the same
documents: :func:`geotrack.export.plan_summary.plan_summary_lines` of
``plan.json``, :func:`geotrack.closedloop.summary.simulation_summary_lines` of
``metrics.json``, the ``summary.md`` of an evaluation or a Monte-Carlo
(:mod:`geotrack.report.tables`), the demo's story (``demo.json``) and the
visibility map's lines (:func:`geotrack.maps.orbits.map_summary_lines`).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from geotrack.closedloop.summary import simulation_summary_lines
from geotrack.closedloop.tracks_file import Flight, read_tracks_file
from geotrack.config import PlanConfig
from geotrack.experiments.demo import DEMO_JSON
from geotrack.export.group_colours import group_colour
from geotrack.export.plan_json import is_fleet_document
from geotrack.export.plan_summary import fleet_summary_lines, plan_summary_lines
from geotrack.maps.orbits import map_summary, map_summary_lines
from geotrack.outputs import geotrack_version
from geotrack.report.folder import OutputSet, several_targets
from geotrack.report.images import png_data_uri
from geotrack.report.plan_layers import (
    orbit_lines,
    plan_map,
    plan_points,
    plan_samples,
    sample_shares,
    samples_layer,
    visibility_overlay,
)
from geotrack.report.scene import make_scene
from geotrack.report.tables import markdown_blocks, per_target_blocks
from geotrack.report.tracks import MAX_FRAMES, animation, target_positions, tracks_extent

if TYPE_CHECKING:
    from geotrack.io.roads import RoadNetwork
    from geotrack.planner.result import Plan
    from geotrack.world import World

#: Margin (m) of the map around what a report draws.
MARGIN_M = 60.0
#: Titles of the kinds of report.
TITLES = {
    "plan": "geotrack plan",
    "demo": "geotrack demo",
    "simulation": "geotrack simulate: one mission",
    "evaluation": "geotrack simulate --runs: paired evaluation",
    "visibility": "geotrack visibility",
    "montecarlo": "geotrack montecarlo",
}


def report_data(
    out: OutputSet,
    world: World | None = None,
    *,
    plan: Plan | None = None,
    basemap: str | os.PathLike | None = None,
    max_frames: int = MAX_FRAMES,
) -> dict[str, Any]:
    """The page's data of an output set.

    Parameters
    ----------
    out : OutputSet
        The set (:func:`geotrack.report.folder.read_output_set`).
    world : World, optional
        Its map. Without it the page has no buildings, ground, samples or
        lines of sight (and says so).
    plan : Plan, optional
        The plan of a ``plan`` / ``demo`` set, when at hand: its samples are
        used instead of drawn again.
    basemap : path-like, optional
        A local GeoTIFF drawn as the ground (else the hillshade of the terrain).
    max_frames : int
        Most frames of a run of the tracks (:func:`geotrack.report.tracks.animation`).

    Returns
    -------
    dict
        ``kind``, ``title``, ``folder``, ``version``, ``headline`` (lines),
        ``blocks`` (headings, text, tables), ``images`` (``{title, url}``),
        ``notes``, and when there is a map ``map`` (the scene), ``plan``
        (orbits, points, samples, visibility), ``raster`` (a visibility
        map), ``tracks`` (the player's data).
    """
    data: dict[str, Any] = {
        "kind": out.kind,
        "title": TITLES[out.kind],
        "folder": str(out.tif or out.folder),
        "version": geotrack_version(),
        "headline": [],
        "blocks": [],
        "images": [],
        "notes": [],
    }
    if world is None and out.kind != "montecarlo":
        data["notes"].append(
            "no map: this page was made without the map (a single mission or a visibility map "
            "records none); give its files to 'geotrack report' (--buildings, --dem, ...) to draw "
            "the buildings, the ground and the lines of sight"
        )
    if out.kind in ("plan", "demo"):
        _plan_part(data, out, world, plan, basemap, max_frames)
    elif out.kind in ("simulation", "evaluation"):
        _tracks_part(data, out, world, basemap, max_frames)
    elif out.kind == "visibility":
        _visibility_part(data, out, world, basemap)
    else:
        data["blocks"] = markdown_blocks((out.folder / "summary.md").read_text(encoding="utf-8"))
        _images(data, out, ("improvement.png", "time.png"))
    return data


def _images(data: dict, out: OutputSet, names: tuple[str, ...]) -> None:
    """Add the set's PNG figures ``names`` (those present) to the page, inline."""
    from PIL import Image

    for name in names:
        if out.has(name):
            with Image.open(out.folder / name) as im:
                rgba = np.asarray(im.convert("RGBA"))
            data["images"].append({"title": name, "url": png_data_uri(rgba)})


def _plan_part(
    data: dict,
    out: OutputSet,
    world: World | None,
    plan: Plan | None,
    basemap: str | os.PathLike | None,
    frames: int,
) -> None:
    doc = out.json("plan.json")
    if is_fleet_document(doc):
        _fleet_plan_part(data, out, doc, world, basemap)
        return
    orbits = out.json("orbits.geojson")
    data["headline"] = plan_summary_lines(doc)
    flights: Sequence[Flight] = ()
    if out.kind == "demo":
        demo = out.json(DEMO_JSON)
        data["headline"] += ["", *demo.get("story", [])]
        if demo.get("tracking_summary"):
            data["blocks"] = markdown_blocks(demo["tracking_summary"])
        if out.has("tracks.geojson"):
            flights = read_tracks_file(out.folder / "tracks.geojson").flights
    if world is None:  # heights over the ground at the target (the orbit's AGL reference)
        datum = _ground_datum(doc)
        data["plan"] = {"orbits": orbit_lines(orbits, datum), "points": plan_points(orbits, datum)}
        data["tracks"] = animation(flights, datum, max_frames=frames) if flights else None
        return
    r = float(doc["radius_m"]) + MARGIN_M
    cx, cy = doc["centre"]["x"], doc["centre"]["y"]
    tx, ty = doc["target"]["x"], doc["target"]["y"]
    extent = (min(cx, tx) - r, min(cy, ty) - r, max(cx, tx) + r, max(cy, ty) + r)
    if flights:
        extent = _union(extent, _grown(tracks_extent(world, flights)))
    scene = make_scene(world, extent, basemap=basemap or _recorded_basemap(doc))
    datum = scene.datum_m
    if plan is not None:
        xyz, weights = plan.samples_xyz, plan.sample_weights
    else:
        config = _recorded_config(doc)
        roads = _recorded_roads(doc, world, str(out.folder / "plan.json"))
        drawn = plan_samples(doc, world, config, roads)
        xyz, weights = drawn.xyz, drawn.weights
    shares = sample_shares(world, doc, xyz, weights)
    data["map"] = scene.to_dict(world)
    data["plan"] = {
        "orbits": orbit_lines(orbits, datum),
        "points": plan_points(orbits, datum),
        "samples": samples_layer(world, xyz, shares),
        "samples_mean": float(np.dot(weights, shares)),
        "visibility": plan_map(world, doc),
    }
    if flights:
        cfg = PlanConfig.from_dict(doc["config"])
        data["tracks"] = animation(
            flights, datum, world=world, sensor=cfg.sensor, unknown=cfg.unknown, max_frames=frames
        )


def _ground_datum(doc: dict) -> float:
    """Without a World: the ground at a (single-target) plan's target, from its AGL altitude."""
    cfg = doc.get("config", {})
    agl = cfg.get("altitude_ref", "agl") == "agl"
    return float(doc["altitude_m"]) - float(cfg.get("altitude_m", 0.0)) if agl else 0.0


def _fleet_plan_part(
    data: dict, out: OutputSet, doc: dict, world: World | None, basemap: str | os.PathLike | None
) -> None:
    """A plan for several targets: every group's orbits in its colour, each target's samples
    coloured by the share of its group's orbit that sees them, all the orbits' visibility map.

    Each target's samples are its region's draw (:func:`geotrack.report.plan_layers.plan_samples`
    at the target: the planner's draw, :func:`geotrack.planner.targets.target_samples`); their
    weighted share is ``plan.json`` ``targets[t].visibility.optimised``.
    """
    orbits = out.json("orbits.geojson")
    data["headline"] = fleet_summary_lines(doc)
    groups = [g["plan"] for g in doc["groups"]]
    if world is None:
        datum = _ground_datum(groups[0])
        data["plan"] = {"orbits": orbit_lines(orbits, datum), "points": plan_points(orbits, datum)}
        return
    boxes = [
        (g["centre"]["x"], g["centre"]["y"], float(g["radius_m"]) + MARGIN_M) for g in doc["groups"]
    ] + [(t["x"], t["y"], MARGIN_M) for t in doc["targets"]]
    extent = (
        min(x - r for x, _, r in boxes),
        min(y - r for _, y, r in boxes),
        max(x + r for x, _, r in boxes),
        max(y + r for _, y, r in boxes),
    )
    scene = make_scene(world, extent, basemap=basemap or _recorded_basemap(doc))
    config = _recorded_config(doc)
    roads = _recorded_roads(doc, world, str(out.folder / "plan.json"))
    layers, targets = [], []
    for t in doc["targets"]:
        drawn = plan_samples({"target": t}, world, config, roads)
        shares = sample_shares(world, groups[t["group"]], drawn.xyz, drawn.weights)
        layers += samples_layer(world, drawn.xyz, shares)
        colour = group_colour(int(t["group"]))
        mean = float(np.dot(drawn.weights, shares))
        targets.append({"id": t["id"], "group": t["group"], "colour": colour, "mean": mean})
    weights = np.array([float(t.get("weight", 1.0)) for t in doc["targets"]])
    data["map"] = scene.to_dict(world)
    data["plan"] = {
        "orbits": orbit_lines(orbits, scene.datum_m),
        "points": plan_points(orbits, scene.datum_m),
        "samples": layers,
        "samples_mean": float(np.dot(weights, [t["mean"] for t in targets]) / weights.sum()),
        "targets": targets,
        "visibility": plan_map(world, doc),
    }


def _tracks_part(
    data: dict, out: OutputSet, world: World | None, basemap: str | os.PathLike | None, frames: int
) -> None:
    metrics = out.json("metrics.json")
    several = several_targets(metrics)
    if out.kind == "simulation" and not several:
        data["headline"] = simulation_summary_lines(metrics)
        config = PlanConfig.from_dict(metrics["plan_config"])
    else:  # the summary.md the command printed
        data["blocks"] = markdown_blocks((out.folder / "summary.md").read_text(encoding="utf-8"))
        recorded = metrics["plan_config"] if out.kind == "simulation" else (
            metrics["evaluation"]["plan_config"])  # fmt: skip
        config = PlanConfig.from_dict({k: v for k, v in recorded.items() if k != "roads_sha256"})
    if several and out.kind == "evaluation":
        data["blocks"] += per_target_blocks(metrics)
    _images(data, out, ("comparison.png",))
    if not out.has("tracks.geojson"):  # a several-target evaluation writes none
        data["notes"] = [
            "no tracks: a paired evaluation after several targets writes none (its runs' "
            "figures are the tables); one mission (simulate without --runs) is played back"
        ]
        return
    flights = read_tracks_file(out.folder / "tracks.geojson").flights
    assignments = (
        {name: m["assignment"] for name, m in metrics["strategies"].items() if "assignment" in m}
        if several
        else None
    )
    if world is None:  # heights over the lowest target position (the ground, nearly)
        datum = float(np.floor(min(float(target_positions(f)[:, 2].min()) for f in flights)))
        data["tracks"] = animation(flights, datum, max_frames=frames, assignments=assignments)
        return
    scene = make_scene(world, _grown(tracks_extent(world, flights)), basemap=basemap)
    data["map"] = scene.to_dict(world)
    data["tracks"] = animation(
        flights,
        scene.datum_m,
        world=world,
        sensor=config.sensor,
        unknown=config.unknown,
        max_frames=frames,
        assignments=assignments,
    )


def _visibility_part(
    data: dict, out: OutputSet, world: World | None, basemap: str | os.PathLike | None
) -> None:
    import rasterio
    from pyproj import CRS

    from geotrack.crs import crs_label
    from geotrack.report.images import CrsFrame

    assert out.tif is not None
    with rasterio.open(out.tif) as src:
        values = src.read(1).astype(float)
        transform, crs, tags = src.transform, src.crs, src.tags()
    mode = tags.get("mode", "fraction")
    resolution = float(abs(transform.a))
    summary = {"crs": crs_label(CRS.from_user_input(crs.to_wkt())), "resolution_m": resolution}
    summary["mode"] = mode
    summary |= map_summary(values)
    data["headline"] = map_summary_lines(summary, tags)
    frame = world if world is not None else CrsFrame(crs)
    data["raster"] = visibility_overlay(frame, values, transform, mode, resolution)  # type: ignore[arg-type]
    rows, cols = values.shape
    extent = (
        transform.c,
        transform.f + transform.e * rows,
        transform.c + transform.a * cols,
        transform.f,
    )
    if world is not None:
        scene = make_scene(world, extent, basemap=basemap)
        data["map"] = scene.to_dict(world)


def _grown(extent: tuple[float, float, float, float]) -> tuple[float, float, float, float]:
    xmin, ymin, xmax, ymax = extent
    return (xmin - MARGIN_M, ymin - MARGIN_M, xmax + MARGIN_M, ymax + MARGIN_M)


def _union(a: tuple[float, ...], b: tuple[float, ...]) -> tuple[float, float, float, float]:
    return (min(a[0], b[0]), min(a[1], b[1]), max(a[2], b[2]), max(a[3], b[3]))


def _recorded_config(doc: dict) -> PlanConfig:
    """The configuration a plan was made with: its recorded inputs' (every option), else
    ``plan.json`` ``config``."""
    return PlanConfig.from_dict((doc.get("inputs") or {}).get("plan_config") or doc["config"])


def _recorded_basemap(doc: dict) -> str | None:
    """The basemap file a plan records (when it is still where it was)."""
    rec = ((doc.get("inputs") or {}).get("files") or {}).get("basemap")
    if not rec:
        return None
    for key in ("resolved", "given"):
        if os.path.isfile(rec[key]):
            return str(rec[key])
    return None


def _recorded_roads(doc: dict, world: World, name: str) -> RoadNetwork | None:
    """The road network of a plan on roads (its recorded file, checked); None otherwise."""
    if (doc.get("config") or {}).get("target_model") != "roads":
        return None
    from geotrack.export.plan_inputs import PlanInputs
    from geotrack.io.roads import RoadNetwork
    from geotrack.io.vector import read_roads

    files = PlanInputs.from_document(doc, name).checked_files(name)
    return RoadNetwork.from_lines(read_roads(files["roads"], crs=world.crs))
