"""``geotrack replan``: make a plan again from its ``plan.json`` alone.

A thin layer: read the plan (:func:`geotrack.export.plan_json.read_plan_json`), re-open
the input files it records (:meth:`geotrack.world.source.WorldSource.checked`, the
map's, and :meth:`geotrack.export.plan_inputs.PlanInputs.checked_files`, the plan's:
refused when one is missing or has changed, ``--coverage`` included), rebuild
its options (the World's, the full PlanConfig with its sensor and unknown
policy, the mission's, the road tolerance) and plan again with
:func:`geotrack_cli.plan.run_plan`, for the plan's target, into ``--out``.
The same seed gives the same plan; ``--seed`` draws another.
"""

from __future__ import annotations

from pathlib import Path

import click
from geotrack_cli.console import quiet_option
from geotrack_cli.options import EXISTING_FILE, SEED, json_option, out_option
from geotrack_cli.plan import run_plan

from geotrack.export.plan_inputs import PlanInputs
from geotrack.export.plan_json import plan_target, read_plan_json


@click.command("replan")
@click.argument("plan_file", metavar="PLAN_JSON", type=EXISTING_FILE)
@click.option("--seed", type=SEED, help="Seed of the new plan [default: the plan's].")
@out_option("geotrack-replan")
@json_option
@quiet_option
def replan(plan_file: Path, seed: int | None, out: Path, as_json: bool) -> None:
    """Plan again from PLAN_JSON alone: its inputs, options, target and missions.

    The input files are re-opened from the paths the plan records and
    checked against their recorded size and SHA-256 (exit 2 naming a file
    that is missing or has changed). Writes the same set of files as 'geotrack
    plan' into --out.
    """
    name = str(plan_file)
    doc = read_plan_json(plan_file)
    recorded = PlanInputs.from_document(doc, name)
    target = plan_target(doc, name)
    options = recorded.config(name, **({} if seed is None else {"seed": seed})).options()
    target_model = options.pop("target_model")
    mission = recorded.mission_config(name)
    roads = recorded.road_options(name)
    world = recorded.world.checked(name)
    files = recorded.checked_files(name)
    run_plan(
        world,
        out,
        options,
        target,
        target_crs=doc["crs"],
        roads=files.get("roads"),
        no_fly=files.get("no_fly"),
        target_model=target_model,
        mission=mission,
        **roads,
        basemap=files.get("basemap"),
        plan_file=plan_file,
        as_json=as_json,
    )
