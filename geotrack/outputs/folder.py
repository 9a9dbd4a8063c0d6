"""Output folders written as a whole, with a manifest (:class:`OutputFolder`)."""

from __future__ import annotations

import contextlib
import ctypes
import errno
import hashlib
import json
import os
import secrets
import shutil
import sys
import tempfile
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from datetime import datetime, timezone
from pathlib import Path

from geotrack.errors import InputError, is_no_space, no_space_error
from geotrack.outputs.guard import (
    Inputs,
    Output,
    Writer,
    check_folder_not_inputs,
)

MANIFEST = "manifest.json"
_AT_FDCWD = -100
_RENAME_EXCHANGE = 2
_HASH_BLOCK = 1 << 20
#: Kept files (checkpoint descriptions) up to this size are saved when a run starts, to
#: be put back if the run runs out of space.
_SAVED_BYTES = 1 << 20


def geotrack_version() -> str:
    """The installed geotrack's version (``"unknown"`` outside an installation)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("geotrack")
    except PackageNotFoundError:
        return "unknown"


def sha256_file(path: str | os.PathLike) -> str:
    """Hex SHA-256 of a file's bytes."""
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(_HASH_BLOCK), b""):
            digest.update(block)
    return digest.hexdigest()


def _folder_mode(path: Path) -> int:
    """Permissions for the new folder: the present folder's, else the umask's default."""
    if path.exists():
        return path.stat().st_mode & 0o7777
    mask = os.umask(0)
    os.umask(mask)
    return 0o777 & ~mask


def _exchange(a: Path, b: Path) -> bool:
    """Swap two paths atomically (Linux ``renameat2``); False where unsupported."""
    if not sys.platform.startswith("linux"):
        return False
    libc = ctypes.CDLL(None, use_errno=True)
    rename2 = getattr(libc, "renameat2", None)
    if rename2 is None:
        return False
    if rename2(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE) == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.EINVAL, errno.ENOSYS, errno.ENOTSUP):
        return False
    raise OSError(err, os.strerror(err), str(b))


def _files(folder: Path) -> list[str]:
    """Every file (and link) below ``folder``, as sorted POSIX paths relative to it."""
    return sorted(
        p.relative_to(folder).as_posix() for p in folder.rglob("*") if p.is_file() or p.is_symlink()
    )


def read_manifest(folder: str | os.PathLike) -> dict | None:
    """The ``manifest.json`` of an output folder, or None when it has none (or a broken one)."""
    try:
        doc = json.loads((Path(folder) / MANIFEST).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return doc if isinstance(doc, dict) and isinstance(doc.get("files"), list) else None


class OutputFolder(Output):
    """An output folder written as a whole (see the module docstring).

    Use as a context manager: entering checks the folder against the inputs
    and its present content and takes the lock; :meth:`write` writes the new
    set and replaces the old one; leaving releases the lock (and removes
    parent folders created for a run that wrote nothing).

    Parameters
    ----------
    path : path-like
        The output folder.
    inputs : mapping of parameter name to path(s)
        The command's input files (None values are ignored).
    argv : sequence of str, optional
        The command line recorded in the manifest (default ``sys.argv``).
    keep : callable, optional
        ``keep(relative_path) -> bool``: files the command manages across runs
        (Monte-Carlo checkpoints). They are allowed in the folder, carried
        into the new set by :meth:`write` (hard links) and listed in its
        manifest.
    scratch : callable, optional
        ``scratch(relative_path) -> bool``: temporary files the command itself
        may have left (a checkpoint write cut short). They are allowed in the
        folder and never carried into the new set.

    Examples
    --------
    >>> import tempfile
    >>> out = Path(tempfile.mkdtemp()) / "out"
    >>> with OutputFolder(out, argv=["example"]) as folder:
    ...     paths = folder.write({"a.txt": lambda p: p.write_text("a")})
    >>> sorted(p.name for p in out.iterdir())
    ['a.txt', 'manifest.json']
    >>> read_manifest(out)["files"][0]["name"]
    'a.txt'
    """

    def __init__(
        self,
        path: str | os.PathLike,
        *,
        inputs: Inputs | None = None,
        argv: Sequence[str] | None = None,
        keep: Callable[[str], bool] | None = None,
        scratch: Callable[[str], bool] | None = None,
    ) -> None:
        self.given = Path(path)
        self.path = self.given.resolve()
        self.inputs = dict(inputs or {})
        self.argv = list(sys.argv if argv is None else argv)
        self.keep = keep or (lambda name: False)
        self.scratch = scratch or (lambda name: False)
        super().__init__([self.path], self.given)

    def __enter__(self) -> OutputFolder:
        if self.path.exists() and not self.path.is_dir():
            raise InputError(f"{self.given}: exists and is not a folder")
        if os.path.ismount(self.path):
            raise InputError(
                f"{self.given}: is a mount point; geotrack replaces an output folder as a whole "
                "(by a rename), which a mount point cannot be: write into a folder inside it"
            )
        check_folder_not_inputs(self.path, self.given, self.inputs)
        self._open(self._prepare)
        return self

    # ------------------------------------------------------------------ checks
    def _prepare(self) -> None:
        """Under the lock: undo an interrupted swap, check the present content, and note it
        (:meth:`_restore` puts it back after a write that ran out of space)."""
        self._recover()
        self._check_contents()
        self._existed = self.path.exists()
        self._before: dict[str, tuple[int, int]] = {}
        self._saved: dict[str, bytes] = {}
        if self._existed:
            for name in _files(self.path):
                st = (self.path / name).stat()
                self._before[name] = (st.st_size, st.st_mtime_ns)
                if self.keep(name) and st.st_size <= _SAVED_BYTES:
                    self._saved[name] = (self.path / name).read_bytes()

    def _restore(self) -> None:
        """Undo what this run wrote into the folder itself (checkpoints): a folder it made is
        removed, files it added are deleted, small kept files it changed are put back."""
        if not self._existed:
            shutil.rmtree(self.path, ignore_errors=True)
            return
        for name in _files(self.path):
            path = self.path / name
            st = path.stat()
            if name not in self._before:
                path.unlink()
            elif (st.st_size, st.st_mtime_ns) != self._before[name] and name in self._saved:
                path.write_bytes(self._saved[name])
        for folder in sorted(self.path.rglob("*"), key=lambda p: -len(p.parts)):
            if folder.is_dir() and not any(folder.iterdir()):
                folder.rmdir()

    def _undo_failed(self, exc: BaseException) -> BaseException | None:
        """After a write that ran out of space, put the folder back and say so in one
        :class:`~geotrack.errors.NoSpaceError`."""
        if not is_no_space(exc):
            return None
        with contextlib.suppress(OSError):
            self._restore()
        return no_space_error(exc, self.given)

    def _debris(self) -> list[Path]:
        """Staging and old folders left by an interrupted run into this folder."""
        parent, name = self.path.parent, self.path.name
        return sorted([*parent.glob(f".{name}.staging-*"), *parent.glob(f".{name}.old-*")])

    def _recover(self) -> None:
        """Put back an old set a two-rename swap was interrupted after; remove debris."""
        debris = self._debris()
        old = [p for p in debris if p.name.startswith(f".{self.path.name}.old-")]
        if old and not self.path.exists():
            old[0].rename(self.path)
            debris.remove(old[0])
        for p in debris:
            shutil.rmtree(p, ignore_errors=True)

    def _check_contents(self) -> None:
        """Refuse a folder holding files that are neither in its manifest nor kept."""
        if not self.path.exists():
            return
        manifest = read_manifest(self.path)
        listed = {f.get("name") for f in manifest["files"]} if manifest else set()
        foreign = [
            f
            for f in _files(self.path)
            if f != MANIFEST and f not in listed and not self.keep(f) and not self.scratch(f)
        ]
        if foreign:
            shown = ", ".join(foreign[:3]) + (
                f" and {len(foreign) - 3} more" if len(foreign) > 3 else ""
            )
            raise InputError(
                f"{self.given}: holds files geotrack did not write ({shown}); replacing the "
                "folder would delete them; write to a new or empty folder, or remove them"
            )

    # ------------------------------------------------------------------ writing
    def write(self, writers: Mapping[str, Writer]) -> dict[str, Path]:
        """Write the new set and let it replace the folder's content as a whole.

        Parameters
        ----------
        writers : mapping of file name to writer
            ``name`` (relative POSIX path, e.g. ``"plan.json"``) ->
            ``writer(path)``, which writes that one file.

        Returns
        -------
        dict of str to Path
            Each name -> its final path in the folder.

        Raises
        ------
        Exception
            Whatever a writer raises; the folder is then left as it was.
        """
        self._require_entered()
        writing = self.given
        try:
            staging = Path(
                tempfile.mkdtemp(prefix=f".{self.path.name}.staging-", dir=self.path.parent)
            )
        except OSError as exc:
            if is_no_space(exc):
                raise no_space_error(exc, self.given) from None
            raise
        try:
            os.chmod(staging, _folder_mode(self.path))
            for name, write in writers.items():
                writing = self.given / name
                dest = staging / name
                dest.parent.mkdir(parents=True, exist_ok=True)
                write(dest)
            writing = self.given
            self._carry_over(staging, set(writers))
            writing = self.given / MANIFEST
            self._write_manifest(staging)
            writing = self.given
            self._swap(staging)
        except BaseException as exc:
            shutil.rmtree(staging, ignore_errors=True)
            if is_no_space(exc):
                raise no_space_error(exc, writing) from None
            if isinstance(exc, OSError) and exc.errno in (errno.EBUSY, errno.EXDEV):
                raise InputError(
                    f"{self.given}: cannot be replaced by a rename ({exc.strerror}: a mount "
                    "point?); write into a folder inside it"
                ) from None
            raise
        self._written = True
        return {name: self.path / name for name in writers}

    def _carry_over(self, staging: Path, written: set[str]) -> None:
        """Hard-link the kept files of the present folder into the new set."""
        if not self.path.exists():
            return
        for name in _files(self.path):
            if self.keep(name) and name not in written:
                dest = staging / name
                dest.parent.mkdir(parents=True, exist_ok=True)
                try:
                    os.link(self.path / name, dest)
                except OSError:
                    shutil.copy2(self.path / name, dest)

    def _write_manifest(self, staging: Path) -> None:
        files = [
            {
                "name": name,
                "size": (staging / name).stat().st_size,
                "sha256": sha256_file(staging / name),
            }
            for name in _files(staging)
        ]
        doc = {
            "geotrack_version": geotrack_version(),
            "created_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
            "argv": self.argv,
            "files": files,
        }
        (staging / MANIFEST).write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")

    def _swap(self, staging: Path) -> None:
        """Put ``staging`` in the folder's place; the old content is deleted."""
        if not self.path.exists():
            os.rename(staging, self.path)
            return
        if _exchange(staging, self.path):
            shutil.rmtree(staging)  # now the old set
            return
        old = self.path.parent / f".{self.path.name}.old-{secrets.token_hex(4)}"
        os.rename(self.path, old)
        try:
            os.rename(staging, self.path)
        except BaseException:
            os.rename(old, self.path)
            raise
        shutil.rmtree(old)


@contextlib.contextmanager
def output_folder(
    out: str | os.PathLike | OutputFolder, **options: object
) -> Iterator[OutputFolder]:
    """``out`` itself when it is an entered :class:`OutputFolder`, else a new one, entered.

    Parameters
    ----------
    out : path-like or OutputFolder
        The folder.
    **options
        :class:`OutputFolder` options (``inputs``, ``argv``, ``keep``) for a new one.
    """
    if isinstance(out, OutputFolder):
        yield out
        return
    with OutputFolder(out, **options) as folder:  # type: ignore[arg-type]
        yield folder


def add_files(
    path: str | os.PathLike,
    writers: Mapping[str, Writer],
    *,
    inputs: Inputs | None = None,
) -> dict[str, Path]:
    """Add files to (or replace them in) an output folder already written, keeping the rest.

    The folder's present set (the files its ``manifest.json`` lists) is carried
    into the new one (:class:`OutputFolder` ``keep``), ``writers`` add their
    files, and the new manifest lists them all, with the command line that
    made the set (the present manifest's ``argv``).

    Parameters
    ----------
    path : path-like
        An output folder with a ``manifest.json``.
    writers : mapping of file name to writer
        As :meth:`OutputFolder.write`.
    inputs : mapping of parameter name to path(s), optional
        Input files that no output may replace.

    Returns
    -------
    dict of str to Path
        Each name of ``writers`` -> its path in the folder.

    Raises
    ------
    InputError
        ``path`` is not an output folder (no manifest), or as :class:`OutputFolder`.
    """
    manifest = read_manifest(path)
    if manifest is None:
        raise InputError(f"{path}: not an output folder of geotrack (no manifest.json)")
    listed = {f.get("name") for f in manifest["files"]} - set(writers)
    argv = manifest.get("argv")
    with OutputFolder(
        path,
        inputs=inputs,
        argv=[str(a) for a in argv] if isinstance(argv, list) else None,
        keep=listed.__contains__,
    ) as folder:
        return folder.write(writers)


def write_output_set(
    out: str | os.PathLike | OutputFolder,
    writers: Mapping[str, tuple[str, Writer]],
    **options: object,
) -> dict[str, Path]:
    """Write a set of named files into an output folder (:meth:`OutputFolder.write`).

    Parameters
    ----------
    out : path-like or OutputFolder
        The folder, or one already entered.
    writers : mapping of key to (file name, writer)
        E.g. ``{"plan_json": ("plan.json", write)}``.
    **options
        :class:`OutputFolder` options for a new folder (``inputs``, ...).

    Returns
    -------
    dict of str to Path
        Each key -> the path of its file in the folder.
    """
    with output_folder(out, **options) as folder:
        paths = folder.write(dict(writers.values()))
    return {key: paths[name] for key, (name, _) in writers.items()}


def _shown(path: Path) -> str:
    """``path`` relative to the current folder when inside it, else absolute."""
    resolved = path.resolve()
    try:
        return resolved.relative_to(Path.cwd().resolve()).as_posix()
    except ValueError:
        return resolved.as_posix()


def listing(files: Iterable[str | os.PathLike], folder: str | os.PathLike | None = None) -> str:
    """The one way every command lists the files it wrote (its ``wrote`` line).

    Parameters
    ----------
    files : iterable of path-like
        The files written.
    folder : path-like, optional
        Their output folder: named once (relative to the current folder when
        inside it, else absolute), then each file by its name inside it.

    Returns
    -------
    str
        E.g. ``"sim/: metrics.json, tracks.geojson"``, or without ``folder``
        ``"map.tif, map.png"`` (each file relative to the current folder).

    Examples
    --------
    >>> listing(["sim/metrics.json", "sim/tracks.geojson"], "sim")
    'sim/: metrics.json, tracks.geojson'
    >>> listing(["map.tif", "map.png"])
    'map.tif, map.png'
    """
    paths = [Path(f) for f in files]
    if folder is None:
        return ", ".join(_shown(p) for p in paths)
    base = Path(folder).resolve()
    names = []
    for p in paths:
        try:
            names.append(p.resolve().relative_to(base).as_posix())
        except ValueError:  # a file beside the folder
            names.append(_shown(p))
    return f"{_shown(base).rstrip('/')}/: {', '.join(names)}"
