"""Outputs of a few fixtures, recorded to check that refactoring changes no behaviour.

``python tests/golden.py`` recomputes them and writes ``tests/data/golden.json``;
``tests/test_golden.py`` recomputes them and compares with that file. The
stored values were written by this script at commit 2e3593e (before the
architecture refactor of issue 10); since then only its imports followed the
modules that moved, and the cost fields renamed by issue 10 are mapped in
``tests/test_golden.py``. Issue 14 changed the missions on purpose (home on
open ground, per-UAV entry points, the commanded airspeed, PX4 conventions):
their digests, and only those, were re-recorded then.

The fixtures (all on the demo city of ``data/`` as it was then, kept in
``tests/data/golden_city/`` since issue 14 gave ``data/`` a new demo city;
target at its central square):

- ``plans``: ``plan.json`` documents (timings removed) of the paper and the
  global method for 1 and 2 UAVs, the paper method with approximate LOS, and
  SHA-256 digests of the other plan outputs (``orbits.geojson``, the QGC
  missions, ``plan.kml``) and of a coarse visibility raster of each orbit;
- ``montecarlo``: the table rows (timings removed) and the summary groups of
  3 random scenarios, 1 UAV (paper, exact and approx) and 2 UAVs (paper and
  global, exact);
- ``simulate``: ``metrics.json`` (timings removed) of a 60 s mission of
  2 UAVs, the strategies of that time (centred, paper, global) with the
  target region capped at 10 s of motion while the target is lost (then the
  only behaviour), on a free walk from the square. Since issue 12 the fleet
  starts on the initial (centred) orbit whatever the strategy, so only the
  ``centred`` mission, which started there before too, is compared
  (``tests/test_golden.py``).
"""

from __future__ import annotations

import hashlib
import json
import math
import sys
from pathlib import Path

import numpy as np

import geotrack
from geotrack.closedloop import SimConfig, simulate
from geotrack.closedloop.walks import free_walk
from geotrack.experiments.montecarlo import TIMING_COLUMNS, RunSpec, run_chunk, summarise
from geotrack.export.kml import plan_kml
from geotrack.export.mission_files import qgc_plan
from geotrack.export.missions import plan_missions
from geotrack.export.plan_json import plan_document
from geotrack.export.plan_outputs import orbits_geojson
from geotrack.maps.raster import MapGrid, SeenOptions
from geotrack.maps.steps import MapSteps
from geotrack.maps.visibility import visibility_map
from geotrack.world.open_ground import orbit_margin_m

HERE = Path(__file__).resolve().parent
GOLDEN = HERE / "data" / "golden.json"
#: The demo city as it was when the values were recorded (data/ holds a new one since issue 14).
DEMO = (
    HERE / "data" / "golden_city" / "demo_city.geojson",
    HERE / "data" / "golden_city" / "demo_dem.tif",
)
TARGET_LONLAT = (-119.05, 40.85)
PLANS = {
    "paper-1": {"method": "paper", "n_uavs": 1},
    "paper-2": {"method": "paper", "n_uavs": 2},
    "global-1": {"method": "global", "n_uavs": 1},
    "global-2": {"method": "global", "n_uavs": 2},
    "paper-approx-1": {"method": "paper", "n_uavs": 1, "los": "approx"},
}
MC_SPECS = {
    "uav1": {"methods": ("paper",), "los": ("exact", "approx"), "n_uavs": 1},
    "uav2": {"methods": ("paper", "global"), "los": ("exact",), "n_uavs": 2},
}
#: Keys of plan.json and metrics.json that time the machine.
TIMING_KEYS = ("timing_s", "replan_time_s", "replan_time_max_s")


def digest(obj: object) -> str:
    """SHA-256 of canonical JSON (or of a string / array's bytes)."""
    if isinstance(obj, np.ndarray):
        data = np.ascontiguousarray(obj).tobytes()
    elif isinstance(obj, str):
        data = obj.encode()
    else:
        data = json.dumps(obj, sort_keys=True).encode()
    return hashlib.sha256(data).hexdigest()


def without_timings(obj: object) -> object:
    """``obj`` with every timing key removed, recursively; NaN as None."""
    if isinstance(obj, dict):
        return {k: without_timings(v) for k, v in obj.items() if k not in TIMING_KEYS}
    if isinstance(obj, list | tuple):
        return [without_timings(v) for v in obj]
    if isinstance(obj, float) and math.isnan(obj):
        return None
    return obj


def plan_outputs(world) -> dict:
    """plan.json and output digests of every fixture plan."""
    target = world.to_local(*TARGET_LONLAT)
    out = {}
    for name, options in PLANS.items():
        p = geotrack.plan(world, target, geotrack.PlanConfig(**options))
        doc = json.loads(json.dumps(plan_document(p)))
        values, _ = visibility_map(
            world,
            MapSteps.of_waypoints(p.orbit.waypoints(24), SeenOptions()),
            MapGrid((*(p.target_xy - 60.0), *(p.target_xy + 60.0)), 10.0),
        )
        out[name] = {
            "plan_json": without_timings(doc),
            "orbits_geojson": digest(orbits_geojson(p, world)),
            "missions": [digest(qgc_plan(plan_missions(p, world), k)) for k in range(p.n_uavs)],
            "kml": digest(plan_kml(p)),
            "visibility": digest(values.astype(np.float64)),
        }
    return out


def montecarlo_outputs() -> dict:
    """Table rows and summary groups of the fixture Monte-Carlo runs."""
    out = {}
    for name, options in MC_SPECS.items():
        spec = RunSpec(n_scenarios=3, seed=5, config={"n_ground": 300}, **options)
        table = run_chunk(spec, [0, 1, 2])
        rows = table.drop(columns=list(TIMING_COLUMNS)).to_dict(orient="records")
        summary = summarise(table, spec)
        groups = [
            {k: v for k, v in g.items() if not k.startswith("time_")} for g in summary["groups"]
        ]
        out[name] = {
            "rows": without_timings(
                [{k: getattr(v, "item", lambda v=v: v)() for k, v in row.items()} for row in rows]
            ),
            "groups": without_timings(groups),
        }
    return out


def simulate_outputs(world) -> dict:
    """metrics.json of the fixture mission."""
    config = geotrack.PlanConfig(n_uavs=2, n_ground=300, seed=0)
    start = np.array(world.to_local(*TARGET_LONLAT))
    rng = np.random.default_rng(config.seed)
    track = free_walk(
        world, start, 60.0, config.target_speed_mps, rng, margin_m=orbit_margin_m(world, config)
    )
    sim_config = SimConfig(duration_s=60.0, max_lost_s=10.0)
    sim = simulate(world, track, config, sim_config, ("centred", "paper", "global"))
    return without_timings(json.loads(json.dumps(sim.metrics())))


def compute() -> dict:
    """Every fixture output."""
    world = geotrack.World.from_files(*DEMO)
    return {
        "plans": plan_outputs(world),
        "montecarlo": montecarlo_outputs(),
        "simulate": simulate_outputs(world),
    }


if __name__ == "__main__":
    GOLDEN.parent.mkdir(exist_ok=True)
    GOLDEN.write_text(json.dumps(compute(), indent=1, sort_keys=True) + "\n")
    print(f"wrote {GOLDEN} ({GOLDEN.stat().st_size:,} bytes)", file=sys.stderr)
