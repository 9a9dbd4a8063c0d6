"""Generate the geotrack demo city: ``demo_city.geojson`` and ``demo_dem.tif``.

A synthetic town of a few hundred buildings on a street grid, placed on an
empty stretch of the Black Rock Desert, Nevada (no real buildings there), on
synthetic terrain with a hill. Its centre is a dense downtown: an open square
(where the demo's target stands) walled in on the west, north and east by
high-rise blocks of 70-85 m split by narrow alleys (street canyons), with a
park opening it to the south — so an orbit circling the square loses sight
of it behind the towers for much of the circle, and an orbit moved south
keeps it. Everything is drawn from one seeded NumPy generator and written
with fixed formatting, so re-running the script reproduces the files (the
GeoJSON byte for byte; the GeoTIFF identical in content: values, grid, CRS,
nodata).

Usage::

    python data/make_demo_city.py [--out DIR]

Buildings (``demo_city.geojson``, EPSG:4326, OpenStreetMap-like properties):
row houses and L-shaped corner houses around the blocks, courtyard blocks
(polygons with one or two holes), a few towers; heights given as ``height``
strings (``"12"``, ``"12.5 m"``, ``"12.5m"``, ``"40 ft"``, ``"12;15"``),
``building:levels`` (some with ``roof:levels``), or neither (the loader's
default height then applies). The central block is an open square; the
blocks west, north-west, north, north-east and east of it are downtown
blocks, the block south of it a park.

Terrain (``demo_dem.tif``): float32, deflate-compressed, nodata set, in
WGS 84 / UTM zone 11N (EPSG:32611), 5 m cells, extending 400 m beyond the
buildings on every side; gentle undulations and a 30 m hill south-west of
downtown.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from pyproj import Transformer
from rasterio.transform import Affine

from geotrack.io.geotiff import write_geotiff
from geotrack.outputs.atomic import atomic_path, write_text

SEED = 20261215
CRS_UTM = "EPSG:32611"
#: UTM coordinates (m) of the town centre: lon -119.0500, lat 40.8500 (approximately).
CENTRE_E, CENTRE_N = 327_200.0, 4_524_130.0
BLOCK_W, BLOCK_H = 90.0, 70.0  # block size (m), east-west and north-south
STREET_W = 16.0  # street width (m)
N_BLOCKS_X, N_BLOCKS_Y = 7, 7
DEM_RES = 5.0  # m
DEM_MARGIN = 400.0  # m of terrain beyond the buildings on every side
NODATA = -9999.0
BASE_ELEVATION = 1195.0  # m AMSL, roughly the playa's elevation
HILL_M = 30.0  # height of the hill south-west of downtown (m)
STOREY_M = 3.0
FT = 0.3048  # m per international foot
COORD_DECIMALS = 7  # ~1 cm in lon/lat
BUILDING_KINDS = ("yes", "residential", "apartments", "commercial", "retail", "office")


def _rect(x0: float, y0: float, x1: float, y1: float) -> np.ndarray:
    """Counter-clockwise ring (5, 2) of an axis-aligned rectangle (m)."""
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1], [x0, y0]])


def _l_shape(x0: float, y0: float, x1: float, y1: float, cx: float, cy: float) -> np.ndarray:
    """Counter-clockwise ring (7, 2) of the L made by removing the corner box above
    ``(cx, cy)`` and to its right from the rectangle ``x0..x1 × y0..y1`` (m)."""
    return np.array([[x0, y0], [x1, y0], [x1, cy], [cx, cy], [cx, y1], [x0, y1], [x0, y0]])


def _row_block(rng: np.random.Generator, x0: float, y0: float, x1: float, y1: float) -> list:
    """Lots around the perimeter of one block: row houses, L-shaped corners, gaps.

    Returns a list of ``(rings, height_m)`` with rings in local metres, first
    ring the shell. The north and south rows span the block; the east and west
    rows fill the sides between them, so no two buildings overlap.
    """
    out = []
    gap = 1.5
    depth_ns = rng.uniform(10.0, 18.0, size=2)
    depth_ew = rng.uniform(10.0, 16.0, size=2)
    for side, depth in zip(("south", "north"), depth_ns, strict=True):
        edges = [x0]
        while edges[-1] < x1 - 14.0:
            edges.append(min(edges[-1] + rng.uniform(12.0, 24.0), x1))
        edges[-1] = x1
        for i, (a, b) in enumerate(zip(edges[:-1], edges[1:], strict=True)):
            if rng.random() < 0.12:  # empty lot
                continue
            ya, yb = (y0, y0 + depth) if side == "south" else (y1 - depth, y1)
            a_, b_ = a + (gap / 2 if i else 0.0), b - (gap / 2 if i < len(edges) - 2 else 0.0)
            ring = _rect(a_, ya, b_, yb)
            if i == 0 and rng.random() < 0.5:  # L-shaped corner house on the west side
                wing = rng.uniform(8.0, 12.0)
                cx = a_ + min(0.8 * depth_ew[0], 0.7 * (b_ - a_))
                if side == "south":
                    ring = _l_shape(a_, ya, b_, yb + wing, cx, yb)
                else:
                    ring = np.array(
                        [[a_, ya - wing], [cx, ya - wing], [cx, ya], [b_, ya], [b_, yb],
                         [a_, yb], [a_, ya - wing]]
                    )  # fmt: skip
            out.append(([ring], STOREY_M * rng.integers(3, 10) + rng.uniform(0.0, 1.5)))
    # East and west rows between the north and south rows (and any L wings).
    y_lo = y0 + depth_ns[0] + 12.0 + gap
    y_hi = y1 - depth_ns[1] - 12.0 - gap
    for side, depth in zip(("west", "east"), depth_ew, strict=True):
        xa, xb = (x0, x0 + depth) if side == "west" else (x1 - depth, x1)
        edges = [y_lo]
        while edges[-1] < y_hi - 10.0:
            edges.append(min(edges[-1] + rng.uniform(10.0, 18.0), y_hi))
        edges[-1] = y_hi
        for a, b in zip(edges[:-1], edges[1:], strict=True):
            if b - a > 6.0 and rng.random() > 0.15:
                ring = _rect(xa, a + gap / 2, xb, b - gap / 2)
                out.append(([ring], STOREY_M * rng.integers(2, 8) + rng.uniform(0.0, 1.5)))
    return out


def _courtyard_block(rng: np.random.Generator, x0: float, y0: float, x1: float, y1: float) -> list:
    """One perimeter block with one or two open courtyards (holes), as ``(rings, height_m)``."""
    inset = 2.0
    depth = rng.uniform(12.0, 16.0)
    ox0, oy0, ox1, oy1 = x0 + inset, y0 + inset, x1 - inset, y1 - inset
    ix0, iy0, ix1, iy1 = ox0 + depth, oy0 + depth, ox1 - depth, oy1 - depth
    if rng.random() < 0.5:
        holes = [_rect(ix0, iy0, ix1, iy1)[::-1]]
    else:  # a middle wing splits the courtyard in two
        xm, wing = (ix0 + ix1) / 2.0, rng.uniform(8.0, 12.0)
        holes = [
            _rect(ix0, iy0, xm - wing / 2, iy1)[::-1],
            _rect(xm + wing / 2, iy0, ix1, iy1)[::-1],
        ]
    return [([_rect(ox0, oy0, ox1, oy1), *holes], STOREY_M * rng.integers(5, 8) + 1.0)]


def _tower_block(rng: np.random.Generator, x0: float, y0: float, x1: float, y1: float) -> list:
    """One or two towers (45-70 m) on a block, as ``(rings, height_m)``."""
    out = []
    n = int(rng.integers(1, 3))
    width = (x1 - x0) / n
    for k in range(n):
        side = rng.uniform(18.0, min(28.0, width - 8.0))
        cx = x0 + width * (k + 0.5) + rng.uniform(-3.0, 3.0)
        cy = (y0 + y1) / 2.0 + rng.uniform(-8.0, 8.0)
        ring = _rect(cx - side / 2, cy - side * 0.4, cx + side / 2, cy + side * 0.4)
        out.append(([ring], float(rng.uniform(45.0, 70.0))))
    return out


def _downtown_block(rng: np.random.Generator, x0: float, y0: float, x1: float, y1: float) -> list:
    """High-rise slabs (70-85 m) filling a block, split by narrow alleys, as ``(rings, height_m)``.

    One north-south alley (7-9 m) and one east-west alley (6-8 m) cut the block
    into four towers: with the streets around it, street canyons whose walls
    are five to ten times as high as the canyon is wide.
    """
    ax = rng.uniform(0.4, 0.6) * (x1 - x0) + x0
    ay = rng.uniform(0.4, 0.6) * (y1 - y0) + y0
    half_x, half_y = rng.uniform(3.5, 4.5) / 2, rng.uniform(3.0, 4.0) / 2
    cells = [
        (x0, y0, ax - half_x, ay - half_y),
        (ax + half_x, y0, x1, ay - half_y),
        (x0, ay + half_y, ax - half_x, y1),
        (ax + half_x, ay + half_y, x1, y1),
    ]
    return [([_rect(*cell)], float(rng.uniform(70.0, 85.0))) for cell in cells]


def _height_tags(rng: np.random.Generator, height_m: float) -> dict:
    """OpenStreetMap-like height properties for a building of ``height_m`` metres."""
    u = rng.random()
    if u < 0.30:
        return {"height": f"{height_m:.0f}"}
    if u < 0.40:
        return {"height": f"{height_m:.1f} m"}
    if u < 0.45:
        return {"height": f"{height_m:.1f}m"}
    if u < 0.53:
        return {"height": f"{height_m / FT:.0f} ft"}
    if u < 0.58:
        lower = max(3.0, height_m - float(rng.integers(2, 6)))
        return {"height": f"{lower:.0f};{height_m:.0f}"}
    if u < 0.88:
        levels = max(1, round(height_m / STOREY_M))
        tags = {"building:levels": str(levels)}
        if rng.random() < 0.2:
            tags["roof:levels"] = "1"
        return tags
    return {}  # neither: the loader's default height applies


def buildings(rng: np.random.Generator) -> list[dict]:
    """The town's buildings: ``{"rings": [...], "height_m": float}`` in local metres.

    Local metres are relative to ``(CENTRE_E, CENTRE_N)``. The central block
    is left empty (an open square), so a target can stand at the map centre;
    downtown blocks wall it in on three sides and a park opens it to the south.
    """
    pitch_x, pitch_y = BLOCK_W + STREET_W, BLOCK_H + STREET_W
    kinds = np.array(["row"] * (N_BLOCKS_X * N_BLOCKS_Y), dtype=object)
    cj, ci = N_BLOCKS_Y // 2, N_BLOCKS_X // 2
    centre = cj * N_BLOCKS_X + ci
    downtown = [(cj, ci - 1), (cj + 1, ci - 1), (cj + 1, ci), (cj + 1, ci + 1), (cj, ci + 1)]
    fixed = [centre, (cj - 1) * N_BLOCKS_X + ci, *(j * N_BLOCKS_X + i for j, i in downtown)]
    others = np.setdiff1d(np.arange(kinds.size), fixed)
    picks = rng.choice(others, size=9, replace=False)
    kinds[picks[:6]] = "courtyard"
    kinds[picks[6:9]] = "tower"
    kinds[[j * N_BLOCKS_X + i for j, i in downtown]] = "downtown"
    kinds[(cj - 1) * N_BLOCKS_X + ci] = "park"
    kinds[centre] = "square"
    makers = {
        "row": _row_block,
        "courtyard": _courtyard_block,
        "tower": _tower_block,
        "downtown": _downtown_block,
    }
    out = []
    for idx, kind in enumerate(kinds):
        if kind not in makers:
            continue
        j, i = divmod(idx, N_BLOCKS_X)
        x0 = (i - N_BLOCKS_X / 2) * pitch_x + STREET_W / 2
        y0 = (j - N_BLOCKS_Y / 2) * pitch_y + STREET_W / 2
        for rings, h in makers[kind](rng, x0, y0, x0 + BLOCK_W, y0 + BLOCK_H):
            out.append({"rings": rings, "height_m": float(h)})
    return out


def terrain(rng: np.random.Generator, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Ground (m AMSL) at local coordinates ``x, y`` (m): undulations and a hill.

    Four gentle waves (2-5 m) and a 30 m Gaussian hill (sd 250 m, slopes
    below 8 %) south-west of downtown.
    """
    z = np.full(np.broadcast(x, y).shape, BASE_ELEVATION)
    for _ in range(4):
        wavelength = rng.uniform(700.0, 1600.0)
        angle = rng.uniform(0.0, 2.0 * np.pi)
        phase = rng.uniform(0.0, 2.0 * np.pi)
        amp = rng.uniform(2.0, 5.0)
        along = x * np.cos(angle) + y * np.sin(angle)
        z += amp * np.sin(2.0 * np.pi * along / wavelength + phase)
    hx, hy = rng.uniform(-420.0, -360.0), rng.uniform(-300.0, -240.0)
    z += HILL_M * np.exp(-((x - hx) ** 2 + (y - hy) ** 2) / (2.0 * 250.0**2))
    return z


def _feature_collection(blds: list[dict], rng: np.random.Generator) -> dict:
    """GeoJSON FeatureCollection (EPSG:4326) of the buildings, OSM-like properties."""
    to_lonlat = Transformer.from_crs(CRS_UTM, "EPSG:4326", always_xy=True)
    features = []
    for k, b in enumerate(blds):
        rings = []
        for ring in b["rings"]:
            lon, lat = to_lonlat.transform(ring[:, 0] + CENTRE_E, ring[:, 1] + CENTRE_N)
            coords = np.round(np.column_stack([lon, lat]), COORD_DECIMALS)
            rings.append(coords.tolist())
        props = {"id": f"demo/{k + 1}", "building": str(rng.choice(BUILDING_KINDS))}
        props.update(_height_tags(rng, b["height_m"]))
        features.append(
            {
                "type": "Feature",
                "properties": props,
                "geometry": {"type": "Polygon", "coordinates": rings},
            }
        )
    return {
        "type": "FeatureCollection",
        "name": "demo_city",
        "crs": {"type": "name", "properties": {"name": "urn:ogc:def:crs:OGC:1.3:CRS84"}},
        "features": features,
    }


def make_demo_city(out_dir: str | Path) -> tuple[Path, Path]:
    """Write ``demo_city.geojson`` and ``demo_dem.tif`` into ``out_dir``.

    Parameters
    ----------
    out_dir : str or Path
        Destination folder (created if missing).

    Returns
    -------
    (Path, Path)
        The GeoJSON and GeoTIFF paths. Both are written atomically.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(SEED)
    blds = buildings(rng)
    fc = _feature_collection(blds, rng)
    text = json.dumps(fc, separators=(",", ":"), ensure_ascii=True)
    text = text.replace('{"type":"Feature",', '\n{"type":"Feature",')  # one feature a line
    geojson = write_text(out / "demo_city.geojson", text + "\n")

    xy = np.concatenate([r for b in blds for r in b["rings"]])
    west = np.floor((xy[:, 0].min() - DEM_MARGIN) / DEM_RES) * DEM_RES
    east = np.ceil((xy[:, 0].max() + DEM_MARGIN) / DEM_RES) * DEM_RES
    south = np.floor((xy[:, 1].min() - DEM_MARGIN) / DEM_RES) * DEM_RES
    north = np.ceil((xy[:, 1].max() + DEM_MARGIN) / DEM_RES) * DEM_RES
    ncols, nrows = int(round((east - west) / DEM_RES)), int(round((north - south) / DEM_RES))
    xc = west + DEM_RES * (np.arange(ncols) + 0.5)
    yc = north - DEM_RES * (np.arange(nrows) + 0.5)
    z = terrain(rng, xc[None, :], yc[:, None]).astype(np.float32)
    transform = Affine(DEM_RES, 0.0, CENTRE_E + west, 0.0, -DEM_RES, CENTRE_N + north)
    dem = out / "demo_dem.tif"
    with atomic_path(dem) as tmp:
        write_geotiff(
            tmp,
            z,
            transform,
            CRS_UTM,
            nodata=NODATA,
            compress=True,
            zlevel=9,
            tags={"SOURCE": "geotrack data/make_demo_city.py (synthetic)", "SEED": SEED},
        )
    return geojson, dem


def main() -> None:
    """Command-line entry: ``python data/make_demo_city.py [--out DIR]``."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=Path(__file__).resolve().parent, type=Path)
    args = parser.parse_args()
    for path in make_demo_city(args.out):
        print(f"wrote {path} ({path.stat().st_size:,} bytes)")


if __name__ == "__main__":
    main()
