"""Paired closed-loop evaluation: statistics, pairing, resume, Dask (local and remote)."""

from __future__ import annotations

import contextlib
import json
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import geopandas as gpd
import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner
from conftest import DEFAULT_CRS, DEFAULT_ORIGIN, box_polygons, write_box_city
from geotrack_cli.main import cli
from scipy import stats as sps

from geotrack.batch.cluster import local_cluster
from geotrack.closedloop import SimConfig
from geotrack.config import PlanConfig
from geotrack.errors import InputError
from geotrack.experiments import EvaluationSpec, GeneratedWorld, evaluate
from geotrack.experiments.evaluation.runs import run_part
from geotrack.experiments.evaluation.spec import TIMING_COLUMNS
from geotrack.experiments.stats import mean_interval, paired_difference
from geotrack.outputs import read_manifest
from geotrack.world.open_ground import open_ground_near
from geotrack.world.source import WorldSource

distributed = pytest.importorskip("distributed")

ORIGIN = np.array(DEFAULT_ORIGIN)
BOXES = np.array(
    [[x, y, x + 40.0, y + 40.0, 25.0 + (i % 3) * 10] for i, (x, y) in
     enumerate((x, y) for x in range(-150, 150, 70) for y in range(-150, 150, 70))]
)  # fmt: skip
NAMES = ("centred", "paper", "visibility-volume", "horizon", "oracle", "oracle-path")
CONFIG = PlanConfig(n_uavs=2, altitude_m=80.0, target_speed_mps=12.0, n_ground=100, n_theta=24)


def _source() -> GeneratedWorld:
    gdf = gpd.GeoDataFrame(
        {"height_m": BOXES[:, 4]}, geometry=box_polygons(BOXES[:, :4]), crs=DEFAULT_CRS
    )
    return GeneratedWorld(gdf, "box grid")


def _spec(n_runs: int) -> EvaluationSpec:
    source = _source()
    start = open_ground_near(source.load(), ORIGIN)
    return EvaluationSpec(
        source,
        tuple(start),
        n_runs,
        seed=5,
        strategies=NAMES,
        plan_config=CONFIG,
        sim_config=SimConfig(duration_s=20.0),
    )


def _results(table: pd.DataFrame) -> pd.DataFrame:
    return table.drop(columns=list(TIMING_COLUMNS)).reset_index(drop=True)


@pytest.fixture(scope="module")
def client():
    """Two single-threaded worker processes, shared by the tests of this module."""
    with local_cluster(2) as cluster, distributed.Client(cluster) as c:
        yield c


def test_a_local_cluster_leaves_the_callers_environment_as_it_was(monkeypatch) -> None:
    """Dask's nanny writes the workers' pre-spawn variables into the calling process;
    ``PYTHONWARNINGS=ignore`` there would silence every later subprocess's warnings."""
    monkeypatch.delenv("PYTHONWARNINGS", raising=False)
    before = dict(os.environ)
    with local_cluster(1) as cluster, distributed.Client(cluster) as c:
        workers_setting = c.submit(lambda: os.environ.get("PYTHONWARNINGS")).result()
        assert workers_setting == "ignore"  # the workers stay quiet
        assert dict(os.environ) == before
    assert dict(os.environ) == before


@pytest.fixture(scope="module")
def reference(client, tmp_path_factory):
    """An uninterrupted evaluation of 4 runs."""
    return evaluate(_spec(4), tmp_path_factory.mktemp("reference"), client=client)


def test_intervals_by_hand():
    iv = mean_interval(np.array([1.0, 2.0, 3.0, 4.0]))
    half = sps.t.ppf(0.975, 3) * np.std([1, 2, 3, 4], ddof=1) / 2.0  # 3.182 * 1.291 / 2
    assert iv.mean == 2.5 and iv.n == 4
    assert (iv.low, iv.high) == pytest.approx((2.5 - half, 2.5 + half))
    assert half == pytest.approx(2.054, abs=1e-3)
    one = mean_interval(np.array([0.7]))
    assert one.mean == 0.7 and np.isnan(one.low) and one.to_dict()["ci_low"] is None
    with pytest.raises(ValueError, match="equal lengths"):
        paired_difference(np.ones(3), np.ones(4))


def test_paired_interval_finds_a_known_difference():
    """b is a + 0.03 + small noise; the runs vary far more than the difference."""
    rng = np.random.default_rng(0)
    a = rng.uniform(0.3, 0.9, 20)  # run-to-run spread 0.17
    b = a + 0.03 + rng.normal(0.0, 0.01, 20)
    d = paired_difference(b, a)
    assert d.low < 0.03 < d.high and d.above_zero
    assert d.high - d.low < 0.02
    unpaired = mean_interval(b).low - mean_interval(a).high
    assert unpaired < 0  # the separate intervals overlap: only the pairing resolves it
    # coverage: 95 % intervals contain the true difference in about 95 % of 2000 repeats
    hits = 0
    for _ in range(2000):
        x = rng.uniform(0.3, 0.9, 10)
        y = x + 0.03 + rng.normal(0.0, 0.02, 10)
        iv = paired_difference(y, x)
        hits += iv.low <= 0.03 <= iv.high
    assert 0.935 <= hits / 2000 <= 0.965


def test_runs_are_paired(reference):
    """Every strategy of a run flew the same target track; other runs flew other tracks."""
    t = reference.table
    assert list(t["strategy"]) == list(NAMES) * 4 and list(t["run"]) == sorted(
        [0, 1, 2, 3] * len(NAMES)
    )
    assert (t["status"] == "ok").all()
    per_run = t.groupby("run")["track_digest"].nunique()
    assert (per_run == 1).all()
    assert t.groupby("run")["track_digest"].first().nunique() == 4
    assert list(t.groupby("run")["seed"].first()) == [5, 6, 7, 8]
    doc = json.loads(reference.paths["tracks"].read_text())
    targets: dict[int, list] = {}
    for f in doc["features"]:
        p = f["properties"]
        assert set(p) == {"run", "strategy", "vehicle", "times_s"}
        if p["vehicle"] == "target":
            targets.setdefault(p["run"], []).append(f["geometry"]["coordinates"])
    assert sorted(targets) == [0, 1, 2, 3]
    for coords in targets.values():
        assert len(coords) == len(NAMES)
        assert all(c == coords[0] for c in coords)
    assert targets[0] != targets[1]
    assert len(doc["features"]) == 4 * len(NAMES) * 3  # runs x strategies x (target, 2 UAVs)


def test_worker_rows_equal_a_local_run(reference):
    rows, tracks = run_part(_spec(4), [2])
    want = reference.table[reference.table["run"] == 2].reset_index(drop=True)
    pd.testing.assert_frame_equal(_results(rows), _results(want))
    assert set(tracks["vehicle"]) == {"target", "uav0", "uav1"}


def test_metrics_follow_from_the_table(reference):
    t, m = reference.table, reference.metrics
    assert m["ci_method"].startswith("Student t") and m["n_complete"] == 4
    wide = t.pivot(index="run", columns="strategy", values="fraction_seen")
    for name in NAMES:
        s = m["strategies"][name]
        assert s["reference"] == (name in ("oracle", "oracle-path"))
        iv = mean_interval(wide[name])
        assert s["fraction_seen"]["mean"] == pytest.approx(iv.mean)
        assert s["fraction_seen"]["ci_low"] == pytest.approx(iv.low)
        if name != "centred":
            d = paired_difference(wide[name], wide["centred"])
            assert s["vs_centred"]["mean"] == pytest.approx(d.mean)
            assert s["vs_centred"]["ci_high"] == pytest.approx(d.high)
        times = np.concatenate(list(t.loc[t["strategy"] == name, "replan_times_s"]))
        assert len(times) == 4 * 4  # 20 s / t_opt 5 s per run
        assert s["replan_time_s"]["p95"] == pytest.approx(np.percentile(times, 95))
    c, h, o, p = (wide[k].mean() for k in ("centred", "horizon", "oracle", "oracle-path"))
    assert m["horizon_gap_closed"] == pytest.approx((h - c) / (o - c))
    assert m["gap_closed"]["horizon"]["oracle-path"] == pytest.approx((h - c) / (p - c))
    assert set(m["gap_closed"]) == {"paper", "visibility-volume", "horizon"}
    md = reference.paths["summary"].read_text()
    assert "oracle (upper reference, not flyable)" in md and "Student t" in md
    assert "oracle-path (upper reference, not flyable)" in md
    assert (
        f"horizon closes {100 * (h - c) / (o - c):.0f} % of the gap between centred and oracle"
        in md
    )
    assert reference.paths["plot"].stat().st_size > 10_000
    # one output set: every result, run.json and the checkpoints in the manifest
    names = {f["name"] for f in read_manifest(reference.paths["runs"].parent)["files"]}
    assert {"runs.parquet", "metrics.json", "summary.md", "comparison.png"} <= names
    assert {"tracks.geojson", "run.json", "parts/part-0000000.parquet"} <= names
    assert "parts/tracks-0000003.parquet" in names


def test_resume_after_interruption_equals_uninterrupted(reference, client, tmp_path):
    class Interrupted(Exception):
        pass

    def stop(_path: Path) -> None:
        raise Interrupted

    with pytest.raises(Interrupted):
        evaluate(_spec(4), tmp_path, client=client, on_part=stop)
    done = len(list((tmp_path / "parts").glob("part-*.parquet")))
    assert done == 1 and not (tmp_path / "runs.parquet").exists()
    with pytest.raises(InputError, match="pass resume"):
        evaluate(_spec(4), tmp_path, client=client)
    resumed = evaluate(_spec(4), tmp_path, client=client, resume=True)
    assert resumed.n_computed == 3
    pd.testing.assert_frame_equal(_results(resumed.table), _results(reference.table))
    other = EvaluationSpec(**{**_spec(4).__dict__, "seed": 6})
    with pytest.raises(InputError, match="run.json: the recorded evaluation differs"):
        evaluate(other, tmp_path, client=client, resume=True)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_cli_on_a_separately_started_dask_cluster(tmp_path):
    """``dask scheduler`` and ``dask worker`` as their own processes; the CLI joins them."""
    dask = Path(sys.executable).with_name("dask")
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL}
    procs = [
        subprocess.Popen(
            [str(dask), "scheduler", "--host", "127.0.0.1", "--port", str(port),
             "--no-dashboard"], **quiet
        ),
    ]  # fmt: skip
    try:
        procs.append(
            subprocess.Popen(
                [str(dask), "worker", address, "--nworkers", "1", "--nthreads", "1",
                 "--no-dashboard"], **quiet
            )
        )  # fmt: skip
        with distributed.Client(address, timeout=60) as c:
            c.wait_for_workers(1, timeout=60)
        city = write_box_city(tmp_path, BOXES, out_crs="EPSG:4326")
        out = tmp_path / "out"
        args = ["simulate", "--buildings", str(city), "--runs", "2", "--duration", "10",
                "--uavs", "2", "--altitude", "80", "--n-ground", "80", "--n-theta", "12",
                "--strategies", "centred,horizon", "--scheduler", address, "--json",
                "--out", str(out)]  # fmt: skip
        res = CliRunner().invoke(cli, args, catch_exceptions=False)
        assert res.exit_code == 0, res.output
        doc = json.loads(res.output)
        assert doc["n_complete"] == 2 and set(doc["strategies"]) == {"centred", "horizon"}
        t = pd.read_parquet(out / "runs.parquet")
        assert len(t) == 4 and (t["status"] == "ok").all()
        # the same evaluation in this process gives the same rows
        rows, _ = run_part(
            EvaluationSpec(**{**_spec_from_run_json(out), "n_runs": 2}), [0, 1]
        )  # fmt: skip
        pd.testing.assert_frame_equal(_results(rows), _results(t))
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            with contextlib.suppress(subprocess.TimeoutExpired):
                p.wait(timeout=20)
            if p.poll() is None:
                p.kill()


def _spec_from_run_json(out: Path) -> dict:
    """The spec a CLI evaluation recorded, rebuilt (files World, no roads)."""
    doc = json.loads((out / "run.json").read_text())
    w = doc["world"]
    pc = {k: v for k, v in doc["plan_config"].items() if k != "roads_sha256"}
    sim = doc["simulation"]
    return {
        "world": WorldSource.from_document(w["files"], w["world"], "run.json"),
        "start_xy": tuple(doc["start_xy"]),
        "seed": doc["seed"],
        "strategies": tuple(doc["strategies"]),
        "plan_config": PlanConfig.from_dict(pc),  # the sensor's dict, lists as tuples
        "sim_config": SimConfig(duration_s=sim["duration_s"], dt_s=sim["dt_s"]),
    }


def test_cli_usage_errors(tmp_path):
    city = write_box_city(tmp_path, BOXES, out_crs="EPSG:4326")
    base = ["simulate", "--buildings", str(city), "--duration", "5", "--out", str(tmp_path / "o")]
    for extra, message in [
        (["--resume"], "--resume need --runs"),
        (["--runs", "2", "--gif"], "--gif animates one mission"),
        (["--runs", "2", "--scheduler", "tcp://x:1", "--workers", "2"], "not with --scheduler"),
        (["--runs", "0"], "0 is not in the range"),
    ]:
        res = CliRunner().invoke(cli, base + extra)
        assert res.exit_code == 2, (extra, res.output)
        assert message in res.output and "Traceback" not in res.output


def test_unreachable_scheduler_is_an_input_error(tmp_path):
    spec = _spec(1)
    t0 = time.perf_counter()
    with pytest.raises(InputError, match="cannot connect"):
        evaluate(spec, tmp_path, scheduler=f"tcp://127.0.0.1:{_free_port()}", connect_timeout_s=1)
    assert time.perf_counter() - t0 < 30


def test_a_mission_over_the_memory_budget_is_refused_before_any_run(monkeypatch, tmp_path):
    monkeypatch.setenv("GEOTRACK_MEMORY_BUDGET", "1MB")
    city = write_box_city(tmp_path, BOXES, out_crs="EPSG:4326")
    source = WorldSource.of(buildings=city)
    long = SimConfig(duration_s=86_400.0, dt_s=0.5)  # 172,801 steps x 2 UAVs: ~ 70 MB of logs
    with pytest.raises(InputError, match="time steps fit"):
        EvaluationSpec(source, (0.0, 0.0), 2, plan_config=CONFIG, sim_config=long)
    monkeypatch.setenv("GEOTRACK_MEMORY_BUDGET", "1GB")
    assert EvaluationSpec(source, (0.0, 0.0), 2, plan_config=CONFIG, sim_config=long).n_runs == 2
