"""``geotrack sim-target``: stream a target's track as UDP JSON lines or MAVLink FOLLOW_TARGET.

A thin layer: the map and the target's motion as in ``simulate`` (the same
options give the same track), where to send (``--to``), what to do where no UAV
sees the target (``--unseen``, seeing the UAVs through ``--watch``), then
:meth:`geotrack.live.sim_target.SimTarget.run`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import click
from geotrack_cli.console import quiet_option, to_json_line
from geotrack_cli.map_options import load_world, world_options
from geotrack_cli.options import clock_options, json_option, mission_clock
from geotrack_cli.params import finite
from geotrack_cli.planner_options import plan_options
from geotrack_cli.simulate import check_motion_options, mission_motion, motion_options

from geotrack.config import PlanConfig
from geotrack.live.events import EventLog
from geotrack.live.link import Link
from geotrack.live.sim_target import UNSEEN, FollowTargetSink, JsonSink, SimTarget
from geotrack.live.targets import parse_source
from geotrack.world.source import WorldSource


@click.command("sim-target")
@world_options
@motion_options
@click.option(
    "--to",
    "to",
    required=True,
    metavar="SINK",
    help="udp:HOST:PORT (JSON lines, what track's --target-source udp: reads) or "
    "mavlink:CONNECTION (FOLLOW_TARGET).",
)
@click.option(
    "--sysid",
    type=click.IntRange(1, 255),
    default=200,
    show_default=True,
    help="Its MAVLink system id (FOLLOW_TARGET, and on the --watch links).",
)
@click.option(
    "--rate",
    type=finite(0, 100, min_open=True),
    default=2.0,
    show_default=True,
    metavar="HZ",
    help="Fixes per mission second.",
)
@click.option(
    "--unseen",
    type=click.Choice(UNSEEN),
    default="send",
    show_default=True,
    help="Where no UAV sees the target: send the fix anyway, flag it seen=false (JSON), "
    "or drop it.",
)
@click.option(
    "--watch",
    "watch",
    multiple=True,
    metavar="CONNECTION",
    help="A UAV's MAVLink link, to see where it is (for --unseen flag/drop); repeatable.",
)
@plan_options(exclude=("method",))
@clock_options("the track starts then")
@json_option
@quiet_option
def sim_target(
    map_source: WorldSource, roads: Path | None, target_track: Path | None,
    track_speed: float | None, target: str | None, duration: float | None, to: str, sysid: int,
    rate: float, unseen: Any, watch: tuple[str, ...], speedup: float,
    clock_start: float | None, as_json: bool, **options: Any,
) -> None:  # fmt: skip
    """Stream a target's track for rehearsal (until the track ends, or Ctrl-C).

    The track is simulate's: --target-track, a drive on --roads, or a free walk
    from --target (same options, same seed: the same motion). With --unseen
    flag or drop, a fix is seen only where a UAV (positions read from the
    --watch links) sees the target, by the loop's own sensor test.
    """
    check_motion_options(roads, target_track, track_speed, target)
    config = PlanConfig(**options)
    kind, _, rest = to.partition(":")
    if kind not in ("udp", "mavlink") or not rest:
        raise click.BadParameter("expected udp:HOST:PORT or mavlink:CONNECTION",
                                 param_hint="'--to'")  # fmt: skip
    udp = parse_source(to) if kind == "udp" else None
    world, _ = load_world(map_source)
    config, _, track, length = mission_motion(world, config, roads, target_track, track_speed,
                                              target, duration)  # fmt: skip
    clock = mission_clock(speedup, clock_start)
    links = [Link(a, source_system=sysid, source_component=1, name="--watch") for a in watch]
    sink: JsonSink | FollowTargetSink
    if udp is not None:
        sink = JsonSink(udp.host, udp.port)
    else:
        sink = FollowTargetSink(Link(rest, source_system=sysid, source_component=1, name="--to"))
    events = EventLog(clock.now)
    if as_json:
        events.listeners.append(lambda e: click.echo(to_json_line(e)))
    streamer = SimTarget(track, world, clock, sink, rate_hz=rate, unseen=unseen, watch=links,
                         sensor=config.sensor, unknown=config.unknown,
                         target_height_m=config.target_height_m, seed=config.seed,
                         events=events)  # fmt: skip
    try:
        streamer.run(duration_s=length)
    finally:
        sink.close()
        for link in links:
            link.close()
    if not as_json:
        click.echo(f"sent {streamer.sent} fixes ({streamer.dropped} dropped unseen) over "
                   f"{length:g} s of the track")  # fmt: skip
