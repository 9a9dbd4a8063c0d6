"""Diagnostic: is pursuit's gap to ``oracle-path`` the prediction's or the search's?

On the same paired runs as ``bench_tracking.py`` (run ``i``: seed ``i``, the same target
track for every strategy; 2 UAVs, the sensor range ``--range``), flies ``horizon``,
``pursuit``, ``pursuit-truth`` — pursuit's own search with the target's true future
positions as its only particle (``Pursuit(truth=track)``: not a strategy a user can fly)
— and ``oracle-path``. If pursuit-truth is close to oracle-path, prediction is what
pursuit lacks; if not, the search and its scoring are.

Per strategy it prints the mean fraction of time seen, the losses per minute *seen*
(how often a seen target is lost: "keeping"), the mean loss length (s: how long
re-acquiring takes), the median and p95 wall time of the replans (ms, the loop's
``plan_time_s``, every mission's first replan left out: it builds the fans and grids),
the share of the UAVs' flown time closer to an obstacle than the planned clearance
(``time_below_clearance_s``), and per map the paired differences to pursuit with 95 % CIs.
The runs are spread over ``--workers`` processes.

``--receding 30,60,120`` flies as well ``oracle-path`` re-planned every ``t_opt`` over only the
next H seconds of the true future, from the fleet's state then
(``OraclePathConfig(receding_s=H)``, labelled ``oracle-path-Hs``; a diagnostic, not flyable):
what a receding-horizon search over H seconds would see with a perfect prediction; ``Hc``:
the same, each replan keeping the previous paths up to their next lattice node and planning
on from it (``receding_commit``, labelled ``oracle-path-Hs-commit``). Those rows also give
their paired difference to pursuit-truth.

``--variants LABEL=JSON ...`` flies, instead of pursuit-truth and oracle-path, pursuit
with :class:`~geotrack.closedloop.strategies.pursuit.PursuitConfig` fields overridden
(JSON lists as tuples), each paired against pursuit's defaults: an A/B of a change on
the same target tracks; with ``--truth`` those variants fly with the target's true future
as their only particle instead, each paired against pursuit-truth: an A/B of the search
alone; ``--grid-margin M`` flies the variants with the airspace grid's margin
(:func:`~geotrack.closedloop.airspace.grid_margin`, m) set to M (0: a cell free when its
centre clears, ``oracle-path``'s rule). ``--seed0`` shifts the runs' seeds (run ``i``: seed
``seed0 + i``), so that a change chosen on some seeds is measured on others.

Run: ``.venv/bin/python benchmarks/diag_pursuit.py [--maps dense,nyc] [--runs 4]
[--duration 120] [--range 400] [--workers 2] [--seed0 0]
[--receding 30,60,120c] [--variants 'long={"horizon_s": 45}' ...] [--truth]
[--grid-margin 0]``
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path
from unittest import mock

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_tracking import mission_setup  # noqa: E402

from geotrack.closedloop import FixedWing, SimConfig, airspace, strategies  # noqa: E402
from geotrack.closedloop.loop import simulate  # noqa: E402
from geotrack.closedloop.metrics import loss_durations  # noqa: E402
from geotrack.closedloop.setup import default_start, target_motion  # noqa: E402
from geotrack.closedloop.strategies.oracle_path import (  # noqa: E402
    OraclePath,
    OraclePathConfig,
)
from geotrack.closedloop.strategies.pursuit import Pursuit, PursuitConfig  # noqa: E402
from geotrack.experiments.stats import paired_difference  # noqa: E402
from geotrack.io.roads import RoadNetwork  # noqa: E402

#: The strategies flown, with pursuit-truth flown as ``pursuit`` with the true track.
FLOWN = ("horizon", "pursuit", "pursuit-truth", "oracle-path")


Job = tuple[str, float | None, int, float, dict[str, dict], tuple[str, ...], bool, float | None]
#: One strategy's figures in one run: fraction seen, losses per seen minute, mean loss
#: (s), the wall times of its replans but the first (s), and the share of the UAVs' flown
#: time closer to an obstacle than the planned clearance (``time_below_clearance_s``).
Figures = tuple[float, float, float, np.ndarray, float]


def one_run(job: Job) -> dict[str, Figures]:
    """:data:`Figures` of every strategy in one run (with ``variants``, label ->
    PursuitConfig overrides: horizon, pursuit and those, or with ``truth`` pursuit-truth and
    those flown on the true future; with ``receding``, oracle-path over those receding
    windows too, :func:`receding_configs`)."""
    name, max_range, i, duration, variants, receding, truth, margin = job
    _, world, config = mission_setup(name, max_range)
    cfg = config.replace(seed=i)
    sim = SimConfig(duration_s=duration, aircraft=FixedWing(cfg.airspeed_mps))
    track = target_motion(
        world,
        default_start(world),
        duration,
        cfg,
        np.random.default_rng(i),
        roads=cfg.roads if isinstance(cfg.roads, RoadNetwork) else None,
    )
    out = {}
    windows = receding_configs(receding)
    for label in flown(variants, receding, truth):
        # pursuit-truth and the variants are pursuit, the receding windows oracle-path
        strategy = "oracle-path" if label in windows else label
        strategy = strategy if strategy in ("horizon", "oracle-path") else "pursuit"
        if label in windows:
            oc = windows[label]
            factory = {"oracle-path": lambda w, c, s, t, oc=oc: OraclePath(w, c, s, t, oc)}
        elif label == "pursuit-truth":
            factory = {"pursuit": lambda w, c, s, t: Pursuit(w, c, s, truth=t)}
        elif label in variants:
            pc = variant_config(variants[label])
            factory = {
                "pursuit": lambda w, c, s, t, pc=pc: Pursuit(
                    w, c, s, config=pc, truth=t if truth else None
                )
            }
        else:
            factory = {}
        grid = airspace.grid_margin
        if margin is not None and label in variants:
            grid = fixed_margin(margin)
        with (
            mock.patch.dict(strategies.REGISTRY, factory),
            mock.patch.object(airspace, "grid_margin", grid),
        ):
            run = simulate(world, track, cfg, sim, (strategy,)).runs[strategy]
        seen = run.seen_any
        losses = loss_durations(seen, sim.dt_s)
        seen_min = max(float(seen.mean()) * duration / 60.0, 1e-9)
        out[label] = (
            float(seen.mean()),
            len(losses) / seen_min,
            float(np.mean(losses)) if len(losses) else 0.0,
            np.asarray(run.plan_time_s[1:], float),
            float(run.below_clearance_s.sum()) / (len(run.below_clearance_s) * duration),
        )
    return out


def flown(
    variants: dict[str, dict], receding: tuple[str, ...] = (), truth: bool = False
) -> tuple[str, ...]:
    """The labels flown: :data:`FLOWN` with the receding windows before oracle-path, or
    horizon, pursuit and the variants, or (``truth``) pursuit-truth and the variants."""
    if variants:
        return ("pursuit-truth", *variants) if truth else ("horizon", "pursuit", *variants)
    return (*FLOWN[:-1], *receding_configs(receding), FLOWN[-1])


def receding_configs(specs: tuple[str, ...]) -> dict[str, OraclePathConfig]:
    """Label -> OraclePathConfig of each receding window: ``"60"`` re-planned over 60 s
    from the fleet's state, ``"60c"`` from the previous paths' next node."""
    out = {}
    for spec in specs:
        commit = spec.endswith("c")
        h = float(spec.rstrip("c"))
        label = f"oracle-path-{h:g}s" + ("-commit" if commit else "")
        out[label] = OraclePathConfig(receding_s=h, receding_commit=commit)
    return out


def fixed_margin(margin_m: float):  # type: ignore[no-untyped-def]
    """A stand-in for :func:`~geotrack.closedloop.airspace.grid_margin` that gives
    ``margin_m`` (m) whatever the cell and spacing."""
    return lambda cell_m, spacing_m=0.0: float(margin_m)


def variant_config(overrides: dict) -> PursuitConfig:
    """PursuitConfig with ``overrides`` (field -> value; lists become tuples)."""
    fields = {k: tuple(v) if isinstance(v, list) else v for k, v in overrides.items()}
    return replace(PursuitConfig(), **fields)


def mission_arguments(ap: argparse.ArgumentParser) -> None:
    """The missions' options: ``--maps``, ``--runs``, ``--duration``, ``--range``, ``--seed0``."""
    ap.add_argument("--maps", default="dense,nyc")
    ap.add_argument("--runs", type=int, default=4)
    ap.add_argument("--duration", type=float, default=120.0)
    ap.add_argument("--range", default="400", help="sensor range (m), 'none' = unlimited")
    ap.add_argument("--seed0", type=int, default=0, help="run i flies seed seed0 + i")


def main() -> None:
    """Fly the runs and print the table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    mission_arguments(ap)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--variants", nargs="*", default=[], help="LABEL=JSON PursuitConfig fields")
    ap.add_argument("--truth", action="store_true", help="the variants fly on the true future")
    ap.add_argument(
        "--grid-margin", type=float, default=None, help="the variants' airspace grid margin (m)"
    )
    ap.add_argument("--receding", default="", help="oracle-path's receding windows (s), e.g. 30,60")
    args = ap.parse_args()
    receding = tuple(h for h in args.receding.split(",") if h)
    variants = {v.split("=", 1)[0]: json.loads(v.split("=", 1)[1]) for v in args.variants}
    max_range = None if args.range == "none" else float(args.range)
    print(f"load {os.getloadavg()[0]:.1f}")
    print(
        "| map | strategy | fraction seen | losses / seen min | mean loss (s) "
        "| replan p50 / p95 (ms) | below clearance (% of UAV time) | − pursuit "
        "| − pursuit-truth |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    with ProcessPoolExecutor(args.workers) as pool:
        for name in args.maps.split(","):
            jobs = [
                (
                    name,
                    max_range,
                    args.seed0 + i,
                    args.duration,
                    variants,
                    receding,
                    args.truth,
                    args.grid_margin,
                )
                for i in range(args.runs)
            ]
            runs = list(pool.map(one_run, jobs))
            for label in flown(variants, receding, args.truth):
                v = np.array([r[label][:3] for r in runs])
                ms = 1000 * np.concatenate([r[label][3] for r in runs])
                p50, p95 = np.percentile(ms, [50, 95]) if len(ms) else (np.nan, np.nan)
                print(
                    f"| {name} | {label} | {v[:, 0].mean():.3f} | {v[:, 1].mean():.2f} "
                    f"| {v[:, 2].mean():.1f} | {p50:.0f} / {p95:.0f} "
                    f"| {100 * np.mean([r[label][4] for r in runs]):.1f} "
                    f"| {paired(runs, label, 'pursuit')} "
                    f"| {paired(runs, label, 'pursuit-truth')} |",
                    flush=True,
                )
    print(f"load {os.getloadavg()[0]:.1f}")


def paired(runs: list[dict[str, Figures]], label: str, base: str) -> str:
    """``label`` − ``base`` in fraction seen, mean [95 % CI] over the paired runs ("–" for
    ``base`` itself or when it was not flown)."""
    if label == base or base not in runs[0]:
        return "–"
    d = paired_difference(
        np.array([r[label][0] for r in runs]), np.array([r[base][0] for r in runs])
    ).to_dict()
    if d["ci_low"] is None:  # one run: no interval
        return f"{d['mean']:+.3f}"
    return f"{d['mean']:+.3f} [{d['ci_low']:+.3f}, {d['ci_high']:+.3f}]"


if __name__ == "__main__":
    main()
