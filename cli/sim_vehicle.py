"""``geotrack sim-vehicle``: a simulated fixed wing speaking ArduPlane's or PX4's MAVLink.

A thin layer: the vehicle's options (:class:`geotrack.live.sim_vehicle.VehicleSetup`),
its links, then :meth:`geotrack.live.sim_vehicle.SimVehicle.run`. It prints one
line per link it listens on (or, with ``--json``, its events).
"""

from __future__ import annotations

from typing import Any

import click
from geotrack_cli.console import quiet_option, to_json_line
from geotrack_cli.options import clock_options, flight_options, json_option, mission_clock
from geotrack_cli.params import LONLAT, finite, parse_coordinates

from geotrack.closedloop.flight import FixedWing
from geotrack.config import DEFAULT_AIRSPEED_MPS
from geotrack.limits import MAX_AIRSPEED_MPS, MAX_DURATION_S, MAX_RADIUS_M
from geotrack.live.commands import FIRMWARES
from geotrack.live.events import EventLog
from geotrack.live.link import Link
from geotrack.live.sim_vehicle import SimVehicle, VehicleSetup


def _pair(ctx: click.Context, param: click.Parameter, values: tuple[str, ...]) -> tuple:
    """``--blackout START,SECONDS`` values as float pairs."""
    try:
        return tuple(parse_coordinates(v, 2, "xy") for v in values)
    except ValueError as exc:
        raise click.BadParameter(f"{exc} (expected START,SECONDS)") from None


def _home(ctx: click.Context, param: click.Parameter, value: str | None) -> tuple | None:
    """``--home LON,LAT,ALT``."""
    if value is None:
        return None
    try:
        return parse_coordinates(value, 3, "xyz")
    except ValueError as exc:
        raise click.BadParameter(f"{exc} (expected LON,LAT,ALT)") from None


@click.command("sim-vehicle")
@click.option(
    "--link",
    "links",
    multiple=True,
    default=("udpin:127.0.0.1:14551",),
    show_default=True,
    metavar="CONNECTION",
    help="Where it speaks MAVLink (repeat for more ground stations); port 0 picks a "
    "free port (printed).",
)
@click.option(
    "--firmware",
    type=click.Choice(FIRMWARES),
    default="ardupilot",
    show_default=True,
    help="Whose interface it speaks.",
)
@click.option(
    "--sysid",
    type=click.IntRange(1, 255),
    default=1,
    show_default=True,
    help="Its MAVLink system id.",
)
@click.option("--start", type=LONLAT, required=True, help="Where it starts: LON,LAT.")
@click.option(
    "--alt", type=finite(-1e4, 1e5), required=True, metavar="M", help="Its altitude there (m AMSL)."
)
@click.option(
    "--heading",
    type=finite(-360, 360),
    default=0.0,
    show_default=True,
    metavar="DEG",
    help="Its heading there (degrees clockwise from north).",
)
@click.option(
    "--mode",
    default="LOITER",
    show_default=True,
    help="Its mode at the start (ArduPlane's or PX4's name: GUIDED, LOITER, AUTO, ...).",
)
@click.option(
    "--loiter-at", type=LONLAT, help="Centre of its loiter at the start [default: where it starts]."
)
@click.option(
    "--loiter-radius",
    type=finite(0, MAX_RADIUS_M, min_open=True),
    default=100.0,
    show_default=True,
    metavar="M",
    help="Default loiter radius (WP_LOITER_RAD / NAV_LOITER_RAD).",
)
@click.option(
    "--loiter-direction",
    type=click.Choice(["cw", "ccw"]),
    default="cw",
    show_default=True,
    help="Default loiter direction (the parameter's sign).",
)
@click.option(
    "--home",
    callback=_home,
    metavar="LON,LAT,ALT",
    help="Its home (m AMSL) [default: the start, at 0 m].",
)
@click.option(
    "--airspeed",
    type=finite(0, MAX_AIRSPEED_MPS, min_open=True),
    default=DEFAULT_AIRSPEED_MPS,
    show_default=True,
    metavar="MPS",
    help="Cruise airspeed (m/s).",
)
@flight_options(dt=False)
@click.option(
    "--rate",
    type=finite(0, 100, min_open=True),
    default=4.0,
    show_default=True,
    metavar="HZ",
    help="Positions, attitudes and airspeeds per mission second.",
)
@click.option(
    "--fence-radius",
    type=finite(0, min_open=True),
    metavar="M",
    help="A circular fence around home: a point outside is refused.",
)
@click.option(
    "--no-mount", is_flag=True, help="No camera mount (DO_SET_ROI_LOCATION is UNSUPPORTED)."
)
@click.option(
    "--blackout",
    "blackouts",
    multiple=True,
    callback=_pair,
    metavar="START,SECONDS",
    help="A telemetry dropout (mission s): nothing sent or heard then; repeatable.",
)
@click.option(
    "--duration",
    type=finite(0, MAX_DURATION_S, min_open=True),
    metavar="S",
    help="Mission seconds to fly [default: until Ctrl-C].",
)
@clock_options("it waits where it starts until then")
@json_option
@quiet_option
def sim_vehicle(
    links: tuple[str, ...], firmware: str, sysid: int, start: tuple[float, float], alt: float,
    heading: float, mode: str, loiter_at: tuple[float, float] | None, loiter_radius: float,
    loiter_direction: str, home: tuple[float, float, float] | None, airspeed: float,
    wind: tuple[float, float], turn_radius: float, climb_rate: float, rate: float,
    fence_radius: float | None, no_mount: bool, blackouts: tuple, speedup: float,
    clock_start: float | None, duration: float | None, as_json: bool, **_: Any,
) -> None:  # fmt: skip
    """Fly a simulated fixed wing that speaks ArduPlane's or PX4's MAVLink (for rehearsal).

    It flies the project's flight model (wind included) and answers the
    commands geotrack track sends as the autopilot documents them
    (DO_REPOSITION, DO_ORBIT, DO_SET_ROI_LOCATION, RTL, modes, COMMAND_ACK with
    the real refusals).
    """
    setup = VehicleSetup(
        firmware, start, alt, heading, sysid, mode.upper(), loiter_at, loiter_radius,
        loiter_direction == "ccw", home, FixedWing(airspeed, turn_radius, climb_rate),
        wind_xy=wind, telemetry_hz=rate, fence_radius_m=fence_radius, mount=not no_mount,
        blackouts=blackouts,
    )  # fmt: skip
    clock = mission_clock(speedup, clock_start)
    events = EventLog(clock.now)
    opened = [Link(a, source_system=sysid, source_component=1, name="--link") for a in links]
    if as_json:
        events.listeners.append(lambda e: click.echo(to_json_line(e)))
    else:
        for link in opened:
            click.echo(f"sim-vehicle {sysid} ({firmware}, {setup.mode}) on {link.address}")
    try:
        SimVehicle(setup, opened, clock, events).run(duration_s=duration)
    finally:
        for link in opened:
            link.close()
