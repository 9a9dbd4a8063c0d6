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


def dense_city(
    n_blocks: tuple[int, int] = (12, 7),
    block_m: tuple[float, float] = (80.0, 160.0),
    street_m: tuple[float, float] = (30.0, 18.0),
    lots: tuple[int, int] = (2, 8),
    height_range_m: tuple[float, float] = (25.0, 90.0),
    tower_range_m: tuple[float, float] = (130.0, 220.0),
    tower_share: float = 0.06,
    *,
    seed: int = 0,
    crs: str = "EPSG:32618",
    origin: tuple[float, float] = (585_000.0, 4_511_000.0),
) -> gpd.GeoDataFrame:
    """A generated dense Manhattan-like city: lots between avenues and narrow streets, towers.

    ``n_blocks[0] x n_blocks[1]`` blocks of ``block_m`` (east x north, m) between
    north-south avenues ``street_m[0]`` wide and east-west streets ``street_m[1]``
    wide, each block cut into ``lots[0] x lots[1]`` buildings. Heights are uniform
    in ``height_range_m``; a share ``tower_share`` of the lots are towers, uniform
    in ``tower_range_m`` — by default taller than a 120 m orbit, so that the UAVs
    must fly around them (with the planner's clearance) as well as see past them.
    The defaults give 1,344 buildings over 1.29 x 1.23 km, 92 of them towers.

    Parameters
    ----------
    n_blocks : (int, int)
        Blocks east and north.
    block_m : (float, float)
        Block size (m, east and north).
    street_m : (float, float)
        Widths (m) of the avenues (between blocks east-west) and of the streets
        (between blocks north-south).
    lots : (int, int)
        Buildings per block, east and north.
    height_range_m, tower_range_m : (float, float)
        Heights (m) of the ordinary buildings and of the towers.
    tower_share : float
        Probability that a lot is a tower.
    seed : int
        Seed of the heights and of the towers' places.
    crs, origin
        As :func:`street_canyon_city`.

    Returns
    -------
    GeoDataFrame
        As :func:`street_canyon_city`'s.

    Examples
    --------
    >>> city = dense_city()
    >>> len(city), int((city["height_m"] > 120.0).sum())
    (1344, 92)
    """
    rng = np.random.default_rng(seed)
    pitch = np.asarray(block_m) + np.asarray(street_m)
    lot = np.asarray(block_m) / np.asarray(lots)
    span = np.asarray(n_blocks) * pitch - np.asarray(street_m)
    bi, bj, li, lj = (
        a.ravel()
        for a in np.meshgrid(
            np.arange(n_blocks[0]), np.arange(n_blocks[1]), np.arange(lots[0]),
            np.arange(lots[1]), indexing="ij",
        )
    )  # fmt: skip
    x0 = origin[0] - span[0] / 2 + bi * pitch[0] + li * lot[0]
    y0 = origin[1] - span[1] / 2 + bj * pitch[1] + lj * lot[1]
    heights = rng.uniform(*height_range_m, x0.size)
    towers = rng.random(x0.size) < tower_share
    heights[towers] = rng.uniform(*tower_range_m, int(towers.sum()))
    boxes = shapely.box(x0, y0, x0 + lot[0], y0 + lot[1])
    return gpd.GeoDataFrame({"height_m": heights}, geometry=boxes, crs=crs)
