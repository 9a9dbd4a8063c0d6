"""What a plan was made from, as ``plan.json`` records it under ``inputs``: :class:`PlanInputs`.

``inputs`` makes a plan reproducible from its file alone: every input file as
given and resolved, with its size and SHA-256 (:func:`input_file_record`);
the World's options; the full :class:`~geotrack.config.PlanConfig`; the
mission options; further options of the command (``options``); the geotrack
version. :meth:`PlanInputs.from_document` reads it back and
:meth:`PlanInputs.checked_files` re-opens the files, refusing one that is
missing or has changed; :meth:`PlanInputs.config`,
:meth:`PlanInputs.mission_config` and :meth:`PlanInputs.road_options`
rebuild the options.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from geotrack.config import PlanConfig
from geotrack.errors import InputError
from geotrack.limits import MAX_RADIUS_M, check_number
from geotrack.outputs import geotrack_version, sha256_file
from geotrack.planner.result import Plan

if TYPE_CHECKING:
    from geotrack.export.missions import MissionConfig, Missions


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
        from geotrack.export.missions import MissionConfig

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
        from geotrack.io.roads import ROAD_TOLERANCE_M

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
