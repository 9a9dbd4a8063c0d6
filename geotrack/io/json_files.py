"""JSON input files: one object per file, or one line naming the file and the problem."""

from __future__ import annotations

import json
import os
from pathlib import Path

from geotrack.errors import InputError


def read_json_object(path: str | os.PathLike, kind: str = "JSON") -> dict:
    """The JSON object in the file ``path``.

    Parameters
    ----------
    path : path-like
        The file (UTF-8).
    kind : str
        What the file should be (``"JSON"``, ``"GeoJSON"``), for the messages.

    Returns
    -------
    dict
        The document.

    Raises
    ------
    InputError
        The file cannot be read, is not JSON, or holds something else than an
        object: ``"<path>: not a readable <kind> file (<why>)"`` or
        ``"<path>: not a <kind> object"``.

    Examples
    --------
    >>> import tempfile
    >>> with tempfile.TemporaryDirectory() as d:
    ...     _ = (Path(d) / "a.json").write_text('{"x": 1}')
    ...     _ = (Path(d) / "b.json").write_text("[1]")
    ...     print(read_json_object(Path(d) / "a.json"))
    ...     try:
    ...         read_json_object(Path(d) / "b.json", "GeoJSON")
    ...     except InputError as exc:
    ...         print(str(exc).replace(d, "D"))
    {'x': 1}
    D/b.json: not a GeoJSON object
    """
    p = Path(path)
    try:
        doc = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(f"{p}: not a readable {kind} file ({exc})") from None
    if not isinstance(doc, dict):
        raise InputError(f"{p}: not a {kind} object")
    return doc
