"""Random paper-like scenarios: box buildings around a target, optional smooth terrain.

Kim & Kim test their centre update on 1,000 random maps of box obstacles around
a target whose last position is known (their Fig. 2-3). :func:`random_scenario`
draws such a map as a pure function of ``(seed, index)``, in a realistic
projected CRS, ready to plan (:meth:`Scenario.world`) or to write out as GIS
files (:meth:`Scenario.write`) that QGIS opens and ``geotrack plan`` re-plans.

The distributions and defaults are those of :class:`ScenarioParams`.
"""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import TYPE_CHECKING

import geopandas as gpd
import numpy as np
import shapely
from pyproj import CRS
from rasterio.transform import Affine

from geotrack.config import PlanConfig
from geotrack.crs import LONLAT, crs_label
from geotrack.errors import InputError
from geotrack.io.geotiff import write_geotiff
from geotrack.io.terrain import Terrain
from geotrack.limits import check_memory, check_number
from geotrack.outputs.atomic import atomic_path, write_json
from geotrack.sensor import Sensor

if TYPE_CHECKING:
    from geotrack.world import World

#: Half-width (m) of the square around the target where a random map is known (its
#: :attr:`Scenario.coverage`): nothing stands beyond the block grid, by construction.
KNOWN_HALF_WIDTH_M = 10_000.0
#: The sensor of the paper's Monte-Carlo: no range or elevation limit (not geotrack's
#: default camera, :data:`geotrack.sensor.DEFAULT_SENSOR`).
PAPER_SENSOR = Sensor()


#: Most building cells of a random map ((2 half_width_m / cell_m)^2).
MAX_SCENARIO_CELLS = 1_000_000
#: Bytes per terrain node of a random map (heights, the hills' sum, the mesh).
_BYTES_PER_DEM_NODE = 200


@dataclass(frozen=True)
class ScenarioParams:
    """Parameters of the random map; every distribution is drawn per scenario.

    The defaults follow the paper's Fig. 2-3 setting: a target whose next
    position lies within ``r_tgt = t_opt * v_tgt = 5 s * 20 m/s = 100 m``, a
    fixed-wing UAV on an orbit of radius ``r_uav = 150 m > r_tgt``, flying at
    the maximum allowed altitude, which is close to the tallest building
    (``altitude_margin_m = 40 m`` above the tallest roof, so every roof can
    block a line of sight while the orbit keeps the 30 m clearance of
    :class:`~geotrack.config.PlanConfig`).

    Buildings (a block grid, so boxes never overlap):

    - The map is a square of half-width ``half_width_m`` (m) centred on the map
      centre, cut into square cells of side ``cell_m`` (m). The whole grid is
      rotated by a street angle ``psi ~ U(0, pi/2)``.
    - Each cell holds a building with probability ``p_occ``, itself drawn per
      scenario as ``p_occ ~ U(occupancy[0], occupancy[1])`` so the building
      count varies between maps (about 100-230 boxes with the defaults).
    - Footprint sides ``a, b ~ U(side_m[0], side_m[1])`` (m), independently.
    - Orientation: the street angle plus ``U(-orientation_jitter_deg,
      +orientation_jitter_deg)`` (degrees).
    - The box centre is jittered uniformly inside its cell by as much as keeps
      the box's circumscribed circle (diameter ``hypot(a, b) <= cell_m``) in
      the cell; this is what guarantees that boxes never overlap.
    - Height ``h ~ U(height_m[0], height_m[1])`` (m above the ground); the
      upper bound is the paper's ``h_blg_max``. ``min_height_m = 0``.

    Target: uniform in the disc of radius ``target_radius_m`` (m) around the
    map centre, redrawn until it lies outside every footprint.

    Terrain (``terrain=True`` only): a square grid of nodes ``dem_cell_m`` (m)
    apart covering the map whatever its street angle (half-width
    ``sqrt(2) * half_width_m``) plus ``dem_margin_m`` (m), at a base elevation
    ``~ U(base_elevation_m)`` (m AMSL) plus ``n ~ U{hills[0]..hills[1]}``
    Gaussian hills of amplitude ``~ U(-relief_m, relief_m)`` (m, valleys when
    negative), standard deviation ``~ U(hill_sd_m)`` (m) and centre uniform in
    the map. The terrain is drawn from its own random stream, so a scenario
    has the same buildings and target with and without terrain.

    CRS: WGS 84 / UTM zone ``utm_epsg`` (default 33N, EPSG:32633), with the
    map centre at easting ``~ U(easting_m)`` and northing ``~ U(northing_m)``
    so that coordinates have real magnitudes (and the float32 precision trap
    of docs/architecture.md § Frames is exercised).
    """

    half_width_m: float = 400.0
    cell_m: float = 50.0
    occupancy: tuple[float, float] = (0.4, 0.9)
    side_m: tuple[float, float] = (12.0, 35.0)
    orientation_jitter_deg: float = 15.0
    height_m: tuple[float, float] = (10.0, 80.0)
    target_radius_m: float = 50.0
    radius_m: float = PlanConfig.radius_m  # the planner's defaults are the paper's setting
    altitude_margin_m: float = 40.0
    target_speed_mps: float = PlanConfig.target_speed_mps
    t_opt_s: float = PlanConfig.t_opt_s
    dem_cell_m: float = 10.0
    dem_margin_m: float = 100.0
    base_elevation_m: tuple[float, float] = (0.0, 200.0)
    hills: tuple[int, int] = (2, 4)
    relief_m: float = 25.0
    hill_sd_m: tuple[float, float] = (80.0, 250.0)
    utm_epsg: int = 32633
    easting_m: tuple[float, float] = (300_000.0, 700_000.0)
    northing_m: tuple[float, float] = (5_000_000.0, 6_000_000.0)

    def __post_init__(self) -> None:
        where = "scenario parameter "
        for f in fields(self):
            value = getattr(self, f.name)
            for v in value if isinstance(value, tuple) else (value,):
                check_number(f.name, v, where=where)  # finite, whatever else holds
        pairs = ("occupancy", "side_m", "height_m", "base_elevation_m", "hill_sd_m", "hills")
        for name in (*pairs, "easting_m", "northing_m"):
            lo, hi = getattr(self, name)
            if not lo <= hi:
                raise InputError(f"scenario parameter {name}: lower bound {lo} > upper {hi}")
        if not (0.0 <= self.occupancy[0] and self.occupancy[1] <= 1.0):
            raise InputError(f"scenario parameter occupancy: {self.occupancy} not within [0, 1]")
        if self.side_m[0] <= 0 or np.sqrt(2.0) * self.side_m[1] > self.cell_m:
            raise InputError(
                f"scenario parameter side_m: {self.side_m} must be > 0 with "
                f"hypot(max, max) <= cell_m = {self.cell_m}"
            )
        if self.height_m[0] <= 0:
            raise InputError(f"scenario parameter height_m: {self.height_m} must be > 0")
        positive = ("half_width_m", "cell_m", "radius_m", "dem_cell_m", "target_speed_mps")
        for name in positive:
            if not getattr(self, name) > 0:
                raise InputError(f"scenario parameter {name}: must be > 0")
        cells = (2.0 * self.half_width_m / self.cell_m) ** 2
        if cells > MAX_SCENARIO_CELLS:
            raise InputError(
                f"{where}half_width_m / cell_m: {cells:.3g} grid cells, more than "
                f"{MAX_SCENARIO_CELLS:,}; shrink half_width_m or grow cell_m"
            )
        nodes = (
            2.0 * (np.sqrt(2.0) * self.half_width_m + self.dem_margin_m) / self.dem_cell_m
        ) ** 2
        check_memory(
            nodes * _BYTES_PER_DEM_NODE,
            f"{where}dem_cell_m = {self.dem_cell_m:g}: a terrain of {nodes:.3g} nodes",
            "grow dem_cell_m",
        )
        if self.radius_m <= self.r_tgt_m:
            raise InputError(
                f"scenario parameter radius_m: orbit radius {self.radius_m} m must exceed "
                f"r_tgt = {self.r_tgt_m} m"
            )

    @property
    def r_tgt_m(self) -> float:
        """Radius of the target region ``t_opt * v_tgt`` (m)."""
        return self.t_opt_s * self.target_speed_mps


@dataclass(frozen=True, eq=False)  # holds a GeoDataFrame: compare scenarios by identity
class Scenario:
    """One random map, a pure function of ``(seed, index)``.

    Attributes
    ----------
    seed, index : int
        What the scenario was drawn from.
    params : ScenarioParams
        The distributions it was drawn with.
    buildings : GeoDataFrame
        Box footprints (Polygons) in ``crs`` with ``height_m`` (m above
        ground), ``min_height_m`` (0) and ``height_source`` (``"height"``).
    target_xy : ndarray (2,)
        Last known target position in ``crs`` (m), outside every footprint.
    crs : pyproj.CRS
        The projected (UTM) CRS of the map.
    config : PlanConfig
        Paper-like planner parameters (altitude AMSL ``altitude_margin_m``
        above the highest roof or ground, ``r_uav = 150 m``, ``r_tgt = 100 m``)
        with a per-scenario planner seed.
    terrain : geotrack.io.terrain.Terrain or None
        Random smooth ground (m AMSL) in ``crs``; None when the ground is the
        plane z = 0.
    """

    seed: int
    index: int
    params: ScenarioParams
    buildings: gpd.GeoDataFrame
    target_xy: np.ndarray
    crs: CRS
    config: PlanConfig
    terrain: Terrain | None = None

    @property
    def coverage(self) -> shapely.Polygon:
        """Where the map is known (m, :attr:`crs`): the square of half-width
        :data:`KNOWN_HALF_WIDTH_M` around the target. Nothing stands beyond the
        block grid, by construction, so empty space there is known to be empty
        (as in the paper's maps)."""
        x, y = (float(v) for v in self.target_xy)
        half = KNOWN_HALF_WIDTH_M
        return shapely.box(x - half, y - half, x + half, y + half)

    def world(self) -> World:
        """Build the World of this map.

        Returns
        -------
        geotrack.world.World
            The Open3D scene of the boxes (and the terrain), in :attr:`crs`
            (m); built in a few milliseconds for the default maps.
        """
        from geotrack.world import World  # world imports the mesh stack; load it on demand

        return World.from_geodataframe(
            self.buildings, self.terrain, crs=self.crs, coverage=self.coverage
        )

    def write(self, directory: str | os.PathLike) -> dict[str, Path]:
        """Write the map as GIS files, atomically.

        Parameters
        ----------
        directory : path
            Output folder (created when missing).

        Returns
        -------
        dict of str to Path
            ``"buildings"``: ``buildings.geojson`` in EPSG:4326 (columns
            ``height`` in metres, as OSM tags it, and ``min_height``);
            ``"dem"``: ``dem.tif`` (float32 GeoTIFF in ``crs``; only with
            terrain); ``"coverage"``: ``coverage.geojson`` (:attr:`coverage`,
            EPSG:4326); ``"scenario"``: ``scenario.json`` with the target
            (lon/lat and x/y), the CRS, the parameters, the planner config and
            ``command``, the ``geotrack plan`` command line (run in
            ``directory``) that re-plans the scenario with that config.
        """
        out = Path(directory)
        out.mkdir(parents=True, exist_ok=True)
        paths: dict[str, Path] = {}
        lonlat = gpd.GeoDataFrame(
            {
                "height": self.buildings["height_m"].to_numpy(),
                "min_height": self.buildings["min_height_m"].to_numpy(),
            },
            geometry=self.buildings.geometry.to_crs(LONLAT).to_numpy(),
            crs=LONLAT,
        )
        paths["buildings"] = out / "buildings.geojson"
        with atomic_path(paths["buildings"]) as tmp:
            lonlat.to_file(tmp, driver="GeoJSON", layer="buildings")
        paths["coverage"] = out / "coverage.geojson"
        known = gpd.GeoDataFrame(geometry=[self.coverage], crs=self.crs).to_crs(LONLAT)
        with atomic_path(paths["coverage"]) as tmp:
            known.to_file(tmp, driver="GeoJSON", layer="coverage")
        if self.terrain is not None:
            t = self.terrain
            # cell-centre nodes ascending in y -> a north-up raster of cells
            transform = Affine(t.dx, 0.0, t.x[0] - t.dx / 2, 0.0, -t.dy, t.y[-1] + t.dy / 2)
            paths["dem"] = out / "dem.tif"
            with atomic_path(paths["dem"]) as tmp:
                write_geotiff(tmp, t.z[::-1], transform, self.crs)
        t_lonlat = gpd.GeoSeries(shapely.points([self.target_xy]), crs=self.crs).to_crs(LONLAT)
        lon, lat = float(t_lonlat.x.iloc[0]), float(t_lonlat.y.iloc[0])
        c = self.config
        command = (
            ["geotrack", "plan", "--buildings", paths["buildings"].name]
            + (["--dem", paths["dem"].name] if "dem" in paths else [])
            + ["--coverage", paths["coverage"].name]
            + [f"--target={lon!r},{lat!r}", "--crs", crs_label(self.crs)]
            + ["--radius", repr(c.radius_m), "--altitude", repr(c.altitude_m)]
            + ["--altitude-ref", c.altitude_ref, "--target-speed", repr(c.target_speed_mps)]
            + ["--t-opt", repr(c.t_opt_s), "--seed", str(c.seed), "--out", "plan"]
        )
        paths["scenario"] = out / "scenario.json"
        write_json(
            paths["scenario"],
            {
                "seed": self.seed,
                "index": self.index,
                "crs": crs_label(self.crs),
                "target": {
                    "lon": lon,
                    "lat": lat,
                    "x": float(self.target_xy[0]),
                    "y": float(self.target_xy[1]),
                },
                "n_buildings": len(self.buildings),
                "params": asdict(self.params),
                "config": self.config.to_dict(),
                "command": command,
            },
        )
        return paths


def scenario_seed_sequence(seed: int, index: int) -> np.random.SeedSequence:
    """The random stream of scenario ``index`` of a run seeded ``seed``.

    Parameters
    ----------
    seed : int
        Run seed (>= 0).
    index : int
        Scenario index (>= 0).

    Returns
    -------
    numpy.random.SeedSequence
        Identical to ``np.random.SeedSequence(seed).spawn(index + 1)[index]``,
        without materialising the first ``index`` children.
    """
    return np.random.SeedSequence(int(seed), spawn_key=(int(index),))


def random_scenario(seed: int, index: int = 0, *, terrain: bool = False, **params) -> Scenario:
    """Draw scenario ``index`` of the run seeded ``seed``.

    Parameters
    ----------
    seed : int
        Run seed (>= 0).
    index : int
        Scenario number within the run (>= 0); each index has an independent
        stream (:func:`scenario_seed_sequence`).
    terrain : bool
        Add random smooth terrain (Gaussian hills) under the buildings.
    **params
        Overrides of :class:`ScenarioParams` (distributions documented there).

    Returns
    -------
    Scenario
        A pure function of ``(seed, index, terrain, params)``.

    Raises
    ------
    InputError
        On a negative seed or index, an unknown parameter or an invalid range.
    """
    if seed < 0 or index < 0:
        raise InputError(f"scenario: seed ({seed}) and index ({index}) must be >= 0")
    known = {f.name for f in fields(ScenarioParams)}
    unknown = sorted(set(params) - known)
    if unknown:
        raise InputError(f"scenario: unknown parameter(s) {', '.join(unknown)}")
    p = ScenarioParams(**params)
    ss_layout, ss_terrain, ss_plan = scenario_seed_sequence(seed, index).spawn(3)
    rng = np.random.default_rng(ss_layout)
    crs = CRS.from_epsg(p.utm_epsg)
    centre = np.array([rng.uniform(*p.easting_m), rng.uniform(*p.northing_m)])
    footprints, heights = _boxes(rng, p, centre)
    target = _target(rng, p, centre, footprints)
    buildings = gpd.GeoDataFrame(
        {
            "height_m": heights,
            "min_height_m": np.zeros(len(heights)),
            "height_source": np.full(len(heights), "height", dtype=object),
        },
        geometry=footprints,
        crs=crs,
    )
    ground = None
    top = heights.max(initial=0.0)
    if terrain:
        ground = _terrain(np.random.default_rng(ss_terrain), p, centre, crs)
        # highest roof AMSL (a box stands on the lowest ground under it) or hill top
        roofs = ground.min_under(footprints) + heights
        top = max(roofs.max(initial=-np.inf), ground.z_range[1])
    config = PlanConfig(
        sensor=PAPER_SENSOR,
        radius_m=p.radius_m,
        altitude_m=float(top + p.altitude_margin_m),
        altitude_ref="amsl",
        target_speed_mps=p.target_speed_mps,
        t_opt_s=p.t_opt_s,
        seed=int(ss_plan.generate_state(1)[0]),
    )
    return Scenario(
        seed=int(seed),
        index=int(index),
        params=p,
        buildings=buildings,
        target_xy=target,
        crs=crs,
        config=config,
        terrain=ground,
    )


def scenario_targets(
    scenario: Scenario, n_targets: int, distance_m: tuple[float, float] = (30.0, 400.0)
) -> np.ndarray:
    """``n_targets`` targets of a scenario: its own and ``n_targets - 1`` more around it.

    Each further target lies at a distance ``~ U(distance_m)`` (m) from the
    scenario's target in a uniform direction, redrawn until it is outside
    every footprint and at least ``distance_m[0]`` from the targets before it;
    drawn from the scenario's fourth independent stream, so the map, the
    target and the planner seed are those of :func:`random_scenario`.

    Parameters
    ----------
    scenario : Scenario
        The map (its ``seed``, ``index`` and buildings).
    n_targets : int
        ``K >= 1``.
    distance_m : (float, float)
        Range of the distances (m) from the first target.

    Returns
    -------
    ndarray (K, 2)
        Positions (m, the scenario's CRS), ``scenario.target_xy`` first.

    Raises
    ------
    InputError
        No free position found (a map almost covered by buildings).
    """
    check_number("n_targets", n_targets, low=1.0)
    lo, hi = (float(v) for v in distance_m)
    check_number("distance_m", lo, low=0.0)
    check_number("distance_m", hi, low=lo)
    stream = scenario_seed_sequence(scenario.seed, scenario.index).spawn(4)[3]
    rng = np.random.default_rng(stream)
    tree = shapely.STRtree(np.asarray(scenario.buildings.geometry.values))
    out = [np.asarray(scenario.target_xy, dtype=float)]
    for _ in range(100 * int(n_targets)):
        if len(out) == n_targets:
            return np.array(out)
        d, a = rng.uniform(lo, hi), rng.uniform(0.0, 2.0 * np.pi)
        cand = out[0] + d * np.array([np.cos(a), np.sin(a)])
        free = len(tree.query(shapely.points(cand), predicate="intersects")) == 0
        if free and min(np.hypot(*(cand - p)) for p in out) >= lo:
            out.append(cand)
    raise InputError(f"scenario: no room for {n_targets} targets outside the buildings")


def _boxes(
    rng: np.random.Generator, p: ScenarioParams, centre: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Non-overlapping rotated boxes on a rotated block grid: (Polygons, heights m)."""
    n = int(np.floor(2.0 * p.half_width_m / p.cell_m))
    offsets = (np.arange(n) + 0.5) * p.cell_m - n * p.cell_m / 2.0
    gx, gy = (a.ravel() for a in np.meshgrid(offsets, offsets))
    p_occ = rng.uniform(*p.occupancy)
    psi = rng.uniform(0.0, np.pi / 2.0)
    m = gx.size
    # draw every per-cell quantity for all cells, then keep the occupied ones,
    # so the stream consumed does not depend on the occupancy outcome
    occupied = rng.random(m) < p_occ
    a = rng.uniform(*p.side_m, m)
    b = rng.uniform(*p.side_m, m)
    turn = psi + np.radians(rng.uniform(-p.orientation_jitter_deg, p.orientation_jitter_deg, m))
    slack = (p.cell_m - np.hypot(a, b)) / 2.0
    jx = rng.uniform(-1.0, 1.0, m) * slack
    jy = rng.uniform(-1.0, 1.0, m) * slack
    h = rng.uniform(*p.height_m, m)
    a, b, turn, h = a[occupied], b[occupied], turn[occupied], h[occupied]
    # box centre in the (unrotated) grid frame, then the grid rotated by psi
    cx, cy = gx[occupied] + jx[occupied], gy[occupied] + jy[occupied]
    cp, sp = np.cos(psi), np.sin(psi)
    cxr, cyr = cp * cx - sp * cy, sp * cx + cp * cy
    # corners (k, 5, 2), closed ring, counter-clockwise
    ux = np.array([-0.5, 0.5, 0.5, -0.5, -0.5])
    uy = np.array([-0.5, -0.5, 0.5, 0.5, -0.5])
    lx = a[:, None] * ux
    ly = b[:, None] * uy
    ct, st = np.cos(turn)[:, None], np.sin(turn)[:, None]
    x = centre[0] + cxr[:, None] + ct * lx - st * ly
    y = centre[1] + cyr[:, None] + st * lx + ct * ly
    polys = shapely.polygons(np.stack([x, y], axis=-1))
    return polys, h


def _target(
    rng: np.random.Generator, p: ScenarioParams, centre: np.ndarray, footprints: np.ndarray
) -> np.ndarray:
    """Uniform point of the disc around ``centre`` outside every footprint (m)."""
    tree = shapely.STRtree(footprints)
    for _ in range(100):
        r = p.target_radius_m * np.sqrt(rng.random(64))
        a = rng.uniform(0.0, 2.0 * np.pi, 64)
        cand = centre + np.column_stack([r * np.cos(a), r * np.sin(a)])
        hit = tree.query(shapely.points(cand), predicate="intersects")[0]
        free = np.setdiff1d(np.arange(len(cand)), hit)
        if free.size:
            return cand[free[0]]
    raise InputError("scenario: no target position outside the buildings; lower occupancy")


def _terrain(rng: np.random.Generator, p: ScenarioParams, centre: np.ndarray, crs: CRS) -> Terrain:
    """Base elevation plus Gaussian hills on a grid covering the map (m AMSL)."""
    half = np.sqrt(2.0) * p.half_width_m + p.dem_margin_m  # the grid turned by any psi
    n = int(np.ceil(2.0 * half / p.dem_cell_m))
    xs = centre[0] - half + (np.arange(n) + 0.5) * p.dem_cell_m
    ys = centre[1] - half + (np.arange(n) + 0.5) * p.dem_cell_m
    k = int(rng.integers(p.hills[0], p.hills[1] + 1))
    amp = rng.uniform(-p.relief_m, p.relief_m, k)
    sd = rng.uniform(*p.hill_sd_m, k)
    hx = centre[0] + rng.uniform(-p.half_width_m, p.half_width_m, k)
    hy = centre[1] + rng.uniform(-p.half_width_m, p.half_width_m, k)
    base = rng.uniform(*p.base_elevation_m)
    ex = np.exp(-((xs[None, :] - hx[:, None]) ** 2) / (2.0 * sd[:, None] ** 2))  # (k, nx)
    ey = np.exp(-((ys[None, :] - hy[:, None]) ** 2) / (2.0 * sd[:, None] ** 2))  # (k, ny)
    z = base + np.einsum("k,kr,kc->rc", amp, ey, ex)
    return Terrain(xs, ys, z, crs, source="random terrain")
