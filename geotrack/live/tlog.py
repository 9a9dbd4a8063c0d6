"""The MAVLink traffic of a live run as a ``.tlog``: what pymavlink's ``mavlogdump.py`` and
MAVExplorer read.

A telemetry log is the raw MAVLink frames one after the other, each preceded by
its time as a big-endian unsigned 64-bit count of microseconds since the UNIX
epoch (pymavlink's ``mavlogfile``; MAVProxy and QGroundControl write the same
format). Frames received and frames sent go into the same file, in the order
they passed.
"""

from __future__ import annotations

import os
import struct
import time
from pathlib import Path
from typing import Any

_STAMP = struct.Struct(">Q")


class TlogWriter:
    """Append MAVLink frames with their UNIX time to a ``.tlog`` file.

    Parameters
    ----------
    path : path-like
        The file (created or truncated).
    """

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)
        self._file = self.path.open("wb")
        self.frames = 0

    def write(self, message: Any, unix_s: float | None = None) -> None:
        """Log one pymavlink message (its packed frame, ``message.get_msgbuf()``).

        Parameters
        ----------
        message : pymavlink message
            A message received, or sent (packed by ``mav.send``).
        unix_s : float, optional
            Its time (UNIX s); default now.
        """
        frame = bytes(message.get_msgbuf() or b"")
        if not frame:
            return
        stamp = int(round((time.time() if unix_s is None else unix_s) * 1e6))
        self._file.write(_STAMP.pack(stamp) + frame)
        self.frames += 1

    def flush(self) -> None:
        """Push what was logged to the file."""
        self._file.flush()

    def close(self) -> None:
        """Flush and close the file."""
        if not self._file.closed:
            self._file.close()
