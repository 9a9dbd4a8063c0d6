"""``plan.json``: the document of a plan — written, read, validated, versioned, re-opened.

``plan.json`` holds :meth:`geotrack.planner.result.Plan.to_dict` (the keys of
docs/architecture.md § Planner and Plan) plus ``vehicles`` (per UAV: the phase to hold, where
it enters the orbit, its altitude, its mission files), ``mission`` (home,
firmware, airspeed, warnings: :meth:`geotrack.export.missions.Missions.to_dict`),
``inputs`` (what the plan was made from), ``warnings``,
``files`` (the names of the other outputs of ``geotrack plan``) and
``format_version`` (:data:`FORMAT_VERSION`). Keys are added, never renamed; a
reader accepts every version up to its own (a document without
``format_version`` is version 1).

A plan for several targets (:mod:`geotrack.export.fleet_outputs`) is another
document of the same version, told apart by its ``targets`` and ``groups``
(:func:`is_fleet_document`); each group holds a single-target document
(:func:`plan_documents`). The single-target form is unchanged.

``inputs`` (:class:`geotrack.export.plan_inputs.PlanInputs`) makes a plan
reproducible from its file alone.

The names of the plan's output files live here too, since ``plan.json``
lists them.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from pyproj import Transformer

from geotrack.crs import parse_crs
from geotrack.errors import InputError
from geotrack.orbit import Orbit
from geotrack.outputs.atomic import write_json
from geotrack.planner.result import Plan
from geotrack.planner.shapes import Loop, loop_from_plan_document, plan_shape_kind
from geotrack.sensor import Sensor

if TYPE_CHECKING:
    from geotrack.export.missions import Missions
    from geotrack.export.plan_inputs import PlanInputs
    from geotrack.world import World

#: Version of the plan.json layout this code writes (and the newest it reads). 2: ``shape``,
#: the loiter path (its kind and parameters; a circle keeps ``centre`` / ``radius_m``, and a
#: document without ``shape``, version 1, is a circle).
FORMAT_VERSION = 2
PLAN_JSON = "plan.json"
ORBITS_GEOJSON = "orbits.geojson"
PLAN_PNG = "plan.png"
PLAN_KML = "plan.kml"
#: Largest difference (m) between a plan's ground at its target and a World's.
GROUND_TOLERANCE_M = 1.0

#: plan.json keys every reader needs.
REQUIRED_KEYS = (
    "crs",
    "target",
    "centre",
    "radius_m",
    "altitude_m",
    "phases_deg",
    "n_theta",
    "r_tgt_m",
    "target_height_m",
)


def mission_file_name(vehicle: int) -> str:
    """File name of UAV ``vehicle``'s QGroundControl mission.

    ``mission-uavK.plan`` for every UAV ``K`` (``mission-uav0.plan`` first), named like
    its ``.waypoints`` file (:func:`waypoints_file_name`).
    """
    return f"mission-uav{vehicle}.plan"


def waypoints_file_name(vehicle: int) -> str:
    """File name of UAV ``vehicle``'s mission in the plain-text waypoint format.

    ``mission-uavK.waypoints`` for every UAV ``K`` (``mission-uav0.waypoints`` first).
    """
    return f"mission-uav{vehicle}.waypoints"


def files_record(n_uavs: int) -> dict[str, str | list[str]]:
    """``plan.json``'s ``files``: the names of a plan's output set, with ``n_uavs`` UAVs' missions.

    Examples
    --------
    >>> files_record(2)["missions"]
    ['mission-uav0.plan', 'mission-uav1.plan']
    """
    return {
        "plan_json": PLAN_JSON,
        "orbits_geojson": ORBITS_GEOJSON,
        "missions": [mission_file_name(k) for k in range(n_uavs)],
        "waypoints": [waypoints_file_name(k) for k in range(n_uavs)],
        "plot": PLAN_PNG,
        "kml": PLAN_KML,
    }


def plan_document(
    plan: Plan, *, missions: Missions | None = None, inputs: PlanInputs | None = None
) -> dict:
    """The ``plan.json`` document: :meth:`Plan.to_dict` plus orders, missions, inputs, file names.

    Parameters
    ----------
    plan : Plan
        The plan to describe.
    missions : Missions, optional
        Its missions (:func:`geotrack.export.missions.plan_missions`): adds ``mission``,
        each vehicle's ``entry`` and ``altitude_m``, and their warnings to ``warnings``.
    inputs : PlanInputs, optional
        What it was made from: adds ``inputs`` (:meth:`PlanInputs.document`).

    Returns
    -------
    dict
        ``plan.to_dict()`` with added keys: ``vehicles``, one entry per UAV
        with ``uav``, ``phase_deg`` (the angle, in degrees counter-clockwise
        from east and from UAV 0, that the UAV must hold on the orbit),
        ``start`` (``{x, y}`` in metres in the World CRS: where the UAV enters
        the orbit when UAV 0 enters at its east point), ``mission`` (its
        QGroundControl file) and ``waypoints`` (its ``.waypoints`` file), with
        missions also ``entry`` (``{lon, lat, x, y}``) and ``altitude_m``;
        ``warnings`` (a list of strings); ``files``, the names of the output
        files (``plan_json``, ``orbits_geojson``, ``missions``, ``waypoints``,
        ``plot``, ``kml``); and ``format_version``.
    """
    doc = plan.to_dict()
    start = plan.loop.uav_positions(0.0)
    doc["vehicles"] = [
        {
            "uav": k,
            "phase_deg": float(np.degrees(plan.phases_rad[k])),
            "start": {"x": float(start[k, 0]), "y": float(start[k, 1])},
            "mission": mission_file_name(k),
            "waypoints": waypoints_file_name(k),
            **(missions.vehicle_fields(k) if missions is not None else {}),
        }
        for k in range(plan.n_uavs)
    ]
    warnings = list(doc.get("warnings", []))
    if missions is not None:
        doc["mission"] = missions.to_dict()
        warnings += list(missions.warnings)
    doc["warnings"] = warnings
    if inputs is not None:
        doc["inputs"] = inputs.document(plan, missions)
    doc["files"] = files_record(plan.n_uavs)
    doc["format_version"] = FORMAT_VERSION
    return doc


def write_plan_json(
    plan: Plan,
    path: str | os.PathLike,
    *,
    missions: Missions | None = None,
    inputs: PlanInputs | None = None,
) -> Path:
    """Write :func:`plan_document` to ``path`` atomically.

    Parameters
    ----------
    plan : Plan
        The plan to write.
    path : path-like
        Destination file (normally ``plan.json``).
    missions, inputs : optional
        As :func:`plan_document`.

    Returns
    -------
    Path
        ``path``.
    """
    return write_json(path, plan_document(plan, missions=missions, inputs=inputs))


def plan_target(doc: dict, name: str = "plan") -> tuple[float, float]:
    """The target ``(x, y)`` of a plan document (m, in its ``crs``).

    Raises
    ------
    InputError
        Missing, not numbers, or not finite.
    """
    try:
        xy = float(doc["target"]["x"]), float(doc["target"]["y"])
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(f"{name}: the target is not a pair of numbers ({exc})") from None
    if not all(map(math.isfinite, xy)):
        raise InputError(f"{name}: target.x and target.y must be finite numbers, got {xy}")
    return xy


def read_plan_json(path: str | os.PathLike) -> dict:
    """Read and check a ``plan.json`` written by ``geotrack plan``.

    Parameters
    ----------
    path : path-like
        The file.

    Returns
    -------
    dict
        The document (:func:`check_plan_document`).

    Raises
    ------
    InputError
        When the file is missing, is not JSON, or is not a plan this version
        reads.
    """
    return check_plan_document(_read_json(path), str(path))


def _read_json(path: str | os.PathLike) -> object:
    """The parsed JSON of a plan file; InputError when missing or not JSON."""
    p = Path(path)
    if not p.is_file():
        raise InputError(f"{p}: plan file not found")
    try:
        return json.loads(p.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(f"{p}: not a JSON plan ({exc})") from None


def is_fleet_document(doc: object) -> bool:
    """Whether a parsed ``plan.json`` is of several targets: it has ``targets`` and ``groups``
    (:func:`geotrack.export.fleet_outputs.fleet_document`); the single-target form has neither."""
    return isinstance(doc, dict) and isinstance(doc.get("groups"), list) and "targets" in doc


def plan_documents(doc: object, name: str = "plan", target: str | None = None) -> list[dict]:
    """The single-target plan documents of a plan: itself, or each group's of a
    several-target plan (``groups[i].plan``, with the plan's ``inputs``).

    Parameters
    ----------
    doc : object
        A parsed ``plan.json``.
    name : str
        Its name, for the messages.
    target : str, optional
        A target id of a several-target plan: only the document of the group
        watching it.

    Raises
    ------
    InputError
        A document this version does not read (:func:`check_plan_document`),
        a group without a readable plan, or ``target`` given for a
        single-target plan or not among the plan's targets.
    """
    if not is_fleet_document(doc):
        if target is not None:
            raise InputError(f"{name}: a plan for one target has no target {target!r} to choose")
        return [check_plan_document(doc, name)]
    assert isinstance(doc, dict)
    _check_version(doc, name)
    out = []
    for i, group in enumerate(doc["groups"]):
        where = f"{name} (group {i})"
        if not isinstance(group, dict):
            raise InputError(f"{where}: a group must be a JSON object")
        one = check_plan_document(group.get("plan"), where)
        if target is None or target in group.get("targets", ()):
            out.append({**one, "inputs": doc["inputs"]} if "inputs" in doc else one)
    if not out:
        ids = ", ".join(repr(str(t.get("id"))) for t in doc["targets"] if isinstance(t, dict))
        raise InputError(f"{name}: no target {target!r} in the plan (its targets: {ids})")
    return out


def read_fleet_json(path: str | os.PathLike) -> dict | None:
    """The several-target ``plan.json`` at ``path`` (every group's plan checked), or None
    when the file is a single-target plan (read it with :func:`read_plan_json`).

    Raises
    ------
    InputError
        Missing, not JSON, or a several-target plan this version does not read.
    """
    doc = _read_json(path)
    if not is_fleet_document(doc):
        return None
    plan_documents(doc, str(path))
    assert isinstance(doc, dict)
    return doc


def read_plan_documents(path: str | os.PathLike, target: str | None = None) -> list[dict]:
    """:func:`plan_documents` of a ``plan.json`` file (one, or one per group; with
    ``target``, the group watching it)."""
    return plan_documents(_read_json(path), str(path), target)


def check_plan_document(doc: object, name: str = "plan") -> dict:
    """``doc`` itself when it is a plan this version reads, else :class:`InputError`.

    Parameters
    ----------
    doc : object
        A parsed ``plan.json``.
    name : str
        Name of the source, for the error message.

    Returns
    -------
    dict
        ``doc``: a JSON object with every key of :data:`REQUIRED_KEYS` and a
        ``format_version`` (default 1) of at most :data:`FORMAT_VERSION`.
    """
    if not isinstance(doc, dict):
        raise InputError(f"{name}: a plan must be a JSON object, got {type(doc).__name__}")
    if is_fleet_document(doc):
        raise InputError(
            f"{name}: a plan for {len(doc['targets'])} targets (one orbit per group of its "
            "groups[]); this reads a single-target plan"
        )
    missing = [k for k in REQUIRED_KEYS if k not in doc]
    if missing:
        raise InputError(f"{name}: not a geotrack plan, missing key(s) {', '.join(missing)}")
    _check_version(doc, name)
    return doc


def _check_version(doc: dict, name: str) -> None:
    """InputError unless ``doc``'s ``format_version`` (default 1) is one this version reads."""
    version = doc.get("format_version", 1)
    if not isinstance(version, int) or version > FORMAT_VERSION:
        raise InputError(
            f"{name}: plan format version {version!r} is newer than this geotrack's "
            f"({FORMAT_VERSION}); update geotrack"
        )


def plan_sensor(doc: dict) -> Sensor:
    """The sensor a plan was made with (``plan.json`` ``sensor``).

    A plan written before the sensor model had only ``config.max_range_m``
    (and elevations 0-90°).

    Parameters
    ----------
    doc : dict
        A checked plan document (:func:`check_plan_document`).

    Returns
    -------
    Sensor

    Raises
    ------
    InputError
        Limits that are not valid (:class:`~geotrack.sensor.Sensor`).
    TypeError, ValueError, AttributeError
        Values that are not numbers, or unknown fields.
    """
    given = doc.get("sensor") or {"max_range_m": (doc.get("config") or {}).get("max_range_m")}
    unknown = set(given) - {"max_range_m", "min_elevation_deg", "max_elevation_deg"}
    if unknown:
        raise ValueError(f"unknown sensor field(s) {', '.join(sorted(unknown))}")
    rng, default = given.get("max_range_m"), Sensor()
    return Sensor(
        max_range_m=None if rng is None else float(rng),
        min_elevation_deg=float(given.get("min_elevation_deg", default.min_elevation_deg)),
        max_elevation_deg=float(given.get("max_elevation_deg", default.max_elevation_deg)),
    )


def orbit_in_world(doc: dict, world: World, name: str = "plan") -> tuple[Orbit, np.ndarray]:
    """A plan's orbit and target in a World's CRS, checked against the World's ground.

    Parameters
    ----------
    doc : dict
        A checked plan document (:func:`check_plan_document`).
    world : World
        Gives the CRS, and the ground at the target, which must be the plan's
        when the plan was flown at a height above the ground.
    name : str
        The plan's source, for messages.

    Returns
    -------
    orbit : Orbit
        Centre reprojected into ``world.crs`` (m); radius, altitude (AMSL)
        and phases as planned.
    target_xy : ndarray (2,)
        The plan's target (m, ``world.crs``).

    Raises
    ------
    InputError
        Malformed values, or a plan flown at a height above the ground
        (``config.altitude_ref == "agl"``) whose ground at the target differs
        by more than :data:`GROUND_TOLERANCE_M` from this World's: the orbit
        would be placed over other terrain (typically the plan's DEM was left
        out).
    """
    orbit = Orbit.from_plan_document(doc, name)
    to_world = Transformer.from_crs(
        parse_crs(doc["crs"], f"{name}: crs"), world.crs, always_xy=True
    )
    try:
        config = doc.get("config") or {}
        target = (float(doc["target"]["x"]), float(doc["target"]["y"]))
        # an AGL plan tells the ground height at its target: the initial orbit's
        # altitude AMSL (the configured one) - altitude AGL
        agl = config.get("altitude_m") if config.get("altitude_ref") == "agl" else None
        initial = float((doc.get("initial_orbit") or {}).get("altitude_m", orbit.altitude_m))
        planned_ground = None if agl is None else initial - float(agl)
    except (AttributeError, KeyError, TypeError, ValueError) as exc:
        raise InputError(f"{name}: orbit values are not numbers ({exc})") from None
    x, y = to_world.transform(
        np.array([orbit.centre_xy[0], target[0]]), np.array([orbit.centre_xy[1], target[1]])
    )
    if planned_ground is not None:
        here = float(world.ground_z(x[1], y[1]))
        if not abs(planned_ground - here) <= GROUND_TOLERANCE_M:
            raise InputError(
                f"{name}: the plan's ground at its target is {planned_ground:.1f} m, this "
                f"map's is {here:.1f} m; give the buildings and DEM the plan was made with"
            )
    return orbit.replace(centre_xy=np.array([x[0], y[0]])), np.array([x[1], y[1]])


def loop_in_world(doc: dict, world: World, name: str = "plan") -> tuple[Orbit | Loop, np.ndarray]:
    """A plan's loop (its orbit, or its loiter shape) and target in a World's CRS.

    :func:`orbit_in_world` for a circle; a loiter shape is placed at the centre
    it gives and turned by the angle between the two CRSs' grids there (its
    major axis keeps its direction on the ground).

    Parameters
    ----------
    doc : dict
        A checked plan document (:func:`check_plan_document`).
    world : World
        Gives the CRS and the ground (checked as :func:`orbit_in_world` does).
    name : str
        The plan's source, for messages.

    Returns
    -------
    loop : Orbit or Loop
        The plan's :class:`~geotrack.orbit.Orbit` for a circle, else its
        :class:`~geotrack.planner.shapes.Loop` (m, ``world.crs``).
    target_xy : ndarray (2,)
        The plan's target (m, ``world.crs``).

    Raises
    ------
    InputError
        As :func:`orbit_in_world`, or a malformed ``shape``.
    """
    orbit, target = orbit_in_world(doc, world, name)
    if plan_shape_kind(doc, name) == "circle":
        return orbit, target
    loop = loop_from_plan_document(doc, name)
    to_world = Transformer.from_crs(
        parse_crs(doc["crs"], f"{name}: crs"), world.crs, always_xy=True
    )
    axis = np.array([math.cos(loop.orientation_rad), math.sin(loop.orientation_rad)])
    ends = np.stack([loop.centre_xy, loop.centre_xy + loop.half_length_m * axis])
    x, y = to_world.transform(ends[:, 0], ends[:, 1])
    turned = math.atan2(y[1] - y[0], x[1] - x[0])
    return loop.replace(centre_xy=orbit.centre_xy, orientation_rad=turned), target
