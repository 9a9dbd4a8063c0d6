"""The Monte-Carlo on a real dask.distributed LocalCluster: results, resume, dead workers."""

from __future__ import annotations

import json
import math
import os
import signal
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner
from geotrack_cli.main import cli

from geotrack.errors import GeotrackWarning, InputError
from geotrack.experiments.montecarlo import (
    COLUMNS,
    PAPER,
    TIMING_COLUMNS,
    RunSpec,
    chunk_indices,
    default_chunk_size,
    local_cluster,
    run_montecarlo,
    summarise,
)
from geotrack.experiments.scenarios import random_scenario
from geotrack.planner import plan

pytestmark = pytest.mark.slow  # a Dask cluster of two worker processes

distributed = pytest.importorskip("distributed")

SMALL = {"n_ground": 300, "n_theta": 36}  # small plans: the machinery is under test
SPEC = RunSpec(n_scenarios=8, seed=3, config=SMALL)  # paper method, exact LOS, 1 UAV


@pytest.fixture(scope="module")
def client():
    """Two single-threaded worker processes, shared by the tests of this module."""
    with local_cluster(2) as cluster, distributed.Client(cluster) as c:
        yield c


def test_local_workers_keep_glibc_adaptive_malloc(client):
    # Dask's MALLOC_TRIM_THRESHOLD_ would fix glibc's mmap threshold (a page-faulted
    # mapping per large array); the workers start without it, Dask's config is untouched
    import dask

    envs = client.run(lambda: os.environ.get("MALLOC_TRIM_THRESHOLD_"))
    assert len(envs) == 2 and set(envs.values()) == {None}
    assert "MALLOC_TRIM_THRESHOLD_" in dask.config.get("distributed.nanny.pre-spawn-environ")


@pytest.fixture(scope="module")
def reference(client, tmp_path_factory):
    """An uninterrupted run of SPEC, one scenario per task."""
    return run_montecarlo(SPEC, tmp_path_factory.mktemp("ref"), client=client, chunk_size=1)


def _results(table: pd.DataFrame) -> pd.DataFrame:
    """The columns that do not depend on the machine's speed."""
    return table.drop(columns=list(TIMING_COLUMNS))


def test_reference_run_outputs(reference):
    t = reference.table
    assert list(t.columns) == COLUMNS
    assert list(t["index"]) == list(range(SPEC.n_scenarios))
    assert (t["status"] == "ok").all()
    # one UAV: the fleet's eq. 23 is UAV 0's eq. 11
    assert (t["cost_eq23_optimised"] == t["cost_eq11_optimised"]).all()
    assert (t["cost_eq11_optimised"] <= t["cost_eq11_initial"]).all()  # eq. 20 stops when worse
    assert (t["cost_eq11_optimised"] < t["cost_eq11_initial"]).any()  # and it did move somewhere
    for key in ("scenarios_parquet", "scenarios_csv", "summary_json", "summary_md"):
        assert reference.paths[key].is_file()
    for key in ("improvement_png", "time_png"):
        assert reference.paths[key].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    out = reference.paths["summary_md"].parent
    assert not list((out / "parts").glob(".*")), "temporary part files left behind"
    assert len(list((out / "parts").glob("part-*.parquet"))) == SPEC.n_scenarios
    # the CSV holds the same table
    csv = pd.read_csv(reference.paths["scenarios_csv"], dtype={"phases_deg": str})
    assert np.allclose(csv["cost_eq23_optimised"], t["cost_eq23_optimised"])
    assert list(csv["phases_deg"]) == list(t["phases_deg"])


def test_worker_rows_equal_a_local_plan(reference):
    """What a worker computed is the plan of scenario (seed, index) made here."""
    row = reference.table.iloc[5]
    s = random_scenario(SPEC.seed, 5)
    p = plan(s.world(), s.target_xy, s.config.replace(**SMALL, method="paper", los="exact"))
    for cost in ("cost_eq11_initial", "cost_eq11_optimised", "cost_eq23_initial"):
        assert row[cost] == pytest.approx(getattr(p, cost), rel=1e-12)
    assert row["cost_eq23_optimised"] == pytest.approx(p.cost_eq23_optimised, rel=1e-12)
    assert row["visibility_optimised"] == pytest.approx(p.visibility_optimised, rel=1e-12)
    shift = math.dist(p.centre_xy, p.target_xy)
    assert row["centre_shift_m"] == pytest.approx(shift, rel=1e-9, abs=1e-9)
    assert row["n_buildings"] == len(s.buildings)
    ci, co = p.cost_eq23_initial, p.cost_eq23_optimised
    assert row["cost_change_pct"] == pytest.approx(100 * (co - ci) / ci)


def test_summary_matches_the_table(reference):
    """summary.json recomputed from scenarios.parquet, independently."""
    t = pd.read_parquet(reference.paths["scenarios_parquet"])
    s = json.loads(reference.paths["summary_json"].read_text())
    (g,) = s["groups"]
    ok = t[t["status"] == "ok"]
    ci = ok["cost_eq23_initial"].to_numpy()
    co = ok["cost_eq23_optimised"].to_numpy()
    tm = ok["plan_time_s"].to_numpy()
    assert g["n_scenarios"] == SPEC.n_scenarios and g["n_failed"] == 0
    assert g["cost_eq23_initial_mean"] == pytest.approx(ci.sum() / len(ci))
    assert g["cost_eq23_optimised_mean"] == pytest.approx(co.sum() / len(co))
    assert g["cost_eq11_initial_mean"] == g["cost_eq23_initial_mean"]  # one UAV
    assert g["cost_change_pct"] == pytest.approx(100 * (co.sum() - ci.sum()) / ci.sum())
    assert g["cost_change_pct_mean"] == pytest.approx(np.mean(100 * (co - ci) / ci))
    assert g["time_mean_s"] == pytest.approx(tm.mean())
    assert g["time_sd_s"] == pytest.approx(np.sqrt(((tm - tm.mean()) ** 2).sum() / (len(tm) - 1)))
    assert (g["time_min_s"], g["time_max_s"]) == (tm.min(), tm.max())
    gain = ok["visibility_optimised"] - ok["visibility_initial"]
    assert g["visibility_gain_mean"] == pytest.approx(gain.mean())
    assert s["paper"] == PAPER
    md = reference.paths["summary_md"].read_text()
    for text in ("13,470", "12,974", "-3.68", "2.570", "1.430", "0.670", "9.730"):
        assert text in md
    assert "not comparable" in md
    assert f"{g['cost_change_pct']:+.2f}" in md


def test_summary_by_hand():
    """Two scenarios 100 -> 90 and 300 -> 290: mean 200 -> 190, -5 %; per-scenario mean."""
    rows = []
    for i, (ci, co, t) in enumerate([(100.0, 90.0, 1.0), (300.0, 290.0, 3.0)]):
        rows.append(
            {
                "index": i,
                "method": "paper",
                "los": "exact",
                "status": "ok",
                "cost_eq11_initial": ci,
                "cost_eq11_optimised": co,
                "cost_eq23_initial": ci,
                "cost_eq23_optimised": co,
                "cost_change_pct": 100 * (co - ci) / ci,
                "plan_time_s": t,
                "visibility_initial": 0.5,
                "visibility_optimised": 0.6,
                "visibility_gain": 0.1,
                "centre_shift_m": 10.0,
            }
        )
    rows.append({**rows[0], "index": 2, "status": "failed", "cost_eq23_initial": np.nan})
    g = summarise(pd.DataFrame(rows), RunSpec(n_scenarios=3))["groups"][0]
    assert g["cost_eq23_initial_mean"] == 200.0 and g["cost_eq23_optimised_mean"] == 190.0
    assert g["cost_change_pct"] == pytest.approx(-5.0)
    assert g["cost_change_pct_mean"] == pytest.approx((-10.0 - 10.0 / 3.0) / 2.0)
    assert g["time_mean_s"] == 2.0 and g["time_sd_s"] == pytest.approx(math.sqrt(2.0))
    assert g["n_scenarios"] == 3 and g["n_failed"] == 1


def test_all_methods_and_los_modes(client, tmp_path):
    tiny = {"n_ground": 150, "n_theta": 24, "n_roof": 300, "n_ground_sub": 30, "n_roof_sub": 60}
    spec = RunSpec(
        n_scenarios=2, seed=1, methods=("paper", "global"), los=("exact", "approx"), config=tiny
    )
    r = run_montecarlo(spec, tmp_path, client=client)
    t = r.table
    assert len(t) == 2 * 4
    assert list(zip(t["index"], t["method"], t["los"], strict=True)) == [
        (i, m, los) for i in range(2) for m in ("global", "paper") for los in ("approx", "exact")
    ]
    assert (t["status"] == "ok").all()
    # eq. 20 moves the centre only while the cost improves: with the exact model (the
    # one the costs are measured with) the paper's orbit is never worse than the centred
    pe = t[(t["method"] == "paper") & (t["los"] == "exact")]
    assert (pe["cost_eq11_optimised"] <= pe["cost_eq11_initial"]).all()
    assert [(g["method"], g["los"]) for g in r.summary["groups"]] == [
        ("paper", "exact"),
        ("paper", "approx"),
        ("global", "exact"),
        ("global", "approx"),
    ]
    md = r.paths["summary_md"].read_text()
    for label in ("paper / exact", "paper / approx", "global / exact", "global / approx"):
        assert f"geotrack {label}" in md


def test_resume_after_interruption_equals_uninterrupted(reference, client, tmp_path):
    """Interrupt a run (Ctrl-C) right after its first checkpoint, then resume: same table.

    Deterministic: the interrupt comes from the checkpoint callback, so exactly one
    chunk is checkpointed, whatever the speed of the machine.
    """
    out = tmp_path / "run"

    def interrupt(path: Path) -> None:
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_montecarlo(SPEC, out, client=client, chunk_size=1, on_part=interrupt)
    assert len(list((out / "parts").glob("part-*.parquet"))) == 1
    assert sorted(p.name for p in out.iterdir()) == ["parts", "run.json"]  # no results yet
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]  # no staging folder, no lock
    # a half-written part (temporary name) must be ignored
    (out / "parts" / ".part-0000007-x.parquet").write_bytes(b"PAR1 truncated")
    resumed = run_montecarlo(SPEC, out, client=client, resume=True, chunk_size=1)
    assert resumed.n_computed == SPEC.n_scenarios - 1
    pd.testing.assert_frame_equal(_results(resumed.table), _results(reference.table))
    manifest = json.loads((out / "manifest.json").read_text())
    names = {f["name"] for f in manifest["files"]}
    assert len([n for n in names if n.startswith("parts/part-")]) == SPEC.n_scenarios
    assert {"run.json", "scenarios.parquet", "summary.md"} <= names
    assert not (out / "parts" / ".part-0000007-x.parquet").exists()  # not carried over


def test_resume_over_a_damaged_part_recomputes_its_scenarios(reference, client, tmp_path):
    """A truncated part (issue 26: ArrowInvalid, exit 1 before) is named in one warning,
    its scenarios planned again, and the table is the uninterrupted run's."""
    out = tmp_path / "run"
    run_montecarlo(SPEC, out, client=client, chunk_size=4)
    part = out / "parts" / "part-0000004.parquet"
    part.write_bytes(part.read_bytes()[:100])
    with pytest.warns(GeotrackWarning, match="part-0000004.parquet: unreadable"):
        resumed = run_montecarlo(SPEC, out, client=client, resume=True, chunk_size=4)
    assert resumed.n_computed == 4
    pd.testing.assert_frame_equal(_results(resumed.table), _results(reference.table))


def test_cli_interrupted_says_so_and_exits_130(tmp_path, monkeypatch):
    import geotrack.experiments.montecarlo

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(geotrack.experiments.montecarlo, "run_montecarlo", interrupted)
    r = CliRunner().invoke(cli, ["montecarlo", "--scenarios", "2", "--out", str(tmp_path / "o")])
    assert r.exit_code == 130 and r.stderr == "geotrack: interrupted\n"


def test_cli_on_an_existing_scheduler(reference, client, tmp_path):
    """``geotrack montecarlo --scheduler ADDRESS --json`` runs on that cluster."""
    args = ["montecarlo", "--scenarios", "3", "--seed", "3", "--json", "--out", str(tmp_path)]
    args += [f"--set={k}={v}" for k, v in SMALL.items()]
    r = CliRunner().invoke(cli, [*args, "--scheduler", client.scheduler.address])
    assert r.exit_code == 0, r.output
    doc = json.loads(r.output)
    assert doc["machine"].startswith("2 Dask worker(s)")
    (g,) = doc["groups"]
    ref = reference.table.iloc[:3]
    mean = ref["cost_eq23_optimised"].mean()
    assert g["cost_eq23_optimised_mean"] == pytest.approx(mean, rel=1e-12)
    t = pd.read_parquet(tmp_path / "scenarios.parquet")
    pd.testing.assert_frame_equal(_results(t), _results(ref))


def test_resume_extends_a_run(reference, client, tmp_path):
    """Resuming with more scenarios computes only the new ones."""
    first = run_montecarlo(RunSpec(n_scenarios=3, seed=3, config=SMALL), tmp_path, client=client)
    more = run_montecarlo(SPEC, tmp_path, client=client, resume=True)
    assert first.n_computed == 3 and more.n_computed == 5
    pd.testing.assert_frame_equal(_results(more.table), _results(reference.table))


def test_killed_worker_loses_no_scenario(reference, client, tmp_path):
    """SIGKILL a worker that is planning: the scheduler re-runs its task elsewhere."""
    pids = client.run(os.getpid)
    killed = []

    def kill_busy_worker(_part: Path) -> None:
        if killed:
            return
        busy = [w for w, tasks in client.processing().items() if tasks and w in pids]
        if busy:
            os.kill(pids[busy[0]], signal.SIGKILL)
            killed.append(busy[0])

    r = run_montecarlo(SPEC, tmp_path, client=client, chunk_size=1, on_part=kill_busy_worker)
    assert killed, "no busy worker was killed"
    assert list(r.table["index"]) == list(range(SPEC.n_scenarios))
    pd.testing.assert_frame_equal(_results(r.table), _results(reference.table))


def _fake_checkpoint(out: Path, spec: RunSpec) -> None:
    """``out`` as a run of ``spec`` that checkpointed scenario 0."""
    from geotrack.outputs.atomic import write_json

    (out / "parts").mkdir(parents=True)
    pd.DataFrame({"index": [0]}).to_parquet(out / "parts" / "part-0000000.parquet")
    write_json(out / "run.json", spec.to_dict())


def test_out_dir_guards(tmp_path):
    _fake_checkpoint(tmp_path, RunSpec(n_scenarios=5, seed=1))
    with pytest.raises(InputError, match="pass resume to continue") as info:
        run_montecarlo(RunSpec(n_scenarios=5, seed=1), tmp_path)
    assert info.value.params == ("resume", "out_dir")
    with pytest.raises(InputError, match=r"run.json: the recorded run differs in seed \(2 here, 1"):
        run_montecarlo(RunSpec(n_scenarios=5, seed=2), tmp_path, resume=True)
    with pytest.raises(InputError, match="run.json.*differs"):
        run_montecarlo(
            RunSpec(n_scenarios=5, seed=1, config={"n_theta": 12}), tmp_path, resume=True
        )
    (tmp_path / "run.json").unlink()
    with pytest.raises(InputError, match="run.json: not a Monte-Carlo run"):
        run_montecarlo(RunSpec(n_scenarios=5, seed=1), tmp_path, resume=True)


def test_unreachable_scheduler_leaves_no_guard(tmp_path):
    """A run that never started writes nothing (no run.json, no folder) and blocks nothing."""
    for _ in range(2):
        with pytest.raises(InputError, match="scheduler tcp://127.0.0.1:1: cannot connect"):
            run_montecarlo(
                RunSpec(n_scenarios=1),
                tmp_path / "out",
                scheduler="tcp://127.0.0.1:1",
                connect_timeout_s=0.5,
            )
        assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    "args, message",
    [
        (["--scenarios", "2", "--methods", "paper,simplex"], "--methods"),
        (["--scenarios", "0"], "--scenarios"),
        (["--scenarios", "2", "--los", ""], "--los"),
        (["--scenarios", "2", "--set", "bogus=1"], "--set"),
        (["--scenarios", "2", "--set", "n_ground=many"], "--set"),
        (["--scenarios", "2", "--set", "no_fly=1"], "--set"),
        (["--scenarios", "2", "--scheduler", "tcp://127.0.0.1:1", "--workers", "2"], "--workers"),
    ],
)
def test_cli_bad_input_exits_2(tmp_path, args, message):
    r = CliRunner().invoke(cli, ["montecarlo", *args, "--out", str(tmp_path)])
    assert r.exit_code == 2
    assert message in r.output and "Traceback" not in r.output


def test_cli_existing_run_needs_resume(tmp_path):
    _fake_checkpoint(tmp_path, RunSpec(n_scenarios=2))
    r = CliRunner().invoke(cli, ["montecarlo", "--scenarios", "2", "--out", str(tmp_path)])
    assert r.exit_code == 2
    assert "pass --resume to continue that run, or another --out" in r.output


def test_chunks():
    assert chunk_indices(range(7), 3) == [[0, 1, 2], [3, 4, 5], [6]]
    assert default_chunk_size(1000, 2) == 25 and default_chunk_size(16, 2) == 2
    assert default_chunk_size(3, 8) == 1


def test_spec_validation():
    with pytest.raises(InputError, match="methods paper,paper is not a list of distinct"):
        RunSpec(n_scenarios=1, methods=("paper", "paper"))
    with pytest.raises(InputError, match="n_scenarios must be an integer >= 1, got 0"):
        RunSpec(n_scenarios=0)
