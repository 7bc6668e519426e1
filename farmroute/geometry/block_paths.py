"""Shortest paths on large farms (issue 19): exact inside each plot, through access nodes between.

Dijkstra from every entrance (:class:`~farmroute.geometry.paths.NetworkPaths`) costs one run over
the whole network per entrance: on a 4,000-line farm, minutes and gigabytes. Here the network's
nodes are grouped by the plot they lie in (``Network.node_group``), and:

- **inside a plot** the distances are exact on the plot's own part of the network (its rings,
  edges, corners and the straight edges between them), by Dijkstra over that part alone;
- **between plots** a path leaves its plot through one of the plot's *access* nodes (the nodes
  with an edge out of the plot; where there are more than ``ACCESS_MAX``, the corners and roads'
  connectors first, then entrances evenly), runs over the whole network to an access node of the
  other plot (Dijkstra from every access node), and on inside that plot;
- **next door**, a path may also take one straight edge between two plots directly: from the
  entrance itself to a node of the other plot and on inside it, or along its own plot to an
  edge's end and across to the entrance;
- the depot, start and end points (and any node in no plot) have their own exact run.

Each distance is the length of a path this module draws (:meth:`BlockPaths.node_path`), so
plans stay honest: at worst a transfer between plots is somewhat longer than the network's
shortest (docs/PROBLEM.md "Large farms"). The interface is :class:`NetworkPaths`'.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components, dijkstra

from farmroute.geometry.network import EDGE_CORRIDOR, EDGE_VISIBILITY, Network
from farmroute.geometry.paths import NetworkPaths, _along_tree, _graph

BLOCK_MIN_SOURCES = 1600  # from this many source nodes on, the block paths (fewer: exact, dense)
ACCESS_MAX = 12  # access nodes per plot at most


def shortest_paths(net: Network, block_min_sources: int | None = None):
    """The network's shortest paths: exact (:class:`NetworkPaths`) below ``block_min_sources``
    sources (default BLOCK_MIN_SOURCES), else :class:`BlockPaths`."""
    if block_min_sources is None:
        block_min_sources = BLOCK_MIN_SOURCES
    n_src = len(np.unique(np.concatenate([net.entrance_node.reshape(-1), net.point_node])))
    if n_src < block_min_sources or len(net.node_group) != net.n_nodes or (net.node_group < 0).all():
        return NetworkPaths.compute(net)
    return BlockPaths.compute(net)


@dataclass
class _Local:
    """One plot's part of the network: its nodes, their exact distances over that part (without
    corridors where that joins them, else with), the predecessors, and the access nodes (local
    indices)."""

    nodes: np.ndarray
    dist: np.ndarray
    pred0: np.ndarray
    pred1: np.ndarray
    use1: np.ndarray
    access: np.ndarray
    edge_of0: dict
    edge_of1: dict


def _edge_ids(net: Network, with_corridors: bool, n: int) -> csr_matrix:
    """Sparse (V, V) of edge id + 1 of the shortest edge between two nodes (as :func:`_graph`)."""
    _, edge_of = _graph(net, with_corridors)
    if not edge_of:
        return csr_matrix((n, n), dtype=np.int64)
    ab = np.array(list(edge_of.keys()), dtype=np.int64)
    ids = np.fromiter(edge_of.values(), dtype=np.int64, count=len(edge_of)) + 1
    return csr_matrix((np.r_[ids, ids], (np.r_[ab[:, 0], ab[:, 1]], np.r_[ab[:, 1], ab[:, 0]])), shape=(n, n))


def _local_edge_of(eid: csr_matrix, nodes: np.ndarray) -> dict:
    sub = eid[nodes][:, nodes].tocoo()
    keep = sub.row < sub.col
    return {(int(a), int(b)): int(e) - 1 for a, b, e in zip(sub.row[keep], sub.col[keep], sub.data[keep])}


def _access(nodes: np.ndarray, boundary: np.ndarray, is_source: np.ndarray) -> np.ndarray:
    """Local indices of a plot's access nodes among its boundary nodes (module docstring)."""
    loc = np.flatnonzero(np.isin(nodes, boundary))
    if len(loc) <= ACCESS_MAX:
        return loc
    hubs, ents = loc[~is_source[nodes[loc]]], loc[is_source[nodes[loc]]]
    if len(hubs) >= ACCESS_MAX:
        return hubs[np.linspace(0, len(hubs) - 1, ACCESS_MAX).round().astype(int)]
    extra = ents[np.linspace(0, len(ents) - 1, ACCESS_MAX - len(hubs)).round().astype(int)] if len(ents) else ents
    return np.union1d(hubs, extra)


@dataclass
class BlockPaths:
    """Shortest paths by blocks (module docstring); the interface is :class:`NetworkPaths`'."""

    net: Network
    group: np.ndarray  # (V,) plot of each node, -1 none (a row of its own)
    local: dict  # plot -> _Local
    loc_of: np.ndarray  # (V,) index of a node in its plot's part
    rows: np.ndarray  # nodes with an exact run over the whole network: the ungrouped sources
    row_of: np.ndarray  # (V,) their row, -1
    gdist: np.ndarray  # (R, V)
    gpred: np.ndarray
    guse1: np.ndarray  # (R,) the run is with corridors (its node is outside the main component)
    edge_of0: dict
    edge_of1: dict
    cross: np.ndarray  # (C, 3) straight edges between two plots: u, v (both ways), edge id
    over: _Overlay  # the runs between access nodes

    @classmethod
    def compute(cls, net: Network) -> BlockPaths:
        v = net.n_nodes
        group = np.asarray(net.node_group, dtype=np.int64)
        g0, e0 = _graph(net, False)
        g1, e1 = _graph(net, True)
        eid0, eid1 = _edge_ids(net, False, v), _edge_ids(net, True, v)
        is_source = np.zeros(v, bool)
        is_source[np.concatenate([net.entrance_node.reshape(-1), net.point_node])] = True
        u_, w_ = net.edge_u, net.edge_v
        out_edge = (group[u_] != group[w_]) & (net.edge_kind != EDGE_CORRIDOR)
        boundary = np.unique(np.concatenate([u_[out_edge], w_[out_edge]]))
        local, loc_of = {}, np.full(v, -1, dtype=np.int64)
        for g in np.unique(group[group >= 0]):
            nodes = np.flatnonzero(group == g)
            loc_of[nodes] = np.arange(len(nodes))
            local[int(g)] = _local_part(g0, g1, eid0, eid1, nodes, _access(nodes, boundary, is_source))
        rows = np.flatnonzero(is_source & (group < 0))
        _, comp = connected_components(g0, directed=False)
        pts = comp[net.point_node]
        main = int(np.bincount(pts if len(pts) else comp[rows]).argmax())
        guse1 = comp[rows] != main
        gdist = np.empty((len(rows), v))
        gpred = np.empty((len(rows), v), dtype=np.int32)
        for use1, g in ((False, g0), (True, g1)):
            sel = np.flatnonzero(guse1 == use1)
            if len(sel):
                gdist[sel], gpred[sel] = dijkstra(g, directed=False, indices=rows[sel], return_predecessors=True)
        row_of = np.full(v, -1, dtype=np.int64)
        row_of[rows] = np.arange(len(rows))
        straight = np.flatnonzero(out_edge & (group[u_] >= 0) & (group[w_] >= 0))
        cross = np.vstack(
            [
                np.stack([u_[straight], w_[straight], straight], axis=1),
                np.stack([w_[straight], u_[straight], straight], axis=1),
            ]
        )
        cross = cross[np.lexsort((cross[:, 2], cross[:, 1], cross[:, 0]))]  # by first node (ties: fixed)
        over = _Overlay.build(net, group, local, loc_of)
        return cls(net, group, local, loc_of, rows, row_of, gdist, gpred, guse1, e0, e1, cross, over)

    # -- tables -------------------------------------------------------------------------------

    def distances(self, a_nodes: np.ndarray, b_nodes: np.ndarray) -> np.ndarray:
        """Matrix (len(a), len(b)) of the distances between source nodes (module docstring)."""
        return self._table(np.asarray(a_nodes).reshape(-1), np.asarray(b_nodes).reshape(-1), None)[0]

    def times(self, a_nodes: np.ndarray, b_nodes: np.ndarray, edge_t: np.ndarray, key) -> np.ndarray:
        """Matrix (len(a), len(b)) of the seconds along the paths of :meth:`distances`, each edge
        taking ``edge_t[e]`` (a speed profile's, cached under ``key``)."""
        tt = self._time_tables(edge_t, key)
        return self._table(np.asarray(a_nodes).reshape(-1), np.asarray(b_nodes).reshape(-1), tt)[1]

    def _time_tables(self, edge_t: np.ndarray, key):
        cache = self.__dict__.setdefault("_times_cache", {})
        if key not in cache:
            tg = np.empty_like(self.gdist)
            for use1, eo in ((False, self.edge_of0), (True, self.edge_of1)):
                sel = np.flatnonzero(self.guse1 == use1)
                if len(sel):
                    tg[sel] = _along_tree(self.gpred[sel], self.gdist[sel], eo, edge_t)
            tl = {}
            for g, lc in self.local.items():
                t0 = _along_tree(lc.pred0, np.where(lc.use1, np.inf, lc.dist), lc.edge_of0, edge_t)
                t1 = _along_tree(lc.pred1, lc.dist, lc.edge_of1, edge_t)
                tl[g] = np.where(lc.use1, t1, t0)
            cache[key] = (tg, tl, edge_t, self.over.times(tl, edge_t, self.group, self.loc_of))
        return cache[key]

    def _access_table(self, tt):
        """All access nodes (A,), their plot, and the (A, A) distances (and seconds) between them
        (cached: replan asks for one pair at a time)."""
        cache = self.__dict__.setdefault("_access_cache", {})
        key = id(tt) if tt is not None else None
        if key not in cache:
            cache[key] = (tt, self._access_table_of(tt))  # tt kept: its id stays its own
        return cache[key][1]

    def _access_table_of(self, tt):
        nodes = np.concatenate([lc.nodes[lc.access] for lc in self.local.values()])
        rows, cols = self.over.row_of[nodes], self.over.col_of[nodes]
        d = self.over.dist[np.ix_(rows, cols)]
        t = tt[3][np.ix_(rows, cols)] if tt is not None else None
        flip = d.T < d  # from the other end's run (a run with corridors reaches further)
        d = np.where(flip, d.T, d)
        if t is not None:
            t = np.where(flip, t.T, t)
        acc_group = self.group[nodes]
        return nodes, acc_group, d, t, {int(g): np.flatnonzero(acc_group == g) for g in self.local}

    def _table(self, a: np.ndarray, b: np.ndarray, tt):
        """(distances, seconds or None) between nodes ``a`` and ``b``: the best of the candidates
        of the module docstring (the first offered of the shortest). Worked out with ``a`` and
        ``b`` sorted by plot, so that each plot's rows and columns are one slice."""
        pa, pb = np.argsort(self.group[a], kind="stable"), np.argsort(self.group[b], kind="stable")
        a, b = a[pa], b[pb]
        best = _Best(len(a), len(b), tt is not None)
        ra, rb = self.row_of[a], self.row_of[b]
        ia, jb = np.flatnonzero(ra >= 0), np.flatnonzero(rb >= 0)
        if len(ia):  # exact runs from a
            best.offer(ia, slice(None), self.gdist[ra[ia]][:, b], tt[0][ra[ia]][:, b] if tt else None)
        if len(jb):  # exact runs from b, read backwards
            best.offer(slice(None), jb, self.gdist[rb[jb]][:, a].T, tt[0][rb[jb]][:, a].T if tt else None)
        ga, gb = self.group[a], self.group[b]
        if (ga >= 0).any() and (gb >= 0).any():
            self._grouped(a, b, ga, gb, tt, best)
        ua, ub = np.argsort(pa), np.argsort(pb)
        same_a, same_b = np.array_equal(pa, np.arange(len(pa))), np.array_equal(pb, np.arange(len(pb)))
        out = []
        for m in (best.d, best.t):
            if m is not None and not same_a:
                m = m[ua]
            if m is not None and not same_b:
                m = m[:, ub]
            out.append(m)
        return out[0], out[1]

    def _grouped(self, a, b, ga, gb, tt, best: _Best) -> None:
        acc_nodes, _, G, GT, acc_at = self._access_table(tt)
        sa, sb = _runs(ga), _runs(gb)
        off = int(np.searchsorted(ga, 0))  # the grouped rows of a (ungrouped sort first)
        H = np.full((len(a) - off, len(acc_nodes)), np.inf)
        HT = np.full_like(H, np.inf) if tt else None
        for P, sl in sa.items():
            lp = self.local[P]
            al = self.loc_of[a[sl]]
            tl = tt[1][P] if tt else None
            if P in sb:  # inside the plot
                bl = self.loc_of[b[sb[P]]]
                best.offer(sl, sb[P], lp.dist[np.ix_(al, bl)], tl[np.ix_(al, bl)] if tt else None)
            xi, x = acc_at[P], lp.access  # out through an access node of the plot: the first best
            cand = lp.dist[al][:, x].T[:, :, None] + G[xi][:, None, :]
            tc = tl[al][:, x].T[:, :, None] + GT[xi][:, None, :] if tt else None
            H[sl.start - off : sl.stop - off], ht = _first_best(cand, tc)
            if tt:
                HT[sl.start - off : sl.stop - off] = ht
        rows = slice(off, len(a))
        for Q, sl in sb.items():
            lq = self.local[Q]
            bl = self.loc_of[b[sl]]
            yi, y = acc_at[Q], lq.access  # in through an access node of the plot: the first best
            cand = H[:, yi].T[:, :, None] + lq.dist[y][:, bl][:, None, :]
            tc = HT[:, yi].T[:, :, None] + tt[1][Q][y][:, bl][:, None, :] if tt else None
            best.offer(rows, sl, *_first_best(cand, tc))
        self._next_door(a, b, ga, gb, tt, best)

    def _next_door(self, a, b, ga, gb, tt, best: _Best) -> None:
        """Candidates with one straight edge between two plots, at the entrance's own end."""
        v = self.net.n_nodes
        pos_a, pos_b = np.full(v, -1), np.full(v, -1)
        pos_a[a], pos_b[b] = np.arange(len(a)), np.arange(len(b))
        for side in (0, 1):
            # 0: from a across an edge at it, on inside the far end's plot to b; 1: from a inside
            # its plot to the far end of an edge at b, across to b (the table holds every edge
            # both ways, sorted by its first node: the edges at a's nodes, or at b's)
            sel = self._cross_at(a if side == 0 else b)
            u, far, e = self.cross[sel, 0], self.cross[sel, 1], self.cross[sel, 2]
            length = self.net.edge_length_m[e]
            et = tt[2][e] if tt else None
            for g in np.unique(self.group[far]):
                lc = self.local[int(g)]
                k = np.flatnonzero(self.group[far] == g)
                tl = tt[1][int(g)] if tt else None
                other = np.flatnonzero((gb if side == 0 else ga) == g)
                if not len(other):
                    continue
                ol = self.loc_of[(b if side == 0 else a)[other]]
                fl = self.loc_of[far[k]]
                # inside the plot along the tree of the path's own first node (ties in length
                # may differ in time): the far end's for side 0, the entrance's for side 1
                ld = lc.dist[np.ix_(fl, ol)] if side == 0 else lc.dist[np.ix_(ol, fl)].T
                cand = length[k][:, None] + ld
                if tt:
                    lt = tl[np.ix_(fl, ol)] if side == 0 else tl[np.ix_(ol, fl)].T
                    tc = et[k][:, None] + lt
                else:
                    tc = None
                rows = pos_a[u[k]] if side == 0 else pos_b[u[k]]
                r, cd, ct = _min_rows(rows, cand, tc)
                if side == 0:
                    best.offer(r, other, cd, ct)
                else:
                    best.offer(other, r, cd.T, ct.T if tt else None)

    def _cross_at(self, nodes: np.ndarray) -> np.ndarray:
        """Rows of ``cross`` whose first node is one of ``nodes`` (both ways round: every edge at them)."""
        first = self.cross[:, 0]
        if len(nodes) * 20 > len(first):
            return np.flatnonzero(np.isin(first, nodes))
        lo, hi = np.searchsorted(first, nodes, "left"), np.searchsorted(first, nodes, "right")
        return np.concatenate([np.arange(x, y) for x, y in zip(lo, hi)]) if len(nodes) else np.zeros(0, np.int64)

    # -- paths --------------------------------------------------------------------------------

    def _candidates(self, a: int, b: int):
        """Every candidate path between nodes ``a`` and ``b`` as (distance, pieces), each piece
        (kind, x, y): "row" the exact run from x to y, "local" inside a plot, "edge" one edge id."""
        out = []
        if self.row_of[a] >= 0:
            out.append((self.gdist[self.row_of[a], b], [("row", a, b)]))
        if self.row_of[b] >= 0:
            out.append((self.gdist[self.row_of[b], a], [("rev", b, a)]))
        P, Q = int(self.group[a]), int(self.group[b])
        if P < 0 or Q < 0:
            return out
        lp, lq = self.local[P], self.local[Q]
        al, bl = self.loc_of[a], self.loc_of[b]
        if P == Q:
            out.append((lp.dist[al, bl], [("local", a, b)]))
        for y in lq.access:  # as the tables: per entry node, the first best exit, then the sum
            yn = int(lq.nodes[y])
            best = None
            for x in lp.access:
                xn = int(lp.nodes[x])
                there, back = self.over.between(xn, yn), self.over.between(yn, xn)
                h = lp.dist[al, x] + min(there, back)
                if best is None or h < best[0]:
                    best = (h, ("over", xn, yn) if there <= back else ("orev", yn, xn), xn)
            if best is not None:
                h, mid, xn = best
                out.append((h + lq.dist[y, bl], [("local", a, xn), mid, ("local", yn, b)]))
        u, w, e = self.cross.T
        length = self.net.edge_length_m
        for k in np.flatnonzero((u == a) & (self.group[w] == Q)):
            out.append(
                (length[e[k]] + lq.dist[self.loc_of[w[k]], bl], [("edge", a, int(w[k])), ("local", int(w[k]), b)])
            )
        for k in np.flatnonzero((u == b) & (self.group[w] == P)):  # as the table: the edges at b
            out.append(
                (length[e[k]] + lp.dist[al, self.loc_of[w[k]]], [("local", a, int(w[k])), ("edge", int(w[k]), b)])
            )
        return out

    def _steps(self, kind: str, x: int, y: int) -> list[tuple[int, int, bool]]:
        """The (node, next node, with corridors) steps of one piece of a path."""
        if kind == "edge":
            return [(x, y, False)]
        if kind in ("over", "orev"):
            steps = []
            nodes = self.over.walk(x, y)
            for p_, q_ in zip(nodes[:-1], nodes[1:]):
                g = self.group[p_]
                if g >= 0 and g == self.group[q_]:  # a clique edge: inside the plot, from the lower id
                    lo, hi = min(p_, q_), max(p_, q_)
                    piece = self._steps("local", lo, hi)
                    steps += piece if lo == p_ else [(b_, a_, f) for a_, b_, f in reversed(piece)]
                else:
                    steps.append((p_, q_, False))
            return steps if kind == "over" else [(q, p, f) for p, q, f in reversed(steps)]
        if kind in ("row", "rev"):
            src, tgt = (x, y)
            r = self.row_of[src]
            nodes = _walk(self.gpred[r], src, tgt)
            use1 = bool(self.guse1[r])
            steps = [(p, q, use1) for p, q in zip(nodes[:-1], nodes[1:])]
            return steps if kind == "row" else [(q, p, f) for p, q, f in reversed(steps)]
        lc = self.local[int(self.group[x])]
        i, j = self.loc_of[x], self.loc_of[y]
        use1 = bool(lc.use1[i, j])
        loc = _walk((lc.pred1 if use1 else lc.pred0)[i], i, j)
        return [(int(lc.nodes[p]), int(lc.nodes[q]), use1) for p, q in zip(loc[:-1], loc[1:])]

    def _best_steps(self, a: int, b: int) -> list[tuple[int, int, bool]]:
        cands = self._candidates(a, b)
        if a == b:
            return []
        if not cands or not np.isfinite(min(c[0] for c in cands)):
            raise ValueError(f"no path between nodes {a} and {b}")
        _, pieces = min(cands, key=lambda c: c[0])  # the first of the shortest, as the tables
        return [s for piece in pieces for s in self._steps(*piece)]

    def node_path(self, a: int, b: int) -> list[int]:
        """Nodes of the path from source node ``a`` to node ``b`` (its length is the distance)."""
        steps = self._best_steps(int(a), int(b))
        return [int(a)] + [q for _, q, _ in steps]

    def path_xy(self, a: int, b: int) -> np.ndarray:
        """Coordinates (k, 2) of the path from node ``a`` to node ``b``."""
        steps = self._best_steps(int(a), int(b))
        if not steps:
            return self.net.node_xy[[a, a]]
        parts = []
        for x, y, use1 in steps:
            e = (self.edge_of1 if use1 else self.edge_of0)[(min(x, y), max(x, y))]
            parts.append(self.net.edge_geometry(e, reverse=self.net.edge_u[e] != x))
        return np.vstack([parts[0]] + [p[1:] for p in parts[1:]])

    def drawn_edges(self) -> np.ndarray:
        """As :meth:`NetworkPaths.drawn_edges`: the fixed edges and the visibility edges on the
        exact runs from the depot/start/end points."""
        kinds = self.net.edge_kind
        fixed = np.flatnonzero((kinds != EDGE_VISIBILITY) & (kinds != EDGE_CORRIDOR))
        rows = self.row_of[np.unique(self.net.point_node)]
        rows = rows[rows >= 0]
        tree = NetworkPaths._tree_edges(self.gpred[rows], self.edge_of0)
        vis = tree[kinds[tree] == EDGE_VISIBILITY] if len(tree) else tree
        return np.union1d(fixed, vis)


def _first_best(d: np.ndarray, t):
    """Over the first axis of ``d`` (and ``t``): the least, and the seconds of its first."""
    if t is None:
        return d.min(axis=0), None
    k = np.argmin(d, axis=0)[None]
    return np.take_along_axis(d, k, axis=0)[0], np.take_along_axis(t, k, axis=0)[0]


def _runs(groups: np.ndarray) -> dict:
    """Plot -> slice of its run in ``groups`` (sorted; -1, no plot, left out)."""
    g, start, count = np.unique(groups, return_index=True, return_counts=True)
    return {int(x): slice(int(s0), int(s0 + c)) for x, s0, c in zip(g, start, count) if x >= 0}


def _walk(pred: np.ndarray, src: int, tgt: int) -> list[int]:
    path = [int(tgt)]
    while path[-1] != src:
        p = int(pred[path[-1]])
        if p < 0:
            raise ValueError(f"no path between nodes {src} and {tgt}")
        path.append(p)
    return path[::-1]


def _local_part(g0, g1, eid0, eid1, nodes: np.ndarray, access: np.ndarray) -> _Local:
    """Dijkstra over one plot's part of the network from each of its nodes: without corridors,
    and with them for the pairs that only they join."""
    d0, p0 = dijkstra(g0[nodes][:, nodes], directed=False, return_predecessors=True)
    d1, p1 = dijkstra(g1[nodes][:, nodes], directed=False, return_predecessors=True)
    use1 = ~np.isfinite(d0) & np.isfinite(d1)
    return _Local(
        nodes, np.where(use1, d1, d0), p0, p1, use1, access, _local_edge_of(eid0, nodes), _local_edge_of(eid1, nodes)
    )


class _Best:
    """The best (distance, then seconds) of the candidates offered per pair."""

    def __init__(self, n: int, m: int, timed: bool):
        self.d = np.full((n, m), np.inf)
        self.t = np.full((n, m), np.inf) if timed else None

    def offer(self, rows, cols, d: np.ndarray, t: np.ndarray | None) -> None:
        idx = np.ix_(rows, cols) if not isinstance(rows, slice) and not isinstance(cols, slice) else (rows, cols)
        bd = self.d[idx]
        bt = self.t[idx] if self.t is not None else None
        _take(bd, bt, d, t)
        self.d[idx] = bd
        if self.t is not None:
            self.t[idx] = bt


def _take(bd: np.ndarray, bt, d: np.ndarray, t) -> None:
    """In place: where ``d`` is shorter than ``bd``, take it (and its seconds ``t``). A tie keeps
    the candidate offered first: the order of :meth:`BlockPaths._candidates`, so the seconds are
    those of the path drawn."""
    if bt is None:
        np.minimum(bd, d, out=bd)
        return
    better = d < bd
    np.copyto(bt, t, where=better)
    np.copyto(bd, d, where=better)


def _min_rows(rows: np.ndarray, d: np.ndarray, t):
    """Rows of ``d`` (and ``t``) that share a row index reduced to their best: (rows, d, t)."""
    order = np.argsort(rows, kind="stable")
    rows, d = rows[order], d[order]
    start = np.flatnonzero(np.r_[True, rows[1:] != rows[:-1]])
    dm = np.minimum.reduceat(d, start, axis=0)
    tm = None
    if t is not None:  # the seconds of the first of the shortest (the order of the candidates)
        t = t[order]
        counts = np.diff(np.r_[start, len(rows)])
        at = np.where(d == np.repeat(dm, counts, axis=0), np.arange(len(rows))[:, None], len(rows))
        tm = np.take_along_axis(t, np.minimum.reduceat(at, start, axis=0), axis=0)
    return rows[start], dm, tm


@dataclass
class _Overlay:
    """The graph of the access nodes and the nodes in no plot: the network's edges between them
    (not inside one plot; no corridors), and between two access nodes of one plot an edge as
    long as the path inside the plot. Dijkstra runs over it from every access node."""

    nodes: np.ndarray  # (O,) network node of each overlay node
    col_of: np.ndarray  # (V,) overlay index of a node, -1
    row_of: np.ndarray  # (V,) row of an access node's run, -1
    dist: np.ndarray  # (A, O)
    pred: np.ndarray
    pairs: np.ndarray  # (K, 2) overlay indices (lo, hi) of each overlay edge
    edge: np.ndarray  # (K,) the network edge, or -1 for a path inside a plot

    @classmethod
    def build(cls, net: Network, group: np.ndarray, local: dict, loc_of: np.ndarray) -> _Overlay:
        v = net.n_nodes
        access = np.concatenate([lc.nodes[lc.access] for lc in local.values()]) if local else np.zeros(0, int)
        nodes = np.union1d(access, np.flatnonzero(group < 0))
        col_of = np.full(v, -1, dtype=np.int64)
        col_of[nodes] = np.arange(len(nodes))
        u, w = net.edge_u, net.edge_v
        keep = (net.edge_kind != EDGE_CORRIDOR) & (col_of[u] >= 0) & (col_of[w] >= 0)
        keep &= (group[u] != group[w]) | (group[u] < 0)
        e = np.flatnonzero(keep)
        lo, hi = np.minimum(col_of[u[e]], col_of[w[e]]), np.maximum(col_of[u[e]], col_of[w[e]])
        pairs, edge, length = [np.stack([lo, hi], axis=1)], [e], [net.edge_length_m[e]]
        for lc in local.values():
            an = np.sort(lc.nodes[lc.access])
            i, j = np.triu_indices(len(an), k=1)
            pairs.append(np.stack([col_of[an[i]], col_of[an[j]]], axis=1))
            edge.append(np.full(len(i), -1, dtype=np.int64))
            length.append(lc.dist[loc_of[an[i]], loc_of[an[j]]])
        pairs, edge, length = np.vstack(pairs), np.concatenate(edge), np.concatenate(length)
        fin = np.isfinite(length) & (pairs[:, 0] != pairs[:, 1])
        pairs, edge, length = pairs[fin], edge[fin], length[fin]
        order = np.lexsort((length, pairs[:, 1], pairs[:, 0]))  # duplicates: the shortest
        pairs, edge, length = pairs[order], edge[order], length[order]
        first = np.r_[True, (pairs[1:] != pairs[:-1]).any(axis=1)] if len(pairs) else np.zeros(0, bool)
        pairs, edge, length = pairs[first], edge[first], np.maximum(length[first], 1e-9)
        n = len(nodes)
        g = csr_matrix(
            (np.r_[length, length], (np.r_[pairs[:, 0], pairs[:, 1]], np.r_[pairs[:, 1], pairs[:, 0]])), shape=(n, n)
        )
        rows = col_of[access]
        dist, pred = dijkstra(g, directed=False, indices=rows, return_predecessors=True)
        row_of = np.full(v, -1, dtype=np.int64)
        row_of[access] = np.arange(len(access))
        return cls(nodes, col_of, row_of, dist.reshape(len(rows), n), pred.reshape(len(rows), n), pairs, edge)

    def between(self, x: int, y: int) -> float:
        """Length of the run from access node ``x`` to node ``y``."""
        return float(self.dist[self.row_of[x], self.col_of[y]])

    def walk(self, x: int, y: int) -> list[int]:
        """Network nodes of the overlay path from access node ``x`` to node ``y``."""
        path = _walk(self.pred[self.row_of[x]], int(self.col_of[x]), int(self.col_of[y]))
        return [int(self.nodes[k]) for k in path]

    def times(self, tl: dict, edge_t: np.ndarray, group: np.ndarray, loc_of: np.ndarray) -> np.ndarray:
        """(A, O) seconds along the runs: a network edge takes ``edge_t``, a path inside a plot
        the plot's seconds ``tl`` from its lower node id (the columns follow the node ids)."""
        a, b = self.nodes[self.pairs[:, 0]], self.nodes[self.pairs[:, 1]]
        t = np.empty(len(self.pairs))
        net_e = self.edge >= 0
        t[net_e] = edge_t[self.edge[net_e]]
        inner = np.flatnonzero(~net_e)
        for g in np.unique(group[a[inner]]):
            k = inner[group[a[inner]] == g]
            t[k] = tl[int(g)][loc_of[a[k]], loc_of[b[k]]]
        keys = {(int(p), int(q)): k for k, (p, q) in enumerate(self.pairs)}
        return _along_tree(self.pred, self.dist, keys, t)
