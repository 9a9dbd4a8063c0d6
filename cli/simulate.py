"""``geotrack simulate``: closed-loop tracking of a moving target, strategy against strategy.

A thin layer: check and lock the output folder, load the World (shared
``world_options``), set up the target's motion
(:mod:`geotrack.closedloop.setup`: a free random walk, a random drive on
``--roads``, or ``--target-track``), the :class:`~geotrack.config.PlanConfig`
(shared ``plan_options``, without ``--method``: ``--strategies`` chooses the
optimisers) and the :class:`~geotrack.closedloop.SimConfig`; then either one
mission (:func:`geotrack.closedloop.simulate`, written with
:func:`geotrack.closedloop.write_outputs`) or, with ``--runs N``, the paired
evaluation on Dask (:func:`geotrack.closedloop.evaluate`).
"""

from __future__ import annotations

import contextlib
import dataclasses
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import click
from geotrack_cli.console import (
    activity,
    echo_json,
    frame_counter,
    progress,
    progress_enabled,
    quiet_option,
    warn,
)
from geotrack_cli.map_options import load_world, world_options
from geotrack_cli.options import (
    EXISTING_FILE,
    flight_options,
    html_option,
    json_option,
    out_option,
    target_option,
)
from geotrack_cli.params import finite
from geotrack_cli.plan import target_xy
from geotrack_cli.planner_options import plan_options, shape_options

from geotrack.closedloop import (
    DEFAULT_STRATEGIES,
    STRATEGIES,
    SimConfig,
    Simulation,
    simulate,
    write_outputs,
)
from geotrack.closedloop.config import shape_ignored_message
from geotrack.closedloop.flight import FixedWing
from geotrack.closedloop.setup import (
    DEFAULT_DURATION_S,
    default_start,
    map_road_network,
    mission_length,
    target_motion,
)
from geotrack.closedloop.summary import simulation_summary_lines
from geotrack.config import PlanConfig
from geotrack.limits import MAX_AIRSPEED_MPS, MAX_DURATION_S, MAX_SIM_STEPS
from geotrack.outputs import OutputFolder, listing
from geotrack.planner.checks import check_resources
from geotrack.world.source import WorldSource

if TYPE_CHECKING:
    from geotrack.io.tracks import TargetTrack
    from geotrack.world import World


def parse_strategies(text: str) -> tuple[str, ...]:
    """``"centred,paper"`` -> ``("centred", "paper")``; :class:`click.BadParameter` if unknown."""
    names = tuple(s.strip() for s in text.split(",") if s.strip())
    bad = [s for s in names if s not in STRATEGIES]
    if bad or not names:
        raise click.BadParameter(
            f"{bad[0] if bad else text!r} is not a strategy; choose from {', '.join(STRATEGIES)}",
            param_hint="'--strategies'",
        )
    return names


def format_summary(sim: Simulation, files: list[Path], out: Path) -> str:
    """One line per strategy (:func:`geotrack.closedloop.summary.simulation_summary_lines`),
    then the files written into ``out`` (:func:`geotrack.outputs.listing`)."""
    rows = simulation_summary_lines(sim.metrics())
    return "\n".join([*rows, f"wrote    {listing(files, out)}"])


def _write_report(out: Path, world: World) -> Path:
    """``report.html`` of the output set just written (``geotrack.report.page.write_report``)."""
    from geotrack.report.page import write_report

    with activity("writing report.html"):
        return write_report(out, world)


def motion_options(command: Callable) -> Callable:
    """Decorator adding the target's motion: ``--roads``, ``--target-track``, ``--track-speed``,
    ``--target`` and ``--duration`` (``simulate``, ``sim-target``; see :func:`mission_motion`)."""
    decorators = [
        click.option("--roads", type=EXISTING_FILE,
                     help="Road lines (GIS file or OSM highways): drive on them."),
        click.option("--target-track", type=EXISTING_FILE,
                     help="Target track: GeoJSON LineString or GPX (timestamps, or "
                          "--track-speed)."),
        click.option("--track-speed", type=finite(0, MAX_AIRSPEED_MPS, min_open=True),
                     metavar="MPS",
                     help="Constant speed (m/s) along --target-track (ignores its timestamps)."),
        target_option(required=False,
                      help="Start of the target [default: open ground nearest the map centre]; "
                           "once."),
        click.option("--duration", type=finite(0, MAX_DURATION_S, min_open=True), metavar="S",
                     help=f"Mission length (s) [default: the track's, else "
                          f"{DEFAULT_DURATION_S:g}]; at most {MAX_DURATION_S:g} s and "
                          f"{MAX_SIM_STEPS:,} steps of --dt."),
    ]  # fmt: skip
    for add in reversed(decorators):
        command = add(command)
    return command


def check_motion_options(
    roads: Path | None, target_track: Path | None, track_speed: float | None, target: str | None
) -> None:
    """The usage errors of :func:`motion_options` (exit 2)."""
    if roads is not None and target_track is not None:
        raise click.UsageError("give --roads or --target-track, not both")
    if target is not None and target_track is not None:
        raise click.UsageError("--target starts generated motion; --target-track has its own start")
    if track_speed is not None and target_track is None:
        raise click.UsageError("--track-speed needs --target-track")


def mission_motion(
    world: World,
    config: PlanConfig,
    roads: Path | None,
    target_track: Path | None,
    track_speed: float | None,
    target: str | None,
    duration: float | None,
) -> tuple[PlanConfig, tuple[float, float], TargetTrack, float]:
    """The target's motion the options of :func:`motion_options` give.

    Returns
    -------
    (PlanConfig, (float, float), TargetTrack, float)
        The config with its target model (roads or the paper's disc), the start
        of generated motion (m), the track and the mission length (s).
    """
    network = map_road_network(roads, world) if roads is not None else None
    config = config.replace(target_model="roads" if network is not None else "paper", roads=network)
    x, y = target_xy(world, target, None) if target is not None else default_start(world)
    begin = (float(x), float(y))
    track = target_motion(
        world,
        begin,
        duration or DEFAULT_DURATION_S,
        config,
        roads=network,
        track_file=target_track,
        track_speed_mps=track_speed,
    )
    return config, begin, track, mission_length(duration, track, from_file=target_track is not None)


@click.command("simulate")
@world_options
@motion_options
@click.option(
    "--strategies",
    default=",".join(DEFAULT_STRATEGIES),
    show_default=True,
    help="Comma-separated strategies: centred, paper, global, visibility-volume, horizon, "
    "pursuit (free-form paths), oracle and oracle-path (upper references that know the "
    "target's future; not flyable; oracle-path, slow, only when named).",
)
@flight_options()
@click.option(
    "--motion-aware",
    is_flag=True,
    help="Plan on samples half of which lie ahead along the observed motion.",
)
@click.option("--gif", is_flag=True, help="Also write animation.gif (one mission only).")
@click.option(
    "--start",
    metavar="LON,LAT",
    help="Launch point of the UAVs (at the orbit altitude) [default: on the initial orbit].",
)
@click.option(
    "--runs",
    "n_runs",
    type=click.IntRange(min=1),
    help="Paired evaluation: N target motions (run i: seed + i), every strategy on each, on "
    "Dask; writes runs.parquet, metrics.json (means, 95 % CIs, paired differences vs "
    "centred), summary.md, comparison.png, tracks.geojson.",
)
@click.option(
    "--scheduler",
    metavar="ADDRESS",
    help="With --runs: run on this Dask scheduler (tcp://host:8786) instead of a local cluster.",
)
@click.option(
    "--workers",
    "n_workers",
    type=click.IntRange(min=1),
    help="With --runs: worker processes of the local cluster [default: the CPU count].",
)
@click.option(
    "--resume",
    is_flag=True,
    help="With --runs: continue the evaluation in --out, skipping checkpointed runs.",
)
@plan_options(exclude=("method",))
@shape_options(turn_radius=False)
@out_option("geotrack-simulate")
@html_option
@json_option
@quiet_option
def simulate_command(
    map_source: WorldSource,
    roads: Path | None,
    target_track: Path | None,
    track_speed: float | None,
    target: str | None,
    duration: float | None,
    strategies: str,
    wind: tuple[float, float],
    turn_radius: float,
    climb_rate: float,
    dt_s: float,
    motion_aware: bool,
    gif: bool,
    start: str | None,
    n_runs: int | None,
    scheduler: str | None,
    n_workers: int | None,
    resume: bool,
    out: Path,
    html: bool,
    as_json: bool,
    **options: Any,
) -> None:
    """Fly whole missions against a moving target and compare strategies.

    The UAVs start on the orbit centred on the target (or at --start); every
    --t-opt seconds each strategy replans from its own observations of the
    target; fixed-wing UAVs fly onto the orbit (Lyapunov guidance, phase
    keeping); the true line of sight is ray cast every --dt. One mission writes
    into --out: metrics.json, tracks.geojson (EPSG:4326, z AMSL, times_s per
    vertex), comparison.png (and animation.gif with --gif). With --runs N, N
    paired missions on Dask: runs.parquet, metrics.json, summary.md,
    comparison.png, tracks.geojson (with a run property). --html adds
    report.html: the tracks played back over the 3-D map, the tables. --shape
    (docs/shapes.md): centred, paper and global plan that loiter shape at every
    replan and fly it by path following; the other strategies ignore it (one warning).
    """
    check_motion_options(roads, target_track, track_speed, target)
    if n_runs is None and (scheduler or n_workers or resume):
        raise click.UsageError("--scheduler, --workers and --resume need --runs")
    if scheduler is not None and n_workers is not None:
        raise click.UsageError("--workers sizes the local cluster; not with --scheduler")
    if n_runs is not None and gif:
        raise click.UsageError("--gif animates one mission; not with --runs")
    names = parse_strategies(strategies)
    # every option checked before anything is read; the radii searched respect the aircraft's turn
    config = PlanConfig(**options, turn_radius_m=turn_radius)
    check_resources(config)
    ignored = shape_ignored_message(names, config.shape)
    if ignored is not None:  # the strategies that do not plan orbits fly what they choose
        warn(ignored)
    sim_config = SimConfig(
        duration_s=duration or DEFAULT_DURATION_S,
        dt_s=dt_s,
        wind_xy=wind,
        motion_aware=motion_aware,
        aircraft=FixedWing(config.airspeed_mps, turn_radius, climb_rate),
    )
    inputs = {**map_source.file_paths(), "roads": roads, "target_track": target_track}
    with contextlib.ExitStack() as stack:
        folder = None if n_runs else stack.enter_context(OutputFolder(out, inputs=inputs))
        world, _ = load_world(map_source)
        config, begin, track, length = mission_motion(
            world, config, roads, target_track, track_speed, target, duration
        )
        launch = None if start is None else target_xy(world, start, None)
        sim_config = dataclasses.replace(
            sim_config,
            duration_s=length,
            start_xy=None if launch is None else (float(launch[0]), float(launch[1])),
        )
        if n_runs:
            from geotrack.experiments.evaluation.run import evaluate  # deferred: Dask
            from geotrack.experiments.evaluation.spec import EvaluationSpec

            spec = EvaluationSpec(
                map_source,
                begin,
                n_runs,
                seed=config.seed,
                strategies=names,
                plan_config=config,
                sim_config=sim_config,
                track_file=None if target_track is None else str(target_track),
                track_speed_mps=track_speed,
            )
            result = evaluate(
                spec,
                out,
                scheduler=scheduler,
                n_workers=n_workers,
                resume=resume,
                inputs=inputs,
                progress=progress_enabled(),
            )
            if html:
                result.paths["report"] = _write_report(out, world)
            for message in result.metrics.get("warnings", []):
                warn(message)
            if as_json:
                echo_json(result.metrics)
            else:
                click.echo(result.paths["summary"].read_text(encoding="utf-8").rstrip())
                click.echo(f"wrote    {listing(result.paths.values(), out)}")
            return
        assert folder is not None  # one mission: its folder was entered above
        with progress(total=round(length * len(names)), desc="simulating") as bar:

            def advance(seconds: float) -> None:  # strategies run one after the other
                bar.update(seconds)
                bar.set_description(
                    f"simulating {names[min(int(bar.n // length), len(names) - 1)]}"
                )

            sim = simulate(world, track, config, sim_config, names, progress=advance)
        with progress(desc="writing the animation" if gif else "writing outputs") as bar:
            files = write_outputs(sim, world, folder, animation=gif, progress=frame_counter(bar))
    if html:
        files["report"] = _write_report(out, world)
    for message in sim.metrics()["warnings"]:
        warn(message)
    if as_json:
        echo_json(sim.metrics())
    else:
        click.echo(format_summary(sim, list(files.values()), out))
