"""Road networks: shortest network distances, samples within a network
distance, and random routes (:class:`RoadNetwork`).

A ground vehicle stays on the roads, so its possible positions after ``t_opt``
seconds are the points of the network within network distance
``r_tgt = t_opt * v_tgt`` of its last position. The graph's nodes are the
line vertices, merged when closer than ``snap_m``; its edges are the line
segments between consecutive vertices, weighted by their length (m). Lines
that cross without a shared vertex (bridges, tunnels) stay unconnected, as in
OpenStreetMap.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely
from scipy.sparse import coo_matrix, csr_matrix
from scipy.sparse.csgraph import connected_components, dijkstra
from scipy.spatial import cKDTree

from geotrack.errors import InputError
from geotrack.limits import MAX_RADIUS_M, check_number

#: Farthest (m) a target may stand from the road network before a road plan refuses it.
ROAD_TOLERANCE_M = 15.0


@dataclass(frozen=True)
class _Reach:
    """Edges and node distances of the network seen from one start point.

    The start point is node ``n_nodes`` (the last one); the edge it lies on is
    replaced by its two halves.
    """

    xy: np.ndarray  # (n_nodes + 1, 2) node positions (m)
    u: np.ndarray  # (E,) edge start nodes
    v: np.ndarray  # (E,) edge end nodes
    length: np.ndarray  # (E,) edge lengths (m)
    dist: np.ndarray  # (n_nodes + 1,) network distance of each node from the start (m)


class RoadNetwork:
    """An undirected road graph in a projected CRS (metres).

    Parameters
    ----------
    node_xy : ndarray (n_nodes, 2)
        Node positions (m).
    edges : ndarray (E, 2) of int
        Node indices of each edge, no self-loops, no duplicates.
    """

    def __init__(self, node_xy: np.ndarray, edges: np.ndarray) -> None:
        self.node_xy = np.asarray(node_xy, dtype=float)
        self.edges = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
        if len(self.edges) == 0:
            raise InputError("roads: no road segment with two distinct vertices")
        d = self.node_xy[self.edges[:, 1]] - self.node_xy[self.edges[:, 0]]
        self.length = np.hypot(d[:, 0], d[:, 1])
        n = len(self.node_xy)
        both = np.concatenate([self.edges, self.edges[:, ::-1]])
        w = np.concatenate([self.length, self.length])
        self.graph: csr_matrix = coo_matrix((w, (both[:, 0], both[:, 1])), shape=(n, n)).tocsr()

    @classmethod
    def from_lines(cls, lines: object, snap_m: float = 0.5) -> RoadNetwork:
        """Build the graph from road lines.

        Parameters
        ----------
        lines : GeoDataFrame, GeoSeries or sequence of shapely geometries
            LineStrings / MultiLineStrings in a projected CRS (m); other
            geometry types are ignored.
        snap_m : float
            Vertices closer than this (m) become one node (their mean).

        Returns
        -------
        RoadNetwork
            The snapped graph, its edges weighted by their length (m).

        Raises
        ------
        InputError
            When the lines hold no segment.
        """
        geoms = np.asarray(getattr(lines, "geometry", lines), dtype=object)
        parts = shapely.get_parts(geoms)
        parts = parts[shapely.get_type_id(parts) == shapely.GeometryType.LINESTRING]
        xy, line = shapely.get_coordinates(parts, return_index=True)
        if len(xy) < 2:
            raise InputError("roads: no LineString with at least two vertices")
        pairs = cKDTree(xy).query_pairs(snap_m, output_type="ndarray")
        m = len(xy)
        adj = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(m, m))
        n_nodes, label = connected_components(adj, directed=False)
        counts = np.bincount(label, minlength=n_nodes)[:, None]
        node_xy = np.zeros((n_nodes, 2))
        np.add.at(node_xy, label, xy)
        node_xy /= counts
        same_line = line[1:] == line[:-1]
        e = np.column_stack([label[:-1][same_line], label[1:][same_line]])
        e = np.sort(e[e[:, 0] != e[:, 1]], axis=1)
        return cls(node_xy, np.unique(e, axis=0))

    @property
    def n_nodes(self) -> int:
        """Number of graph nodes."""
        return len(self.node_xy)

    def snap(self, x: float, y: float) -> tuple[int, float, float]:
        """The edge nearest to a point and the point's position on it.

        Parameters
        ----------
        x, y : float
            Point (m).

        Returns
        -------
        edge : int
            Index of the nearest edge.
        s : float
            Distance (m) along that edge from its first node to the foot point.
        distance : float
            Distance (m) from the point to the edge.
        """
        a = self.node_xy[self.edges[:, 0]]
        d = self.node_xy[self.edges[:, 1]] - a
        t = np.clip(((x - a[:, 0]) * d[:, 0] + (y - a[:, 1]) * d[:, 1]) / self.length**2, 0, 1)
        gap = np.hypot(a[:, 0] + t * d[:, 0] - x, a[:, 1] + t * d[:, 1] - y)
        e = int(np.argmin(gap))
        return e, float(t[e] * self.length[e]), float(gap[e])

    def _reach(self, x: float, y: float, max_dist: float = np.inf) -> _Reach:
        e, s0, _ = self.snap(x, y)
        a, b = self.edges[e]
        d = dijkstra(self.graph, directed=False, indices=[a, b], limit=max_dist)
        dist = np.minimum(s0 + d[0], self.length[e] - s0 + d[1])
        start = self.n_nodes
        p = self.node_xy[a] + (self.node_xy[b] - self.node_xy[a]) * (s0 / self.length[e])
        keep = np.arange(len(self.edges)) != e
        return _Reach(
            xy=np.vstack([self.node_xy, p]),
            u=np.concatenate([self.edges[keep, 0], [a, start]]),
            v=np.concatenate([self.edges[keep, 1], [start, b]]),
            length=np.concatenate([self.length[keep], [s0, self.length[e] - s0]]),
            dist=np.append(dist, 0.0),
        )

    def distances_from(self, x: float, y: float) -> np.ndarray:
        """Network distance (m) of every node from a point snapped onto the network.

        Parameters
        ----------
        x, y : float
            Start point (m); it is moved to the nearest point of the nearest edge.

        Returns
        -------
        ndarray (n_nodes,)
            Shortest-path distances (m); ``inf`` for unreachable nodes.
        """
        return self._reach(x, y).dist[:-1]

    def _reachable(
        self, x: float, y: float, max_dist: float
    ) -> tuple[_Reach, np.ndarray, np.ndarray, np.ndarray]:
        """The network from a start point and the reachable part of each of its edges.

        The part of edge ``(u, v)`` of length ``L`` reachable within ``D`` is
        ``[0, a] ∪ [L - b, L]`` (from ``u``) with ``a = clip(D - d_u, 0, L)``
        and ``b = clip(D - d_v, 0, L)`` — the whole edge when ``a + b ≥ L``.

        Returns
        -------
        reach : _Reach
            The network seen from the start.
        a, b : ndarray (E,)
            Reachable lengths (m) from each edge's ``u`` and ``v`` end.
        whole : ndarray of bool (E,)
            Edges reachable end to end.
        """
        r = self._reach(x, y, max_dist)
        a = np.clip(max_dist - r.dist[r.u], 0.0, r.length)
        b = np.clip(max_dist - r.dist[r.v], 0.0, r.length)
        return r, a, b, a + b >= r.length

    def sample_within(
        self, x: float, y: float, max_dist: float, n: int, rng: np.random.Generator
    ) -> np.ndarray:
        """Points uniform by length on the network within a network distance.

        The points lie on the reachable parts of the edges
        (:meth:`segments_within`).

        Parameters
        ----------
        x, y, max_dist : float
            As :meth:`segments_within`.
        n : int
            Number of points.
        rng : numpy.random.Generator
            Random source.

        Returns
        -------
        ndarray (n, 2)
            Points (m).
        """
        r, ea, eb, whole = self._reachable(x, y, max_dist)
        reach = np.where(whole, r.length, ea + eb)
        total = reach.sum()
        if total <= 0.0:
            return np.repeat(r.xy[-1:], n, axis=0)
        e = rng.choice(len(reach), size=n, p=reach / total)
        s = rng.uniform(0.0, 1.0, n) * reach[e]
        second = ~whole[e] & (s >= ea[e])
        s = np.where(second, r.length[e] - eb[e] + (s - ea[e]), s)
        frac = np.divide(s, r.length[e], out=np.zeros(n), where=r.length[e] > 0)[:, None]
        return r.xy[r.u[e]] + (r.xy[r.v[e]] - r.xy[r.u[e]]) * frac

    def segments_within(self, x: float, y: float, max_dist: float) -> np.ndarray:
        """The parts of the network within a network distance of a point, as segments.

        The support of :meth:`sample_within`: every edge reachable end to end,
        and the reachable pieces at either end of the others.

        Parameters
        ----------
        x, y : float
            Start point (m), snapped onto the network.
        max_dist : float
            Network distance ``D`` (m).

        Returns
        -------
        ndarray (S, 2, 2)
            Segments ``[[x0, y0], [x1, y1]]`` (m), none of zero length.
        """
        r, ea, eb, whole = self._reachable(x, y, max_dist)
        pu, pv = r.xy[r.u], r.xy[r.v]
        unit = np.divide(
            pv - pu, r.length[:, None], out=np.zeros_like(pu), where=r.length[:, None] > 0
        )
        full = np.stack([pu, pv], axis=1)[whole & (r.length > 0)]
        part = ~whole
        from_u = np.stack([pu, pu + unit * ea[:, None]], axis=1)[part & (ea > 0)]
        from_v = np.stack([pv - unit * eb[:, None], pv], axis=1)[part & (eb > 0)]
        return np.concatenate([full, from_u, from_v])

    def check_near(
        self, x: float, y: float, tolerance_m: float = ROAD_TOLERANCE_M, name: str = "roads"
    ) -> float:
        """The distance (m) from a target to the network, refused beyond ``tolerance_m``.

        Parameters
        ----------
        x, y : float
            Target (m).
        tolerance_m : float
            Largest distance allowed (m).
        name : str
            The roads' source, for the message.

        Returns
        -------
        float
            Distance (m) to the nearest edge.

        Raises
        ------
        InputError
            ``tolerance_m`` is not a finite distance in [0, ``MAX_RADIUS_M``], or
            the target is farther than it from every road.
        """
        check_number("road_tolerance_m", tolerance_m, low=0.0, high=MAX_RADIUS_M)
        _, _, gap = self.snap(x, y)
        if gap > tolerance_m:
            raise InputError(
                f"{name}: the target is {gap:.0f} m from the nearest road, more than "
                f"road_tolerance_m = {tolerance_m:g} m (off_road plans for it anyway)",
                params=("road_tolerance_m", "off_road"),
            )
        return gap

    def random_route(
        self,
        start_xy: np.ndarray,
        length_m: float,
        rng: np.random.Generator,
        heading_xy: np.ndarray | None = None,
    ) -> np.ndarray:
        """A random drive along the network from a start point.

        The route leaves the start along its edge in a random direction (with
        ``heading_xy``: the direction along the edge closer to it), then at
        every junction takes a random edge other than the one it arrived on
        (a U-turn only at dead ends), until it has covered ``length_m``.

        Parameters
        ----------
        start_xy : array-like (2,)
            Start (m), snapped onto the network.
        length_m : float
            Length of the route (m).
        rng : numpy.random.Generator
            Random source.
        heading_xy : array-like (2,), optional
            Direction of travel at the start (e.g. an observed velocity); a
            random direction when ``None`` or zero.

        Returns
        -------
        ndarray (M, 2)
            Polyline vertices (m), first = the snapped start; its length is
            ``length_m``.
        """
        e, s0, _ = self.snap(float(start_xy[0]), float(start_xy[1]))
        a, b = self.edges[e]
        start = self.node_xy[a] + (self.node_xy[b] - self.node_xy[a]) * (s0 / self.length[e])
        ab = self.node_xy[b] - self.node_xy[a]
        along = float(np.dot(ab, heading_xy)) if heading_xy is not None else 0.0
        to_b = along > 0 if along != 0 else rng.random() < 0.5
        prev, node, leg = (a, b, self.length[e] - s0) if to_b else (b, a, s0)
        pts = [start]
        left = float(length_m)
        indptr, nbrs, w = self.graph.indptr, self.graph.indices, self.graph.data
        while leg < left:
            pts.append(self.node_xy[node])
            left -= leg
            options = np.arange(indptr[node], indptr[node + 1])
            forward = options[nbrs[options] != prev]
            pick = rng.choice(forward if len(forward) else options)
            prev, node, leg = node, nbrs[pick], w[pick]
        last = pts[-1]
        step = self.node_xy[node] - last
        pts.append(last + step * (left / leg if leg > 0 else 0.0))
        return np.asarray(pts)


def as_network(roads: object) -> RoadNetwork:
    """``roads`` itself when it is a :class:`RoadNetwork`, else the network of its lines.

    Parameters
    ----------
    roads : RoadNetwork, GeoDataFrame, GeoSeries or sequence of shapely geometries
        A network, or road lines (m) for :meth:`RoadNetwork.from_lines`.
    """
    return roads if isinstance(roads, RoadNetwork) else RoadNetwork.from_lines(roads)
