"""Benchmark: a 1 km² ``bbox`` read of a 100,000-building GeoPackage vs a full read.

Generates a synthetic city (rotated rectangles on a jittered grid, heights as
strings) once into a temporary directory as a GeoPackage in lon/lat, which
pyogrio writes with its R-tree spatial index, then times
``geotrack.io.vector.read_buildings`` with a lon/lat ``bbox`` around the centre of
the city against a full read and against a raw ``pyogrio`` bbox read of the
same window, in the same process (best of ``--repeat``).

Run: ``.venv/bin/python benchmarks/bench_bbox_read.py [--n 100000] [--window-km 1]``
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import geopandas as gpd
import numpy as np
import pyogrio
import shapely
from pyproj import Transformer

from geotrack.io.report import LoadReport
from geotrack.io.vector import read_buildings

CRS = "EPSG:32633"
ORIGIN = np.array([400_000.0, 5_800_000.0])  # Berlin area, UTM 33N (m)
SPACING_M = 25.0


def make_city(n: int, path: Path, seed: int = 0) -> float:
    """Write ``n`` buildings to ``path`` (GeoPackage, EPSG:4326); return the city side (m)."""
    rng = np.random.default_rng(seed)
    side = int(np.ceil(np.sqrt(n)))
    i, j = np.divmod(np.arange(n), side)
    centre = ORIGIN + SPACING_M * np.column_stack([j, i]) + rng.uniform(-3, 3, (n, 2))
    w, d = rng.uniform(6, 15, n), rng.uniform(6, 15, n)
    angle = rng.uniform(0, np.pi / 2, n)
    local = np.array([[-0.5, -0.5], [0.5, -0.5], [0.5, 0.5], [-0.5, 0.5]])
    # corners (n, 4, 2): scale, rotate, translate, all vectorised
    xy = local[None] * np.stack([w, d], axis=1)[:, None, :]
    c, s = np.cos(angle)[:, None], np.sin(angle)[:, None]
    rot = np.stack([c * xy[..., 0] - s * xy[..., 1], s * xy[..., 0] + c * xy[..., 1]], axis=-1)
    polys = shapely.polygons(rot + centre[:, None, :])
    heights = np.char.add(np.round(rng.uniform(5, 60, n), 1).astype(str), " m")
    gdf = gpd.GeoDataFrame({"height": heights, "ref": np.arange(n)}, geometry=polys, crs=CRS)
    gdf.to_crs("EPSG:4326").to_file(path, driver="GPKG")
    return side * SPACING_M


def window_lonlat(side_m: float, window_m: float) -> tuple[float, float, float, float]:
    """A lon/lat box covering a ``window_m`` x ``window_m`` square at the city centre."""
    cx, cy = ORIGIN + side_m / 2.0
    h = window_m / 2.0
    to_ll = Transformer.from_crs(CRS, "EPSG:4326", always_xy=True)
    lon, lat = to_ll.transform([cx - h, cx + h, cx + h, cx - h], [cy - h, cy - h, cy + h, cy + h])
    return min(lon), min(lat), max(lon), max(lat)


def best_time(fn, repeat: int) -> tuple[float, object]:
    best, out = np.inf, None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=100_000, help="number of buildings")
    parser.add_argument("--window-km", type=float, default=1.0, help="side of the bbox (km)")
    parser.add_argument("--repeat", type=int, default=3, help="timed runs (best is kept)")
    args = parser.parse_args()

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "city.gpkg"
        t0 = time.perf_counter()
        side = make_city(args.n, path)
        print(
            f"generated {args.n} buildings ({side / 1000:.1f} km square) "
            f"-> {path.stat().st_size / 1e6:.1f} MB GeoPackage in {time.perf_counter() - t0:.1f} s"
        )
        box = window_lonlat(side, args.window_km * 1000.0)

        t_raw, raw = best_time(  # the file is in lon/lat too: the same box
            lambda: pyogrio.read_dataframe(path, bbox=box, use_arrow=True), args.repeat
        )
        t_full, full = best_time(lambda: read_buildings(path, crs=CRS), args.repeat)
        report = LoadReport()
        t_box, part = best_time(
            lambda: read_buildings(path, crs=CRS, bbox=box, report=LoadReport()), args.repeat
        )
        read_buildings(path, crs=CRS, bbox=box, report=report)
        print(f"full read : {len(full):7d} buildings  {t_full:7.3f} s")
        print(
            f"bbox read : {len(part):7d} buildings  {t_box:7.3f} s  "
            f"({args.window_km:g} km x {args.window_km:g} km window, target <= 2 s)"
        )
        print(f"raw pyogrio bbox read (baseline): {len(raw):7d} features  {t_raw:7.3f} s")
        print(f"ratio bbox / full = {t_box / t_full:.3f}  (features {len(part) / len(full):.3f})")
        print(f"ratio bbox / raw pyogrio bbox read = {t_box / t_raw:.2f}")
        print(report)


if __name__ == "__main__":
    main()
