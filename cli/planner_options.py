"""The planner, sensor and mission options of the command line.

- :func:`plan_options`: the planner options (PlanConfig fields), the
  sensor's included.
- :func:`sensor_options`: ``--max-range``, ``--min-elevation``,
  ``--max-elevation``; the command receives the limits given
  (``sensor_changes``) to apply to a :class:`~geotrack.sensor.Sensor`
  (:func:`changed_sensor`).
- :func:`shape_options`: ``--shape``, ``--turn-radius``, ``--max-half-length``
  (the loiter shape: ``geotrack plan``; ``geotrack simulate`` without ``--turn-radius``,
  which its flight model has); PlanConfig fields.
- :func:`mission_options`: ``--home/--altitude-step/--firmware``; the
  command receives a :class:`~geotrack.export.missions.MissionConfig`.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import click
from geotrack_cli.options import POSITIVE, RADIUS, SEED
from geotrack_cli.params import INTERVAL, LONLAT, finite

from geotrack.limits import (
    MAX_AIRSPEED_MPS,
    MAX_ALTITUDE_M,
    MAX_CLEARANCE_M,
    MAX_N_THETA,
    MAX_RADIUS_M,
    MAX_SAMPLES,
    MAX_SENSOR_RANGE_M,
)

if TYPE_CHECKING:
    from geotrack.sensor import Sensor


#: The sensor's default, said loudly wherever it is offered.
NO_RANGE_HELP = (
    "DEFAULT: NO RANGE LIMIT, the target counts as seen at any distance; "
    "give your camera's range for figures that mean something"
)


def sensor_options(default: Sensor | None = None, *, plan_default: bool = False) -> Callable:
    """Decorator adding the sensor options; the command receives ``sensor_changes``.

    Adds ``--max-range M``, ``--min-elevation DEG`` and ``--max-elevation DEG``
    and calls the command with ``sensor_changes``, a dict of the
    :class:`~geotrack.sensor.Sensor` fields given (empty when none was), in
    place of them: :func:`changed_sensor` applies them to the sensor they
    change (the command's default, or a plan's).

    Parameters
    ----------
    default : Sensor, optional
        The command's default sensor, for the help texts (default ``Sensor()``).
    plan_default : bool
        Help texts say the default is the plan's (``visibility --plan``).
    """
    from geotrack.sensor import Sensor

    d = Sensor() if default is None else default
    where = "the plan's, else " if plan_default else ""
    if d.max_range_m is None:
        range_help = f"{where}{NO_RANGE_HELP}"
    else:
        range_help = f"[default: {where}{d.max_range_m:g} m]"

    def decorate(command: Callable) -> Callable:
        @functools.wraps(command)
        def wrapper(
            *args: Any,
            max_range_m: float | None,
            min_elevation_deg: float | None,
            max_elevation_deg: float | None,
            **kwargs: Any,
        ) -> Any:
            given = {
                "max_range_m": max_range_m,
                "min_elevation_deg": min_elevation_deg,
                "max_elevation_deg": max_elevation_deg,
            }
            changes = {k: v for k, v in given.items() if v is not None}
            return command(*args, sensor_changes=changes, **kwargs)

        decorators = [
            click.option("--max-range", "max_range_m",
                         type=finite(0, MAX_SENSOR_RANGE_M, min_open=True), metavar="M",
                         help=f"Sensor range (m): a longer line of sight is not seen. "
                              f"{range_help}."),
            click.option("--min-elevation", "min_elevation_deg",
                         type=finite(-90, 90), metavar="DEG",
                         help="Lowest elevation (deg) of the UAV seen from the target "
                              f"(grazing limit, inclusive) [default: {where}"
                              f"{d.min_elevation_deg:g}]."),
            click.option("--max-elevation", "max_elevation_deg",
                         type=finite(-90, 90), metavar="DEG",
                         help="Highest elevation (deg, inclusive; < 90: the gimbal cannot look "
                              f"straight down) [default: {where}{d.max_elevation_deg:g}]."),
        ]  # fmt: skip
        for add in reversed(decorators):
            wrapper = add(wrapper)
        return wrapper

    return decorate


def plan_options(*, exclude: tuple[str, ...] = (), **defaults: Any) -> Callable:
    """Decorator adding the planner options shared by ``plan``, ``demo`` and ``simulate``.

    Parameters
    ----------
    exclude : tuple of str
        PlanConfig fields not offered (``simulate`` chooses the optimiser
        with ``--strategies``, so it leaves out ``method``).
    **defaults
        PlanConfig fields whose command-line default differs from
        PlanConfig's own (``geotrack demo`` uses a 400 m sensor range:
        ``sensor=Sensor(400.0)``).

    Returns
    -------
    callable
        The decorator; the command receives PlanConfig keyword arguments
        (``sensor`` included: the default sensor when no sensor option was given).
    """
    from geotrack.config import ALTITUDE_REFS, LOS_MODES, METHODS, UNKNOWN_POLICIES, PlanConfig

    d = PlanConfig(**defaults)
    options = {
        "n_uavs": click.option("--uavs", "n_uavs", type=click.IntRange(1, MAX_N_THETA),
                               default=d.n_uavs, show_default=True, metavar="N",
                               help="Number of UAVs on the orbit (at most --n-theta)."),
        "radius_m": click.option("--radius", "radius_m", type=RADIUS, default=d.radius_m,
                                 show_default=True, metavar="M",
                                 help="Orbit radius (m): minimum turn radius."),
        "altitude_m": click.option("--altitude", "altitude_m",
                                   type=finite(-MAX_ALTITUDE_M, MAX_ALTITUDE_M),
                                   default=d.altitude_m, show_default=True, metavar="M",
                                   help="Orbit altitude (m), see --altitude-ref."),
        "altitude_ref": click.option(
            "--altitude-ref", type=click.Choice(ALTITUDE_REFS), default=d.altitude_ref,
            show_default=True,
            help="--altitude above the target's ground (agl) or sea level (amsl)."),
        "target_speed_mps": click.option("--target-speed", "target_speed_mps", type=POSITIVE,
                                         default=d.target_speed_mps, show_default=True,
                                         metavar="MPS", help="Maximum target speed (m/s)."),
        "t_opt_s": click.option("--t-opt", "t_opt_s", type=POSITIVE, default=d.t_opt_s,
                                show_default=True, metavar="S",
                                help="Planning horizon (s); target region radius t_opt x speed."),
        "n_theta": click.option("--n-theta", type=click.IntRange(4, MAX_N_THETA),
                                default=d.n_theta, show_default=True, metavar="K",
                                help="Orbit waypoints."),
        "n_ground": click.option("--n-ground", type=click.IntRange(1, MAX_SAMPLES),
                                 default=d.n_ground, show_default=True, metavar="N",
                                 help="Target-region samples (with --n-theta, within the "
                                      "memory budget: GEOTRACK_MEMORY_BUDGET, default 4 GiB)."),
        "method": click.option("--method", type=click.Choice(METHODS), default=d.method,
                               show_default=True,
                               help="Orbit-centre optimiser: global (the best: a search of the "
                                    "whole target area, and of --radius-range / "
                                    "--altitude-range when given) or paper (Kim & Kim's line "
                                    "search, the faithful baseline)."),
        "los": click.option("--los", type=click.Choice(LOS_MODES), default=d.los,
                            show_default=True,
                            help="Exact ray casting or the paper's roof-sample approximation."),
        "clearance_m": click.option(
            "--clearance", "clearance_m", type=finite(0, MAX_CLEARANCE_M), default=d.clearance_m,
            show_default=True, metavar="M",
            help="Minimum clearance of the orbit over buildings and terrain (m)."),
        "radius_range_m": click.option(
            "--radius-range", "radius_range_m", type=INTERVAL,
            help="Radii (m) the global method may choose from, none below the UAVs' turn radius "
                 "[default: --radius only]."),
        "altitude_range_m": click.option(
            "--altitude-range", "altitude_range_m", type=INTERVAL,
            help="Altitudes (m, see --altitude-ref) the global method may choose from: your "
                 "airspace's limits [default: --altitude only]."),
        "unknown": click.option(
            "--unknown", type=click.Choice(UNKNOWN_POLICIES), default=d.unknown,
            show_default=True,
            help="A line of sight leaving the known map (its coverage): not seen (blocked), "
                 "or as the ray cast says (open: the space beyond the data is empty)."),
        "min_separation_deg": click.option(
            "--min-separation", "min_separation_deg", type=finite(0, 360, min_open=True),
            metavar="DEG",
            help="Smallest phase difference between two UAVs (degrees) "
                 "[default: 360 / (4 x --uavs)]."),
        "seed": click.option("--seed", type=SEED, default=d.seed, show_default=True,
                             help="Seed of every random draw (same seed, same plan)."),
        "airspeed_mps": click.option(
            "--airspeed", "airspeed_mps", type=finite(0, MAX_AIRSPEED_MPS, min_open=True),
            default=d.airspeed_mps,
            show_default=True, metavar="MPS",
            help="UAV cruise airspeed (m/s): the missions' speed and the closed loop's."),
    }  # fmt: skip
    decorators = [add for name, add in options.items() if name not in exclude]

    def decorate(command: Any) -> Any:
        @functools.wraps(command)
        def wrapper(*args: Any, sensor_changes: dict, **kwargs: Any) -> Any:
            return command(*args, sensor=changed_sensor(d.sensor, sensor_changes), **kwargs)

        wrapped = sensor_options(d.sensor)(wrapper)
        for add in reversed(decorators):
            wrapped = add(wrapped)
        return wrapped

    return decorate


def shape_options(command: Callable | None = None, *, turn_radius: bool = True) -> Callable:
    """Decorator adding the loiter-shape options (PlanConfig fields ``shape``,
    ``turn_radius_m`` and ``max_half_length_m``, passed on with the planner options).

    ``@shape_options(turn_radius=False)`` leaves ``--turn-radius`` out, for a command whose
    flight model already has it (``simulate``)."""
    if command is None:
        return functools.partial(shape_options, turn_radius=turn_radius)
    from geotrack.config import SHAPE_CHOICES, PlanConfig

    d = PlanConfig()
    decorators = [
        click.option("--shape", type=click.Choice(SHAPE_CHOICES), default=d.shape,
                     show_default=True,
                     help="Loiter path: the paper's circle, or a shape whose centre, orientation "
                          "and size are optimised on the plan's samples; auto: the best of them, "
                          "the circle included."),
        click.option("--turn-radius", "turn_radius_m", type=finite(0, MAX_RADIUS_M, min_open=True),
                     default=d.turn_radius_m, show_default=True, metavar="M",
                     help="UAV minimum turn radius (m): no shape turns more tightly (the same "
                          "default as 'geotrack simulate')."),
        click.option("--max-half-length", "max_half_length_m",
                     type=finite(0, MAX_RADIUS_M, min_open=True), metavar="M",
                     help="Farthest a shape's points may lie from its centre (m) "
                          "[default: 2 x the largest --radius]."),
    ]  # fmt: skip
    if not turn_radius:
        del decorators[1]
    for add in reversed(decorators):
        command = add(command)
    return command


def changed_sensor(sensor: Sensor, changes: dict) -> Sensor:
    """``sensor`` with the limits of ``changes`` (from :func:`sensor_options`) replaced.

    Raises
    ------
    InputError
        Limits that do not make a sensor (e.g. ``--min-elevation`` above
        ``--max-elevation``): exit 2.
    """
    return dataclasses.replace(sensor, **changes)


def mission_options(command: Callable) -> Callable:
    """Decorator adding the mission options; the command receives ``mission``.

    Adds ``--home LON,LAT``, ``--altitude-step M`` and ``--firmware
    px4|ardupilot`` and calls the command with
    ``mission=<geotrack.export.missions.MissionConfig>`` in place of those options.
    """
    from geotrack.export.missions import FIRMWARES, MissionConfig

    @functools.wraps(command)
    def wrapper(
        *args: Any,
        home: tuple[float, float] | None,
        altitude_step: float,
        firmware: Any,
        **kwargs: Any,
    ) -> Any:
        mission = MissionConfig(firmware=firmware, altitude_step_m=altitude_step, home_lonlat=home)
        return command(*args, mission=mission, **kwargs)

    decorators = [
        click.option("--home", type=LONLAT,
                     help="Home / launch point LON,LAT [default: the open ground nearest the "
                          "orbit centre, clear of buildings and no-fly zones]."),
        click.option("--altitude-step", type=finite(0, MAX_ALTITUDE_M), default=0.0,
                     show_default=True, metavar="M",
                     help="Vertical separation: UAV k flies k x M metres higher."),
        click.option("--firmware", type=click.Choice(FIRMWARES), default=FIRMWARES[0],
                     show_default=True, help="Autopilot of the QGroundControl missions."),
    ]  # fmt: skip
    for decorate in reversed(decorators):
        wrapper = decorate(wrapper)
    return wrapper


__all__ = [
    "NO_RANGE_HELP",
    "changed_sensor",
    "mission_options",
    "plan_options",
    "sensor_options",
    "shape_options",
]
