"""The drivable network between entrances, in metric coordinates.

Two models (see the README, "Field model"):

- **roads given**: headland centre-line rings of every plot (at half the headland width inside
  the boundary, around holes too), the farm roads (noded where they cross), straight
  connectors from every entrance out to its headland ring, connectors between headland rings
  and roads wherever a road runs along or ends near a plot, and the depot/start/end points
  snapped onto the nearest road or ring;
- **no roads**: free travel in the plane around the working areas (a visibility graph over
  their convex corners, entrances and the depot/start/end points).

In both, a vehicle may drive along the edge of a working area (the inner edge of the
headland) between neighbouring entrances. Straight edges are tested against the working
areas shrunk by ``tolerance_m`` (0.5 m): no transfer cuts through a working area by more
than that. Every working line is also a *corridor* edge (driven without working); corridors
are used only to reach what is otherwise unreachable, e.g. the island around a hole
(see :mod:`farmroute.geometry.paths`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
import shapely
from scipy.spatial import cKDTree
from shapely.geometry import LineString, MultiLineString, Polygon
from shapely.ops import substring

from farmroute.io.fields import Road

EDGE_CHAIN, EDGE_STRAIGHT, EDGE_CORRIDOR, EDGE_VISIBILITY, EDGE_FREE = 0, 1, 2, 3, 4
STRAIGHT_KINDS = (EDGE_STRAIGHT, EDGE_VISIBILITY, EDGE_FREE)  # drawn as one straight segment


@dataclass
class Network:
    """Undirected graph; edges keep enough to redraw their geometry."""

    node_xy: np.ndarray  # (V, 2)
    edge_u: np.ndarray  # (E,)
    edge_v: np.ndarray
    edge_length_m: np.ndarray
    edge_kind: np.ndarray  # EDGE_CHAIN / EDGE_STRAIGHT / EDGE_CORRIDOR
    edge_chain: np.ndarray  # chain index for chain edges, else -1
    edge_s0: np.ndarray  # position along the chain of u
    edge_s1: np.ndarray  # position along the chain of v (may be < s0 on a ring: wraps)
    chains: list[LineString]
    chain_closed: list[bool]
    entrance_node: np.ndarray  # (N, 2)
    point_node: np.ndarray  # (P,)
    mode: str  # "roads" | "free"
    task_point_node: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))  # headland tasks
    # per chain: the road's class ("" for a farm road without one) and speed limit; None for the
    # headland rings and working-area edges
    chain_highway: list = field(default_factory=list)
    chain_maxspeed_kmh: list = field(default_factory=list)
    # per edge: the metres of it outside every plot and road (cross-country; straight edges only)
    edge_free_m: np.ndarray = field(default_factory=lambda: np.zeros(0))
    # per edge: the metres of it inside a plot (driven at the field speed; straight edges only:
    # rings and corridors lie in their plot, roads outside, docs/PROBLEM.md "Speeds")
    edge_inside_m: np.ndarray = field(default_factory=lambda: np.zeros(0))
    # per node: the index of the plot it lies in (-1 outside every plot, and the depot/start/end
    # points): the blocks of the shortest paths on large farms (geometry.block_paths)
    node_group: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    free_travel_max_m: float = float("inf")  # longer cross-country edges are warned about
    free_travel_allowed: bool = True  # False: edges longer cross-country than the limit were dropped

    def long_free_edges(self) -> np.ndarray:
        """The edges that drive further cross-country than ``free_travel_max_m``."""
        return np.flatnonzero(self.edge_free_m > self.free_travel_max_m + 1e-6)

    @property
    def n_nodes(self) -> int:
        return len(self.node_xy)

    def edge_geometry(self, e: int, reverse: bool = False) -> np.ndarray:
        """Coordinates (k, 2) of edge ``e`` from u to v (or v to u with ``reverse``)."""
        c = int(self.edge_chain[e])
        if c < 0:
            xy = self.node_xy[[self.edge_u[e], self.edge_v[e]]]
        else:
            ring = self.chains[c]
            s0, s1 = float(self.edge_s0[e]), float(self.edge_s1[e])
            if s1 >= s0:
                xy = np.asarray(substring(ring, s0, s1).coords)
            else:  # wraps around the closed ring
                a = np.asarray(substring(ring, s0, ring.length).coords)
                b = np.asarray(substring(ring, 0.0, s1).coords)
                xy = np.vstack([a, b[1:]])
            xy = xy.reshape(-1, 2)
            if len(xy) < 2:  # zero-length edge between two nodes at one place
                xy = np.vstack([xy, xy])
        return xy[::-1] if reverse else xy


@dataclass
class _Builder:
    node_xy: list = field(default_factory=list)
    edges: list = field(default_factory=list)  # (u, v, length, kind, chain, s0, s1)
    chains: list = field(default_factory=list)
    chain_closed: list = field(default_factory=list)
    chain_highway: list = field(default_factory=list)
    chain_maxspeed: list = field(default_factory=list)

    def add_nodes(self, xy: np.ndarray) -> np.ndarray:
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        start = len(self.node_xy)
        self.node_xy.extend(map(tuple, xy))
        return np.arange(start, start + len(xy))

    def add_straight(self, u: int, v: int, kind: int = EDGE_STRAIGHT) -> None:
        if u == v:
            return
        a, b = np.asarray(self.node_xy[u]), np.asarray(self.node_xy[v])
        self.edges.append((u, v, float(np.hypot(*(b - a))), kind, -1, 0.0, 0.0))

    def add_straights(self, u: np.ndarray, v: np.ndarray, kind: int = EDGE_STRAIGHT) -> None:
        """:meth:`add_straight` for many pairs at once."""
        xy = np.asarray(self.node_xy, dtype=float)
        u, v = np.asarray(u, dtype=np.int64), np.asarray(v, dtype=np.int64)
        keep = u != v
        u, v = u[keep], v[keep]
        length = np.hypot(*(xy[v] - xy[u]).T)
        self.edges.extend(
            zip(u.tolist(), v.tolist(), length.tolist(), [kind] * len(u), [-1] * len(u), [0.0] * len(u), [0.0] * len(u))
        )

    def add_chain(
        self, geom: LineString, closed: bool, pos: np.ndarray, nodes: np.ndarray, road: Road | None = None
    ) -> None:
        """Edges between consecutive nodes at positions ``pos`` along ``geom`` (a road's, with
        its class and speed limit, or a ring's)."""
        if len(nodes) == 0:
            return
        c = len(self.chains)
        self.chains.append(geom)
        self.chain_closed.append(closed)
        self.chain_highway.append(None if road is None else (road.highway or ""))
        self.chain_maxspeed.append(None if road is None else road.maxspeed_kmh)
        order = np.argsort(pos, kind="stable")
        pos, nodes = np.asarray(pos)[order], np.asarray(nodes)[order]
        for k in range(len(nodes) - 1):
            if nodes[k] != nodes[k + 1]:
                self.edges.append(
                    (
                        int(nodes[k]),
                        int(nodes[k + 1]),
                        float(pos[k + 1] - pos[k]),
                        EDGE_CHAIN,
                        c,
                        float(pos[k]),
                        float(pos[k + 1]),
                    )
                )
        if closed and len(nodes) > 1 and nodes[-1] != nodes[0]:
            gap = geom.length - pos[-1] + pos[0]
            self.edges.append((int(nodes[-1]), int(nodes[0]), float(gap), EDGE_CHAIN, c, float(pos[-1]), float(pos[0])))

    def build(self, entrance_node, point_node, mode, free: FreeTravel) -> Network:
        e = np.array(self.edges, dtype=float).reshape(-1, 7)
        node_xy = np.asarray(self.node_xy, dtype=float).reshape(-1, 2)
        inside_m = free.inside_m(node_xy, e)
        free_m = free.outside_m(node_xy, e, inside_m)
        if not free.allowed:  # --no-free-travel: no edge drives further cross-country than the limit
            keep = free_m <= free.max_m + 1e-6
            e, free_m, inside_m = e[keep], free_m[keep], inside_m[keep]
        return Network(
            node_xy=np.asarray(self.node_xy, dtype=float).reshape(-1, 2),
            edge_u=e[:, 0].astype(np.int64),
            edge_v=e[:, 1].astype(np.int64),
            edge_length_m=e[:, 2],
            edge_kind=e[:, 3].astype(np.int8),
            edge_chain=e[:, 4].astype(np.int64),
            edge_s0=e[:, 5],
            edge_s1=e[:, 6],
            chains=self.chains,
            chain_closed=self.chain_closed,
            entrance_node=np.asarray(entrance_node, dtype=np.int64).reshape(-1, 2),
            point_node=np.asarray(point_node, dtype=np.int64),
            mode=mode,
            chain_highway=self.chain_highway,
            chain_maxspeed_kmh=self.chain_maxspeed,
            edge_free_m=free_m,
            edge_inside_m=inside_m,
            free_travel_max_m=free.max_m,
            free_travel_allowed=free.allowed,
        )


@dataclass
class Gates:
    """Field gates in metres on the boundaries of their plots (``plot``: the index of the plot
    among the active ones). A plot with gates is entered and left only through them."""

    xy: np.ndarray  # (G, 2)
    plot: np.ndarray  # (G,)

    def of(self, p: int) -> np.ndarray:
        return self.xy[self.plot == p]

    @property
    def plots(self) -> set[int]:
        return {int(p) for p in self.plot}


@dataclass
class FreeTravel:
    """Driving cross-country: outside every plot and road. ``max_m`` is the longest such
    straight drive used silently; with ``allowed`` False no edge drives further than that."""

    plots: list[Polygon]
    max_m: float = float("inf")
    allowed: bool = True

    def outside_m(self, node_xy: np.ndarray, e: np.ndarray, inside_m: np.ndarray | None = None) -> np.ndarray:
        """Per edge row of ``e`` (the builder's), its metres outside every plot: straight edges
        only (roads and rings are not cross-country; a corridor is a working line). The rest of
        the edge's length once its metres inside the plots (``inside_m``, measured when not
        given) are taken off."""
        out = np.zeros(len(e))
        straight = np.isin(e[:, 3].astype(int), STRAIGHT_KINDS) if len(e) else np.zeros(0, bool)
        # a straight edge no longer than the limit cannot exceed it: measured only when longer
        todo = np.flatnonzero(straight & (e[:, 2] > min(self.max_m, 1e12))) if len(e) else np.zeros(0, int)
        if len(todo) == 0:
            return out
        inside = self.inside_m(node_xy, e[todo]) if inside_m is None else inside_m[todo]
        out[todo] = np.maximum(e[todo, 2] - inside, 0.0)
        return out

    def inside_m(self, node_xy: np.ndarray, e: np.ndarray) -> np.ndarray:
        """Per edge row of ``e``, its metres inside a plot: straight edges only (0 for the others)."""
        out = np.zeros(len(e))
        if not len(e) or not self.plots:
            return out
        todo = np.flatnonzero(np.isin(e[:, 3].astype(int), STRAIGHT_KINDS) & (e[:, 2] > 0))
        if len(todo):
            u, v = e[todo, 0].astype(int), e[todo, 1].astype(int)
            out[todo] = np.minimum(self._inside_share(node_xy[u], node_xy[v]) * e[todo, 2], e[todo, 2])
        return out

    def _inside_share(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Per segment a[k]→b[k], the share of its length inside the plots: the segment is cut
        where it crosses a plot's boundary (an STR tree over the boundaries' sides finds the
        crossings, solved all at once), and each piece counts whole or not at all by its
        midpoint. A segment against the union of many plots is slow on large farms."""
        d = b - a
        sides_a, sides_b, sides = self.sides
        k, j = sides.query(shapely.linestrings(np.stack([a, b], axis=1)), predicate="intersects")
        p, r = sides_a[j], sides_b[j] - sides_a[j]
        den = d[k, 0] * r[:, 1] - d[k, 1] * r[:, 0]
        ok = np.abs(den) > 1e-12  # a side along the segment: no crossing point (its ends are cut)
        w = p[ok] - a[k[ok]]
        t = (w[:, 0] * r[ok, 1] - w[:, 1] * r[ok, 0]) / den[ok]
        seg = np.concatenate([k[ok], np.arange(len(a)), np.arange(len(a))])
        cut = np.concatenate([np.clip(t, 0.0, 1.0), np.zeros(len(a)), np.ones(len(a))])
        order = np.lexsort((cut, seg))
        seg, cut = seg[order], cut[order]
        same = seg[1:] == seg[:-1]
        lo, hi, owner = cut[:-1][same], cut[1:][same], seg[:-1][same]
        mid = a[owner] + d[owner] * ((lo + hi) / 2)[:, None]
        inside = np.zeros(len(mid), dtype=bool)
        hit = self.tree.query(shapely.points(mid), predicate="intersects")[0]
        inside[hit] = True
        return np.bincount(owner, weights=(hi - lo) * inside, minlength=len(a))

    @cached_property
    def sides(self) -> tuple[np.ndarray, np.ndarray, shapely.STRtree]:
        """The plots' boundary sides: their start and end points and an STR tree over them."""
        rings = [r for p in self.plots for g in shapely.get_parts(p) for r in oriented_rings(g)]
        xy = [np.asarray(r.coords) for r in rings]
        a = np.vstack([c[:-1] for c in xy]) if xy else np.zeros((0, 2))
        b = np.vstack([c[1:] for c in xy]) if xy else np.zeros((0, 2))
        return a, b, shapely.STRtree(shapely.linestrings(np.stack([a, b], axis=1)))

    @cached_property
    def tree(self) -> shapely.STRtree:
        for p in self.plots:
            shapely.prepare(p)
        return shapely.STRtree(self.plots)


def oriented_rings(piece: Polygon) -> list[LineString]:
    """Rings of a polygon with its interior on the left (exterior CCW, holes CW)."""
    p = shapely.geometry.polygon.orient(piece, 1.0)
    return [LineString(p.exterior.coords)] + [LineString(r.coords) for r in p.interiors]


def _convex_positions(ring: LineString, tolerance_m: float) -> np.ndarray:
    """Positions along ``ring`` of its corners that are convex for the polygon on its left."""
    simple = shapely.simplify(ring, tolerance_m, preserve_topology=True)
    c = np.asarray(simple.coords)[:-1]
    if len(c) < 3:
        return np.zeros(0)
    prev, nxt = np.roll(c, 1, axis=0), np.roll(c, -1, axis=0)
    d1, d2 = c - prev, nxt - c
    cross = d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]
    convex = c[cross > 1e-9]
    return shapely.line_locate_point(ring, shapely.points(convex)) if len(convex) else np.zeros(0)


class Blocker:
    """Tests whether straight segments cut into any working area (shrunk by a tolerance)."""

    def __init__(self, pieces: list[Polygon], tolerance_m: float):
        shrunk = [p.buffer(-tolerance_m, join_style="mitre") for p in pieces]
        self.shrunk = np.array([s for s in shrunk if not s.is_empty], dtype=object)
        for s in self.shrunk:
            shapely.prepare(s)

    def blocked(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Boolean mask: segment a[k]→b[k] intersects a working area's interior."""
        n = len(a)
        out = np.zeros(n, dtype=bool)
        if n == 0 or len(self.shrunk) == 0:
            return out
        segs = shapely.linestrings(np.stack([a, b], axis=1))
        tree = shapely.STRtree(segs)
        hit = tree.query(self.shrunk, predicate="intersects")
        out[hit[1]] = True
        return out


def _ring_of(points: np.ndarray, rings: list[LineString]) -> tuple[np.ndarray, np.ndarray]:
    """Index of the nearest ring for each point and the point's position along it."""
    pts = shapely.points(points)
    dist = np.stack([shapely.distance(pts, r) for r in rings], axis=1)
    which = np.argmin(dist, axis=1)
    pos = np.empty(len(points))
    for r in np.unique(which):
        m = which == r
        pos[m] = shapely.line_locate_point(rings[r], pts[m])
    return which, pos


def build_network(
    pieces: list[Polygon],
    piece_plot: list[int],
    plot_polygons: list[Polygon],
    plot_headland_m: list[float],
    ends_xy: np.ndarray,
    line_piece: np.ndarray,
    points_xy: np.ndarray,
    roads: list[Road],
    tolerance_m: float = 0.5,
    road_snap_m: float = 25.0,
    holes: list[Polygon] = (),
    task_points_xy: np.ndarray | None = None,
    task_points_plot: np.ndarray | None = None,
    free_travel_max_m: float = float("inf"),
    free_travel: bool = True,
    gates: Gates | None = None,
) -> Network:
    """Build the drivable network.

    ``ends_xy`` (N, 2, 2) are the line entrances, ``line_piece`` the working-area piece of each
    line, ``points_xy`` (P, 2) the depot and vehicle start/end points, ``holes`` the plots'
    obstacles (ponds, trees): no transfer crosses a working area or a hole. ``task_points_xy``
    (K, 2) are the headland tasks' points (round entries, core line ends), joined like the
    depot: their nodes follow the entrances' in ``Network.task_point_node``.

    Cross-country (outside every plot and road; :class:`FreeTravel`): with roads, travel is on
    the roads and inside the plots; a part of the network the roads leave cut off from the depot
    (a plot no road reaches) gets the shortest straight link that joins it, the nearest part
    first; one longer than ``free_travel_max_m`` makes the plan warn. Without roads, travel is
    free around the working areas. ``free_travel`` False drops every edge longer cross-country
    than the limit (and makes no such link).
    """
    b = _Builder()
    n_lines = len(ends_xy)
    entrance_node = b.add_nodes(ends_xy.reshape(-1, 2)).reshape(n_lines, 2)
    task_xy = np.zeros((0, 2)) if task_points_xy is None else np.asarray(task_points_xy, dtype=float).reshape(-1, 2)
    task_node = b.add_nodes(task_xy)
    point_node = b.add_nodes(points_xy)
    blocker = Blocker(list(pieces) + list(holes), tolerance_m)
    flat_piece = np.repeat(line_piece, 2)
    flat_nodes = entrance_node.reshape(-1)
    flat_xy = ends_xy.reshape(-1, 2)
    task_piece = _gated_task_pieces(task_xy, task_points_plot, pieces, piece_plot, gates)

    # Working-area edges: chains through the entrances (and, for free travel, convex corners);
    # the headland tasks' points of a plot with gates join them at their feet (inside the plot)
    free_nodes, free_normals = [], []
    for k, piece in enumerate(pieces):
        rings = oriented_rings(piece)
        m = flat_piece == k
        which, pos = _ring_of(flat_xy[m], rings) if m.any() else (np.zeros(0, int), np.zeros(0))
        tm = task_piece == k
        t_which, t_pos = _ring_of(task_xy[tm], rings) if tm.any() else (np.zeros(0, int), np.zeros(0))
        for r, ring in enumerate(rings):
            sel = which == r
            nodes, at = _feet(b, ring, flat_nodes[m][sel], flat_xy[m][sel], pos[sel]), pos[sel]
            ts = t_which == r
            if ts.any():
                t_feet = _feet(b, ring, task_node[tm][ts], task_xy[tm][ts], t_pos[ts])
                nodes, at = np.concatenate([nodes, t_feet]), np.concatenate([at, t_pos[ts]])
            if not roads:
                cpos = _convex_positions(ring, tolerance_m)
                corner_nodes = b.add_nodes(
                    np.asarray(shapely.get_coordinates(shapely.line_interpolate_point(ring, cpos))).reshape(-1, 2)
                )
                free_nodes.append(corner_nodes)
                free_normals.append(np.full((len(corner_nodes), 2), np.nan))
                nodes, at = np.concatenate([nodes, corner_nodes]), np.concatenate([at, cpos])
                if len(flat_nodes[m][sel]):
                    free_nodes.append(flat_nodes[m][sel])
                    free_normals.append(_outward_normals(ring, pos[sel]))
            b.add_chain(ring, True, at, nodes)

    if roads:
        _add_roads(
            b,
            pieces,
            piece_plot,
            plot_polygons,
            plot_headland_m,
            ends_xy,
            line_piece,
            entrance_node,
            np.concatenate([point_node, task_node[task_piece == -1]]),
            np.vstack([points_xy, task_xy[task_piece == -1]]),
            roads,
            blocker,
            road_snap_m,
            tolerance_m,
            free_travel_max_m if free_travel_max_m < float("inf") else 0.0,
            free_travel,
            gates,
            (
                task_node[task_piece == NO_PIECE],
                task_xy[task_piece == NO_PIECE],
                task_points_plot[task_piece == NO_PIECE],
            )
            if (task_piece == NO_PIECE).any()
            else None,
            task_node,
        )
        mode = "roads"
    else:
        free_nodes += [point_node, task_node[task_piece < 0]]
        free_normals.append(np.full((len(point_node) + int((task_piece < 0).sum()), 2), np.nan))
        _add_free_travel(b, holes, free_nodes, free_normals, blocker, tolerance_m, plot_polygons, gates)
        mode = "free"

    for i in range(n_lines):
        b.add_straight(int(entrance_node[i, 0]), int(entrance_node[i, 1]), kind=EDGE_CORRIDOR)
    net = b.build(entrance_node, point_node, mode, FreeTravel(list(plot_polygons), free_travel_max_m, free_travel))
    net.task_point_node = np.asarray(task_node, dtype=np.int64)
    net.node_group = _node_groups(net.node_xy, plot_polygons, point_node)
    return net


def _node_groups(node_xy: np.ndarray, plot_polygons: list[Polygon], point_node: np.ndarray) -> np.ndarray:
    """Per node, the first plot it lies in or on (-1 for none and for the points)."""
    out = np.full(len(node_xy), -1, dtype=np.int64)
    if len(node_xy) and plot_polygons:
        node, plot = shapely.STRtree(list(plot_polygons)).query(shapely.points(node_xy), predicate="intersects")
        first = np.unique(node, return_index=True)[1]
        out[node[first]] = plot[first]
    out[np.asarray(point_node, dtype=np.int64)] = -1
    return out


def _join_own_rings(b: _Builder, rings: _Rings, own) -> None:
    """Task points of gated plots worked in rounds only (``own``: nodes, points, plots): each
    joined straight to the nearest point of its own plot's headland ring, never to a road."""
    for node, q, p in zip(*own):
        mine = [r for r in range(len(rings.rings)) if rings.plot[r] == int(p)]
        if not mine:
            continue
        pt = shapely.Point(q)
        r = min(mine, key=lambda r: rings.rings[r].distance(pt))
        s = rings.rings[r].project(pt)
        fn = int(b.add_nodes(shapely.get_coordinates(rings.rings[r].interpolate(s)))[0])
        rings.nodes[r].append((s, fn))
        b.add_straight(int(node), fn)


def _gated_task_pieces(task_xy: np.ndarray, task_plot, pieces, piece_plot, gates: Gates | None) -> np.ndarray:
    """Per headland-task point, the working-area piece it joins when its plot has gates (the
    nearest piece of its own plot; NO_PIECE for a plot worked in rounds only), else -1 (joined
    like the depot)."""
    out = np.full(len(task_xy), -1, dtype=np.int64)
    if gates is None or not len(gates.xy) or not len(task_xy) or task_plot is None:
        return out
    plot_of = np.asarray(piece_plot, dtype=np.int64)
    for q, (xy, p) in enumerate(zip(task_xy, task_plot)):
        if int(p) not in gates.plots:
            continue
        mine = np.flatnonzero(plot_of == p)
        if not len(mine):
            out[q] = NO_PIECE
            continue
        out[q] = mine[int(np.argmin([pieces[k].distance(shapely.Point(xy)) for k in mine]))]
    return out


NO_PIECE = -2  # a gated plot's task point where the plot has no working area (rounds only)


def _feet(b: _Builder, ring: LineString, nodes: np.ndarray, xy: np.ndarray, pos: np.ndarray) -> np.ndarray:
    """The chain nodes of entrances on a working-area edge: the entrance itself where it lies on
    the edge, else a node at its foot on the edge joined to it straight (a line lengthened to its
    swath ends in the headland)."""
    feet = shapely.get_coordinates(shapely.line_interpolate_point(ring, pos)).reshape(-1, 2)
    out = np.asarray(nodes).copy()
    off = np.linalg.norm(feet - xy, axis=1) > 1e-6
    if off.any():
        new = b.add_nodes(feet[off])
        for q, f in zip(np.flatnonzero(off), new):
            b.add_straight(int(nodes[q]), int(f))
        out[off] = new
    return out


def _outward_normals(ring: LineString, pos: np.ndarray) -> np.ndarray:
    """Unit normals pointing away from the polygon (which lies left of the ring)."""
    length = ring.length
    p0 = shapely.get_coordinates(shapely.line_interpolate_point(ring, (pos - 0.5) % length))
    p1 = shapely.get_coordinates(shapely.line_interpolate_point(ring, (pos + 0.5) % length))
    t = p1 - p0
    t /= np.maximum(np.linalg.norm(t, axis=1, keepdims=True), 1e-12)
    return np.column_stack([t[:, 1], -t[:, 0]])


def _add_free_travel(b, holes, free_nodes, free_normals, blocker, tolerance_m, plot_polygons, gates) -> None:
    """Free travel: the visibility graph over the working areas' corners and entrances, the
    obstacles' corners, the points and the gates; a plot with gates is left only through them."""
    for hole in holes:  # drive round an obstacle by its corners
        ring = oriented_rings(hole)[0]
        cpos = _convex_positions(ring, tolerance_m)
        if len(cpos):
            # corners lie on the obstacle's edge, outside the blocker (shrunk by the tolerance)
            corner_nodes = b.add_nodes(shapely.get_coordinates(shapely.line_interpolate_point(ring, cpos)))
            free_nodes.append(corner_nodes)
            free_normals.append(np.full((len(corner_nodes), 2), np.nan))
    gated = []
    if gates is not None and len(gates.xy):
        free_nodes.append(b.add_nodes(gates.xy))
        free_normals.append(np.full((len(gates.xy), 2), np.nan))
        gated = gated_outlines(plot_polygons, gates)
    _add_visibility(b, np.concatenate(free_nodes), np.concatenate(free_normals), blocker, gated)


def outline(poly):
    """A plot's outer boundary (its holes' rings left out: a gate is on the fence, not a pond)."""
    return shapely.union_all([shapely.LinearRing(p.exterior.coords) for p in shapely.get_parts(poly)])


def gated_outlines(plot_polygons, gates: Gates | None) -> list:
    """(outer boundary, gates (G, 2)) of each plot with gates, for :func:`through_gates`."""
    if gates is None or not len(gates.xy):
        return []
    return [(outline(plot_polygons[p]), gates.of(p)) for p in sorted(gates.plots)]


def through_gates(a: np.ndarray, c: np.ndarray, gated: list, tol_m: float = 0.05, gate_r_m: float = 1.0) -> np.ndarray:
    """Boolean mask: segment a[k]→c[k] comes within ``tol_m`` of the fence of no gated plot
    except within ``gate_r_m`` of one of its gates (``gated``: (fence, gates (G, 2)) per plot
    with gates). Driving along a fence counts as crossing it: only the gates let a vehicle by."""
    ok = np.ones(len(a), dtype=bool)
    if not gated or len(a) == 0:
        return ok
    segs = shapely.linestrings(np.stack([a, c], axis=1))
    tree = shapely.STRtree(segs)
    for fence, gxy in gated:
        closed = fence.buffer(tol_m).difference(shapely.multipoints(gxy).buffer(gate_r_m))
        ok[tree.query(closed, predicate="intersects")] = False
    return ok


VISIBILITY_ALL_PAIRS_MAX = 1000  # up to this many nodes every pair is tried; beyond, the near ones
NEAR_ENTRANCES, NEAR_HUBS, NEAR_HUBS_OF_HUB = 48, 16, 96


def _visibility_candidates(xy: np.ndarray, hub: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pairs (i < j) of nodes to test for a straight edge. Up to VISIBILITY_ALL_PAIRS_MAX nodes:
    every pair (the exact visibility graph). Beyond (large farms, issue 19), the reduced graph:
    each entrance with its NEAR_ENTRANCES nearest entrances and NEAR_HUBS nearest hubs (the
    corners, the points, the gates: ``hub``), each hub with its NEAR_HUBS_OF_HUB nearest hubs.
    Transfers across a gap stay straight; longer ones run round the corners, and every entrance
    reaches its working area's corners along its edge, so the network stays joined."""
    n = len(xy)
    if n <= VISIBILITY_ALL_PAIRS_MAX:
        return np.triu_indices(n, k=1)
    ent, hubs = np.flatnonzero(~hub), np.flatnonzero(hub)
    pairs = []
    for src, dst, k in ((ent, ent, NEAR_ENTRANCES + 1), (ent, hubs, NEAR_HUBS), (hubs, hubs, NEAR_HUBS_OF_HUB + 1)):
        k = min(k, len(dst))
        if k == 0 or not len(src):
            continue
        _, nb = cKDTree(xy[dst]).query(xy[src], k=k)
        nb = np.asarray(nb).reshape(len(src), k)
        pairs.append(np.stack([np.repeat(src, k), dst[nb.reshape(-1)]], axis=1))
    pq = np.vstack(pairs)
    pq = np.unique(np.sort(pq, axis=1), axis=0)
    pq = pq[pq[:, 0] != pq[:, 1]]
    return pq[:, 0], pq[:, 1]


def _add_visibility(b: _Builder, nodes: np.ndarray, normals: np.ndarray, blocker: Blocker, gated=()) -> None:
    """Straight edges between the pairs of nodes that see each other (every pair up to
    VISIBILITY_ALL_PAIRS_MAX nodes, else the near ones: :func:`_visibility_candidates`), and,
    into and out of a plot with gates, only through them."""
    xy = np.asarray(b.node_xy, dtype=float)[nodes]
    iu, ju = _visibility_candidates(xy, np.isnan(normals[:, 0]))
    d = xy[ju] - xy[iu]
    keep = np.ones(len(iu), dtype=bool)
    # a segment leaving an entrance must leave its working area's edge outward
    for idx, sign in ((iu, 1.0), (ju, -1.0)):
        nrm = normals[idx]
        has = ~np.isnan(nrm[:, 0])
        keep[has] &= sign * np.einsum("ij,ij->i", d[has], nrm[has]) > 1e-9
    iu, ju = iu[keep], ju[keep]
    blocked = blocker.blocked(xy[iu], xy[ju])
    if gated:  # only the pairs that see each other are checked against the gated fences
        free = np.flatnonzero(~blocked)
        blocked[free[~through_gates(xy[iu[free]], xy[ju[free]], list(gated))]] = True
    b.add_straights(nodes[iu[~blocked]], nodes[ju[~blocked]], kind=EDGE_VISIBILITY)


@dataclass
class _Rings:
    """Headland centre-line rings, the plot of each, and the (position, node) pairs on each."""

    rings: list[LineString]
    plot: list[int]
    nodes: list[list]


@dataclass
class _Roads:
    """Road chains (noded, merged by class), the road each comes from, the (position, node) pairs
    on each, and their end nodes by rounded coordinates."""

    chains: list
    road: list
    nodes: list[list]
    key_node: dict[tuple, int]


def _add_roads(
    b,
    pieces,
    piece_plot,
    plot_polygons,
    plot_headland_m,
    ends_xy,
    line_piece,
    entrance_node,
    point_node,
    points_xy,
    roads,
    blocker,
    road_snap_m,
    tolerance_m,
    free_max_m,
    free_travel,
    gates,
    own_ring_points=None,
    task_node=(),
):
    """The roads model (module docstring): rings, roads, their connectors and the links that
    join what the roads leave cut off; a plot with gates is joined only at its gates."""
    gated = gates.plots if gates is not None else set()
    rings = _headland_rings(plot_polygons, plot_headland_m)
    _connect_entrances(b, rings, piece_plot, line_piece, ends_xy, entrance_node, blocker)
    rd = _road_chains(b, roads)
    _connect_rings_to_roads(b, rings, rd, plot_headland_m, blocker, road_snap_m, tolerance_m, gated)
    _connect_road_ends(b, rings, rd, plot_headland_m, blocker, road_snap_m, gated)
    gate_nodes = _connect_gates(b, rings, rd, gates, blocker, road_snap_m) if gated else np.zeros(0, np.int64)
    _connect_points(b, rings, rd, points_xy, point_node, gated)
    if own_ring_points is not None:
        _join_own_rings(b, rings, own_ring_points)
    anchors = _anchor_nodes(b, rings, rd, tolerance_m, gated, gate_nodes)
    for c, g in enumerate(rd.chains):
        if rd.nodes[c]:
            s, nds = zip(*rd.nodes[c])
            b.add_chain(g, False, np.asarray(s), np.asarray(nds), road=rd.road[c])
    for r, ring in enumerate(rings.rings):
        if rings.nodes[r]:
            s, nds = zip(*rings.nodes[r])
            b.add_chain(ring, True, np.asarray(s), np.asarray(nds))
    needed = np.concatenate(
        [np.asarray(entrance_node).reshape(-1), np.asarray(point_node), np.asarray(task_node, dtype=np.int64)]
    )
    limit = free_max_m if not free_travel else np.inf
    _bridge_components(b, anchors, np.asarray(point_node), needed, blocker, limit, gated_outlines(plot_polygons, gates))


@dataclass
class _Anchors:
    """Nodes where a cross-country link may leave the network: every headland-ring corner and
    every road vertex (a road simplified to 5 m)."""

    node: np.ndarray


ANCHOR_SPACING_M = 25.0  # anchors at least this close along rings and roads


def _along(line: LineString, corners: np.ndarray) -> np.ndarray:
    """Positions along ``line`` of ``corners`` and of points every ANCHOR_SPACING_M between."""
    pos = shapely.line_locate_point(line, shapely.points(corners)) if len(corners) else np.zeros(0)
    step = np.arange(0.0, line.length, ANCHOR_SPACING_M)
    return np.unique(np.round(np.concatenate([pos, step]), 6))


def _anchor_nodes(b: _Builder, rings: _Rings, rd: _Roads, tolerance_m: float, gated: set, gate_nodes) -> _Anchors:
    """The anchors; a plot with gates anchors at its gates only."""
    nodes = [np.asarray(gate_nodes, dtype=np.int64)]
    for r, ring in enumerate(rings.rings):
        if rings.plot[r] in gated:
            continue
        pos = _along(ring, np.asarray(shapely.simplify(ring, tolerance_m).coords)[:-1])
        new = b.add_nodes(shapely.get_coordinates(shapely.line_interpolate_point(ring, pos)))
        rings.nodes[r].extend(zip(pos, new))
        nodes.append(new)
    for c, g in enumerate(rd.chains):
        pos = _along(g, np.asarray(shapely.simplify(g, 5.0).coords))
        pos = pos[(pos > 1e-6) & (pos < g.length - 1e-6)]  # the chain's ends are nodes already
        new = b.add_nodes(shapely.get_coordinates(shapely.line_interpolate_point(g, pos)))
        rd.nodes[c].extend(zip(pos, new))
        ends = [n for s, n in rd.nodes[c] if s <= 1e-6 or s >= g.length - 1e-6]
        nodes.append(np.concatenate([new, np.asarray(ends, dtype=np.int64)]))
    return _Anchors(np.unique(np.concatenate(nodes)).astype(np.int64))


def _bridge_components(
    b: _Builder,
    anchors: _Anchors,
    point_node: np.ndarray,
    needed: np.ndarray,
    blocker: Blocker,
    max_m: float,
    gated: list,
    k: int = 8,
) -> None:
    """Join every part of the network that holds a ``needed`` node (an entrance, a task's or the
    depot's point) and is cut off from the depot/start/end points, by the shortest straight link
    (not across a working area, at most ``max_m`` long) from one of its anchors to one of the
    joined part's, nearest part first. A road piece that leads nowhere needed is left alone; a
    part that no such link reaches (an island inside a plot, reached along its working lines)
    stays cut off."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    n = len(b.node_xy)
    if len(anchors.node) < 2 or len(point_node) == 0:
        return
    xy = np.asarray(b.node_xy, dtype=float)
    hopeless = np.zeros(n, bool)  # anchors of parts nothing joins
    e = np.array([(u, v) for u, v, *_ in b.edges], dtype=np.int64).reshape(-1, 2)
    _, comp = connected_components(coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n)), directed=False)
    while True:  # each link merges two parts: their labels are merged, not recomputed
        main = np.bincount(comp[point_node]).argmax()
        joined = comp[anchors.node] == main
        wanted = np.isin(comp[anchors.node], np.unique(comp[needed]))
        cut = ~joined & wanted & ~hopeless[anchors.node]
        if not cut.any() or not joined.any():
            return
        inside, outside = anchors.node[joined], anchors.node[cut]
        d, j = cKDTree(xy[inside]).query(xy[outside], k=min(k, len(inside)))
        d, j = d.reshape(len(outside), -1), j.reshape(len(outside), -1)
        order = np.argsort(d, axis=None)
        order = order[d.reshape(-1)[order] <= max_m]
        q, c = outside[order // d.shape[1]], inside[j.reshape(-1)[order]]
        if len(q) == 0:
            return
        ok = ~blocker.blocked(xy[q], xy[c]) & through_gates(xy[q], xy[c], gated)
        if ok.any():
            first = int(np.argmax(ok))
            b.add_straight(int(q[first]), int(c[first]), kind=EDGE_FREE)
            comp[comp == comp[q[first]]] = comp[c[first]]
        else:  # the nearest cut-off part cannot be joined: leave it, try the others
            hopeless[anchors.node[comp[anchors.node] == comp[q[0]]]] = True


def _headland_rings(plot_polygons, plot_headland_m) -> _Rings:
    """Headland centre-line rings per plot."""
    head_rings: list[LineString] = []
    ring_plot: list[int] = []
    for p, (poly, h) in enumerate(zip(plot_polygons, plot_headland_m)):
        inner = poly.buffer(-h / 2.0, join_style="mitre")
        for part in shapely.get_parts(inner):
            if isinstance(part, Polygon) and not part.is_empty:
                for r in oriented_rings(part):
                    head_rings.append(r)
                    ring_plot.append(p)
    return _Rings(head_rings, ring_plot, [[] for _ in head_rings])


def _connect_entrances(b, rings: _Rings, piece_plot, line_piece, ends_xy, entrance_node, blocker) -> None:
    """Entrances -> their plot's nearest headland ring, straight across the headland."""
    head_rings, ring_plot_arr = rings.rings, np.asarray(rings.plot)
    line_plot = np.asarray(piece_plot)[line_piece]
    for p in np.unique(line_plot):
        rids = np.flatnonzero(ring_plot_arr == p)
        if len(rids) == 0:
            continue
        lines_p = np.flatnonzero(line_plot == p)
        pts = ends_xy[lines_p].reshape(-1, 2)
        which, pos = _ring_of(pts, [head_rings[r] for r in rids])
        foot = shapely.get_coordinates(
            [shapely.line_interpolate_point(head_rings[rids[w]], s) for w, s in zip(which, pos)]
        )
        ok = ~blocker.blocked(pts, foot)
        feet = b.add_nodes(foot)
        for q in np.flatnonzero(ok):
            line, ent = divmod(q, 2)
            rings.nodes[rids[which[q]]].append((pos[q], feet[q]))
            b.add_straight(int(entrance_node[lines_p[line], ent]), int(feet[q]))


def _road_chains(b, roads: list[Road]) -> _Roads:
    """Roads: noded where they cross, merged between junctions (and where the class or speed
    limit changes); a node at each chain end."""
    lines = [r.line for r in roads]
    pieces = [g for g in shapely.get_parts(shapely.node(MultiLineString(lines))) if g.length > 0]
    # each noded piece lies on the road it came from: the one nearest its middle
    mids = shapely.line_interpolate_point(pieces, 0.5, normalized=True)
    src = shapely.STRtree(lines).query_nearest(mids, all_matches=False)[1]
    groups: dict[tuple, list] = {}
    for piece, q in zip(pieces, src):
        groups.setdefault(groups_key(roads[q]), []).append((piece, roads[q]))
    road_chains, road_of = [], []
    for members in groups.values():
        merged = shapely.line_merge(MultiLineString([m for m, _ in members]))
        for g in shapely.get_parts(merged):
            if g.length > 0:
                road_chains.append(g)
                road_of.append(members[0][1])
    key_node: dict[tuple, int] = {}
    road_nodes: list[list] = [[] for _ in road_chains]

    def node_at(xy) -> int:
        key = (round(xy[0], 2), round(xy[1], 2))
        if key not in key_node:
            key_node[key] = int(b.add_nodes(xy)[0])
        return key_node[key]

    for c, g in enumerate(road_chains):
        for s, xy in ((0.0, g.coords[0]), (g.length, g.coords[-1])):
            road_nodes[c].append((s, node_at(xy)))
    # a junction inside a chain (a track leaving a tertiary road: merged per class, the road runs
    # through it) is a node of every chain through it
    junctions = _junctions(pieces, [groups_key(roads[q]) for q in src])
    if len(junctions):
        tree = shapely.STRtree(shapely.points(junctions))
        for c, g in enumerate(road_chains):
            for q in tree.query(g, predicate="dwithin", distance=0.01):
                pos = float(g.project(shapely.Point(junctions[q])))
                if 1e-6 < pos < g.length - 1e-6:
                    road_nodes[c].append((pos, node_at(junctions[q])))
    return _Roads(road_chains, road_of, road_nodes, key_node)


def groups_key(road: Road) -> tuple:
    """What keeps roads apart in the network's chains: their class and speed limit."""
    return (road.highway or "", road.maxspeed_kmh or 0.0)


def _junctions(pieces: list, keys: list) -> np.ndarray:
    """The noded pieces' end points where not exactly two pieces of one kind meet (a junction,
    a dead end, a change of class): (J, 2)."""
    count: dict[tuple, int] = {}
    kinds: dict[tuple, set] = {}
    where: dict[tuple, tuple] = {}
    for piece, k in zip(pieces, keys):
        for xy in (piece.coords[0], piece.coords[-1]):
            key = (round(xy[0], 2), round(xy[1], 2))
            count[key] = count.get(key, 0) + 1
            kinds.setdefault(key, set()).add(k)
            where[key] = xy
    out = [where[key] for key in count if count[key] != 2 or len(kinds[key]) > 1]
    return np.asarray(out, dtype=float).reshape(-1, 2)


def _connect_rings_to_roads(
    b, rings: _Rings, rd: _Roads, plot_headland_m, blocker, road_snap_m, tolerance_m, gated: set
) -> None:
    """Ring <-> road connectors: from ring corners and entrance feet to the nearest road (not for
    the plots with gates)."""
    road_chains = rd.chains
    road_tree = shapely.STRtree(road_chains)
    for r, ring in enumerate(rings.rings):
        if rings.plot[r] in gated:
            continue
        h = plot_headland_m[rings.plot[r]]
        corners = np.asarray(shapely.simplify(ring, tolerance_m).coords)[:-1]
        cand_pos = np.concatenate(
            [shapely.line_locate_point(ring, shapely.points(corners)), np.array([s for s, _ in rings.nodes[r]])]
        )
        cand_xy = shapely.get_coordinates(shapely.line_interpolate_point(ring, cand_pos))
        idx, dist = road_tree.query_nearest(shapely.points(cand_xy), return_distance=True, all_matches=False)
        pt_i, road_i = idx
        near = dist <= h / 2.0 + road_snap_m
        pt_i, road_i = pt_i[near], road_i[near]
        if len(pt_i) == 0:
            continue
        rs = np.array(
            [shapely.line_locate_point(road_chains[c], shapely.Point(cand_xy[q])) for q, c in zip(pt_i, road_i)]
        )
        rxy = shapely.get_coordinates([shapely.line_interpolate_point(road_chains[c], s) for c, s in zip(road_i, rs)])
        ok = ~blocker.blocked(cand_xy[pt_i], rxy)
        ring_side = b.add_nodes(cand_xy[pt_i])
        road_side = b.add_nodes(rxy)
        for q in np.flatnonzero(ok):
            rings.nodes[r].append((cand_pos[pt_i[q]], ring_side[q]))
            rd.nodes[road_i[q]].append((rs[q], road_side[q]))
            b.add_straight(int(ring_side[q]), int(road_side[q]))


def _connect_road_ends(b, rings: _Rings, rd: _Roads, plot_headland_m, blocker, road_snap_m, gated: set) -> None:
    """Road ends near a headland ring (a track leading to a field gate; not for the plots with
    gates, which are joined at them)."""
    idx = [r for r in range(len(rings.rings)) if rings.plot[r] not in gated]
    head_rings = [rings.rings[r] for r in idx]
    if not head_rings:
        return
    ring_tree = shapely.STRtree(head_rings)
    for _c, g in enumerate(rd.chains):
        for _s, xy in ((0.0, g.coords[0]), (g.length, g.coords[-1])):
            k, dist = ring_tree.query_nearest(shapely.Point(xy), return_distance=True, all_matches=False)
            r, dist = idx[int(k[0])], float(dist[0])
            if dist > plot_headland_m[rings.plot[r]] / 2.0 + road_snap_m:
                continue
            rp = shapely.line_locate_point(rings.rings[r], shapely.Point(xy))
            foot = shapely.get_coordinates(shapely.line_interpolate_point(rings.rings[r], rp))
            if blocker.blocked(np.asarray([xy]), foot)[0]:
                continue
            fn = int(b.add_nodes(foot)[0])
            rings.nodes[r].append((rp, fn))
            end_node = rd.key_node[(round(xy[0], 2), round(xy[1], 2))]
            b.add_straight(end_node, fn)


def _connect_points(b, rings: _Rings, rd: _Roads, points_xy, point_node, gated: set) -> None:
    """Depot / start / end points onto the nearest road or headland ring (of a plot without gates)."""
    ring_ids = [r for r in range(len(rings.rings)) if rings.plot[r] not in gated]
    targets = rd.chains + [rings.rings[r] for r in ring_ids]
    if not targets:
        return
    t_tree = shapely.STRtree(targets)
    for q, xy in enumerate(points_xy):
        t = int(t_tree.query_nearest(shapely.Point(xy), all_matches=False)[0])
        s = shapely.line_locate_point(targets[t], shapely.Point(xy))
        foot = shapely.get_coordinates(shapely.line_interpolate_point(targets[t], s))
        fn = int(b.add_nodes(foot)[0])
        (rd.nodes[t] if t < len(rd.chains) else rings.nodes[ring_ids[t - len(rd.chains)]]).append((s, fn))
        b.add_straight(int(point_node[q]), fn)


def _connect_gates(b, rings: _Rings, rd: _Roads, gates: Gates, blocker, road_snap_m) -> np.ndarray:
    """Each gate: a node on its plot's boundary, joined straight to the nearest point of the
    plot's headland ring and to the nearest road within ``road_snap_m``. Returns the gates' nodes."""
    nodes = b.add_nodes(gates.xy)
    road_tree = shapely.STRtree(rd.chains) if rd.chains else None
    for g, (xy, p) in enumerate(zip(gates.xy, gates.plot)):
        pt = shapely.Point(xy)
        mine = [r for r in range(len(rings.rings)) if rings.plot[r] == p]
        if mine:
            r = min(mine, key=lambda r: rings.rings[r].distance(pt))
            s = rings.rings[r].project(pt)
            foot = shapely.get_coordinates(rings.rings[r].interpolate(s))
            if not blocker.blocked(np.asarray([xy]), foot)[0]:
                fn = int(b.add_nodes(foot)[0])
                rings.nodes[r].append((s, fn))
                b.add_straight(int(nodes[g]), fn)
        if road_tree is not None:
            c, dist = road_tree.query_nearest(pt, return_distance=True, all_matches=False)
            c, dist = int(c[0]), float(dist[0])
            if dist <= road_snap_m:
                s = rd.chains[c].project(pt)
                foot = shapely.get_coordinates(rd.chains[c].interpolate(s))
                fn = int(b.add_nodes(foot)[0])
                rd.nodes[c].append((s, fn))
                b.add_straight(int(nodes[g]), fn)
    return nodes
