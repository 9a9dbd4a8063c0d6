"""What a plan was made from, as ``plan.json`` records it under ``inputs``: :class:`PlanInputs`.

``inputs`` makes a plan reproducible from its file alone: the World's record
(:class:`geotrack.world.source.WorldSource`: its files as given and resolved,
with size and SHA-256, and every other argument of ``World.from_files``),
the plan's own input files (roads, no-fly zones, basemap), the full
:class:`~geotrack.config.PlanConfig`, the mission options, further options of
the command (``options``) and the geotrack version.
:meth:`PlanInputs.from_document` reads it back, every key checked (one line
naming a hand-edited key that is wrong), :meth:`PlanInputs.checked_files`
re-opens the plan's files and :meth:`WorldSource.checked` the map's,
refusing one that is missing or has changed; :meth:`PlanInputs.config`,
:meth:`PlanInputs.mission_config` and :meth:`PlanInputs.road_options` rebuild
the options.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from geotrack.config import PlanConfig
from geotrack.errors import InputError
from geotrack.limits import MAX_RADIUS_M, check_number
from geotrack.outputs import geotrack_version
from geotrack.planner.result import Plan
from geotrack.world.source import FILE_ARGUMENTS, InputFile, WorldSource

if TYPE_CHECKING:
    from geotrack.export.missions import MissionConfig, Missions

#: The plan's own input files (beside the map's), by library parameter name.
PLAN_FILES = ("roads", "no_fly", "basemap")


def _jsonable(value: Any) -> Any:
    """Tuples as lists, recursively (the JSON form of an option)."""
    if isinstance(value, tuple | list):
        return [_jsonable(v) for v in value]
    if isinstance(value, Mapping):
        return {k: _jsonable(v) for k, v in value.items()}
    return value


@dataclass(frozen=True)
class PlanInputs:
    """What a plan was made from: the World's record, the plan's files and options.

    Attributes
    ----------
    world : WorldSource
        The map: its files and ``World.from_files`` arguments (:attr:`World.source`).
    files : dict of str to InputFile
        The plan's own input files (:data:`PLAN_FILES`) that were given.
    options : dict
        Further options of the command that shaped the plan (JSON-ready).
    plan_config : dict or None
        The plan's PlanConfig (:meth:`PlanConfig.to_dict`), when read from a document.
    mission : dict or None
        The mission options (:meth:`MissionConfig.to_dict`), when read from a document.
    """

    world: WorldSource
    files: dict[str, InputFile] = dataclasses.field(default_factory=dict)
    options: dict[str, Any] = dataclasses.field(default_factory=dict)
    plan_config: dict[str, Any] | None = None
    mission: dict[str, Any] | None = None

    @classmethod
    def record(
        cls,
        world: WorldSource,
        files: Mapping[str, str | os.PathLike | None],
        options: Mapping[str, Any] | None = None,
    ) -> PlanInputs:
        """Record the plan's input files now (size, SHA-256), with the World's record.

        Parameters
        ----------
        world : WorldSource
            The World's record (:attr:`World.source`).
        files : mapping of parameter name to path or None
            The plan's own files (:data:`PLAN_FILES`); None entries (not given) are left out.
        options : mapping, optional
            Further options (see :attr:`options`).
        """
        records = {k: InputFile.record(v) for k, v in files.items() if v is not None}
        return cls(world, records, _jsonable(dict(options or {})))

    def document(self, plan: Plan, missions: Missions | None = None) -> dict:
        """The ``inputs`` key of ``plan.json``.

        Returns
        -------
        dict
            ``files`` (the map's and the plan's), ``world``, ``options``,
            ``plan_config`` (every scalar PlanConfig field of ``plan``),
            ``mission`` (the mission options, or None) and ``geotrack_version``.
        """
        map_files, world = self.world.to_document()
        return {
            "files": {**map_files, **{k: f.to_dict() for k, f in self.files.items()}},
            "world": world,
            "options": self.options,
            "plan_config": plan.config.to_dict(),
            "mission": None if missions is None else missions.config.to_dict(),
            "geotrack_version": geotrack_version(),
        }

    @classmethod
    def from_document(cls, doc: dict, name: str = "plan") -> PlanInputs:
        """The inputs recorded in a ``plan.json`` document, every key checked.

        Raises
        ------
        InputError
            The document has no ``inputs`` (written before they were recorded)
            or they are malformed (one line naming the key).
        """
        rec = doc.get("inputs")
        if not isinstance(rec, dict):
            raise InputError(
                f"{name}: the plan does not record its inputs (written by an older geotrack); "
                "give the map files"
            )
        files, world = rec.get("files"), rec.get("world")
        config, mission = rec.get("plan_config"), rec.get("mission")
        options = rec.get("options") or {}
        for key, value, kind in (
            ("files", files, dict),
            ("world", world, dict),
            ("plan_config", config, dict),
            ("mission", mission, dict | None),
            ("options", options, dict),
        ):
            if not isinstance(value, kind):
                raise InputError(f"{name}: inputs.{key} must be a JSON object, got {value!r}")
        assert isinstance(files, dict) and isinstance(world, dict)
        unknown = sorted(set(files) - set(FILE_ARGUMENTS) - set(PLAN_FILES))
        if unknown:
            raise InputError(
                f"{name}: inputs.files.{unknown[0]} is not an input of a plan "
                f"(known: {', '.join(sorted({*FILE_ARGUMENTS, *PLAN_FILES}))})"
            )
        source = WorldSource.from_document(files, world, name)
        own = {k: InputFile.from_dict(files[k], k, name) for k in PLAN_FILES if k in files}
        return cls(source, own, dict(options), config, mission)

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
            # the plan.json key as it is written, not the command-line option
            raise InputError(f"{name}: inputs.plan_config: {exc}") from None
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
        """The plan's own input files, re-opened and checked against their record.

        Each file is looked for at its resolved path, then at the path as
        given (relative to the working folder); its size and SHA-256 must be
        those recorded (:meth:`geotrack.world.source.InputFile.find`; the map's
        files: :meth:`WorldSource.checked`).

        Raises
        ------
        InputError
            Naming the file: missing, or changed since the plan was made.
        """
        return {param: rec.find(param, name) for param, rec in self.files.items()}
