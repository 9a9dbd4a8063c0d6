"""A simulated fixed wing on MAVLink for rehearsal: the project's flight model behind the part of
ArduPlane's or PX4's interface that ``geotrack track`` uses.

The aircraft is the closed loop's (:func:`geotrack.closedloop.flight.fly`: constant
airspeed, turn rate and climb rate limited, steady wind); every mode flies "go to a
point and loiter at radius r" the way the autopilots do, with the standoff guidance
of an :class:`~geotrack.orbit.Orbit` centred on that point
(:func:`geotrack.live.loiter.fly_loiter`, either direction). The vehicle is
integrated in steps of ``STEP_S`` mission seconds on a clock ``speedup`` times the
wall clock (like SITL's); before its clock's start it waits where it starts.

Interface (:data:`~geotrack.live.vehicles` fields and units):

- sends HEARTBEAT (1 Hz: ``MAV_TYPE_FIXED_WING``, ``MAV_AUTOPILOT_ARDUPILOTMEGA`` or
  ``_PX4``, armed, the mode in ``custom_mode``), and ``telemetry_hz`` times a second
  GLOBAL_POSITION_INT, ATTITUDE and VFR_HUD; HOME_POSITION when asked
  (``MAV_CMD_REQUEST_MESSAGE``, ``MAV_CMD_GET_HOME_POSITION``);
- ArduPlane: ``DO_REPOSITION`` (COMMAND_INT) — DENIED for a bad position, an
  unknown frame or a point outside its fence (``fence_radius_m`` around home),
  FAILED unless in GUIDED or with the change-mode flag, else GUIDED and loiter at
  the point (param3 radius when > 0, param4 direction: 0 clockwise, else
  counter-clockwise; frames AMSL or above home); ``DO_SET_ROI_LOCATION`` (ACCEPTED
  with a mount, UNSUPPORTED without); ``NAV_RETURN_TO_LAUNCH`` (RTL),
  ``NAV_LOITER_UNLIM`` (LOITER), ``DO_SET_MODE``;
- PX4: ``DO_REPOSITION`` — UNSUPPORTED unless param2 is exactly the change-mode
  flag, else LOITER (Hold) at the point with the default radius; ``DO_ORBIT``
  (LOITER on the circle, param1's sign the direction); the altitude of a
  COMMAND_INT read as AMSL whatever its frame; a point outside the geofence is
  acknowledged (PX4's commander answers for the mode switch) but not flown, with
  a STATUSTEXT (PX4's navigator); ``NAV_RETURN_TO_LAUNCH``, ``DO_SET_MODE``;
- anything else: UNSUPPORTED. Modes other than GUIDED (PX4: LOITER after a
  command) and RTL (loiter over home) loiter where they were entered (the
  simulator has no mission and no pilot);
- ``blackouts``: mission-time windows in which it sends nothing and hears nothing
  (a telemetry dropout).
"""

from __future__ import annotations

import math
import select
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from pymavlink import mavutil
from pyproj import Transformer

from geotrack.closedloop.flight import FixedWing, FlightState, Guidance
from geotrack.crs import LONLAT, estimate_utm_crs
from geotrack.errors import InputError
from geotrack.limits import check_number
from geotrack.live.clock import MissionClock
from geotrack.live.commands import FIRMWARES, FRAME_AMSL, FRAME_RELATIVE, result_name
from geotrack.live.events import EventLog
from geotrack.live.link import Link, mavlink
from geotrack.live.loiter import fly_loiter

#: Mission seconds of one integration step (the closed loop's: dt 0.5 s over 5 sub-steps).
STEP_S = 0.1
#: Mission seconds flown per call of the flight model (its guidance feed-forward restarts there).
CHUNK_S = 10.0
#: Mission seconds between HEARTBEATs.
HEARTBEAT_S = 1.0
#: Standard gravity (m/s²), for the bank angle of a turn.
G = 9.80665
_APM_MODES: dict[str, int] = {v: k for k, v in mavutil.mode_mapping_apm.items()}
_PX4_MODES: dict[str, tuple[int, int, int]] = dict(mavutil.px4_map)


def mode_number(firmware: str, mode: str) -> tuple[int, int]:
    """``(base_mode, custom_mode)`` of a mode name (armed).

    >>> mode_number("ardupilot", "GUIDED")[1], mode_number("px4", "LOITER")[1] == 4 << 16 | 3 << 24
    (15, True)
    """
    armed = mavlink.MAV_MODE_FLAG_SAFETY_ARMED | mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    if firmware == "px4":
        if mode not in _PX4_MODES:
            raise InputError(f"PX4 mode {mode!r} unknown; one of {', '.join(_PX4_MODES)}")
        base, main, sub = _PX4_MODES[mode]
        return base | armed, main << 16 | sub << 24
    if mode not in _APM_MODES:
        raise InputError(f"ArduPlane mode {mode!r} unknown; one of {', '.join(_APM_MODES)}")
    auto = mode in ("AUTO", "RTL", "LOITER", "GUIDED", "CIRCLE", "TAKEOFF", "AVOID_ADSB")
    flags = mavlink.MAV_MODE_FLAG_GUIDED_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
    manual = mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
    return armed | (flags if auto else manual), _APM_MODES[mode]


@dataclass(frozen=True)
class VehicleSetup:
    """What a simulated vehicle is.

    Parameters
    ----------
    firmware : {"ardupilot", "px4"}
        Whose interface it speaks.
    start_lonlat : (float, float)
        Where it starts (degrees).
    start_alt_m : float
        Its altitude there (m AMSL).
    heading_deg : float
        Its heading there (degrees clockwise from north).
    sysid : int
        Its MAVLink system id (component 1, the autopilot).
    mode : str
        Its mode at the start (ArduPlane's or PX4's name).
    loiter_at : (float, float), optional
        Centre of the loiter it flies at the start (degrees); default its start.
    loiter_radius_m : float
        Default loiter radius (ArduPlane ``WP_LOITER_RAD``, PX4 ``NAV_LOITER_RAD``).
    loiter_ccw : bool
        Default loiter direction counter-clockwise (the parameters' sign).
    home : (lon, lat, alt_amsl), optional
        Its home; default the start's position at 0 m AMSL.
    aircraft : FixedWing
        Performance.
    guidance : Guidance
        Guidance gains.
    wind_xy : (float, float)
        Steady wind (m/s east, north: where the air moves to).
    telemetry_hz : float
        Positions, attitudes and airspeeds per mission second.
    fence_radius_m : float, optional
        A circular fence around home (m): a point outside is refused.
    mount : bool
        It has a camera mount (DO_SET_ROI_LOCATION accepted).
    blackouts : tuple of (start_s, duration_s)
        Mission-time windows without any traffic.
    """

    firmware: str
    start_lonlat: tuple[float, float]
    start_alt_m: float
    heading_deg: float = 0.0
    sysid: int = 1
    mode: str = "LOITER"
    loiter_at: tuple[float, float] | None = None
    loiter_radius_m: float = 100.0
    loiter_ccw: bool = False
    home: tuple[float, float, float] | None = None
    aircraft: FixedWing = field(default_factory=FixedWing)
    guidance: Guidance = field(default_factory=Guidance)
    wind_xy: tuple[float, float] = (0.0, 0.0)
    telemetry_hz: float = 4.0
    fence_radius_m: float | None = None
    mount: bool = True
    blackouts: tuple[tuple[float, float], ...] = ()

    def __post_init__(self) -> None:
        if self.firmware not in FIRMWARES:
            raise InputError(f"firmware must be one of {', '.join(FIRMWARES)}",
                             params=("firmware",))  # fmt: skip
        mode_number(self.firmware, self.mode)
        lon, lat = self.start_lonlat
        check_number("start", lon, low=-180, high=180)
        check_number("start", lat, low=-90, high=90)
        check_number("alt", self.start_alt_m, low=-1e4, high=1e5)
        check_number("sysid", self.sysid, low=1, high=255)
        check_number("loiter_radius_m", self.loiter_radius_m, low=0.0, low_open=True)
        check_number("telemetry_hz", self.telemetry_hz, low=0.0, low_open=True, high=100.0)
        check_number("fence_radius_m", self.fence_radius_m, low=0.0, low_open=True, optional=True)
        for start, length in self.blackouts:
            check_number("blackout", start, low=0.0)
            check_number("blackout", length, low=0.0, low_open=True)


@dataclass(frozen=True)
class Loiter:
    """A loiter circle in the vehicle's metric frame (m, z AMSL)."""

    centre_xy: np.ndarray
    radius_m: float
    altitude_m: float
    ccw: bool


class SimVehicle:
    """The simulated vehicle on its links (see the module docstring).

    Parameters
    ----------
    setup : VehicleSetup
        What it is.
    links : sequence of Link
        Where it speaks (each a ground station may connect to).
    clock : MissionClock
        Its mission time.
    events : EventLog, optional
        Where it logs what it is told and answers.
    """

    def __init__(self, setup: VehicleSetup, links: Sequence[Link], clock: MissionClock,
                 events: EventLog | None = None) -> None:  # fmt: skip
        self.setup, self.links, self.clock, self.events = setup, list(links), clock, events
        lon, lat = setup.start_lonlat
        crs = estimate_utm_crs(lon, lat, lon, lat)
        self._fwd = Transformer.from_crs(LONLAT, crs, always_xy=True)
        self._inv = Transformer.from_crs(crs, LONLAT, always_xy=True)
        home = setup.home or (lon, lat, 0.0)
        self.home_lonlat, self.home_alt_m = (home[0], home[1]), float(home[2])
        self.home_xy = self.xy(*self.home_lonlat)
        psi = math.pi / 2 - math.radians(setup.heading_deg)
        v = setup.aircraft.airspeed_mps
        state = FlightState(np.array([[*self.xy(lon, lat), setup.start_alt_m]]), np.array([psi]),
                            np.array([v]), np.zeros(1))  # fmt: skip
        self.mode = setup.mode
        centre = self.xy(*(setup.loiter_at or setup.start_lonlat))
        self.loiter = Loiter(centre, setup.loiter_radius_m, setup.start_alt_m, setup.loiter_ccw)
        self._times = np.array([0.0])
        self._states = [state]
        self._k = 0
        self._next_hb = self._next_tel = 0.0
        self.roi: tuple[float, float, float] | None = None
        self.received = 0
        self._waiting = -math.inf

    # ------------------------------------------------------------------ geometry
    def xy(self, lon: float, lat: float) -> np.ndarray:
        """The vehicle frame's metres of a longitude/latitude."""
        x, y = self._fwd.transform(float(lon), float(lat))
        return np.array([x, y])

    def lonlat(self, x: float, y: float) -> tuple[float, float]:
        """Longitude/latitude (degrees) of the vehicle frame's metres."""
        lon, lat = self._inv.transform(float(x), float(y))
        return float(lon), float(lat)

    # ------------------------------------------------------------------ flight
    def state_at(self, t_s: float) -> FlightState:
        """The vehicle at mission time ``t_s`` (its last integration step not after it)."""
        t = max(0.0, float(t_s))
        while self._times[-1] < t:
            self._fly_chunk()
        k = int(np.searchsorted(self._times, t + 1e-9, side="right") - 1)
        return self._states[max(k, 0)]

    def _fly_chunk(self) -> None:
        """Fly ``CHUNK_S`` more on the current loiter, one state every ``STEP_S``."""
        t0, lo = float(self._times[-1]), self.loiter
        _, log = fly_loiter(self._states[-1], lo.centre_xy, lo.radius_m, lo.altitude_m, lo.ccw,
                            CHUNK_S, self.setup.aircraft, guidance=self.setup.guidance,
                            wind_xy=self.setup.wind_xy, dt_s=STEP_S, substeps=1,
                            t0_s=t0)  # fmt: skip
        self._times = np.concatenate([self._times, log.times_s])
        self._states.extend(
            FlightState(log.xyz[k].copy(), log.heading_rad[k].copy(), log.airspeed_mps[k].copy(),
                        np.zeros(1))
            for k in range(len(log.times_s))
        )  # fmt: skip
        if len(self._states) > 4096:  # keep memory bounded: the recent past only
            self._times, self._states = self._times[-64:], self._states[-64:]

    def set_loiter(self, t_s: float, loiter: Loiter) -> None:
        """From mission time ``t_s`` on, fly ``loiter`` (what was integrated beyond is dropped)."""
        t = max(0.0, float(t_s))
        state = self.state_at(t)
        keep = int(np.searchsorted(self._times, t + 1e-9, side="right"))
        self._times, self._states = self._times[:keep], self._states[:keep]
        self._times[-1] = t
        self._states[-1] = state
        self.loiter = loiter

    def _here(self, t_s: float, radius_m: float | None = None, ccw: bool | None = None) -> Loiter:
        """A loiter around where the vehicle is at ``t_s``."""
        s = self.state_at(t_s)
        return Loiter(s.xyz[0, :2].copy(), radius_m or self.setup.loiter_radius_m,
                      float(s.xyz[0, 2]),
                      self.setup.loiter_ccw if ccw is None else ccw)  # fmt: skip

    def set_mode(self, t_s: float, mode: str, loiter: Loiter | None = None) -> None:
        """Switch mode; RTL loiters over home, other modes where the vehicle is (or ``loiter``)."""
        if loiter is None:
            if mode == "RTL":
                alt = float(self.state_at(t_s).xyz[0, 2])
                loiter = Loiter(self.home_xy, self.setup.loiter_radius_m, alt,
                                self.setup.loiter_ccw)  # fmt: skip
            else:
                loiter = self._here(t_s)
        changed = mode != self.mode
        self.mode = mode
        self.set_loiter(t_s, loiter)
        if changed:
            self._log("mode", mode=mode)

    # ------------------------------------------------------------------ protocol
    def _log(self, kind: str, **fields: Any) -> None:
        if self.events is not None:
            self.events.emit(kind, sysid=self.setup.sysid, **fields)

    def blacked_out(self, t_s: float) -> bool:
        """Whether mission time ``t_s`` is in a blackout window."""
        return any(a <= t_s < a + d for a, d in self.setup.blackouts)

    def step(self, now: float | None = None) -> None:
        """Hear and answer, fly to now, send what is due."""
        t = self.clock.now() if now is None else now
        quiet = self.blacked_out(t)
        for link in self.links:
            for msg in link.poll():
                if not quiet:
                    self._handle(link, msg, t)
        if quiet:
            return
        if t < 0:  # waiting for the start: say where it is, once a wall second at most
            if time.monotonic() - self._waiting >= 1.0 / self.setup.telemetry_hz:
                self._waiting = time.monotonic()
                self._next_hb = self._next_tel = 0.0
            else:
                return
        tf = max(t, 0.0)
        if tf >= self._next_hb:
            self._next_hb = math.floor(tf / HEARTBEAT_S) * HEARTBEAT_S + HEARTBEAT_S
            base, custom = mode_number(self.setup.firmware, self.mode)
            ap = (mavlink.MAV_AUTOPILOT_PX4 if self.setup.firmware == "px4"
                  else mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA)  # fmt: skip
            for link in self.links:
                link.send_heartbeat(mavlink.MAV_TYPE_FIXED_WING, ap, base, custom)
        if tf >= self._next_tel:
            period = 1.0 / self.setup.telemetry_hz
            self._next_tel = math.floor(tf / period) * period + period
            self._send_telemetry(tf)

    def _send_telemetry(self, t: float) -> None:
        s = self.state_at(t)
        before = self.state_at(t - STEP_S)
        x, y, z = (float(v) for v in s.xyz[0])
        lon, lat = self.lonlat(x, y)
        psi, v = float(s.heading_rad[0]), float(s.airspeed_mps[0])
        wind = self.setup.wind_xy
        ve, vn = v * math.cos(psi) + wind[0], v * math.sin(psi) + wind[1]
        climb = (z - float(before.xyz[0, 2])) / STEP_S if t >= STEP_S else 0.0
        turn = _wrap(psi - float(before.heading_rad[0])) / STEP_S if t >= STEP_S else 0.0
        yaw = _wrap(math.pi / 2 - psi)
        hdg = math.degrees(yaw) % 360.0
        boot_ms = int(round(t * 1000)) & 0xFFFFFFFF
        for link in self.links:
            mav = link.mav
            link.send(mav.global_position_int_encode(
                boot_ms, int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(z * 1000)),
                int(round((z - self.home_alt_m) * 1000)), _cm(vn), _cm(ve), _cm(-climb),
                int(round(hdg * 100)) % 36000))  # fmt: skip
            link.send(mav.attitude_encode(boot_ms, -math.atan(v * turn / G), 0.0, yaw, 0.0, 0.0,
                                          -turn))  # fmt: skip
            link.send(mav.vfr_hud_encode(v, math.hypot(ve, vn), int(round(hdg)) % 360, 50, z,
                                         climb))  # fmt: skip

    def _send_home(self, link: Link) -> None:
        lon, lat = self.home_lonlat
        link.send(link.mav.home_position_encode(
            int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(self.home_alt_m * 1000)),
            0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0))  # fmt: skip

    def _handle(self, link: Link, msg: Any, t: float) -> None:
        kind = msg.get_type()
        if kind not in ("COMMAND_INT", "COMMAND_LONG"):
            return
        if msg.target_system not in (0, self.setup.sysid) or msg.target_component not in (0, 1):
            return
        self.received += 1
        if kind == "COMMAND_INT":
            lat, lon, alt = msg.x / 1e7, msg.y / 1e7, float(msg.z)
            xy_given = not (msg.x == 2**31 - 1 and msg.y == 2**31 - 1)
            frame = msg.frame
        else:
            lat, lon, alt = float(msg.param5), float(msg.param6), float(msg.param7)
            xy_given = math.isfinite(lat) and math.isfinite(lon)
            frame = FRAME_AMSL
        params = (msg.param1, msg.param2, msg.param3, msg.param4)
        if self.setup.firmware == "px4":
            result = self._px4(link, kind, msg.command, params, lat, lon, alt, xy_given, t)
        else:
            result = self._ardupilot(link, kind, msg.command, params, lat, lon, alt, frame, t)
        link.send(link.mav.command_ack_encode(msg.command, result, 0, 0, msg.get_srcSystem(),
                                              msg.get_srcComponent()))  # fmt: skip
        self._log("command", command=int(msg.command), message=kind,
                  params=[float(p) for p in params], lat=lat, lon=lon, alt=alt,
                  result=result_name(result), mode=self.mode)  # fmt: skip

    def _outside_fence(self, xy: np.ndarray) -> bool:
        r = self.setup.fence_radius_m
        return r is not None and float(np.hypot(*(xy - self.home_xy))) > r

    def _ardupilot(self, link: Link, kind: str, command: int, params: tuple, lat: float,
                   lon: float, alt: float, frame: int, t: float) -> int:  # fmt: skip
        """ArduPlane's answer (and action) to one command."""
        p1, p2, p3, p4 = params
        if command == mavlink.MAV_CMD_DO_REPOSITION and kind == "COMMAND_INT":
            if not (-90 <= lat <= 90 and -180 <= lon <= 180):
                return mavlink.MAV_RESULT_DENIED
            if frame in (FRAME_RELATIVE, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT):
                alt += self.home_alt_m
            elif frame not in (FRAME_AMSL, mavlink.MAV_FRAME_GLOBAL):
                return mavlink.MAV_RESULT_DENIED
            ccw = not (math.isnan(p4) or p4 == 0)
            xy = self.xy(lon, lat)
            if self._outside_fence(xy):
                return mavlink.MAV_RESULT_DENIED
            if not (int(p2) & mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE or self.mode == "GUIDED"):
                return mavlink.MAV_RESULT_FAILED
            radius = p3 if math.isfinite(p3) and p3 > 0 else self.setup.loiter_radius_m
            self.set_mode(t, "GUIDED", Loiter(xy, float(radius), alt, ccw))
            return mavlink.MAV_RESULT_ACCEPTED
        if command == mavlink.MAV_CMD_DO_SET_ROI_LOCATION and kind == "COMMAND_INT":
            if not self.setup.mount:
                return mavlink.MAV_RESULT_UNSUPPORTED
            if not (-90 <= lat <= 90 and -180 <= lon <= 180):
                return mavlink.MAV_RESULT_FAILED
            self.roi = (lon, lat, alt)
            return mavlink.MAV_RESULT_ACCEPTED
        if command == mavlink.MAV_CMD_NAV_LOITER_UNLIM:
            self.set_mode(t, "LOITER")
            return mavlink.MAV_RESULT_ACCEPTED
        return self._common(link, command, params, t)

    def _px4(self, link: Link, kind: str, command: int, params: tuple, lat: float, lon: float,
             alt: float, xy_given: bool, t: float) -> int:  # fmt: skip
        """PX4's answer (and action) to one command."""
        p1, p2, p3, p4 = params
        here = self.state_at(t)
        if command in (mavlink.MAV_CMD_DO_REPOSITION, mavlink.MAV_CMD_DO_ORBIT):
            flags = int(p2) if math.isfinite(p2) else 0
            if command == mavlink.MAV_CMD_DO_REPOSITION and flags != \
                    mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE:  # fmt: skip
                return mavlink.MAV_RESULT_UNSUPPORTED
            xy = self.xy(lon, lat) if xy_given else here.xyz[0, :2].copy()
            z = alt if math.isfinite(alt) else float(here.xyz[0, 2])
            if command == mavlink.MAV_CMD_DO_ORBIT and math.isfinite(p1):
                radius, ccw = abs(float(p1)) or self.setup.loiter_radius_m, p1 < 0
            else:
                radius, ccw = self.setup.loiter_radius_m, self.setup.loiter_ccw
            if self._outside_fence(xy):
                what = "Orbit" if command == mavlink.MAV_CMD_DO_ORBIT else "Reposition"
                self.set_mode(t, "LOITER", self.loiter if self.mode == "LOITER" else None)
                for out in self.links:
                    out.send(
                        out.mav.statustext_encode(
                            mavlink.MAV_SEVERITY_CRITICAL, f"{what} is outside geofence".encode()
                        )
                    )
                return mavlink.MAV_RESULT_ACCEPTED
            self.set_mode(t, "LOITER", Loiter(xy, radius, z, ccw))
            return mavlink.MAV_RESULT_ACCEPTED
        return self._common(link, command, params, t)

    def _common(self, link: Link, command: int, params: tuple, t: float) -> int:
        """Commands both autopilots answer alike."""
        p1, p2, p3, _ = params
        if command == mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            self.set_mode(t, "RTL")
            return mavlink.MAV_RESULT_ACCEPTED
        if command in (mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAV_CMD_GET_HOME_POSITION):
            wanted = mavlink.MAVLINK_MSG_ID_HOME_POSITION
            if command == mavlink.MAV_CMD_REQUEST_MESSAGE and int(p1) != wanted:
                return mavlink.MAV_RESULT_UNSUPPORTED
            self._send_home(link)
            return mavlink.MAV_RESULT_ACCEPTED
        if command == mavlink.MAV_CMD_DO_SET_MODE and int(p1) & 1:
            names = (
                {v: k for k, v in _APM_MODES.items()} if self.setup.firmware == "ardupilot"
                else {(m, s): k for k, (_, m, s) in _PX4_MODES.items()}
            )  # fmt: skip
            key: Any = int(p2) if self.setup.firmware == "ardupilot" else (int(p2), int(p3))
            if key not in names:
                return mavlink.MAV_RESULT_FAILED
            self.set_mode(t, names[key])
            return mavlink.MAV_RESULT_ACCEPTED
        return mavlink.MAV_RESULT_UNSUPPORTED

    def run(self, stop: Callable[[], bool] | None = None, duration_s: float | None = None) -> None:
        """Fly and talk until ``duration_s`` (mission s), ``stop()`` or Ctrl-C (raised)."""
        self._log("start", firmware=self.setup.firmware, mode=self.mode,
                  links=[link.address for link in self.links])  # fmt: skip
        while not (stop is not None and stop()):
            now = self.clock.now()
            if duration_s is not None and now >= duration_s:
                break
            self.step(now)
            fds = [getattr(link.conn, "fd", None) for link in self.links]
            ready = [fd for fd in fds if isinstance(fd, int) and fd >= 0]
            wait = max(0.0, min(0.005, self.clock.wall_s(self._next_tel - max(now, 0.0))))
            if ready:
                select.select(ready, [], [], wait)
            else:
                time.sleep(wait)


def _wrap(a: float) -> float:
    """An angle in (-pi, pi]."""
    return math.pi - (math.pi - a) % (2 * math.pi)


def _cm(v: float) -> int:
    """A speed (m/s) in cm/s, clipped to int16."""
    return int(max(-32768, min(32767, round(v * 100))))
