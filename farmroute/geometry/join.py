"""Join points to the drivable network: a vehicle caught on a transfer at the replanning moment.

The point is put on the nearest network edge, which is split there (a point already on an edge,
as a vehicle on its transfer path is, splits that very edge); a point off the network gets a
straight connector to the nearest edge it can reach without crossing a working area or an
obstacle. Splitting keeps every existing distance: the new node lies on an edge, and a connector
leads to a dead end.
"""

from __future__ import annotations

import logging
from dataclasses import replace

import numpy as np
import shapely

from farmroute.geometry.network import EDGE_CORRIDOR, EDGE_STRAIGHT, Blocker, Network

log = logging.getLogger("farmroute")

ON_EDGE_M = 0.05  # a point this close to an edge is on it (written coordinates carry ~1 cm)
MAX_TRIES = 60


def _segment_candidates(net: Network, xy: np.ndarray):
    """Straight edges: distance from xy, offset from u along the edge, the foot point."""
    ids = np.flatnonzero(net.edge_chain < 0)
    a, b = net.node_xy[net.edge_u[ids]], net.node_xy[net.edge_v[ids]]
    d = b - a
    ll = np.einsum("ij,ij->i", d, d)
    t = np.where(ll > 0, np.einsum("ij,ij->i", xy[None] - a, d) / np.maximum(ll, 1e-300), 0.0)
    t = np.clip(t, 0.0, 1.0)
    foot = a + t[:, None] * d
    dist = np.linalg.norm(foot - xy[None], axis=1)
    return ids, dist, t * np.sqrt(ll), foot


def _chain_candidates(net: Network, xy: np.ndarray):
    pt = shapely.Point(xy)
    out = []
    for c, ring in enumerate(net.chains):
        s = float(ring.project(pt))
        es = np.flatnonzero(net.edge_chain == c)
        s0, s1 = net.edge_s0[es], net.edge_s1[es]
        wrap = s1 < s0
        cover = np.where(wrap, (s >= s0) | (s <= s1), (s >= s0) & (s <= s1))
        if not cover.any():
            continue
        e = int(es[np.argmax(cover)])
        off = (s - net.edge_s0[e]) % ring.length if net.edge_s1[e] < net.edge_s0[e] else s - net.edge_s0[e]
        foot = np.asarray(ring.interpolate(s).coords[0])
        out.append((e, float(np.linalg.norm(foot - xy)), float(min(max(off, 0.0), net.edge_length_m[e])), foot))
    return out


def _split(net: Network, e: int, offset_m: float, foot: np.ndarray, node: int | None = None) -> tuple[Network, int]:
    """Split edge ``e`` at ``offset_m`` from its u end; returns the network and the node there
    (``node``, an existing node at that place, if given)."""
    u, v, length = int(net.edge_u[e]), int(net.edge_v[e]), float(net.edge_length_m[e])
    if node is None and offset_m <= 1e-6:
        return net, u
    if node is None and offset_m >= length - 1e-6:
        return net, v
    if node in (u, v):
        return net, node
    q = net.n_nodes if node is None else node
    c = int(net.edge_chain[e])
    s0, s1 = float(net.edge_s0[e]), float(net.edge_s1[e])
    if c >= 0:
        ring = net.chains[c]
        sq = (s0 + offset_m) % ring.length if s1 < s0 else s0 + offset_m
        foot = np.asarray(ring.interpolate(sq).coords[0])
    else:
        sq = 0.0
    offset_m = min(max(offset_m, 0.0), length)
    keep = np.arange(len(net.edge_u)) != e

    def cat(arr, x, y):
        return np.concatenate([arr[keep], np.asarray([x, y], dtype=arr.dtype)])

    per_edge = {}  # the metres inside plots and cross-country, shared between the two pieces pro rata
    for name in ("edge_inside_m", "edge_free_m"):
        arr = getattr(net, name)
        if len(arr) == len(net.edge_u):
            share = float(arr[e]) / length if length > 0 else 0.0
            per_edge[name] = cat(arr, share * offset_m, share * (length - offset_m))
    if node is None and len(net.node_group) == net.n_nodes:  # a new node inside its edge's plot
        g = net.node_group
        per_edge["node_group"] = np.append(g, g[u] if g[u] == g[v] else -1)
    net2 = replace(
        net,
        **per_edge,
        node_xy=np.vstack([net.node_xy, foot[None]]) if node is None else net.node_xy,
        edge_u=cat(net.edge_u, u, q),
        edge_v=cat(net.edge_v, q, v),
        edge_length_m=cat(net.edge_length_m, offset_m, length - offset_m),
        edge_kind=cat(net.edge_kind, net.edge_kind[e], net.edge_kind[e]),
        edge_chain=cat(net.edge_chain, c, c),
        edge_s0=cat(net.edge_s0, s0, sq),
        edge_s1=cat(net.edge_s1, sq, s1),
    )
    return net2, q


def _connect(net: Network, xy: np.ndarray, q: int) -> tuple[Network, int]:
    """A new node at ``xy`` with a straight edge to node ``q``."""
    p = net.n_nodes
    length = float(np.linalg.norm(net.node_xy[q] - xy))
    return replace(
        net,
        node_xy=np.vstack([net.node_xy, xy[None]]),
        edge_u=np.append(net.edge_u, p),
        edge_v=np.append(net.edge_v, q),
        edge_length_m=np.append(net.edge_length_m, length),
        edge_kind=np.append(net.edge_kind, np.int8(EDGE_STRAIGHT)),
        edge_chain=np.append(net.edge_chain, -1),
        edge_s0=np.append(net.edge_s0, 0.0),
        edge_s1=np.append(net.edge_s1, 0.0),
        **{
            name: np.append(getattr(net, name), 0.0)  # a connector from a vehicle on a transfer: outside plots
            for name in ("edge_inside_m", "edge_free_m")
            if len(getattr(net, name)) == len(net.edge_u)
        },
        **({"node_group": np.append(net.node_group, -1)} if len(net.node_group) == net.n_nodes else {}),
    ), p


def join_point(net: Network, xy, blocker: Blocker, what: str = "a point") -> tuple[Network, int, float]:
    """Add ``xy`` to the network as a source node (appended to ``point_node``).

    A point on the network becomes a node of every edge through it (the edge it drives along,
    and any edge that overlaps or crosses it there). Returns the new network, the node and the
    length of the connector to the network (0 when the point lies on an edge).
    """
    xy = np.asarray(xy, dtype=float).reshape(2)
    ids, dist, off, foot = _segment_candidates(net, xy)
    cands = [(float(dist[j]), int(ids[j]), float(off[j]), foot[j]) for j in range(len(ids))]
    cands += [(d, e, o, f) for e, d, o, f in _chain_candidates(net, xy)]
    corridor = net.edge_kind == EDGE_CORRIDOR
    on = [c for c in cands if c[0] <= ON_EDGE_M and not corridor[c[1]]]
    on = on or [c for c in cands if c[0] <= ON_EDGE_M]  # a corridor only for a vehicle on it
    if on:
        q = None
        for _d, e, o, f in sorted(on, key=lambda c: -c[1]):  # highest id first: the others keep theirs
            net, q = _split(net, e, o, f, q)
        return replace(net, point_node=np.append(net.point_node, q)), q, 0.0
    # nearest first; at equal distance an edge outside the fields before a corridor (a working line)
    cands.sort(key=lambda c: (c[0], bool(corridor[c[1]])))
    chosen, connector = None, True
    for _d, e, o, f in cands[:MAX_TRIES]:
        if corridor[e]:
            continue  # a working line is a corridor only for a vehicle already on it
        if not blocker.blocked(xy[None], f[None])[0]:
            chosen = (e, o, f)
            break
    if chosen is None:
        d, e, o, f = next(c for c in cands if not corridor[c[1]])
        chosen = (e, o, f)
        log.warning(
            "%s at (%.1f, %.1f) lies inside a working area or obstacle; it drives straight out to "
            "the nearest network point (%.0f m)",
            what,
            xy[0],
            xy[1],
            d,
        )
    e, o, f = chosen
    net, q = _split(net, e, o, f)
    length = 0.0
    if connector and np.linalg.norm(net.node_xy[q] - xy) > 1e-9:
        length = float(np.linalg.norm(net.node_xy[q] - xy))
        net, q = _connect(net, xy, q)
    return replace(net, point_node=np.append(net.point_node, q)), q, length
