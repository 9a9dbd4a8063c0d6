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

Issue 12 changed the closed loop on purpose: every strategy's fleet starts on
the initial (centred) orbit (it started on the strategy's own first orbit),
so the recorded ``paper`` and ``global`` missions no longer apply; the
``centred`` mission (which started there before too), the target and the
parameters recorded then are compared.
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


@pytest.mark.parametrize("name", sorted(golden.PLANS))
def test_plans_are_unchanged(outputs: dict, recorded: dict, name: str) -> None:
    new = outputs["plans"][name]
    old = dict(recorded["plans"][name])
    old["plan_json"], objective = renamed_plan(old["plan_json"])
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
    assert_contains(outputs["montecarlo"][name], old, name)


def test_simulate_is_unchanged(outputs: dict, recorded: dict) -> None:
    old = dict(recorded["simulate"])
    old["strategies"] = {"centred": old["strategies"]["centred"]}
    assert_contains(outputs["simulate"], old, "simulate")
