"""``geotrack track``: the live loop — target fixes in, guided MAVLink commands to ArduPlane and
PX4 out.

A thin layer: the map options and the planner's (``simulate``'s, ``--uavs`` being
the number of ``--vehicle``), the flight model the strategy predicts with, the
loop's own options (:class:`geotrack.live.companion.TrackConfig`), then one call,
:func:`geotrack.live.companion.run_track`. The console: a status table on a
terminal, or ``--json`` events (one per line); warnings as ``geotrack: warning:``
lines; Ctrl-C ends the run with one line and exit status 130.
"""

from __future__ import annotations

import contextlib
import sys
from pathlib import Path
from typing import Any

import click
from geotrack_cli.console import quiet_option, to_json_line
from geotrack_cli.map_options import load_world, world_options
from geotrack_cli.options import (
    EXISTING_FILE,
    clock_options,
    flight_options,
    json_option,
    mission_clock,
    out_option,
)
from geotrack_cli.params import finite
from geotrack_cli.planner_options import plan_options, shape_options

from geotrack.closedloop import SimConfig
from geotrack.closedloop.config import BEST_FLYABLE, REFERENCES, STRATEGIES
from geotrack.closedloop.flight import FixedWing
from geotrack.config import PlanConfig
from geotrack.io.vector import read_polygons
from geotrack.limits import MAX_DURATION_S
from geotrack.live.companion import (
    EXIT_ACTIONS,
    FIRMWARE_CHOICES,
    LOST_POLICIES,
    Companion,
    TrackConfig,
    TrackResult,
    run_track,
)
from geotrack.live.frames import ALT_FRAMES
from geotrack.live.status import StatusBoard
from geotrack.live.targets import parse_source
from geotrack.outputs import OutputFolder
from geotrack.planner.checks import check_resources
from geotrack.world.source import WorldSource

FLYABLE = tuple(s for s in STRATEGIES if s not in REFERENCES)


class Console:
    """Where the events of a run are shown: ``--json`` lines, or warnings and a status table."""

    def __init__(self, as_json: bool, table: bool) -> None:
        self.as_json = as_json
        self.board = StatusBoard(lambda text: (sys.stdout.write(text), sys.stdout.flush()))
        self.table = table and not as_json
        self.companion: Companion | None = None

    def open(self, companion: Companion) -> None:
        """The loop is open: the table can be drawn."""
        self.companion = companion

    def __call__(self, event: dict) -> None:
        if self.as_json:
            click.echo(to_json_line(event))
            return
        if event.get("level") == "warning":
            self.board.clear()
            click.echo(f"geotrack: warning: {event['message']}", err=True)
        warned = event.get("level") == "warning"
        if self.table and self.companion is not None and (warned or self.board.due()):
            self.board.show(self.companion.status())

    def close(self) -> None:
        """Take the table off the screen."""
        self.board.clear()


def summary(result: TrackResult, strategy: str) -> str:
    """The run in a few lines: why it ended, what each vehicle was left doing, the figures."""
    run, m = result.run, result.metrics
    rows = [f"stopped: {run.reason}"]
    for left in run.exit:
        rows.append(f"{left['vehicle']}: {left['action']} ({left['result']})")
    live = run.figures
    lat = live["latency_s"]
    rows.append(
        f"{live['decisions']} decisions, {live['commands']} commands; latency fix in -> command "
        f"out: median {_ms(lat['median'])}, p95 {_ms(lat['p95'])}"
    )
    if m is not None:
        s = m["strategies"][strategy]
        rows.append(f"time seen {s['fraction_seen']:.1%}, longest loss {s['longest_loss_s']:.1f} s")
    if result.files:
        rows.append("wrote " + ", ".join(str(p) for p in result.files.values()))
    return "\n".join(rows)


def _ms(seconds: float | None) -> str:
    return "-" if seconds is None else f"{seconds * 1000:.0f} ms"


@click.command("track")
@world_options
@click.option(
    "--vehicle",
    "vehicles",
    multiple=True,
    required=True,
    metavar="CONNECTION",
    help="A vehicle's MAVLink link, once per UAV: udpin:HOST:PORT, udpout:HOST:PORT, "
    "tcp:HOST:PORT, tcpin:HOST:PORT or a serial device DEVICE,BAUD.",
)
@click.option(
    "--firmware",
    type=click.Choice(FIRMWARE_CHOICES),
    default="auto",
    show_default=True,
    help="The vehicles' autopilot (auto: from their HEARTBEAT).",
)
@click.option(
    "--target-source",
    required=True,
    metavar="SOURCE",
    help="Target fixes: udp:HOST:PORT (JSON lines), mavlink[:SYSID][@CONNECTION] "
    "(FOLLOW_TARGET, or SYSID's GLOBAL_POSITION_INT) or file:TRACK (GPX/GeoJSON "
    "replayed).",
)
@click.option(
    "--strategy",
    type=click.Choice(FLYABLE),
    default=BEST_FLYABLE,
    show_default=True,
    help="How each decision chooses the orbit (simulate's strategies; the oracle "
    "reference cannot fly).",
)
@click.option(
    "--duration",
    type=finite(0, MAX_DURATION_S, min_open=True),
    metavar="S",
    help="Mission seconds to run [default: until Ctrl-C or a replayed track's end].",
)
@click.option(
    "--alt-frame",
    type=click.Choice(ALT_FRAMES),
    default="amsl",
    show_default=True,
    help="ArduPilot altitudes: above sea level as the map's, or relative to home from "
    "the map's ground at home (PX4: always AMSL).",
)
@click.option(
    "--take-control",
    is_flag=True,
    help="Command vehicles out of any mode (AUTO, MANUAL, ...); by default only "
    "vehicles in GUIDED, LOITER or CIRCLE (PX4: Hold).",
)
@click.option(
    "--max-lost",
    "max_lost_s",
    type=finite(0, MAX_DURATION_S, min_open=True),
    default=TrackConfig.max_lost_s,
    show_default=True,
    metavar="S",
    help="Seconds unseen after which the target counts as lost.",
)
@click.option(
    "--lost",
    type=click.Choice(LOST_POLICIES),
    default=TrackConfig.lost,
    show_default=True,
    help="A lost target: hold every UAV on the orbit centred on its last position, or "
    "let the strategy search its growing region.",
)
@click.option(
    "--on-exit",
    type=click.Choice(EXIT_ACTIONS),
    default=TrackConfig.on_exit,
    show_default=True,
    help="At the end or on Ctrl-C: leave each vehicle loitering at its last point, or "
    "return to launch.",
)
@click.option(
    "--lookahead",
    "lookahead_s",
    type=finite(0, 600, min_open=True),
    default=TrackConfig.lookahead_s,
    show_default=True,
    metavar="S",
    help="A flight path's guided point: this far ahead on it (mission s; a loiter shape's "
    "circle touches it half a --path-rate period ahead of each vehicle).",
)
@click.option(
    "--path-rate",
    "path_rate_hz",
    type=finite(0, 50, min_open=True),
    default=TrackConfig.path_rate_hz,
    show_default=True,
    metavar="HZ",
    help="Guided points (a loiter shape: tangent circles) sent per mission second on a "
    "flight path.",
)
@click.option(
    "--no-fly",
    "no_fly",
    type=EXISTING_FILE,
    help="Polygons (any GIS vector file) no commanded circle may cross.",
)
@click.option("--no-roi", is_flag=True, help="Do not point ArduPlane's camera at the target.")
@click.option(
    "--ack-timeout",
    "ack_timeout_s",
    type=finite(0, 60, min_open=True),
    default=TrackConfig.ack_timeout_s,
    show_default=True,
    metavar="S",
    help="Wall seconds a command waits for its COMMAND_ACK before it is sent again.",
)
@click.option(
    "--retries",
    type=click.IntRange(0, 20),
    default=TrackConfig.retries,
    show_default=True,
    help="Re-sends of a command without an ACK.",
)
@clock_options("shared by a rehearsal's processes")
@flight_options()
@plan_options(exclude=("method", "n_uavs"))
@shape_options(turn_radius=False)
@out_option(optional=True, help="Output folder: mavlink.tlog, events.jsonl, metrics.json "
                                "(written when the run ends, Ctrl-C included).")  # fmt: skip
@json_option
@quiet_option
def track(
    map_source: WorldSource,
    vehicles: tuple[str, ...],
    firmware: str,
    target_source: str,
    strategy: str,
    duration: float | None,
    speedup: float,
    clock_start: float | None,
    alt_frame: Any,
    take_control: bool,
    max_lost_s: float,
    lost: Any,
    on_exit: Any,
    lookahead_s: float,
    path_rate_hz: float,
    no_fly: Path | None,
    no_roi: bool,
    ack_timeout_s: float,
    retries: int,
    wind: tuple[float, float],
    turn_radius: float,
    climb_rate: float,
    dt_s: float,
    out: Path | None,
    as_json: bool,
    **options: Any,
) -> None:
    """Track a target live: fixes in, ArduPlane / PX4 commanded over MAVLink.

    Every --t-opt seconds the strategy decides (from the vehicles' reported
    positions and the target's fixes) and each vehicle is commanded: ArduPlane
    GUIDED with MAV_CMD_DO_REPOSITION (loiter radius and direction) and
    MAV_CMD_DO_SET_ROI_LOCATION at the target; PX4 MAV_CMD_DO_ORBIT (a flight path:
    MAV_CMD_DO_REPOSITION to a point ahead). Nothing unsafe is sent (outside the
    map's coverage, in a no-fly zone, below the clearance). Ctrl-C leaves each
    vehicle loitering at its last point (--on-exit rtl: returning to launch).
    --shape (docs/shapes.md): centred, paper and global plan that loiter shape at
    every decision and fly it as a flight path; the other strategies ignore it
    (one warning). A decision slower than --t-opt is a warning: the vehicles keep
    their orders until it is in, and the decision times it runs past are skipped.
    """
    # as in simulate: the radii searched and the loops' turns respect the aircraft's turn radius
    config = PlanConfig(n_uavs=len(vehicles), **options, turn_radius_m=turn_radius)
    check_resources(config)
    loop = TrackConfig(
        strategy=strategy, duration_s=duration, firmware=firmware, alt_frame=alt_frame,
        take_control=take_control, max_lost_s=max_lost_s, lost=lost, on_exit=on_exit,
        lookahead_s=lookahead_s, path_rate_hz=path_rate_hz, roi=not no_roi,
        ack_timeout_s=ack_timeout_s, retries=retries,
    )  # fmt: skip
    sim = SimConfig(duration_s=duration or MAX_DURATION_S, dt_s=dt_s, wind_xy=wind,
                    aircraft=FixedWing(config.airspeed_mps, turn_radius, climb_rate))  # fmt: skip
    source = parse_source(target_source)
    console = Console(as_json, table=sys.stdout.isatty())
    with contextlib.ExitStack() as stack:
        folder = None
        if out is not None:
            track_file = source.path or None
            inputs = {**map_source.file_paths(), "target_track": track_file, "no_fly": no_fly}
            folder = stack.enter_context(OutputFolder(out, inputs=inputs))
        world, _ = load_world(map_source)
        if no_fly is not None:
            config = config.replace(no_fly=tuple(read_polygons(no_fly, crs=world.crs).geometry))
        clock = mission_clock(speedup, clock_start)
        try:
            result = run_track(world, config, sim, loop, vehicles, source, clock, out=folder,
                               listeners=[console], on_open=console.open)  # fmt: skip
        finally:
            console.close()
    if result.run.reason == "interrupted":
        doing = {"rtl": "returning to launch", "loiter": "loitering at its last point"}
        left = ", ".join(f"{e['vehicle']} {doing[e['action']]}" for e in result.run.exit)
        left = left or "no vehicle was commanded"
        wrote = f"; wrote {out}" if result.files else ""
        click.echo(f"geotrack: interrupted: stopped commanding; {left}{wrote}", err=True)
        sys.exit(130)
    if not as_json:
        click.echo(summary(result, strategy))
