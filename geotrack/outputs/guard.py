"""What every output shares: input collisions, the lock, parent folders, the base class."""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from types import TracebackType

from geotrack.errors import InputError

#: Input files of a command, by the library parameter that names them.
Inputs = Mapping[str, "str | os.PathLike | Sequence[str | os.PathLike] | None"]
#: Writes one output file at the path it is given.
Writer = Callable[[Path], object]


def with_world_sources(inputs: Inputs | None, world: object) -> dict:
    """``inputs`` plus the files a World was read from (``world.report.sources``, as ``world``).

    The files named in ``inputs`` come first, so that a collision names their
    parameter; the World's sources protect the map even when a caller names
    no input.
    """
    sources = list(getattr(getattr(world, "report", None), "sources", []) or [])
    return {**(inputs or {}), "world": sources}


def input_paths(inputs: Inputs) -> list[tuple[str, Path, Path]]:
    """``(parameter, path as given, resolved path)`` of every input file."""
    out = []
    for param, value in inputs.items():
        if value is None:
            continue
        values = [value] if isinstance(value, str | os.PathLike) else list(value)
        out += [(param, Path(v), Path(v).resolve()) for v in values]
    return out


def check_not_inputs(outputs: Sequence[str | os.PathLike], inputs: Inputs) -> None:
    """Refuse output files that are input files of the command (resolved through symlinks).

    Parameters
    ----------
    outputs : sequence of path-like
        Output files (a sidecar included).
    inputs : mapping of parameter name to path(s)
        The command's input files.

    Raises
    ------
    InputError
        Naming the output, the input and the input's parameter.
    """
    given = input_paths(inputs)
    for out in outputs:
        target = Path(out).resolve()
        for param, path, resolved in given:
            if target == resolved:
                raise InputError(
                    f"{out}: this output would overwrite the input file {path} ({param}); "
                    "choose another output name",
                    params=(param,),
                )


def check_folder_not_inputs(folder: Path, given: Path, inputs: Inputs) -> None:
    """Refuse an output folder that is, or contains, an input file."""
    for param, path, resolved in input_paths(inputs):
        if resolved == folder or folder in resolved.parents:
            raise InputError(
                f"{given}: this output folder holds the input file {path} ({param}); "
                "replacing the folder would delete it; choose another output folder",
                params=(param,),
            )


class Lock:
    """An exclusive, non-blocking ``flock`` on ``.<name>.lock`` beside ``target``."""

    def __init__(self, target: Path, given: Path) -> None:
        self.path = target.parent / f".{target.name}.lock"
        self.given = given
        self.fd: int | None = None

    def acquire(self) -> None:
        """Take the lock; :class:`InputError` when another process holds it, or when the
        lock file cannot be made (a read-only folder).

        The kernel releases a ``flock`` when its holder dies, so a killed run
        never blocks the next one.
        """
        for _ in range(10):
            try:
                fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            except OSError as exc:  # a read-only folder or file system, not a folder, ...
                raise InputError(
                    f"{self.given}: cannot write in {self.path.parent} ({exc.strerror})"
                ) from None
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as exc:
                os.close(fd)
                if exc.errno not in (errno.EAGAIN, errno.EACCES):
                    raise
                raise InputError(
                    f"{self.given}: another geotrack run is writing this output "
                    f"(lock {self.path}); wait for it to finish"
                ) from None
            try:  # the file may have been unlinked by its last holder meanwhile
                same = os.stat(self.path).st_ino == os.fstat(fd).st_ino
            except FileNotFoundError:
                same = False
            if same:
                self.fd = fd
                return
            os.close(fd)
        raise InputError(f"{self.given}: could not lock {self.path}")

    def release(self) -> None:
        """Remove the lock file and release the lock (nothing when not held)."""
        if self.fd is not None:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(self.path)
            os.close(self.fd)
            self.fd = None


def make_parents(path: Path) -> list[Path]:
    """Create the missing ancestors of ``path``; those created, deepest first."""
    missing = []
    parent = path.parent
    while not parent.exists():
        missing.append(parent)
        parent = parent.parent
    for p in reversed(missing):
        p.mkdir()
    return missing


def remove_empty(folders: list[Path]) -> None:
    """Remove the folders of :func:`make_parents` again, where they are still empty."""
    for p in folders:
        with contextlib.suppress(OSError):
            p.rmdir()


class Output:
    """What an output folder and a set of output files share: parent folders, the lock.

    Parameters
    ----------
    targets : list of Path
        The resolved outputs (the lock is on the first).
    given : Path
        The first output as given, for messages.
    """

    def __init__(self, targets: list[Path], given: Path) -> None:
        self._targets = targets
        self._given = given
        self._lock = Lock(targets[0], given)
        self._created: list[Path] = []
        self._written = False
        self._entered = False

    def _open(self, check: Callable[[], None] = lambda: None) -> None:
        """Create missing parent folders, take the lock, run ``check``; undone on failure."""
        try:
            self._created = sorted(
                {p for t in self._targets for p in make_parents(t)}, key=lambda p: -len(p.parts)
            )
        except OSError as exc:
            reason = exc.strerror
            raise InputError(f"{self._given}: cannot create its folder ({reason})") from None
        try:
            self._lock.acquire()
            check()
        except BaseException:
            self._lock.release()
            remove_empty(self._created)
            raise
        self._entered = True

    @property
    def entered(self) -> bool:
        """Whether the output is entered (checked and locked) and not yet left."""
        return self._entered

    def _require_entered(self) -> None:
        if not self._entered:
            raise RuntimeError(f"{type(self).__name__}.write needs it entered (use 'with')")

    def _undo_failed(self, exc: BaseException) -> BaseException | None:
        """Under the lock, when ``exc`` leaves an output that wrote nothing: undo what the
        kind of output can, and return the error to raise instead (None: ``exc`` itself)."""
        return None

    def __exit__(
        self,
        kind: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        instead = None
        if exc is not None and self._entered and not self._written:
            instead = self._undo_failed(exc)
        self._lock.release()
        self._entered = False
        if not self._written:  # parent folders made for a run that wrote nothing
            remove_empty(self._created)
        if instead is not None:
            raise instead from None
