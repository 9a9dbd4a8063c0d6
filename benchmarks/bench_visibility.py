"""Benchmark: whole-orbit visibility maps, shadows against rays, with rays cast and peak RSS.

The issue's sizing: 1 km^2 at 1 m (1000 x 1000 cells) around NYC Union Square,
one UAV on a 150 m orbit 130 m up, 72 waypoints. Each method runs in its own
subprocess (so each peak RSS is its own: ``ru_maxrss``, imports and the World
included), ``--repeat`` times after one untimed warm-up map (numba compiles
its kernels on first use, then reads them from its cache); the maps of both
methods are compared cell for cell. The space beyond the data counts as open
(``--unknown open``, the default here): the map's 1 km² is larger than NYC's
data, and under ``blocked`` the cells outside it would be 0 at once instead of
computed.

``--plan plan.json`` instead maps that plan's orbit (all its UAVs) over
``--around`` metres of its target, in one process, against in-process
``gdal.ViewshedGenerate`` (one viewshed per UAV position, on the DSM of
:func:`compare_gdal_viewshed.dsm_of`, Debian's python3-gdal), runs
interleaved: the README's visibility command against GDAL.

``--city-wide`` instead writes a synthetic city of ``--km`` x ``--km``
(rotated boxes every 30 m, 5-60 m tall, 1 in 4 with a courtyard:
:func:`bench_scene_build.synthetic_city`) to a FlatGeobuf and runs the CLI on
it at ``--resolution`` (2 for the issue's sizing) over the whole city with one
UAV circling its centre (150 m radius, 130 m up, 72 waypoints): a tiled map
on a local Dask cluster,
written as one COG. It reports the wall time of the command and the peak
RSS of its whole process tree (client and workers, sampled every 0.2 s).

Run from the repository root::

    .venv/bin/python benchmarks/bench_visibility.py            # --around 500 --resolution 1
    .venv/bin/python benchmarks/bench_visibility.py --buildings data/demo_city.geojson \\
        --dem data/demo_dem.tif --around 300 --resolution 2
    .venv/bin/python benchmarks/bench_visibility.py --city-wide --km 5 --resolution 2  # 25 km²
    .venv/bin/geotrack demo --out geotrack-demo
    .venv/bin/python benchmarks/bench_visibility.py --plan geotrack-demo/plan.json \\
        --buildings data/demo_city.geojson --dem data/demo_dem.tif --around 300 --resolution 2
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
DEFAULT_CITY = REPO.parent / "shared" / "data" / "nyc_union_square.geojson"


def one(args: argparse.Namespace) -> None:
    """Time one method (in this process) and print a JSON line; save the map."""
    from geotrack.maps.raster import MapGrid, SeenOptions
    from geotrack.maps.steps import MapSteps
    from geotrack.maps.visibility import visibility_map
    from geotrack.orbit import Orbit
    from geotrack.sensor import Sensor
    from geotrack.world import World

    world = World.from_files(args.buildings, args.dem)
    xmin, ymin, xmax, ymax = world.bounds
    cx, cy = (xmin + xmax) / 2.0, (ymin + ymax) / 2.0
    altitude = float(world.ground_z(cx, cy)) + args.agl
    h = args.around
    orbit = Orbit((cx, cy), args.radius, altitude)
    seen = SeenOptions(1.5, Sensor(), args.unknown)
    grid = MapGrid((cx - h, cy - h, cx + h, cy + h), args.resolution)
    steps = MapSteps.of_waypoints(orbit.waypoints(args.n_theta), seen)
    warm = MapSteps.of_waypoints(orbit.waypoints(2), seen)
    visibility_map(world, warm, grid, method=args.one)  # warm-up (kernel cache, BVH)
    times, info = [], {}
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        values, _ = visibility_map(world, steps, grid, method=args.one, info=info)
        times.append(time.perf_counter() - t0)
    np.save(args.save, values)
    print(
        json.dumps(
            {
                "method": info["method"],
                "median_s": float(np.median(times)),
                "min_s": float(min(times)),
                "pairs": info["pairs"],
                "rays": info["rays"],
                "shape": list(values.shape),
                "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
            }
        )
    )


def plan_vs_gdal(args: argparse.Namespace) -> None:
    """The README command's map of a plan.json (shadows, rays) and GDAL's viewsheds of its UAVs.

    The map is the one ``geotrack visibility --plan P --around A`` computes
    (:class:`~geotrack.maps.orbits.MapOrbit` of the plan, its sensor and
    coverage policy, :meth:`~geotrack.maps.steps.MapSteps.extent`), without
    the file writing. GDAL runs twice per repeat: unlimited, and with its
    maximum distance at the sensor's range when it has one (GDAL's counterpart of
    the sensor: horizontal distance, so it keeps a superset of the cells in range).
    """
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from compare_gdal_viewshed import GDAL_INPROCESS, SYSTEM_PYTHON, dsm_of, write_dsm

    from geotrack.export.plan_json import read_plan_json
    from geotrack.maps.orbits import MapOrbit
    from geotrack.maps.raster import MapGrid
    from geotrack.maps.steps import MapSteps
    from geotrack.maps.visibility import visibility_map
    from geotrack.world import World

    world = World.from_files(args.buildings, args.dem)
    steps = MapSteps.of_orbits([MapOrbit.from_plan(read_plan_json(args.plan), world, args.plan)])
    area = steps.extent(world, around_m=args.around)
    grid = MapGrid(area, args.resolution)
    max_range = steps.sensor.max_range_m
    runs: dict[str, list[float]] = {"shadows": [], "rays": [], "gdal": [], "gdal in range": []}
    maps, info = {}, {}
    visibility_map(world, MapSteps.of_waypoints(steps.waypoints[:2], steps.seen), grid)
    dsm, _, transform = dsm_of(world, area, args.resolution)
    wp = steps.waypoints.reshape(-1, 3)
    import rasterio

    r, c = rasterio.transform.rowcol(transform, wp[:, 0], wp[:, 1])
    inside = (0 <= r) & (r < dsm.shape[0]) & (0 <= c) & (c < dsm.shape[1])
    wp = wp[np.asarray(inside)]  # gdal_viewshed needs the observer on the raster
    r, c = np.asarray(r)[inside], np.asarray(c)[inside]
    obs = np.column_stack([wp[:, 0], wp[:, 1], wp[:, 2] - dsm[r, c], np.full(len(wp), 1.5)])
    gdal_runs = {"gdal": "0"} | ({"gdal in range": str(max_range)} if max_range else {})
    with tempfile.TemporaryDirectory() as tmp:
        dsm_path = Path(tmp) / "dsm.tif"
        write_dsm(dsm_path, dsm, world.crs.to_wkt(), transform)
        np.save(Path(tmp) / "obs.npy", obs)
        for _ in range(args.repeat):
            for name, max_distance in gdal_runs.items():
                run = subprocess.run(
                    [SYSTEM_PYTHON, "-c", GDAL_INPROCESS, str(dsm_path), str(Path(tmp) / "obs.npy"),
                     str(Path(tmp) / "stack.npy"), "1", max_distance],
                    capture_output=True, text=True,
                )  # fmt: skip
                if run.returncode:
                    raise SystemExit(f"in-process GDAL failed: {run.stderr.strip()[-400:]}")
                runs[name].append(float(run.stdout.split()[0]))
            for method in ("shadows", "rays"):
                t0 = time.perf_counter()
                maps[method], _ = visibility_map(
                    world, steps, grid, method=method, info=info.setdefault(method, {})
                )
                runs[method].append(time.perf_counter() - t0)
    a, b = maps["shadows"], maps["rays"]
    same = bool(((a == b) | (np.isnan(a) & np.isnan(b))).all())
    n_steps, n_uavs = steps.waypoints.shape[:2]
    print(f"{args.plan}: {a.shape[1]} x {a.shape[0]} cells at {args.resolution:g} m, "
          f"{n_uavs} UAVs x {n_steps} waypoints, sensor range {max_range} m, unknown "
          f"{steps.unknown}; load average {os.getloadavg()[0]:.2f}; medians of {args.repeat} "
          f"interleaved runs")  # fmt: skip
    gdal = {name: float(np.median(runs[name])) for name in gdal_runs}
    for method in ("shadows", "rays"):
        t = float(np.median(runs[method]))
        ratios = ", ".join(f"{t / g:.2f} to {name}" for name, g in gdal.items())
        print(f"{method:8} {t:7.3f} s  ({info[method]['rays']:,} rays of "
              f"{info[method]['pairs']:,} pairs)  ratio {ratios}")  # fmt: skip
    for name, max_distance in gdal_runs.items():
        print(f"{name:14} gdal.ViewshedGenerate x {len(obs)} (in-process, MEM, maximum "
              f"distance {max_distance} m): {gdal[name]:.3f} s")  # fmt: skip
    print(f"maps identical cell for cell: {same}")


def city_wide(args: argparse.Namespace) -> None:
    """The CLI on a synthetic --km x --km city: wall time, peak RSS of the process tree."""
    import psutil

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from bench_scene_build import synthetic_city

    n = int((args.km * 1000 / 30) ** 2)
    city = synthetic_city(n)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "city.fgb"
        city.to_file(path)
        lonlat = city.to_crs("EPSG:4326").total_bounds
        lon, lat = (lonlat[0] + lonlat[2]) / 2, (lonlat[1] + lonlat[3]) / 2
        out = Path(tmp) / "city.tif"
        cmd = [str(Path(sys.executable).with_name("geotrack")), "visibility",
               "--centre", f"{lon},{lat}", "--radius", str(args.radius), "--altitude",
               str(args.agl), "--buildings", str(path), "--area", ",".join(map(str, lonlat)),
               "--resolution", str(args.resolution), "--n-theta", str(args.n_theta),
               "--method", args.methods.split(",")[0], "--out", str(out), "--json"]  # fmt: skip
        t0 = time.perf_counter()
        proc = psutil.Popen(cmd, stdout=subprocess.PIPE, text=True)
        peak = 0
        while proc.poll() is None:
            try:
                tree = [proc, *proc.children(recursive=True)]
                peak = max(peak, sum(p.memory_info().rss for p in tree))
            except psutil.Error:
                pass
            time.sleep(0.2)
        wall = time.perf_counter() - t0
        summary = json.loads(proc.stdout.read())
        size = out.stat().st_size
    print(f"{n:,} buildings, {args.km:g} x {args.km:g} km at {args.resolution:g} m: "
          f"{summary['shape'][1]} x {summary['shape'][0]} cells, {args.n_theta} waypoints; "
          f"load average {os.getloadavg()[0]:.2f}")  # fmt: skip
    print(f"wall {wall:.1f} s (map {summary['seconds']:.1f} s), peak RSS of the process tree "
          f"{peak / 2**20:.0f} MB, COG {size / 2**20:.1f} MB; {summary['rays']:,} rays for "
          f"{summary['pairs']:,} pairs ({summary['rays'] / summary['pairs']:.2%})")  # fmt: skip


def main() -> None:
    """Run both methods in subprocesses and print a table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--buildings", type=Path, default=DEFAULT_CITY)
    ap.add_argument("--dem", type=Path)
    ap.add_argument("--around", type=float, default=500.0, help="half-side of the map (m)")
    ap.add_argument("--resolution", type=float, default=1.0)
    ap.add_argument("--radius", type=float, default=150.0)
    ap.add_argument("--agl", type=float, default=130.0, help="orbit height above the centre (m)")
    ap.add_argument("--n-theta", type=int, default=72)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--methods", default="shadows,rays")
    ap.add_argument("--unknown", choices=("open", "blocked"), default="open",
                    help="lines of sight leaving the data's coverage (default open: the map's "
                         "cells beyond the data are computed, not 0 at once)")  # fmt: skip
    ap.add_argument("--plan", type=Path, help="map this plan.json's orbit, against GDAL")
    ap.add_argument("--city-wide", action="store_true", help="a synthetic city through the CLI")
    ap.add_argument("--km", type=float, default=5.0, help="side of the --city-wide city (km)")
    ap.add_argument("--one", help=argparse.SUPPRESS)
    ap.add_argument("--save", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.city_wide:
        city_wide(args)
        return
    if args.plan:
        plan_vs_gdal(args)
        return
    if args.one:
        one(args)
        return
    rows, maps = [], {}
    with tempfile.TemporaryDirectory() as tmp:
        for method in args.methods.split(","):
            save = Path(tmp) / f"{method}.npy"
            cmd = [sys.executable, __file__, "--one", method, "--save", str(save)]
            for key in ("buildings", "dem", "around", "resolution", "radius", "agl", "n_theta",
                        "repeat", "unknown"):  # fmt: skip
                value = getattr(args, key)
                if value is not None:
                    cmd += [f"--{key.replace('_', '-')}", str(value)]
            out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
            rows.append(json.loads(out.strip().splitlines()[-1]))
            maps[method] = np.load(save)
    print(f"{args.buildings.name}{' + ' + args.dem.name if args.dem else ''}: "
          f"{rows[0]['shape'][1]} x {rows[0]['shape'][0]} cells at {args.resolution:g} m, "
          f"{args.n_theta} waypoints, unknown {args.unknown}; load average "
          f"{os.getloadavg()[0]:.2f}; "
          f"medians of {args.repeat}")  # fmt: skip
    print(f"{'method':8} {'median s':>9} {'min s':>7} {'rays':>12} {'of pairs':>9} {'peak RSS':>9}")
    for r in rows:
        print(f"{r['method']:8} {r['median_s']:9.3f} {r['min_s']:7.3f} {r['rays']:12,} "
              f"{r['rays'] / r['pairs']:9.2%} {r['peak_rss_mb']:7.0f} MB")  # fmt: skip
    if len(maps) == 2:
        a, b = maps.values()
        same = bool(((a == b) | (np.isnan(a) & np.isnan(b))).all())
        print(f"maps identical cell for cell: {same}")


if __name__ == "__main__":
    main()
