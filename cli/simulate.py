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
from geotrack.closedloop.config import check_targets_shape, shape_ignored_message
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


def parse_target_strategies(text: str) -> tuple[str, ...]:
    """The strategies after several targets, ``split`` first; :class:`click.BadParameter` if
    unknown (:func:`geotrack.closedloop.targets_mission.target_strategies`)."""
    from geotrack.closedloop.targets_mission import target_strategies
    from geotrack.errors import InputError

    try:
        return target_strategies([s.strip() for s in text.split(",") if s.strip()])
    except InputError as exc:
        raise click.BadParameter(str(exc), param_hint="'--strategies'") from None


def check_targets_options(
    targets_file: Path | None,
    n_targets: int | None,
    target_track: Path | None,
    track_speed: float | None,
    target: str | None,
    gif: bool,
) -> None:
    """The usage errors of ``--targets`` / ``--n-targets`` (exit 2)."""
    if targets_file is not None and n_targets is not None:
        raise click.UsageError("give --targets (tracks) or --n-targets (generated), not both")
    if track_speed is not None and targets_file is None:
        raise click.UsageError("--track-speed needs --targets (or --target-track)")
    if target_track is not None:
        raise click.UsageError("--target-track is one target; --targets takes several tracks")
    if targets_file is not None and target is not None:
        raise click.UsageError("--target starts generated motion; --targets has its own starts")
    if gif:
        raise click.UsageError(
            "--gif animates one target; with several targets --html plays them back (report.html)"
        )


def _several_targets(
    world: World,
    map_source: WorldSource,
    out: Path,
    folder: OutputFolder | None,
    config: PlanConfig,
    sim_config: SimConfig,
    names: tuple[str, ...],
    motion: dict[str, Any],
    runs: dict[str, Any],
) -> tuple[dict, dict[str, Path]]:
    """Several targets: one mission into ``folder``
    (:func:`~geotrack.closedloop.targets_mission.simulate_targets`, written by
    :func:`~geotrack.closedloop.targets_outputs.write_targets_outputs`) or, with
    ``runs["n_runs"]``, the paired evaluation on Dask
    (:func:`~geotrack.experiments.evaluation.targets.evaluate_targets`).

    ``motion``: ``targets_file``, ``n_targets``, ``roads``, ``track_speed``, ``target``,
    ``duration``, ``start``; ``runs``: ``n_runs``, ``scheduler``, ``n_workers``, ``resume``,
    ``inputs``. Returns ``metrics.json`` and the files written.
    """
    from geotrack.closedloop.targets_mission import simulate_targets, targets_motion
    from geotrack.closedloop.targets_outputs import write_targets_outputs

    roads, target, start = motion["roads"], motion["target"], motion["start"]
    network = map_road_network(roads, world) if roads is not None else None
    config = config.replace(target_model="roads" if network is not None else "paper", roads=network)
    begin = None if target is None else target_xy(world, target, None)
    ids, tracks, length = targets_motion(
        world, config, targets_file=motion["targets_file"], n_targets=motion["n_targets"],
        start_xy=begin, roads=network, track_speed_mps=motion["track_speed"],
        duration_s=motion["duration"],
    )  # fmt: skip
    launch = None if start is None else target_xy(world, start, None)
    sim_config = dataclasses.replace(
        sim_config,
        duration_s=float(length),
        start_xy=None if launch is None else (float(launch[0]), float(launch[1])),
    )
    if runs["n_runs"]:
        from geotrack.experiments.evaluation.targets import (
            TargetsEvaluationSpec,
            evaluate_targets,
        )

        first = tracks[0].position(0.0)
        spec = TargetsEvaluationSpec(
            map_source, (float(first[0]), float(first[1])), len(ids), runs["n_runs"],
            seed=config.seed, strategies=names, plan_config=config, sim_config=sim_config,
            track_file=None if motion["targets_file"] is None else str(motion["targets_file"]),
            track_speed_mps=motion["track_speed"],
        )  # fmt: skip
        result = evaluate_targets(
            spec, out, scheduler=runs["scheduler"], n_workers=runs["n_workers"],
            resume=runs["resume"], inputs=runs["inputs"], progress=progress_enabled(),
        )  # fmt: skip
        metrics, paths = result.metrics, result.paths
    else:
        assert folder is not None  # one mission: its folder was entered by the caller
        with activity(f"simulating {len(names)} strategies after {len(ids)} targets"):
            sim = simulate_targets(world, ids, tracks, config, sim_config, names)
        metrics, paths = sim.metrics(), write_targets_outputs(sim, world, folder)
    return metrics, paths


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
@click.option(
    "--targets",
    "targets_file",
    type=EXISTING_FILE,
    help="Several targets: their tracks (GeoJSON LineStrings or GPX tracks, an 'id' each; "
    "timestamps or --track-speed). Strategies: split (the baseline, always flown), assign, "
    "and the single-target ones flown by groups.",
)
@click.option(
    "--n-targets",
    type=click.IntRange(min=1),
    help="Several targets: K generated walks that start together (10 m apart from --target) "
    "and split.",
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
    targets_file: Path | None,
    n_targets: int | None,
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
    several = targets_file is not None or n_targets is not None
    if several:
        check_targets_options(targets_file, n_targets, target_track, track_speed, target, gif)
    else:
        check_motion_options(roads, target_track, track_speed, target)
    if n_runs is None and (scheduler or n_workers or resume):
        raise click.UsageError("--scheduler, --workers and --resume need --runs")
    if scheduler is not None and n_workers is not None:
        raise click.UsageError("--workers sizes the local cluster; not with --scheduler")
    if n_runs is not None and gif:
        raise click.UsageError("--gif animates one mission; not with --runs")
    names = parse_target_strategies(strategies) if several else parse_strategies(strategies)
    # every option checked before anything is read; the radii searched respect the aircraft's turn
    config = PlanConfig(**options, turn_radius_m=turn_radius)
    check_resources(config)
    if several:
        check_targets_shape(config.shape)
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
    if targets_file is not None:
        inputs["targets"] = targets_file
    with contextlib.ExitStack() as stack:
        folder = None if n_runs else stack.enter_context(OutputFolder(out, inputs=inputs))
        world, _ = load_world(map_source)
        if several:
            motion = {
                "targets_file": targets_file, "n_targets": n_targets, "roads": roads,
                "track_speed": track_speed, "target": target, "duration": duration,
                "start": start,
            }  # fmt: skip
            runs = {"n_runs": n_runs, "scheduler": scheduler, "n_workers": n_workers,
                    "resume": resume, "inputs": inputs}  # fmt: skip
            metrics, paths = _several_targets(
                world, map_source, out, folder, config, sim_config, names, motion, runs
            )
            stack.close()  # the mission's set written as a whole before its page joins it
            if html:
                paths["report"] = _write_report(out, world)
            if as_json:
                echo_json(metrics)
            else:
                click.echo(paths["summary"].read_text(encoding="utf-8").rstrip())
                click.echo(f"wrote    {listing(list(paths.values()), out)}")
            return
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
