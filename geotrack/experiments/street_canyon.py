"""A generated dense street canyon: a square grid of tall box blocks between narrow streets.

:func:`street_canyon_city` is the closed-loop benchmarks' city (a
Manhattan-like grid where a target is seen mostly along its street or from
nearly overhead), unlike the random paper-like maps of :mod:`geotrack.experiments.scenarios`.
"""

from __future__ import annotations

import geopandas as gpd
import numpy as np
import shapely


def street_canyon_city(
    n_blocks: int = 12,
    block_m: float = 80.0,
    street_m: float = 20.0,
    height_range_m: tuple[float, float] = (40.0, 70.0),
    *,
    seed: int = 0,
    crs: str = "EPSG:32618",
    origin: tuple[float, float] = (585_000.0, 4_511_000.0),
) -> gpd.GeoDataFrame:
    """A generated dense street canyon: a square grid of tall blocks between narrow streets.

    ``n_blocks x n_blocks`` square blocks of side ``block_m`` separated by
    streets ``street_m`` wide (a Manhattan-like grid; by default 1.2 km across,
    blocks 40-70 m tall under a 120 m orbit, so the target is seen mostly along
    the street it is in or from nearly overhead).

    Parameters
    ----------
    n_blocks : int
        Blocks per side.
    block_m, street_m : float
        Block side and street width (m).
    height_range_m : (float, float)
        Block heights are uniform in this range (m), drawn from ``seed``.
    seed : int
        Seed of the heights.
    crs : str
        Projected CRS of the map.
    origin : (float, float)
        Map centre (m, in ``crs``); the default lies in Manhattan's UTM zone.

    Returns
    -------
    GeoDataFrame
        Box footprints with ``height_m`` (m), in ``crs``.
    """
    pitch = block_m + street_m
    start = -n_blocks * pitch / 2.0 + street_m / 2.0
    x0 = start + pitch * np.arange(n_blocks)
    gx, gy = (a.ravel() for a in np.meshgrid(x0, x0))
    heights = np.random.default_rng(seed).uniform(*height_range_m, gx.size)
    boxes = shapely.box(
        origin[0] + gx, origin[1] + gy, origin[0] + gx + block_m, origin[1] + gy + block_m
    )
    return gpd.GeoDataFrame({"height_m": heights}, geometry=boxes, crs=crs)
