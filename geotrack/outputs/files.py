"""Single output files renamed into place as a set (:class:`OutputFiles`)."""

from __future__ import annotations

import contextlib
import os
import secrets
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path

from geotrack.errors import InputError, is_no_space, no_space_error
from geotrack.outputs.guard import Inputs, Output, Writer, check_not_inputs


class OutputFiles(Output):
    """A set of single output files written to temporary names, then renamed into place.

    Use as a context manager like :class:`OutputFolder` (the lock is on the
    first file).

    Parameters
    ----------
    paths : sequence of path-like
        The output files (e.g. a GeoTIFF and its preview).
    inputs : mapping of parameter name to path(s)
        The command's input files.
    """

    def __init__(self, paths: Sequence[str | os.PathLike], *, inputs: Inputs | None = None) -> None:
        self.given = [Path(p) for p in paths]
        self.paths = [p.resolve() for p in self.given]
        self.inputs = dict(inputs or {})
        super().__init__(self.paths, self.given[0])

    def __enter__(self) -> OutputFiles:
        for given, path in zip(self.given, self.paths, strict=True):
            if path.is_dir():
                raise InputError(f"{given}: is a folder, not a file name")
        check_not_inputs(self.given, self.inputs)
        self._open()
        return self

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
    """``out`` itself when it is an entered :class:`OutputFiles`, else a new one, entered."""
    if isinstance(out, OutputFiles):
        yield out
        return
    with OutputFiles(out, **options) as files:  # type: ignore[arg-type]
        yield files
