"""Target fixes: the UDP JSON lines, MAVLink ``FOLLOW_TARGET`` / ``GLOBAL_POSITION_INT``, a file.

A :class:`TargetFix` is one report of the target: where (longitude, latitude,
optional altitude AMSL), when (the sender's clock) and whether it was *seen*
(a detection) or not (a report that the sensors lost it; its position, when a
tracker still knows it, is logged but does not move the estimate). Sources
(``--target-source``):

- ``udp:HOST:PORT`` (:class:`UdpJsonSource`): geotrack listens; one JSON object
  per datagram or per line, ``{"t": UNIX time in s, "lon": deg, "lat": deg,
  "alt_m": optional, "seen": optional, default true}`` (:func:`parse_fix`,
  :func:`fix_json`).
- ``mavlink[:SYSID][@CONNECTION]`` (:class:`MavlinkTargetSource`):
  ``FOLLOW_TARGET`` (``timestamp`` ms since the sender's boot, ``lat``/``lon``
  degE7, ``alt`` m AMSL, ``est_capabilities`` bit 0 = position valid) from any
  system, or SYSID's, and ``GLOBAL_POSITION_INT`` of system SYSID (``time_boot_ms``,
  ``alt`` in mm AMSL) — a tracking ground station or a vehicle carrying a tracker;
  on the vehicles' links, or on its own CONNECTION.
- ``file:TRACK`` (:class:`FileSource`): a GPX / GeoJSON track replayed on the
  mission clock (every fix seen), for rehearsal.

A malformed report (not JSON, a field missing, out of range or not finite) is
counted and reported, never raised into the loop (:class:`Malformed`).
"""

from __future__ import annotations

import json
import math
import os
import socket
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from geotrack.errors import InputError
from geotrack.io.tracks import read_track
from geotrack.live.link import Link, parse_address, roomy

if TYPE_CHECKING:
    from geotrack.io.tracks import TargetTrack
    from geotrack.live.clock import MissionClock
    from geotrack.world import World

#: Largest UDP datagram read.
MAX_DATAGRAM = 65_507


@dataclass(frozen=True)
class TargetFix:
    """One report of the target.

    Attributes
    ----------
    t_s : float
        When it was taken, on the sender's clock (s): UNIX seconds, or (``unix``
        False) seconds since the sender's boot.
    lon_deg, lat_deg : float
        Where (WGS 84 degrees).
    alt_m : float or None
        Altitude (m AMSL), when the sender gives one.
    seen : bool
        A detection (True), or a report that the target is not seen.
    unix : bool
        ``t_s`` is a UNIX time (JSON, a replayed file), else a time since boot
        (MAVLink's ``timestamp`` / ``time_boot_ms``).
    """

    t_s: float
    lon_deg: float
    lat_deg: float
    alt_m: float | None = None
    seen: bool = True
    unix: bool = True


class Malformed(ValueError):
    """A target report that cannot be used; the message says why."""


def parse_fix(data: bytes | str | dict) -> TargetFix:
    """A :class:`TargetFix` from one JSON report.

    Parameters
    ----------
    data : bytes, str or dict
        ``{"t": UNIX s, "lon": deg, "lat": deg, "alt_m": m or null (optional),
        "seen": bool (optional, default true)}``.

    Raises
    ------
    Malformed
        Not a JSON object, a missing or non-finite number, a longitude outside
        [-180, 180] or a latitude outside [-90, 90], a ``seen`` that is not a boolean.

    Examples
    --------
    >>> parse_fix(b'{"t": 1700000000.5, "lon": -119.05, "lat": 40.85, "seen": false}')
    TargetFix(t_s=1700000000.5, lon_deg=-119.05, lat_deg=40.85, alt_m=None, seen=False, unix=True)
    >>> parse_fix('{"t": 1, "lon": 200, "lat": 0}')
    Traceback (most recent call last):
    ...
    geotrack.live.targets.Malformed: lon 200 is outside [-180, 180]
    """
    if isinstance(data, dict):
        doc: Any = data
    else:
        try:
            doc = json.loads(data)
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise Malformed(f"not JSON ({exc.__class__.__name__})") from None
    if not isinstance(doc, dict):
        raise Malformed("not a JSON object")

    def number(key: str, low: float = -math.inf, high: float = math.inf) -> float:
        value = doc.get(key)
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise Malformed(f"{key} is missing or not a number")
        if not math.isfinite(value):
            raise Malformed(f"{key} is not finite")
        if not low <= value <= high:
            raise Malformed(f"{key} {value:g} is outside [{low:g}, {high:g}]")
        return float(value)

    t, lon, lat = number("t"), number("lon", -180, 180), number("lat", -90, 90)
    alt = None if doc.get("alt_m") is None else number("alt_m", -1e4, 1e5)
    seen = doc.get("seen", True)
    if not isinstance(seen, bool):
        raise Malformed("seen is not true or false")
    return TargetFix(t, lon, lat, alt, seen)


def fix_json(fix: TargetFix) -> bytes:
    """One report as a JSON line (the format :func:`parse_fix` reads)."""
    doc: dict[str, Any] = {"t": round(fix.t_s, 6), "lon": fix.lon_deg, "lat": fix.lat_deg}
    if fix.alt_m is not None:
        doc["alt_m"] = round(fix.alt_m, 3)
    doc["seen"] = fix.seen
    return (json.dumps(doc) + "\n").encode()


def follow_target_message(mav: Any, fix: TargetFix, boot_s: float) -> Any:
    """A FOLLOW_TARGET message of a fix (``boot_s``: seconds since the sender's boot).

    ``est_capabilities`` is 1 (a position); altitude NaN-free (0 when unknown);
    velocity, acceleration, attitude and rates unknown (zeros, q = 1 0 0 0).
    """
    return mav.follow_target_encode(
        int(round(boot_s * 1000)), 1, int(round(fix.lat_deg * 1e7)), int(round(fix.lon_deg * 1e7)),
        0.0 if fix.alt_m is None else float(fix.alt_m), [0.0] * 3, [0.0] * 3,
        [1.0, 0.0, 0.0, 0.0], [0.0] * 3, [0.0] * 3, 0,
    )  # fmt: skip


@dataclass(frozen=True)
class SourceSpec:
    """A parsed ``--target-source``: kind ``"udp"``, ``"mavlink"`` or ``"file"`` and its parts."""

    kind: str
    host: str = ""
    port: int = 0
    sysid: int | None = None
    connection: str | None = None
    path: str = ""


def parse_source(text: str) -> SourceSpec:
    """Parse ``udp:HOST:PORT``, ``mavlink[:SYSID][@CONNECTION]`` or ``file:TRACK``.

    >>> parse_source("udp:127.0.0.1:14570")
    SourceSpec(kind='udp', host='127.0.0.1', port=14570, sysid=None, connection=None, path='')
    >>> parse_source("mavlink:200@udpin:0.0.0.0:14560").connection
    'udpin:0.0.0.0:14560'
    """
    kind, _, rest = text.partition(":")
    if kind == "udp":
        host, sep, port = rest.rpartition(":")
        if not sep or not host or not port.isdigit() or int(port) > 65535:
            raise InputError(f"--target-source {text!r}: expected udp:HOST:PORT")
        return SourceSpec("udp", host=host, port=int(port))
    head, _, conn = text.partition("@")
    if head == "mavlink" or head.startswith("mavlink:"):
        ids = head.removeprefix("mavlink").removeprefix(":")
        if ids and not (ids.isdigit() and 1 <= int(ids) <= 255):
            raise InputError(f"--target-source {text!r}: SYSID must be 1..255")
        if conn:
            parse_address(conn)
        return SourceSpec("mavlink", sysid=int(ids) if ids else None, connection=conn or None)
    if kind == "file" and rest:
        return SourceSpec("file", path=rest)
    raise InputError(
        f"--target-source {text!r}: expected udp:HOST:PORT, mavlink[:SYSID][@CONNECTION] or "
        "file:TRACK"
    )


class UdpJsonSource:
    """Fixes as JSON datagrams or lines on a UDP port geotrack listens on.

    Parameters
    ----------
    host, port : str, int
        Where to listen (port 0: an ephemeral port, see :attr:`address`).
    """

    def __init__(self, host: str, port: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind((host, port))
        except OSError as exc:
            self.sock.close()
            raise InputError(f"--target-source udp:{host}:{port}: cannot listen ({exc})") from None
        self.sock.setblocking(False)
        roomy(self.sock)

    @property
    def address(self) -> str:
        """``udp:HOST:PORT`` actually bound."""
        host, port = self.sock.getsockname()[:2]
        return f"udp:{host}:{port}"

    def poll(self) -> list[TargetFix | Malformed]:
        """Reports that arrived since the last poll, in order (a malformed one as
        :class:`Malformed`)."""
        out: list[TargetFix | Malformed] = []
        while True:
            try:
                data = self.sock.recv(MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                return out
            except OSError as exc:
                out.append(Malformed(f"socket error ({exc})"))
                return out
            for line in data.splitlines() or [b""]:
                if not line.strip():
                    continue
                try:
                    out.append(parse_fix(line))
                except Malformed as exc:
                    out.append(exc)

    def close(self) -> None:
        """Stop listening."""
        self.sock.close()


class MavlinkTargetSource:
    """Fixes from FOLLOW_TARGET messages, or the GLOBAL_POSITION_INT of one system.

    Parameters
    ----------
    sysid : int, optional
        The system whose FOLLOW_TARGET (and GLOBAL_POSITION_INT) are the target's;
        None: FOLLOW_TARGET from any system (GLOBAL_POSITION_INT then needs a SYSID).
    link : Link, optional
        Its own connection; None: messages come on the vehicles' links
        (the companion hands them to :meth:`take`).
    """

    def __init__(self, sysid: int | None, link: Link | None = None) -> None:
        self.sysid = sysid
        self.link = link
        self._queue: list[TargetFix | Malformed] = []

    @property
    def address(self) -> str:
        """``mavlink[:SYSID][@CONNECTION]`` (the connection as bound)."""
        ids = "" if self.sysid is None else f":{self.sysid}"
        return f"mavlink{ids}" + ("" if self.link is None else f"@{self.link.address}")

    def take(self, msg: Any) -> bool:
        """Keep ``msg`` if it is a target report (True); others are left to the caller."""
        kind = msg.get_type()
        src = msg.get_srcSystem()
        if kind == "FOLLOW_TARGET" and self.sysid in (None, src):
            if not msg.est_capabilities & 1:
                self._queue.append(Malformed("FOLLOW_TARGET without a position (est_capabilities)"))
                return True
            alt = float(msg.alt) if math.isfinite(msg.alt) else None
            self._queue.append(self._fix(msg.timestamp / 1000.0, msg.lon, msg.lat, alt))
            return True
        if kind == "GLOBAL_POSITION_INT" and self.sysid is not None and src == self.sysid:
            self._queue.append(
                self._fix(msg.time_boot_ms / 1000.0, msg.lon, msg.lat, msg.alt / 1e3)
            )
            return True
        return False

    @staticmethod
    def _fix(t_s: float, lon_e7: int, lat_e7: int, alt_m: float | None) -> TargetFix | Malformed:
        lon, lat = lon_e7 / 1e7, lat_e7 / 1e7
        if not (-180 <= lon <= 180 and -90 <= lat <= 90):
            return Malformed(f"position {lon:g}, {lat:g} out of range")
        return TargetFix(t_s, lon, lat, alt_m, True, unix=False)

    def poll(self) -> list[TargetFix | Malformed]:
        """Reports since the last poll (read from the own link, if any)."""
        if self.link is not None:
            for msg in self.link.poll():
                self.take(msg)
        out, self._queue = self._queue, []
        return out

    def close(self) -> None:
        """Close the own link."""
        if self.link is not None:
            self.link.close()


class FileSource:
    """A GPX / GeoJSON track replayed on the mission clock: one seen fix every ``interval_s``.

    Parameters
    ----------
    path : path-like
        The track (:func:`geotrack.io.tracks.read_track`; timestamps, or ``speed_mps``).
    world : World
        Its CRS and lon/lat conversion.
    clock : MissionClock
        Mission time: the track's time 0 is mission time 0.
    interval_s : float
        Mission seconds between fixes.
    speed_mps : float, optional
        Constant speed along a track without timestamps.
    """

    def __init__(self, path: str | os.PathLike, world: World, clock: MissionClock,
                 interval_s: float, speed_mps: float | None = None) -> None:  # fmt: skip
        self.track: TargetTrack = read_track(path, world.crs, speed_mps=speed_mps)
        self.world, self.clock, self.interval_s = world, clock, float(interval_s)
        self.address = f"file:{path}"
        self._next = 0.0

    @property
    def finished(self) -> bool:
        """The replay is past the track's end."""
        return self._next > self.track.duration_s

    def poll(self) -> list[TargetFix | Malformed]:
        """The fixes due by now (mission time, stamped with UNIX times of the clock)."""
        now, out = self.clock.now(), list[TargetFix | Malformed]()
        while self._next <= min(now, self.track.duration_s):
            x, y = self.track.position(self._next)
            lon, lat = self.world.to_lonlat(float(x), float(y))
            out.append(TargetFix(self.clock.unix_of(self._next), float(lon), float(lat)))
            self._next += self.interval_s
        return out

    def close(self) -> None:
        """Nothing to close."""


def open_source(
    spec: SourceSpec, world: World, clock: MissionClock, *, interval_s: float,
    link_options: dict[str, Any],
) -> UdpJsonSource | MavlinkTargetSource | FileSource:  # fmt: skip
    """The target source a :class:`SourceSpec` names.

    Parameters
    ----------
    spec : SourceSpec
        What :func:`parse_source` returned.
    world : World
        The map (a file's CRS).
    clock : MissionClock
        A file's replay clock.
    interval_s : float
        A file's mission seconds between fixes.
    link_options : dict
        :class:`Link` keyword arguments for a source on its own connection.
    """
    if spec.kind == "udp":
        return UdpJsonSource(spec.host, spec.port)
    if spec.kind == "mavlink":
        link = None
        if spec.connection is not None:
            link = Link(spec.connection, name="--target-source", **link_options)
        return MavlinkTargetSource(spec.sysid, link)
    return FileSource(spec.path, world, clock, interval_s)


def fixes_xy(world: World, fixes: list[TargetFix]) -> np.ndarray:
    """World coordinates (m) of fixes, (n, 2)."""
    lon = np.array([f.lon_deg for f in fixes], float)
    lat = np.array([f.lat_deg for f in fixes], float)
    x, y = world.to_local(lon, lat)
    return np.column_stack([np.asarray(x, float), np.asarray(y, float)])
