"""The PNG preview of a visibility map: the map, and what makes it readable at a glance.

With :class:`PreviewMarks` the preview shares ``plan.png``'s frame (metres
east and north of the target), marks the target, the orbit, its centre and
the UAVs, shades the relief of a DEM under the map (a hillshade, so that dead
ground behind a slope reads as such) and can draw a local basemap under
everything. Without marks it is the plain map in the CRS's metres.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Literal, TypedDict

import numpy as np
from affine import Affine
from numpy.typing import ArrayLike
from rasterio.transform import array_bounds

from geotrack.io.basemap import Basemap, hillshade
from geotrack.outputs.atomic import atomic_path

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure
    from typing_extensions import Unpack

Mode = Literal["fraction", "count"]
#: Colour-bar label of each mode.
MODE_LABELS: dict[str, str] = {
    "fraction": "fraction of orbit waypoints with line of sight",
    "count": "mean number of UAVs with line of sight",
}
#: Opacity of the visibility colours over a hillshade or a basemap.
OVERLAY_ALPHA = 0.72


@dataclass(frozen=True)
class PreviewMarks:
    """What the preview marks and draws under the map (m, World CRS).

    Attributes
    ----------
    target_xy : ndarray (2,)
        The target (the origin of the preview's axes).
    uav_xy : ndarray (n_uavs, 2)
        Where the UAVs are drawn: UAV 0 at the east point of the orbit, the
        others at their phases.
    ground : ndarray (rows, cols) or None
        Ground height (m) at the map's cells, for the hillshade; None without a DEM.
    basemap : Basemap or None
        A local background image (:func:`geotrack.io.basemap.read_basemap`).
    outline_xy : ndarray (V, 2) or None
        A loiter shape's outline (m), drawn as the orbit is (a circle is drawn from
        its centre and radius instead).
    target_track_xy : ndarray (T, 2) or (T, K, 2) or None
        A flown mission's target track, or each of its K targets' (m);
        ``target_xy`` is then the (first) target's start.
    uav_tracks_xy : ndarray (n_steps, n_uavs, 2) or None
        A flown mission's UAV tracks (m); ``uav_xy`` are then their starts.
    """

    target_xy: np.ndarray
    uav_xy: np.ndarray
    ground: np.ndarray | None = None
    basemap: Basemap | None = None
    outline_xy: np.ndarray | None = None
    target_track_xy: np.ndarray | None = None
    uav_tracks_xy: np.ndarray | None = None


def _draw_underlay(
    ax: Axes,
    marks: PreviewMarks,
    extent: tuple[float, float, float, float],
    cell_m: float,
    origin: np.ndarray,
) -> None:
    """The basemap and the hillshade, shifted by ``-origin``, under the map."""
    ox, oy = (float(v) for v in origin)
    if marks.basemap is not None:
        bx0, bx1, by0, by1 = marks.basemap.extent
        ax.imshow(
            marks.basemap.rgba, extent=(bx0 - ox, bx1 - ox, by0 - oy, by1 - oy), zorder=0,
            interpolation="bilinear",
        )  # fmt: skip
    if marks.ground is not None:
        shade = np.ma.masked_invalid(hillshade(marks.ground, cell_m))
        ax.imshow(
            shade, extent=extent, cmap="gray", vmin=0.0, vmax=1.0, zorder=0.5,
            alpha=0.55 if marks.basemap is not None else 1.0, interpolation="bilinear",
        )  # fmt: skip


class PreviewOptions(TypedDict, total=False):
    """The keywords of :func:`visibility_figure` (``mode``, ``vmax``, ``orbit``, ``marks``; each
    said there), which :func:`write_visibility_png` passes on."""

    mode: Mode
    vmax: float | None
    orbit: tuple[ArrayLike, float] | None
    marks: PreviewMarks | None


def visibility_figure(
    values: np.ndarray,
    transform: Affine,
    *,
    mode: Mode = "fraction",
    vmax: float | None = None,
    orbit: tuple[ArrayLike, float] | None = None,
    marks: PreviewMarks | None = None,
) -> Figure:
    """The preview of a visibility map: the map with a colour bar, marks and underlay.

    Parameters
    ----------
    values : ndarray (rows, cols)
        Cell values; NaN (buildings, no ground) is drawn grey.
    transform : Affine
        Pixel → CRS transform.
    mode : {"fraction", "count"}
        Colour bar label; its range is 0..1 for ``"fraction"``.
    vmax : float or None
        Top of the colour scale; default 1 for ``"fraction"``, the largest
        value (at least 1) for ``"count"``.
    orbit : ((x, y), radius_m) or None
        Orbit centre and radius (m, CRS), drawn as a dashed red circle.
    marks : PreviewMarks, optional
        Target, UAVs, hillshade and basemap (a flown mission's tracks): the axes
        are then metres east and north of the target (its start), as in ``plan.png``.

    Returns
    -------
    matplotlib Figure
        The figure (Agg canvas).
    """
    from matplotlib import colormaps  # imported here: only the preview needs matplotlib
    from matplotlib.figure import Figure
    from matplotlib.patches import Circle

    xmin, ymin, xmax, ymax = array_bounds(*values.shape, transform)
    if vmax is None:
        finite = values[np.isfinite(values)]
        vmax = 1.0 if mode == "fraction" or finite.size == 0 else max(1.0, float(finite.max()))
    origin = np.zeros(2) if marks is None else np.asarray(marks.target_xy, float)
    ox, oy = (float(v) for v in origin)
    extent = (xmin - ox, xmax - ox, ymin - oy, ymax - oy)
    fig = Figure(figsize=(7.0, 6.0), dpi=120, layout="constrained")
    ax = fig.add_subplot()
    underlay = marks is not None and (marks.ground is not None or marks.basemap is not None)
    if marks is not None:
        _draw_underlay(ax, marks, extent, abs(transform.a), origin)
    cmap = colormaps["viridis"].with_extremes(bad="0.6")
    img = ax.imshow(
        values, extent=extent, cmap=cmap, vmin=0.0, vmax=vmax, interpolation="nearest",
        alpha=OVERLAY_ALPHA if underlay else 1.0, zorder=1,
    )  # fmt: skip
    fig.colorbar(img, ax=ax, label=MODE_LABELS[mode], shrink=0.85)
    if orbit is not None:
        centre, radius = orbit
        cx, cy = np.asarray(centre, dtype=float).reshape(2) - origin
        ax.add_patch(Circle((cx, cy), radius, fill=False, color="red", ls="--", label="orbit"))
        ax.plot(cx, cy, "r+", label="orbit centre")
    if marks is not None and marks.outline_xy is not None:
        line = np.asarray(marks.outline_xy, float) - origin
        ax.plot(line[:, 0], line[:, 1], color="red", ls="--", label="loop")
    flown = marks is not None and marks.target_track_xy is not None
    if marks is not None and marks.uav_tracks_xy is not None:
        paths = np.asarray(marks.uav_tracks_xy, float) - origin
        for i in range(paths.shape[1]):
            ax.plot(paths[:, i, 0], paths[:, i, 1], color="red", lw=0.7, alpha=0.8, zorder=3,
                    label="UAV tracks" if i == 0 else None)  # fmt: skip
    if marks is not None and marks.target_track_xy is not None:
        path = np.asarray(marks.target_track_xy, float).reshape(len(marks.target_track_xy), -1, 2)
        label = "target track" if path.shape[1] == 1 else "target tracks"
        for k in range(path.shape[1]):
            ax.plot(path[:, k, 0] - origin[0], path[:, k, 1] - origin[1], color="k", lw=1.2,
                    zorder=3, label=label if k == 0 else None)  # fmt: skip
    if marks is not None:
        uav = np.asarray(marks.uav_xy, float).reshape(-1, 2) - origin
        ax.scatter(
            uav[:, 0], uav[:, 1], marker="^", s=70, color="red", edgecolor="w", zorder=4,
            label="UAVs",
        )  # fmt: skip
        for k, (ux, uy) in enumerate(uav):
            ax.annotate(f"UAV {k}", (ux, uy), xytext=(5, 5), textcoords="offset points",
                        fontsize=8, color="red", zorder=5)  # fmt: skip
        ax.scatter(0, 0, marker="*", s=180, color="k", edgecolor="w", zorder=4,
                   label="target's start" if flown else "target")  # fmt: skip
        ax.set_xlabel("east of the target's start (m)" if flown else "east of target (m)")
        ax.set_ylabel("north of the target's start (m)" if flown else "north of target (m)")
        ax.legend(loc="upper right", fontsize=7, framealpha=0.8)
    else:
        ax.set_xlabel("easting (m)")
        ax.set_ylabel("northing (m)")
        ax.ticklabel_format(useOffset=False, style="plain")
    ax.set_xlim(extent[0], extent[1])
    ax.set_ylim(extent[2], extent[3])
    ax.set_aspect("equal")
    relief = " over the relief" if marks is not None and marks.ground is not None else ""
    source = "the flown mission (UAVs at their start)" if flown else "the orbit"
    ax.set_title(f"visibility from {source}{relief} (grey: building or no data)", fontsize=9)
    return fig


def write_visibility_png(
    path: str | os.PathLike,
    values: np.ndarray,
    transform: Affine,
    *,
    of: str | None = None,
    **options: Unpack[PreviewOptions],
) -> Path:
    """Write :func:`visibility_figure` as a PNG (atomic).

    Parameters
    ----------
    path : path-like
        Output ``.png``.
    values, transform, **options
        As :func:`visibility_figure` (:class:`PreviewOptions`).
    of : str, optional
        Name of the map file this is the preview of, recorded in the PNG's
        ``Source`` text (:func:`is_preview_of` reads it back).

    Returns
    -------
    Path
        ``path``.
    """
    fig = visibility_figure(values, transform, **options)
    metadata = {"Software": "geotrack"} | ({"Source": _source(of)} if of else {})
    with atomic_path(path) as tmp:
        fig.savefig(tmp, metadata=metadata)
    return Path(path)


def _source(name: str) -> str:
    return f"geotrack visibility preview of {name}"


def is_preview_of(path: str | os.PathLike, name: str) -> bool:
    """Whether the PNG at ``path`` is the preview geotrack wrote of the map file ``name``.

    Parameters
    ----------
    path : path-like
        An existing file.
    name : str
        The map's file name (``v.tif``).

    Returns
    -------
    bool
        True when its ``Source`` text says so (:func:`write_visibility_png`).
    """
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as image:
            text = getattr(image, "text", {})
    except (OSError, UnidentifiedImageError, ValueError):
        return False
    return text.get("Source") == _source(name)
