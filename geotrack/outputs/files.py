"""Single output files renamed into place as a set (:class:`OutputFiles`)."""

from __future__ import annotations

import contextlib
import errno
import os
import secrets
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path

from geotrack.errors import InputError, is_no_space, no_space_error
from geotrack.outputs.folder import MANIFEST, read_manifest
from geotrack.outputs.guard import Inputs, Output, Writer, check_not_inputs


def side_path(main: str | os.PathLike, suffix: str) -> Path:
    """The side output of ``main`` with ``suffix``: ``main``'s whole name and the suffix.

    Named so that it can never be another output's name (``v.tif`` -> ``v.tif.png``,
    never ``v.png``, which may be a plan's figure beside it).

    >>> side_path("maps/v.tif", ".png").as_posix()
    'maps/v.tif.png'
    """
    p = Path(main)
    return p.with_name(p.name + suffix)


class OutputFiles(Output):
    """A set of single output files written to temporary names, then renamed into place.

    Use as a context manager like :class:`OutputFolder` (the lock is on the
    first file). The first file is the main output (the one the user named),
    the others its side outputs (a preview, a sidecar: :func:`side_path`).

    Parameters
    ----------
    paths : sequence of path-like
        The output files (e.g. a GeoTIFF and its preview).
    inputs : mapping of parameter name to path(s)
        The command's input files.
    owned : mapping of path to callable, optional
        For a side output, ``owned(path) -> bool``: whether the file now at
        ``path`` is one geotrack wrote as that side output (a rerun may
        replace it). Any other file at a side output's path is refused, never
        replaced.

    Refused, before anything is written: a folder's name, an input file, a
    file listed in the ``manifest.json`` of its folder (it belongs to another
    command's output set), and a side output's path holding a file geotrack
    did not write there.
    """

    def __init__(
        self,
        paths: Sequence[str | os.PathLike],
        *,
        inputs: Inputs | None = None,
        owned: Mapping[Path, Callable[[Path], bool]] | None = None,
    ) -> None:
        self.given = [Path(p) for p in paths]
        self.paths = [p.resolve() for p in self.given]
        self.inputs = dict(inputs or {})
        self.owned = {Path(p).resolve(): check for p, check in (owned or {}).items()}
        super().__init__(self.paths, self.given[0])

    def __enter__(self) -> OutputFiles:
        self.check()
        self._open(self._check_collisions)
        return self

    def check(self) -> None:
        """Refuse, without writing or locking anything, what :meth:`__enter__` would refuse
        (a command calls it before its long work, then enters)."""
        for given, path in zip(self.given, self.paths, strict=True):
            if path.is_dir():
                raise InputError(f"{given}: is a folder, not a file name")
            if os.path.ismount(path):
                raise InputError(
                    f"{given}: is a mount point; geotrack writes a file by renaming a new one "
                    "into place, which a mount point cannot take: choose another output name"
                )
        check_not_inputs(self.given, self.inputs)
        self._check_collisions()

    def _check_collisions(self) -> None:
        """Under the lock: refuse to replace another output set's file, or a file at a
        side output's path that geotrack did not write there."""
        for given, path in zip(self.given, self.paths, strict=True):
            manifest = read_manifest(path.parent)
            if manifest and path.name in {f.get("name") for f in manifest["files"]}:
                raise InputError(
                    f"{given}: belongs to the output set of {given.parent} (listed in its "
                    f"{MANIFEST}); replacing it would break that set: choose another output name"
                )
        main = self.given[0]
        for given, path in zip(self.given[1:], self.paths[1:], strict=True):
            if path.exists() and not self.owned.get(path, lambda p: False)(path):
                raise InputError(
                    f"{given}: exists and is not the file geotrack writes beside {main.name}; "
                    "it would be replaced: move it, or choose another output name"
                )

    def write(self, writers: Mapping[str | os.PathLike, Writer]) -> list[Path]:
        """Write every file to a temporary name, then rename the set into place.

        Parameters
        ----------
        writers : mapping of output path to writer
            Each of the declared paths -> ``writer(path)``; the temporary path
            keeps the file's suffix (drivers choose formats by it).

        Returns
        -------
        list of Path
            The files written.
        """
        self._require_entered()
        by_path = {Path(p).resolve(): w for p, w in writers.items()}
        unknown = set(by_path) - set(self.paths)
        if unknown:
            raise ValueError(f"not declared as outputs: {sorted(map(str, unknown))}")
        temps: list[tuple[Path, Path]] = []
        writing = self.given[0]
        try:
            for path, write in by_path.items():
                writing = path
                tmp = path.with_name(f".{path.stem}-{secrets.token_hex(4)}{path.suffix}")
                temps.append((tmp, path))
                write(tmp)
            for tmp, path in temps:
                writing = path
                os.replace(tmp, path)
        except BaseException as exc:
            if is_no_space(exc):
                raise no_space_error(exc, writing) from None
            if isinstance(exc, OSError) and exc.errno in (errno.EBUSY, errno.EXDEV):
                raise InputError(
                    f"{writing}: cannot be replaced by a rename ({exc.strerror}: a mount point?)"
                ) from None
            raise
        finally:
            for tmp, _ in temps:
                with contextlib.suppress(FileNotFoundError):
                    tmp.unlink()
        self._written = True
        return list(by_path)


@contextlib.contextmanager
def output_files(
    out: Sequence[str | os.PathLike] | OutputFiles, **options: object
) -> Iterator[OutputFiles]:
    """``out`` itself when it is an entered :class:`OutputFiles`; ``out`` entered when it is
    one not entered yet; else a new one of those paths, entered."""
    if isinstance(out, OutputFiles) and out.entered:
        yield out
        return
    files = out if isinstance(out, OutputFiles) else OutputFiles(out, **options)  # type: ignore[arg-type]
    with files:
        yield files
