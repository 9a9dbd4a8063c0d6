"""A generated dense, tall city: narrow streets, towers taller than the orbit.

The maps benchmark's city (``bench_dense_maps.py``, ``compare_gdal_viewshed.py
--dense-city``): 1,228 buildings on 1 km² (134 taller than the orbit), like the held-out
OpenStreetMap map of issue 27 (1,240 buildings, many taller than a 130 m
orbit). A street grid rotated by ``angle_deg`` (blocks 45-80 m, streets 8-14
m) cut into lots 10-24 m wide, two rows per block; each lot a building with
a setback of 0.5-1.5 m from its neighbours, one in five L-shaped (a corner
cut out: concave), one in twenty large ones with a courtyard. Heights
12-45 m; one building in eight is a tower of 140-240 m, taller than the
orbit, except within ``ring_m`` of the orbit's circle (radius
``orbit_radius_m`` around the centre), where nothing is taller than
``ring_cap_m``: a UAV never flies inside a tower.

Run it to write the city as GeoJSON (``--out dense_city.geojson``).
"""

from __future__ import annotations

import argparse

import geopandas as gpd
import numpy as np
import shapely

#: Default centre of the generated city (m, UTM 18N: Manhattan's zone).
ORIGIN = (585_000.0, 4_511_000.0)
CRS = "EPSG:32618"


def dense_city(
    side_m: float = 1000.0,
    *,
    seed: int = 0,
    angle_deg: float = 17.0,
    orbit_radius_m: float = 150.0,
    ring_m: float = 30.0,
    ring_cap_m: float = 100.0,
    origin: tuple[float, float] = ORIGIN,
    crs: str = CRS,
) -> gpd.GeoDataFrame:
    """Footprints and heights of a dense, tall generated city (see the module docstring).

    Parameters
    ----------
    side_m : float
        Side of the square the city fills, centred on ``origin`` (m).
    seed : int
        Seed of the street grid, the lots and the heights.
    angle_deg : float
        Rotation of the street grid (degrees, counter-clockwise).
    orbit_radius_m, ring_m, ring_cap_m : float
        Buildings within ``ring_m`` of the circle of radius ``orbit_radius_m``
        around ``origin`` are at most ``ring_cap_m`` tall (m).
    origin : (float, float)
        Centre (m, ``crs``).
    crs : str
        Projected CRS.

    Returns
    -------
    GeoDataFrame
        Polygons with ``height_m`` (m), in ``crs``.
    """
    rng = np.random.default_rng(seed)
    half = side_m / 2.0 * np.sqrt(2.0) + 100.0  # the rotated grid covers the square

    def cuts() -> np.ndarray:
        """Block intervals [start, end) along one axis, from -half to half."""
        edges, at = [], -half
        while at < half:
            block = rng.uniform(45.0, 80.0)
            edges.append((at, at + block))
            at += block + rng.uniform(8.0, 14.0)
        return np.array(edges)

    polys, heights = [], []
    for y0, y1 in cuts():
        for x0, x1 in cuts():
            ym = (y0 + y1) / 2.0
            for r0, r1 in ((y0, ym), (ym, y1)):  # two rows of lots back to back
                at = x0
                while x1 - at > 8.0:
                    w = min(rng.uniform(10.0, 24.0), x1 - at)
                    if x1 - at - w < 8.0:
                        w = x1 - at
                    gap = rng.uniform(0.5, 1.5) / 2.0
                    lot = shapely.box(at + gap, r0 + gap, at + w - gap, r1 - gap)
                    u = rng.uniform()
                    lx, ly = at + gap, r0 + gap
                    lw, ld = w - 2 * gap, r1 - r0 - 2 * gap
                    if u < 0.2:  # L-shape: a quarter-to-half corner cut away
                        cx, cy = rng.uniform(0.25, 0.5) * lw, rng.uniform(0.25, 0.5) * ld
                        cut = shapely.box(lx + lw - cx, ly + ld - cy, at + w, r1)
                        lot = lot.difference(cut)
                    elif u < 0.25 and min(lw, ld) > 20.0:  # courtyard
                        yard = shapely.box(
                            lx + 0.3 * lw, ly + 0.3 * ld, lx + 0.7 * lw, ly + 0.7 * ld
                        )
                        lot = lot.difference(yard)
                    polys.append(lot)
                    tower = rng.uniform() < 0.125
                    heights.append(rng.uniform(140.0, 240.0) if tower else rng.uniform(12.0, 45.0))
                    at += w
    geoms = shapely.affinity.rotate(shapely.GeometryCollection(polys), angle_deg, origin=(0, 0))
    geoms = np.asarray(shapely.get_parts(geoms))
    heights_a = np.asarray(heights)
    box = shapely.box(-side_m / 2, -side_m / 2, side_m / 2, side_m / 2)
    keep = shapely.within(geoms, box)
    geoms, heights_a = geoms[keep], heights_a[keep]
    ring = shapely.Point(0, 0).buffer(orbit_radius_m, quad_segs=64).exterior
    heights_a = np.where(shapely.distance(geoms, ring) < ring_m,
                         np.minimum(heights_a, ring_cap_m), heights_a)  # fmt: skip
    geoms = shapely.affinity.translate(shapely.GeometryCollection(list(geoms)), *origin)
    return gpd.GeoDataFrame(
        {"height_m": np.round(heights_a, 1)}, geometry=list(shapely.get_parts(geoms)), crs=crs
    )


def main() -> None:
    """Write the city to a GeoJSON file."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="dense_city.geojson")
    ap.add_argument("--side", type=float, default=1000.0, help="side of the city (m)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    city = dense_city(args.side, seed=args.seed)
    city.to_file(args.out)
    tall = int((city["height_m"] > 130.0).sum())
    print(f"{args.out}: {len(city):,} buildings, {tall} taller than 130 m")


if __name__ == "__main__":
    main()
