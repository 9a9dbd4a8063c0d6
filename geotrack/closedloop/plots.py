"""Figures of a simulation: the tracks, the visibility timeline, an animation."""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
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
    "pursuit": "#01665e",
    "oracle": "#e08214",
    "oracle-path": "#b35806",
}


def draw_tracks(
    ax: Axes, sim: Simulation, world: World, strategies: Sequence[str] | None = None
) -> np.ndarray:
    """Draw footprints, the target track and the strategies' UAV tracks on ``ax``.

    The extent is that of every strategy's tracks, so that panels of single
    strategies share it.

    Parameters
    ----------
    ax : matplotlib.axes.Axes
        Where to draw.
    sim : Simulation
        The simulated missions.
    world : World
        Gives the footprints.
    strategies : sequence of str, optional
        The strategies whose UAVs are drawn (default: all).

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
        if strategies is not None and r.strategy not in strategies:
            continue
        for i in range(r.uav_xyz.shape[1]):
            ax.plot(
                *(r.uav_xyz[:, i, :2] - origin).T,
                lw=0.5 if strategies is None else 0.9,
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
    """Figure comparing the strategies: their tracks, visibility timeline, fractions.

    Top: one map per strategy (:func:`draw_tracks`, the same extent for all),
    so that no strategy's orbits hide another's. Bottom left: when the target
    was seen (by at least one UAV) over time, one row per strategy, each time
    step a cell from midway to the previous step to midway to the next (the
    cells tile the row: no gap at a switch between seen and lost). Bottom
    right: percentage of the time seen and the longest loss (s) per strategy.
    The title states the sensor, the seed and the mission's length.

    Parameters
    ----------
    sim, world :
        As :func:`draw_tracks`.

    Returns
    -------
    matplotlib.figure.Figure
    """
    from matplotlib.colors import ListedColormap
    from matplotlib.figure import Figure

    runs = list(sim.runs.values())
    fig = Figure(figsize=(max(13.0, 3.6 * len(runs)), 9.5), layout="constrained")
    grid = fig.add_gridspec(2, 1, height_ratios=[1.25, 1])
    maps = grid[0].subgridspec(1, len(runs))
    for k, r in enumerate(runs):
        ax = fig.add_subplot(maps[k])
        draw_tracks(ax, sim, world, strategies=[r.strategy])
        ax.set_title(r.strategy, fontsize=10, color=COLOURS[r.strategy])
        if k:
            ax.set_ylabel("")
    below = grid[1].subgridspec(1, 2)
    ax_time, ax_bar = fig.add_subplot(below[0]), fig.add_subplot(below[1])
    lost_seen = ListedColormap(["#d73027", "#1a9850"])
    for j, r in enumerate(runs):
        t = np.asarray(r.times_s, float)
        mid = (t[1:] + t[:-1]) / 2.0
        edges = np.concatenate([[t[0] - (mid[0] - t[0] if len(mid) else 0.5)], mid,
                                [t[-1] + (t[-1] - mid[-1] if len(mid) else 0.5)]])  # fmt: skip
        ax_time.pcolormesh(edges, [j - 0.4, j + 0.4], r.seen_any[None, :].astype(float),
                           cmap=lost_seen, vmin=0.0, vmax=1.0, shading="flat",
                           antialiased=False, rasterized=True)  # fmt: skip
    ax_time.set_yticks(range(len(runs)), [r.strategy for r in runs])
    ax_time.set_ylim(-0.6, len(runs) - 0.4)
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
    fig.suptitle(comparison_title(sim), fontsize=10)
    return fig


def comparison_title(sim: Simulation) -> str:
    """What ``comparison.png`` is of: UAVs, sensor, seed, length and time step.

    Examples
    --------
    >>> from types import SimpleNamespace as NS
    >>> from geotrack.config import PlanConfig
    >>> sim = NS(plan_config=PlanConfig(n_uavs=2, seed=3), track=NS(duration_s=120.0),
    ...          sim_config=NS(dt_s=0.5))
    >>> comparison_title(sim)  # doctest: +ELLIPSIS
    '2 UAV(s), sensor: ..., seed 3; a 120 s mission, a step of 0.5 s'
    """
    cfg = sim.plan_config
    return (
        f"{cfg.n_uavs} UAV(s), sensor: {cfg.sensor.describe()}, seed {cfg.seed}; "
        f"a {sim.track.duration_s:g} s mission, a step of {sim.sim_config.dt_s:g} s"
    )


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
