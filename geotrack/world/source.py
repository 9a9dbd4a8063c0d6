"""Where a World came from: every :meth:`World.from_files` argument, its files recorded.

:class:`WorldSource` is the one record of a map's inputs. :meth:`World.from_files`
records it on the World (``world.source``): each input file as given and
resolved, with its size and SHA-256 (:class:`InputFile`), and every other
argument. It is frozen, hashable and picklable, so it travels to Dask workers,
which rebuild the same World with :meth:`World.from_source`. ``plan.json``
writes it under ``inputs`` (:meth:`WorldSource.to_document`: ``files`` and
``world``) and ``replan`` / ``visibility --plan`` read it back
(:meth:`WorldSource.from_document`: every key and value checked, one line
naming the key otherwise) and re-open the files (:meth:`WorldSource.checked`:
a file that is missing or has changed is refused).
"""

from __future__ import annotations

import functools
import hashlib
import math
import os
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from geotrack.errors import InputError
from geotrack.outputs import sha256_file

#: The :meth:`World.from_files` arguments that name input files (``meshes`` and
#: ``vegetation`` take several).
FILE_ARGUMENTS = ("buildings", "dem", "dsm", "meshes", "vegetation", "coverage")
REPEATED = frozenset({"meshes", "vegetation"})
_SHA256 = re.compile(r"[0-9a-f]{64}")


@functools.lru_cache(maxsize=256)
def _sha256(resolved: str, size: int, mtime_ns: int, inode: int) -> str:
    """A file's SHA-256, computed once per process and state of the file."""
    return sha256_file(resolved)


@dataclass(frozen=True)
class InputFile:
    """One input file: the path as given and resolved, its size (bytes) and SHA-256 (hex).

    Examples
    --------
    >>> f = InputFile.record("data/demo_dem.tif")
    >>> f.given, f.size > 0, len(f.sha256)
    ('data/demo_dem.tif', True, 64)
    >>> InputFile.from_dict(f.to_dict(), "dem", "plan") == f
    True
    """

    given: str
    resolved: str
    size: int
    sha256: str

    @classmethod
    def record(cls, path: str | os.PathLike) -> InputFile:
        """Record ``path`` now (resolved through symlinks).

        A folder that is one dataset (a FileGDB ``.gdb``) is recorded by its files: the
        sizes summed, the SHA-256 of their relative names and digests in order.

        Raises
        ------
        InputError
            No such file.
        """
        resolved = Path(path).resolve()
        if not resolved.exists():
            raise InputError(f"{path}: no such file")
        if resolved.is_dir():
            parts = sorted(f for f in resolved.rglob("*") if f.is_file())
            digest = hashlib.sha256()
            for f in parts:
                digest.update(f"{f.relative_to(resolved)}\0{InputFile.record(f).sha256}\n".encode())
            size = sum(f.stat().st_size for f in parts)
            return cls(str(path), str(resolved), size, digest.hexdigest())
        st = resolved.stat()
        digest_hex = _sha256(str(resolved), st.st_size, st.st_mtime_ns, st.st_ino)
        return cls(str(path), str(resolved), st.st_size, digest_hex)

    def to_dict(self) -> dict[str, Any]:
        """The JSON form: ``given``, ``resolved``, ``size``, ``sha256``."""
        return {"given": self.given, "resolved": self.resolved, "size": self.size,
                "sha256": self.sha256}  # fmt: skip

    @classmethod
    def from_dict(cls, rec: object, key: str, name: str) -> InputFile:
        """The record of a hand-editable document, checked (``key``: its place, for messages).

        Raises
        ------
        InputError
            Not an object with text ``given`` / ``resolved``, a whole ``size`` and a hex
            ``sha256`` (the message names ``inputs.files.<key>``).
        """
        where = f"{name}: inputs.files.{key}"
        if not isinstance(rec, dict):
            raise InputError(f"{where} must be a file record, got {rec!r}")
        for field, ok, want in (
            ("given", isinstance(rec.get("given"), str) and rec.get("given"), "a path (text)"),
            ("resolved", isinstance(rec.get("resolved"), str) and rec.get("resolved"), "a path"),
            ("size", type(rec.get("size")) is int and rec["size"] >= 0, "a size in bytes"),
            ("sha256", isinstance(rec.get("sha256"), str) and _SHA256.fullmatch(rec["sha256"]),
             "a SHA-256 (64 hex digits)"),
        ):  # fmt: skip
            if not ok:
                raise InputError(f"{where}.{field} must be {want}, got {rec.get(field)!r}")
        return cls(rec["given"], rec["resolved"], rec["size"], rec["sha256"])

    def find(self, param: str, name: str) -> Path:
        """The file, looked for at its resolved path then as given, checked unchanged.

        Raises
        ------
        InputError
            Naming the file: missing, or changed since it was recorded (size or SHA-256).
        """
        candidates = [Path(self.resolved), Path(self.given)]
        path = next((p for p in candidates if p.is_file()), None)
        if path is None:
            raise InputError(
                f"{self.given}: input file of {name} ({param}) not found "
                f"(also looked at {self.resolved})"
            )
        if path.stat().st_size != self.size or sha256_file(path) != self.sha256:
            raise InputError(
                f"{path}: input file of {name} ({param}) has changed since the plan "
                "was made (size or SHA-256 differs)"
            )
        return path


def _finite(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def _numbers(*counts: int) -> Callable[[object], bool]:
    return lambda v: isinstance(v, list | tuple) and len(v) in counts and all(map(_finite, v))


def _positive(v: object) -> bool:
    return _finite(v) and float(v) > 0  # type: ignore[arg-type]


def _text(v: object) -> bool:
    return isinstance(v, str)


def _or_none(check: Callable[[object], bool]) -> Callable[[object], bool]:
    return lambda v: v is None or check(v)


def _foliage(v: object) -> bool:
    return isinstance(v, str) or (_finite(v) and float(v) >= 0)  # type: ignore[arg-type]


#: Every other :meth:`World.from_files` argument: its check of a value read from a
#: document (JSON types), and what it must be (for messages).
OPTIONS: dict[str, tuple[Callable[[object], bool], str]] = {
    "mesh_crs": (_or_none(_text), "a CRS (text) or null"),
    "mesh_origin": (_or_none(_numbers(2, 3)), "[x, y] or [x, y, z] numbers, or null"),
    "mesh_up": (lambda v: v in (None, "z", "y"), '"z", "y" or null'),
    "foliage": (_foliage, '"opaque", "beer-lambert" or an extinction coefficient (1/m)'),
    "crs": (_or_none(_text), "a CRS (text) or null"),
    "lod": (_text, 'a level of detail such as "highest" or "2.2"'),
    "include_tunnels": (lambda v: isinstance(v, bool), "true or false"),
    "default_height": (_positive, "a height in metres (a positive number)"),
    "storey_height": (_positive, "a height in metres (a positive number)"),
    "bbox": (_or_none(_numbers(4)), "[west, south, east, north] numbers or null"),
    "bbox_crs": (_text, "a CRS (text)"),
    "around": (_or_none(_numbers(2)), "[lon, lat] numbers or null"),
    "raster_margin_m": (lambda v: _finite(v) and float(v) >= 0, "a distance in metres"),  # type: ignore[arg-type]
    "raster_resolution": (_or_none(_positive), "a cell size in metres or null"),
    "memory_budget": (_or_none(lambda v: type(v) is int and v > 0), "a number of bytes or null"),
    "dem_crs": (_or_none(_text), "a CRS (text) or null"),
}


def _hashable(value: Any) -> Any:
    """Lists as tuples, recursively (a record is hashable)."""
    if isinstance(value, list | tuple):
        return tuple(_hashable(v) for v in value)
    return value


def _jsonable(value: Any) -> Any:
    """Tuples as lists and CRS objects as WKT (the JSON form of an option)."""
    if isinstance(value, tuple | list):
        return [_jsonable(v) for v in value]
    if hasattr(value, "to_wkt"):  # a pyproj CRS
        return value.to_wkt()
    if hasattr(value, "wkt"):  # a coverage given as a shapely geometry
        return value.wkt
    return value


@dataclass(frozen=True)
class WorldSource:
    """The arguments a World was built from, its files recorded (see the module docstring).

    Attributes
    ----------
    files : tuple of (argument, InputFile or tuple of InputFile)
        The file arguments given (:data:`FILE_ARGUMENTS`), in that order.
    options : tuple of (argument, value)
        Every other :meth:`World.from_files` argument (:data:`OPTIONS`), sorted,
        lists as tuples.
    """

    files: tuple[tuple[str, InputFile | tuple[InputFile, ...]], ...] = ()
    options: tuple[tuple[str, Any], ...] = ()

    @classmethod
    def of(cls, **arguments: Any) -> WorldSource:
        """Record the keyword arguments of :meth:`World.from_files` (its files now).

        Examples
        --------
        >>> source = WorldSource.of(buildings="data/demo_city.geojson", bbox=None)
        >>> source.file_paths()
        {'buildings': PosixPath('data/demo_city.geojson')}
        >>> source.arguments()["bbox"] is None, hash(source) == hash(WorldSource.of(
        ...     buildings="data/demo_city.geojson", bbox=None))
        (True, True)
        """
        files: list[tuple[str, InputFile | tuple[InputFile, ...]]] = []
        for key in FILE_ARGUMENTS:
            value = arguments.pop(key, None)
            if key in REPEATED:
                paths = [value] if isinstance(value, str | os.PathLike) else list(value or ())
                if paths:
                    files.append((key, tuple(InputFile.record(p) for p in paths)))
            elif isinstance(value, str | os.PathLike):
                files.append((key, InputFile.record(value)))
            elif value is not None:
                arguments[key] = value  # a coverage given as a geometry
        options = sorted((k, _hashable(v)) for k, v in arguments.items())
        return cls(tuple(files), tuple(options))

    @property
    def has_map(self) -> bool:
        """Whether a map file (buildings, DEM, DSM or mesh) is recorded."""
        return any(key in ("buildings", "dem", "dsm", "meshes") for key, _ in self.files)

    def file_paths(self) -> dict[str, Path | list[Path]]:
        """The input files as given, by argument (outputs may never replace them)."""
        return {
            key: [Path(f.given) for f in rec] if isinstance(rec, tuple) else Path(rec.given)
            for key, rec in self.files
        }

    def arguments(self) -> dict[str, Any]:
        """The keyword arguments of :meth:`World.from_files` that rebuild the World."""
        args: dict[str, Any] = dict(self.options)
        for key, value in self.file_paths().items():
            args[key] = tuple(value) if isinstance(value, list) else value
        return args

    def checked(self, name: str) -> WorldSource:
        """This source with its files re-found and checked unchanged (:meth:`InputFile.find`).

        Parameters
        ----------
        name : str
            Whose inputs they are (``plan.json``'s path), for messages.

        Raises
        ------
        InputError
            A file missing or changed.
        """
        found: dict[str, Any] = {}
        for key, rec in self.files:
            if isinstance(rec, tuple):
                found[key] = [f.find(key, name) for f in rec]
            else:
                found[key] = rec.find(key, name)
        return WorldSource.of(**dict(self.options), **found)

    def to_document(self) -> tuple[dict[str, Any], dict[str, Any]]:
        """``plan.json``'s ``inputs.files`` (the map's) and ``inputs.world`` (JSON-ready)."""
        files = {
            key: [f.to_dict() for f in rec] if isinstance(rec, tuple) else rec.to_dict()
            for key, rec in self.files
        }
        return files, {key: _jsonable(value) for key, value in self.options}

    @classmethod
    def from_document(cls, files: Mapping[str, Any], world: Mapping[str, Any],
                      name: str) -> WorldSource:  # fmt: skip
        """The source a document records (``inputs.files`` of the map, ``inputs.world``), checked.

        Raises
        ------
        InputError
            One line naming the key: an argument :meth:`World.from_files` does
            not have, a file record that is not one (a path that is null or a
            number, ...), or a value of the wrong kind (a height that is text,
            ``around`` that is not two numbers, ...).
        """
        records: list[tuple[str, InputFile | tuple[InputFile, ...]]] = []
        for key in FILE_ARGUMENTS:
            if key not in files:
                continue
            value = files[key]
            if key in REPEATED:
                if not isinstance(value, list):
                    raise InputError(f"{name}: inputs.files.{key} must be a list of file records")
                recs = (InputFile.from_dict(v, f"{key}[{i}]", name) for i, v in enumerate(value))
                records.append((key, tuple(recs)))
            else:
                records.append((key, InputFile.from_dict(value, key, name)))
        options = []
        for key, value in world.items():
            if key not in OPTIONS:
                raise InputError(
                    f"{name}: inputs.world.{key} is not a map option of this geotrack "
                    f"(known: {', '.join(sorted(OPTIONS))})"
                )
            check, want = OPTIONS[key]
            if not check(value):
                raise InputError(f"{name}: inputs.world.{key} must be {want}, got {value!r}")
            options.append((key, _hashable(value)))
        return cls(tuple(records), tuple(sorted(options)))

    def describe(self) -> str:
        """The file names, for a progress line (``demo_city.geojson, demo_dem.tif``)."""
        paths: Sequence[Path] = [
            p
            for key, value in self.file_paths().items()
            if key != "coverage"
            for p in (value if isinstance(value, list) else [value])
        ]
        return ", ".join(p.name for p in paths)
