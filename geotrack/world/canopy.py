"""Vegetation placed in a World: the :class:`Canopy` (crowns and canopy volumes) and its chords.

:meth:`Canopy.place` puts :class:`geotrack.io.vegetation.Vegetation` on the
ground; an opaque canopy is an obstacle layer (:meth:`Canopy.layer`), a
Beer–Lambert one is kept out of the scene and measured per segment:
:func:`crown_chords` (analytic chords through the crown spheroids, tested
against :func:`crown_boxes` first) and :func:`scene_chords` (entry and exit
points in a separate scene of the other canopy volumes).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely
from numpy.typing import NDArray

from geotrack.io.layers import ObstacleLayer
from geotrack.io.report import LoadReport
from geotrack.io.vegetation import TREE_MESH_SUBDIVISIONS, Vegetation
from geotrack.world.extrusion import extrude_footprints

#: Peak memory (bytes) of one tree crown in a World: opaque, its icosphere in the scene
#: (vertices, triangles, Open3D's copies, Embree's BVH; measured 52 kB a tree for 30,000
#: trees of the demo city); Beer–Lambert, its spheroid and its row of the tree table
#: (measured 3.5 kB).
CROWN_BYTES = {"opaque": 56_000, "beer-lambert": 4_000}


def crown_bytes(foliage: object) -> int:
    """Peak memory (bytes) of a crown with ``foliage`` (``"opaque"`` or K): :data:`CROWN_BYTES`."""
    return CROWN_BYTES["opaque" if foliage == "opaque" else "beer-lambert"]


def _unit_sphere() -> tuple[NDArray[np.float64], NDArray[np.int32]]:
    """An icosphere of radius 1 (:data:`TREE_MESH_SUBDIVISIONS`), outward faces."""
    import trimesh

    sphere = trimesh.creation.icosphere(subdivisions=TREE_MESH_SUBDIVISIONS)
    return np.asarray(sphere.vertices, float), np.asarray(sphere.faces, np.int32)


@dataclass(frozen=True)
class Canopy:
    """Vegetation placed on the ground of a World, in absolute coordinates (m).

    Attributes
    ----------
    centre : ndarray (T, 3)
        Centres of the crown spheroids.
    radius_xy, radius_z : ndarray (T,)
        Horizontal and vertical semi-axes of the crowns.
    vertices : ndarray (V, 3)
        Vertices of the closed canopy volumes other than crowns (area prisms,
        3-D model plant covers).
    triangles : ndarray of int32 (F, 3)
        Their triangles.
    extent : shapely geometry
        Where the vegetation is (convex hull of crowns, areas and meshes).
    source : str
        The files it came from.
    """

    centre: NDArray[np.float64]
    radius_xy: NDArray[np.float64]
    radius_z: NDArray[np.float64]
    vertices: NDArray[np.float64]
    triangles: NDArray[np.int32]
    extent: shapely.Geometry
    source: str

    @classmethod
    def place(cls, vegetation: Vegetation, terrain, report: LoadReport) -> Canopy:
        """Put ``vegetation`` on ``terrain`` (a :class:`~geotrack.io.terrain.Terrain`, or
        None for the plane z = 0); trees and areas off the terrain are skipped and counted."""
        trees, areas = vegetation.trees, vegetation.areas
        xy = shapely.get_coordinates(trees.geometry.values)
        if terrain is None:
            g_tree, g_area = np.zeros(len(trees)), np.zeros(len(areas))
        else:
            g_tree = terrain.ground_z(xy[:, 0], xy[:, 1])
            g_area = terrain.min_under(areas.geometry.values) if len(areas) else np.zeros(0)
        on_t, on_a = np.isfinite(g_tree), np.isfinite(g_area)
        report.skip("vegetation off the ground grid", int((~on_t).sum() + (~on_a).sum()))
        h = trees["height_m"].to_numpy(float)[on_t]
        clear = trees["clearance_m"].to_numpy(float)[on_t]
        rz = (h - clear) / 2.0
        centre = np.column_stack([xy[on_t], g_tree[on_t] + clear + rz])
        rxy = trees["crown_m"].to_numpy(float)[on_t] / 2.0
        areas = areas[on_a]
        g = g_area[on_a]
        v, t = extrude_footprints(
            areas.geometry.values,
            g + areas["base_m"].to_numpy(float),
            g + areas["height_m"].to_numpy(float),
            np.zeros(3),
        )
        parts_v, parts_t, n = [v], [t], len(v)
        for mesh in vegetation.meshes:
            parts_v.append(mesh.vertices)
            parts_t.append(mesh.triangles + n)
            n += len(mesh.vertices)
        vertices = np.concatenate(parts_v)
        triangles = np.concatenate(parts_t).astype(np.int32)
        pieces = [shapely.buffer(shapely.points(centre[:, :2]), rxy, quad_segs=4)]
        pieces.append(areas.geometry.values)
        pieces += [np.array([m.extent]) for m in vegetation.meshes]
        extent = shapely.convex_hull(shapely.union_all(np.concatenate(pieces)))
        sources = sorted(
            set(trees["source"].astype(str)) | set(areas["source"].astype(str))
            | {m.source for m in vegetation.meshes}
        )  # fmt: skip
        return cls(centre, rxy, rz, vertices, triangles, extent, ", ".join(sources))

    def __len__(self) -> int:
        return len(self.centre) + len(self.triangles)

    def crown_mesh(self) -> tuple[NDArray[np.float64], NDArray[np.int32]]:
        """Every crown as an icosphere scaled to its spheroid (absolute, m)."""
        unit, faces = _unit_sphere()
        scale = np.column_stack([self.radius_xy, self.radius_xy, self.radius_z])
        v = self.centre[:, None, :] + unit[None, :, :] * scale[:, None, :]
        offsets = (np.arange(len(self.centre)) * len(unit))[:, None, None]
        return v.reshape(-1, 3), (faces[None] + offsets).reshape(-1, 3).astype(np.int32)

    def layer(self) -> ObstacleLayer:
        """All canopy volumes as one opaque obstacle layer (``"vegetation"``)."""
        cv, ct = self.crown_mesh()
        vertices = np.concatenate([cv, self.vertices])
        triangles = np.concatenate([ct, self.triangles + len(cv)]).astype(np.int32)
        return ObstacleLayer("vegetation", vertices, triangles, self.extent, self.source)


def crown_chords(canopy: Canopy, a: NDArray, b: NDArray, boxes=None) -> NDArray[np.float64]:
    """Length (m) of each segment ``a[i] -> b[i]`` inside the crown spheroids (analytic).

    Candidates: the crowns whose bounding box the ray ``a -> b`` crosses
    (Embree ``list_intersections`` on a scene of the boxes,
    :func:`crown_boxes`). Each pair is then mapped into the crown's
    unit-sphere frame, where ``|p + t d|^2 = 1`` gives the entry and exit
    parameters; the parts of ``[0, 1]`` inside are summed (overlapping crowns
    count twice).

    Parameters
    ----------
    canopy : Canopy
        The crowns.
    a, b : ndarray (N, 3)
        Segment end points (m).
    boxes : (RaycastingScene, origin), optional
        From :func:`crown_boxes` (built when not given).

    Returns
    -------
    ndarray (N,)
    """
    import open3d as o3d

    out = np.zeros(len(a))
    if len(canopy.centre) == 0 or len(a) == 0:
        return out
    scene, origin = boxes if boxes is not None else crown_boxes(canopy, canopy.centre.mean(0))
    rays = np.concatenate([a - origin, b - a], axis=1).astype(np.float32)
    hits = scene.list_intersections(o3d.core.Tensor(rays))
    key = hits["ray_ids"].numpy().astype(np.int64) * len(canopy.centre)
    key += hits["primitive_ids"].numpy().astype(np.int64) // 12
    seg, crown = np.divmod(np.unique(key), len(canopy.centre))
    scale = np.column_stack([canopy.radius_xy, canopy.radius_xy, canopy.radius_z])[crown]
    p = (a[seg] - canopy.centre[crown]) / scale
    d = (b[seg] - a[seg]) / scale
    qa = np.einsum("ij,ij->i", d, d)
    qb = 2.0 * np.einsum("ij,ij->i", p, d)
    qc = np.einsum("ij,ij->i", p, p) - 1.0
    disc = qb * qb - 4.0 * qa * qc
    ok = (disc > 0) & (qa > 0)
    root = np.sqrt(np.where(ok, disc, 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        t0 = np.clip((-qb - root) / (2.0 * qa), 0.0, 1.0)
        t1 = np.clip((-qb + root) / (2.0 * qa), 0.0, 1.0)
    inside = np.where(ok, t1 - t0, 0.0)
    np.add.at(out, seg, inside * np.linalg.norm(b[seg] - a[seg], axis=1))
    return out


#: Triangles of a unit cube [-1, 1]^3 (12, outward), the crowns' bounding boxes.
_CUBE_CORNERS = np.array([[x, y, z] for z in (-1.0, 1.0) for y in (-1.0, 1.0) for x in (-1.0, 1.0)])
_CUBE_FACES = np.array(
    [[0, 2, 3], [0, 3, 1], [4, 5, 7], [4, 7, 6], [0, 1, 5], [0, 5, 4],
     [1, 3, 7], [1, 7, 5], [3, 2, 6], [3, 6, 7], [2, 0, 4], [2, 4, 6]]
)  # fmt: skip


def crown_boxes(canopy: Canopy, origin: NDArray):
    """An Embree scene of the crowns' bounding boxes (12 triangles each, 1 cm larger).

    Returns
    -------
    (open3d.t.geometry.RaycastingScene, origin)
        Box ``i`` is triangles ``12 i .. 12 i + 11``; vertices relative to ``origin``.
    """
    import open3d as o3d

    half = np.column_stack([canopy.radius_xy, canopy.radius_xy, canopy.radius_z]) + 0.01
    v = canopy.centre[:, None, :] - origin + _CUBE_CORNERS[None] * half[:, None, :]
    t = _CUBE_FACES[None] + (8 * np.arange(len(half)))[:, None, None]
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(
        o3d.core.Tensor(v.reshape(-1, 3).astype(np.float32)),
        o3d.core.Tensor(t.reshape(-1, 3).astype(np.uint32)),
    )
    return scene, np.asarray(origin, dtype=np.float64)


def scene_chords(scene, origin: NDArray, a: NDArray, b: NDArray) -> NDArray[np.float64]:
    """Length (m) of each segment inside the closed volumes of a vegetation scene.

    One :meth:`open3d.t.geometry.RaycastingScene.list_intersections` call
    lists every crossing of every ray ``a -> b`` (extended beyond ``b``); a
    point is inside a closed volume when an odd number of crossings lie
    beyond it, so the parity of the crossings beyond ``t = 0`` gives the
    state at ``a`` and each crossing toggles it.

    Parameters
    ----------
    scene : open3d.t.geometry.RaycastingScene
        Closed canopy volumes, vertices relative to ``origin`` (float32).
    origin : ndarray (3,)
        The scene's origin (m).
    a, b : ndarray (N, 3)
        Segment end points (m, absolute).

    Returns
    -------
    ndarray (N,)
    """
    import open3d as o3d

    n = len(a)
    out = np.zeros(n)
    if n == 0:
        return out
    rays = np.concatenate([a - origin, b - a], axis=1).astype(np.float32)
    hits = scene.list_intersections(o3d.core.Tensor(rays))
    ray = hits["ray_ids"].numpy().astype(np.int64)
    t = hits["t_hit"].numpy().astype(np.float64)
    if len(t) == 0:
        return out
    order = np.lexsort((t, ray))
    ray, t = ray[order], t[order]
    count = np.bincount(ray, minlength=n)
    start = np.cumsum(count) - count
    rank = np.arange(len(t)) - start[ray]  # crossing number along its ray
    inside_at_a = (count % 2) == 1
    # After crossing k the state is inside_at_a XOR (k + 1 odd).
    inside_after = inside_at_a[ray] ^ ((rank + 1) % 2 == 1)
    t_clip = np.clip(t, 0.0, 1.0)
    nxt = np.append(t_clip[1:], 1.0)
    last = rank == count[ray] - 1
    nxt[last] = 1.0
    span = np.where(inside_after, nxt - t_clip, 0.0)
    np.add.at(out, ray, span)
    first = np.minimum(t_clip[start[count > 0]], 1.0)
    rays_hit = np.flatnonzero(count > 0)
    out[rays_hit] += np.where(inside_at_a[rays_hit], first, 0.0)
    out[count == 0] = 0.0
    return out * np.linalg.norm(b - a, axis=1)
