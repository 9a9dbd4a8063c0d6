"""``plan.png`` of a several-target plan: the map with each group in its colour, and the
fraction of each target's region seen, planned against the ``split`` baseline.

Like :mod:`geotrack.export.figures`, figures are plain matplotlib ``Figure``
objects (Agg canvas, no pyplot state).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import shapely
from matplotlib.collections import PathCollection
from matplotlib.figure import Figure

from geotrack.export.figures import (
    MAP_MARGIN_M,
    SEEN_CMAP,
    draw_basemap,
    footprint_paths,
    frame_map,
    map_over_panel,
    wrapped_notes,
    write_png,
)
from geotrack.export.group_colours import group_colour
from geotrack.io.basemap import read_basemap
from geotrack.orbit import circle_xyz
from geotrack.planner.fleet import seen_shares
from geotrack.planner.fleet_result import FleetPlan
from geotrack.planner.targets import target_samples

if TYPE_CHECKING:
    from matplotlib.axes import Axes

    from geotrack.world import World

COLOUR_SPLIT = "0.55"


def plot_fleet_map(
    fleet: FleetPlan, world: World, ax: Axes, *, basemap: str | os.PathLike | None = None
) -> Axes:
    """The map: buildings, each group's orbit, UAVs and centre in its colour, each target's
    region and samples (coloured by the share of its group's orbit they are seen from),
    the ``split`` baseline's orbits dashed grey; metres from the targets' mean position."""
    cfg = fleet.config
    targets = np.array([t.xy for t in fleet.targets])
    origin = targets.mean(axis=0)
    ends = [
        np.abs(g.orbit.outline(91)[:, :2] - origin).max() for g in (*fleet.groups, *fleet.split)
    ]
    reach = max([*ends, float(np.abs(targets - origin).max() + cfg.r_tgt_m)]) + MAP_MARGIN_M
    box = shapely.box(*(origin - reach), *(origin + reach))
    if basemap is not None:
        draw_basemap(ax, read_basemap(basemap, world.crs, box.bounds), origin)
    hits = world.buildings.sindex.query(box, predicate="intersects")
    if len(hits):
        near = world.buildings.iloc[np.sort(hits)]
        coll = PathCollection(
            footprint_paths(np.asarray(near.geometry.values), origin),
            array=near["height_m"].to_numpy(float), cmap="copper_r", edgecolor="0.25",
            linewidth=0.4, zorder=2,
        )  # fmt: skip
        ax.add_collection(coll)
        ax.figure.colorbar(coll, ax=ax, shrink=0.6, label="building height above ground (m)")
    for i, g in enumerate(fleet.split):
        line = g.orbit.outline(181)[:, :2] - origin
        label = "split baseline orbits" if i == 0 else None
        ax.plot(*line.T, "--", color=COLOUR_SPLIT, lw=1.0, label=label, zorder=3)
    circle = np.linspace(0.0, 2.0 * np.pi, 181)
    dots = None
    for i, g in enumerate(fleet.groups):
        colour = group_colour(i)
        ids = ", ".join(fleet.targets[t].id for t in g.targets)
        line = g.orbit.outline(181)[:, :2] - origin
        ax.plot(*line.T, "-", color=colour, lw=2.0, label=f"group {i}: {ids}", zorder=5)
        centre = g.orbit.centre_xy - origin
        ax.scatter(centre[0], centre[1], marker="P", s=60, color=colour, edgecolor="w", zorder=7)
        uavs = g.orbit.uav_positions(0.0)[:, :2] - origin
        ax.scatter(uavs[:, 0], uavs[:, 1], marker="^", s=60, color=colour, edgecolor="w", zorder=7)
        for k, (ux, uy) in enumerate(uavs):
            ax.annotate(
                f"UAV {g.uavs[k]}", (ux, uy), xytext=(5, 5), textcoords="offset points",
                fontsize=7, color=colour, zorder=8,
            )  # fmt: skip
        for t in g.targets:
            target = fleet.targets[t]
            samples = target_samples(world, target, cfg)
            share = seen_shares(world, cfg, samples, g.orbit)
            pts = samples.xyz[:, :2] - origin
            dots = ax.scatter(
                pts[:, 0], pts[:, 1], s=4, c=share, cmap=SEEN_CMAP, vmin=0.0, vmax=1.0, zorder=4
            )
            disc = circle_xyz(target.xy - origin, cfg.r_tgt_m, circle, 0.0)[0]
            ax.plot(disc[:, 0], disc[:, 1], ":", color=colour, lw=1.2, zorder=4.5)
            x, y = target.xy - origin
            ax.scatter(x, y, marker="*", s=150, color=colour, edgecolor="k", zorder=7)
            ax.annotate(
                target.id, (x, y), xytext=(6, -10), textcoords="offset points", fontsize=8,
                weight="bold", color="k", zorder=8,
            )  # fmt: skip
    if dots is not None:
        ax.figure.colorbar(dots, ax=ax, shrink=0.6, label="share of its group's orbit seen from")
    frame_map(ax, reach, "east of the targets' mean position (m)", "north (m)")
    notes = wrapped_notes(fleet.notes, fleet.warnings)
    ax.set_title(
        "\n".join(
            [
                f"{fleet.n_uavs} UAV(s), {fleet.n_targets} targets, {len(fleet.groups)} orbit(s); "
                f"objective {fleet.objective} {fleet.value:.1%} (split {fleet.split_value:.1%}); "
                f"{cfg.sensor.describe()}",
                *notes,
            ]
        ),
        fontsize=8,
    )
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.08), ncol=3, fontsize=7)
    return ax


def plot_fleet_fractions(fleet: FleetPlan, ax: Axes) -> Axes:
    """Bars: the fraction of each target's region seen, planned (its group's colour) and by
    the ``split`` baseline (grey)."""
    k = np.arange(fleet.n_targets)
    planned, split = fleet.fractions, fleet.split_fractions
    colours = [group_colour(fleet.group_of(t)) for t in range(fleet.n_targets)]
    ax.bar(k - 0.2, planned, 0.4, color=colours, label="planned")
    ax.bar(k + 0.2, split, 0.4, color=COLOUR_SPLIT, label="split baseline")
    for x, (p, s) in enumerate(zip(planned, split, strict=True)):
        ax.annotate(f"{p:.0%}", (x - 0.2, p), ha="center", va="bottom", fontsize=7)
        ax.annotate(f"{s:.0%}", (x + 0.2, s), ha="center", va="bottom", fontsize=7)
    ax.set_xticks(k, [t.id for t in fleet.targets])
    ax.set_ylim(0, 1.1)
    ax.set_xlabel("target")
    ax.set_ylabel("fraction of its region seen")
    ax.set_title(
        f"{fleet.objective} over the targets: planned {fleet.value:.1%}, "
        f"split {fleet.split_value:.1%}",
        fontsize=9,
    )
    ax.grid(alpha=0.3, axis="y")
    ax.legend(fontsize=7, loc="lower right")
    return ax


def save_fleet_png(
    fleet: FleetPlan,
    world: World,
    path: str | os.PathLike,
    dpi: int = 130,
    *,
    basemap: str | os.PathLike | None = None,
) -> Path:
    """Draw the map (:func:`plot_fleet_map`) over the fractions (:func:`plot_fleet_fractions`)
    and write the PNG to ``path`` atomically."""
    map_ax, bars_ax = map_over_panel()
    plot_fleet_map(fleet, world, map_ax, basemap=basemap)
    plot_fleet_fractions(fleet, bars_ax)
    fig = map_ax.figure
    assert isinstance(fig, Figure)
    return write_png(fig, path, dpi)
