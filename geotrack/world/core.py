"""The :class:`World`: its parts (buildings, terrain, obstacle layers, foliage) in one Embree scene.

Built by :mod:`geotrack.world.loading` (:meth:`World.from_files`,
:meth:`World.from_geodataframe`); queries in :mod:`~geotrack.world.ground`
(frames, ground, footprints), :mod:`~geotrack.world.sight` (lines of sight)
and :mod:`~geotrack.world.foliage` (Beer–Lambert foliage). Conventions:
:mod:`geotrack.world`.
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Mapping, Sequence

import geopandas as gpd
import numpy as np
import open3d as o3d
import shapely
from numpy.typing import NDArray
from pyproj import CRS, Transformer

from geotrack.crs import (
    LONLAT,
    check_scale,
    crs_label,
)
from geotrack.errors import InputError
from geotrack.io.dsm import (
    CellMask,
)
from geotrack.io.layers import ObstacleLayer, grid_extent
from geotrack.io.report import LoadReport
from geotrack.io.terrain import (
    Terrain,
)
from geotrack.io.vegetation import Foliage, parse_foliage
from geotrack.world.canopy import Canopy, crown_boxes
from geotrack.world.coverage import Coverage, known_area
from geotrack.world.extrusion import extrude_footprints
from geotrack.world.foliage import FoliageSight
from geotrack.world.frames import from_geodataframe
from geotrack.world.known import CoverageQueries
from geotrack.world.loading import from_files, from_source
from geotrack.world.sight import _EPS32
from geotrack.world.source import WorldSource

#: A building with absolute heights (CityJSON, meshes) whose base is further than this (m)
#: from the DEM under it is kept as given and counted in ``LoadReport.warnings``.
ABSOLUTE_BASE_TOLERANCE_M = 3.0


class World(FoliageSight, CoverageQueries):
    """Buildings and terrain in one projected CRS, with exact line-of-sight queries.

    Build one with :meth:`from_files` or :meth:`from_geodataframe`; the
    constructor takes already-prepared parts.

    Parameters
    ----------
    buildings : GeoDataFrame
        Polygons in ``crs`` with ``height_m``, ``min_height_m`` (m above ground)
        and ``height_source``; may be empty when ``terrain`` is given.
    terrain : Terrain or None
        Ground heights in ``crs``; None for flat ground at z = 0.
    crs : pyproj.CRS
        Projected metric CRS of everything.
    report : LoadReport
        What was read; the World adds its own notes.
    layers : sequence of ObstacleLayer
        More triangles for the scene (DSM, CityJSON, meshes, opaque vegetation),
        in absolute World CRS coordinates.
    no_target : sequence of CellMask
        Grid cells where no target may stand beyond the footprints (a DSM's
        roofs and trees, :func:`geotrack.io.dsm.no_target_cells`).
    extents : mapping of str to shapely geometry, optional
        Known-extent polygons of sources the World cannot infer (the bbox
        the buildings were read in); see :attr:`extents`.
    ground_kind : str
        What ``terrain`` is, for notes: ``"DEM"``, ``"DSM"``, ``"model ground"``
        (CityJSON) or ``"mesh ground"``.
    ground_in_scene : bool
        Whether ``terrain`` is meshed into the scene (False for a ground found
        under meshes, which already hold every obstacle surface).
    canopy : Canopy, optional
        Vegetation placed on the ground (:mod:`geotrack.io.vegetation`).
    foliage : "opaque" or float
        ``"opaque"``: the canopy is a solid layer (``"vegetation"``) of the
        scene. A number ``K`` (1/m): Beer–Lambert foliage, kept out of the
        scene; :meth:`transmittance` gives ``exp(-K L)`` per segment.
    coverage : shapely geometry, optional
        Where the map is known (m, World CRS), replacing the intersection of
        :attr:`extents` (see :attr:`coverage`).

    Attributes
    ----------
    crs : pyproj.CRS
    origin : ndarray of float64, shape (3,)
        Local origin (m) subtracted from all geometry handed to Open3D.
    buildings : GeoDataFrame
        Adds ``ground_m`` (lowest terrain under the footprint, m),
        ``base_m = ground_m + min_height_m`` and ``top_m = ground_m + height_m``
        (m, AMSL when there is a DEM).
        Rows with ``solid == "extruded"`` are extruded into the scene; other
        rows (``"cityjson"``, ``"mesh"``) are the footprints of solids that
        are in :attr:`layers`, kept for sampling, roof heights and plots.
    terrain : Terrain or None
        The ground surface grid, in the scene: the DEM, else the DSM (without a
        DEM), else the ground of a 3-D model; :attr:`ground_kind` says which.
    layers : dict of str to ObstacleLayer
        The obstacle layers in the scene, by part name.
    no_target : tuple of CellMask
    extents : dict of str to shapely geometry
        Where each obstacle source's data is known (m, World CRS), by source:
        ``"buildings"`` (the bbox they were read in when given, else the convex
        hull of every feature read, skipped ones too; for a World built from a
        GeoDataFrame, of the extruded footprints), ``"terrain"`` (valid-data
        extent of the ground grid), one entry per layer (its ``extent``) and
        ``"vegetation"``. The World's :attr:`coverage` is their intersection.
    coverage_given : bool
        Whether :attr:`coverage` was given (``coverage=``) rather than inferred.
    report : LoadReport
    scene : open3d.t.geometry.RaycastingScene
    n_triangles : int
    build_time_s : float
        Wall time (s) to triangulate the buildings and terrain and build the BVH.
    """

    def __init__(
        self,
        buildings: gpd.GeoDataFrame,
        terrain: Terrain | None,
        crs: CRS,
        report: LoadReport,
        *,
        layers: Sequence[ObstacleLayer] = (),
        no_target: Sequence[CellMask] = (),
        extents: Mapping[str, shapely.Geometry] | None = None,
        ground_kind: str = "DEM",
        ground_in_scene: bool = True,
        canopy: Canopy | None = None,
        foliage: Foliage = "opaque",
        coverage: shapely.Geometry | None = None,
    ) -> None:
        if len(buildings) == 0 and terrain is None and not any(len(v) for v in layers):
            raise InputError("no buildings and no DEM: nothing to build a World from")
        self.foliage = parse_foliage(foliage)
        self.canopy = canopy if canopy is not None and len(canopy) else None
        if self.canopy is not None and self.foliage == "opaque":
            layers = [*layers, self.canopy.layer()]
        self.crs = crs
        self.terrain = terrain
        self.report = report
        self.source: WorldSource | None = None  # set by from_files: where it came from
        self.layers: dict[str, ObstacleLayer] = {}
        for layer in layers:
            name, k = layer.name, 2
            while name in self.layers or name in ("buildings", "terrain"):
                name, k = f"{layer.name}{k}", k + 1
            self.layers[name] = layer
        self.no_target = tuple(no_target)
        self.ground_kind = ground_kind if terrain is not None else "plane z = 0"
        self.ground_in_scene = ground_in_scene
        t0 = time.perf_counter()
        buildings = self._with_ground(buildings, terrain, report)
        self.buildings = buildings
        polys = buildings.geometry.values

        boxes = []
        zs = []
        if len(buildings):
            boxes.append(buildings.total_bounds)
            zs += [buildings["base_m"].min(), buildings["top_m"].max()]
        if terrain is not None:
            boxes.append(np.array(terrain.bounds))
            zs += list(terrain.z_range)
        for layer in self.layers.values():
            if len(layer):
                boxes.append(np.array(layer.bounds))
                zs += list(layer.z_range)
        if self.canopy is not None and self.foliage != "opaque":
            boxes.append(np.array(self.canopy.extent.bounds))
            c = self.canopy
            zs += [float(np.min(c.centre[:, 2] - c.radius_z, initial=np.inf))]
            zs += [float(np.max(c.centre[:, 2] + c.radius_z, initial=-np.inf))]
            if len(c.vertices):
                zs += [float(c.vertices[:, 2].min()), float(c.vertices[:, 2].max())]
            zs = [z for z in zs if np.isfinite(z)]
        if not boxes:
            raise InputError("no buildings and no DEM: nothing to build a World from")
        box_array = np.array(boxes)
        self._bounds = (
            float(box_array[:, 0].min()),
            float(box_array[:, 1].min()),
            float(box_array[:, 2].max()),
            float(box_array[:, 3].max()),
        )
        self.origin = np.array(
            [
                (self._bounds[0] + self._bounds[2]) / 2.0,
                (self._bounds[1] + self._bounds[3]) / 2.0,
                (min(zs) + max(zs)) / 2.0,
            ]
        )
        self._z_range = (float(min(zs)), float(max(zs)))
        self._z_top = self._z_range[1] + 1.0
        self.extents = self._source_extents(extents or {})
        if self.canopy is not None:
            self.extents.setdefault("vegetation", self.canopy.extent)
        self.coverage_given = coverage is not None
        known = coverage if coverage is not None else known_area(self.extents.values())
        self._coverage = Coverage(known, self.origin, self._z_range, _EPS32)
        self._to_local = Transformer.from_crs(LONLAT, crs, always_xy=True)
        self._to_lonlat = Transformer.from_crs(crs, LONLAT, always_xy=True)
        lon, lat = self._to_lonlat.transform(*self.origin[:2])
        check_scale(crs, lon, lat, "World CRS")

        self.scene = o3d.t.geometry.RaycastingScene()
        self.n_triangles = 0
        for vertices, triangles in self.mesh_parts().values():
            self.scene.add_triangles(
                o3d.core.Tensor(vertices.astype(np.float32)),
                o3d.core.Tensor(triangles.astype(np.uint32)),
            )
            self.n_triangles += len(triangles)
        # Embree builds its BVH lazily on the first query: force it here.
        self.scene.test_occlusions(o3d.core.Tensor(np.zeros((1, 6), dtype=np.float32)))
        self._foliage_scene = self._crowns = None
        if self.canopy is not None and self.foliage != "opaque":
            self._crowns = crown_boxes(self.canopy, self.origin)
            if len(self.canopy.triangles):
                self._foliage_scene = o3d.t.geometry.RaycastingScene()
                self._foliage_scene.add_triangles(
                    o3d.core.Tensor((self.canopy.vertices - self.origin).astype(np.float32)),
                    o3d.core.Tensor(self.canopy.triangles.astype(np.uint32)),
                )
        self._tree = shapely.STRtree(polys)
        self.build_time_s = time.perf_counter() - t0

        report.kept = len(buildings)
        if not report.height_sources and len(buildings):
            report.height_sources.update(Counter(buildings["height_source"].astype(str)))
        if not any(crs_label(crs, short=True) in note for note in report.notes):
            report.note(f"CRS: {crs_label(crs, short=True)}")
        if terrain is not None:
            ny, nx = terrain.z.shape
            lo, hi = terrain.z_range
            report.note(
                f"{ground_kind} {terrain.source}: {nx} x {ny} nodes at "
                f"{terrain.dx:g} x {terrain.dy:g} m, ground {lo:.1f} to {hi:.1f} m"
            )
        for name, layer in self.layers.items():
            report.note(f"{name} {layer.source}: {len(layer):,} triangles")

    @staticmethod
    def _with_ground(
        buildings: gpd.GeoDataFrame, terrain: Terrain | None, report: LoadReport
    ) -> gpd.GeoDataFrame:
        """``buildings`` with ``ground_m``, ``base_m``, ``top_m`` (m) and ``solid``.

        Rows with a finite ``ground_m`` already (absolute heights, as in
        CityJSON) keep it; a DEM that disagrees with it by more than
        :data:`ABSOLUTE_BASE_TOLERANCE_M` is counted in ``report.warnings``.
        The others stand on the lowest terrain under their footprint (0
        without terrain).
        """
        buildings = buildings.copy()
        n = len(buildings)
        given = (
            buildings["ground_m"].to_numpy(dtype=float)
            if "ground_m" in buildings.columns
            else np.full(n, np.nan)
        )
        absolute = np.isfinite(given)
        ground = np.where(absolute, given, 0.0)
        solid = buildings["solid"].to_numpy() if "solid" in buildings.columns else None
        # Footprints derived from a surface (DSM, meshes) stand on the ground they came from.
        derived = np.isin(solid, ["dsm", "mesh"]) if solid is not None else np.zeros(n, bool)
        if terrain is not None and n:
            under = np.full(n, np.nan)
            ask = ~derived
            under[ask] = terrain.min_under(buildings.geometry.values[ask])
            missing = np.isnan(under) & ~absolute
            if missing.any():
                raise InputError(
                    f"{terrain.source}: DEM does not cover {int(missing.sum())} of {n} buildings"
                )
            ground = np.where(absolute, given, under)
            with np.errstate(invalid="ignore"):
                off = absolute & ask & (np.abs(under - given) > ABSOLUTE_BASE_TOLERANCE_M)
            report.warn(
                f"building base and {terrain.source} disagree by more than "
                f"{ABSOLUTE_BASE_TOLERANCE_M:g} m (heights kept as given)",
                int(off.sum()),
            )
        buildings["ground_m"] = ground
        buildings["base_m"] = ground + buildings["min_height_m"].to_numpy()
        buildings["top_m"] = ground + buildings["height_m"].to_numpy()
        if "solid" not in buildings.columns:
            buildings["solid"] = "extruded"
        buildings["solid"] = buildings["solid"].fillna("extruded").astype(str)
        return buildings

    def _source_extents(self, given: Mapping[str, shapely.Geometry]) -> dict:
        """Known-extent polygon of every obstacle source (see :attr:`extents`)."""
        extents = dict(given)
        if len(self.buildings) and "buildings" not in extents:
            extruded = self.buildings["solid"] == "extruded"
            if extruded.any():
                polys = self.buildings.geometry.values[extruded.to_numpy()]
                extents["buildings"] = shapely.convex_hull(shapely.union_all(polys))
        if self.terrain is not None:
            t = self.terrain
            extents.setdefault("terrain", grid_extent(t.x, t.y, np.isfinite(t.z)))
        for name, layer in self.layers.items():
            extents.setdefault(name, layer.extent)
        return extents

    from_geodataframe = classmethod(from_geodataframe)
    from_files = classmethod(from_files)
    from_source = classmethod(from_source)

    def mesh_parts(self) -> dict[str, tuple[NDArray[np.float64], NDArray[np.int32]]]:
        """The triangles of the scene, by part, relative to :attr:`origin`.

        Returns
        -------
        dict
            ``"buildings"`` (the extruded footprints, when there are any),
            ``"terrain"`` (with a ground grid) and one entry per obstacle layer
            (:attr:`layers`: ``"dsm"``, ``"cityjson"``, ``"mesh"``, ...):
            ``(vertices (V, 3) float64 in m relative to origin, triangles (T, 3)
            vertex indices)``, the exact geometry handed to Embree (before its
            float32 cast).
        """
        parts = {}
        b = self.buildings[self.buildings["solid"] == "extruded"]
        if len(b):
            parts["buildings"] = extrude_footprints(
                b.geometry.values, b["base_m"].to_numpy(), b["top_m"].to_numpy(), self.origin
            )
        if self.terrain is not None and self.ground_in_scene:
            flat_runs = self.ground_kind == "DSM"  # roofs and streets: merge flat cells
            parts["terrain"] = self.terrain.mesh(self.origin, merge_flat=flat_runs)
        for name, layer in self.layers.items():
            if len(layer):
                parts[name] = (layer.vertices - self.origin, layer.triangles)
        return parts

    def __repr__(self) -> str:
        dem = f", {self.ground_kind} {self.terrain.source!r}" if self.terrain is not None else ""
        xmin, ymin, xmax, ymax = self._bounds
        return (
            f"World({len(self.buildings)} buildings{dem}, {crs_label(self.crs, short=True)}, "
            f"{self.n_triangles} triangles, {xmax - xmin:.0f} x {ymax - ymin:.0f} m, "
            f"built in {self.build_time_s:.2f} s)"
        )
