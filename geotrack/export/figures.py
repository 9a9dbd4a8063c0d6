"""Figures of a plan: the map and the blocked fraction along the orbit (paper Figs. 5-6).

Figures are created as plain :class:`matplotlib.figure.Figure` objects, not
through pyplot: they render with the Agg canvas whatever the backend, so
drawing works headless, leaks no pyplot state, and a returned Figure still
displays inline in Jupyter.
"""

from __future__ import annotations

import os
import textwrap
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import shapely
from matplotlib import patheffects
from matplotlib.collections import LineCollection, PathCollection
from matplotlib.figure import Figure, SubFigure
from matplotlib.path import Path as MplPath
from matplotlib.transforms import offset_copy
from mpl_toolkits.axes_grid1.anchored_artists import AnchoredSizeBar

from geotrack.io.basemap import Basemap, read_basemap
from geotrack.io.roads import as_network
from geotrack.los.costs import ExactLos
from geotrack.los.samples import TargetSamples
from geotrack.orbit import circle_xyz
from geotrack.outputs.atomic import atomic_path
from geotrack.planner.result import Plan

if TYPE_CHECKING:
    from matplotlib.axes import Axes

    from geotrack.world import World

MAP_MARGIN_M = 40.0  # free space around the orbits on the map (m)
NOTE_WIDTH = 85  # characters per line of the plan's notes above the map
#: How far (points) below the map its legend starts: under the tick labels and the x label.
LEGEND_DROP_PT = 36
COLOUR_SEEN = "#1a9850"
SEEN_CMAP = "RdYlGn"  # red: never seen, green: seen from the whole orbit
COLOUR_INITIAL = "0.35"
COLOUR_OPTIMISED = "#2166ac"
COLOUR_ROAD = "0.72"
COLOUR_REACH = "#fdae61"


def footprint_paths(polygons: np.ndarray, offset_xy: np.ndarray) -> list[MplPath]:
    """Matplotlib paths of shapely Polygons, holes included, shifted by ``-offset_xy``.

    The polygons are oriented (exterior counter-clockwise, holes clockwise)
    so that holes stay empty under matplotlib's non-zero fill rule, their
    rings' coordinates gathered in one vectorised pass, and each polygon
    becomes one compound path.

    Parameters
    ----------
    polygons : ndarray of shapely Polygon
        Footprints (m).
    offset_xy : ndarray (2,)
        Subtracted from every vertex (m).

    Returns
    -------
    list of matplotlib.path.Path
        One path per polygon.
    """
    if len(polygons) == 0:
        return []
    rings, ring_poly = shapely.get_rings(shapely.orient_polygons(polygons), return_index=True)
    xy, vertex_ring = shapely.get_coordinates(rings, return_index=True)
    xy = xy - offset_xy
    codes = np.full(len(xy), MplPath.LINETO, dtype=MplPath.code_type)
    first = np.r_[True, vertex_ring[1:] != vertex_ring[:-1]]
    last = np.r_[vertex_ring[1:] != vertex_ring[:-1], True]
    codes[first] = MplPath.MOVETO
    codes[last] = MplPath.CLOSEPOLY
    vertex_poly = ring_poly[vertex_ring]
    cuts = np.flatnonzero(vertex_poly[1:] != vertex_poly[:-1]) + 1
    return [MplPath(v, c) for v, c in zip(np.split(xy, cuts), np.split(codes, cuts), strict=True)]


def _hidden(plan: Plan, world: World, uavs: np.ndarray) -> np.ndarray:
    """(K, N): whether (bool), or how likely (float, Beer–Lambert foliage), none of the
    UAVs at ``uavs`` (K, n_uavs, 3) sees each sample.

    The planner's exact model (:class:`~geotrack.los.costs.ExactLos`, sensor limits
    and the coverage policy included; foliage draws independent between UAVs,
    as in the joint cost), one batched ray cast for all K x n_uavs positions.
    """
    samples = TargetSamples(plan.samples_xyz, plan.sample_weights, "plan")
    cfg = plan.config
    ev = ExactLos(world, samples, cfg.sensor, cfg.unknown).evaluate(uavs.reshape(-1, 3))
    blocked = ev.blocked.reshape(*uavs.shape[:2], -1)
    return np.asarray(blocked.all(axis=1) if blocked.dtype == bool else blocked.prod(axis=1))


def seen_share(plan: Plan, world: World) -> np.ndarray:
    """Share of the optimised orbit's waypoints at which at least one UAV sees each sample.

    Parameters
    ----------
    plan : Plan
        The plan (its samples, orbit and sensor).
    world : World
        Its World.

    Returns
    -------
    ndarray (N,)
        In [0, 1] (an expected share with Beer–Lambert foliage); its
        ``plan.sample_weights``-weighted mean is ``plan.visibility_optimised``
        (the same lines of sight and phases).
    """
    waypoints = plan.loop.waypoints(len(plan.theta))
    return 1.0 - _hidden(plan, world, waypoints).mean(axis=0)


def draw_basemap(ax: Axes, basemap: Basemap, origin: np.ndarray) -> None:
    """Draw a :class:`~geotrack.io.basemap.Basemap` under everything, shifted by ``-origin`` (m)."""
    xmin, xmax, ymin, ymax = basemap.extent
    ox, oy = (float(v) for v in origin)
    ax.imshow(
        basemap.rgba, extent=(xmin - ox, xmax - ox, ymin - oy, ymax - oy), origin="upper",
        zorder=0, interpolation="bilinear",
    )  # fmt: skip


def _draw_roads(ax: Axes, plan: Plan, box: shapely.Polygon, origin: np.ndarray) -> None:
    """The road network in ``box`` and its part within network distance r_tgt of the target."""
    network = as_network(plan.config.roads)
    ends = network.node_xy[network.edges]  # (E, 2, 2)
    xmin, ymin, xmax, ymax = box.bounds
    inside = (
        (ends[:, :, 0].max(axis=1) >= xmin)
        & (ends[:, :, 0].min(axis=1) <= xmax)
        & (ends[:, :, 1].max(axis=1) >= ymin)
        & (ends[:, :, 1].min(axis=1) <= ymax)
    )
    ax.add_collection(
        LineCollection(
            ends[inside] - origin, colors=COLOUR_ROAD, linewidths=1.6, zorder=1.5, label="roads"
        )
    )
    if plan.config.target_model == "roads":
        tx, ty = (float(v) for v in plan.target_xy)
        reach = network.segments_within(tx, ty, plan.config.r_tgt_m)
        label = f"roads within {plan.config.r_tgt_m:.0f} m (network distance)"
        ax.add_collection(
            LineCollection(
                reach - origin, colors=COLOUR_REACH, linewidths=3.0, zorder=3.5, label=label
            )
        )


def plot_map(
    plan: Plan,
    world: World,
    ax: Axes | None = None,
    *,
    basemap: str | os.PathLike | None = None,
) -> Axes:
    """Draw the plan on a map in metres relative to the target.

    Buildings shaded by height (with a colour bar), with roads the road
    network (and, for a target on roads, its part within network distance
    r_tgt: the target region), the target region's circle, target samples
    coloured by the share of the optimised orbit from which at least one UAV
    sees them (:func:`seen_share`; exact line of sight, the plan's sensor
    and coverage policy), the initial (centred) and optimised orbits, the
    UAVs at their start, the target, the centre, a scale bar and, over
    terrain, ground contours. The legend's percentage is the weighted mean of
    the shares: the plan's optimised visibility, the summary's number. The
    title gives the orbit, the sensor and the plan's notes and warnings
    (:attr:`Plan.notes`, ``plan.json`` ``warnings``), as the summary does.

    Parameters
    ----------
    plan : Plan
        The plan.
    world : World
        Its World.
    ax : matplotlib Axes, optional
        Where to draw; a new figure when ``None``.
    basemap : path-like, optional
        A local GeoTIFF drawn under everything (:func:`geotrack.io.basemap.read_basemap`).

    Returns
    -------
    matplotlib Axes
        The axes drawn on.
    """
    if ax is None:
        ax = Figure(figsize=(7, 7), layout="constrained").subplots()
    origin = np.asarray(plan.target_xy, float)
    shift = float(np.linalg.norm(plan.centre_xy - origin))
    reach = max(shift + plan.radius_m, plan.config.radius_m) + MAP_MARGIN_M  # both orbits
    box = shapely.box(*(origin - reach), *(origin + reach))
    if basemap is not None:
        draw_basemap(ax, read_basemap(basemap, world.crs, box.bounds), origin)

    if world.terrain is not None and world.ground_kind != "DSM":  # a DSM's contours trace roofs
        grid = np.linspace(-reach, reach, 121)
        gx, gy = np.meshgrid(grid, grid)
        gz = np.asarray(world.ground_z(gx.ravel() + origin[0], gy.ravel() + origin[1]))
        contours = ax.contour(gx, gy, gz.reshape(gx.shape), levels=10, colors="0.6", linewidths=0.6)
        ax.clabel(contours, fontsize=6, fmt="%.0f m")

    hits = world.buildings.sindex.query(box, predicate="intersects")
    if len(hits):
        near = world.buildings.iloc[np.sort(hits)]
        coll = PathCollection(
            footprint_paths(np.asarray(near.geometry.values), origin),
            array=near["height_m"].to_numpy(float),
            cmap="copper_r",
            edgecolor="0.25",
            linewidth=0.4,
            zorder=2,
        )
        ax.add_collection(coll)
        ax.figure.colorbar(coll, ax=ax, shrink=0.7, label="building height above ground (m)")

    if plan.config.roads is not None:
        _draw_roads(ax, plan, box, origin)

    circle = np.linspace(0.0, 2.0 * np.pi, 181)
    r_tgt = plan.config.r_tgt_m
    region = f"target region (r = {r_tgt:.0f} m)"
    disc = circle_xyz((0.0, 0.0), r_tgt, circle, 0.0)[0]
    ax.plot(disc[:, 0], disc[:, 1], ":k", lw=1.0, label=region, zorder=3)

    share = seen_share(plan, world)
    pts = plan.samples_xyz[:, :2] - origin
    dots = ax.scatter(
        pts[:, 0], pts[:, 1], s=5, c=share, cmap=SEEN_CMAP, vmin=0.0, vmax=1.0, zorder=4,
        label=f"target samples by share of the optimised orbit seen from;\n"
              f"weighted mean {share @ plan.sample_weights:.1%} = seen, optimised orbit",
    )  # fmt: skip
    ax.figure.colorbar(dots, ax=ax, shrink=0.7, label="share of the orbit seen by >= 1 UAV")

    initial = plan.initial_orbit.outline(181)[:, :2] - origin
    vertices = 181 if plan.shape is None else 721  # a loiter shape's corners drawn finely
    optimised = plan.loop.outline(vertices, start_rad=plan.phases_rad[0])[:, :2] - origin
    name = "orbit" if plan.shape is None else plan.shape.kind
    ax.plot(*initial.T, "--", color=COLOUR_INITIAL, lw=1.2, label="initial orbit", zorder=5)
    ax.plot(*optimised.T, "-", color=COLOUR_OPTIMISED, lw=2.0, label=f"optimised {name}", zorder=5)

    uavs = plan.loop.uav_positions(0.0)[:, :2] - origin
    ax.scatter(
        uavs[:, 0], uavs[:, 1], marker="^", s=70, color=COLOUR_OPTIMISED, edgecolor="w", zorder=7
    )
    centre = plan.centre_xy - origin
    for k, (ux, uy) in enumerate(uavs):
        # outside the orbit (away from its centre, where the samples are), on a white halo
        out = np.array([ux, uy]) - centre
        out = out / max(float(np.hypot(*out)), 1e-9)
        ax.annotate(
            f"UAV {k} ({np.degrees(plan.phases_rad[k]):.0f}°)",
            (ux, uy),
            xytext=tuple(9.0 * out),
            textcoords="offset points",
            ha="left" if out[0] >= 0 else "right",
            va="bottom" if out[1] >= 0 else "top",
            fontsize=8,
            color=COLOUR_OPTIMISED,
            zorder=8,
            path_effects=[patheffects.withStroke(linewidth=3, foreground="w")],
        )
    ax.scatter(0, 0, marker="*", s=160, color="k", edgecolor="w", label="target", zorder=7)
    ax.scatter(
        centre[0],
        centre[1],
        marker="P",
        s=70,
        color=COLOUR_OPTIMISED,
        label="orbit centre",
        zorder=7,
    )

    frame_map(ax, reach, "east of target (m)", "north of target (m)")
    notes = wrapped_notes(plan.notes, plan.extra.get("warnings", []))
    ax.set_title(
        "\n".join(
            [
                f"{plan.n_uavs} UAV(s), {_path_text(plan)}, {plan.altitude_m:.0f} m AMSL; "
                f"centre moved {np.linalg.norm(centre):.0f} m; {plan.config.sensor.describe()}",
                *notes,
            ]
        ),
        fontsize=8 if notes else 9,
    )
    root = ax.get_figure(root=True)
    below_xlabel = offset_copy(ax.transAxes, fig=root, y=-LEGEND_DROP_PT, units="points")
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, 0.0), bbox_transform=below_xlabel,
              ncol=3, fontsize=7, markerscale=1.5)  # fmt: skip
    return ax


def frame_map(ax: Axes, reach: float, xlabel: str, ylabel: str) -> None:
    """A square map frame of half-side ``reach`` (m) around the origin, equal axes, a scale bar."""
    bar = float(10 ** np.floor(np.log10(reach)))
    scale = AnchoredSizeBar(ax.transData, bar, f"{bar:.0f} m", "lower right", size_vertical=2)
    scale.patch.set_alpha(0.8)
    ax.add_artist(scale)
    ax.set_xlim(-reach, reach)
    ax.set_ylim(-reach, reach)
    ax.set_aspect("equal")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)


def wrapped_notes(notes: list[str], warnings: list[str]) -> list[str]:
    """Notes and warnings as title lines of at most :data:`NOTE_WIDTH` characters."""
    out = [textwrap.fill(f"note: {n}", NOTE_WIDTH) for n in notes]
    return out + [textwrap.fill(f"warning: {w}", NOTE_WIDTH) for w in warnings]


def _path_text(plan: Plan) -> str:
    """The optimised path in a few words: ``r = 150 m``, or the loiter shape."""
    return f"r = {plan.radius_m:.0f} m" if plan.shape is None else plan.shape.describe(False)


def plot_profile(plan: Plan, world: World | None = None, ax: Axes | None = None) -> Axes:
    """Blocked fraction of the target samples along the orbit, initial vs optimised.

    Plots ``plan.profile_initial`` and ``plan.profile_optimised`` (UAV 0) against
    UAV 0's orbit angle; with a World and two or more UAVs, also the fraction of
    the samples that no UAV sees (exact line of sight, ``p_tgt`` weights).

    Parameters
    ----------
    plan : Plan
        The plan.
    world : World, optional
        Needed for the several-UAV curve.
    ax
        As :func:`plot_map`, which returns the axes drawn on as this does.
    """
    if ax is None:
        ax = Figure(figsize=(7, 3), layout="constrained").subplots()
    deg = np.degrees(plan.theta)
    cost = (
        f"cost ({plan.cost_definition}) {plan.cost_eq23_initial:.0f} m"
        f" → {plan.cost_eq23_optimised:.0f} m"
    )
    ax.plot(deg, plan.profile_initial, "--", color=COLOUR_INITIAL, label="initial orbit (UAV 0)")
    ax.plot(
        deg, plan.profile_optimised, "-", color=COLOUR_OPTIMISED, label="optimised orbit (UAV 0)"
    )
    if world is not None and plan.n_uavs > 1:
        hidden = _hidden(plan, world, plan.loop.waypoints(len(plan.theta))) @ plan.sample_weights
        ax.plot(deg, hidden, "-", color=COLOUR_SEEN, label=f"optimised, none of {plan.n_uavs} UAVs")
    ax.set_xlim(0, 360)
    ax.set_xticks(np.arange(0, 361, 45))
    ax.set_ylim(0, 1)
    ax.set_xlabel(
        "orbit angle of UAV 0, counter-clockwise from east (deg)"
        if plan.shape is None
        else f"UAV 0 along the {plan.shape.kind} (deg: 360 = once round, by arc length)"
    )
    ax.set_ylabel("blocked fraction")
    ax.set_title(
        f"seen {plan.visibility_initial:.1%} → {plan.visibility_optimised:.1%}"
        f" (initial → optimised orbit); {cost}",
        fontsize=9,
    )
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper right")
    return ax


def plot_plan(
    plan: Plan,
    world: World,
    ax: tuple[Axes, Axes] | None = None,
    *,
    basemap: str | os.PathLike | None = None,
) -> Figure | SubFigure:
    """The plan figure: map above, blocked fraction along the orbit below.

    Parameters
    ----------
    plan, world, basemap
        As :func:`plot_map`.
    ax : (Axes, Axes), optional
        The map and profile axes; a new figure when ``None``.

    Returns
    -------
    matplotlib Figure (or SubFigure)
        The figure drawn on.
    """
    if ax is None:
        ax = map_over_panel()
    map_ax, profile_ax = ax
    plot_map(plan, world, map_ax, basemap=basemap)
    plot_profile(plan, world, profile_ax)
    return map_ax.figure


def save_plan_png(
    plan: Plan,
    world: World,
    path: str | os.PathLike,
    dpi: int = 130,
    *,
    basemap: str | os.PathLike | None = None,
) -> Path:
    """Draw :func:`plot_plan` and write it to ``path`` (PNG) atomically.

    Parameters
    ----------
    plan, world, basemap
        As :func:`plot_map`.
    path : path-like
        Destination file (normally ``plan.png``).
    dpi : int
        Resolution (dots per inch).

    Returns
    -------
    Path
        ``path``.
    """
    fig = plot_plan(plan, world, basemap=basemap)
    assert isinstance(fig, Figure)  # a new figure: no axes were given
    return write_png(fig, path, dpi)


def map_over_panel() -> tuple[Axes, Axes]:
    """The axes of a new plan figure (7.5 x 10 inches): the map above, over three quarters
    of the height, and one panel below (the profile, or a several-target plan's bars)."""
    fig = Figure(figsize=(7.5, 10), layout="constrained")
    map_ax, panel_ax = fig.subplots(2, 1, gridspec_kw={"height_ratios": [3, 1]})
    return map_ax, panel_ax


def write_png(fig: Figure, path: str | os.PathLike, dpi: int) -> Path:
    """Write ``fig`` to ``path`` as a PNG of ``dpi`` dots per inch, atomically; return the path."""
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=dpi, format="png")
    return Path(path)
