"""Free-form references: path following, flight paths through the loop and its outputs."""

from __future__ import annotations

import geopandas as gpd
import numpy as np
import pytest
from conftest import DEFAULT_CRS, DEFAULT_ORIGIN, box_polygons

from geotrack.closedloop.flight import FixedWing, FlightState, follow, planned_velocity
from geotrack.closedloop.references import FlightPath
from geotrack.errors import InputError
from geotrack.world import World

ORIGIN = np.array(DEFAULT_ORIGIN)
AIRCRAFT = FixedWing(airspeed_mps=25.0, min_turn_radius_m=100.0, climb_rate_mps=4.0)


def _world(boxes: np.ndarray) -> World:
    gdf = gpd.GeoDataFrame(
        {"height_m": boxes[:, 4]}, geometry=box_polygons(boxes[:, :4]), crs=DEFAULT_CRS
    )
    return World.from_geodataframe(gdf)


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2 * np.pi) - np.pi


def _hand_path(dt: float = 0.25) -> tuple[FlightPath, np.ndarray]:
    """East at 25 m/s for 20 s, a left quarter turn of radius 120 m at 25 m/s, north at 28 m/s
    for 20 s, climbing 2 m/s in the last part: closed-form positions, every ``dt`` s."""
    t = np.arange(0.0, 20.0 + np.pi / 2 * 120.0 / 25.0 + 20.0 + 1e-9, dt)
    t_turn = np.pi / 2 * 120.0 / 25.0
    xyz = np.empty((len(t), 3))
    for k, s in enumerate(t):
        if s <= 20.0:
            xyz[k] = (25.0 * s, 0.0, 100.0)
        elif s <= 20.0 + t_turn:
            a = 25.0 * (s - 20.0) / 120.0  # angle turned (rad)
            xyz[k] = (500.0 + 120.0 * np.sin(a), 120.0 * (1 - np.cos(a)), 100.0)
        else:
            u = s - 20.0 - t_turn
            xyz[k] = (620.0, 120.0 + 28.0 * u, 100.0 + 2.0 * u)
    return FlightPath(t, xyz[:, None, :]), t


def test_path_following_flies_a_flyable_path_within_a_metre():
    """A path within the limits (turn radius 120 m >= 100 m, 25-28 m/s, climb 2 m/s), flown
    from its start: every logged position within 1 m of the planned one (0.25 m with the
    loop's 5 sub-steps), the limits recomputed from the logged positions alone."""
    path, t = _hand_path()
    start = FlightState(np.array([[0.0, 0.0, 100.0]]), np.zeros(1), np.full(1, 25.0), np.zeros(1))
    dt = 0.25
    _, log = follow(start, path, t[-1], AIRCRAFT, dt_s=dt, substeps=1)
    err = np.linalg.norm(log.xyz[:, 0] - path.position(log.times_s)[:, 0], axis=1)
    assert err.max() < 1.0
    _, fine = follow(start, path, t[-1], AIRCRAFT, dt_s=dt)
    assert np.linalg.norm(fine.xyz[:, 0] - path.position(fine.times_s)[:, 0], axis=1).max() < 0.25
    d = np.diff(log.xyz[:, 0], axis=0)
    horiz = np.hypot(d[:, 0], d[:, 1])
    assert (horiz / dt).max() <= AIRCRAFT.v_max + 1e-9
    heading = np.arctan2(d[:, 1], d[:, 0])
    turn = np.abs(_wrap(np.diff(heading)))
    radius = 0.5 * (horiz[1:] + horiz[:-1]) / np.maximum(turn, 1e-12)
    assert radius.min() >= AIRCRAFT.min_turn_radius_m * (1 - 1e-3)
    assert np.all((log.airspeed_mps >= AIRCRAFT.v_min) & (log.airspeed_mps <= AIRCRAFT.v_max))


def test_path_following_converges_from_an_offset_within_the_limits():
    path, t = _hand_path()
    # 60 m north of the start, heading south-east: it must turn and catch up
    start = FlightState(
        np.array([[0.0, 60.0, 90.0]]), np.array([-0.8]), np.full(1, 25.0), np.zeros(1)
    )
    dt = 0.25
    _, log = follow(start, path, t[-1], AIRCRAFT, dt_s=dt, substeps=1, wind_xy=(2.0, 1.0))
    err = np.linalg.norm(log.xyz[:, 0] - path.position(log.times_s)[:, 0], axis=1)
    assert err[0] > 50.0 and err[-40:].max() < 1.0
    air = np.diff(log.xyz[:, 0], axis=0) - np.array([2.0, 1.0, 0.0]) * dt
    horiz = np.hypot(air[:, 0], air[:, 1])
    assert (horiz / dt).max() <= AIRCRAFT.v_max + 1e-9
    assert (np.abs(air[:, 2]) / dt).max() <= AIRCRAFT.climb_rate_mps + 1e-9
    heading = np.arctan2(air[:, 1], air[:, 0])
    radius = 0.5 * (horiz[1:] + horiz[:-1]) / np.maximum(np.abs(_wrap(np.diff(heading))), 1e-12)
    assert radius.min() >= AIRCRAFT.min_turn_radius_m * (1 - 1e-3)


def test_planned_velocity_is_the_slope_smoothed_over_one_sample():
    path = FlightPath([0.0, 2.0, 4.0], np.array([[[0, 0, 0]], [[10, 0, 0]], [[10, 20, 4]]], float))
    # tau = 1 s: at 1 s the first chord's slope; at 2 s half of each; one-sided at the ends
    got = planned_velocity(path, np.array([0.0, 1.0, 2.0, 3.0, 4.0, 9.0]))[:, 0]
    want = [[5, 0, 0], [5, 0, 0], [2.5, 5, 1], [0, 10, 2], [0, 10, 2], [0, 0, 0]]
    np.testing.assert_allclose(got, want)


def test_following_a_path_for_another_fleet_is_an_input_error():
    path = FlightPath([0.0, 2.0], np.zeros((2, 1, 3)))
    state = FlightState(np.zeros((2, 3)), np.zeros(2), np.full(2, 25.0), np.zeros(2))
    with pytest.raises(InputError, match="for 1 UAV"):
        follow(state, path, 1.0, AIRCRAFT)
