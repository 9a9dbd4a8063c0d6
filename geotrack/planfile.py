"""``plan.json``: the document of a plan — written, read, validated, versioned, re-opened.

``plan.json`` holds :meth:`geotrack.result.Plan.to_dict` (the keys of
docs/architecture.md § Planner and Plan) plus ``vehicles`` (per UAV: the phase to hold, where
it enters the orbit, its altitude, its mission files), ``mission`` (home,
firmware, airspeed, warnings: :meth:`geotrack.autopilot.Missions.to_dict`),
``inputs`` (what the plan was made from: :class:`PlanInputs`), ``warnings``,
``files`` (the names of the other outputs of ``geotrack plan``) and
``format_version`` (:data:`FORMAT_VERSION`). Keys are added, never renamed; a
reader accepts every version up to its own (a document without
``format_version`` is version 1).

``inputs`` makes a plan reproducible from its file alone: every input file as
given and resolved, with its size and SHA-256; the World's options; the
full :class:`~geotrack.config.PlanConfig`; the mission options; further
options of the command (``options``); the geotrack version.
:meth:`PlanInputs.from_document` reads it back and
:meth:`PlanInputs.checked_files` re-opens the files, refusing one that is
missing or has changed; :meth:`PlanInputs.config` and
:meth:`PlanInputs.mission_config` rebuild the options.

The names of the plan's output files live here too, since ``plan.json``
lists them.
"""

from __future__ import annotations

import dataclasses
import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from pyproj import Transformer

from geotrack.atomic import write_json
from geotrack.config import PlanConfig
from geotrack.crs import parse_crs
from geotrack.errors import InputError
from geotrack.limits import MAX_RADIUS_M, check_number
from geotrack.orbit import Orbit
from geotrack.outputs import geotrack_version, sha256_file
from geotrack.result import Plan
from geotrack.sensor import Sensor

if TYPE_CHECKING:
    from geotrack.autopilot import MissionConfig, Missions
    from geotrack.world import World

#: Version of the plan.json layout this code writes (and the newest it reads).
FORMAT_VERSION = 1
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

    ``mission.plan`` for UAV 0, ``mission-uavK.plan`` for UAV ``K >= 1``.
    """
    return "mission.plan" if vehicle == 0 else f"mission-uav{vehicle}.plan"


def waypoints_file_name(vehicle: int) -> str:
    """File name of UAV ``vehicle``'s mission in the plain-text waypoint format.

    ``mission-uavK.waypoints`` for every UAV ``K`` (``mission-uav0.waypoints`` first).
    """
    return f"mission-uav{vehicle}.waypoints"


def plan_document(
    plan: Plan, *, missions: Missions | None = None, inputs: PlanInputs | None = None
) -> dict:
    """The ``plan.json`` document: :meth:`Plan.to_dict` plus orders, missions, inputs, file names.

    Parameters
    ----------
    plan : Plan
        The plan to describe.
    missions : Missions, optional
        Its missions (:func:`geotrack.autopilot.plan_missions`): adds ``mission``,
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
    start = plan.orbit.uav_positions(0.0)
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
    doc["files"] = {
        "plan_json": PLAN_JSON,
        "orbits_geojson": ORBITS_GEOJSON,
        "missions": [mission_file_name(k) for k in range(plan.n_uavs)],
        "waypoints": [waypoints_file_name(k) for k in range(plan.n_uavs)],
        "plot": PLAN_PNG,
        "kml": PLAN_KML,
    }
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


def input_file_record(path: str | os.PathLike) -> dict:
    """What ``plan.json`` says of one input file.

    Returns
    -------
    dict
        ``given`` (the path as given), ``resolved`` (absolute, symlinks
        followed), ``size`` (bytes) and ``sha256`` (hex).
    """
    resolved = Path(path).resolve()
    return {
        "given": str(path),
        "resolved": str(resolved),
        "size": resolved.stat().st_size,
        "sha256": sha256_file(resolved),
    }


def _jsonable(value: Any) -> Any:
    """Tuples as lists, recursively (the JSON form of an option)."""
    if isinstance(value, tuple | list):
        return [_jsonable(v) for v in value]
    if isinstance(value, Mapping):
        return {k: _jsonable(v) for k, v in value.items()}
    return value


@dataclass(frozen=True)
class PlanInputs:
    """What a plan was made from: input files, the World's and the command's options.

    Attributes
    ----------
    files : dict of str to dict or list of dict
        Library parameter name (``buildings``, ``dem``, ``dsm``, ``roads``,
        ``no_fly``, ``basemap``, ``coverage``) -> :func:`input_file_record`; a list of them
        for repeatable inputs (``meshes``, ``vegetation``).
    world : dict
        Keyword arguments of :meth:`geotrack.world.World.from_files` other
        than the files (``bbox``, ``bbox_crs``, ``crs``, ``default_height``,
        ``storey_height``).
    options : dict
        Further options of the command that shaped the plan (JSON-ready).
    plan_config : dict or None
        The plan's PlanConfig (:meth:`PlanConfig.to_dict`), when read from a document.
    mission : dict or None
        The mission options (:meth:`MissionConfig.to_dict`), when read from a document.
    """

    files: dict[str, Any]
    world: dict[str, Any]
    options: dict[str, Any] = dataclasses.field(default_factory=dict)
    plan_config: dict[str, Any] | None = None
    mission: dict[str, Any] | None = None

    @classmethod
    def record(
        cls,
        files: Mapping[str, str | os.PathLike | Sequence[str | os.PathLike] | None],
        world: Mapping[str, Any],
        options: Mapping[str, Any] | None = None,
    ) -> PlanInputs:
        """Record the input files now (size, SHA-256) with the options.

        Parameters
        ----------
        files : mapping of parameter name to path, list of paths or None
            The input files; None entries and empty lists (not given) are left out.
        world : mapping
            The World's options (see :attr:`world`).
        options : mapping, optional
            Further options (see :attr:`options`).
        """
        records: dict[str, Any] = {}
        for name, value in files.items():
            if value is None:
                continue
            if isinstance(value, str | os.PathLike):
                records[name] = input_file_record(value)
            elif value:  # repeatable inputs (meshes, vegetation)
                records[name] = [input_file_record(p) for p in value]
        return cls(records, _jsonable(dict(world)), _jsonable(dict(options or {})))

    def document(self, plan: Plan, missions: Missions | None = None) -> dict:
        """The ``inputs`` key of ``plan.json``.

        Returns
        -------
        dict
            ``files``, ``world``, ``options``, ``plan_config`` (every scalar
            PlanConfig field of ``plan``), ``mission`` (the mission options,
            or None) and ``geotrack_version``.
        """
        return {
            "files": self.files,
            "world": self.world,
            "options": self.options,
            "plan_config": plan.config.to_dict(),
            "mission": None if missions is None else missions.config.to_dict(),
            "geotrack_version": geotrack_version(),
        }

    @classmethod
    def from_document(cls, doc: dict, name: str = "plan") -> PlanInputs:
        """The inputs recorded in a ``plan.json`` document.

        Raises
        ------
        InputError
            The document has no ``inputs`` (written before they were recorded)
            or they are malformed.
        """
        rec = doc.get("inputs")
        if not isinstance(rec, dict):
            raise InputError(
                f"{name}: the plan does not record its inputs (written by an older geotrack); "
                "give the map files"
            )
        files, world = rec.get("files"), rec.get("world")
        config, mission = rec.get("plan_config"), rec.get("mission")
        if not (
            isinstance(files, dict)
            and isinstance(world, dict)
            and isinstance(config, dict)
            and isinstance(mission, dict | None)
            and all(
                isinstance(f, dict) and {"given", "resolved", "size", "sha256"} <= set(f)
                for value in files.values()
                for f in (value if isinstance(value, list) else [value])
            )
        ):
            raise InputError(f"{name}: malformed 'inputs' (files, world, plan_config, mission)")
        return cls(files, world, dict(rec.get("options") or {}), config, mission)

    def world_options(self) -> dict[str, Any]:
        """:attr:`world` as keyword arguments of ``World.from_files`` (sequences as tuples)."""
        return {k: tuple(v) if isinstance(v, list) else v for k, v in self.world.items()}

    def config(self, name: str = "plan", **changes: Any) -> PlanConfig:
        """The recorded PlanConfig, without its geometry (``no_fly``, ``roads``: read the files).

        Parameters
        ----------
        name : str
            The plan's source, for messages.
        **changes
            Fields to replace (e.g. ``seed``).

        Raises
        ------
        InputError
            None recorded, or fields unknown to this version.
        """
        if self.plan_config is None:
            raise InputError(f"{name}: the plan does not record its planner options")
        try:
            return PlanConfig.from_dict(self.plan_config).replace(**changes)
        except InputError as exc:
            raise InputError(f"{name}: planner options: {exc}", params=exc.params) from None
        except ValueError as exc:
            raise InputError(f"{name}: {exc}") from None
        except TypeError as exc:
            raise InputError(f"{name}: malformed planner options ({exc})") from None

    def mission_config(self, name: str = "plan") -> MissionConfig:
        """The recorded mission options (defaults when none were recorded)."""
        from geotrack.autopilot import MissionConfig

        rec = self.mission or {}
        try:
            home = rec.get("home_lonlat")
            return MissionConfig(
                firmware=rec.get("firmware", "px4"),
                altitude_step_m=float(rec.get("altitude_step_m", 0.0)),
                home_lonlat=None if home is None else (float(home[0]), float(home[1])),
            )
        except (TypeError, ValueError, IndexError) as exc:
            raise InputError(f"{name}: malformed mission options ({exc})") from None

    def road_options(self, name: str = "plan") -> dict[str, Any]:
        """The recorded road options: ``off_road`` and ``road_tolerance_m`` (m), checked.

        Raises
        ------
        InputError
            A hand-edited ``inputs.options`` whose values are not a flag and a
            number (the message names the plan.json key).
        """
        from geotrack.roads import ROAD_TOLERANCE_M

        off_road = self.options.get("off_road", False)
        tolerance = self.options.get("road_tolerance_m", ROAD_TOLERANCE_M)
        if not isinstance(off_road, bool):
            raise InputError(
                f"{name}: inputs.options.off_road must be true or false, got {off_road!r}"
            )
        try:
            check_number("inputs.options.road_tolerance_m", tolerance, low=0.0, high=MAX_RADIUS_M)
        except InputError as exc:
            raise InputError(f"{name}: {exc}") from None
        return {"off_road": off_road, "road_tolerance_m": float(tolerance)}

    def checked_files(self, name: str = "plan") -> dict[str, Path]:
        """The recorded input files, re-opened and checked against their record.

        Each file is looked for at its resolved path, then at the path as
        given (relative to the working folder); its size and SHA-256 must be
        those recorded.

        Parameters
        ----------
        name : str
            The plan's source, for messages.

        Returns
        -------
        dict of str to Path or list of Path
            Parameter name -> the file (or files) found.

        Raises
        ------
        InputError
            Naming the file: missing, or changed since the plan was made.
        """
        found: dict[str, Any] = {}
        for param, value in self.files.items():
            if isinstance(value, list):
                found[param] = [_checked_file(rec, param, name) for rec in value]
            else:
                found[param] = _checked_file(value, param, name)
        return found


def _checked_file(rec: dict, param: str, name: str) -> Path:
    """The file of one :func:`input_file_record`, found and unchanged, else InputError."""
    candidates = [Path(rec["resolved"]), Path(rec["given"])]
    path = next((p for p in candidates if p.is_file()), None)
    if path is None:
        raise InputError(
            f"{rec['given']}: input file of {name} ({param}) not found "
            f"(also looked at {rec['resolved']})"
        )
    if path.stat().st_size != rec["size"] or sha256_file(path) != rec["sha256"]:
        raise InputError(
            f"{path}: input file of {name} ({param}) has changed since the plan "
            "was made (size or SHA-256 differs)"
        )
    return path


def plan_target(doc: dict, name: str = "plan") -> tuple[float, float]:
    """The target ``(x, y)`` of a plan document (m, in its ``crs``).

    Raises
    ------
    InputError
        Missing or not numbers.
    """
    try:
        return float(doc["target"]["x"]), float(doc["target"]["y"])
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(f"{name}: the target is not a pair of numbers ({exc})") from None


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
    p = Path(path)
    if not p.is_file():
        raise InputError(f"{p}: plan file not found")
    try:
        doc = json.loads(p.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(f"{p}: not a JSON plan ({exc})") from None
    return check_plan_document(doc, str(p))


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
    missing = [k for k in REQUIRED_KEYS if k not in doc]
    if missing:
        raise InputError(f"{name}: not a geotrack plan, missing key(s) {', '.join(missing)}")
    version = doc.get("format_version", 1)
    if not isinstance(version, int) or version > FORMAT_VERSION:
        raise InputError(
            f"{name}: plan format version {version!r} is newer than this geotrack's "
            f"({FORMAT_VERSION}); update geotrack"
        )
    return doc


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
