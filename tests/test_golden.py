"""The fixture outputs of ``tests/golden.py`` equal those recorded before the refactor.

``tests/data/golden.json`` was written by ``python tests/golden.py`` at commit
2e3593e (before issue 10's refactor). Every value recorded there must be
reproduced exactly (floats bit for bit); keys the code has added since are
allowed (plan.json keys are added, never renamed).

Issue 10 renamed costs for what they are (:func:`renamed` maps the recorded
values to their names now):

- ``plan.json`` ``cost`` is always the paper's cost: the recorded ``cost_eq23``
  (for the global method the recorded ``cost`` was the joint cost, which
  ``cost_joint`` and ``visibility`` still carry, unchanged);
- ``objective`` became ``{centre, phases, los}``: the recorded string was the
  fleet's score (``"eq23"`` or ``"joint"``);
- Monte-Carlo rows and summary groups: ``cost_initial`` / ``cost_optimised``
  became ``cost_eq23_*``; for the global method they were joint costs, which
  no longer exist as table columns (``visibility`` carries them), so they and
  their change are not compared there.

Issue 11 changed two behaviours on purpose (:func:`without_issue11`
removes the values they change; everything else must still match):

- the initial orbit is the same for every method, its UAVs evenly spaced
  (before, its phases were each method's best phases on the centred orbit):
  the initial costs and visibility of plans and Monte-Carlo rows of two or
  more UAVs, their changes and gains, and the KML (which states the
  visibility) differ;
- a move of the centre that does not lower the fleet's cost is not made: the
  closed loop's ``paper`` strategy (two UAVs, whose step 1 optimises UAV 0
  alone) flies other orbits.

Issue 12 changed the closed loop on purpose: every strategy's fleet starts on
the initial (centred) orbit (it started on the strategy's own first orbit),
so the recorded ``paper`` and ``global`` missions no longer apply; the
``centred`` mission (which started there before too), the target and the
parameters recorded then are compared.

Issue 27 changed the global search on purpose (pattern steps down to 4 m, not 2 m; paired
evaluation in benchmarks/README.md):
:func:`without_issue27` removes what the global plans' orbit decides (centre, phases,
optimised costs, profile, visibility, missions, maps, step-1 and search counts) and the
global Monte-Carlo rows' centre shift and optimised visibility; their initial orbit and
everything else must still match.

Issue 25 named UAV 0's QGroundControl mission like every other UAV's
(``mission-uav0.plan``, was ``mission.plan``): :func:`renamed_files` maps the
recorded name.
"""

from __future__ import annotations

import json

import golden
import pytest

pytestmark = pytest.mark.slow  # plans, Monte-Carlo and a mission of the demo city


@pytest.fixture(scope="module")
def outputs() -> dict:
    return golden.compute()


@pytest.fixture(scope="module")
def recorded() -> dict:
    return json.loads(golden.GOLDEN.read_text())


def assert_contains(new: object, old: object, where: str = "") -> None:
    """Every value of ``old`` is in ``new`` at the same place, exactly."""
    if isinstance(old, dict):
        assert isinstance(new, dict), where
        for key, value in old.items():
            assert key in new, f"{where}/{key} is missing"
            assert_contains(new[key], value, f"{where}/{key}")
    elif isinstance(old, list):
        assert isinstance(new, list) and len(new) == len(old), where
        for i, (a, b) in enumerate(zip(new, old, strict=True)):
            assert_contains(a, b, f"{where}[{i}]")
    else:
        assert new == old, f"{where}: {new!r} != recorded {old!r}"


def renamed_plan(doc: dict) -> tuple[dict, str]:
    """A recorded plan.json under issue 10's names, and its recorded objective string."""
    doc = dict(doc)
    doc["cost"] = doc["cost_eq23"]
    return doc, doc.pop("objective")


def renamed_files(recorded: dict) -> dict:
    """A recorded plan fixture with UAV 0's mission under issue 25's name."""
    return json.loads(json.dumps(recorded).replace('"mission.plan"', '"mission-uav0.plan"'))


def renamed_rows(rows: list[dict]) -> list[dict]:
    """Recorded table rows or summary groups under issue 10's names."""
    out = []
    for row in rows:
        row = dict(row)
        for old in ("cost_initial", "cost_optimised", "cost_initial_mean", "cost_optimised_mean"):
            if old in row:
                value = row.pop(old)
                if row["method"] == "paper":
                    row[old.replace("cost_", "cost_eq23_")] = value
        if row["method"] == "global":  # a joint-cost change before; eq. 23 now
            row.pop("cost_change_pct", None)
            row.pop("cost_change_pct_mean", None)
        out.append(row)
    return out


#: Monte-Carlo columns (rows and summary groups) of the initial orbit, and those derived from it.
INITIAL_COLUMNS = ("cost_eq23_initial", "cost_change_pct", "visibility_initial", "visibility_gain")


def without_issue11(kind: str, recorded: dict, n_uavs: int = 1) -> dict:
    """A recorded fixture (of ``n_uavs`` UAVs for a Monte-Carlo run) without the values
    issue 11 changed on purpose (module docstring)."""
    out = json.loads(json.dumps(recorded))
    if kind == "plan" and out["plan_json"]["n_uavs"] > 1:
        del out["kml"]
        for key in ("cost", "cost_eq23", "cost_joint", "visibility"):
            del out["plan_json"][key]["initial"]
    if kind == "montecarlo" and n_uavs > 1:
        for row in out["rows"] + out["groups"]:
            for key in [k for k in row if k.startswith(INITIAL_COLUMNS)]:
                del row[key]
    if kind == "simulate":
        del out["strategies"]["paper"]
    return out


#: What the global search's orbit decides in a plan fixture (issue 27, module docstring).
ISSUE27_FILES = ("kml", "missions", "orbits_geojson", "visibility")
ISSUE27_PLAN_KEYS = (
    "centre", "centre_shift_m", "e_worst_deg", "line_search_steps", "n_evaluations",
    "n_segments", "profile", "phases_deg", "vehicles",
)  # fmt: skip
#: Monte-Carlo columns (rows and summary groups) the global search's orbit decides.
ISSUE27_COLUMNS = ("centre_shift_m", "visibility_optimised", "phases_deg")


def without_issue27(kind: str, recorded: dict) -> dict:
    """A recorded fixture without the values issue 27 changed on purpose (module
    docstring): the global method's orbit and what follows from it."""
    out = json.loads(json.dumps(recorded))
    if kind == "plan" and out["plan_json"]["method"] == "global":
        for key in ISSUE27_FILES:
            out.pop(key, None)
        doc = out["plan_json"]
        for key in ISSUE27_PLAN_KEYS:
            doc.pop(key, None)
        for key in ("cost", "cost_eq23", "cost_joint", "visibility"):
            doc[key].pop("optimised", None)
    if kind == "montecarlo":
        for row in out["rows"] + out["groups"]:
            if row["method"] == "global":
                for key in [k for k in row if k.startswith(ISSUE27_COLUMNS)]:
                    del row[key]
    return out


@pytest.mark.parametrize("name", sorted(golden.PLANS))
def test_plans_are_unchanged(outputs: dict, recorded: dict, name: str) -> None:
    new = outputs["plans"][name]
    old = renamed_files(recorded["plans"][name])
    old["plan_json"], objective = renamed_plan(old["plan_json"])
    old = without_issue27("plan", without_issue11("plan", old))
    assert_contains(new, old, name)
    doc = new["plan_json"]
    fleet = objective if doc["n_uavs"] > 1 else None
    centre = "eq11" if doc["method"] == "paper" else objective
    assert doc["objective"] == {"centre": centre, "phases": fleet, "los": doc["los"]}
    assert doc["cost"]["definition"] == ("eq11" if doc["n_uavs"] == 1 else "eq23")


@pytest.mark.parametrize("name", sorted(golden.MC_SPECS))
def test_montecarlo_is_unchanged(outputs: dict, recorded: dict, name: str) -> None:
    old = recorded["montecarlo"][name]
    old = {"rows": renamed_rows(old["rows"]), "groups": renamed_rows(old["groups"])}
    old = without_issue27(
        "montecarlo", without_issue11("montecarlo", old, golden.MC_SPECS[name]["n_uavs"])
    )
    assert_contains(outputs["montecarlo"][name], old, name)


def test_simulate_is_unchanged(outputs: dict, recorded: dict) -> None:
    old = without_issue11("simulate", recorded["simulate"])
    old["strategies"] = {"centred": old["strategies"]["centred"]}  # issue 12 (docstring)
    assert_contains(outputs["simulate"], old, "simulate")


def test_the_initial_orbit_is_the_same_for_every_method(outputs: dict) -> None:
    plans = {name: outputs["plans"][name]["plan_json"] for name in ("paper-2", "global-2")}
    paper, glob = plans["paper-2"], plans["global-2"]
    for key in ("cost", "cost_eq11", "cost_eq23", "cost_joint", "visibility"):
        assert paper[key]["initial"] == glob[key]["initial"], key
    assert paper["initial_orbit"] == glob["initial_orbit"]
    assert paper["initial_orbit"]["phases_deg"] == [0.0, 180.0]
    rows = outputs["montecarlo"]["uav2"]["rows"]
    for index in {row["index"] for row in rows}:
        mine = [row for row in rows if row["index"] == index]
        assert len({(row["cost_eq23_initial"], row["visibility_initial"]) for row in mine}) == 1
