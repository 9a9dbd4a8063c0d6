"""``geotrack montecarlo --n-targets K``: K targets per random scenario, planner against split.

Fast: small plans (n_ground 100-300, n_theta 24-36) on an in-process Dask
cluster (threads; the process clusters are exercised by test_montecarlo.py).
The hand-solvable cases are maps without buildings over flat ground, where
every line of sight is clear (no sensor limit): every target is fully seen
whatever the orbit, so the layout alone tells the planner's choice.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner
from conftest import one_error_line
from geotrack_cli.main import cli
from scipy import stats

from geotrack.errors import InputError
from geotrack.experiments.montecarlo import COLUMNS, TIMING_COLUMNS, RunSpec, run_chunk
from geotrack.experiments.montecarlo.run import run_montecarlo
from geotrack.experiments.montecarlo.spec import TARGET_DISTANCE_M, max_scenario_targets
from geotrack.experiments.montecarlo.targets import (
    run_targets_chunk,
    scenario_rows,
    summarise_targets,
    target_columns,
)
from geotrack.experiments.scenarios import random_scenario, scenario_targets

distributed = pytest.importorskip("distributed")

SMALL = {"n_ground": 150, "n_theta": 24}
SPEC = RunSpec(n_scenarios=3, seed=3, n_uavs=2, n_targets=2, config=SMALL)


@pytest.fixture(scope="module")
def cluster():
    """One worker thread in this process, reachable over TCP (for --scheduler too)."""
    with distributed.LocalCluster(
        processes=False, n_workers=1, threads_per_worker=1, protocol="tcp",
        dashboard_address=":0",
    ) as c:  # fmt: skip
        yield c


@pytest.fixture(scope="module")
def client(cluster):
    with distributed.Client(cluster) as c:
        yield c


@pytest.fixture(scope="module")
def reference(client, tmp_path_factory):
    """An uninterrupted K = 2 run, one scenario per task."""
    out = tmp_path_factory.mktemp("ref")
    return run_montecarlo(SPEC, out, client=client, chunk_size=1, progress=False)


def _results(table: pd.DataFrame) -> pd.DataFrame:
    return table.drop(columns=list(TIMING_COLUMNS))


def test_one_target_is_the_paper_run(client, tmp_path):
    """--n-targets 1: the rows of run_chunk (the paper's Monte-Carlo), run.json as before."""
    spec = RunSpec(n_scenarios=2, seed=3, config={"n_ground": 300, "n_theta": 36}, n_targets=1)
    r = run_montecarlo(spec, tmp_path, client=client, progress=False)
    assert list(r.table.columns) == COLUMNS
    direct = run_chunk(RunSpec(n_scenarios=2, seed=3, config=spec.config), [0, 1])
    pd.testing.assert_frame_equal(_results(r.table), _results(direct))
    recorded = json.loads((tmp_path / "run.json").read_text())
    assert sorted(recorded) == ["config", "los", "methods", "n_scenarios", "n_uavs", "seed",
                                "terrain"]  # fmt: skip
    assert "cost_change_pct" in r.summary["groups"][0]


def test_one_target_through_the_fleet_path_sees_what_the_single_plan_sees():
    """plan_fleet with the scenario's one target plans it as plan() does: its fraction seen
    is the paper run's visibility of the optimised orbit."""
    spec = RunSpec(n_scenarios=1, seed=3, config=SMALL)
    (row,) = scenario_rows(random_scenario(3, 1), random_scenario(3, 1).target_xy[None], spec)
    (paper,) = run_chunk(spec, [1]).to_dict("records")
    assert row["status"] == "ok" and row["layout"] == "{0}x1"
    assert row["planner_t0"] == pytest.approx(paper["visibility_optimised"], rel=1e-9)
    assert row["split_t0"] == pytest.approx(paper["visibility_initial"], rel=1e-9)


@pytest.fixture(scope="module")
def open_ground():
    """A scenario without buildings over flat ground (every line of sight clear)."""
    return random_scenario(5, 0, terrain=True, occupancy=(0.0, 0.0), relief_m=0.0)


@pytest.mark.parametrize(
    "apart_m, layout, split_separated",
    # far apart: one UAV each; 50 m: one orbit (split's two 150 m circles 50 m apart cross)
    [(800.0, "{0}x1 {1}x1", True), (50.0, "{0,1}x2", False)],
)
def test_hand_solvable_scenarios(open_ground, apart_m, layout, split_separated):
    spec = RunSpec(n_scenarios=1, n_uavs=2, n_targets=2, methods=("paper", "global"),
                   config={"n_ground": 100, "n_theta": 24})  # fmt: skip
    centre = open_ground.target_xy
    targets = np.array([centre - (apart_m / 2, 0.0), centre + (apart_m / 2, 0.0)])
    rows = scenario_rows(open_ground, targets, spec)
    assert [r["method"] for r in rows] == ["paper", "global"]
    for r in rows:
        assert r["status"] == "ok" and r["layout"] == layout
        assert r["spread_m"] == pytest.approx(apart_m)
        for col in ("planner_t0", "planner_t1", "split_t0", "split_t1", "planner_min"):
            assert r[col] == pytest.approx(1.0, abs=1e-12)
        assert r["gain_mean"] == pytest.approx(0.0, abs=1e-12)
        assert r["split_separated"] is split_separated and r["split_feasible"] is True
    table = pd.DataFrame(rows).reindex(columns=target_columns(2))
    (paper, glob) = summarise_targets(table, spec)["groups"]
    assert paper["gain_mean"]["mean"] == pytest.approx(0.0, abs=1e-12)
    assert paper["layouts"] == {layout: 1} and paper["below_split_mean"] == 0
    assert paper["split_unseparated"] == (0 if split_separated else 1)


def test_k_target_rows_are_the_scenarios_targets(reference):
    t = reference.table
    assert list(t.columns) == target_columns(2)
    assert list(t["index"]) == [0, 1, 2] and (t["status"] == "ok").all()
    for _, row in t.iterrows():
        sc = random_scenario(SPEC.seed, int(row["index"]))
        xy = scenario_targets(sc, 2, TARGET_DISTANCE_M)
        assert row["spread_m"] == pytest.approx(math.dist(xy[0], xy[1]))
        planner = row[["planner_t0", "planner_t1"]].to_numpy(float)
        split = row[["split_t0", "split_t1"]].to_numpy(float)
        assert row["planner_mean"] == pytest.approx(planner.mean())
        assert row["split_min"] == pytest.approx(split.min())
        assert row["gain_mean"] == pytest.approx(planner.mean() - split.mean())
        assert row["planner_mean"] >= row["split_mean"] - 1e-9  # the planner keeps split if best


def test_k_target_summary_is_the_paired_t_interval(reference):
    """summary.json's planner - split recomputed from the table with scipy's t."""
    t = pd.read_parquet(reference.paths["scenarios_parquet"])
    (g,) = json.loads(reference.paths["summary_json"].read_text())["groups"]
    d = (t["planner_mean"] - t["split_mean"]).to_numpy()
    half = stats.t.ppf(0.975, len(d) - 1) * d.std(ddof=1) / math.sqrt(len(d))
    assert g["gain_mean"]["mean"] == pytest.approx(d.mean())
    assert g["gain_mean"]["ci_low"] == pytest.approx(d.mean() - half)
    assert g["gain_mean"]["ci_high"] == pytest.approx(d.mean() + half)
    assert g["planner_min"] == pytest.approx(t["planner_min"].mean())
    for key in ("improvement_png", "time_png"):
        assert reference.paths[key].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "planner - split, mean (95 % CI)" in reference.paths["summary_md"].read_text()


def test_resume_of_a_k_target_run_gives_the_same_table(reference, client, tmp_path):
    out = tmp_path / "run"

    def interrupt(path: Path) -> None:
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_montecarlo(SPEC, out, client=client, chunk_size=1, on_part=interrupt, progress=False)
    assert len(list((out / "parts").glob("part-*.parquet"))) == 1
    resumed = run_montecarlo(SPEC, out, client=client, resume=True, chunk_size=1, progress=False)
    assert resumed.n_computed == SPEC.n_scenarios - 1
    pd.testing.assert_frame_equal(_results(resumed.table), _results(reference.table))
    # the same scenarios computed again from scratch, in one task
    direct = run_targets_chunk(SPEC, [0, 1, 2])
    pd.testing.assert_frame_equal(_results(direct), _results(reference.table))


def test_resume_with_another_number_of_targets_is_refused(reference):
    out = reference.paths["summary_json"].parent
    with pytest.raises(InputError, match=r"differs in n_targets \(3 here, 2 recorded\)"):
        run_montecarlo(RunSpec(n_scenarios=3, seed=3, n_uavs=2, n_targets=3, config=SMALL),
                       out, resume=True)  # fmt: skip
    with pytest.raises(InputError, match=r"differs in n_targets \(1 here, 2 recorded\)"):
        run_montecarlo(RunSpec(n_scenarios=3, seed=3, n_uavs=2, config=SMALL), out, resume=True)


def test_cli_runs_k_targets(cluster, tmp_path):
    out = tmp_path / "mc"
    res = CliRunner().invoke(
        cli,
        ["montecarlo", "--scenarios", "1", "--seed", "3", "--uavs", "2", "--n-targets", "2",
         "--objective", "min", "--set", "n_ground=100", "--set", "n_theta=24", "--json", "--html",
         "--scheduler", cluster.scheduler_address, "--out", str(out)],
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    summary = json.loads(res.stdout)
    assert summary["run"]["n_targets"] == 2 and summary["run"]["objective"] == "min"
    assert pd.read_parquet(out / "scenarios.parquet")["objective"].tolist() == ["min"]
    page = (out / "report.html").read_text(encoding="utf-8")  # the report reads the K-target set
    assert "planner - split, mean (95 % CI)" in page and "improvement.png" in page


@pytest.mark.parametrize(
    "args, message",
    [
        (["--n-targets", "0"], "--n-targets must be an integer >= 1, got 0"),
        (["--n-targets", str(max_scenario_targets() + 1)], "holds at most 765 targets"),
        (["--objective", "min"], "--objective is the fleet's objective over several targets"),
        (["--n-targets", "700"], "--n-targets 700 x n_ground 1000 samples in all"),  # memory
        (["--n-targets", "2", "--set", "shape=racetrack"], "several targets are planned on"),
        (["--n-targets", "two"], "--n-targets"),
    ],
)
def test_cli_bad_inputs_exit_2(tmp_path, monkeypatch, args, message):
    monkeypatch.setenv("GEOTRACK_MEMORY_BUDGET", "4G")  # the default, whatever the environment
    out = tmp_path / "mc"
    res = CliRunner().invoke(cli, ["montecarlo", "--scenarios", "2", *args, "--out", str(out)])
    assert message in one_error_line(res)
    assert not out.exists()


def test_a_map_without_room_for_the_targets_is_a_failed_row(monkeypatch):
    from geotrack.experiments.montecarlo import targets as module

    def no_room(scenario, n_targets, distance_m):
        raise InputError(f"scenario: no room for {n_targets} targets outside the buildings")

    monkeypatch.setattr(module, "scenario_targets", no_room)
    spec = RunSpec(n_scenarios=2, n_targets=3, methods=("paper", "global"), config=SMALL)
    table = run_targets_chunk(spec, [0, 1])
    assert list(table.columns) == target_columns(3)
    assert list(table["status"]) == ["failed"] * 4
    assert table["error"].str.contains("no room for 3 targets").all()
    summary = summarise_targets(table, spec)
    assert [g["n_failed"] for g in summary["groups"]] == [2, 2]
    assert summary["groups"][0]["gain_mean"]["n"] == 0
