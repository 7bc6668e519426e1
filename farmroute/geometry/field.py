"""The field model: plots → headlands, working areas, working lines and the drivable network."""

from __future__ import annotations

import dataclasses
import logging
import time
from dataclasses import dataclass, field

import numpy as np
import shapely
from shapely.geometry import LinearRing, MultiPolygon, Polygon

from farmroute.errors import InputError
from farmroute.geometry.block_paths import shortest_paths
from farmroute.geometry.headland import Rounds, headland_rounds
from farmroute.geometry.lines import SweepLines, best_direction, extend_to_swaths, polygon_pieces, sweep
from farmroute.geometry.network import Gates, Network, build_network, outline
from farmroute.geometry.paths import NetworkPaths
from farmroute.io.fields import FieldInput, PlotInput, Road
from farmroute.io.projection import FarmFrame

log = logging.getLogger("farmroute")

MAX_REPAIR_AREA_CHANGE = 0.01
MAX_LINES = 5000
MIN_PIECE_AREA_M2 = 1.0


@dataclass(frozen=True)
class PlotGeometry:
    id: str
    polygon: Polygon | MultiPolygon  # UTM
    headland_m: float
    pieces: tuple[Polygon, ...]  # working-area pieces (UTM)
    bearing_grid_deg: float | None
    bearing_true_deg: float | None  # true bearing of entrance 0 -> 1 of its lines, [0, 360)
    lines: SweepLines | None
    skipped: str | None = None  # why the plot is left out (nothing of it is planned)
    rounds: Rounds | None = None  # its headland rounds (and a small plot's core lines); None: skip

    @property
    def has_lines(self) -> bool:
        return self.lines is not None and self.lines.count > 0

    @property
    def area_ha(self) -> float:
        return self.polygon.area / 1e4

    @property
    def working_area_ha(self) -> float:
        return sum(p.area for p in self.pieces) / 1e4


@dataclass
class FieldModel:
    """Everything the geometry produced for one field file and operation."""

    frame: FarmFrame
    source: str
    working_width_m: float
    turning_radius_m: float
    plots: list[PlotGeometry]
    roads: list[Road]  # in metres (UTM), outside the working areas
    gates: Gates  # where vehicles enter and leave plots (none: anywhere a road meets them)
    points_xy: np.ndarray  # (P, 2) depot / start / end points
    points_lonlat: list[tuple[float, float]]
    depot_index: int | None  # index into points of the depot
    network: Network
    paths: NetworkPaths
    timings_s: dict = field(default_factory=dict)
    tolerance_m: float = 0.5  # how far a transfer may cut into a working area (metres)
    headland_mode: str = "skip"  # the operation's headland setting (last | first | any | skip)

    @property
    def active_plots(self) -> list[PlotGeometry]:
        return [p for p in self.plots if p.skipped is None]


def _check_holes(plot: PlotInput, path: str) -> None:
    for _k, poly in enumerate(polygon_pieces(plot.polygon)):
        ext = LinearRing(poly.exterior.coords)
        for h, ring in enumerate(poly.interiors):
            if LinearRing(ring.coords).intersects(ext):
                raise InputError(
                    f"hole {h + 1} touches the outer boundary",
                    path=path,
                    item=f"{plot.feature}",
                    fix="draw the obstacle as a notch in the outline, or keep the hole strictly inside",
                )


def _repair(plot: PlotInput, poly_utm, path: str):
    if poly_utm.is_valid:
        return poly_utm
    reason = shapely.is_valid_reason(poly_utm)
    fixed = shapely.make_valid(poly_utm)
    fixed = shapely.union_all([g for g in shapely.get_parts(fixed) if isinstance(g, (Polygon, MultiPolygon))])
    change = abs(fixed.area - poly_utm.area) / max(poly_utm.area, 1e-9) if poly_utm.area > 0 else 1.0
    # a bow-tie's signed area can be ~0; compare against the repaired area too
    if fixed.is_empty or change > MAX_REPAIR_AREA_CHANGE:
        raise InputError(
            f"invalid polygon ({reason}); repairing it would change its area by more than {MAX_REPAIR_AREA_CHANGE:.0%}",
            path=path,
            item=plot.feature,
            fix="redraw the boundary without self-intersections",
        )
    log.warning("%s: %s was invalid (%s); repaired (area change %.2f%%)", path, plot.feature, reason, 100 * change)
    return fixed


def build_field_model(
    field: FieldInput,
    working_width_m: float,
    headland_width_m: float | None,
    turning_radius_m: float,
    min_line_length_m: float | None,
    points_lonlat: list[tuple[float, float]],
    depot_index: int | None,
    point_labels: list[tuple[str, str]] | None = None,
    tolerance_m: float = 0.5,
    frame: FarmFrame | None = None,
    headland_mode: str = "last",
    free_travel_max_m: float = float("inf"),
    free_travel: bool = True,
) -> FieldModel:
    """Run the geometry: working areas, lines per plot, the network and its shortest paths.

    ``points_lonlat`` are the depot and every vehicle start/end point (deduplicated). ``frame``
    forces the metric frame (default: the UTM zone of the plots' centre). Straight drives
    cross-country longer than ``free_travel_max_m`` are warned about, or with ``free_travel``
    False not used (:func:`farmroute.geometry.network.build_network`).
    """
    if working_width_m <= 0:
        raise InputError(
            f"must be > 0 (got {working_width_m:g})",
            item="working width",
            fix="give a positive working width in metres",
        )
    labels = point_labels or [
        ("the depot" if q == depot_index else "a vehicle start/end point", field.path)
        for q in range(len(points_lonlat))
    ]
    t0 = time.perf_counter()
    coords = shapely.get_coordinates([p.polygon for p in field.plots])
    lon0, lat0 = (coords.min(axis=0) + coords.max(axis=0)) / 2.0  # robust to invalid polygons
    frame = frame or FarmFrame.for_lonlat(float(lon0), float(lat0))
    min_len = working_width_m if min_line_length_m is None else min_line_length_m
    points_xy = frame.xy(points_lonlat)
    toward = points_xy[depot_index] if depot_index is not None else points_xy.mean(axis=0)
    plots = [
        _plot_geometry(plot, frame, field.path, working_width_m, headland_width_m, min_len, headland_mode, toward)
        for plot in field.plots
    ]
    active = _active_plots(plots, field.path)
    _report_extent(frame, active, float(lon0), float(lat0), field.path)
    t1 = time.perf_counter()

    pieces, piece_plot, ends_xy, line_piece = _working_pieces(active)
    n_tasks = len(ends_xy) + sum(len(p.rounds.tasks()) for p in active if p.rounds is not None)
    if n_tasks > MAX_LINES:
        raise InputError(
            f"{n_tasks} working lines and headland rounds at a width of {working_width_m:g} m: more than "
            f"farmroute plans at once ({MAX_LINES})",
            path=field.path,
            fix="check the working width (metres), or plan the farm in parts",
        )
    _check_points(points_xy, points_lonlat, active, labels, tolerance_m)
    roads = _clip_roads([dataclasses.replace(r, line=frame.project(r.line)) for r in field.roads], active, field.path)
    gates = _gates(field, frame, plots, active)
    holes = obstacle_holes(active)
    net = build_network(
        pieces,
        piece_plot,
        [p.polygon for p in active],
        [p.headland_m for p in active],
        ends_xy,
        line_piece,
        points_xy,
        roads,
        tolerance_m=tolerance_m,
        holes=holes,
        task_points_xy=headland_points(active),
        task_points_plot=headland_point_plots(active),
        free_travel_max_m=free_travel_max_m,
        free_travel=free_travel,
        gates=gates,
    )
    net.entrance_node = _task_entrances(active, net.entrance_node, net.task_point_node)
    t2 = time.perf_counter()
    paths = shortest_paths(net)
    t3 = time.perf_counter()
    return FieldModel(
        frame=frame,
        source=field.path,
        working_width_m=working_width_m,
        turning_radius_m=turning_radius_m,
        plots=plots,
        roads=roads,
        gates=gates,
        points_xy=points_xy,
        points_lonlat=list(points_lonlat),
        depot_index=depot_index,
        network=net,
        paths=paths,
        timings_s={"geometry": t1 - t0, "network": t2 - t1, "shortest_paths": t3 - t2},
        tolerance_m=tolerance_m,
        headland_mode=headland_mode,
    )


def obstacle_holes(plots: list[PlotGeometry]) -> list[Polygon]:
    """The plots' holes that are obstacles (ponds, woods): every hole except one that holds
    another plot (an enclave, reached across the hole)."""
    out = []
    for p in plots:
        for poly in polygon_pieces(p.polygon):
            for r in poly.interiors:
                hole = Polygon(r)
                if not any(q is not p and hole.intersects(q.polygon) for q in plots):
                    out.append(hole)
    return out


def headland_point_plots(plots: list[PlotGeometry]) -> np.ndarray:
    """The index in ``plots`` of each of :func:`headland_points`' points."""
    out = [k for k, p in enumerate(plots) if p.rounds is not None for *_, points in p.rounds.tasks() for _ in points]
    return np.asarray(out, dtype=np.int64)


def headland_points(plots: list[PlotGeometry]) -> np.ndarray:
    """The network points of the headland tasks, in task order: each round's entry point, each
    core line's two ends (see :func:`farmroute.problem.build.task_graph_from_model`)."""
    pts = [q for p in plots if p.rounds is not None for *_, points in p.rounds.tasks() for q in points]
    return np.asarray(pts, dtype=float).reshape(-1, 2)


def _task_entrances(plots: list[PlotGeometry], line_nodes: np.ndarray, nodes: np.ndarray) -> np.ndarray:
    """The entrance nodes (N, 2) of every task in task order (per plot: its lines, its rounds,
    its core lines) from the lines' entrance nodes and the headland points' nodes: a round's two
    entrances are its entry point, a core line's its two ends."""
    out, q, n = [], 0, 0
    for p in plots:
        if p.has_lines and p.lines is not None:
            out += line_nodes[n : n + p.lines.count].tolist()
            n += p.lines.count
        for *_, points in p.rounds.tasks() if p.rounds is not None else ():
            out.append([nodes[q], nodes[q + len(points) - 1]])  # a round: both at its one point
            q += len(points)
    return np.asarray(out, dtype=np.int64).reshape(-1, 2)


def _plot_geometry(
    plot: PlotInput,
    frame: FarmFrame,
    path: str,
    working_width_m: float,
    headland_width_m: float | None,
    min_len: float,
    headland_mode: str = "last",
    toward=(0.0, 0.0),
) -> PlotGeometry:
    """One plot: repaired polygon, headland, working-area pieces, working lines and headland
    rounds (or why it is left out)."""
    _check_holes(plot, path)
    poly = _repair(plot, frame.project(plot.polygon), path)
    h = plot.headland_width_m or headland_width_m or 2.0 * working_width_m
    g = _inner_geometry(plot, frame, path, poly, h, working_width_m, min_len)
    if headland_mode == "skip":
        return g
    rounds = headland_rounds(poly, h, working_width_m, g.has_lines, toward)
    # a plot too small for its headland (or without a line long enough) is worked in rounds
    left_out = rounds.left_out if not g.has_lines else None
    lines = extend_to_swaths(g.lines, list(g.pieces), working_width_m) if g.lines is not None else None
    return PlotGeometry(
        g.id, poly, h, g.pieces, g.bearing_grid_deg, g.bearing_true_deg, lines, skipped=left_out, rounds=rounds
    )


def _inner_geometry(
    plot: PlotInput, frame: FarmFrame, path: str, poly, h: float, working_width_m: float, min_len: float
) -> PlotGeometry:
    """The plot's working area inside its headland and its working lines (or why none)."""
    wa = poly.buffer(-h, join_style="mitre")
    pieces = tuple(p for p in polygon_pieces(wa) if p.area >= MIN_PIECE_AREA_M2)
    if not pieces:
        return PlotGeometry(plot.id, poly, h, (), None, None, None, skipped=f"too small for its {h:g} m headland")
    pc = poly.representative_point()
    pc = shapely.Point(frame.lonlat([pc.x, pc.y])[0])
    try:
        if plot.swath_angle_deg is not None:
            grid = frame.true_to_grid_bearing(plot.swath_angle_deg, pc.x, pc.y) % 180.0
            lines = sweep(list(pieces), grid, working_width_m, min_len)
        else:
            lines = best_direction(list(pieces), working_width_m, min_len)
            grid = lines.bearing_deg
    except ValueError as exc:  # absurdly many passes: a width in the wrong unit
        raise InputError(
            f"a working width of {working_width_m:g} m gives {exc}",
            path=path,
            item=f"plot {plot.id}",
            fix="give the working width in metres",
        ) from None
    true = frame.grid_to_true_bearing(grid, pc.x, pc.y)  # of entrance 0 -> 1, [0, 360)
    skipped = None if lines.count else "no working line is longer than the minimum"
    return PlotGeometry(plot.id, poly, h, pieces, grid, true, lines, skipped=skipped)


def _active_plots(plots: list[PlotGeometry], path: str) -> list[PlotGeometry]:
    """The plots with work (lines or rounds); the others are reported as left out (an error when
    none is left)."""
    active = [p for p in plots if p.skipped is None]
    if not active:
        raise InputError(
            f"no plot has any working line or headland round left "
            f"({len(plots)} plot(s), e.g. {plots[0].id}: {plots[0].skipped})",
            path=path,
            fix="use a narrower {opt:headland_m} or {opt:width_m}, or check the plot outlines",
        )
    for p in plots:
        if p.skipped:
            log.warning("%s: plot %s (%.2f ha) %s; skipped (left out of the plan)", path, p.id, p.area_ha, p.skipped)
    return active


def _working_pieces(active: list[PlotGeometry]) -> tuple[list, list, np.ndarray, np.ndarray]:
    """Working-area pieces of all plots, the plot of each, the line ends and the piece of each line."""
    pieces, piece_plot, ends, line_piece = [], [], [], []
    for pi, p in enumerate(active):
        if not p.has_lines:
            continue
        assert p.lines is not None
        base = len(pieces)
        pieces.extend(p.pieces)
        piece_plot.extend([pi] * len(p.pieces))
        ends.append(p.lines.ends_xy)
        line_piece.append(p.lines.piece + base)
    if not ends:
        return pieces, piece_plot, np.zeros((0, 2, 2)), np.zeros(0, dtype=np.int64)
    return pieces, piece_plot, np.concatenate(ends), np.concatenate(line_piece)


def _clip_roads(roads: list[Road], plots, path) -> list[Road]:
    """Roads are used only outside the working areas (a road drawn across a field is not a
    licence to drive through the crop); each piece keeps its road's class and speed limit."""
    if not roads:
        return roads
    out: list[Road] = []
    crossed: dict[int, set] = {}
    work = [piece for p in plots for piece in p.pieces]
    tree = shapely.STRtree(work)
    owner = [p.id for p in plots for _ in p.pieces]
    for k, r in enumerate(roads):
        near = tree.query(r.line, predicate="intersects")
        crossing = {owner[i] for i in near if r.line.crosses(work[i]) or r.line.within(work[i])}
        if crossing:
            crossed[k] = crossing
            outside = r.line.difference(shapely.union_all([work[i] for i in near]))
            out.extend(
                dataclasses.replace(r, line=g) for g in shapely.get_parts(shapely.line_merge(outside)) if g.length > 0.5
            )
        else:
            out.append(r)
    if crossed:
        first = sorted(crossed)[:3]
        log.warning(
            "%s: %d road(s) cross working areas (road %s: plot %s%s); only their parts outside working areas are used",
            path,
            len(crossed),
            first[0] + 1,
            ", ".join(sorted(crossed[first[0]])),
            ", …" if len(crossed) > 1 else "",
        )
    return out


GATE_SNAP_M = 25.0  # a gate this far from a plot's boundary belongs to it (snapped onto it)


def _gates(field: FieldInput, frame: FarmFrame, plots: list[PlotGeometry], active: list[PlotGeometry]) -> Gates:
    """The field file's gates on the outer boundaries of their plots (the nearest within
    GATE_SNAP_M); ``Gates.plot`` indexes ``active``, a skipped plot's gates are dropped."""
    if not field.gates_lonlat:
        return Gates(np.zeros((0, 2)), np.zeros(0, dtype=np.int64))
    xy = frame.xy(field.gates_lonlat)
    rings = [outline(p.polygon) for p in plots]
    d = np.array([[r.distance(shapely.Point(q)) for r in rings] for q in xy])
    which = d.argmin(axis=1)
    for q, (lon, lat) in enumerate(field.gates_lonlat):
        if d[q, which[q]] > GATE_SNAP_M:
            raise InputError(
                f"gate at [{lon:.6f}, {lat:.6f}] is {d[q, which[q]]:,.0f} m from the nearest plot's boundary",
                path=field.path,
                fix=f"put each gate (a Point with role 'gate') on its plot's boundary, within {GATE_SNAP_M:.0f} m",
            )
    feet = [rings[w].interpolate(rings[w].project(shapely.Point(q))) for q, w in zip(xy, which)]
    snapped = shapely.get_coordinates(feet).reshape(-1, 2)
    index = {id(p): k for k, p in enumerate(active)}
    keep = [q for q, w in enumerate(which) if id(plots[w]) in index]
    if len(keep) < len(which):
        log.info("%s: %d gate(s) of skipped plots are not used", field.path, len(which) - len(keep))
    return Gates(snapped[keep].reshape(-1, 2), np.array([index[id(plots[which[q]])] for q in keep], dtype=np.int64))


MAX_POINT_DISTANCE_M = 50_000.0
WIDE_FARM_M = 30_000.0


def _check_points(points_xy, points_lonlat, plots, labels, tolerance_m) -> None:
    """Depot and start/end points: outside every working area, and near the farm."""
    pts = shapely.points(points_xy)
    every = shapely.union_all([p.polygon for p in plots])
    for q, pt in enumerate(pts):
        what, path = labels[q]
        lon, lat = points_lonlat[q]
        dist = every.distance(pt)
        if dist > MAX_POINT_DISTANCE_M:
            raise InputError(
                f"{what} at [{lon:.6f}, {lat:.6f}] is {dist / 1000:,.0f} km from the nearest plot",
                path=path,
                fix="check it is [lon, lat] (longitude first) and belongs to this farm",
            )
        for p in plots:
            if any(piece.buffer(-tolerance_m).contains(pt) for piece in p.pieces):
                raise InputError(
                    f"{what} at [{lon:.6f}, {lat:.6f}] lies inside the working area of plot {p.id}",
                    path=path,
                    fix="move it to the yard, a road or a headland",
                )


def _report_extent(frame, plots, lon0, lat0, path) -> None:
    xmin, ymin, xmax, ymax = shapely.union_all([p.polygon for p in plots]).bounds
    span = max(xmax - xmin, ymax - ymin)
    log.info(
        "%s: %d plot(s) around %.4f°%s %.4f°%s, %s, spanning %.1f km",
        path,
        len(plots),
        abs(lat0),
        "N" if lat0 >= 0 else "S",
        abs(lon0),
        "E" if lon0 >= 0 else "W",
        frame.epsg,
        span / 1000,
    )
    if span > WIDE_FARM_M:
        log.warning(
            "%s: the plots span %.0f km; they are planned as one farm, with travel between them "
            "on the network (straight lines around the fields when no roads are given)",
            path,
            span / 1000,
        )
