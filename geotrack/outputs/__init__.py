"""Writing a command's outputs without ever losing a user's data.

Output folders (:class:`OutputFolder`: ``plan``, ``demo``, ``simulate``,
``montecarlo``)
    The new files are written into a staging folder beside the target
    (``.<name>.staging-*``) together with ``manifest.json`` (each file's
    name, size and SHA-256, the command line, the geotrack version, the UTC
    time). Only when every file is written does the staging folder replace the
    target as a whole — one atomic exchange of the two folders
    (``renameat2(RENAME_EXCHANGE)`` on Linux; elsewhere two renames, undone
    by the next run if interrupted between them). Files of an earlier run
    that the new run does not write are gone with the old folder, never
    mixed in. A failed or interrupted run leaves the target exactly as it
    was: no staging folder, no new empty folder.

Single files (:class:`OutputFiles`: ``visibility --out x.tif`` and its
``x.tif.png``, ``mesh --out city.glb`` and its ``city.glb.json``)
    Each file is written to a temporary name beside it; the set is renamed
    into place once all are written (one rename per file: an interruption
    between two renames can leave one new file beside one old one, never a
    partial file). No manifest is written beside single files.

Both
    - every output path is resolved (symlinks followed) and refused with an
      :class:`~geotrack.errors.InputError` naming both paths when it equals
      an input file of the command — or, for a folder, when an input lies
      inside it (replacing the folder would delete it);
    - a folder is refused when it holds files geotrack did not write (not
      listed in its manifest): replacing it would delete them;
    - concurrent runs into one output are refused: the first holds a lock
      (``fcntl.flock`` on ``.<name>.lock`` beside the output, released by the
      kernel if the process dies), the second exits with a one-line
      :class:`~geotrack.errors.InputError`.

Every command lists what it wrote the same way (:func:`listing`: relative
names, a folder once).

Modules: :mod:`~geotrack.outputs.guard` (input collisions, the lock, parent
folders), :mod:`~geotrack.outputs.folder` (:class:`OutputFolder`, the
manifest, the swap) and :mod:`~geotrack.outputs.files` (:class:`OutputFiles`).
"""

from geotrack.outputs.files import OutputFiles, output_files, side_path
from geotrack.outputs.folder import (
    MANIFEST,
    OutputFolder,
    add_files,
    geotrack_version,
    listing,
    output_folder,
    read_manifest,
    sha256_file,
    write_output_set,
)
from geotrack.outputs.guard import Inputs, Writer, check_not_inputs, with_world_sources

__all__ = [
    "MANIFEST",
    "Inputs",
    "OutputFiles",
    "OutputFolder",
    "Writer",
    "add_files",
    "check_not_inputs",
    "geotrack_version",
    "listing",
    "output_files",
    "output_folder",
    "read_manifest",
    "sha256_file",
    "side_path",
    "with_world_sources",
    "write_output_set",
]
