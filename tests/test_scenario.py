"""Random scenarios: determinism, invariants, GIS round trip."""

from __future__ import annotations

import json

import geopandas as gpd
import numpy as np
import pytest
import rasterio
import shapely
from click.testing import CliRunner
from geotrack_cli.main import cli

from geotrack.errors import InputError
from geotrack.experiments.scenarios import ScenarioParams, random_scenario, scenario_seed_sequence
from geotrack.planner import plan


def _same(a, b) -> bool:
    return (
        len(a.buildings) == len(b.buildings)
        and bool(
            np.all(
                shapely.equals_exact(a.buildings.geometry.values, b.buildings.geometry.values, 0.0)
            )
        )
        and np.array_equal(a.buildings["height_m"], b.buildings["height_m"])
        and np.array_equal(a.target_xy, b.target_xy)
        and a.config == b.config
    )


def test_pure_function_of_seed_and_index():
    assert _same(random_scenario(7, 3), random_scenario(7, 3))
    assert not _same(random_scenario(7, 3), random_scenario(7, 4))
    assert not _same(random_scenario(7, 3), random_scenario(8, 3))


def test_seed_sequence_equals_spawn():
    direct = scenario_seed_sequence(11, 5).generate_state(4)
    spawned = np.random.SeedSequence(11).spawn(6)[5].generate_state(4)
    assert np.array_equal(direct, spawned)


def test_terrain_keeps_buildings_and_target():
    flat, hilly = random_scenario(2, 9), random_scenario(2, 9, terrain=True)
    assert flat.terrain is None and hilly.terrain is not None
    assert np.all(
        shapely.equals_exact(flat.buildings.geometry.values, hilly.buildings.geometry.values, 0.0)
    )
    assert np.array_equal(flat.target_xy, hilly.target_xy)


@pytest.mark.parametrize("index", range(25))
def test_invariants(index):
    p = ScenarioParams()
    s = random_scenario(123, index)
    b = s.buildings
    geoms = b.geometry.values
    assert s.crs.is_projected and s.crs.to_epsg() == 32633
    # the target is outside every footprint (boundary included)
    assert not np.any(shapely.intersects(geoms, shapely.Point(*s.target_xy)))
    # heights within [h_min, h_blg_max]; flat base
    assert np.all((b["height_m"] >= p.height_m[0]) & (b["height_m"] <= p.height_m[1]))
    assert np.all(b["min_height_m"] == 0.0) and set(b["height_source"]) == {"height"}
    # rectangles whose sides are within the drawn range
    ring = shapely.get_coordinates(shapely.get_exterior_ring(geoms)).reshape(len(b), 5, 2)
    sides = np.linalg.norm(np.diff(ring, axis=1), axis=2)
    assert np.all((sides >= p.side_m[0] - 1e-6) & (sides <= p.side_m[1] + 1e-6))
    assert np.allclose(sides[:, 0], sides[:, 2]) and np.allclose(sides[:, 1], sides[:, 3])
    e1, e2 = np.diff(ring, axis=1)[:, 0], np.diff(ring, axis=1)[:, 1]
    assert np.allclose(np.einsum("ij,ij->i", e1, e2), 0.0, atol=1e-6)
    # boxes never overlap: the union's area is the sum of areas
    assert shapely.union_all(geoms).area == pytest.approx(b.area.sum(), rel=1e-9)
    # count within the block grid: at most one box per cell
    n_cells = int(2 * p.half_width_m // p.cell_m) ** 2
    assert 0 < len(b) <= n_cells
    # all boxes lie within the rotated map square (circumscribed radius)
    c = np.asarray(shapely.centroid(shapely.union_all(geoms)).coords[0])
    d = np.linalg.norm(shapely.get_coordinates(geoms) - c, axis=1)
    assert d.max() <= np.sqrt(2) * p.half_width_m + 2 * p.cell_m
    # paper setting: r_tgt = 5 s * 20 m/s = 100 m < r_uav; altitude 40 m over the top roof
    assert s.config.r_tgt_m == pytest.approx(100.0)
    assert s.config.radius_m > s.config.r_tgt_m
    assert s.config.altitude_ref == "amsl"
    assert s.config.altitude_m == pytest.approx(b["height_m"].max() + 40.0)


def test_counts_and_heights_vary_across_scenarios():
    scen = [random_scenario(5, i) for i in range(30)]
    counts = np.array([len(s.buildings) for s in scen])
    heights = np.concatenate([s.buildings["height_m"].to_numpy() for s in scen])
    # occupancy ~ U(0.4, 0.9) of 256 cells: counts spread over roughly 100..230
    assert counts.min() < 150 < counts.max()
    assert 90 <= counts.min() and counts.max() <= 240
    # heights ~ U(10, 80): mean 45, sd 70 / sqrt(12) = 20.2
    assert heights.mean() == pytest.approx(45.0, abs=1.5)
    assert heights.std() == pytest.approx(70 / np.sqrt(12), abs=1.5)
    seeds = {s.config.seed for s in scen}
    assert len(seeds) == len(scen)


def test_terrain_dem_covers_map_and_is_smooth():
    p = ScenarioParams()
    s = random_scenario(4, 2, terrain=True)
    t = s.terrain
    assert t.crs == s.crs and t.dx == t.dy == p.dem_cell_m
    xmin, ymin, xmax, ymax = s.buildings.total_bounds
    west, south, east, north = t.bounds
    m = p.dem_margin_m - p.dem_cell_m
    assert west <= xmin - m and east >= xmax + m and south <= ymin - m and north >= ymax + m
    # at most 4 hills of |amplitude| <= 25 m on a base in [0, 200] m
    assert t.z.min() >= -4 * p.relief_m and t.z.max() <= 200 + 4 * p.relief_m
    # Gaussian hills of sd >= 80 m: |slope| <= sum |a| / (sd sqrt(e))
    slope = np.abs(np.diff(t.z, axis=1)).max() / p.dem_cell_m
    assert slope <= 4 * p.relief_m / (80.0 * np.sqrt(np.e)) + 1e-9
    # the orbit flies 40 m above the highest ground and the highest roof
    assert s.config.altitude_m >= t.z.max() + 40.0 - 1e-9
    corners = shapely.get_coordinates(s.buildings.geometry.values)
    ground = t.ground_z(corners[:, 0], corners[:, 1]).reshape(len(s.buildings), 5)
    roof = ground.min(axis=1) + s.buildings["height_m"].to_numpy()
    assert s.config.altitude_m >= roof.max() + 40.0 - 1e-9


def test_write_round_trip(tmp_path):
    s = random_scenario(3, 1, terrain=True)
    paths = s.write(tmp_path / "out")
    back = gpd.read_file(paths["buildings"])
    assert back.crs.to_epsg() == 4326
    assert np.allclose(back["height"], s.buildings["height_m"])
    local = back.to_crs(s.crs)
    assert np.all(
        shapely.equals_exact(local.geometry.values, s.buildings.geometry.values, tolerance=1e-3)
    )
    with rasterio.open(paths["dem"]) as src:
        assert src.crs.to_epsg() == 32633
        z = src.read(1)
        # pixel centres of the raster are the terrain nodes, north row first
        cx, cy = src.xy(np.arange(src.height), np.zeros(src.height, int))
        assert np.allclose(cy, s.terrain.y[::-1]) and np.allclose(cx[0], s.terrain.x[0])
    assert np.allclose(z, s.terrain.z[::-1].astype(np.float32))
    meta = json.loads(paths["scenario"].read_text())
    assert meta["target"]["x"] == s.target_xy[0] and meta["crs"] == "EPSG:32633"
    # no temporary files left behind
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == [
        "buildings.geojson",
        "coverage.geojson",
        "dem.tif",
        "scenario.json",
    ]
    # the known square, 10 km around the target, read back
    known = gpd.read_file(paths["coverage"]).to_crs(s.crs).geometry.iloc[0]
    assert known.contains(shapely.Point(s.target_xy).buffer(9_999.0))
    assert known.area == pytest.approx(s.coverage.area, rel=1e-3)


def test_flat_write_has_no_dem(tmp_path):
    paths = random_scenario(3, 1).write(tmp_path)
    assert "dem" not in paths and not (tmp_path / "dem.tif").exists()


@pytest.mark.parametrize(
    "kwargs",
    [
        {"bogus": 1},
        {"side_m": (12.0, 40.0)},  # hypot(40, 40) > 50 m cell: boxes could overlap
        {"height_m": (50.0, 10.0)},
        {"occupancy": (0.2, 1.5)},
        {"radius_m": 90.0},  # not larger than r_tgt = 100 m
    ],
)
def test_bad_parameters(kwargs):
    with pytest.raises(InputError, match="scenario"):
        random_scenario(0, 0, **kwargs)


def test_negative_seed():
    with pytest.raises(InputError, match="seed"):
        random_scenario(-1)


@pytest.mark.parametrize("terrain", [False, True])
def test_world_builds(terrain):
    s = random_scenario(6, 0, terrain=terrain)
    w = s.world()
    assert len(w.buildings) == len(s.buildings)
    assert not w.inside_building(np.array([s.target_xy[0]]), np.array([s.target_xy[1]]))[0]
    assert w.n_triangles >= 12 * len(s.buildings)
    assert w.coverage_given and w.coverage.equals(s.coverage)  # known beyond the grid


@pytest.mark.slow
def test_written_scenario_replans_with_the_cli(tmp_path, monkeypatch):
    """``geotrack plan`` on the written files gives the plan of the in-memory scenario."""
    s = random_scenario(8, 2, terrain=True)
    paths = s.write(tmp_path)
    meta = json.loads(paths["scenario"].read_text())
    monkeypatch.chdir(tmp_path)
    r = CliRunner().invoke(cli, meta["command"][1:])
    assert r.exit_code == 0, r.output
    doc = json.loads((tmp_path / "plan" / "plan.json").read_text())
    direct = plan(s.world(), s.target_xy, s.config)
    assert doc["altitude_m"] == pytest.approx(direct.altitude_m, abs=1e-6)
    assert doc["centre"]["x"] == pytest.approx(direct.centre_xy[0], abs=0.5)
    assert doc["centre"]["y"] == pytest.approx(direct.centre_xy[1], abs=0.5)
    assert doc["cost"]["initial"] == pytest.approx(direct.cost_eq23_initial, rel=0.02)
    assert doc["cost"]["optimised"] == pytest.approx(direct.cost_eq23_optimised, rel=0.02)
