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

    def sample_within(
        self, x: float, y: float, max_dist: float, n: int, rng: np.random.Generator
    ) -> np.ndarray:
        """Points uniform by length on the network within a network distance.

        The part of edge ``(u, v)`` of length ``L`` reachable within ``D`` is
        ``[0, a] ∪ [L - b, L]`` (from ``u``) with ``a = clip(D - d_u, 0, L)``
        and ``b = clip(D - d_v, 0, L)`` — the whole edge when ``a + b ≥ L``.

        Parameters
        ----------
        x, y : float
            Start point (m), snapped onto the network.
        max_dist : float
            Network distance ``D`` (m).
        n : int
            Number of points.
        rng : numpy.random.Generator
            Random source.

        Returns
        -------
        ndarray (n, 2)
            Points (m).
        """
        r = self._reach(x, y, max_dist)
        ea = np.clip(max_dist - r.dist[r.u], 0.0, r.length)
        eb = np.clip(max_dist - r.dist[r.v], 0.0, r.length)
        whole = ea + eb >= r.length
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
