"""The plan figure: footprints with holes, samples coloured by exact line of sight, profiles.

The visibility expectations are derived by hand from a single tall wall: a
200 m high wall at 60 m <= x <= 62 m east of the target, |y| <= 100 m, and
target samples on the line y = 0.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import matplotlib.image
import numpy as np
import pytest
import shapely
from conftest import DEFAULT_ORIGIN, whole_map, write_box_city
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import PathCollection
from matplotlib.figure import Figure
from test_export import hand_plan

from geotrack.config import PlanConfig
from geotrack.export.figures import (
    footprint_paths,
    plot_map,
    plot_plan,
    plot_profile,
    save_plan_png,
    seen_share,
)
from geotrack.planner import plan as geotrack_plan
from geotrack.sensor import Sensor
from geotrack.world import World

E0, N0 = DEFAULT_ORIGIN
WALL = [60, -100, 62, 100, 200.0]
FAR = [2000, 2000, 2010, 2010, 10.0]  # outside any map view
SAMPLE_X = np.array([-80.0, -60.0, -40.0, -20.0, 0.0, 20.0, 40.0, 55.0, 70.0, 90.0, 110.0, 140.0])


@pytest.fixture
def wall_world(tmp_path: Path) -> World:
    # the wall and a far hut on empty ground: known everywhere
    return World.from_files(write_box_city(tmp_path, np.array([WALL, FAR])), coverage=whole_map())


def wall_plan(phases_deg=(0.0,), **config):
    """Orbit centred on the target; samples on y = 0, 1.5 m above the flat ground."""
    samples = np.column_stack(
        [E0 + SAMPLE_X, np.full(len(SAMPLE_X), N0), np.full(len(SAMPLE_X), 1.5)]
    )
    return hand_plan(centre_xy=(E0, N0), phases_deg=phases_deg, samples_xyz=samples, **config)


def _samples(ax) -> PathCollection:
    (coll,) = [c for c in ax.collections if str(c.get_label()).startswith("target samples")]
    return coll


def _rendered(paths, points, offset: float) -> list[bool]:
    """Whether each point (unshifted coordinates) is painted when ``paths`` are filled black."""
    fig = Figure(figsize=(4, 4), dpi=50)
    ax = fig.add_axes((0, 0, 1, 1))
    ax.add_collection(PathCollection(paths, facecolor="k", edgecolor="none"))
    ax.set_xlim(-2, 32)
    ax.set_ylim(-2, 32)
    ax.set_axis_off()
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    rgba = np.asarray(canvas.buffer_rgba())
    px = ax.transData.transform(np.asarray(points, float) - offset)
    rows = rgba.shape[0] - 1 - np.round(px[:, 1]).astype(int)
    return [bool(v) for v in rgba[rows, np.round(px[:, 0]).astype(int), 0] < 128]


def test_footprint_paths_keep_holes_whatever_the_ring_orientation() -> None:
    outer = [(0, 0), (10, 0), (10, 10), (0, 10)]
    hole = [(3, 3), (7, 3), (7, 7), (3, 7)]  # same (counter-clockwise) orientation as the outer
    courtyard = shapely.Polygon(outer, [hole])
    triangle = shapely.Polygon([(20, 0), (30, 0), (20, 10)])
    paths = footprint_paths(np.array([courtyard, triangle]), np.array([1.0, 1.0]))
    assert len(paths) == 2
    assert len(paths[0].vertices) == 10 and len(paths[1].vertices) == 4
    np.testing.assert_allclose(paths[0].vertices[:5], np.array(outer + outer[:1]) - 1.0)
    # Rendered (Agg, non-zero fill): the ring is filled, the courtyard is not.
    assert _rendered(paths, [(1.5, 1.5), (5.0, 5.0), (21.0, 1.0)], offset=1.0) == [
        True,
        False,
        True,
    ]
    assert footprint_paths(np.array([], dtype=object), np.zeros(2)) == []


def hand_share(plan, max_range_m: float = np.inf) -> np.ndarray:
    """Share of the 72 waypoints of UAV 0 (one UAV) from which each sample is seen, by hand:
    a line of sight is blocked when its ground track crosses the wall (2-D shapely test;
    the wall is taller than the orbit) or when it is longer than ``max_range_m``."""
    wall = shapely.box(E0 + WALL[0], N0 + WALL[1], E0 + WALL[2], N0 + WALL[3])
    uavs = plan.orbit.waypoints(len(plan.theta))[:, 0, :]
    seen = np.array(
        [
            [
                not shapely.LineString([u[:2], s[:2]]).intersects(wall)
                and np.linalg.norm(u - s) <= max_range_m
                for s in plan.samples_xyz
            ]
            for u in uavs
        ]
    )
    return seen.mean(axis=0)


def test_map_colours_samples_by_the_share_of_the_orbit_seen(wall_world: World) -> None:
    plan = wall_plan(unknown="open")
    dots = _samples(plot_map(plan, wall_world))
    np.testing.assert_allclose(np.asarray(dots.get_offsets())[:, 0], SAMPLE_X)
    np.testing.assert_allclose(np.asarray(dots.get_offsets())[:, 1], 0.0)  # relative to the target
    expected = hand_share(plan)
    assert 0.3 < expected.min() and expected.max() - expected.min() > 0.3  # varied, never 0
    np.testing.assert_allclose(dots.get_array(), expected)
    np.testing.assert_allclose(seen_share(plan, wall_world), expected)


def test_map_counts_lines_of_sight_beyond_the_sensor_range_as_unseen(wall_world: World) -> None:
    plan = wall_plan(unknown="open", sensor=Sensor(max_range_m=130.0))
    expected = hand_share(plan, max_range_m=130.0)
    assert (expected < hand_share(plan)).any()
    np.testing.assert_allclose(seen_share(plan, wall_world), expected)


def test_map_legend_states_the_headline_visibility(wall_world: World) -> None:
    cfg = PlanConfig(n_uavs=2, n_ground=200, n_theta=36, unknown="open", method="global")
    p = geotrack_plan(wall_world, (E0 + 90.0, N0), cfg)  # east of the wall, inside the map
    share = seen_share(p, wall_world)
    assert share @ p.sample_weights == pytest.approx(p.visibility_optimised, abs=1e-12)
    dots = _samples(plot_map(p, wall_world))
    assert f"weighted mean {p.visibility_optimised:.1%} = seen, optimised orbit" in dots.get_label()
    title = plot_profile(p, wall_world).get_title()
    assert f"seen {p.visibility_initial:.1%} → {p.visibility_optimised:.1%}" in title


def test_map_draws_the_buildings_in_view_shaded_by_height(wall_world: World) -> None:
    ax = plot_map(wall_plan(), wall_world)
    (coll,) = [
        c
        for c in ax.collections
        if isinstance(c, PathCollection) and c.get_array() is not None and c is not _samples(ax)
    ]
    np.testing.assert_allclose(coll.get_array(), [200.0])  # the far building is not in view
    xmin, xmax = ax.get_xlim()
    assert xmin <= -150.0 and xmax >= 150.0  # the whole orbit (r = 150 m) is in view


def test_map_shows_a_larger_initial_orbit_whole(wall_world: World) -> None:
    # a radius search ended on 60 m; the centred orbit of the configured 150 m must fit
    plan = dataclasses.replace(
        wall_plan(radius_range_m=(50.0, 150.0), turn_radius_m=50.0), radius_m=60.0
    )
    ax = plot_map(plan, wall_world)
    (initial,) = [line for line in ax.get_lines() if line.get_label() == "initial orbit"]
    np.testing.assert_allclose(np.hypot(initial.get_xdata(), initial.get_ydata()), 150.0)
    assert -ax.get_xlim()[0] >= 150.0 and ax.get_xlim()[1] >= 150.0
    assert -ax.get_ylim()[0] >= 150.0 and ax.get_ylim()[1] >= 150.0


def test_profile_panel_plots_the_plan_profiles(wall_world: World) -> None:
    plan = wall_plan()
    ax = plot_profile(plan, wall_world)
    lines = {line.get_label(): line for line in ax.get_lines()}
    np.testing.assert_allclose(lines["initial orbit (UAV 0)"].get_xdata(), np.degrees(plan.theta))
    np.testing.assert_allclose(lines["initial orbit (UAV 0)"].get_ydata(), plan.profile_initial)
    np.testing.assert_allclose(lines["optimised orbit (UAV 0)"].get_ydata(), plan.profile_optimised)
    assert len(lines) == 2  # the several-UAV curve only for n >= 2


def test_profile_of_two_uavs_counts_samples_no_uav_sees(wall_world: World) -> None:
    # Phases 0 and 180 deg. At theta = 0 (UAVs at x = +150 and -150) every
    # sample is seen from one side of the wall. At theta = 90 deg (UAVs at
    # y = +150 and -150, x = 0) the lines to samples east of the wall cross
    # x = 61 m at |y| = 150 (1 - 61 / x) <= 100 m, below 120 m: they are
    # blocked for both UAVs; samples west of it are seen.
    plan = wall_plan(phases_deg=(0.0, 180.0))
    ax = plot_profile(plan, wall_world)
    (team,) = [line for line in ax.get_lines() if "none of 2" in line.get_label()]
    hidden = np.asarray(team.get_ydata())
    assert hidden[0] == pytest.approx(0.0)
    assert hidden[18] == pytest.approx(np.mean(SAMPLE_X > 62))  # waypoint 18 of 72 = 90 deg


def test_plot_plan_returns_a_two_panel_figure(wall_world: World) -> None:
    p = wall_plan()
    fig = plot_plan(p, wall_world)
    map_ax, profile_ax, heights, shares = fig.axes  # map, profile and two colour bars
    assert heights.get_ylabel() == "building height above ground (m)"
    assert shares.get_ylabel() == "share of the orbit seen by >= 1 UAV"
    # the map above the profile, in metres around the target; the profile along the orbit
    assert map_ax.get_position().y0 > profile_ax.get_position().y1
    assert map_ax.get_xlabel() == "east of target (m)" and profile_ax.get_xlim() == (0, 360)
    lines = {line.get_label(): line for line in map_ax.get_lines()}
    optimised = np.column_stack(lines["optimised orbit"].get_data())
    centre = p.centre_xy - p.target_xy
    np.testing.assert_allclose(np.hypot(*(optimised - centre).T), p.radius_m)
    profiles = {line.get_label(): np.asarray(line.get_ydata()) for line in profile_ax.get_lines()}
    np.testing.assert_allclose(profiles["initial orbit (UAV 0)"], p.profile_initial)
    np.testing.assert_allclose(profiles["optimised orbit (UAV 0)"], p.profile_optimised)


def test_save_plan_png_writes_a_png_atomically(tmp_path: Path, wall_world: World) -> None:
    path = save_plan_png(wall_plan(phases_deg=(0.0, 100.0)), wall_world, tmp_path / "p.png", dpi=50)
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    image = matplotlib.image.imread(path)
    assert image.shape[:2] == (500, 375)  # 7.5 x 10 in at 50 dpi
    assert sorted(p.name for p in tmp_path.iterdir() if p.suffix == ".png") == ["p.png"]


def test_uav_labels_sit_outside_the_orbit_and_the_legend_below_the_x_label(
    wall_world: World,
) -> None:
    """Issue 25: no UAV label under the sample dots, no legend over the x-axis label."""
    fig = plot_plan(wall_plan(phases_deg=(0.0, 120.0, 240.0)), wall_world)
    FigureCanvasAgg(fig)
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    ax = fig.axes[0]
    legend = ax.get_legend().get_window_extent(renderer)
    xlabel = ax.xaxis.label.get_window_extent(renderer)
    assert legend.y1 <= xlabel.y0  # display coordinates: y up
    centre = ax.transData.transform((0.0, 0.0))  # the plan is centred on the target
    labels = [t for t in ax.texts if t.get_text().startswith("UAV ")]
    assert len(labels) == 3
    for text in labels:
        box = text.get_window_extent(renderer)
        uav = ax.transData.transform(text.xy)
        # the whole label lies farther from the orbit centre than its UAV, and on a halo
        corners = np.array([[box.x0, box.y0], [box.x0, box.y1], [box.x1, box.y0], [box.x1, box.y1]])
        assert (np.hypot(*(corners - centre).T) > np.hypot(*(uav - centre)) - 1.0).all()
        assert text.get_path_effects()
