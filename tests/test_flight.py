"""Fixed-wing model and standoff guidance: field geometry, kinematic limits, convergence."""

from __future__ import annotations

import numpy as np
import pytest

from geotrack.closedloop.flight import (
    FixedWing,
    FlightState,
    field_direction,
    fly,
    phase_errors,
    rollout,
    wind_corrected_heading,
)
from geotrack.errors import InputError
from geotrack.orbit import Orbit

AIRCRAFT = FixedWing(airspeed_mps=25.0, min_turn_radius_m=100.0, climb_rate_mps=4.0)


def _far_state(n: int) -> FlightState:
    """UAVs well away from an orbit around (0, 0), at other altitudes and headings."""
    xyz = np.array([[800.0, 300.0, 40.0], [-500.0, -900.0, 260.0], [0.0, 600.0, 120.0]])[:n]
    return FlightState(xyz, np.array([0.0, 2.0, -1.0])[:n], np.full(n, 25.0), np.zeros(n))


def _wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


def test_field_is_unit_tangent_on_the_circle_and_inward_far_away():
    rd = 150.0
    ang = np.linspace(0, 2 * np.pi, 13)
    on = rd * np.column_stack([np.cos(ang), np.sin(ang)])
    g = field_direction(on, rd)
    # on r = rd, g = (-y, x) / rd: counter-clockwise tangent (Frew et al. 2008)
    np.testing.assert_allclose(g, np.column_stack([-on[:, 1], on[:, 0]]) / rd, atol=1e-12)
    pts = np.random.default_rng(0).uniform(-2000, 2000, (500, 2))
    np.testing.assert_allclose(np.linalg.norm(field_direction(pts, rd), axis=1), 1.0, atol=1e-12)
    # on the x axis: g = (-(r^2 - rd^2), 2 r rd) / (r^2 + rd^2), pointing at the centre far away
    r = np.array([1e5, 300.0])
    expect = np.column_stack([-(r**2 - rd**2), 2 * r * rd]) / (r**2 + rd**2)[:, None]
    np.testing.assert_allclose(field_direction(np.column_stack([r, 0 * r]), rd), expect)
    assert expect[0, 0] < -0.999
    # inside the circle it points outward (radial component > 0)
    inner = np.array([[50.0, 0.0]])
    assert field_direction(inner, rd)[0, 0] > 0


def test_wind_triangle_makes_the_ground_track_follow_the_direction():
    rng = np.random.default_rng(1)
    d = rng.normal(size=(200, 2))
    d /= np.linalg.norm(d, axis=1)[:, None]
    v = rng.uniform(20, 30, 200)
    wind = np.array([6.0, -4.0])
    psi = wind_corrected_heading(d, v, wind)
    ground = v[:, None] * np.column_stack([np.cos(psi), np.sin(psi)]) + wind
    cross = ground[:, 0] * d[:, 1] - ground[:, 1] * d[:, 0]
    np.testing.assert_allclose(cross, 0.0, atol=1e-9)
    assert np.all(np.einsum("ij,ij->i", ground, d) > 0)


def test_phase_errors_against_the_consensus():
    phases = np.radians([0.0, 120.0, 240.0])
    ang = np.radians([10.0, 130.0, 250.0])  # all 10 degrees ahead: no relative error
    rel = np.column_stack([np.cos(ang), np.sin(ang)])
    np.testing.assert_allclose(phase_errors(rel, phases), 0.0, atol=1e-12)
    ang = np.radians([0.0, 120.0, 270.0])  # UAV 2 is 30 degrees ahead
    e = np.degrees(phase_errors(np.column_stack([np.cos(ang), np.sin(ang)]), phases))
    ref = np.degrees(np.arctan2(np.sin(np.radians(30)), 2 + np.cos(np.radians(30))))  # ~9.9
    np.testing.assert_allclose(e, [-ref, -ref, 30.0 - ref], atol=1e-9)


@pytest.mark.parametrize("wind", [(0.0, 0.0), (4.0, -3.0)])
def test_kinematic_limits_hold_over_a_long_run(wind):
    """Limits recomputed from the logged positions only (one exact arc per logged step)."""
    dt = 0.2
    orbit = Orbit(np.zeros(2), 150.0, 150.0, np.radians([0.0, 100.0]))
    _, log = fly(_far_state(2), orbit, 900.0, AIRCRAFT, wind_xy=wind, dt_s=dt, substeps=1)
    air = np.diff(log.xyz, axis=0) - np.array([*wind, 0.0]) * dt  # displacement in the air mass
    horiz = np.linalg.norm(air[..., :2], axis=2)
    speed = horiz / dt  # chord speed <= true airspeed
    assert speed.max() <= AIRCRAFT.v_max + 1e-9
    # chord / arc = sinc(omega dt / 2) >= sinc(v_max dt / (2 r_min))
    x = AIRCRAFT.v_max * dt / (2 * AIRCRAFT.min_turn_radius_m)
    assert speed.min() >= AIRCRAFT.v_min * np.sin(x) / x - 1e-9
    climb = np.abs(air[..., 2]) / dt
    assert climb.max() <= AIRCRAFT.climb_rate_mps + 1e-9
    assert climb.max() > 0.9 * AIRCRAFT.climb_rate_mps  # the limit was actually reached
    # heading change between consecutive chords = mean of two steps' turns
    heading = np.arctan2(air[..., 1], air[..., 0])
    turn = np.abs(_wrap(np.diff(heading, axis=0)))
    mean_len = 0.5 * (horiz[1:] + horiz[:-1])
    radius = mean_len / np.maximum(turn, 1e-12)
    assert radius.min() >= AIRCRAFT.min_turn_radius_m * (1 - 1e-3)
    assert radius.min() <= 1.05 * AIRCRAFT.min_turn_radius_m  # it did turn at the limit


def test_default_substeps_respect_speed_and_climb():
    orbit = Orbit(np.zeros(2), 150.0, 150.0, np.radians([0.0, 180.0]))
    wind = np.array([3.0, 2.0])
    _, log = fly(_far_state(2), orbit, 300.0, AIRCRAFT, wind_xy=wind)
    air = np.diff(log.xyz, axis=0) - np.array([*wind, 0.0]) * 0.5
    assert (np.linalg.norm(air[..., :2], axis=2) / 0.5).max() <= AIRCRAFT.v_max + 1e-9
    assert (np.abs(air[..., 2]) / 0.5).max() <= AIRCRAFT.climb_rate_mps + 1e-9
    assert np.all((log.airspeed_mps >= AIRCRAFT.v_min) & (log.airspeed_mps <= AIRCRAFT.v_max))


def test_single_uav_converges_onto_the_orbit_at_constant_airspeed():
    orbit = Orbit(np.array([50.0, -20.0]), 150.0, 120.0, np.zeros(1))
    state, log = fly(_far_state(1), orbit, 240.0, AIRCRAFT)
    r = np.hypot(*(log.xyz[:, 0, :2] - orbit.centre_xy).T)
    assert abs(r[0] - 150.0) > 500.0
    assert np.abs(r[-120:] - 150.0).max() < 0.5  # last minute on the circle
    np.testing.assert_allclose(log.xyz[-120:, 0, 2], 120.0, atol=0.01)
    np.testing.assert_allclose(log.airspeed_mps, 25.0)  # one UAV: no speed modulation
    # counter-clockwise: the orbit angle increases at V / r_d
    ang = np.unwrap(np.arctan2(*(log.xyz[-120:, 0, :2] - orbit.centre_xy).T[::-1]))
    np.testing.assert_allclose(np.diff(ang) / 0.5, 25.0 / 150.0, rtol=1e-3)
    # distance flown = airspeed x time (no wind), up to the climb
    assert state.distance_m[0] == pytest.approx(25.0 * 240.0, rel=0.01)


@pytest.mark.parametrize("wind", [(0.0, 0.0), (4.0, 3.0)])
def test_fleet_converges_and_holds_the_planned_separation(wind):
    phases = np.radians([0.0, 100.0, 230.0])
    orbit = Orbit(np.zeros(2), 150.0, 150.0, phases)
    _, log = fly(_far_state(3), orbit, 400.0, AIRCRAFT, wind_xy=wind)
    last = log.xyz[-240:]  # last two minutes
    r = np.hypot(last[..., 0], last[..., 1])
    assert np.abs(r - 150.0).max() < (0.5 if wind == (0.0, 0.0) else 3.0)
    ang = np.arctan2(last[..., 1], last[..., 0])
    sep = np.degrees(_wrap(ang[:, 1:] - ang[:, :1] - phases[1:]))
    assert np.abs(sep).max() < 1.0
    if wind != (0.0, 0.0):  # holding phase in wind needs airspeed changes
        assert np.ptp(log.airspeed_mps[-240:]) > 2.0


def test_bad_aircraft_and_wind_are_input_errors():
    with pytest.raises(InputError, match="min_turn_radius_m must be finite and > 0"):
        FixedWing(min_turn_radius_m=0.0)
    with pytest.raises(InputError, match="climb_rate_mps must be finite"):
        FixedWing(climb_rate_mps=float("nan"))
    with pytest.raises(InputError, match="airspeed"):
        FixedWing(airspeed_mps=20.0, max_airspeed_mps=18.0)
    orbit = Orbit(np.zeros(2), 150.0, 100.0, np.zeros(1))
    with pytest.raises(InputError, match="wind 20.0 m/s"):
        fly(_far_state(1), orbit, 10.0, AIRCRAFT, wind_xy=(12.0, 16.0))


@pytest.mark.parametrize("wind", [(0.0, 0.0), (3.0, -2.0)])
def test_a_uav_far_ahead_slows_down_whatever_its_phase_error(wind):
    """Phase errors 0.3, 1.5 and 2.9 rad ahead all ask for less than V, so the minimum.

    UAV 2 is placed ``d`` rad ahead of its slot on a 3-UAV orbit; the consensus
    phase of (0, 0, d) is atan2(sin d, 2 + cos d), and UAV 2's error
    ``d - that`` exceeds 1 / k_phase = 1 rad for the last two: a ground speed
    ``V (1 - e)`` below zero, which is no reason to speed up.
    """
    phases = np.radians([0.0, 120.0, 240.0])
    orbit = Orbit(np.zeros(2), 150.0, 100.0, phases)
    for d in (0.3, 1.5, 2.9):
        ang = phases + np.array([0.0, 0.0, d])
        xyz = np.column_stack([150 * np.cos(ang), 150 * np.sin(ang), np.full(3, 100.0)])
        state = FlightState(xyz, ang + np.pi / 2, np.full(3, 25.0), np.zeros(3))
        e = d - np.arctan2(np.sin(d), 2 + np.cos(d))
        _, log = fly(state, orbit, 0.5, AIRCRAFT, wind_xy=wind, dt_s=0.5, substeps=1)
        v = log.airspeed_mps[0]
        if e >= 0.8:  # at most 0.2 V = 5 m/s over the ground: below v_min in any such wind
            assert v[2] == pytest.approx(AIRCRAFT.v_min)
        assert v[2] < v[0] and v[2] < AIRCRAFT.airspeed_mps  # behind ones speed up, it slows


def test_rollout_flies_each_future_as_fly_does_segment_by_segment():
    """Futures batched in one rollout = fly() called once per segment with each centre."""
    orbit = Orbit(np.array([40.0, -30.0]), 150.0, 150.0, np.radians([0.0, 100.0]))
    start = FlightState.on_orbit(orbit, AIRCRAFT)
    centres = np.array([[[0.0, 0.0], [120.0, 0.0]], [[-80.0, 60.0], [-80.0, 60.0]]])
    radii, alts = np.array([150.0, 110.0]), np.array([150.0, 130.0])
    phases = np.radians([[0.0, 100.0], [0.0, 180.0]])
    got = rollout(start, centres, radii, alts, phases, 5.0, AIRCRAFT, wind_xy=(3.0, 1.0))
    assert got.shape == (2, 20, 2, 3)
    for j in range(2):
        state, logs = start, []
        for k in range(2):
            o = Orbit(centres[j, k], radii[j], alts[j], phases[j])
            state, log = fly(state, o, 5.0, AIRCRAFT, wind_xy=(3.0, 1.0))
            logs.append(log.xyz)
        np.testing.assert_allclose(got[j], np.concatenate(logs), atol=1e-9)
    assert not np.allclose(got[0], got[1])


def _numpy_rollout(state, centres, radii, altitudes, phases, segment_s, wind, dt_s, substeps):
    """The numpy integration the compiled kernel replaced: ``_advance`` sub-step by sub-step."""
    from geotrack.closedloop.flight import Guidance, _advance

    wind = np.asarray(wind, float)
    n_fut, n_seg = centres.shape[:2]
    per_seg = int(round(segment_s / dt_s))
    xyz = np.broadcast_to(state.xyz, (n_fut, *state.xyz.shape)).copy()
    psi = np.broadcast_to(state.heading_rad, (n_fut, len(state.heading_rad))).copy()
    v = np.broadcast_to(state.airspeed_mps, psi.shape).copy()
    out = np.empty((n_fut, n_seg * per_seg, *state.xyz.shape))
    for k in range(n_seg):
        prev = None
        for j in range(per_seg):
            for _ in range(substeps):
                xyz, psi, v, prev, _ = _advance(
                    xyz, psi, v, prev, centres[:, k], radii, altitudes, phases, AIRCRAFT,
                    Guidance(), wind, dt_s / substeps,
                )  # fmt: skip
            out[:, k * per_seg + j] = xyz
    return out


@pytest.mark.parametrize("n", [1, 2, 3, 9])
@pytest.mark.parametrize("wind", [(0.0, 0.0), (4.0, -3.0)])
def test_the_compiled_integration_is_the_numpy_one_bit_for_bit(n, wind):
    # 30 futures of UAVs off their orbits (one on the centre itself), 3 segments: the
    # compiled kernel (up to 7 UAVs; 9 takes the numpy path) gives the same bits
    rng = np.random.default_rng(n)
    xyz = rng.uniform(-300, 300, (n, 3)) + [0, 0, 120]
    state = FlightState(xyz, rng.uniform(-np.pi, np.pi, n), np.full(n, 25.0), np.zeros(n))
    centres = rng.uniform(-200, 200, (30, 3, 2))
    centres[0] = xyz[0, :2]
    radii, altitudes = rng.uniform(100, 200, 30), rng.uniform(80, 160, 30)
    phases = rng.uniform(0, 2 * np.pi, (30, n))
    got = rollout(
        state, centres, radii, altitudes, phases, 4.0, AIRCRAFT, wind_xy=wind, dt_s=1.0, substeps=4
    )
    want = _numpy_rollout(state, centres, radii, altitudes, phases, 4.0, wind, 1.0, 4)
    assert np.array_equal(got, want)
