"""What the report draws of a plan: its orbits, the target region's samples by share seen, its map.

From ``plan.json`` and ``orbits.geojson`` (and the World the plan was made in):

* the orbits (each UAV's circle, the initial centred one) as 3-D lines
  ``[lon, lat, h]``, ``h`` over the page's datum, and each UAV's start point;
* the target samples the plan was scored on — the plan's own
  (``Plan.samples_xyz``) or drawn again exactly as the planner drew them
  (:func:`geotrack.los.samples.sample_target` with the plan's seed) — each
  with the share of the orbit's waypoints at which at least one UAV sees it
  (:class:`geotrack.los.costs.ExactLos`). Their weighted mean is
  ``plan.json`` ``visibility.optimised``;
* the plan's visibility map over the orbit's square
  (:meth:`geotrack.maps.orbits.MapOrbit.raster`, by rays: no compilation), at most
  :data:`MAP_CELLS` cells a side.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from geotrack.config import PlanConfig
from geotrack.export.plan_json import is_fleet_document, plan_documents
from geotrack.los.costs import ExactLos
from geotrack.los.samples import TargetSamples, sample_target
from geotrack.maps.orbits import MapOrbit
from geotrack.maps.raster import MapGrid
from geotrack.maps.steps import MapSteps
from geotrack.maps.visibility import visibility_map
from geotrack.report.images import colourise, legend_colours, overlay
from geotrack.report.scene import DECIMALS

if TYPE_CHECKING:
    from geotrack.io.roads import RoadNetwork
    from geotrack.world import World

#: Most cells a side of the plan's visibility map in the report.
MAP_CELLS = 160


def orbit_lines(orbits: dict, datum_m: float) -> list[dict]:
    """The orbits of ``orbits.geojson`` as the page's 3-D lines.

    Parameters
    ----------
    orbits : dict
        The ``orbits.geojson`` FeatureCollection (z AMSL).
    datum_m : float
        Height (m AMSL) of the page's map plane.

    Returns
    -------
    list of dict
        ``{kind: "orbit" | "initial_orbit", uav, coords: [[lon, lat, h], ...]}``, with
        ``colour`` (its group's) for a plan of several targets.
    """
    lines = []
    for f in orbits["features"]:
        kind = f["properties"]["kind"]
        if kind not in ("orbit", "initial_orbit"):
            continue
        c = np.asarray(f["geometry"]["coordinates"], float)
        coords = np.column_stack([np.round(c[:, :2], DECIMALS), np.round(c[:, 2] - datum_m, 1)])
        lines.append(
            {"kind": kind, "uav": f["properties"]["uav"], "coords": coords.tolist()}
            | _group_colour(f)
        )
    return lines


def _group_colour(feature: dict) -> dict:
    """``{"colour": ...}`` of a several-target plan's feature (its group's), else nothing."""
    colour = feature["properties"].get("colour")
    return {} if colour is None else {"colour": colour}


def plan_points(orbits: dict, datum_m: float) -> list[dict]:
    """The target, the orbit centre and each UAV's start: ``{kind, uav, coords}``, ``h`` over
    the datum (with ``colour``, its group's, for a plan of several targets)."""
    points = []
    for f in orbits["features"]:
        kind = f["properties"]["kind"]
        if kind in ("start", "centre", "target"):
            c = [float(v) for v in f["geometry"]["coordinates"]]
            h = round(c[2] - datum_m, 1) if len(c) > 2 else 0.0
            coords = [round(c[0], DECIMALS), round(c[1], DECIMALS), h]
            points.append(
                {"kind": kind, "uav": f["properties"]["uav"], "coords": coords} | _group_colour(f)
            )
    return points


def plan_samples(
    doc: dict, world: World, config: PlanConfig, roads: RoadNetwork | None = None
) -> TargetSamples:
    """The target samples of a plan, drawn again as the planner drew them (same seed, same law).

    Parameters
    ----------
    doc : dict
        ``plan.json``.
    world : World
        The World the plan was made in.
    config : PlanConfig
        The plan's configuration (``plan.json`` ``config`` /
        ``inputs.plan_config``); its roads are ``roads``.
    roads : RoadNetwork, optional
        The plan's roads, for a target on roads.
    """
    target = np.array([doc["target"]["x"], doc["target"]["y"]], float)
    cfg = config.replace(roads=roads) if roads is not None else config
    return sample_target(world, target, cfg, np.random.default_rng(cfg.seed))


def sample_shares(
    world: World, doc: dict, samples_xyz: np.ndarray, sample_weights: np.ndarray
) -> np.ndarray:
    """Share (0..1) of the optimised orbit's waypoints at which at least one UAV sees each sample.

    Parameters
    ----------
    world : World
        The World the plan was made in.
    doc : dict
        ``plan.json`` (orbit, phases, ``n_theta``, sensor, coverage policy).
    samples_xyz, sample_weights : ndarray (N, 3), (N,)
        The plan's target samples.

    Returns
    -------
    ndarray (N,)
        ``mean_k (1 - prod_i B[k, i, j])`` with ``B`` the not-seen indicator
        (its probability with foliage) of UAV ``i`` at waypoint ``k``.
    """
    orbit = MapOrbit.from_plan(doc, world)
    waypoints = orbit.orbit.waypoints(orbit.n_theta)  # (K, n, 3)
    samples = TargetSamples(
        np.asarray(samples_xyz, float), np.asarray(sample_weights, float), "plan"
    )
    los = ExactLos(world, samples, orbit.sensor, orbit.unknown)
    k, n = waypoints.shape[:2]
    blocked = np.asarray(los.evaluate(waypoints.reshape(-1, 3)).blocked, float).reshape(k, n, -1)
    return np.asarray((1.0 - blocked.prod(axis=1)).mean(axis=0))


def samples_layer(world: World, samples_xyz: np.ndarray, shares: np.ndarray) -> list[list[float]]:
    """``[[lon, lat, share], ...]`` of the samples (the page colours them by share)."""
    lon, lat = world.to_lonlat(samples_xyz[:, 0], samples_xyz[:, 1])
    return np.column_stack(
        [np.round(lon, DECIMALS), np.round(lat, DECIMALS), np.round(shares, 3)]
    ).tolist()


def plan_map(world: World, doc: dict) -> dict:
    """The plan's visibility map over the square of the orbit's radius around the target.

    A plan of several targets: every group's orbit flown together (a cell is seen
    when any UAV sees it, :meth:`geotrack.maps.steps.MapSteps.of_orbits`), over
    the squares of all of them.

    Returns
    -------
    dict
        The image (:func:`geotrack.report.images.overlay`), ``legend``
        (``label``, ``min``, ``max``, ``colours``), ``resolution_m`` and ``mean``.
    """
    docs = plan_documents(doc) if is_fleet_document(doc) else [doc]
    orbits = [MapOrbit.from_plan(one, world) for one in docs]
    boxes = np.array([orbit.extent(world) for orbit in orbits])
    xmin, ymin = boxes[:, :2].min(axis=0)
    xmax, ymax = boxes[:, 2:].max(axis=0)
    extent = (float(xmin), float(ymin), float(xmax), float(ymax))
    side = max(extent[2] - extent[0], extent[3] - extent[1])
    resolution = max(1.0, float(np.ceil(side / MAP_CELLS)))
    steps = MapSteps.of_orbits(orbits)
    values, transform = visibility_map(world, steps, MapGrid(extent, resolution), method="rays")
    return visibility_overlay(world, values, transform, "fraction", resolution)


def visibility_overlay(
    world: World, values: np.ndarray, transform: object, mode: str, resolution_m: float
) -> dict:
    """A visibility map as the page's raster layer with its legend.

    Parameters
    ----------
    world : World
        Gives the lon/lat of the corners.
    values : ndarray (rows, cols)
        Cell values (NaN nodata): the fraction of the steps seen, or the mean count of UAVs.
    transform : Affine
        Pixel -> World CRS transform.
    mode : {"fraction", "count"}
        What the values are.
    resolution_m : float
        Cell size (m).
    """
    finite = values[np.isfinite(values)]
    vmax = 1.0 if mode == "fraction" else max(1.0, float(finite.max()) if finite.size else 1.0)
    label = (
        "share of the steps a target here is seen"
        if mode == "fraction"
        else "mean number of UAVs seeing a target here"
    )
    return {
        **overlay(world, colourise(values, vmax), transform),  # type: ignore[arg-type]
        "legend": {"label": label, "min": 0.0, "max": vmax, "colours": legend_colours()},
        "resolution_m": resolution_m,
        "mean": float(finite.mean()) if finite.size else None,
    }
