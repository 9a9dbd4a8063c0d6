"""``report.html``: the page of an output set, one self-contained file, and writing it.

The page is ``assets/page.html`` with everything inlined: MapLibre GL JS and
its stylesheet (``assets/``, bundled from the npm registry with their
license), geotrack's script and stylesheet, and the data of
:func:`geotrack.report.data.report_data` as JSON. Its style has only inline
GeoJSON and image sources and no text layers, so the page fetches nothing
when it is opened (no tiles, fonts, glyphs or sprites).

Size budget: :data:`SIZE_BUDGET_BYTES` (10 MB) — a 1 km² city map with two
runs of tracks fits. A page over it is made again with fewer frames of the
tracks (:data:`FRAME_STEPS`); one still over it is written with a warning.
"""

from __future__ import annotations

import json
import os
import warnings
from importlib.resources import files
from pathlib import Path
from typing import TYPE_CHECKING, Any

from geotrack.errors import GeotrackWarning
from geotrack.outputs import Inputs, add_files, output_files
from geotrack.report.data import report_data
from geotrack.report.folder import REPORT_HTML, read_output_set

if TYPE_CHECKING:
    from geotrack.planner.result import Plan
    from geotrack.world import World

#: Largest page (bytes) written without a warning.
SIZE_BUDGET_BYTES = 10_000_000
#: Frames per run of the tracks, tried in turn until the page fits the budget.
FRAME_STEPS = (600, 300, 150, 60)
#: Command-line flags of a headless Chromium that draws the page offline: SwiftShader WebGL
#: (no GPU needed), no background traffic of its own (the tests and the benchmark use them).
HEADLESS_CHROMIUM_ARGS = (
    "--headless",
    "--no-sandbox",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
)
#: The bundled files of the page (``geotrack/report/assets/``).
ASSETS = ("page.html", "report.js", "report.css", "maplibre-gl.js", "maplibre-gl.css")


def asset(name: str) -> str:
    """The text of a bundled file of ``geotrack/report/assets/``."""
    return files("geotrack.report").joinpath("assets").joinpath(name).read_text(encoding="utf-8")


def _script(text: str) -> str:
    """JavaScript safe inside ``<script>``: no source-map comment, no ``</script``."""
    lines = text.rstrip().splitlines()
    if lines and lines[-1].startswith("//# sourceMappingURL="):
        lines = lines[:-1]
    return "\n".join(lines).replace("</script", "<\\/script")


def render_page(data: dict[str, Any]) -> str:
    """The HTML of a report's data (:func:`geotrack.report.data.report_data`).

    Returns
    -------
    str
        The whole page: every script, style and datum inline.
    """
    from html import escape

    payload = json.dumps(data, separators=(",", ":"), allow_nan=False)
    payload = payload.replace("<", "\\u003c").replace(">", "\\u003e").replace("&", "\\u0026")
    parts = {
        "{{TITLE}}": escape(data["title"]),
        "{{VERSION}}": escape(data["version"]),
        "{{MAPLIBRE_CSS}}": asset("maplibre-gl.css").replace("</style", "<\\/style"),
        "{{REPORT_CSS}}": asset("report.css"),
        "{{MAPLIBRE_LICENSE}}": escape(asset("LICENSE-maplibre-gl.txt")),
        "{{DATA}}": payload,
        "{{MAPLIBRE_JS}}": _script(asset("maplibre-gl.js")),
        "{{REPORT_JS}}": _script(asset("report.js")),
    }
    page = asset("page.html")
    for key, value in parts.items():
        page = page.replace(key, value)
    return page


def build_report(
    path: str | os.PathLike,
    world: World | None = None,
    *,
    plan: Plan | None = None,
    basemap: str | os.PathLike | None = None,
) -> str:
    """The report page of the output set at ``path``, within the size budget where it can be.

    Parameters
    ----------
    path : path-like
        An output folder of ``geotrack plan``, ``simulate`` (one mission or
        ``--runs``), ``montecarlo`` or ``demo``, or a visibility map's ``.tif``.
    world : World, optional
        The map of the set (see :func:`geotrack.report.data.report_data`).
    plan : Plan, optional
        The plan of a plan folder, when at hand.
    basemap : path-like, optional
        Local GeoTIFF drawn as the ground.

    Returns
    -------
    str
        The HTML.
    """
    out = read_output_set(path)
    page = ""
    for frames in FRAME_STEPS:
        data = report_data(out, world, plan=plan, basemap=basemap, max_frames=frames)
        page = render_page(data)
        if len(page.encode("utf-8")) <= SIZE_BUDGET_BYTES or not data.get("tracks"):
            break
    size = len(page.encode("utf-8"))
    if size > SIZE_BUDGET_BYTES:
        warnings.warn(
            GeotrackWarning(
                f"{out.report_path}: {size / 1e6:.1f} MB, over the report's budget of "
                f"{SIZE_BUDGET_BYTES / 1e6:.0f} MB (a large map: fewer buildings would help)"
            ),
            stacklevel=2,
        )
    return page


def write_report(
    path: str | os.PathLike,
    world: World | None = None,
    *,
    plan: Plan | None = None,
    basemap: str | os.PathLike | None = None,
    inputs: Inputs | None = None,
) -> Path:
    """Write the report of an output set into it: ``report.html`` (``MAP.html`` beside ``MAP.tif``).

    A folder's report joins its set: its ``manifest.json`` lists it
    (:func:`geotrack.outputs.add_files`; the rest of the set is kept as it
    is). A visibility map's page is written beside it like its ``.png``
    (:class:`geotrack.outputs.OutputFiles`).

    Parameters
    ----------
    path : path-like
        The output set (see :func:`build_report`).
    world, plan, basemap : optional
        As :func:`build_report`.
    inputs : mapping of parameter name to path(s), optional
        Input files the page may not replace.

    Returns
    -------
    Path
        The page written.

    Raises
    ------
    InputError
        ``path`` is not an output set of geotrack, or a recorded input is missing.
    """
    out = read_output_set(path)
    page = build_report(path, world, plan=plan, basemap=basemap)

    def write(p: Path) -> None:
        p.write_text(page, encoding="utf-8")

    if out.tif is not None:
        target = out.report_path
        with output_files([target], inputs=inputs) as written:
            written.write({target: write})
        return target
    return add_files(out.folder, {REPORT_HTML: write}, inputs=inputs)[REPORT_HTML]
