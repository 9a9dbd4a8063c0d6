"""Benchmark: exact visibility maps on a dense, tall city against GDAL's in-process viewshed.

The city is :func:`dense_city.dense_city` (1,228 buildings on 1 km², 134 of
them taller than the orbit, streets 8-14 m wide) or ``--buildings``. The map:
``--around`` m around the centre at ``--resolution`` (default 1 km² at 1 m,
1000 x 1000 cells), the orbit ``--radius`` m at ``--agl`` m, targets 1.5 m
up, the space beyond the data open (GDAL knows no coverage).

Cases: every combination of ``--n-theta`` (72 and 180 waypoints), ``--uavs``
(1 and 2, the second half an orbit ahead), ``--ranges`` (none, and a sensor
range of 400 m) and ``--threads`` (the shadow map on one worker thread and
on two). For each (waypoints, UAVs, range) one run of ``--repeat`` rounds,
each round one in-process GDAL loop (Debian's python3-gdal in its own
process: ``gdal.ViewshedGenerate`` on a MEM dataset for every UAV position,
timed inside that process, with its maximum distance at the sensor's range
when there is one: horizontal, so a superset of the cells in range) followed
by one shadow map per thread count. Each case's figure is the ratio of the
medians, geotrack / GDAL, measured in that one run. Each map is checked cell
for cell against the ray map (``--method rays``: one Embree ray per cell and
UAV position) of the same case, cast once (``--no-check`` skips it).

geotrack's times are :func:`geotrack.maps.visibility.visibility_map` (all of
its per-map work: ground heights, footprint cells, the shadows, the rays);
the per-World work (grown and shrunk prisms, kept with the World) and the
kernels' compilation are done by an untimed warm-up map, as GDAL's DSM is
built beforehand and not counted. The thread count is that of the shadow
map's worker threads; Embree's own threads (the few rays) are left at their
default.

Run from the repository root (needs ``apt-get install python3-gdal``)::

    .venv/bin/python benchmarks/bench_dense_maps.py                  # all 16 cases, 5 rounds
    .venv/bin/python benchmarks/bench_dense_maps.py --n-theta 72 --uavs 1 --ranges 0 --repeat 3
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from itertools import product
from pathlib import Path

import numpy as np
import rasterio

sys.path.insert(0, str(Path(__file__).resolve().parent))
from compare_gdal_viewshed import GDAL_INPROCESS, SYSTEM_PYTHON, dsm_of, write_dsm  # noqa: E402
from dense_city import dense_city  # noqa: E402

from geotrack.maps._shadows import grid as shadow_grid  # noqa: E402
from geotrack.maps.raster import MapGrid, SeenOptions  # noqa: E402
from geotrack.maps.steps import MapSteps  # noqa: E402
from geotrack.maps.visibility import visibility_map  # noqa: E402
from geotrack.orbit import Orbit  # noqa: E402
from geotrack.sensor import Sensor  # noqa: E402
from geotrack.world import World  # noqa: E402


def gdal_seconds(dsm_path: Path, obs_path: Path, max_range: float) -> float:
    """One in-process GDAL loop over the observers (its own timing, s)."""
    run = subprocess.run(
        [SYSTEM_PYTHON, "-c", GDAL_INPROCESS, str(dsm_path), str(obs_path),
         str(obs_path.with_suffix(".stack.npy")), "1", str(max_range)],
        capture_output=True, text=True,
    )  # fmt: skip
    if run.returncode:
        raise SystemExit(f"in-process GDAL failed: {run.stderr.strip()[-400:]}")
    return float(run.stdout.split()[0])


def main() -> None:
    """Run every case and print one line per case, then the table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--buildings", type=Path, help="a buildings file instead of dense_city()")
    ap.add_argument("--around", type=float, default=500.0, help="half-side of the map (m)")
    ap.add_argument("--resolution", type=float, default=1.0)
    ap.add_argument("--radius", type=float, default=150.0)
    ap.add_argument("--agl", type=float, default=130.0, help="orbit height above the centre (m)")
    ap.add_argument("--n-theta", default="72,180", help="waypoints per UAV, comma-separated")
    ap.add_argument("--uavs", default="1,2", help="UAV counts, comma-separated")
    ap.add_argument("--ranges", default="0,400", help="sensor ranges (m, 0: none)")
    ap.add_argument("--threads", default="1,2", help="shadow-map worker threads")
    ap.add_argument("--repeat", type=int, default=5, help="interleaved rounds per case")
    ap.add_argument("--no-check", action="store_true", help="skip the ray maps")
    args = ap.parse_args()
    if not Path(SYSTEM_PYTHON).exists():
        raise SystemExit(f"{SYSTEM_PYTHON} with python3-gdal needed: apt-get install python3-gdal")

    if args.buildings:
        world = World.from_files(args.buildings)
    else:
        world = World.from_geodataframe(dense_city(), None)
    xmin, ymin, xmax, ymax = world.bounds
    cx, cy = (xmin + xmax) / 2.0, (ymin + ymax) / 2.0
    altitude = float(world.ground_z(cx, cy)) + args.agl
    h = args.around
    area = (cx - h, cy - h, cx + h, cy + h)
    dsm, _, transform = dsm_of(world, area, args.resolution)
    thread_counts = [int(t) for t in args.threads.split(",")]
    n_thetas = [int(n) for n in args.n_theta.split(",")]
    uav_counts = [int(n) for n in args.uavs.split(",")]
    ranges = [float(r) for r in args.ranges.split(",")]
    n_tall = int((world.buildings["top_m"] > altitude).sum())
    print(f"{args.buildings.name if args.buildings else 'dense_city()'}: {len(world.buildings):,} "
          f"buildings ({n_tall} taller than the orbit); map {dsm.shape[1]} x {dsm.shape[0]} cells "
          f"at {args.resolution:g} m; orbit r {args.radius:g} m at {altitude:.1f} m; "
          f"{args.repeat} interleaved rounds per case")  # fmt: skip
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        dsm_path = Path(tmp) / "dsm.tif"
        write_dsm(dsm_path, dsm, world.crs.to_wkt(), transform)
        for n_theta, n_uavs, max_range in product(n_thetas, uav_counts, ranges):
            phases = np.arange(n_uavs) * 2 * np.pi / n_uavs
            orbit = Orbit(np.array([cx, cy]), args.radius, altitude, phases)
            seen = SeenOptions(1.5, Sensor(max_range_m=max_range or None), "open")
            steps = MapSteps.of_waypoints(orbit.waypoints(n_theta), seen)
            grid = MapGrid(area, args.resolution)
            warm = MapSteps.of_waypoints(orbit.waypoints(2), seen)
            visibility_map(world, warm, grid)  # warm-up: kernels, prisms
            wp = orbit.waypoints(n_theta)
            wp = wp.reshape(-1, 3)
            r, c = rasterio.transform.rowcol(transform, wp[:, 0], wp[:, 1])
            obs = np.column_stack([wp[:, 0], wp[:, 1], wp[:, 2] - dsm[r, c], np.full(len(wp), 1.5)])
            obs_path = Path(tmp) / "obs.npy"
            np.save(obs_path, obs)
            times: dict[str, list[float]] = {"gdal": []} | {f"t{t}": [] for t in thread_counts}
            maps, info = {}, {}
            load = [os.getloadavg()[0]]
            for _ in range(args.repeat):
                times["gdal"].append(gdal_seconds(dsm_path, obs_path, max_range))
                for t in thread_counts:
                    shadow_grid.THREADS = t
                    t0 = time.perf_counter()
                    maps[t], _ = visibility_map(world, steps, grid, info=info)
                    times[f"t{t}"].append(time.perf_counter() - t0)
            load.append(os.getloadavg()[0])
            identical = None
            if not args.no_check:
                rays, _ = visibility_map(world, steps, grid, method="rays")
                identical = all(
                    bool(((m == rays) | (np.isnan(m) & np.isnan(rays))).all())
                    for m in maps.values()
                )  # fmt: skip
            gdal = float(np.median(times["gdal"]))
            for t in thread_counts:
                ours = float(np.median(times[f"t{t}"]))
                row = (n_theta, n_uavs, max_range, t, ours, gdal, ours / gdal, info["rays"],
                       info["pairs"], identical, load)  # fmt: skip
                rows.append(row)
                print(f"{n_theta:4d} wp x {n_uavs} UAV, range {max_range or 'none':>5}, {t} thread"
                      f"{'s' if t > 1 else ' '}: geotrack {ours:.3f} s, GDAL {gdal:.3f} s, ratio "
                      f"{ours / gdal:.2f}; rays {info['rays']:,} of {info['pairs']:,} pairs "
                      f"({info['rays'] / info['pairs']:.2%}); identical to rays: {identical}; "
                      f"load {load[0]:.2f} -> {load[1]:.2f}", flush=True)  # fmt: skip
    print()
    print("| waypoints | UAVs | range | threads | geotrack s | GDAL s | ratio | rays | identical "
          "| load |")  # fmt: skip
    print("| ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | --- | --- |")
    for n_theta, n_uavs, max_range, t, ours, gdal, ratio, n_rays, pairs, same, load in rows:
        print(f"| {n_theta} | {n_uavs} | {f'{max_range:g} m' if max_range else 'none'} | {t} | "
              f"{ours:.3f} | {gdal:.3f} | **{ratio:.2f}** | {n_rays:,} ({n_rays / pairs:.2%}) | "
              f"{'yes' if same else 'no' if same is not None else '-'} | "
              f"{load[0]:.1f}-{load[1]:.1f} |")  # fmt: skip


if __name__ == "__main__":
    main()
