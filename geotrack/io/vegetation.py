"""Vegetation: trees, tree rows, woods and 3-D plant covers, opaque or Beer–Lambert foliage.

Sources
-------
* OpenStreetMap (``.osm.pbf`` / ``.osm``, :func:`read_osm_vegetation`):
  ``natural=tree`` nodes, ``natural=tree_row`` ways, ``natural=wood``,
  ``landuse=forest`` and ``natural=scrub`` areas.
* Any GIS layer (:func:`read_vegetation`): points are trees, lines tree rows,
  polygons canopy areas; attributes ``height``, ``diameter_crown`` (or
  ``crown_diameter``), ``circumference`` (trunk, m), ``min_height`` (crown
  base), ``natural`` / ``landuse`` (area kind), read like OSM tags.
* CityJSON ``PlantCover`` / ``SolitaryVegetationObject`` geometry
  (:mod:`geotrack.io.cityjson`), as closed meshes.

Tree crowns (documented defaults)
---------------------------------
A tree is a crown only (a trunk is too thin to hide a vehicle): a spheroid
from ``clearance`` (default :data:`TRUNK_CLEARANCE_M` = 2 m) to ``height``
above the ground, ``crown`` across. ``height``: the ``height`` tag, else
:data:`TREE_HEIGHT_M` (10 m). ``crown``: ``diameter_crown``, else
:data:`CROWN_PER_TRUNK` (25) times the trunk diameter ``circumference / pi``
(the crown-to-stem diameter ratio of common urban broadleaves is about 20-30,
Pretzsch et al. 2015, Urban For. Urban Green. 14, 466-479), else
:data:`TREE_CROWN_M` (6 m); at most the height, at least 1 m. A tree row
places trees one crown apart along its line. Areas are prisms from their
base to their canopy height: ``height`` when tagged, else by kind
(:data:`AREA_DEFAULTS`: wood and forest 20 m on a 2 m base, scrub 3 m from
the ground). How each height and crown was chosen is counted.

Foliage
-------
``"opaque"``: canopies are solids in the World's scene. A number ``K``
(per metre): Beer–Lambert extinction, a line of sight crossing ``L`` metres of
canopy is seen with probability ``exp(-K L)``; the default
:data:`DEFAULT_EXTINCTION_PER_M` = 0.5 / m is ``G * LAD`` with ``G = 0.5``
(spherical leaf-angle distribution, Ross 1981, *The radiation regime and
architecture of plant stands*) and a leaf area density of about
1 m² / m³, typical of leaf-on urban broadleaf crowns (voxel LiDAR
estimates of 0.5-2 m² / m³, Hosoi & Omasa 2006, IEEE TGRS 44(12),
3610-3618); the law is Monsi & Saeki's (1953). ``L`` is exact: analytic
chords for the spheroid crowns (:func:`geotrack.world.canopy.crown_chords`), entry and exit points
from a separate vegetation scene for the area prisms and meshes
(:func:`geotrack.world.canopy.scene_chords`).
"""

from __future__ import annotations

import os
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import geopandas as gpd
import numpy as np
import pandas as pd
import shapely

from geotrack.errors import InputError
from geotrack.io.heights import parse_length_m
from geotrack.io.layers import ObstacleLayer
from geotrack.io.report import LoadReport
from geotrack.limits import budget_note

TREE_HEIGHT_M = 10.0
"""Height (m above ground) of a tree without a usable ``height``."""
TREE_CROWN_M = 6.0
"""Crown diameter (m) of a tree without ``diameter_crown`` or ``circumference``."""
TRUNK_CLEARANCE_M = 2.0
"""Height (m) of the bottom of a crown above the ground."""
CROWN_PER_TRUNK = 25.0
"""Crown diameter / trunk diameter, for a tree with only ``circumference``."""
MIN_CROWN_M = 1.0
"""Smallest crown diameter (m)."""
AREA_DEFAULTS = {"wood": (20.0, 2.0), "forest": (20.0, 2.0), "scrub": (3.0, 0.0)}
"""Canopy (height, base) in m above ground of an area without ``height``, by kind."""
DEFAULT_EXTINCTION_PER_M = 0.5
"""Default Beer–Lambert extinction coefficient ``K`` (1/m) of leaf-on foliage."""
TREE_MESH_SUBDIVISIONS = 2
"""Icosphere subdivisions of a crown's triangle mesh (320 faces, radial error about 1 %)."""

OSM_VEGETATION = {
    ("natural", "tree"): "tree",
    ("natural", "tree_row"): "tree_row",
    ("natural", "wood"): "wood",
    ("landuse", "forest"): "forest",
    ("natural", "scrub"): "scrub",
}
OSM_TAGS = ("natural", "landuse", "height", "diameter_crown", "circumference", "min_height")

Foliage = str | float


def parse_foliage(value: object) -> Foliage:
    """``"opaque"`` or an extinction coefficient ``K`` > 0 (1/m) from ``value``.

    ``"beer-lambert"`` stands for :data:`DEFAULT_EXTINCTION_PER_M`.

    Raises
    ------
    InputError
        Anything else (also NaN, inf, K <= 0).
    """
    if isinstance(value, str) and value.strip().lower() == "opaque":
        return "opaque"
    if isinstance(value, str) and value.strip().lower() == "beer-lambert":
        return DEFAULT_EXTINCTION_PER_M
    try:
        k = float(value)  # type: ignore[arg-type]  # any object; float() says what it rejects
    except (TypeError, ValueError):
        raise InputError(
            f"foliage: expected 'opaque' or an extinction coefficient in 1/m, got {value!r}"
        ) from None
    if not (np.isfinite(k) and k > 0):
        raise InputError(f"foliage: the extinction coefficient must be finite and > 0, got {k}")
    return k


@dataclass
class Vegetation:
    """Vegetation in one projected CRS, heights above the ground.

    Attributes
    ----------
    trees : GeoDataFrame
        Points: ``height_m``, ``crown_m`` (diameter), ``clearance_m`` (crown
        base), ``height_rule``, ``crown_rule``, ``source``.
    areas : GeoDataFrame
        Polygons: ``height_m`` (canopy top), ``base_m`` (canopy bottom),
        ``kind``, ``height_rule``, ``source``.
    meshes : list of ObstacleLayer
        Closed plant volumes with absolute heights (CityJSON).
    """

    trees: gpd.GeoDataFrame
    areas: gpd.GeoDataFrame
    meshes: list[ObstacleLayer] = field(default_factory=list)

    @classmethod
    def empty(cls, crs) -> Vegetation:
        """No vegetation, in ``crs``."""
        text = pd.Series(dtype=object)
        trees = gpd.GeoDataFrame(
            {
                **{c: pd.Series(dtype=float) for c in ("height_m", "crown_m", "clearance_m")},
                **{c: text for c in ("height_rule", "crown_rule", "source")},
            },
            geometry=gpd.GeoSeries([], crs=crs),
        )
        areas = gpd.GeoDataFrame(
            {
                **{c: pd.Series(dtype=float) for c in ("height_m", "base_m")},
                **{c: text for c in ("kind", "height_rule", "source")},
            },
            geometry=gpd.GeoSeries([], crs=crs),
        )
        return cls(trees, areas)

    def extend(self, other: Vegetation) -> Vegetation:
        """Both vegetations together (``other`` reprojected into this one's CRS)."""
        crs = self.trees.crs
        return Vegetation(
            pd.concat([self.trees, other.trees.to_crs(crs)], ignore_index=True),
            pd.concat([self.areas, other.areas.to_crs(crs)], ignore_index=True),
            self.meshes + other.meshes,
        )


def read_osm_vegetation(path: str | os.PathLike, *, report: LoadReport | None = None):
    """Vegetation objects of an OpenStreetMap file (EPSG:4326).

    Parameters
    ----------
    path : path-like
        ``.osm.pbf`` / ``.osm``.
    report : LoadReport, optional
        Unused (the caller counts); kept for the reader signature of
        :func:`geotrack.io.vector`.

    Returns
    -------
    GeoDataFrame
        ``osm_id``, :data:`OSM_TAGS`, ``kind`` and geometry (Point for trees,
        LineString for tree rows, MultiPolygon for areas).
    """
    import osmium

    from geotrack.io.osm import _frame, _objects, _tags

    path = Path(path)
    areas = osmium.filter.TagFilter(
        ("natural", "wood"), ("landuse", "forest"), ("natural", "scrub")
    )
    processor = (
        osmium.FileProcessor(str(path))
        .with_locations()
        .with_areas(areas)
        .with_filter(osmium.filter.KeyFilter("natural", "landuse"))
    )
    factory = osmium.geom.WKBFactory()
    wkb, rows = [], []
    for obj in _objects(path, processor):
        tags = _tags(obj, OSM_TAGS)
        kind = OSM_VEGETATION.get(("natural", tags["natural"])) or OSM_VEGETATION.get(
            ("landuse", tags["landuse"])
        )
        try:
            if obj.is_area() and kind in ("wood", "forest", "scrub"):
                geom, oid = factory.create_multipolygon(obj), f"area/{obj.id}"
            elif obj.is_node() and kind == "tree":
                geom, oid = factory.create_point(obj), f"node/{obj.id}"
            elif obj.is_way() and kind == "tree_row":
                geom, oid = factory.create_linestring(obj), f"way/{obj.id}"
            else:
                continue
        except (osmium.InvalidLocationError, RuntimeError):
            continue
        wkb.append(geom)
        rows.append({"osm_id": oid, **tags, "kind": kind})
    return _frame(wkb, rows, (*OSM_TAGS, "kind"))


def _column(gdf: gpd.GeoDataFrame, names: tuple[str, ...]) -> np.ndarray:
    """Lengths (m) of the first of ``names`` present in ``gdf`` (NaN where missing)."""
    for name in names:
        match = [c for c in gdf.columns if c.lower() == name]
        if match:
            return parse_length_m(gdf[match[0]].to_numpy())
    return np.full(len(gdf), np.nan)


def _usable(value: np.ndarray, low: float = 0.0, high: float = 200.0) -> np.ndarray:
    with np.errstate(invalid="ignore"):
        return np.isfinite(value) & (value > low) & (value <= high)


def vegetation_from_features(
    gdf: gpd.GeoDataFrame, source: str, report: LoadReport, max_trees: int | None = None
) -> Vegetation:
    """Trees and canopy areas from point / line / polygon features (projected CRS).

    Parameters
    ----------
    gdf : GeoDataFrame
        Features in a projected CRS (m) with optional tag-like attributes.
    source : str
        Label of their source (a file name).
    report : LoadReport
        ``vegetation`` (objects by source and kind), ``vegetation_heights``
        (by rule) and ``skipped``.
    max_trees : int, optional
        Most trees (points and the trees of tree rows) to make: more are
        refused before any is made (the caller's memory budget).

    Returns
    -------
    Vegetation
        The trees (a point's one, a tree row's one per crown diameter) and the
        canopy areas of the features, by the rules above; no meshes.

    Raises
    ------
    InputError
        More than ``max_trees`` trees.
    """
    geoms = gdf.geometry.to_numpy()
    kind_col = gdf["kind"].to_numpy() if "kind" in gdf.columns else np.full(len(gdf), None)
    height = _column(gdf, ("height",))
    crown = _column(gdf, ("diameter_crown", "crown_diameter", "crown_m"))
    trunk = _column(gdf, ("circumference",)) / np.pi
    base = _column(gdf, ("min_height", "crown_base"))
    gtype = shapely.get_type_id(geoms)
    point = gtype == shapely.GeometryType.POINT
    line = np.isin(gtype, [shapely.GeometryType.LINESTRING, shapely.GeometryType.MULTILINESTRING])
    poly = np.isin(gtype, [shapely.GeometryType.POLYGON, shapely.GeometryType.MULTIPOLYGON])
    other = ~(point | line | poly) | shapely.is_empty(geoms)
    report.skip(f"vegetation {source}: not a point, line or polygon", int(other.sum()))

    # The crown of every feature's trees (the rule above), then the trees: a point is one,
    # a tree row one per crown diameter along its line (at least one).
    h_ok = _usable(height)
    feature_h = np.where(h_ok, height, TREE_HEIGHT_M)
    c_ok = _usable(crown, 0, 50)
    t_ok = ~c_ok & _usable(trunk, 0, 5)
    feature_c = np.where(c_ok, crown, np.where(t_ok, CROWN_PER_TRUNK * trunk, TREE_CROWN_M))
    feature_c = np.clip(feature_c, MIN_CROWN_M, np.maximum(feature_h, MIN_CROWN_M))
    sel = line & ~other
    lengths = shapely.length(geoms[sel])
    n = np.maximum(np.floor(lengths / feature_c[sel]), 1.0)
    n_trees = int((point & ~other).sum()) + float(n.sum())
    if max_trees is not None and n_trees > max_trees:
        raise InputError(
            f"{source}: {int(n_trees):,} trees (points, and tree rows at one crown "
            f"apart) are more than the {max(max_trees, 0):,} that fit in the memory budget "
            f"{budget_note()}; read a smaller area (bbox) or fewer trees",
            params=("bbox",),
        )
    n = n.astype(int)
    owner = np.repeat(np.flatnonzero(sel), n)
    k = np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n)
    frac = (k + 0.5) / np.repeat(n, n)
    row_points = shapely.line_interpolate_point(geoms[owner], frac, normalized=True)

    tree_idx = np.concatenate([np.flatnonzero(point & ~other), owner])
    tree_geom = np.concatenate([geoms[point & ~other], row_points])
    h_ok, c_ok, t_ok = h_ok[tree_idx], c_ok[tree_idx], t_ok[tree_idx]
    tree_h, tree_c, b = feature_h[tree_idx], feature_c[tree_idx], base[tree_idx]
    clear = np.where(_usable(b, -1e-9, 200) & (b < tree_h), b, TRUNK_CLEARANCE_M)
    clear = np.minimum(clear, 0.5 * tree_h)
    trees = gpd.GeoDataFrame(
        {
            "height_m": tree_h,
            "crown_m": tree_c,
            "clearance_m": clear,
            "height_rule": np.where(h_ok, "height", "default"),
            "crown_rule": np.where(
                c_ok, "diameter_crown", np.where(t_ok, "circumference", "default")
            ),
            "source": source,
        },
        geometry=tree_geom,
        crs=gdf.crs,
    )

    sel = poly & ~other
    kinds = np.array([str(k) if k in AREA_DEFAULTS else "wood" for k in kind_col[sel]], object)
    defaults = np.array([AREA_DEFAULTS[k] for k in kinds]).reshape(-1, 2)
    a_h = height[sel]
    a_ok = _usable(a_h)
    a_base = np.where(_usable(base[sel], -1e-9, 200), base[sel], defaults[:, 1])
    a_top = np.where(a_ok, a_h, defaults[:, 0])
    a_base = np.minimum(a_base, 0.5 * a_top)
    areas = gpd.GeoDataFrame(
        {
            "height_m": a_top,
            "base_m": a_base,
            "kind": kinds,
            "height_rule": np.where(a_ok, "height", "default for " + kinds.astype(str)),
            "source": source,
        },
        geometry=shapely.make_valid(geoms[sel]) if sel.any() else geoms[sel],
        crs=gdf.crs,
    )
    areas = areas[areas.geom_type.isin(["Polygon", "MultiPolygon"])].explode(index_parts=False)
    areas = areas.reset_index(drop=True)

    tree_kind = np.where(np.arange(len(tree_idx)) < int((point & ~other).sum()), "tree", "tree_row")
    for what, count in Counter(tree_kind).items():
        report.vegetation[f"{source}: {what}"] += count
    for what, count in Counter(areas["kind"]).items():
        report.vegetation[f"{source}: {what} area"] += count
    report.vegetation_heights.update(Counter(f"tree height: {r}" for r in trees["height_rule"]))
    report.vegetation_heights.update(Counter(f"tree crown: {r}" for r in trees["crown_rule"]))
    report.vegetation_heights.update(Counter(f"area height: {r}" for r in areas["height_rule"]))
    return Vegetation(trees, areas)


def read_vegetation(
    path: str | os.PathLike,
    *,
    crs: object,
    bbox: tuple[float, float, float, float] | None = None,
    bbox_crs: object = "EPSG:4326",
    report: LoadReport | None = None,
    max_trees: int | None = None,
) -> Vegetation:
    """Vegetation from a GIS file or an OpenStreetMap file, in the projected ``crs``.

    Parameters
    ----------
    path : path-like
        Any vector format GDAL reads, GeoParquet, or ``.osm.pbf`` / ``.osm``.
    crs : CRS-like
        Projected CRS of the result (the World CRS); also that of a file
        without a CRS.
    bbox : (west, south, east, north), optional
        Read only the features intersecting this box (in ``bbox_crs``).
    bbox_crs : CRS-like
        CRS of ``bbox``.
    report : LoadReport, optional
        ``sources``, ``vegetation``, ``vegetation_heights``, ``skipped``.
    max_trees : int, optional
        Most trees to make (:func:`vegetation_from_features`).

    Returns
    -------
    Vegetation
        As :func:`vegetation_from_features`.

    Raises
    ------
    InputError
        Missing or unreadable file, no CRS, no features, more than ``max_trees`` trees.
    """
    from geotrack.io.vector import read_in_crs

    report = report if report is not None else LoadReport()
    path, features = read_in_crs(
        path, crs, read_osm_vegetation, report, bbox=bbox, bbox_crs=bbox_crs
    )
    if "kind" not in features.columns:
        kinds: list[str | None] = [None] * len(features)
        for key in ("natural", "landuse"):
            col = [c for c in features.columns if c.lower() == key]
            if col:
                values = features[col[0]].astype(str).to_numpy()
                kinds = [
                    OSM_VEGETATION.get((key, v)) or k for v, k in zip(values, kinds, strict=True)
                ]
        features["kind"] = kinds
    return vegetation_from_features(features, Path(path).name, report, max_trees)
