"""Benchmark: the 3-D occluders: a CityJSON LoD2 city, a large DSM, Beer–Lambert foliage.

Each case runs in its own subprocess (so its peak RSS is its own) and prints
one JSON line; the parent prints a table with the load average.

* ``cityjson``: a generated CityJSON 2.0 file of ``--buildings`` (10,000) LoD2
  buildings on a 30 m grid, half with gable roofs, half flat-roofed blocks,
  as ``Solid`` geometry with semantic surfaces. Times ``read_cityjson``
  (parse, transform, earcut triangulation, footprints) and
  ``World.from_files`` (the whole load, model ground and scene included);
  then ``World.blocked`` against raw ``scene.test_occlusions`` on the same
  100,000 ground-to-UAV segments (medians of interleaved repeats, as in
  ``bench_blocked.py``).
* ``dsm``: a ``--dsm-size`` (4,000) square DSM GeoTIFF at 1 m, a rasterised
  synthetic city on flat ground, loaded by ``World.from_files(dsm=...)``
  (the default 4 GiB budget refuses it: the message is printed; the case
  passes a larger budget); the same blocked ratio.
* ``foliage``: a 2,000-building city with 3,000 trees and 20 wood polygons,
  opaque against ``foliage=0.5`` on the same 100,000 segments:
  ``blocked`` (opaque) against ``blocked`` + ``transmittance`` (K); and, on
  the crowns alone, the analytic spheroid chords (Embree broad phase on the
  crowns' boxes, then the quadratic) against ``list_intersections`` on a
  scene of their icosphere meshes.

Run: ``.venv/bin/python benchmarks/bench_occluders.py [--cases cityjson dsm foliage]``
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

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_scene_build import CRS, ORIGIN, SPACING_M, synthetic_city  # noqa: E402


def _rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _segments(bounds, n: int, ground: float = 0.0, seed: int = 1):
    rng = np.random.default_rng(seed)
    xmin, ymin, xmax, ymax = bounds
    a = np.column_stack(
        [rng.uniform(xmin, xmax, n), rng.uniform(ymin, ymax, n), np.full(n, ground + 1.5)]
    )
    r, th = rng.uniform(50, 300, n), rng.uniform(0, 2 * np.pi, n)
    b = a + np.column_stack([r * np.cos(th), r * np.sin(th), rng.uniform(80, 150, n)])
    return a, b


def _interleaved(calls: dict, repeat: int) -> dict:
    """Median wall time (s) of each call, run alternately ``repeat`` times."""
    times = {name: [] for name in calls}
    names = list(calls)
    for k in range(repeat):
        for name in names if k % 2 == 0 else names[::-1]:
            t0 = time.perf_counter()
            calls[name]()
            times[name].append(time.perf_counter() - t0)
    return {name: float(np.median(t)) for name, t in times.items()}


def _blocked_ratio(world, a, b, repeat: int) -> dict:
    import open3d as o3d

    rays = o3d.core.Tensor(np.hstack([a - world.origin, b - a]).astype(np.float32))
    med = _interleaved(
        {
            "raw": lambda: world.scene.test_occlusions(rays, tnear=0.0, tfar=1.0).numpy(),
            "world": lambda: world.blocked(a, b),
        },
        repeat,
    )
    return {
        "raw_ms": med["raw"] * 1e3,
        "blocked_ms": med["world"] * 1e3,
        "ratio": med["world"] / med["raw"],
        "blocked_fraction": float(world.blocked(a, b).mean()),
    }


# ----------------------------------------------------------------------------- CityJSON


def lod2_city(n: int, seed: int = 0) -> dict:
    """A CityJSON 2.0 document of ``n`` LoD2 Solids (gable houses and flat blocks)."""
    rng = np.random.default_rng(seed)
    side = int(np.ceil(np.sqrt(n)))
    i, j = np.divmod(np.arange(n), side)
    x0 = SPACING_M * j + rng.uniform(0, 5, n)
    y0 = SPACING_M * i + rng.uniform(0, 5, n)
    w, d = rng.uniform(8, 18, n), rng.uniform(8, 20, n)
    eave = rng.uniform(5, 30, n)
    ridge = eave + rng.uniform(2, 6, n)
    vertices: list[list[int]] = []
    objects = {}
    for k in range(n):
        a, b, c, e = x0[k], y0[k], x0[k] + w[k], y0[k] + d[k]
        base = len(vertices)
        if k % 2 == 0:  # gable, ridge along y
            m = (a + c) / 2
            h, r = eave[k], ridge[k]
            pts = [(a, b, 0), (c, b, 0), (c, e, 0), (a, e, 0), (a, b, h), (c, b, h),
                   (c, e, h), (a, e, h), (m, b, r), (m, e, r)]  # fmt: skip
            faces = [[0, 3, 2, 1], [0, 1, 5, 8, 4], [2, 3, 7, 9, 6], [1, 2, 6, 5], [3, 0, 4, 7],
                     [5, 6, 9, 8], [7, 4, 8, 9]]  # fmt: skip
            kinds = [1, 2, 2, 2, 2, 0, 0]
        else:  # flat block
            pts = [(a, b, 0), (c, b, 0), (c, e, 0), (a, e, 0), (a, b, eave[k]), (c, b, eave[k]),
                   (c, e, eave[k]), (a, e, eave[k])]  # fmt: skip
            faces = [[0, 3, 2, 1], [4, 5, 6, 7], [0, 1, 5, 4], [1, 2, 6, 5], [2, 3, 7, 6],
                     [3, 0, 4, 7]]  # fmt: skip
            kinds = [1, 0, 2, 2, 2, 2]
        vertices += [[round(p[0] * 1000), round(p[1] * 1000), round(p[2] * 1000)] for p in pts]
        objects[f"b{k}"] = {
            "type": "Building",
            "geometry": [
                {
                    "type": "Solid",
                    "lod": "2.2",
                    "boundaries": [[[[base + v for v in f]] for f in faces]],
                    "semantics": {
                        "surfaces": [
                            {"type": "RoofSurface"},
                            {"type": "GroundSurface"},
                            {"type": "WallSurface"},
                        ],
                        "values": [kinds],
                    },
                }
            ],
        }
    return {
        "type": "CityJSON",
        "version": "2.0",
        "metadata": {"referenceSystem": "https://www.opengis.net/def/crs/EPSG/0/32633"},
        "transform": {"scale": [0.001] * 3, "translate": [*ORIGIN.tolist(), 0.0]},
        "CityObjects": objects,
        "vertices": vertices,
    }


def case_cityjson(args) -> dict:
    from geotrack.io.cityjson import read_cityjson
    from geotrack.world import World

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "city.city.json"
        path.write_text(json.dumps(lod2_city(args.buildings)))
        size_mb = path.stat().st_size / 1e6
        t0 = time.perf_counter()
        model = read_cityjson(path)
        read_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        world = World.from_files(path)
        load_s = time.perf_counter() - t0
    parts = {k: len(t) for k, (_, t) in world.mesh_parts().items()}
    a, b = _segments(world.layers["cityjson"].bounds, args.rays)
    return {
        "case": f"CityJSON LoD2, {args.buildings:,} buildings ({size_mb:.0f} MB)",
        "triangles": world.n_triangles,
        "parts": parts,
        "read_cityjson_s": read_s,
        "model_triangles": len(model.triangles),
        "from_files_s": load_s,
        "build_s": world.build_time_s,
        "peak_rss_mb": _rss_mb(),
        **_blocked_ratio(world, a, b, args.repeat),
    }


# ----------------------------------------------------------------------------- DSM


def case_dsm(args) -> dict:
    import rasterio
    import rasterio.features
    from rasterio.transform import from_origin

    from geotrack.errors import InputError
    from geotrack.world import World

    n = args.dsm_size
    side = int(n / SPACING_M)
    city = synthetic_city(side * side)
    transform = from_origin(ORIGIN[0] - 10.0, ORIGIN[1] - 10.0 + n, 1.0, 1.0)
    z = rasterio.features.rasterize(
        zip(city.geometry, city["height_m"], strict=True),
        out_shape=(n, n),
        transform=transform,
        fill=0.0,
        dtype="float32",
    )
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "dsm.tif"
        with rasterio.open(
            path, "w", driver="GTiff", width=n, height=n, count=1, dtype="float32", crs=CRS,
            transform=transform, nodata=-9999.0, tiled=True, compress="deflate",
        ) as dst:  # fmt: skip
            dst.write(z, 1)
        del z
        try:
            World.from_files(dsm=path)
            refused = ""
        except InputError as exc:
            refused = str(exc).split(": ", 1)[1]
        t0 = time.perf_counter()
        world = World.from_files(dsm=path, memory_budget=args.dsm_budget_gib * 2**30)
        load_s = time.perf_counter() - t0
    a, b = _segments(world.bounds, args.rays)
    return {
        "case": f"DSM {n:,} x {n:,} cells at 1 m ({len(city):,} buildings rasterised)",
        "default_budget": refused or "accepted",
        "triangles": world.n_triangles,
        "from_files_s": load_s,
        "build_s": world.build_time_s,
        "peak_rss_mb": _rss_mb(),
        **_blocked_ratio(world, a, b, args.repeat),
    }


# ----------------------------------------------------------------------------- foliage


def case_foliage(args) -> dict:
    import geopandas as gpd
    import open3d as o3d
    import shapely

    from geotrack.world import World
    from geotrack.world.canopy import crown_boxes, crown_chords, scene_chords

    city = synthetic_city(2_000)
    rng = np.random.default_rng(3)
    xmin, ymin, xmax, ymax = city.total_bounds
    free = ~shapely.intersects(
        shapely.points(rng.uniform(xmin, xmax, 8000), rng.uniform(ymin, ymax, 8000)),
        shapely.union_all(city.geometry.values),
    )
    pts = shapely.points(rng.uniform(xmin, xmax, 8000), rng.uniform(ymin, ymax, 8000))[free][:3000]
    with tempfile.TemporaryDirectory() as tmp:
        trees = Path(tmp) / "trees.geojson"
        gpd.GeoDataFrame(
            {
                "height": rng.uniform(6, 20, len(pts)),
                "diameter_crown": rng.uniform(3, 10, len(pts)),
            },
            geometry=pts,
            crs=CRS,
        ).to_file(trees)
        woods = Path(tmp) / "woods.geojson"
        c = np.column_stack([rng.uniform(xmin, xmax, 20), rng.uniform(ymin, ymax, 20)])
        gpd.GeoDataFrame(
            {"natural": ["wood"] * 20},
            geometry=shapely.buffer(shapely.points(c), 40.0),
            crs=CRS,
        ).to_file(woods)
        buildings = Path(tmp) / "city.gpkg"
        city.rename(columns={"height_m": "height"}).to_file(buildings)
        opaque = World.from_files(buildings, vegetation=[trees, woods])
        foliage = World.from_files(buildings, vegetation=[trees, woods], foliage=0.5)
    a, b = _segments(opaque.bounds, args.rays)
    med = _interleaved(
        {
            "opaque": lambda: opaque.blocked(a, b),
            "k": lambda: (foliage.blocked(a, b), foliage.transmittance(a, b)),
        },
        args.repeat,
    )
    canopy = foliage.canopy
    boxes = crown_boxes(canopy, foliage.origin)
    v, t = canopy.crown_mesh()
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(
        o3d.core.Tensor((v - foliage.origin).astype(np.float32)),
        o3d.core.Tensor(t.astype(np.uint32)),
    )
    crowns = _interleaved(
        {
            "analytic": lambda: crown_chords(canopy, a, b, boxes),
            "scene": lambda: scene_chords(scene, foliage.origin, a, b),
        },
        max(args.repeat // 5, 3),
    )
    length = foliage.canopy_length(a, b)
    return {
        "case": f"foliage: 2,000 buildings, {len(canopy.centre):,} crowns, 20 woods",
        "opaque_triangles": opaque.n_triangles,
        "opaque_blocked_ms": med["opaque"] * 1e3,
        "k_blocked_and_transmittance_ms": med["k"] * 1e3,
        "k_over_opaque": med["k"] / med["opaque"],
        "crowns_analytic_ms": crowns["analytic"] * 1e3,
        "crowns_scene_ms": crowns["scene"] * 1e3,
        "crown_mesh_triangles": len(t),
        "segments_through_canopy": float((length > 0).mean()),
        "peak_rss_mb": _rss_mb(),
    }


CASES = {"cityjson": case_cityjson, "dsm": case_dsm, "foliage": case_foliage}


def main() -> None:
    """Run each case in a subprocess; print its figures and the load average."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", nargs="+", default=list(CASES), choices=list(CASES))
    parser.add_argument("--buildings", type=int, default=10_000)
    parser.add_argument("--dsm-size", type=int, default=4_000)
    parser.add_argument("--dsm-budget-gib", type=float, default=12.0)
    parser.add_argument("--rays", type=int, default=100_000)
    parser.add_argument("--repeat", type=int, default=31)
    parser.add_argument("--child", choices=list(CASES), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        print(json.dumps(CASES[args.child](args)))
        return
    forwarded = [
        f"--buildings={args.buildings}", f"--dsm-size={args.dsm_size}",
        f"--dsm-budget-gib={args.dsm_budget_gib}", f"--rays={args.rays}",
        f"--repeat={args.repeat}",
    ]  # fmt: skip
    for case in args.cases:
        before = os.getloadavg()[0]
        out = subprocess.run(
            [sys.executable, __file__, "--child", case, *forwarded],
            check=True,
            capture_output=True,
            text=True,
        ).stdout
        result = json.loads(out.strip().splitlines()[-1])
        result["load_average"] = f"{before:.1f} before, {os.getloadavg()[0]:.1f} after"
        print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
