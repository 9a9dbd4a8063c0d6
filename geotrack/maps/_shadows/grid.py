"""Exact visibility maps from building shadows, with rays only where a shadow cannot decide.

The ray map (:func:`geotrack.maps.raster.visibility_at_points`) casts one Embree
ray per cell and waypoint. This module gives the same cell values, bit for
bit, with far fewer rays: from each waypoint (a point light) it rasterises
the shadows of the building prisms, decides every cell that the shadows
settle with certainty, and casts exact rays (the same rays, through
:meth:`World.blocked`) for the rest.

The shadow of a prism
---------------------
Let a prism have footprint ``F`` (holes allowed) and roof ``top``, the
waypoint ``W`` be at height ``A``, and a target ``T`` at height ``z``. Points
of the segment ``T -> W`` are ``T + u (W - T)``, at height
``z + (A - z) u``; let ``U`` be the set of ``u`` in ``[0, 1]`` where the
segment's ground track is in ``F``. Extend the prism downwards (``F x
(-inf, top]``); the segment meets it iff ``z (1 - u) <= top - A u`` for some
``u`` in ``U``, i.e. ``z <= g(u) = (top - A u) / (1 - u)``. ``g`` is
monotonic (decreasing when ``top < A``, increasing when ``top >= A``), so its
maximum over ``U`` (a union of intervals bounded by edge crossings) is at a
crossing of the footprint boundary: the first one from ``T`` (an edge facing
away from ``W``) when ``top < A``, the last one (facing ``W``) otherwise.
At the crossing of edge ``e``, ``g`` is the height at ``T`` of the plane
through ``W`` and ``e``'s roof line. Hence, exactly::

    segment meets the extended prism  <=>  z <= max over edges e whose wedge
                                            contains T of plane_e(T)

with ``wedge(e) = {W + s (c - W) : c on e, s >= 1}`` (the ground behind the
edge), ``plane_e = A + (top - A) s`` there. :func:`geotrack.maps._shadows.wedge_kernels.burn_wedges`
rasterises exactly this, edge by edge (no polygon union needed), comparing
each cell's target height with the plane (over a DEM every target has its
own). On flat ground (``z`` constant) the plane only cuts each wedge at the
scale ``s = (A - z) / (A - top)``: the union of the wedges is the classic
shadow polygon (the projected roof and walls), for a convex footprint the hull
of ``F`` and ``s F``. On flat ground every footprint is cut into convex
pieces (a convex one kept whole) and each piece's hull is rasterised as one
interval per row into bit rows, nearest pieces first, a row that is already
settled skipped (:func:`~geotrack.maps._shadows.kernels.burn_flat`); the cells
are then settled 64 at a time
(:func:`~geotrack.maps._shadows.cell_kernels.settle_words`). Over a DEM, footprints below
the UAV are cut into convex pieces of at most four vertices
(:mod:`geotrack.maps._shadows.prisms`; a segment meets the prism iff it meets a
piece's), and over a convex piece's shadow the maximum above is the lowest
of the planes of its edges facing away from ``W``
(:func:`geotrack.maps._shadows.prism_kernels.burn_prisms`: one interval per row). Courtyards are
holes of ``F``
(their edges are edges like any other), a prism taller than the UAV (``top >=
A``) casts its wedges to the map edge, and a raised solid (``min_height``,
base above the target) is covered by the downward extension (conservative,
see below).

Why the cheap answers are exact
-------------------------------
Embree sees the scene and the ray in float32 and cuts 1 mm off both ends of
the segment (:data:`geotrack.world.SEGMENT_EPS_M`). Let ``eta`` bound the
distance by which that rounding can move any point of a triangle or of the
ray (32 float32 ulps of the largest coordinate magnitude and segment length
involved, :func:`perturbation_bound`, rounded up to a power of two: about 10x
the worst case of the rounding of the vertices, the ray origin and direction
and Embree's watertight intersection arithmetic). Build two prisms per
building: ``P+``, the footprint grown by ``eta`` and the roof raised by
``eta``; ``P-``, the footprint shrunk by ``eta``, the roof lowered and the
base raised by ``eta`` (:func:`shapely.buffer` with mitred joins for growing,
round joins at a radius that keeps their chords inside the exact offset for
shrinking, :func:`_offset`).

* *Clear.* If the segment misses every extended ``P+``, every segment within
  ``eta`` of it misses every prism: Embree reports clear.
* *Blocked.* If the segment meets ``P-`` (extended) and ``z >= base + eta``
  (so the whole segment is above the prism's base), it passes through a
  point at depth ``eta`` inside the real prism; the perturbed, shortened
  segment still passes through the prism's interior (the point is more than
  1 mm + ``eta`` from both ends: cells within that distance of a footprint
  and waypoints closer than a margin to any obstacle are sent to rays), and
  a segment from outside into a closed solid crosses its surface: Embree
  reports blocked (Open3D's ``RaycastingScene`` sets
  ``RTC_SCENE_FLAG_ROBUST``: Embree's watertight test, no ray slips between
  triangles that share an edge).
* *Blocked, below the base.* A building standing on the terrain whose lowest
  point under the footprint is not below the base
  (:func:`~geotrack.maps._shadows.geometry.terrain_fills_columns`) has ground under
  all of it: ``F x (-inf, top]`` is the prism and, below the base, points
  under the terrain surface. For such buildings the condition ``z >= base +
  eta`` is dropped when :attr:`~geotrack.maps._shadows.terrain.TerrainBounds.solid_below`
  holds: the DEM has no gap over the map, the UAV positions and one DEM cell
  around them (so the terrain mesh, a watertight height field, lies under
  every track), and every target stands high enough above the ground that
  the shortened, perturbed segment starts above the terrain (``z - g > 1 mm
  + 2 eta + (1 mm + eta) * steepest slope``). A segment meeting ``P-``
  (extended) then passes within ``eta`` of a point deep inside ``F x (-inf,
  top]``: the perturbed segment reaches either the prism (a closed solid it
  started outside) or a point under the terrain (which it started above), so
  it crosses the prism's or the terrain's surface: Embree reports blocked.
* Every other cell and waypoint pair (between the two shadows, near a
  footprint, raised solids below their base, a waypoint near an obstacle, or
  terrain that is not provably below the segment) gets the exact Embree ray.

The rasteriser works in float64 with an inclusive rule; the footprints are
grown and shrunk by an extra micrometre and the plane heights carry a
tolerance bounding their float64 rounding, so a cell whose centre is on (or
within rounding of) a shadow's edge is never decided by it.

Over a DEM the terrain is decided per cell and UAV position by a
conservative bound (:class:`~geotrack.maps._shadows.terrain.TerrainBounds`): the
highest DEM node and the steepest DEM triangle in the rectangle of DEM cells
between the target and the UAV; the segment is provably clear when it stays
above that height, or when it rises faster than the steepest slope from the
target's ground. Square blocks of cells are decided at once by the worst case
of their cells; only the cells of a block that fails are tested one by one.
Anything not provably clear is an undecided pair, i.e. a ray.

The sensor's limits and the coverage (``seen``, :mod:`geotrack.los.seen_rule`)
apply as in the ray map: a target outside the coverage is never seen (0 at
once, no shadow work), and at each UAV position whose pairs bounds do not
settle, the rejected cells get the ``UNSEEN`` bit (not seen, no ray) and are
settled before that position's shadows are burnt, which then skip them. A
sensor without elevation limits is tested on the grid
(:func:`~geotrack.maps._shadows.cell_kernels.mark_out_of_range`, whole runs of cells
settled by bounds), others per target (:meth:`~geotrack.los.seen_rule.TargetSight.at`).

Worlds whose scene holds anything but extruded footprints and DEM terrain are
not handled here (:func:`footprint_scene`); the caller casts every ray.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import shapely
from numpy.typing import NDArray
from tqdm import tqdm

from geotrack.los.seen_rule import SeenRule
from geotrack.maps._shadows.geometry import (
    END_CUT_M,
    RASTER_PAD_M,
    THREADS,
    Casters,
    bit_rows,
    building_bounds,
    cached,
    clear_of_obstacles,
    eta_bound,
    flat_casters,
    footprint_cells,
    grid_spacing,
    reach_of,
    row_blocks,
    row_min,
    shadow_casters,
    tile_min,
)
from geotrack.maps._shadows.terrain import TerrainBounds
from geotrack.maps._shadows.wedge_kernels import ROW_BLOCK, TILE
from geotrack.maps._shadows.worker import CellJob, ShadowJob, ShadowWorker, Waypoints

if TYPE_CHECKING:
    from geotrack.world import World


@dataclass
class ShadowStats:
    """What a shadow map cost.

    Attributes
    ----------
    pairs : int
        Cell-waypoint-UAV pairs of the map (valid cells x positions): the rays
        of the ray method.
    rays : int
        Embree rays actually cast.
    fallback_positions : int
        UAV positions too close to an obstacle (or below a target) for the
        shadows to be trusted: every cell got a ray.
    """

    pairs: int = 0
    rays: int = 0
    fallback_positions: int = 0


def footprint_scene(world: World) -> bool:
    """Whether the World's scene is only extruded footprints and DEM terrain.

    Any other obstacle source sends the map to rays: obstacle layers
    (:attr:`World.layers`: a DSM, CityJSON solids, meshes, opaque canopies),
    Beer–Lambert foliage (:attr:`World.canopy` outside the scene), footprints
    of solids that are not extruded prisms, cells where no target may stand
    (:attr:`World.no_target`), and any ground other than a DEM or the plane
    z = 0. What is left is checked by its triangle count, compared with the
    count those two parts produce (:func:`geotrack.world.extrusion.extrude_footprints`:
    two per ring edge, and ``2 (n - 2 + 2 h)`` caps for a polygon of ``n``
    vertices and ``h`` holes; :meth:`geotrack.io.terrain.Terrain.mesh`: two per
    complete DEM cell).

    Parameters
    ----------
    world : World

    Returns
    -------
    bool
    """
    if world.layers or world.canopy is not None or world.no_target:
        return False
    if world.ground_kind not in ("DEM", "plane z = 0") or not world.ground_in_scene:
        return False
    expected = cached(world, ("footprint_triangles",), lambda: _footprint_triangles(world))
    return expected == world.n_triangles


def _footprint_triangles(world: World) -> int:
    """The triangles extruded footprints and a DEM make (:func:`footprint_scene`; -1 when a
    footprint is not extruded), computed once per World."""
    if (world.buildings["solid"] != "extruded").any():
        return -1
    polys = world.buildings.geometry.values
    n = 0
    if len(polys):
        rings = shapely.get_rings(polys)
        n_coords = shapely.get_num_coordinates(rings)
        edges = int((n_coords - 1).sum())
        holes = int(shapely.get_num_interior_rings(polys).sum())
        vertices = edges  # closed rings: one coordinate repeats per ring
        n += 2 * edges + 2 * (vertices - 2 * len(polys) + 2 * holes)
    if world.terrain is not None:
        ok = np.isfinite(world.terrain.z)
        lower = ok[:-1, :-1] & ok[:-1, 1:] & ok[1:, 1:]
        upper = ok[:-1, :-1] & ok[1:, 1:] & ok[1:, :-1]
        n += int(lower.sum() + upper.sum())
    return n


def cell_job(
    world: World,
    x: NDArray[np.float64],
    y: NDArray[np.float64],
    casters: Casters,
    over: NDArray[np.bool_],
    valid: NDArray[np.bool_],
    near: NDArray[np.bool_],
    zt: NDArray[np.float64],
    cells: NDArray[np.int64],
    ground: NDArray[np.float64],
    grid_box: NDArray[np.float64],
    pos: NDArray[np.float64],
    eta: float,
) -> CellJob:
    """What the per-cell path of :func:`grid_visibility` shares (over a DEM): the bounds of
    the target heights by rows, runs and tiles, the buildings over the map (``over``) as
    pieces and edges, and the terrain test."""
    cols = zt.shape[1]
    minus = casters.minus
    sure_base = minus.base
    prisms = casters.prisms.subset(over[casters.prisms.building])
    handed = (
        np.where(over[casters.plus.building], casters.plus_handed, -np.inf),
        np.where(over[minus.building], casters.minus_handed, -np.inf),
    )
    horizon = None
    if world.terrain is not None:
        r, c = np.divmod(cells, cols)
        horizon = TerrainBounds(
            world, grid_box, pos, cells, cols, np.column_stack([x[c], y[r]]), zt.ravel()[cells],
            ground[cells], eta, grid_spacing(x, y),
        )  # fmt: skip
        if horizon.solid_below:  # below a base standing on the terrain is ground
            on_terrain = casters.on_terrain
            sure_base = np.where(on_terrain[minus.building], -np.inf, sure_base)
            prisms.minus_base = np.where(on_terrain[prisms.building], -np.inf, prisms.minus_base)
    block_min, block_max = row_blocks(zt, ROW_BLOCK)
    return CellJob(
        plus=casters.plus, minus=casters.minus, row_min=row_min(zt), block_min=block_min,
        block_max=block_max,
        tile_min=tile_min(zt, TILE), valid=valid, near=near,
        kind=valid.astype(np.uint8) + near, sure_base=sure_base, prisms=prisms, handed=handed,
        horizon=horizon,
    )  # fmt: skip


def grid_visibility(
    world: World,
    x: NDArray[np.float64],
    y: NDArray[np.float64],
    target_height_m: float,
    waypoints: NDArray[np.float64],
    *,
    mode: str = "fraction",
    seen: SeenRule | None = None,
    batch: int = 1 << 20,
    progress: bool = False,
) -> tuple[NDArray[np.float32], ShadowStats]:
    """Whole-orbit visibility of every grid cell, identical to the ray map.

    Targets stand ``target_height_m`` above :meth:`World.ground_z` at every
    cell centre outside the footprints (:func:`footprint_cells`); cell values
    are those of :func:`geotrack.maps.raster.visibility_at_points` on them.

    Parameters
    ----------
    world : World
        Extruded footprints, optionally on a DEM (:func:`footprint_scene`).
    x : ndarray (cols,)
        Cell-centre eastings (m), ascending, evenly spaced.
    y : ndarray (rows,)
        Cell-centre northings (m), descending, same spacing.
    target_height_m : float
        Target height above the ground (m).
    waypoints : ndarray (n_theta, n_uavs, 3)
        UAV positions (m), as from :meth:`geotrack.orbit.Orbit.waypoints`.
    mode : {"fraction", "count"}
        As :func:`geotrack.maps.raster.visibility_at_points`.
    seen : SeenRule or None
        Sensor limits and coverage policy (:mod:`geotrack.los.seen_rule`): a
        target outside the coverage is 0 at once; at each UAV position the
        pairs it rejects are not seen and cost no ray.
    batch : int
        Rays per Embree call.
    progress : bool
        Show a tqdm progress bar (waypoints).

    Returns
    -------
    values : ndarray (rows, cols) float32
        Visibility per cell; NaN inside footprints and where the ground is unknown.
    stats : ShadowStats
        Pairs, rays cast, fallback positions.
    """
    rows, cols = len(y), len(x)
    res = grid_spacing(x, y)
    x0, y0 = float(x[0]) - res / 2.0, float(y[0]) + res / 2.0
    m = rows * cols
    if world.terrain is None:
        ground = np.zeros(m)  # World.ground_z without a DEM
    else:
        gx = np.broadcast_to(x[None, :], (rows, cols)).ravel()
        gy = np.broadcast_to(y[:, None], (rows, cols)).ravel()
        ground = world.ground_z(gx, gy)
    wp = np.asarray(waypoints, dtype=np.float64)
    n_theta, n_uavs = wp.shape[:2]
    pos = wp.reshape(-1, 3)
    eta = eta_bound(world, x, y, ground, target_height_m, pos)
    inside, near = footprint_cells(world, x, y, END_CUT_M + 2.0 * eta + RASTER_PAD_M)
    valid = np.isfinite(ground) & ~inside.ravel()
    values = np.full(m, np.nan, dtype=np.float32)
    cells = np.flatnonzero(valid)
    stats = ShadowStats(pairs=len(cells) * len(pos))
    sight = None
    if seen is not None:  # targets no UAV position may see are 0 and take no further work
        r, c = np.divmod(cells, cols)
        sight = seen.of(np.column_stack([x[c], y[r], ground[cells] + target_height_m]))
        values[cells[~sight.known]] = 0.0
        valid[cells[~sight.known]] = False
        cells = cells[sight.known]
    if len(cells) == 0:
        return values.reshape(rows, cols), stats
    near &= valid.reshape(rows, cols)
    zt = np.where(valid, ground + target_height_m, np.nan).reshape(rows, cols)
    z_cells = ground[cells] + target_height_m
    zmin, zmax = float(z_cells.min()), float(z_cells.max())

    grid_box = np.array([[x0, y0 - rows * res], [x0 + cols * res, y0]])
    reach = reach_of(pos, grid_box)
    margin = END_CUT_M + 4.0 * eta + 0.01
    trusted = (pos[:, 2] > zmax + margin) & clear_of_obstacles(world, pos, margin)
    stats.fallback_positions = int((~trusted).sum())
    # only buildings over the box of the cells and the UAVs can meet a segment between them
    lo = np.minimum(grid_box[0], pos[:, :2].min(axis=0)) - 1.0
    hi = np.maximum(grid_box[1], pos[:, :2].max(axis=0)) + 1.0
    b = building_bounds(world)
    over = (b[:, 2] >= lo[0]) & (b[:, 0] <= hi[0]) & (b[:, 3] >= lo[1]) & (b[:, 1] <= hi[1])
    flat, per_cell = None, None
    if world.terrain is None:  # flat ground: every target at one height
        assert zmin == zmax
        pieces = flat_casters(world, eta)
        flat = pieces.subset(over[pieces.building])
    else:
        per_cell = cell_job(world, x, y, shadow_casters(world, eta), over,
                            valid.reshape(rows, cols), near, zt, cells, ground, grid_box, pos,
                            eta)  # fmt: skip
    job = ShadowJob(
        world=world, x=x, y=y, zt=zt, grid=(x0, y0, res),
        no_target=bit_rows(~valid.reshape(rows, cols)),
        valid_bits=bit_rows(valid.reshape(rows, cols)), near_bits=bit_rows(near),
        cells=cells, pos=pos, n_uavs=n_uavs, n_theta=n_theta, trusted=trusted, reach=reach,
        zmin=zmin, flat=flat, per_cell=per_cell, sight=sight,
        fraction=mode == "fraction", batch=batch,
    )  # fmt: skip
    n_threads = max(1, min(THREADS, n_theta))
    workers = [ShadowWorker(job) for _ in range(n_threads)]
    queue = Waypoints(n_theta)
    with tqdm(total=n_theta, unit="waypoint", disable=not progress, desc="visibility") as bar:
        if n_threads == 1:
            workers[0].run(queue, bar)
        else:
            with ThreadPoolExecutor(n_threads) as pool:
                futures = [pool.submit(w.run, queue, bar) for w in workers]
                for f in futures:
                    f.result()
    lost = np.zeros(m, dtype=np.int64)
    for w in workers:
        w.flush()
        lost += w.losses()
        stats.rays += w.rays
    total = n_theta if mode == "fraction" else n_theta * n_uavs
    values[cells] = (total - lost[cells]) / n_theta
    return values.reshape(rows, cols), stats
