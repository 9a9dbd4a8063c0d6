"""The live status table: per UAV its mode, position, range to the target, whether the target is
seen, its last command and that command's ACK.

:func:`status_lines` renders a :class:`StatusRow` list as text lines;
:class:`StatusBoard` redraws them in place on a terminal (ANSI cursor moves),
at most every ``refresh_s`` wall seconds.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

#: Wall seconds between two redraws of the table.
REFRESH_S = 0.5


@dataclass(frozen=True)
class StatusRow:
    """One UAV's line of the table.

    Attributes
    ----------
    name : str
        ``uav1``, ...
    mode : str
        Flight mode (``"LINK LOST"`` while its link is down, ``"?"`` before a HEARTBEAT).
    lon_deg, lat_deg, alt_m : float
        Position (NaN before the first report); altitude AMSL (m).
    range_m : float
        Distance to the target estimate (m; NaN without either).
    command : str
        Its last command (``"DO_REPOSITION"``, ...) or ``"-"``.
    ack : str
        That command's outcome (``"ACCEPTED"``, ``"DENIED"``, ``"waiting"``, ...).
    """

    name: str
    mode: str
    lon_deg: float
    lat_deg: float
    alt_m: float
    range_m: float
    command: str
    ack: str


def _num(value: float, fmt: str) -> str:
    return "-" if not math.isfinite(value) else format(value, fmt)


def status_lines(t_s: float, target: str, rows: list[StatusRow], decisions: str = "") -> list[str]:
    """The table as lines: a header with the mission time, the target's state and ``decisions``
    (e.g. ``"3 decisions, 1 late, 2 skipped"``), one row per UAV.

    Examples
    --------
    >>> row = StatusRow("uav1", "GUIDED", -119.05, 40.85, 1330.0, 151.2, "DO_REPOSITION",
    ...                 "ACCEPTED")
    >>> lines = status_lines(12.0, "seen 0.5 s ago", [row], "3 decisions, 1 late, 2 skipped")
    >>> print("\\n".join(lines))  # doctest: +NORMALIZE_WHITESPACE
    t = 12.0 s   target: seen 0.5 s ago   3 decisions, 1 late, 2 skipped
    uav    mode      lon          lat         alt m   range m  last command   ack
    uav1   GUIDED    -119.050000  40.850000   1330.0    151.2  DO_REPOSITION  ACCEPTED
    """
    lines = [
        f"t = {t_s:.1f} s   target: {target}" + (f"   {decisions}" if decisions else ""),
        f"{'uav':<6} {'mode':<9} {'lon':<12} {'lat':<11} {'alt m':>7} {'range m':>9}  "
        f"{'last command':<14} ack",
    ]
    for r in rows:
        lines.append(
            f"{r.name:<6} {r.mode[:9]:<9} {_num(r.lon_deg, '.6f'):<12} "
            f"{_num(r.lat_deg, '.6f'):<11} {_num(r.alt_m, '.1f'):>7} "
            f"{_num(r.range_m, '.1f'):>9}  {r.command:<14} {r.ack}"
        )
    return lines


class StatusBoard:
    """Redraw the table in place on a terminal.

    Parameters
    ----------
    write : callable
        Writes text to the terminal (no newline added).
    refresh_s : float
        Least wall seconds between redraws.
    """

    def __init__(self, write: Callable[[str], object], refresh_s: float = REFRESH_S) -> None:
        self.write = write
        self.refresh_s = refresh_s
        self._shown = 0
        self._last = -math.inf

    def due(self) -> bool:
        """Whether the last redraw is ``refresh_s`` old."""
        return time.monotonic() - self._last >= self.refresh_s

    def show(self, lines: list[str]) -> None:
        """Replace the table on screen with ``lines``."""
        self._last = time.monotonic()
        up = f"\x1b[{self._shown}F" if self._shown else ""
        self.write(up + "".join(f"\x1b[2K{line}\n" for line in lines))
        self._shown = len(lines)

    def clear(self) -> None:
        """Remove the table (before a warning line, or at the end)."""
        if self._shown:
            self.write(f"\x1b[{self._shown}F\x1b[J")
            self._shown = 0
            self._last = -math.inf
