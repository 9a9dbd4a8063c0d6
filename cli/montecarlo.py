"""``geotrack montecarlo``: the paper's Monte-Carlo on a local or remote Dask cluster."""

from __future__ import annotations

from pathlib import Path
from typing import cast

import click
from geotrack_cli.console import echo_json, progress_enabled, quiet_option
from geotrack_cli.options import html_option, json_option, out_option
from geotrack_cli.planner_options import sensor_options

from geotrack.config import LOS_MODES, METHODS, LosMode, Method
from geotrack.planner.fleet_result import OBJECTIVES, Objective


def _csv(ctx: click.Context, param: click.Parameter, value: str) -> tuple[str, ...]:
    """Click callback: ``"a, b"`` -> ``("a", "b")`` (the run checks the values)."""
    return tuple(v.strip() for v in value.split(",") if v.strip())


def _settings(ctx: click.Context, param: click.Parameter, values: tuple[str, ...]) -> dict:
    """``("n_ground=300", ...)`` -> ``{"n_ground": 300}``, typed like the PlanConfig (or
    Sensor) default."""
    from geotrack.config import PlanConfig
    from geotrack.sensor import Sensor

    defaults, sensor = PlanConfig(), Sensor()
    out = {}
    for item in values:
        key, sep, text = item.partition("=")
        key = key.strip()
        where = sensor if hasattr(sensor, key) else defaults
        if not sep or not hasattr(where, key):
            raise click.BadParameter(
                f"{item!r}: expected FIELD=VALUE with a PlanConfig or Sensor field"
            )
        default = getattr(where, key)
        kind = float if default is None else type(default)
        if kind not in (int, float, str):
            raise click.BadParameter(f"{item!r}: {key} cannot be set from the command line")
        try:
            out[key] = kind(text.strip())
        except ValueError:
            raise click.BadParameter(f"{item!r}: {text!r} is not a {kind.__name__}") from None
    return out


@click.command("montecarlo")
@click.option(
    "--scenarios",
    "n_scenarios",
    type=click.IntRange(min=1),
    required=True,
    help="Number of random scenarios (the paper: 1000).",
)
@click.option(
    "--seed",
    type=click.IntRange(min=0),
    default=0,
    show_default=True,
    help="Run seed; scenario i is a pure function of (seed, i).",
)
@click.option(
    "--uavs",
    "n_uavs",
    type=click.IntRange(min=1),
    default=1,
    show_default=True,
    help="UAVs sharing the orbit.",
)
@click.option(
    "--n-targets",
    "n_targets",
    type=int,
    default=1,
    show_default=True,
    help="Targets per scenario: the scenario's own and K - 1 more 30-400 m from it on open "
    "ground; K > 1 plans each scenario with the assignment planner against split.",
)
@click.option(
    "--objective",
    type=click.Choice(OBJECTIVES),
    help="With --n-targets > 1: maximise the mean or the minimum of the fraction of each "
    "target's region seen [default: mean].",
)
@click.option(
    "--methods",
    default="paper",
    show_default=True,
    metavar="LIST",
    callback=_csv,
    help=f"Optimisers, comma-separated: {','.join(METHODS)}.",
)
@click.option(
    "--los",
    default="exact",
    show_default=True,
    metavar="LIST",
    callback=_csv,
    help=f"Line-of-sight models, comma-separated: {','.join(LOS_MODES)}.",
)
@click.option("--terrain", is_flag=True, help="Random smooth terrain under the buildings.")
@click.option(
    "--scheduler",
    metavar="ADDRESS",
    help="Run on this Dask scheduler (tcp://host:8786) instead of a local cluster.",
)
@click.option(
    "--workers",
    "n_workers",
    type=click.IntRange(min=1),
    help="Worker processes of the local cluster [default: the CPU count].",
)
@click.option(
    "--chunk",
    "chunk_size",
    type=click.IntRange(min=1),
    help="Scenarios per Dask task [default: about 4 tasks per worker, at most 25].",
)
@click.option(
    "--set",
    "settings",
    multiple=True,
    metavar="FIELD=VALUE",
    callback=_settings,
    help="Set a planner parameter (PlanConfig or Sensor field) on every scenario, e.g. "
    "--set n_ground=300 or --set unknown=open; repeatable.",
)
@sensor_options()
@click.option(
    "--resume",
    is_flag=True,
    help="Continue the run in --out: skip the scenarios already checkpointed.",
)
@out_option(
    help="Output folder (run.json, parts/, scenarios.parquet/.csv, summary.*, *.png, "
    "manifest.json)."
)
@html_option
@json_option
@quiet_option
def montecarlo(
    n_scenarios: int,
    seed: int,
    n_uavs: int,
    n_targets: int,
    objective: Objective | None,
    methods: tuple[str, ...],
    los: tuple[str, ...],
    terrain: bool,
    scheduler: str | None,
    n_workers: int | None,
    chunk_size: int | None,
    settings: dict,
    sensor_changes: dict,
    resume: bool,
    out: Path,
    html: bool,
    as_json: bool,
) -> None:
    """Plan N random paper-like scenarios on Dask and compare with the paper's table.

    Every scenario is generated and planned on a worker for each method and
    LOS mode; finished chunks are checkpointed under OUT/parts/ so that
    --resume after an interruption loses nothing. Writes OUT/scenarios.parquet
    and .csv, OUT/summary.json and .md (the paper's numbers beside
    geotrack's) and OUT/improvement.png, OUT/time.png; prints summary.md (or
    summary.json with --json). --html adds report.html (the tables and plots).

    With --n-targets K > 1 every scenario has K targets, planned for the
    --uavs UAVs by the assignment planner (--objective) and by the split
    baseline; the table has each target's fraction seen, their mean and
    minimum, planner - split, and the summary the paired 95 % CIs.
    """
    if scheduler is not None and n_workers is not None:
        raise click.UsageError("--workers sizes the local cluster; not with --scheduler")
    if objective is not None and n_targets == 1:
        raise click.UsageError("--objective is the fleet's objective over several targets; "
                               "give --n-targets > 1")  # fmt: skip
    from geotrack.experiments.montecarlo import RunSpec, run_montecarlo  # deferred: Dask, Open3D

    spec = RunSpec(
        n_scenarios=n_scenarios,
        seed=seed,
        n_uavs=n_uavs,
        methods=cast("tuple[Method, ...]", methods),  # RunSpec checks the values
        los=cast("tuple[LosMode, ...]", los),
        terrain=terrain,
        config=tuple({**settings, **sensor_changes}.items()),
        n_targets=n_targets,
        objective=objective or OBJECTIVES[0],
    )
    result = run_montecarlo(
        spec,
        out,
        scheduler=scheduler,
        n_workers=n_workers,
        resume=resume,
        chunk_size=chunk_size,
        progress=progress_enabled(),
    )
    if html:
        from geotrack.report.page import write_report

        result.paths["report"] = write_report(out)
    if as_json:
        echo_json({**result.summary, "paths": result.paths})
    else:
        click.echo(result.paths["summary_md"].read_text(encoding="utf-8"))
