"""The paired evaluation after several targets on Dask: rows, pairing, intervals by hand."""

from __future__ import annotations

import json

import geopandas as gpd
import numpy as np
import pandas as pd
import pytest
from conftest import DEFAULT_CRS, DEFAULT_ORIGIN, box_polygons
from scipy import stats as sps

from geotrack.batch.cluster import local_cluster
from geotrack.closedloop import SimConfig
from geotrack.config import PlanConfig
from geotrack.errors import InputError
from geotrack.experiments import GeneratedWorld
from geotrack.experiments.evaluation.spec import load_world
from geotrack.experiments.evaluation.targets import (
    TargetsEvaluationSpec,
    evaluate_targets,
    fly_target_runs,
)
from geotrack.world.open_ground import open_ground_near

distributed = pytest.importorskip("distributed")

BOXES = np.array(
    [[x, y, x + 40.0, y + 40.0, 25.0 + (i % 3) * 10] for i, (x, y) in
     enumerate((x, y) for x in range(-150, 150, 70) for y in range(-150, 150, 70))]
)  # fmt: skip
CONFIG = PlanConfig(n_uavs=3, altitude_m=80.0, target_speed_mps=12.0, n_ground=60, n_theta=24)


def _spec(n_runs: int) -> TargetsEvaluationSpec:
    gdf = gpd.GeoDataFrame(
        {"height_m": BOXES[:, 4]}, geometry=box_polygons(BOXES[:, :4]), crs=DEFAULT_CRS
    )
    source = GeneratedWorld(gdf, "box grid")
    start = open_ground_near(source.load(), np.array(DEFAULT_ORIGIN))
    return TargetsEvaluationSpec(
        source, tuple(start), 2, n_runs, seed=3, strategies=("centred",),
        plan_config=CONFIG, sim_config=SimConfig(duration_s=15.0),
    )  # fmt: skip


def test_paired_evaluation_on_dask(tmp_path) -> None:
    spec = _spec(3)
    assert spec.strategies == ("split", "centred")  # the baseline first, always
    with local_cluster(1) as cluster, distributed.Client(cluster) as client:
        result = evaluate_targets(spec, tmp_path / "ev", client=client)
    t = result.table
    assert list(t["strategy"]) == ["split", "centred"] * 3 and set(t["status"]) == {"ok"}
    # a worker's rows are the rows of the same runs flown here
    local = fly_target_runs(load_world(spec.world), spec, [0, 1, 2])
    cols = ["run", "strategy", "mean_fraction_seen", "min_fraction_seen", "all_seen_fraction"]
    pd.testing.assert_frame_equal(t[cols].reset_index(drop=True), local[cols])
    # per run: mean and min over the targets of the per-target fractions
    for row in t.itertuples():
        assert row.mean_fraction_seen == pytest.approx(np.mean(row.fraction_seen))
        assert row.min_fraction_seen == pytest.approx(np.min(row.fraction_seen))
    # the paired interval, by hand (Student t on the per-run differences)
    d = (
        t[t["strategy"] == "centred"]["mean_fraction_seen"].to_numpy()
        - t[t["strategy"] == "split"]["mean_fraction_seen"].to_numpy()
    )
    half = sps.t.ppf(0.975, len(d) - 1) * d.std(ddof=1) / np.sqrt(len(d))
    got = result.metrics["strategies"]["centred"]["mean_vs_split"]
    assert got["mean"] == pytest.approx(d.mean())
    if half > 0:
        assert (got["ci_low"], got["ci_high"]) == pytest.approx((d.mean() - half, d.mean() + half))
    doc = json.loads((tmp_path / "ev" / "metrics.json").read_text())
    assert doc["n_complete"] == 3 and "centred" in (tmp_path / "ev" / "summary.md").read_text()
    with pytest.raises(InputError, match="unknown strategy 'nope'"):
        TargetsEvaluationSpec(spec.world, spec.start_xy, 2, 1, strategies=("nope",))
