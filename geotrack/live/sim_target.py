"""A simulated target stream for rehearsal: a track's positions as the UDP JSON lines or as
MAVLink FOLLOW_TARGET, optionally only where a UAV sees it.

:class:`SimTarget` sends ``rate_hz`` fixes per mission second of a
:class:`~geotrack.io.tracks.TargetTrack` (a GPX / GeoJSON file, or the closed loop's
generated motion on the map), stamped on its mission clock (JSON: UNIX seconds of
that clock; FOLLOW_TARGET: milliseconds since its start), until the track ends.
``unseen`` says what a fix is where no UAV sees the target (the loop's sensor test,
:func:`geotrack.los.sensing.seen`, from the UAVs' latest GLOBAL_POSITION_INT on the
``watch`` links, against the target ``target_height_m`` above the ground):

- ``"send"``: every fix, seen (a tracker on the target: its position always known);
- ``"flag"``: every fix, with ``seen`` true or false (JSON only): the position a
  tracker knows, and whether the UAVs' sensors saw it;
- ``"drop"``: only the fixes where a UAV sees it (a camera tracker).
"""

from __future__ import annotations

import math
import select
import socket
import time
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Literal, get_args

import numpy as np

from geotrack.errors import InputError
from geotrack.live.clock import MissionClock
from geotrack.live.events import EventLog
from geotrack.live.frames import MapFrame
from geotrack.live.link import Link, mavlink
from geotrack.live.targets import TargetFix, fix_json, follow_target_message
from geotrack.live.vehicles import VehicleState, is_vehicle_heartbeat
from geotrack.los.sensing import seen

if TYPE_CHECKING:
    from geotrack.config import UnknownPolicy
    from geotrack.io.tracks import TargetTrack
    from geotrack.sensor import Sensor
    from geotrack.world import World

Unseen = Literal["send", "flag", "drop"]
UNSEEN: tuple[Unseen, ...] = get_args(Unseen)


class JsonSink:
    """Fixes as JSON datagrams to ``host:port`` (one line each)."""

    def __init__(self, host: str, port: int) -> None:
        self.target = (host, int(port))
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sent = 0

    def send(self, fix: TargetFix, boot_s: float) -> None:
        """Send one fix (a refused datagram, nobody listening yet, is dropped)."""
        try:
            self.sock.sendto(fix_json(fix), self.target)
            self.sent += 1
        except OSError:
            pass

    def close(self) -> None:
        """Close the socket."""
        self.sock.close()


class FollowTargetSink:
    """Fixes as FOLLOW_TARGET messages on a MAVLink link (with a HEARTBEAT a second)."""

    def __init__(self, link: Link) -> None:
        self.link = link
        self.sent = 0
        self._beat = -math.inf

    def send(self, fix: TargetFix, boot_s: float) -> None:
        """Send one fix (and a HEARTBEAT when one is due)."""
        if time.monotonic() - self._beat >= 1.0:
            self._beat = time.monotonic()
            self.link.send_heartbeat(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID)
        if self.link.send(follow_target_message(self.link.mav, fix, boot_s)):
            self.sent += 1
        self.link.poll()  # nothing is expected back; keep the socket drained

    def close(self) -> None:
        """Close the link."""
        self.link.close()


class SimTarget:
    """Stream a target track (see the module docstring).

    Parameters
    ----------
    track : TargetTrack
        The target's motion (m, World CRS; its time 0 is mission time 0).
    world : World
        The map (lon/lat, ground, the sensor test).
    clock : MissionClock
        Mission time.
    sink : JsonSink or FollowTargetSink
        Where fixes go.
    rate_hz : float
        Fixes per mission second.
    unseen : {"send", "flag", "drop"}
        What happens where no UAV sees the target.
    watch : sequence of Link
        The UAVs' links (needed by ``"flag"`` and ``"drop"``).
    sensor : Sensor, optional
        Its limits (default :class:`~geotrack.sensor.Sensor`).
    unknown : {"blocked", "open"}
        Lines of sight leaving the coverage.
    target_height_m : float
        Height of the target above the ground (m).
    seed : int
        Foliage draws.
    events : EventLog, optional
        Where each fix is logged.
    """

    def __init__(
        self, track: TargetTrack, world: World, clock: MissionClock, sink: JsonSink |
        FollowTargetSink, *, rate_hz: float = 2.0, unseen: Unseen = "send",
        watch: Sequence[Link] = (), sensor: Sensor | None = None,
        unknown: UnknownPolicy = "blocked", target_height_m: float = 1.5, seed: int = 0,
        events: EventLog | None = None,
    ) -> None:  # fmt: skip
        if unseen not in UNSEEN:
            raise InputError(f"unseen must be one of {', '.join(UNSEEN)}", params=("unseen",))
        if unseen != "send" and not watch:
            raise InputError(f"unseen={unseen!r} needs the UAVs' links to see where they are",
                             params=("watch",))  # fmt: skip
        if unseen == "flag" and isinstance(sink, FollowTargetSink):
            raise InputError("FOLLOW_TARGET has no 'seen' field: use unseen='drop' or the "
                             "UDP JSON", params=("unseen",))  # fmt: skip
        self.track, self.world, self.clock, self.sink = track, world, clock, sink
        self.rate_hz, self.unseen, self.watch = float(rate_hz), unseen, list(watch)
        self.sensor, self.unknown, self.height = sensor, unknown, float(target_height_m)
        self.rng = np.random.default_rng(seed)
        self.events = events
        self.frame = MapFrame(world, "amsl")
        self.uavs: dict[tuple[int, int], VehicleState] = {}
        self.sent = self.dropped = 0
        self._beat = -math.inf

    def _read_watch(self) -> None:
        """Take in the UAVs' reports (and say hello once a second: a vehicle's UDP port learns
        where to send from what it hears)."""
        if time.monotonic() - self._beat >= 1.0:
            self._beat = time.monotonic()
            for link in self.watch:
                link.send_heartbeat(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID)
        for i, link in enumerate(self.watch):
            for msg in link.poll():
                key = (i, msg.get_srcSystem())
                if is_vehicle_heartbeat(msg) and key not in self.uavs:
                    self.uavs[key] = VehicleState(msg.get_srcSystem(), msg.get_srcComponent())
                if key in self.uavs:
                    self.uavs[key].update(msg)

    def sees(self, xy: np.ndarray) -> bool:
        """Whether a UAV (its latest position) sees the target at ``xy`` (m, World CRS)."""
        uav = [self.frame.position(s) for s in self.uavs.values()]
        pts = np.array([p for p in uav if p is not None and np.isfinite(p).all()])
        if not len(pts):
            return False
        tgt = np.array([xy[0], xy[1], self.frame.ground(*xy) + self.height])
        return bool(seen(self.world, pts, tgt[None, :], self.sensor, self.rng, self.unknown).any())

    def fix_at(self, t_s: float) -> TargetFix:
        """The fix of mission time ``t_s`` (``seen`` decided as ``unseen`` says)."""
        xy = self.track.position(min(max(t_s, 0.0), self.track.duration_s))
        lon, lat = self.frame.lonlat(*xy)
        detected = True if self.unseen == "send" else self.sees(xy)
        return TargetFix(self.clock.unix_of(t_s), lon, lat, self.frame.ground(*xy) + self.height,
                         detected)  # fmt: skip

    def run(self, stop: Callable[[], bool] | None = None, duration_s: float | None = None) -> None:
        """Stream until the track (or ``duration_s``) ends, ``stop()`` or Ctrl-C (raised)."""
        end = self.track.duration_s
        if duration_s is not None:
            end = min(duration_s, end)
        period = 1.0 / self.rate_hz
        k = 0
        while not (stop is not None and stop()):
            self._read_watch()
            now = self.clock.now()
            due = k * period
            if due > end:
                break
            if now >= due:
                fix = self.fix_at(due)
                if self.unseen == "drop" and not fix.seen:
                    self.dropped += 1
                else:
                    self.sink.send(fix, due)
                    self.sent += 1
                if self.events is not None:
                    self.events.emit("fix", t_fix=round(due, 3), lon=fix.lon_deg,
                                     lat=fix.lat_deg, seen=fix.seen,
                                     sent=not (self.unseen == "drop" and not fix.seen))  # fmt: skip
                k += 1
                continue
            fds = [getattr(link.conn, "fd", None) for link in self.watch]
            ready = [fd for fd in fds if isinstance(fd, int) and fd >= 0]
            wait = max(0.0, min(0.005, self.clock.wall_s(due - now)))
            if ready:
                select.select(ready, [], [], wait)
            else:
                time.sleep(wait)
