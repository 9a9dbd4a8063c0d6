"""Where the target can be: target-region samples (eq. 1, 14) and roof
samples (eq. 15-17).

The target region ``S_tgt`` is the disc of radius ``r_tgt = t_opt * v_tgt``
around the last known target position, minus the building footprints (eq. 1).
Ground samples are drawn by a selectable law, rejected inside footprints,
outside the DEM and, under the ``unknown="blocked"`` policy, outside the
World's coverage (where the map is known: a target there could not be told
seen from hidden), and redrawn in vectorised batches until ``n_ground`` are
kept, then lifted to ``world.ground_z + target_height_m``. The law is in the
draw, so every sample has the same weight ``1 / n``. Under ``unknown="open"``
the space beyond the coverage is taken to be open ground, and samples may lie
there.

Target models (``PlanConfig.target_model``):

- ``"paper"`` (eq. 14): ``r ~ U(0, r_tgt)``, ``theta ~ U(0, 2 pi)`` — uniform
  in radius, hence denser near the centre (this is the paper's ``p_tgt``);
- ``"uniform"``: uniform over the area, ``r = r_tgt * sqrt(U)``;
- ``"gaussian"``: isotropic normal of standard deviation ``r_tgt / 2``,
  truncated to the disc;
- ``"roads"``: uniform by length on the road network within network distance
  ``r_tgt`` of the target (needs ``PlanConfig.roads``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import shapely

from geotrack.config import PlanConfig
from geotrack.errors import InputError
from geotrack.io.roads import as_network

if TYPE_CHECKING:
    from geotrack.world import World

MAX_BATCHES = 200


@dataclass(frozen=True)
class TargetSamples:
    """Samples of the target position.

    Attributes
    ----------
    xyz : ndarray (N, 3)
        Sample points (m, World CRS; z AMSL = ground + target height).
    weights : ndarray (N,)
        Weight of each sample in the visibility; sums to 1.
    model : str
        Target model that drew them.
    """

    xyz: np.ndarray
    weights: np.ndarray
    model: str

    def head(self, n: int) -> TargetSamples:
        """The first ``n`` samples, weights renormalised (an i.i.d. subset of the draw)."""
        w = self.weights[:n]
        return TargetSamples(self.xyz[:n], w / w.sum(), self.model)


@dataclass(frozen=True)
class RoofSamples:
    """Samples on the roofs of the buildings that may block a line of sight.

    Attributes
    ----------
    xyz : ndarray (M, 3)
        Roof points (m; z = roof height ``top_m`` AMSL).
    building : ndarray (M,) of int
        Row of ``world.buildings`` each point lies on.
    r_blg_m : float
        ``r_blg`` of eq. 16 (m); roofs within ``r_tgt + r_blg`` were sampled.
    area_m2 : float
        Roof area the points were drawn on (m²).
    """

    xyz: np.ndarray
    building: np.ndarray
    r_blg_m: float
    area_m2: float


def radial_offsets(model: str, n: int, r_tgt: float, rng: np.random.Generator) -> np.ndarray:
    """Offsets (m) from the target drawn by a disc law (before footprint rejection).

    Parameters
    ----------
    model : {"paper", "uniform", "gaussian"}
        The law (see the module docstring); ``"gaussian"`` draws may fall
        outside the disc and are rejected by the caller.
    n : int
        Number of draws.
    r_tgt : float
        Radius of the target region (m).
    rng : numpy.random.Generator
        Random source.

    Returns
    -------
    ndarray (n, 2)
        ``(dx, dy)`` offsets (m).
    """
    if model == "gaussian":
        return rng.normal(0.0, r_tgt / 2.0, size=(n, 2))
    u = rng.uniform(0.0, 1.0, n)
    r = r_tgt * (u if model == "paper" else np.sqrt(u))
    theta = rng.uniform(0.0, 2.0 * np.pi, n)
    return np.column_stack([r * np.cos(theta), r * np.sin(theta)])


def sample_target(
    world: World, target_xy: np.ndarray, config: PlanConfig, rng: np.random.Generator
) -> TargetSamples:
    """Draw ``config.n_ground`` samples of the target region ``S_tgt`` (eq. 1, 14).

    Parameters
    ----------
    world : World
        Supplies ``inside_building`` and ``ground_z``.
    target_xy : array-like (2,)
        Last known target position (m, World CRS).
    config : PlanConfig
        ``n_ground``, ``r_tgt_m``, ``target_model``, ``target_height_m``
        (and ``roads`` for the road model).
    rng : numpy.random.Generator
        Random source (the plan's; common random numbers).

    Returns
    -------
    TargetSamples
        ``n_ground`` points outside every footprint, equal weights.

    Raises
    ------
    InputError
        When the region has (almost) no free ground, or the road model lacks
        roads or the target is far from every road.
    """
    tx, ty = float(target_xy[0]), float(target_xy[1])
    n, r_tgt = int(config.n_ground), float(config.r_tgt_m)
    draw = _road_draw(config, tx, ty, rng) if config.target_model == "roads" else None
    kept: list[np.ndarray] = []
    n_kept, batch = 0, max(2 * n, 64)
    for _ in range(MAX_BATCHES):
        if draw is None:
            xy = radial_offsets(config.target_model, batch, r_tgt, rng) + (tx, ty)
        else:
            xy = draw(batch)
        z = world.ground_z(xy[:, 0], xy[:, 1])
        ok = np.isfinite(z) & ~world.inside_building(xy[:, 0], xy[:, 1])
        if config.unknown == "blocked":
            ok &= world.covered(xy[:, 0], xy[:, 1])
        if draw is None:  # the Gaussian law spills out of the disc
            ok &= np.hypot(xy[:, 0] - tx, xy[:, 1] - ty) <= r_tgt
        kept.append(np.column_stack([xy[ok], z[ok] + config.target_height_m]))
        n_kept += int(ok.sum())
        if n_kept >= n:
            xyz = np.concatenate(kept)[:n]
            return TargetSamples(xyz, np.full(n, 1.0 / n), config.target_model)
    raise InputError(
        f"target region (r_tgt = {r_tgt:g} m around {tx:.1f}, {ty:.1f}) has no free ground "
        f"to sample: {n_kept} of {MAX_BATCHES * batch} draws fell outside buildings "
        "(and inside the map's coverage)"
    )


def _road_draw(
    config: PlanConfig, tx: float, ty: float, rng: np.random.Generator
) -> Callable[[int], np.ndarray]:
    if config.roads is None:
        raise InputError(
            "roads: none given, but target_model 'roads' draws the target on them",
            params=("roads",),
        )
    net = as_network(config.roads)
    _, _, gap = net.snap(tx, ty)
    if gap > config.r_tgt_m:
        raise InputError(
            f"roads: the target is {gap:.0f} m from the nearest road, more than "
            f"r_tgt = {config.r_tgt_m:g} m"
        )
    return lambda m: net.sample_within(tx, ty, config.r_tgt_m, m, rng)


def blg_radius(h_blg_max_m: float, r_uav_m: float, r_tgt_m: float, h_uav_m: float) -> float:
    """``r_blg`` of eq. 16 (m): how far beyond ``S_tgt`` a roof can still block.

    ``r_blg = h_blg_max * (r_uav - r_tgt) / h_uav``. Heights are measured from
    the ground at the target: ``h_uav`` is the orbit altitude AMSL minus
    ``world.ground_z(target)``, ``h_blg_max`` the tallest roof (``top_m``,
    AMSL) of the buildings within ``r_tgt + r_uav`` minus the same ground
    height. A line of sight from the edge of ``S_tgt`` to the nearest orbit
    point rises ``h_uav`` over ``r_uav - r_tgt`` and clears ``h_blg_max``
    after ``r_blg``.

    Guard: when ``r_uav <= r_tgt`` the orbit overflies the target region and
    eq. 16 is meaningless; the roof disc then covers every segment from a
    sample to a centred orbit, ``r_blg = r_uav``. ``h_uav <= 0`` also gives
    ``r_blg = r_uav``; a negative ``h_blg_max`` gives 0.

    Parameters
    ----------
    h_blg_max_m : float
        Tallest roof above the target's ground (m).
    r_uav_m : float
        Orbit radius (m).
    r_tgt_m : float
        Target-region radius (m).
    h_uav_m : float
        Orbit height above the target's ground (m).

    Returns
    -------
    float
        ``r_blg`` (m), in ``[0, r_uav]``.
    """
    if r_uav_m <= r_tgt_m or h_uav_m <= 0.0:
        return float(r_uav_m)
    return float(np.clip(h_blg_max_m * (r_uav_m - r_tgt_m) / h_uav_m, 0.0, r_uav_m))


def sample_roofs(
    world: World,
    target_xy: np.ndarray,
    config: PlanConfig,
    altitude_amsl_m: float,
    rng: np.random.Generator,
) -> RoofSamples:
    """Draw ``config.n_roof`` roof samples ``N_b`` (eq. 15-17).

    Uniform by area on the roofs of the buildings, clipped to the disc of
    radius ``r_tgt + r_blg`` (eq. 16, :func:`blg_radius`) around the target,
    at roof height ``top_m``: the clipped footprints are triangulated and
    triangles drawn in proportion to their area, points uniform in them.

    Parameters
    ----------
    world : World
        Supplies ``buildings`` (``top_m``) and ``ground_z``.
    target_xy : array-like (2,)
        Last known target position (m).
    config : PlanConfig
        ``n_roof``, ``radius_m``, ``r_tgt_m``.
    altitude_amsl_m : float
        Orbit altitude (m AMSL).
    rng : numpy.random.Generator
        Random source.

    Returns
    -------
    RoofSamples
        Empty arrays when no roof lies in the disc.
    """
    tx, ty = float(target_xy[0]), float(target_xy[1])
    r_tgt, r_uav = float(config.r_tgt_m), float(config.radius_m)
    z0 = float(world.ground_z(np.array([tx]), np.array([ty]))[0])
    b = world.buildings
    geoms = np.asarray(b.geometry.values, dtype=object)
    top = b["top_m"].to_numpy(float)
    reach = shapely.Point(tx, ty).buffer(r_tgt + r_uav, 64)
    near = shapely.intersects(geoms, reach)
    h_max = float(top[near].max() - z0) if near.any() else 0.0
    r_blg = blg_radius(h_max, r_uav, r_tgt, altitude_amsl_m - z0)
    disc = shapely.Point(tx, ty).buffer(r_tgt + r_blg, 64)
    idx = np.flatnonzero(shapely.intersects(geoms, disc))
    clipped = shapely.intersection(geoms[idx], disc)
    tris, owner = shapely.get_parts(
        shapely.constrained_delaunay_triangles(clipped), return_index=True
    )
    area = shapely.area(tris)
    n = int(config.n_roof)
    if len(tris) == 0 or area.sum() <= 0.0:
        return RoofSamples(np.zeros((0, 3)), np.zeros(0, dtype=np.int64), r_blg, 0.0)
    pick = rng.choice(len(tris), size=n, p=area / area.sum())
    corners = shapely.get_coordinates(shapely.get_exterior_ring(tris[pick])).reshape(n, 4, 2)
    u, v = rng.uniform(0.0, 1.0, (2, n))
    flip = u + v > 1.0
    u, v = np.where(flip, 1.0 - u, u), np.where(flip, 1.0 - v, v)
    xy = corners[:, 0] + u[:, None] * (corners[:, 1] - corners[:, 0])
    xy += v[:, None] * (corners[:, 2] - corners[:, 0])
    bld = idx[owner[pick]]
    return RoofSamples(np.column_stack([xy, top[bld]]), bld, r_blg, float(area.sum()))
