"""geotrack's whole-orbit visibility map against GDAL's ``gdal_viewshed``.

Both answer the same question on the same grid: for each ground cell, at how
many of the ``n_theta`` orbit waypoints does a UAV see a target standing
``target_height`` m above the cell?

- geotrack: :func:`geotrack.maps.visibility.visibility_map`, both methods: ``rays``
  (one exact 3-D Embree segment per cell and waypoint) and ``shadows`` (the
  default: the same map, cell for cell, from building shadows with rays only
  where a shadow cannot decide; checked identical here).
- GDAL: the buildings rasterised into a DSM (ground + roof tops, cell-centre
  rule, the same grid), one ``gdal_viewshed`` per waypoint, the binary
  viewsheds accumulated. ``gdal_viewshed`` needs the observer inside the
  raster, so the grid covers the orbit. ``-oz`` is the observer's height above
  the DSM cell under it, so ``oz = altitude - DSM(observer cell)``; ``-tz`` is
  the target height above the DSM; ``-cc 0`` (flat earth, as geotrack).

GDAL knows no coverage: beyond the buildings' data its DSM is open ground. So
geotrack's maps here take the space beyond the data as open too
(``unknown="open"``); under geotrack's default (``"blocked"``) an orbit
larger than the data's extent would see almost nothing, which is true of the
data but not GDAL's question.

Agreement is reported on ground cells at least ``--edge-cells`` cells from any
building cell (where a 2.5-D raster is unambiguous), and on all ground cells.
Times (medians of ``--repeat`` runs): geotrack in-process; GDAL as the
command-line loop (``n_theta`` processes, what a GIS user runs, timed once)
and, when Debian's ``python3-gdal`` is present, in-process
``gdal.ViewshedGenerate`` on a MEM dataset (the algorithm alone: the loop over
the waypoints is timed inside the GDAL process, one process per repeat,
interleaved with as many runs of the shadow map, whose median is the paired
ratio).

Run from the repository root (needs ``gdal-bin``)::

    .venv/bin/python benchmarks/compare_gdal_viewshed.py            # NYC Union Square
    .venv/bin/python benchmarks/compare_gdal_viewshed.py --buildings data/demo_city.geojson
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import geopandas as gpd
import numpy as np
import pandas as pd
import rasterio
import shapely
from rasterio.features import rasterize
from scipy import ndimage

from geotrack.maps.raster import MapGrid, SeenOptions, raster_grid, visibility_at_points
from geotrack.maps.steps import MapSteps
from geotrack.maps.visibility import visibility_map
from geotrack.orbit import Orbit
from geotrack.sensor import Sensor
from geotrack.world import World

REPO = Path(__file__).resolve().parents[1]
DEFAULT_CITY = REPO.parent / "shared" / "data" / "nyc_union_square.geojson"
SYSTEM_PYTHON = "/usr/bin/python3"

# In-process GDAL (Debian's python3-gdal lives outside the virtualenv): reads the
# DSM and the observers, runs ViewshedGenerate into MEM datasets, saves the stack.
GDAL_INPROCESS = """
import sys, time, numpy as np
from osgeo import gdal
dsm, obs, out, repeat = sys.argv[1], np.load(sys.argv[2]), sys.argv[3], int(sys.argv[4])
max_distance = float(sys.argv[5]) if len(sys.argv) > 5 else 0.0  # 0: unlimited
src = gdal.Open(dsm)  # keep the dataset alive while its band is used
band = src.GetRasterBand(1)
times = []
for _ in range(repeat):
    stack = []
    t0 = time.perf_counter()
    for x, y, oz, tz in obs:
        ds = gdal.ViewshedGenerate(band, "MEM", "", [], x, y, oz, tz, 1, 0, 0, -1, 0.0,
                                   gdal.GVM_Edge, max_distance)
        stack.append(ds.GetRasterBand(1).ReadAsArray())
    times.append(time.perf_counter() - t0)
print(" ".join(str(t) for t in times))
if not max_distance:  # a maximum distance crops each viewshed to its window in range
    np.save(out, np.array(stack, dtype=np.uint8))
"""


def cli_text(value: float) -> str:
    """``value`` as the ``gdal_viewshed`` command line gets it (6 decimals)."""
    return f"{value:.6f}"


def cli_values(values: np.ndarray) -> np.ndarray:
    """``values`` rounded as on the command line (:func:`cli_text`, parsed back), so that
    ``gdal.ViewshedGenerate`` in-process gets the very observers the CLI loop gets."""
    return np.vectorize(lambda v: float(cli_text(v)), otypes=[float])(values)


def dsm_of(world: World, area, resolution: float) -> tuple[np.ndarray, np.ndarray, object]:
    """Ground + roof-top surface on the visibility grid, and the building-cell mask."""
    x, y, transform = raster_grid(area, resolution)
    gx, gy = np.meshgrid(x, y)
    ground = world.ground_z(gx, gy)
    b = world.buildings.sort_values("top_m")  # later shapes win: the highest roof
    roofs = rasterize(
        zip(b.geometry, b["top_m"], strict=True),
        out_shape=gx.shape,
        transform=transform,
        fill=np.nan,
        dtype="float64",
    )
    inside = np.isfinite(roofs)
    return np.where(inside, np.fmax(roofs, ground), ground), inside, transform


def write_dsm(path: Path, dsm: np.ndarray, crs: object, transform: object) -> None:
    """The DSM as the float32 GeoTIFF ``gdal_viewshed`` and ``gdal.ViewshedGenerate`` read."""
    with rasterio.open(path, "w", driver="GTiff", width=dsm.shape[1], height=dsm.shape[0],
                       count=1, dtype="float32", crs=crs, transform=transform) as dst:  # fmt: skip
        dst.write(dsm.astype(np.float32), 1)


def with_random_boxes(world: World, n: int, seed: int = 3) -> World:
    """``world`` with ``n`` random boxes added around the centre of its bounds (on its DEM)."""
    xmin, ymin, xmax, ymax = world.bounds
    centre = np.array([(xmin + xmax) / 2.0, (ymin + ymax) / 2.0])
    rng = np.random.default_rng(seed)
    xy = centre + rng.uniform(-400, 400, (n, 2))
    half = rng.uniform(8, 20, (n, 2))
    boxes = gpd.GeoDataFrame(
        {"height_m": rng.uniform(6, 40, n)},
        geometry=shapely.box(*(xy - half).T, *(xy + half).T),
        crs=world.crs,
    )
    keep = ~boxes.intersects(shapely.union_all(world.buildings.geometry.values))
    b = pd.concat([world.buildings[["height_m", "min_height_m", "geometry"]], boxes[keep]])
    return World.from_geodataframe(gpd.GeoDataFrame(b, crs=world.crs), world.terrain)


def exact_prism_blocked(world: World, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Independent exact occlusion of segments ``a -> b`` by prisms on flat ground (shapely).

    Over each footprint a segment crosses, its height is linear, so it meets
    the solid ``[base_m, top_m]`` iff its lowest point over the crossing is
    below the roof and its highest above the base; both are at the ends of the
    crossing pieces. Valid without a DEM (the ground plane blocks nothing).
    """
    polys = world.buildings.geometry.values
    top, base = world.buildings["top_m"].to_numpy(), world.buildings["base_m"].to_numpy()
    lines = shapely.linestrings(np.stack([a[:, :2], b[:, :2]], axis=1))
    seg, bld = shapely.STRtree(polys).query(lines, predicate="intersects")
    xy, piece = shapely.get_coordinates(shapely.intersection(lines[seg], polys[bld]),
                                        return_index=True)  # fmt: skip
    s = seg[piece]
    d = b[s, :2] - a[s, :2]
    t = np.einsum("ij,ij->i", xy - a[s, :2], d) / np.einsum("ij,ij->i", d, d)
    z = a[s, 2] + t * (b[s, 2] - a[s, 2])
    zmin = np.full(len(seg), np.inf)
    zmax = np.full(len(seg), -np.inf)
    np.minimum.at(zmin, piece, z)
    np.maximum.at(zmax, piece, z)
    blocked = np.zeros(len(a), bool)
    blocked[seg[(zmin < top[bld]) & (zmax > base[bld])]] = True
    return blocked


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--buildings", default=str(DEFAULT_CITY), help="'' for none (a bare DEM)")
    ap.add_argument("--dem", type=Path)
    ap.add_argument("--radius", type=float, default=150.0, help="orbit radius (m)")
    ap.add_argument("--agl", type=float, default=130.0, help="orbit height above the centre (m)")
    ap.add_argument("--n-theta", type=int, default=36)
    ap.add_argument("--resolution", type=float, default=1.0)
    ap.add_argument("--target-height", type=float, default=1.5)
    ap.add_argument("--margin", type=float, default=30.0, help="grid beyond the orbit (m)")
    ap.add_argument("--edge-cells", type=int, default=2)
    ap.add_argument("--repeat", type=int, default=5, help="timed runs of each method (median)")
    ap.add_argument("--add-buildings", type=int, default=0, metavar="N",
                    help="add N random boxes (16-40 m wide, 6-40 m tall, seed 3) within 400 m of "
                         "the centre, e.g. on a bare DEM")  # fmt: skip
    ap.add_argument("--dense-city", action="store_true",
                    help="the generated city of dense_city.py instead of --buildings")  # fmt: skip
    args = ap.parse_args()
    if shutil.which("gdal_viewshed") is None:
        sys.exit("gdal_viewshed not found: apt-get install gdal-bin")

    if args.dense_city:
        sys.path.insert(0, str(Path(__file__).resolve().parent))
        from dense_city import dense_city

        world = World.from_geodataframe(dense_city(), None)
        args.buildings = "dense_city (generated)"
    else:
        world = World.from_files(args.buildings or None, args.dem)
    if args.add_buildings:
        world = with_random_boxes(world, args.add_buildings)
    xmin, ymin, xmax, ymax = world.bounds
    centre = ((xmin + xmax) / 2.0, (ymin + ymax) / 2.0)
    altitude = float(world.ground_z(*centre)) + args.agl
    half = args.radius + args.margin
    area = (centre[0] - half, centre[1] - half, centre[0] + half, centre[1] + half)
    waypoints = Orbit(np.asarray(centre), args.radius, altitude).waypoints(args.n_theta)

    orbit = Orbit(centre, args.radius, altitude)
    seen = SeenOptions(args.target_height, Sensor(), "open")
    steps = MapSteps.of_waypoints(orbit.waypoints(args.n_theta), seen)
    grid = MapGrid(area, args.resolution)

    def timed(method: str, repeat: int) -> tuple[np.ndarray, float, dict]:
        runs, info = [], {}
        for _ in range(repeat):
            t0 = time.perf_counter()
            values, _ = visibility_map(world, steps, grid, method=method, info=info)
            runs.append(time.perf_counter() - t0)
        return values, float(np.median(runs)), info

    visibility_map(world, MapSteps.of_waypoints(orbit.waypoints(1), seen), grid)  # compile
    ours, t_ours, _ = timed("rays", args.repeat)
    fast, t_fast, fast_info = timed("shadows", args.repeat)
    identical = bool(((fast == ours) | (np.isnan(fast) & np.isnan(ours))).all())

    t0 = time.perf_counter()
    dsm, inside, transform = dsm_of(world, area, args.resolution)
    t_dsm = time.perf_counter() - t0
    rows, cols = rasterio.transform.rowcol(transform, waypoints[:, 0, 0], waypoints[:, 0, 1])
    observers = cli_values(
        np.column_stack(
            [
                waypoints[:, 0, 0],
                waypoints[:, 0, 1],
                altitude - dsm[rows, cols],
                np.full(args.n_theta, args.target_height),
            ]
        )
    )
    with tempfile.TemporaryDirectory() as tmp:
        dsm_path = Path(tmp) / "dsm.tif"
        write_dsm(dsm_path, dsm, world.crs.to_wkt(), transform)
        stack_cli = np.zeros((args.n_theta, *dsm.shape), bool)
        t0 = time.perf_counter()
        for k, (ox, oy, oz, tz) in enumerate(observers):
            out = Path(tmp) / f"vs{k}.tif"
            subprocess.run(
                ["gdal_viewshed", "-q", "-ox", cli_text(ox), "-oy", cli_text(oy),
                 "-oz", cli_text(oz), "-tz", cli_text(tz), "-cc", "0", "-vv", "1", "-iv", "0",
                 "-ov", "0", str(dsm_path), str(out)],
                check=True,
            )  # fmt: skip
            with rasterio.open(out) as src:
                stack_cli[k] = src.read(1) > 0
        t_gdal_cli = time.perf_counter() - t0
        t_gdal_lib = None
        if Path(SYSTEM_PYTHON).exists():
            np.save(Path(tmp) / "obs.npy", observers)
            gdal_runs, fast_runs = [], []
            for _ in range(args.repeat):  # interleaved, so that a drifting load hits both alike
                run = subprocess.run(
                    [SYSTEM_PYTHON, "-c", GDAL_INPROCESS, str(dsm_path),
                     str(Path(tmp) / "obs.npy"), str(Path(tmp) / "stack.npy"), "1"],
                    capture_output=True, text=True,
                )  # fmt: skip
                if run.returncode != 0:
                    print(f"in-process GDAL skipped: {run.stderr.strip()[-200:]}")
                    break
                gdal_runs.append(float(run.stdout.split()[0]))
                fast_runs.append(timed("shadows", 1)[1])
            if gdal_runs:
                t_gdal_lib = float(np.median(gdal_runs))
                t_fast_paired = float(np.median(fast_runs))
                stack = np.load(Path(tmp) / "stack.npy") > 0
                assert (stack == stack_cli).all(), "GDAL library and CLI disagree"
    theirs = stack_cli.mean(axis=0)

    ground = ~inside & np.isfinite(ours)
    far = ground & (ndimage.distance_transform_edt(~inside) > args.edge_cells)
    # Per-ray agreement (untimed): geotrack's binary LOS per waypoint at the far cells.
    x, y, _ = raster_grid(area, args.resolution)
    gx, gy = np.meshgrid(x, y)
    pts = np.column_stack([gx[far], gy[far], world.ground_z(gx[far], gy[far]) + args.target_height])
    ours_rays = np.array([visibility_at_points(world, pts, waypoints[k : k + 1], unknown="open")
                          for k in range(args.n_theta)]) > 0.5  # fmt: skip
    gdal_rays = stack_cli[:, far]
    # Referee on the rays where they differ (and on a sample where they agree).
    differ = np.flatnonzero(ours_rays.ravel() != gdal_rays.ravel())
    same = np.random.default_rng(0).choice(np.flatnonzero(ours_rays.ravel() == gdal_rays.ravel()),
                                           20_000, replace=False)  # fmt: skip
    referee = {}
    for name, idx in (("differ", differ), ("agree", same)):
        k, m = np.divmod(idx, len(pts))
        clear = ~exact_prism_blocked(world, pts[m], waypoints[k, 0])
        referee[name] = (np.mean(clear == ours_rays.ravel()[idx]), len(idx))

    n_cells = ours.size
    print(
        f"city: {Path(args.buildings).name if args.buildings else 'none'}"
        f"{' + ' + args.dem.name if args.dem else ''}, {len(world.buildings)} buildings, "
        f"CRS {world.crs.to_string()}"
    )
    print(
        f"grid: {ours.shape[1]} x {ours.shape[0]} cells at {args.resolution:g} m; orbit r = "
        f"{args.radius:g} m at {altitude:.1f} m AMSL, {args.n_theta} waypoints, target "
        f"{args.target_height:g} m"
    )
    print(
        f"ground cells: {ground.sum():,}; more than {args.edge_cells} cells from a building: "
        f"{far.sum():,}"
    )
    for name, mask in (("away from edges", far), ("all ground", ground)):
        d = np.abs(ours[mask] - theirs[mask])
        print(
            f"agreement ({name}): mean |diff| {d.mean():.4f}; identical {np.mean(d < 1e-6):.1%}; "
            f"within one waypoint {np.mean(d <= 1.0 / args.n_theta + 1e-6):.1%}; "
            f"mean map geotrack {ours[mask].mean():.4f}, GDAL {theirs[mask].mean():.4f}"
        )
    agree = ours_rays == gdal_rays
    print(
        f"per-ray agreement away from edges: {agree.mean():.2%} of {agree.size:,} rays "
        f"(geotrack sees, GDAL not: {np.mean(ours_rays & ~gdal_rays):.2%}; "
        f"GDAL sees, geotrack not: {np.mean(~ours_rays & gdal_rays):.2%})"
    )
    if world.terrain is None:
        print(
            "exact 2.5-D referee (shapely) sides with geotrack on "
            f"{referee['differ'][0]:.1%} of the {referee['differ'][1]:,} differing rays and on "
            f"{referee['agree'][0]:.2%} of {referee['agree'][1]:,} sampled agreeing rays"
        )
    rays = int(ground.sum()) * args.n_theta
    print(f"load average {os.getloadavg()[0]:.2f}; medians of {args.repeat} runs")
    print(f"geotrack rays:    {t_ours:.3f} s ({rays:,} rays, {rays / t_ours / 1e6:.1f} M rays/s)")
    share = fast_info["rays"] / rays
    print(f"geotrack shadows: {t_fast:.3f} s ({fast_info['rays']:,} rays, {share:.2%} of the "
          f"pairs); identical to rays: {identical}")  # fmt: skip
    print(f"gdal_viewshed x {args.n_theta} (CLI processes, once): {t_gdal_cli:.2f} s "
          f"-> ratio rays / GDAL CLI = {t_ours / t_gdal_cli:.2f}, "
          f"shadows / GDAL CLI = {t_fast / t_gdal_cli:.3f}")  # fmt: skip
    if t_gdal_lib is not None:
        print(f"gdal.ViewshedGenerate x {args.n_theta} (in-process, MEM): {t_gdal_lib:.3f} s "
              f"-> ratio rays / GDAL library = {t_ours / t_gdal_lib:.2f}, "
              f"shadows / GDAL library = {t_fast / t_gdal_lib:.2f}")  # fmt: skip
        print(f"interleaved with GDAL's runs: shadows {t_fast_paired:.3f} s -> ratio "
              f"{t_fast_paired / t_gdal_lib:.2f}")  # fmt: skip
    print(f"({n_cells:,} cells per viewshed; building the DSM took {t_dsm:.2f} s, not counted)")


if __name__ == "__main__":
    main()
