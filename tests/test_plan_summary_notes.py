"""One honest headline: the initial orbit means one thing, notes say what is true.

- the initial orbit (centred, configured radius and altitude, UAVs evenly
  spaced) and its cost and visibility are the same for every method;
- a move of the centre that does not lower the fleet's cost is not made;
- the summary says when the initial orbit is infeasible (and why) and when the
  optimised orbit sees less than the initial one (and why).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from conftest import DEFAULT_ORIGIN, box_world, write_box_city, write_dem
from geotrack_cli.main import cli
from pyproj import Transformer

from geotrack import PlanConfig, World
from geotrack.export.figures import plot_map
from geotrack.orbit import Orbit, even_shifts
from geotrack.planner import plan

ORIGIN = np.array(DEFAULT_ORIGIN)
FAST = PlanConfig(n_ground=200, n_theta=36, unknown="open")
# a street canyon: 40 m blocks west, north-east and south-east of the target
CANYON = [(-60, -80, -20, 80, 40.0), (20, 40, 80, 70, 40.0), (20, -70, 80, -40, 40.0)]
#: The earlier demo town (tests/data/golden_city/): a low open centre, where the paper's
#: step 2 phases see less of the region than the evenly spaced initial ones.
OPEN_TOWN = tuple(
    Path(__file__).parent / "data" / "golden_city" / name
    for name in ("demo_city.geojson", "demo_dem.tif")
)


def test_even_shifts_space_the_uavs_evenly() -> None:
    assert even_shifts(1, 72).tolist() == [0]
    assert even_shifts(2, 72).tolist() == [0, 36]
    assert even_shifts(3, 72).tolist() == [0, 24, 48]
    assert even_shifts(5, 72).tolist() == [0, 14, 28, 43, 57]  # floor(i * 72 / 5)
    orbit = Orbit.initial(ORIGIN, 150.0, 120.0, 4, 36)
    np.testing.assert_allclose(np.degrees(orbit.phases_rad), [0.0, 90.0, 180.0, 270.0])
    np.testing.assert_allclose(orbit.centre_xy, ORIGIN)


@pytest.mark.parametrize("n_uavs", [1, 2, 3])
def test_the_initial_orbit_costs_the_same_for_every_method(n_uavs: int) -> None:
    world = box_world(CANYON)
    cfg = FAST.replace(n_uavs=n_uavs, radius_m=120.0, altitude_m=100.0, seed=4)
    paper, glob = (plan(world, ORIGIN, cfg.replace(method=m)) for m in ("paper", "global"))
    for name in ("cost_eq11_initial", "cost_eq23_initial", "visibility_initial"):
        assert getattr(paper, name) == getattr(glob, name), name
    np.testing.assert_array_equal(paper.profile_initial, glob.profile_initial)
    for p in (paper, glob):
        assert p.to_dict()["initial_orbit"] == {
            "radius_m": 120.0,
            "altitude_m": 100.0,
            "phases_deg": [360.0 * i / n_uavs for i in range(n_uavs)],
        }
    # and it is the orbit the figures say: every UAV evenly spaced, by hand
    samples = paper.samples_xyz
    wp = paper.initial_orbit.waypoints(36)  # (36, n, 3)
    seen = np.zeros((36, len(samples)), dtype=bool)
    for i in range(n_uavs):
        a = np.repeat(wp[:, i, :], len(samples), axis=0)
        b = np.tile(samples, (36, 1))
        seen |= (~world.blocked(a, b)).reshape(36, -1) & (a[:, 2] >= b[:, 2]).reshape(36, -1)
    assert paper.visibility_initial == pytest.approx(seen.mean(), abs=1e-12)


def test_a_move_without_gain_keeps_the_centre() -> None:
    # a 60 m slab 50 m north of the target hides the northern waypoints from the
    # target region; with two UAVs 180 degrees apart one always sees everything,
    # so no centre can lower the fleet's cost, while UAV 0 alone gains by moving
    world = box_world([(-40, 50, 40, 54, 60.0), (-300, -300, -299, -299, 1.0)])
    cfg = FAST.replace(
        n_uavs=2, radius_m=150.0, altitude_m=100.0, t_opt_s=1.0, target_speed_mps=10.0
    )
    p = plan(world, ORIGIN, cfg)
    assert p.extra["line_search_steps"] != 0  # step 1 (UAV 0's eq. 11 cost) moved the centre
    assert p.cost_eq23_initial == 0.0 and p.cost_eq23_optimised == 0.0
    assert p.extra["centre_kept"] and p.extra["dropped_shift_m"] > 0.0
    np.testing.assert_array_equal(p.centre_xy, ORIGIN)
    assert p.extra["centre_shift_m"] == 0.0
    assert any("did not lower the fleet's cost" in note for note in p.notes)
    # the global method on an open map: every centre costs 0, none is a plan
    g = plan(world, ORIGIN, cfg.replace(method="global"))
    np.testing.assert_array_equal(g.centre_xy, ORIGIN)


def test_a_move_that_gains_is_made() -> None:
    p = plan(box_world(CANYON), ORIGIN, FAST.replace(n_uavs=2, radius_m=120.0, altitude_m=100.0))
    assert not p.extra["centre_kept"] and p.extra["centre_shift_m"] > 0.0
    assert p.cost_eq23_optimised < p.cost_eq23_initial


def test_the_paper_methods_loss_of_visibility_is_said_and_explained() -> None:
    # the open town's square: the paper's step 2 picks the eq. 23 phases, which see less
    # of the region (by at least one UAV) than the evenly spaced initial ones
    world = World.from_files(*OPEN_TOWN)
    target = world.to_local(-119.05, 40.85)
    p = plan(world, target, PlanConfig(n_uavs=2, n_ground=300))
    assert p.visibility_optimised < p.visibility_initial
    (note,) = [n for n in p.notes if n.startswith("the optimised orbit sees less")]
    assert f"({p.visibility_optimised:.1%} < {p.visibility_initial:.1%})" in note
    assert "step 1 optimises UAV 0's eq. 11 cost" in note
    g = plan(world, target, PlanConfig(n_uavs=2, n_ground=300, method="global"))
    assert g.visibility_optimised >= g.visibility_initial and g.notes == []


def test_an_infeasible_initial_orbit_is_on_the_console(tmp_path: Path) -> None:
    # a hill under the centred orbit's eastern arc; the orbit moves away from it
    def ground(x, y):
        return 90.0 * np.exp(-((x - 150.0) ** 2 + y**2) / (2 * 30.0**2))

    buildings = write_box_city(tmp_path, np.array([[-200, -200, -190, -190, 5.0]]))
    dem = write_dem(tmp_path, ground, (-600, -600, 600, 600), res=10.0)
    lon, lat = Transformer.from_crs("EPSG:32633", "EPSG:4326", always_xy=True).transform(*ORIGIN)
    out = tmp_path / "out"
    args = ["plan", "--buildings", buildings, "--dem", dem, "--target", f"{lon!r},{lat!r}"]
    args += ["--radius", "150", "--altitude", "80", "--clearance", "20", "--unknown", "open"]
    args += ["--method", "global", "--n-ground", "200", "--n-theta", "36", "--out", out]
    result = CliRunner().invoke(cli, [str(a) for a in args])
    assert result.exit_code == 0, result.output
    (line,) = [
        ln for ln in result.output.splitlines() if "initial orbit" in ln and "infeasible" in ln
    ]
    assert line.startswith("note     the initial orbit (centred on the target) is infeasible: it ")
    assert "hits the terrain" in line
    doc = json.loads((out / "plan.json").read_text())
    assert (
        doc["initial_feasible"] is False and "hits the terrain" in doc["initial_infeasible_reasons"]
    )
    assert line.removeprefix("note     ") in doc["notes"]


def test_the_notes_are_on_the_plan_figure_too() -> None:
    world = World.from_files(*OPEN_TOWN)
    p = plan(world, world.to_local(-119.05, 40.85), PlanConfig(n_uavs=2, n_ground=300))
    assert p.notes
    title = plot_map(p, world).get_title().replace("\n", " ")
    for note in p.notes:
        assert f"note: {note}" in title
    assert "unlimited range, elevation 0-90°" in title
