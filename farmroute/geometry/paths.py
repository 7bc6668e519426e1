"""All-pairs shortest paths between entrances and depot/start/end points, and the path geometry.

Dijkstra (scipy.sparse.csgraph) runs once from every source node on the network *without*
corridors. Sources that this leaves cut off from the rest (an island around a hole, reachable
only across the working area) get a second run on the network *with* corridors (working lines
driven without working); those distances are used for every pair that the first run cannot join.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components, dijkstra

from farmroute.geometry.network import EDGE_CORRIDOR, EDGE_VISIBILITY, Network


def _graph(net: Network, with_corridors: bool):
    keep = np.ones(len(net.edge_u), bool) if with_corridors else net.edge_kind != EDGE_CORRIDOR
    u, v, w = net.edge_u[keep], net.edge_v[keep], net.edge_length_m[keep]
    ids = np.flatnonzero(keep)
    # duplicates: keep the shortest (coo->csr would add them up)
    a, c = np.minimum(u, v), np.maximum(u, v)
    order = np.lexsort((w, c, a))
    a, c, w, ids = a[order], c[order], w[order], ids[order]
    first = np.ones(len(a), bool)
    first[1:] = (a[1:] != a[:-1]) | (c[1:] != c[:-1])
    a, c, w, ids = a[first], c[first], w[first], ids[first]
    w = np.maximum(w, 1e-9)  # zero-length edges must stay edges
    n = net.n_nodes
    g = coo_matrix((np.concatenate([w, w]), (np.concatenate([a, c]), np.concatenate([c, a]))), shape=(n, n)).tocsr()
    edge_of = {(int(x), int(y)): int(e) for x, y, e in zip(a, c, ids)}
    return g, edge_of


@dataclass
class NetworkPaths:
    """Shortest paths from every source node (entrances, depot/start/end points)."""

    net: Network
    sources: np.ndarray  # node ids
    row_of: dict  # node id -> row
    dist0: np.ndarray  # (S, V) without corridors
    pred0: np.ndarray
    comp: np.ndarray  # component of each node without corridors
    main: int
    dist1: np.ndarray  # (S1, V) with corridors, for sources outside the main component
    pred1: np.ndarray
    row1_of: dict
    edge_of0: dict
    edge_of1: dict

    @classmethod
    def compute(cls, net: Network) -> NetworkPaths:
        sources = np.unique(np.concatenate([net.entrance_node.reshape(-1), net.point_node]))
        g0, e0 = _graph(net, False)
        dist0, pred0 = dijkstra(g0, directed=False, indices=sources, return_predecessors=True)
        _, comp = connected_components(g0, directed=False)
        # the main component: the one holding the depot/start/end points, else the largest
        point_comps = comp[net.point_node]
        main = int(np.bincount(point_comps if len(point_comps) else comp[sources]).argmax())
        outside = sources[comp[sources] != main]
        g1, e1 = _graph(net, True)
        if len(outside):
            dist1, pred1 = dijkstra(g1, directed=False, indices=outside, return_predecessors=True)
        else:
            dist1 = np.zeros((0, net.n_nodes))
            pred1 = np.zeros((0, net.n_nodes), dtype=np.int32)
        return cls(
            net,
            sources,
            {int(s): k for k, s in enumerate(sources)},
            dist0,
            pred0,
            comp,
            main,
            dist1,
            pred1,
            {int(s): k for k, s in enumerate(outside)},
            e0,
            e1,
        )

    def distances(self, a_nodes: np.ndarray, b_nodes: np.ndarray) -> np.ndarray:
        """Matrix (len(a), len(b)) of shortest distances between source nodes."""
        a_nodes, b_nodes = np.asarray(a_nodes).reshape(-1), np.asarray(b_nodes).reshape(-1)
        rows = np.array([self.row_of[int(x)] for x in a_nodes])
        out = self.dist0[rows][:, b_nodes]
        cross = self.comp[a_nodes][:, None] != self.comp[b_nodes][None, :]
        if cross.any():
            for i, j in zip(*np.nonzero(cross)):
                out[i, j] = self._dist1(int(a_nodes[i]), int(b_nodes[j]))
        return out

    def times(self, a_nodes: np.ndarray, b_nodes: np.ndarray, edge_t: np.ndarray, key) -> np.ndarray:
        """Matrix (len(a), len(b)) of the seconds along the *shortest* paths of :meth:`distances`,
        each edge taking ``edge_t[e]`` (a speed profile's, cached under ``key``)."""
        a_nodes, b_nodes = np.asarray(a_nodes).reshape(-1), np.asarray(b_nodes).reshape(-1)
        t0, t1 = self._tree_times(edge_t, key)
        rows = np.array([self.row_of[int(x)] for x in a_nodes], dtype=np.int64)
        out = t0[rows][:, b_nodes] if len(rows) else np.zeros((0, len(b_nodes)))
        cross = self.comp[a_nodes][:, None] != self.comp[b_nodes][None, :]
        for i, j in zip(*np.nonzero(cross)):
            a, b = int(a_nodes[i]), int(b_nodes[j])
            if a in self.row1_of:
                out[i, j] = t1[self.row1_of[a], b]
            elif b in self.row1_of:
                out[i, j] = t1[self.row1_of[b], a]
            else:
                out[i, j] = np.inf
        return out

    def _tree_times(self, edge_t: np.ndarray, key):
        cache = self.__dict__.setdefault("_times_cache", {})
        if key not in cache:
            cache[key] = (
                _along_tree(self.pred0, self.dist0, self.edge_of0, edge_t),
                _along_tree(self.pred1, self.dist1, self.edge_of1, edge_t),
            )
        return cache[key]

    def _dist1(self, a: int, b: int) -> float:
        if a in self.row1_of:
            return float(self.dist1[self.row1_of[a], b])
        if b in self.row1_of:
            return float(self.dist1[self.row1_of[b], a])
        return float("inf")

    def node_path(self, a: int, b: int) -> list[int]:
        """Nodes of the shortest path from source node ``a`` to node ``b``."""
        if self.comp[a] == self.comp[b]:
            pred, src, tgt = self.pred0[self.row_of[a]], a, b
            flip = False
        elif a in self.row1_of:
            pred, src, tgt, flip = self.pred1[self.row1_of[a]], a, b, False
        elif b in self.row1_of:
            pred, src, tgt, flip = self.pred1[self.row1_of[b]], b, a, True
        else:
            raise ValueError(f"no path between nodes {a} and {b}")
        path = [tgt]
        while path[-1] != src:
            p = int(pred[path[-1]])
            if p < 0:
                raise ValueError(f"no path between nodes {a} and {b}")
            path.append(p)
        path.reverse()
        return path[::-1] if flip else path

    def path_xy(self, a: int, b: int) -> np.ndarray:
        """Coordinates (k, 2) of the shortest path from node ``a`` to node ``b``."""
        nodes = self.node_path(a, b)
        if len(nodes) == 1:
            return self.net.node_xy[[a, a]]
        use1 = self.comp[a] != self.comp[b]
        edge_of = self.edge_of1 if use1 else self.edge_of0
        parts = []
        for x, y in zip(nodes[:-1], nodes[1:]):
            e = edge_of[(min(x, y), max(x, y))]
            parts.append(self.net.edge_geometry(e, reverse=self.net.edge_u[e] != x))
        return np.vstack([parts[0]] + [p[1:] for p in parts[1:]])

    def drawn_edges(self) -> np.ndarray:
        """Edges worth drawing: every road, ring, connector and working-area edge, and of the
        free-travel (visibility) edges those on the shortest paths from the depot/start/end points."""
        net = self.net
        kinds = net.edge_kind
        fixed = np.flatnonzero((kinds != EDGE_VISIBILITY) & (kinds != EDGE_CORRIDOR))
        rows = np.array([self.row_of[int(p)] for p in np.unique(net.point_node)], dtype=int)
        tree = self._tree_edges(self.pred0[rows], self.edge_of0)
        vis = tree[kinds[tree] == EDGE_VISIBILITY] if len(tree) else tree
        return np.union1d(fixed, vis)

    @staticmethod
    def _tree_edges(pred: np.ndarray, edge_of: dict) -> np.ndarray:
        used = set()
        if len(pred):
            r, v = np.nonzero(pred >= 0)
            p = pred[r, v]
            pairs = np.unique(np.stack([np.minimum(p, v), np.maximum(p, v)], axis=1), axis=0)
            used.update(edge_of[(int(x), int(y))] for x, y in pairs)
        return np.array(sorted(used), dtype=np.int64)


def _along_tree(pred: np.ndarray, dist: np.ndarray, edge_of: dict, edge_t: np.ndarray) -> np.ndarray:
    """(S, V): per shortest-path tree (a row of ``pred``), the sum of ``edge_t`` over the tree
    edges from its source to each node (inf where unreachable), by pointer doubling: every
    node adds the sum of its ancestor's stretch and jumps to that ancestor's ancestor, until each
    points at the source (log2 of the tree's depth rounds, all rows at once)."""
    s, v = pred.shape
    if s == 0:
        return np.zeros((0, v))
    pairs = np.array(list(edge_of.keys()), dtype=np.int64).reshape(-1, 2)
    ids = np.fromiter(edge_of.values(), dtype=np.int64, count=len(edge_of))
    keys = pairs[:, 0] * v + pairs[:, 1]
    order = np.argsort(keys)
    keys, ids = keys[order], ids[order]
    has = pred >= 0
    p = np.where(has, pred, np.arange(v)[None, :]).astype(np.int64)
    node = np.broadcast_to(np.arange(v)[None, :], (s, v))
    k = np.minimum(p, node) * v + np.maximum(p, node)
    acc = np.zeros((s, v))
    if len(keys):
        pos = np.clip(np.searchsorted(keys, k[has]), 0, len(keys) - 1)
        acc[has] = edge_t[ids[pos]]
    rows = np.arange(s)[:, None]
    while True:
        nxt = p[rows, p]
        if np.array_equal(nxt, p):
            break
        acc = acc + acc[rows, p]
        p = nxt
    acc[~np.isfinite(dist)] = np.inf
    return acc


def distance_tables(paths: NetworkPaths, start_node: np.ndarray, end_node: np.ndarray):
    """D (N,N,2,2), O (M,N,2), E (M,N,2) in metres along the network (the turns between lines
    are :mod:`farmroute.geometry.turns`')."""
    ent = paths.net.entrance_node  # (N, 2)
    n = len(ent)
    flat = ent.reshape(-1)
    D = np.ascontiguousarray(paths.distances(flat, flat).reshape(n, 2, n, 2).transpose(0, 2, 1, 3))
    O = paths.distances(start_node, flat).reshape(len(start_node), n, 2)
    E = paths.distances(end_node, flat).reshape(len(end_node), n, 2)
    idx = np.arange(n)
    D[idx, idx, 0, 0] = 0.0
    D[idx, idx, 1, 1] = 0.0
    return D, O, E
