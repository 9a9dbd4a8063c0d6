"""What an output folder holds, for its report: its kind, its documents, the World it records.

Told apart by their files: ``plan.json`` (``geotrack plan``; with
``demo.json`` the demo), ``metrics.json`` with ``runs.parquet`` (``simulate
--runs``) or with ``tracks.geojson`` (one mission), ``summary.json`` with
``scenarios.parquet`` (``montecarlo``); a visibility map is its GeoTIFF
(``geotrack visibility`` writes a ``.tif`` and its ``.png``, no folder).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Literal

from geotrack.errors import InputError
from geotrack.experiments.demo import DEMO_JSON
from geotrack.outputs import MANIFEST

if TYPE_CHECKING:
    from geotrack.world import World

Kind = Literal["plan", "demo", "simulation", "evaluation", "visibility", "montecarlo"]
#: The report's file name in an output folder.
REPORT_HTML = "report.html"


@dataclass(frozen=True)
class OutputSet:
    """An output set to report on.

    Attributes
    ----------
    folder : Path
        The folder holding it.
    kind : str
        ``plan``, ``demo``, ``simulation``, ``evaluation``, ``visibility`` or ``montecarlo``.
    tif : Path or None
        The visibility map (``visibility`` only).
    """

    folder: Path
    kind: Kind
    tif: Path | None = None

    @property
    def report_path(self) -> Path:
        """Where the report goes: ``report.html`` in the folder; ``MAP.html`` beside ``MAP.tif``."""
        return self.tif.with_suffix(".html") if self.tif is not None else self.folder / REPORT_HTML

    def has(self, name: str) -> bool:
        """Whether the set holds the file ``name``."""
        return (self.folder / name).is_file()

    def json(self, name: str) -> dict:
        """The JSON document ``name`` of the set.

        Raises
        ------
        InputError
            Missing or not JSON.
        """
        path = self.folder / name
        try:
            doc = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise InputError(f"{path}: cannot be read as JSON ({exc})") from None
        if not isinstance(doc, dict):
            raise InputError(f"{path}: not a JSON object")
        return doc


def read_output_set(path: str | os.PathLike) -> OutputSet:
    """The output set at ``path``: a folder of ``plan``, ``simulate``, ``montecarlo``,
    ``demo``, or a visibility map's ``.tif``.

    Raises
    ------
    InputError
        Nothing there, or not an output of those commands.
    """
    p = Path(path)
    if p.is_file() and p.suffix.lower() in (".tif", ".tiff"):
        return OutputSet(p.parent, "visibility", p)
    if not p.is_dir():
        raise InputError(f"{p}: no such output folder (or visibility .tif)")
    names = {q.name for q in p.iterdir() if q.is_file()}
    kind: Kind | None = None
    if "plan.json" in names:
        kind = "demo" if DEMO_JSON in names else "plan"
    elif "metrics.json" in names and "runs.parquet" in names:
        kind = "evaluation"
    elif "metrics.json" in names and "tracks.geojson" in names:
        kind = "simulation"
    elif "summary.json" in names and "scenarios.parquet" in names:
        kind = "montecarlo"
    if kind is None:
        tifs = sorted(n for n in names if n.lower().endswith((".tif", ".tiff")))
        hint = f"; for a visibility map give the .tif ({tifs[0]})" if tifs else ""
        raise InputError(
            f"{p}: not an output folder of geotrack plan, simulate, montecarlo or demo"
            f" (no plan.json, metrics.json or summary.json){hint}"
        )
    if MANIFEST not in names:
        raise InputError(f"{p}: has no {MANIFEST}: not a folder geotrack wrote")
    return OutputSet(p, kind)


def several_targets(metrics: dict) -> bool:
    """Whether a ``metrics.json`` of ``simulate`` (one mission or ``--runs``) is after several
    targets (``--targets`` / ``--n-targets``).

    >>> several_targets({"kind": "several-targets"}), several_targets({"strategies": {}})
    (True, False)
    """
    return "several-targets" in (metrics.get("kind"), (metrics.get("evaluation") or {}).get("kind"))


def recorded_world(out: OutputSet) -> World | None:
    """The World an output set records its map of, loaded; None when it records none.

    ``plan.json`` ``inputs`` (files re-opened and checked,
    :meth:`geotrack.export.plan_inputs.PlanInputs.checked_files`) or the
    evaluation's ``metrics.json`` ``evaluation.world`` (the files as given).
    A single mission, a visibility map, a Monte-Carlo (random maps) and an
    evaluation without tracks (after several targets: nothing to draw over a
    map) record none.

    Raises
    ------
    InputError
        A recorded file is missing or has changed.
    """
    from geotrack.world import World  # deferred: Open3D is slow to import

    if out.kind in ("plan", "demo"):
        from geotrack.export.plan_inputs import PlanInputs

        doc = out.json("plan.json")
        if not isinstance(doc.get("inputs"), dict):
            return None
        name = str(out.folder / "plan.json")
        return World.from_source(PlanInputs.from_document(doc, name).world.checked(name))
    if out.kind == "evaluation":
        if not out.has("tracks.geojson"):  # a several-target evaluation: tables only
            return None
        recorded = out.json("metrics.json").get("evaluation", {}).get("world", {})
        if "generated" in recorded or not recorded:
            return None
        from geotrack.world.source import WorldSource

        name = str(out.folder / "metrics.json")
        source = WorldSource.from_document(recorded["files"], recorded["world"], name)
        return World.from_source(source.checked(name))
    return None
