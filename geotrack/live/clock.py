"""Mission time of the live commands: a wall clock run faster for rehearsal, and senders' clocks.

Every live process (``track``, ``sim-vehicle``, ``sim-target``) keeps a
:class:`MissionClock`: mission seconds since its start, ``speedup`` times the
wall clock (like SITL's ``--speedup``; 1 with real aircraft). Processes given
the same ``start_unix`` and ``speedup`` share one mission time: a rehearsal on
one machine starts together. Times a target source stamps its fixes with
(UNIX seconds, or milliseconds since its boot) come from another clock;
:class:`ClockAlignment` maps them onto the mission clock.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

from geotrack.errors import InputError
from geotrack.limits import check_number

#: Largest speed-up of the mission clock (SITL runs at most a few hundred times real time).
MAX_SPEEDUP = 1000.0


@dataclass
class MissionClock:
    """Mission seconds since ``start_unix``, running ``speedup`` times as fast as the wall clock.

    Parameters
    ----------
    speedup : float
        Mission seconds per wall second (1: real time).
    start_unix : float, optional
        UNIX time (s) of mission time 0; default: when the clock is made.

    Examples
    --------
    >>> clock = MissionClock(10.0, start_unix=1000.0)
    >>> clock.at(1001.5), clock.unix_of(15.0)
    (15.0, 1001.5)
    """

    speedup: float = 1.0
    start_unix: float = field(default_factory=time.time)

    def __post_init__(self) -> None:
        check_number("speedup", self.speedup, low=0.0, low_open=True, high=MAX_SPEEDUP)
        check_number("clock_start", self.start_unix, low=0.0)

    def at(self, unix_s: float) -> float:
        """Mission time (s) at UNIX time ``unix_s`` (negative before the start)."""
        return (float(unix_s) - self.start_unix) * self.speedup

    def now(self) -> float:
        """Mission time now (s)."""
        return self.at(time.time())

    def unix_of(self, mission_s: float) -> float:
        """UNIX time (s) at mission time ``mission_s``."""
        return self.start_unix + float(mission_s) / self.speedup

    def wall_s(self, mission_s: float) -> float:
        """Wall seconds that ``mission_s`` mission seconds take."""
        return float(mission_s) / self.speedup

    def start_at(self, unix_s: float) -> None:
        """Move mission time 0 to UNIX time ``unix_s`` (a rehearsal starts its clock once
        everything listens; a clock whose start has passed should not be moved)."""
        check_number("clock_start", unix_s, low=0.0)
        self.start_unix = float(unix_s)


@dataclass
class ClockAlignment:
    """Maps a sender's timestamps onto the mission clock by their smallest apparent delay.

    A sender's clock (UNIX seconds, or seconds since its boot) and the mission
    clock run at the same rate; the offset between them is the smallest
    ``received - sent`` seen so far (the delivery with the least delay), so a
    late datagram does not move the earlier fixes, and a clock whose offset
    is constant maps exactly.

    Examples
    --------
    >>> align = ClockAlignment()
    >>> align.to_mission(500.0, received_s=3.2), align.to_mission(501.0, received_s=4.1)
    (3.2, 4.1)
    >>> align.to_mission(502.0, received_s=5.6)  # 0.4 s late: mapped by the earlier offset
    5.1
    """

    offset_s: float | None = None

    def to_mission(self, sent_s: float, received_s: float) -> float:
        """Mission time (s) of a timestamp ``sent_s`` that arrived at mission time
        ``received_s``."""
        if not (math.isfinite(sent_s) and math.isfinite(received_s)):
            raise InputError(f"timestamp {sent_s!r} is not a finite number of seconds")
        gap = float(received_s) - float(sent_s)
        if self.offset_s is None or gap < self.offset_s:
            self.offset_s = gap
        return round(float(sent_s) + self.offset_s, 9)
