"""Property-based tests (Hypothesis) of the public API and of the CLI boundary.

The properties, whatever the input (random finite and non-finite floats,
extreme magnitudes, empty and degenerate geometries):

- a value is accepted with a consistent result, or refused with
  :class:`~geotrack.errors.InputError` (the CLI: exit 0 with consistent
  outputs, or exit 2 with one line) — never another exception, never a
  traceback, never an input file changed;
- never a line of sight, nor a visibility, above what an independent brute
  force allows: the World is a set of axis-aligned boxes on flat ground, whose
  occlusion is decided here by slab tests and dense sampling, without Embree.

Kept fast: one tiny World built once, small ``max_examples``, in-process
CliRunner calls.
"""

from __future__ import annotations

import functools
import json
import math
import tempfile
from pathlib import Path

import geopandas as gpd
import numpy as np
import pytest
import shapely
from click.testing import CliRunner
from conftest import DEFAULT_CRS, DEFAULT_ORIGIN, known_by_shapely, sha256_of, write_box_city
from geotrack_cli.main import cli
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from pyproj import Transformer

from geotrack import InputError, Orbit, PlanConfig, World, plan
from geotrack.limits import MAX_RADIUS_M

#: Boxes (local metres): x0, y0, x1, y1, height; flat ground z = 0.
BOXES = np.array(
    [
        [30.0, -40.0, 60.0, 40.0, 35.0],
        [-70.0, 20.0, -30.0, 50.0, 20.0],
        [-20.0, -90.0, 20.0, -60.0, 50.0],
        [-150.0, -150.0, -140.0, -140.0, 5.0],
        [140.0, 140.0, 150.0, 150.0, 5.0],
    ]
)
#: Minimum depth (m) inside a box / margin outside one that decides a segment robustly.
DEPTH_M = 0.3
SAMPLE_STEP_M = 0.2
PROFILE = settings(
    max_examples=25,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)
TO_LONLAT = Transformer.from_crs(DEFAULT_CRS, "EPSG:4326", always_xy=True)


@functools.cache
def box_world() -> World:
    geoms = [shapely.box(*(b[:4] + np.tile(DEFAULT_ORIGIN, 2))) for b in BOXES]
    gdf = gpd.GeoDataFrame({"height_m": BOXES[:, 4]}, geometry=geoms, crs=DEFAULT_CRS)
    return World.from_geodataframe(gdf)


def boxes_abs() -> np.ndarray:
    """Boxes as (x0, y0, z0, x1, y1, z1) in absolute CRS metres."""
    b = BOXES
    ox, oy = DEFAULT_ORIGIN
    return np.column_stack(
        [b[:, 0] + ox, b[:, 1] + oy, np.zeros(len(b)), b[:, 2] + ox, b[:, 3] + oy, b[:, 4]]
    )


def definitely_blocked(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Segments (N,) that pass through a point ``DEPTH_M`` deep inside a box (slab test)."""
    box = boxes_abs()
    d = (b - a)[:, None, :]  # (N, 1, 3)
    lo, hi = box[None, :, :3], box[None, :, 3:]
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (lo - a[:, None, :]) / d
        t2 = (hi - a[:, None, :]) / d
    inside_axis = (a[:, None, :] > lo) & (a[:, None, :] < hi)
    t_lo = np.where(d == 0, np.where(inside_axis, -np.inf, np.inf), np.minimum(t1, t2))
    t_hi = np.where(d == 0, np.where(inside_axis, np.inf, -np.inf), np.maximum(t1, t2))
    enter = np.clip(t_lo.max(axis=2), 0.0, 1.0)
    leave = np.clip(t_hi.min(axis=2), 0.0, 1.0)
    mid = a[:, None, :] + 0.5 * (enter + leave)[..., None] * d  # (N, B, 3)
    depth = np.minimum(mid - lo, hi - mid).min(axis=2)
    return ((leave > enter) & (depth >= DEPTH_M)).any(axis=1)


def definitely_clear(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Segments (N,) whose points sampled every ``SAMPLE_STEP_M`` all keep ``DEPTH_M`` from
    every box and stay ``DEPTH_M`` above the ground: no point between them can touch one."""
    box = boxes_abs()
    length = np.linalg.norm(b - a, axis=1)
    n = int(np.ceil(length.max() / SAMPLE_STEP_M)) + 1 if len(a) else 1
    t = np.linspace(0.0, 1.0, n)
    p = a[:, None, :] + t[None, :, None] * (b - a)[:, None, :]  # (N, S, 3)
    near = np.zeros(p.shape[:2], dtype=bool)
    for x0, y0, _z0, x1, y1, z1 in box:
        near |= (
            (p[..., 0] > x0 - DEPTH_M) & (p[..., 0] < x1 + DEPTH_M)
            & (p[..., 1] > y0 - DEPTH_M) & (p[..., 1] < y1 + DEPTH_M)
            & (p[..., 2] < z1 + DEPTH_M)
        )  # fmt: skip
    return ~near.any(axis=1) & (p[..., 2] >= DEPTH_M).all(axis=1)


def outside_boxes(p: np.ndarray) -> np.ndarray:
    """Points (N, 3) at least ``DEPTH_M`` outside every box: the ends of a line of sight
    (a UAV or a target inside a solid is no line of sight the brute force can judge)."""
    box = boxes_abs()
    inside = (p[:, None, :] > box[None, :, :3] - DEPTH_M) & (
        p[:, None, :] < box[None, :, 3:] + DEPTH_M
    )
    return ~inside.all(axis=2).any(axis=1)


local_xy = st.floats(-220.0, 220.0)
height = st.floats(0.5, 120.0)
point = st.tuples(local_xy, local_xy, height)


def absolute(points: list[tuple[float, float, float]]) -> np.ndarray:
    p = np.asarray(points, dtype=float).reshape(-1, 3)
    return p + np.array([*DEFAULT_ORIGIN, 0.0])


@PROFILE
@given(st.lists(st.tuples(point, point), min_size=1, max_size=40))
def test_blocked_agrees_with_a_brute_force_of_the_boxes(segments: list) -> None:
    a = absolute([s[0] for s in segments])
    b = absolute([s[1] for s in segments])
    keep = outside_boxes(a) & outside_boxes(b)
    a, b = a[keep], b[keep]
    blocked = box_world().blocked(a, b)
    assert blocked.dtype == bool and blocked.shape == (len(a),)
    assert blocked[definitely_blocked(a, b)].all()  # never a line of sight through a box
    assert not blocked[definitely_clear(a, b)].any()


@PROFILE
@given(
    st.lists(point, min_size=1, max_size=6),
    st.lists(st.tuples(local_xy, local_xy), min_size=1, max_size=30),
)
def test_visibility_never_exceeds_the_brute_force(uavs: list, ground_xy: list) -> None:
    uav = absolute(uavs)
    ground = absolute([(x, y, 1.5) for x, y in ground_xy])
    uav, ground = uav[outside_boxes(uav)], ground[outside_boxes(ground)]
    seen = box_world().visibility(uav, ground)
    assert seen.shape == (len(uav), len(ground))
    a = np.repeat(uav, len(ground), axis=0)
    b = np.tile(ground, (len(uav), 1))
    assert not seen.ravel()[definitely_blocked(a, b)].any()
    assert seen.ravel()[definitely_clear(a, b)].all()


extreme = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0.0, -0.0, 1e-300, 1e300, -1e300, 5e-324, math.nan, math.inf]),
)


@PROFILE
@given(
    st.tuples(extreme, extreme),
    extreme,
    extreme,
    st.lists(extreme, min_size=0, max_size=4),
)
def test_orbit_is_consistent_or_refused(centre: tuple, radius: float, altitude: float,
                                        phases: list) -> None:  # fmt: skip
    try:
        orbit = Orbit(np.array(centre), radius, altitude, np.array(phases, dtype=float))
    except InputError:
        assert not (
            all(map(math.isfinite, (*centre, radius, altitude, *phases))) and radius >= 0 and phases
        )
        return
    w = orbit.waypoints(8)
    assert w.shape == (8, len(phases), 3)
    if np.isfinite(w).all() and radius < 1e150:
        r = np.hypot(w[..., 0] - centre[0], w[..., 1] - centre[1])
        scale = 1.0 + abs(centre[0]) + abs(centre[1]) + radius  # float64 rounding of the sums
        np.testing.assert_allclose(r, radius, rtol=1e-9, atol=1e-13 * scale)
        assert np.all(w[..., 2] == altitude)


FLOAT_FIELDS = [
    "radius_m", "altitude_m", "target_speed_mps", "t_opt_s", "target_height_m", "clearance_m",
    "step_m", "search_radius_m", "min_separation_deg",
]  # fmt: skip
INT_FIELDS = ["n_uavs", "n_theta", "n_ground", "n_roof", "max_steps", "seed"]


@PROFILE
@given(
    st.dictionaries(st.sampled_from(FLOAT_FIELDS), extreme, max_size=3),
    st.dictionaries(st.sampled_from(INT_FIELDS), st.integers(-5, 10**7), max_size=2),
)
def test_plan_config_is_valid_or_refused_naming_a_field(floats: dict, ints: dict) -> None:
    fields = {**floats, **ints}
    try:
        cfg = PlanConfig(**fields)
    except InputError as exc:
        assert exc.params and set(exc.params) & {*fields, "t_opt_s", "target_speed_mps"}
        assert str(exc).startswith(exc.params[0]) or "t_opt_s" in str(exc)
        return
    for name in FLOAT_FIELDS:
        value = getattr(cfg, name)
        assert value is None or math.isfinite(value)
    assert cfg.radius_m <= MAX_RADIUS_M and 1 <= cfg.n_uavs <= cfg.n_theta
    assert cfg.n_uavs * cfg.min_gap_waypoints <= cfg.n_theta


@PROFILE
@given(
    fleet=st.integers(4, 12).flatmap(lambda k: st.tuples(st.just(k), st.integers(1, k))),
    radius=st.floats(10.0, 150.0),
    altitude=st.floats(40.0, 200.0),
    target=st.tuples(st.floats(-130.0, 130.0), st.floats(-130.0, 130.0)),
    method=st.sampled_from(["paper", "global"]),
)
def test_plans_are_consistent_and_never_see_more_than_the_brute_force(
    fleet: tuple[int, int], radius: float, altitude: float, target: tuple, method: str
) -> None:
    n_theta, n_uavs = fleet
    cfg = PlanConfig(n_uavs=n_uavs, n_theta=n_theta, n_ground=40, radius_m=radius,
                     altitude_m=altitude, method=method, clearance_m=10.0)  # fmt: skip
    world = box_world()
    try:
        p = plan(world, np.asarray(target) + DEFAULT_ORIGIN, cfg)
    except InputError as exc:
        event(f"refused: {type(exc).__name__}")
        return  # outside the map, inside a box, infeasible: refused, not answered
    event("planned")
    phases = np.degrees(p.phases_rad)
    d = np.abs(phases[:, None] - phases[None, :]) % 360.0
    d = np.minimum(d, 360.0 - d)[np.triu_indices(n_uavs, 1)]
    assert (d >= cfg.min_separation - 1e-9).all()
    assert 0.0 <= p.visibility_initial <= 1.0 and 0.0 <= p.visibility_optimised <= 1.0
    assert p.clearance_m >= cfg.clearance_m - 1e-6
    # the optimised visibility, bounded by the brute force on the plan's own samples
    wp = p.orbit.uav_positions(p.theta)  # (K, n, 3)
    k, n, _ = wp.shape
    s = p.samples_xyz
    a = np.repeat(wp.reshape(-1, 3), len(s), axis=0)
    b = np.tile(s, (k * n, 1))
    # a line of sight leaving the map's coverage (the boxes' hull) is not seen (the
    # default unknown="blocked"), by shapely
    known = known_by_shapely(world.coverage, a, b)
    blocked = (definitely_blocked(a, b) | ~known).reshape(k, n, len(s)).all(axis=1)
    clear = (definitely_clear(a, b) & known).reshape(k, n, len(s)).any(axis=1)
    w = p.sample_weights
    assert p.visibility_optimised <= 1.0 - float((blocked @ w).mean()) + 1e-9
    assert p.visibility_optimised >= float((clear @ w).mean()) - 1e-9


@PROFILE
@given(
    st.lists(
        st.lists(st.tuples(st.floats(-300, 300), st.floats(-300, 300)), min_size=0, max_size=5),
        min_size=0,
        max_size=4,
    ),
    st.lists(extreme, min_size=4, max_size=4),
)
def test_degenerate_geometries_build_a_world_or_are_refused(rings: list, heights: list) -> None:
    geoms = []
    for ring in rings:
        pts = [(DEFAULT_ORIGIN[0] + x, DEFAULT_ORIGIN[1] + y) for x, y in ring]
        if len(pts) >= 3:
            geoms.append(shapely.Polygon(pts))  # may be a bowtie or of zero area
        elif len(pts) == 2:
            geoms.append(shapely.LineString(pts))
        elif pts:
            geoms.append(shapely.Point(pts[0]))
    gdf = gpd.GeoDataFrame(
        {"height_m": heights[: len(geoms)]}, geometry=gpd.GeoSeries(geoms), crs=DEFAULT_CRS
    )
    try:
        world = World.from_geodataframe(gdf)
    except InputError:
        return
    assert len(world.buildings) >= 1 and np.isfinite(world.buildings["top_m"]).all()
    x0, y0, x1, y1 = world.bounds
    assert x0 <= x1 and y0 <= y1


# ---------------------------------------------------------------------- the CLI boundary
@pytest.fixture(scope="module")
def city_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_box_city(tmp_path_factory.mktemp("city"), BOXES)


def lonlat_text(x: float, y: float) -> str:
    lon, lat = TO_LONLAT.transform(DEFAULT_ORIGIN[0] + x, DEFAULT_ORIGIN[1] + y)
    return f"{lon:.7f},{lat:.7f}"


number_text = st.one_of(
    extreme.map(repr),
    st.sampled_from(["nan", "inf", "-inf", "1e308", "-0", "1e-320", "12", "-5", "0"]),
    st.floats(1.0, 200.0).map(lambda v: f"{v:.3f}"),
)
OPTIONS = {
    "--radius": number_text,
    "--altitude": number_text,
    "--clearance": number_text,
    "--min-separation": number_text,
    "--t-opt": number_text,
    "--target-speed": number_text,
    "--max-range": number_text,
    "--storey-height": number_text,
    "--uavs": st.integers(-2, 12).map(str),
    "--n-theta": st.integers(-2, 10**7).map(str),
    "--seed": st.integers(-3, 10**20).map(str),
    "--target": st.one_of(
        st.tuples(st.floats(-400, 400), st.floats(-400, 400)).map(lambda p: lonlat_text(*p)),
        st.tuples(extreme, extreme).map(lambda p: f"{p[0]!r},{p[1]!r}"),
    ),
}


def check_cli_result(result, out: Path) -> None:
    """Exit 0 with one run's consistent files, or exit 2 with one line; never a traceback."""
    assert result.exit_code in (0, 2), (result.exit_code, result.output)
    assert "Traceback" not in result.output
    event(f"exit {result.exit_code}")
    if result.exit_code == 2:
        lines = result.stderr.splitlines()
        assert len(lines) == 1 and lines[0].startswith("geotrack: error: "), result.stderr
        assert not out.exists()
        return
    doc = json.loads((out / "plan.json").read_text())
    # nothing on stderr but plan.json's warnings (e.g. an orbit leaving the coverage), one a line
    said = result.stderr.splitlines()
    assert all(line.startswith("geotrack: warning: ") for line in said), result.stderr
    assert [line.removeprefix("geotrack: warning: ") for line in said] == doc["warnings"]
    manifest = json.loads((out / "manifest.json").read_text())
    assert sorted(f["name"] for f in manifest["files"]) == sorted(
        p.name for p in out.iterdir() if p.name != "manifest.json"
    )
    phases = np.asarray(doc["phases_deg"])
    assert len(phases) == doc["n_uavs"] == len(set(phases.round(9).tolist()))
    assert 0.0 <= doc["visibility"]["optimised"] <= 1.0


@PROFILE
@given(st.dictionaries(st.sampled_from(sorted(OPTIONS)), st.just(None), min_size=1, max_size=2)
       .flatmap(lambda keys: st.fixed_dictionaries({k: OPTIONS[k] for k in keys})))  # fmt: skip
def test_plan_cli_answers_or_refuses_in_one_line(city_file: Path, options: dict) -> None:
    before = sha256_of(city_file)
    args = {"--target": lonlat_text(0.0, 0.0), "--n-ground": "30", "--n-theta": "8", **options}
    with tempfile.TemporaryDirectory(dir=city_file.parent) as tmp:
        out = Path(tmp) / "out"
        flat = [v for kv in args.items() for v in kv]
        result = CliRunner().invoke(
            cli, ["plan", "--buildings", str(city_file), *flat, "--out", str(out)]
        )
        check_cli_result(result, out)
    assert sha256_of(city_file) == before


@PROFILE
@given(
    st.tuples(extreme, extreme, extreme, extreme).map(lambda b: ",".join(map(repr, b))),
    st.sampled_from(["EPSG:4326", DEFAULT_CRS]),
)
def test_info_bbox_answers_or_refuses_in_one_line(city_file: Path, bbox: str, crs: str) -> None:
    result = CliRunner().invoke(
        cli, ["info", "--buildings", str(city_file), "--bbox", bbox, "--bbox-crs", crs, "--json"]
    )
    assert result.exit_code in (0, 2), result.output
    if result.exit_code == 2:
        assert len(result.stderr.splitlines()) == 1
    else:
        assert json.loads(result.stdout)["n_triangles"] >= 0 and result.stderr == ""


def mostly(lo: float, hi: float) -> st.SearchStrategy[str]:
    """A number in [lo, hi] as text two times in three, else any of :data:`number_text`."""
    sane = st.floats(lo, hi).map(lambda v: f"{v:.3f}")
    return st.one_of(sane, sane, number_text)


@PROFILE
@given(
    radius=mostly(20.0, 150.0),
    altitude=mostly(60.0, 150.0),
    phases=st.lists(mostly(0.0, 360.0), min_size=1, max_size=3).map(",".join),
    centre=st.one_of(
        st.tuples(st.floats(-100, 100), st.floats(-100, 100)).map(lambda p: lonlat_text(*p)),
        OPTIONS["--target"],
    ),
)
def test_visibility_cli_answers_or_refuses_in_one_line(
    city_file: Path, radius: str, altitude: str, phases: str, centre: str
) -> None:
    before = sha256_of(city_file)
    with tempfile.TemporaryDirectory(dir=city_file.parent) as tmp:
        out = Path(tmp) / "v.tif"
        result = CliRunner().invoke(
            cli,
            ["visibility", "--buildings", str(city_file), "--centre", centre, "--radius", radius,
             "--altitude", altitude, "--phases", phases, "--around", "60", "--resolution", "20",
             "--n-theta", "8", "--json", "--out", str(out)],
        )  # fmt: skip
        assert result.exit_code in (0, 2), result.output
        event(f"exit {result.exit_code}")
        if result.exit_code == 2:
            assert len(result.stderr.splitlines()) == 1 and not out.exists()
        else:
            summary = json.loads(result.stdout)
            assert result.stderr == "" and out.is_file()
            assert summary["mean"] is None or 0.0 <= summary["mean"] <= 1.0
    assert sha256_of(city_file) == before


@PROFILE
@given(
    st.lists(st.tuples(extreme, extreme, extreme), min_size=1, max_size=5),
    st.sampled_from(["blocked", "visibility", "clearance"]),
)
def test_world_queries_refuse_non_finite_points(points: list, query: str) -> None:
    p = np.asarray(points, dtype=float) + np.array([*DEFAULT_ORIGIN, 0.0])
    world = box_world()
    calls = {
        "blocked": lambda: world.blocked(p, p[::-1]),
        "visibility": lambda: world.visibility(p, p),
        "clearance": lambda: world.clearance(p),
    }
    if np.isfinite(p).all():
        out = calls[query]()
        assert np.asarray(out).shape[0] == len(p)
    else:
        with pytest.raises(InputError, match="non-finite"):
            calls[query]()
