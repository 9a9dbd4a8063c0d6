"""Figures of a simulation: the tracks, the visibility timeline, an animation."""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import shapely

from geotrack.closedloop.metrics import Simulation
from geotrack.outputs.atomic import atomic_path

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from geotrack.world import World

COLOURS = {
    "centred": "0.45",
    "paper": "#2166ac",
    "global": "#d6604d",
    "visibility-volume": "#762a83",
    "horizon": "#1b7837",
    "oracle": "#e08214",
}


def draw_tracks(ax: Axes, sim: Simulation, world: World) -> np.ndarray:
    """Draw footprints, the target track and every strategy's UAV tracks on ``ax``.

    Parameters
    ----------
    ax : matplotlib.axes.Axes
        Where to draw.
    sim : Simulation
        The simulated missions.
    world : World
        Gives the footprints.

    Returns
    -------
    ndarray (2,)
        The origin of the axes (m, World CRS): the target's start; the axes
        are metres east and north of it.
    """
    from matplotlib.collections import PathCollection

    from geotrack.export.figures import footprint_paths

    origin = sim.track.xy[0]
    runs = list(sim.runs.values())
    every = np.concatenate([r.uav_xyz[:, :, :2].reshape(-1, 2) for r in runs] + [sim.track.xy])
    lo, hi = every.min(axis=0) - 30.0, every.max(axis=0) + 30.0
    hits = world.buildings.sindex.query(shapely.box(*lo, *hi), predicate="intersects")
    if len(hits):
        polys = np.asarray(world.buildings.geometry.values[np.sort(hits)])
        ax.add_collection(
            PathCollection(
                footprint_paths(polys, origin), facecolor="0.75", edgecolor="0.4", linewidth=0.3
            )
        )
    for r in runs:
        for i in range(r.uav_xyz.shape[1]):
            ax.plot(
                *(r.uav_xyz[:, i, :2] - origin).T,
                lw=0.5,
                alpha=0.7,
                color=COLOURS[r.strategy],
                label=r.strategy if i == 0 else None,
            )
    ax.plot(*(runs[0].target_xyz[:, :2] - origin).T, color="k", lw=1.2, label="target")
    ax.set_xlim(lo[0] - origin[0], hi[0] - origin[0])
    ax.set_ylim(lo[1] - origin[1], hi[1] - origin[1])
    ax.set_aspect("equal")
    ax.set_xlabel("east of the target's start (m)")
    ax.set_ylabel("north (m)")
    ax.legend(loc="upper right", fontsize=8)
    return origin


def plot_comparison(sim: Simulation, world: World) -> Figure:
    """Figure comparing the strategies: map of the tracks, visibility timeline, fractions.

    Left: :func:`draw_tracks`. Right, top: when the target was seen (by at
    least one UAV) over time, one row per strategy. Right, bottom: percentage
    of the time seen and the longest loss (s) per strategy.

    Parameters
    ----------
    sim, world :
        As :func:`draw_tracks`.

    Returns
    -------
    matplotlib.figure.Figure
    """
    from matplotlib.figure import Figure

    fig = Figure(figsize=(13, 6), layout="constrained")
    grid = fig.add_gridspec(1, 2, width_ratios=[1.1, 1])
    left, right = grid[0, 0], grid[0, 1]
    draw_tracks(fig.add_subplot(left), sim, world)
    rows = right.subgridspec(2, 1)
    ax_time, ax_bar = fig.add_subplot(rows[0]), fig.add_subplot(rows[1])
    runs = list(sim.runs.values())
    for j, r in enumerate(runs):
        for where, colour in ((r.seen_any, "#1a9850"), (~r.seen_any, "#d73027")):
            ax_time.fill_between(
                r.times_s, j - 0.4, j + 0.4, where=where, step="mid", color=colour, linewidth=0
            )
    ax_time.set_yticks(range(len(runs)), [r.strategy for r in runs])
    ax_time.set_xlabel("time (s)")
    ax_time.set_title("target in sight (green) / lost (red)", fontsize=9)
    m = sim.metrics()["strategies"]
    pct = [100 * m[s]["fraction_seen"] for s in m]
    ax_bar.bar(list(m), pct, color=[COLOURS[s] for s in m])
    for x, (s, p) in enumerate(zip(m, pct, strict=True)):
        label = f"{p:.1f} %\nlongest loss {m[s]['longest_loss_s']:.1f} s"
        ax_bar.text(x, p, label, ha="center", va="bottom", fontsize=8)
    ax_bar.set_ylim(0, 115)
    ax_bar.set_ylabel("time seen by >= 1 UAV (%)")
    return fig


def save_animation(
    sim: Simulation,
    world: World,
    path: str | os.PathLike,
    *,
    fps: int = 10,
    max_frames: int = 200,
    progress: Callable[[int, int], object] | None = None,
) -> Path:
    """Write an animated GIF (matplotlib PillowWriter) of the UAVs and the target.

    Parameters
    ----------
    sim : Simulation
        The simulated missions.
    world : World
        The map (footprints in the background).
    path : path-like
        GIF file, written atomically.
    fps : int
        Frames per second of the GIF.
    max_frames : int
        At most this many frames, evenly spaced over the mission.
    progress : callable, optional
        Called as ``progress(frame_index, n_frames)`` after each frame is drawn.

    Returns
    -------
    Path
        ``path``.
    """
    from matplotlib.animation import FuncAnimation, PillowWriter
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6, 6), dpi=80, layout="constrained")
    ax = fig.subplots()
    origin = draw_tracks(ax, sim, world)
    runs = list(sim.runs.values())
    m = len(runs[0].times_s)
    frames = np.unique(np.linspace(0, m - 1, min(max_frames, m)).astype(int))
    dots = [ax.plot([], [], "o", ms=5, color=COLOURS[r.strategy])[0] for r in runs]
    (star,) = ax.plot([], [], "k*", ms=10)

    def draw(f: int) -> list:
        for dot, r in zip(dots, runs, strict=True):
            dot.set_data(*(r.uav_xyz[f, :, :2] - origin).T)
        star.set_data(*(runs[0].target_xyz[f : f + 1, :2] - origin).T)
        ax.set_title(f"t = {runs[0].times_s[f]:.0f} s", fontsize=9)
        return [*dots, star]

    with atomic_path(path) as tmp:
        FuncAnimation(fig, draw, frames=frames).save(
            tmp, writer=PillowWriter(fps=fps), progress_callback=progress
        )
    return Path(path)
