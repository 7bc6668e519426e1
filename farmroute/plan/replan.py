"""Dynamic replanning (EDVRP.md, "Dynamic arrangement"): the second-phase problem at a moment T.

At T every vehicle is somewhere on its phase-1 timeline. The phase-2 task graph holds

- a **rest line** ``<line>@T`` for each vehicle inside a working line: the part not yet worked,
  entered at its current point (entrance 0) and left at the line's own exit (entrance 1), forced
  as that vehicle's first task, same direction;
- a **position task** ``<vehicle>@T`` (length 0, both entrances at the vehicle's point) for each
  vehicle on a transfer: its point is joined to the drivable network (the edge it is on is split
  there) and the task is forced first, so that the vehicle's route starts there and, if it gets
  nothing else, still drives back to its end point;
- every line not started by T, and the lines of added plots (the same field model: working
  lines and network are rebuilt with the new plots).

A vehicle at its start (or unused) starts from its start point, a vehicle back at its end from
its end point. A withdrawn vehicle keeps its forced task (it finishes its line or leaves its
transfer) and drives to its end point; it takes nothing new. The other vehicles share the rest.

Distances of the phase-2 tables: between lines and points, the rebuilt network's shortest
distances (turning model included, as in a plan); from a vehicle's point inside a line, along the
line to either of its ends. Every phase-2 vehicle sets off at T.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, replace
from types import SimpleNamespace

import numpy as np
import shapely

from farmroute.errors import InputError
from farmroute.geometry.field import FieldModel
from farmroute.geometry.join import join_point
from farmroute.geometry.lines import polygon_pieces
from farmroute.geometry.network import Blocker
from farmroute.geometry.paths import NetworkPaths
from farmroute.geometry.projection import FarmFrame
from farmroute.io.fields import FieldInput, PlotInput
from farmroute.io.fleet import Fleet
from farmroute.plan.evaluate import Evaluation
from farmroute.plan.plan import Plan
from farmroute.plan.timeline import Timeline, format_duration
from farmroute.problem.build import problem_from
from farmroute.problem.task_graph import TaskGraph, Vehicle

log = logging.getLogger("farmroute")

SUFFIX = "@T"
# added plots may touch the plan's plots (neighbouring fields share boundaries, with slivers from
# rounded coordinates), not overlap one by more than this share of the smaller plot
OVERLAP_SHARE = 0.01


@dataclass(frozen=True)
class Phase1:
    """What was planned (and run until T): the inputs, the task graph, the plan and its timeline."""

    field: FieldInput
    fleet: Fleet
    graph: TaskGraph
    plan: Plan
    timeline: Timeline
    width_m: float | None = None
    headland_m: float | None = None


@dataclass(frozen=True)
class VehicleAtT:
    vehicle: int
    name: str
    status: str  # "at start" | "working" | "transfer" | "finished" | "unused"
    xy: np.ndarray  # metres, the task graph's CRS
    line: int | None  # phase-1 line: the one being worked, or the one the transfer leads to
    entrance: int | None  # working: the entrance the line was entered at
    along_m: float  # driven along the current segment
    segment_length_m: float
    removed: bool
    forced: int | None = None  # phase-2 line index of its forced first task
    connector_m: float = 0.0  # transfer: straight drive from its point to the network (0: on it)


@dataclass
class Phase2:
    t_s: float
    graph: TaskGraph  # every vehicle; lines: forced tasks, lines not started, added lines
    fixed_first: dict  # vehicle -> (phase-2 line, entrance 0)
    active: tuple[int, ...]  # vehicles that may take new lines
    states: tuple[VehicleAtT, ...]
    model: FieldModel  # the rebuilt field model (added plots included)
    done: tuple[int, ...]  # phase-1 lines worked completely by T
    in_progress: tuple[int, ...]  # phase-1 lines being worked at T
    remaining: tuple[int, ...]  # phase-1 lines not started by T
    added_plots: tuple[str, ...]
    added_lines: tuple[str, ...]
    kind: tuple[str, ...]  # per phase-2 line: "rest" | "position" | "line" | "added"

    @property
    def removed(self) -> tuple[int, ...]:
        return tuple(s.vehicle for s in self.states if s.removed)


def _merge_fields(field: FieldInput, added: FieldInput | None, frame: FarmFrame) -> FieldInput:
    """The plan's field with the added plots (and roads); refuses clashing ids and overlaps."""
    if added is None:
        return field
    ids = {p.id for p in field.plots}
    old = [(p, shapely.make_valid(frame.project(p.polygon))) for p in field.plots]
    plots = []
    for p in added.plots:
        if p.id in ids:
            raise InputError(f"plot id {p.id!r} is already a plot of the plan", path=added.path, item=p.feature,
                             fix="give the added plot its own field_id")
        poly = shapely.make_valid(frame.project(p.polygon))
        for q, qpoly in old:
            area = poly.intersection(qpoly).area
            if area > OVERLAP_SHARE * min(poly.area, qpoly.area):
                raise InputError(f"plot {p.id} overlaps plot {q.id} of the plan by {area:,.0f} m² "
                                 f"({100 * area / min(poly.area, qpoly.area):.0f}% of the smaller)", path=added.path,
                                 item=p.feature, fix="add only plots that are not in the plan yet")
        plots.append(PlotInput(p.id, p.polygon, f"{added.path}: {p.feature}", p.swath_angle_deg, p.headland_width_m))
    if added.depot_lonlat is not None:
        log.warning("%s: the depot point is ignored (the plan's depot stays)", added.path)
    return FieldInput(path=field.path, plots=field.plots + tuple(plots), roads=field.roads + added.roads,
                      depot_lonlat=field.depot_lonlat)


def _check_same_lines(g1: TaskGraph, g: TaskGraph, field_path: str, added_ids=()) -> np.ndarray:
    """Index in ``g`` of each line of ``g1``; the rebuilt field model must give the plan's lines."""
    index = {lid: i for i, lid in enumerate(g.line_ids)}
    fix = "give the field and fleet files the plan was made from (--field, --fleet)"
    missing = [lid for lid in g1.line_ids if lid not in index]
    if missing:
        raise InputError(f"the field model no longer gives the plan's line {missing[0]} "
                         f"({len(missing)} line(s) missing); the inputs changed since the plan", path=field_path, fix=fix)
    idx = np.array([index[lid] for lid in g1.line_ids], dtype=np.int64)
    dl = np.abs(g.length_m[idx] - g1.length_m)
    de = np.abs(g.entrances_lonlat[idx] - g1.entrances_lonlat).max(axis=(1, 2))
    bad = np.flatnonzero((dl > 0.01) | (de > 2e-7))
    if len(bad):
        i = int(bad[0])
        raise InputError(f"line {g1.line_ids[i]} is not where the plan has it (length {g.length_m[idx[i]]:.2f} m "
                         f"vs {g1.length_m[i]:.2f} m); the inputs changed since the plan", path=field_path, fix=fix)
    extra = sorted(set(g.line_plot) - set(g1.line_plot) - set(added_ids))
    if extra:
        raise InputError(f"the field file has plot(s) {', '.join(extra)} that the plan does not; the inputs changed "
                         "since the plan", path=field_path,
                         fix="give the field file the plan was made from (--field), and new plots with --add-plots")
    if g.vehicle_names != g1.vehicle_names:
        raise InputError(f"the fleet has vehicles {', '.join(g.vehicle_names)}, the plan "
                         f"{', '.join(g1.vehicle_names)}", fix=fix)
    return idx


def check_changes(graph: TaskGraph, timeline: Timeline, t_s: float, remove: tuple[str, ...]) -> None:
    """Bad input for a replan: unknown or every vehicle removed, T outside the plan."""
    names = graph.vehicle_names
    for r in remove:
        if r not in names:
            raise InputError(f"unknown vehicle {r!r}", item="--remove-vehicle",
                             fix=f"choose from the plan's vehicles: {', '.join(names)}")
    if set(remove) >= set(names):
        raise InputError("removing every vehicle leaves nobody to finish the work", item="--remove-vehicle",
                         fix="keep at least one vehicle")
    span = timeline.makespan_s
    if not np.isfinite(t_s) or t_s < 0 or t_s > span:
        raise InputError(f"{t_s:,.0f} s is outside the plan (0 to {span:,.0f} s, {format_duration(span)} h)",
                         item="--at", fix="give a moment within the plan, e.g. 50% or 1h30m")


def build_phase2(phase1: Phase1, t_s: float, remove: tuple[str, ...] = (), added: FieldInput | None = None
                 ) -> Phase2:
    """The second-phase problem at ``t_s`` seconds (see the module docstring)."""
    g1, tl = phase1.graph, phase1.timeline
    check_changes(g1, tl, t_s, tuple(remove))
    removed = set(remove)
    raw = tl.state_at(t_s)
    done = sorted({s.line for segs in tl.segments for s in segs if s.kind == "work" and s.end_s <= t_s})
    states = []
    for k, s in enumerate(raw):
        line = g1.line_index(s.line) if s.line is not None else None
        states.append(VehicleAtT(k, s.vehicle, s.status, np.asarray(s.xy, dtype=float), line,
                                 s.entrance if s.status == "working" else None, float(s.along_m),
                                 float(s.segment_length_m), s.vehicle in removed))
    in_progress = [s.line for s in states if s.status == "working"]
    remaining = [i for i in range(g1.n_lines) if i not in set(done) | set(in_progress)]

    frame = FarmFrame.for_crs(g1.crs)
    field = _merge_fields(phase1.field, added, frame)
    problem = problem_from(field, phase1.fleet, phase1.width_m, phase1.headland_m, frame=frame)
    model, gf = problem.model, problem.graph
    added_ids = tuple(p.id for p in added.plots) if added is not None else ()
    to_full = _check_same_lines(g1, gf, phase1.field.path, added_ids)
    added_full = [i for i, p in enumerate(gf.line_plot) if p in set(added_ids)]
    if added is not None and not added_full:
        log.warning("%s: the added plots give no working lines", added.path)

    # vehicles on a transfer: their points join the network
    net = model.network
    blocker = Blocker([pc for p in model.active_plots for pc in p.pieces]
                      + [shapely.Polygon(r) for p in model.active_plots for poly in polygon_pieces(p.polygon)
                         for r in poly.interiors], 0.5)
    stub_node = {}
    for s in states:
        if s.status == "transfer":
            net, q, conn = join_point(net, s.xy, blocker, f"vehicle {s.name}")
            stub_node[s.vehicle] = q
            states[s.vehicle] = _with(s, connector_m=conn)
    paths = NetworkPaths.compute(net) if stub_node else model.paths

    # anchors: entrances of the lines used and network points; A = distances between them
    needed = list(dict.fromkeys([int(to_full[i]) for i in remaining + in_progress] + added_full))
    lpos = {f: j for j, f in enumerate(needed)}
    pnodes = list(dict.fromkeys([int(x) for x in gf.start_node] + [int(x) for x in gf.end_node]
                                + list(stub_node.values())))
    ppos = {q: len(needed) * 2 + j for j, q in enumerate(pnodes)}
    A = _anchor_distances(gf, paths, net, needed, pnodes)

    def anc(f, e):
        return 2 * lpos[f] + e

    # phase-2 lines: per line two ends, each with two (anchor, extra metres) options
    ids, plots, length, heading, ent_ll, kind = [], [], [], [], [], []
    opt_a, opt_x = [], []  # (2 N2, 2)
    fixed_first = {}
    for s in states:
        k = s.vehicle
        if s.status == "working":
            f = int(to_full[s.line])
            e_in, e_out = int(s.entrance), 1 - int(s.entrance)
            L = float(gf.length_m[f])
            done_m = min(max(s.along_m, 0.0), L)
            rest_m = L - done_m
            ids.append(g1.line_ids[s.line] + SUFFIX)
            plots.append(gf.line_plot[f])
            length.append(rest_m)
            heading.append(gf.heading_deg[f] if e_in == 0 else (gf.heading_deg[f] + 180.0) % 360.0)
            ent_ll.append([frame.lonlat(s.xy)[0], gf.entrances_lonlat[f, e_out]])
            kind.append("rest")
            opt_a += [[anc(f, e_in), anc(f, e_out)], [anc(f, e_out)] * 2]
            opt_x += [[done_m, rest_m], [0.0, 0.0]]
        elif s.status == "transfer":
            a = ppos[stub_node[k]]
            ids.append(s.name + SUFFIX)
            plots.append("")
            length.append(0.0)
            heading.append(0.0)
            ll = frame.lonlat(s.xy)[0]
            ent_ll.append([ll, ll])
            kind.append("position")
            opt_a += [[a, a], [a, a]]
            opt_x += [[0.0, 0.0], [0.0, 0.0]]
        else:
            continue
        fixed_first[k] = (len(ids) - 1, 0)
        states[k] = _with(s, forced=len(ids) - 1)
    for f, what in [(int(to_full[i]), "line") for i in remaining] + [(f, "added") for f in added_full]:
        ids.append(gf.line_ids[f])
        plots.append(gf.line_plot[f])
        length.append(float(gf.length_m[f]))
        heading.append(float(gf.heading_deg[f]))
        ent_ll.append(gf.entrances_lonlat[f])
        kind.append(what)
        opt_a += [[anc(f, 0)] * 2, [anc(f, 1)] * 2]
        opt_x += [[0.0, 0.0], [0.0, 0.0]]
    n2, m = len(ids), g1.n_vehicles
    if n2 == 0:
        raise InputError(f"at {format_duration(t_s)} h every line is worked and every vehicle is back; nothing to "
                         "replan", item="--at", fix="give an earlier moment, or add plots with --add-plots")
    opt_a, opt_x = np.asarray(opt_a, dtype=np.int64), np.asarray(opt_x, dtype=float)

    def between(a1, x1, a2, x2):
        """min over the options of x1 + A[a1, a2] + x2; a1 (R, 2), a2 (C, 2) -> (R, C)."""
        out = np.full((len(a1), len(a2)), np.inf)
        for o in range(a1.shape[1]):
            for p in range(a2.shape[1]):
                np.minimum(out, x1[:, o, None] + A[a1[:, o, None], a2[None, :, p]] + x2[None, :, p], out=out)
        return out

    flat = between(opt_a, opt_x, opt_a, opt_x)
    D = flat.reshape(n2, 2, n2, 2).transpose(0, 2, 1, 3).copy()
    idx = np.arange(n2)
    D[idx, idx, 0, 0] = 0.0
    D[idx, idx, 1, 1] = 0.0
    g2_index = {lid: i for i, lid in enumerate(ids)}
    for s in states:  # a vehicle in a turn finishes it as the turning model has it (not shorter)
        if s.status == "transfer" and s.line is not None and g1.line_ids[s.line] in g2_index:
            j, b = g2_index[g1.line_ids[s.line]], _target_entrance(tl, s.vehicle, t_s)
            rest = s.segment_length_m - s.along_m
            D[s.forced, j, :, b] = np.maximum(D[s.forced, j, :, b], rest)
    starts, start_ll = [], []  # a moving vehicle starts at its forced task (its O row: below)
    for s in states:
        k, v = s.vehicle, g1.vehicles[s.vehicle]
        if s.status in ("working", "transfer"):
            start_ll.append(tuple(float(x) for x in frame.lonlat(s.xy)[0]))
        elif s.status == "finished":
            starts.append((k, ppos[int(gf.end_node[k])]))
            start_ll.append(v.end_lonlat)
        else:  # at its start, or unused
            starts.append((k, ppos[int(gf.start_node[k])]))
            start_ll.append(v.start_lonlat)
    O = np.zeros((m, n2, 2))
    for k, a in starts:
        O[k] = between(np.array([[a, a]]), np.zeros((1, 2)), opt_a, opt_x).reshape(n2, 2)
    for k, (i, _) in fixed_first.items():  # the vehicle stands at its forced task's entrance 0
        O[k] = D[i, :, 0, :]
    ends = np.array([[ppos[int(q)]] * 2 for q in gf.end_node], dtype=np.int64)
    E = between(opt_a, opt_x, ends, np.zeros((m, 2))).reshape(n2, 2, m).transpose(2, 0, 1)
    vehicles = tuple(Vehicle(v.name, v.work_speed_mps, v.transfer_speed_mps, v.work_fuel_lps, v.transfer_fuel_lps,
                             start_ll[k], v.end_lonlat) for k, v in enumerate(g1.vehicles))
    plots_meta = tuple({**p, "added": p["id"] in added_ids} for p in gf.plots)
    drawing = _drawing(paths, net, needed, pnodes, opt_a, opt_x, states, fixed_first, ppos, gf)
    g2 = TaskGraph(crs=g1.crs, line_ids=tuple(ids), line_plot=tuple(plots), length_m=length, heading_deg=heading,
                   entrances_lonlat=np.asarray(ent_ll, dtype=float).reshape(n2, 2, 2), vehicles=vehicles, D=D, O=O,
                   E=E, working_width_m=gf.working_width_m, turning_radius_m=gf.turning_radius_m, plots=plots_meta,
                   paths=drawing, start_node=drawing.start_ids, end_node=drawing.end_ids)
    active = tuple(k for k in range(m) if k not in {g1.vehicle_names.index(r) for r in removed})
    return Phase2(t_s=float(t_s), graph=g2, fixed_first=fixed_first, active=active, states=tuple(states),
                  model=model, done=tuple(done), in_progress=tuple(in_progress), remaining=tuple(remaining),
                  added_plots=added_ids, added_lines=tuple(gf.line_ids[f] for f in added_full), kind=tuple(kind))


def _target_entrance(tl: Timeline, k: int, t_s: float) -> int:
    """The entrance the transfer running at ``t_s`` leads to (the next work segment's)."""
    segs = tl.segments[k]
    i = next(n for n, x in enumerate(segs) if x.start_s <= t_s < x.end_s)
    return int(segs[i + 1].entrance)


def _with(s: VehicleAtT, **kw) -> VehicleAtT:
    return replace(s, **kw)


def _anchor_distances(gf: TaskGraph, paths: NetworkPaths, net, needed: list[int], pnodes: list[int]) -> np.ndarray:
    """Distances between the anchors: the entrances of the needed lines (2 each, the plan's D with
    its turning model) and the network points (start/end points, vehicles' points)."""
    nl = len(needed)
    ent = gf.D[np.ix_(needed, needed)].transpose(0, 2, 1, 3).reshape(2 * nl, 2 * nl)
    ent_nodes = net.entrance_node[needed].reshape(-1)
    pe = paths.distances(np.asarray(pnodes), ent_nodes) if nl else np.zeros((len(pnodes), 0))
    pp = paths.distances(np.asarray(pnodes), np.asarray(pnodes))
    return np.block([[ent, pe.T], [pe, pp]])


def _drawing(paths, net, needed, pnodes, opt_a, opt_x, states, fixed_first, ppos, gf) -> _AnchorPaths:
    anchor_node = np.concatenate([net.entrance_node[needed].reshape(-1), np.asarray(pnodes)]).astype(np.int64)
    anchor_xy = net.node_xy[anchor_node]
    n2, m = len(opt_a) // 2, len(states)
    inner = {2 * s.forced: s.xy for s in states if s.status == "working"}  # a rest line's entrance 0
    options = [list(zip(opt_a[e].tolist(), opt_x[e].tolist())) for e in range(2 * n2)]
    points = [inner.get(e, anchor_xy[opt_a[e, 0]]) for e in range(2 * n2)]
    for s in states:  # starts
        k = s.vehicle
        if k in fixed_first:
            e = 2 * fixed_first[k][0]
            options.append(options[e])
            points.append(points[e])
        else:
            a = ppos[int(gf.end_node[k] if s.status == "finished" else gf.start_node[k])]
            options.append([(a, 0.0)])
            points.append(anchor_xy[a])
    for k in range(m):  # ends
        a = ppos[int(gf.end_node[k])]
        options.append([(a, 0.0)])
        points.append(anchor_xy[a])
    return _AnchorPaths(paths, anchor_node, points, options, n2, m)


class _AnchorPaths:
    """Draws the phase-2 routes along the network for ``build_timeline``, which asks for the path
    between two *ends* (a line's entrance, a vehicle's start or end point). Each end is a point
    with up to two (anchor, extra metres) options: a network node, or a point inside a line
    reached along the line from one of its ends."""

    def __init__(self, paths: NetworkPaths, anchor_node: np.ndarray, points: list, options: list, n2: int, m: int):
        self.paths, self.anchor_node, self.points, self.options = paths, anchor_node, points, options
        self.start_ids = 2 * n2 + np.arange(m)
        self.end_ids = 2 * n2 + m + np.arange(m)
        self.net = SimpleNamespace(entrance_node=np.arange(2 * n2).reshape(n2, 2))

    def path_xy(self, a: int, b: int) -> np.ndarray:
        pa, pb = self.points[a], self.points[b]
        if np.allclose(pa, pb, atol=1e-6):
            return np.vstack([pa, pa])
        best = None
        for oa, xa in self.options[a]:
            for ob, xb in self.options[b]:
                na, nb = int(self.anchor_node[oa]), int(self.anchor_node[ob])
                d = xa + float(self.paths.distances([na], [nb])[0, 0]) + xb
                if best is None or d < best[0]:
                    best = (d, xa, xb, na, nb)
        _, xa, xb, na, nb = best
        parts = ([pa[None]] if xa > 0 else []) + [self.paths.path_xy(na, nb)] + ([pb[None]] if xb > 0 else [])
        return np.vstack(parts)


def solve_phase2(p2: Phase2, solve_fn: Callable[[TaskGraph, dict], Plan]) -> Plan:
    """Solve phase 2: the vehicles that stay share every line (their forced tasks first); a
    withdrawn vehicle does its forced task only. ``solve_fn(graph, fixed_first)`` runs a solver."""
    g, fixed = p2.graph, p2.fixed_first
    removed = set(p2.removed)
    routes: list[list[tuple[int, int]]] = [[] for _ in range(g.n_vehicles)]
    for k in removed:
        if k in fixed:
            routes[k] = [fixed[k]]
    skip = {fixed[k][0] for k in removed if k in fixed}
    lines = [i for i in range(g.n_lines) if i not in skip]
    meta = {"solver": "none", "objective": "", "seed": None, "runtime_s": 0.0, "fallback": None, "stats": {}}
    if lines:
        active = list(p2.active)
        sub = g.subset(lines, active)
        pos = {i: j for j, i in enumerate(lines)}
        ff = {a: (pos[fixed[k][0]], fixed[k][1]) for a, k in enumerate(active) if k in fixed}
        plan = solve_fn(sub, ff)
        for a, k in enumerate(active):
            routes[k] = [(lines[i], e) for i, e in plan.routes[a]]
        meta = {"solver": plan.solver, "objective": plan.objective, "seed": plan.seed, "runtime_s": plan.runtime_s,
                "fallback": plan.fallback, "stats": plan.stats}
    return Plan.from_lists(routes, **meta)


# ---------------------------------------------------------------- figures over both phases

DEFINITIONS = {
    "t_s": "the replanning moment T, seconds since the operation began",
    "phase1": "what was driven up to T, from the phase-1 timeline (a segment running at T counts pro rata); "
              "time_s = T, a vehicle's time_s = the time it was under way before T",
    "phase2": "the evaluator on the phase-2 task graph (task_graph.json in this folder); times are durations from "
              "T, makespan_s = the last vehicle back, counted from T",
    "total": "phase 1 + phase 2 (the papers' two-phase totals); makespan_s = the clock time (from the operation's "
             "start) when the last vehicle is back; a vehicle's completion_s likewise",
    "planned": "the phase-1 plan as written, had nothing changed",
}


def _r(x, d=3):
    return round(float(x), d)


def replan_report(phase1: Phase1, p2: Phase2, plan2: Plan, ev2: Evaluation, planned_totals: dict | None = None,
                  inputs: dict | None = None) -> dict:
    """replan.json: the state at T, phase-1, phase-2 and two-phase figures (``DEFINITIONS``)."""
    g1, g2, t = phase1.graph, p2.graph, p2.t_s
    tl1 = phase1.timeline.until(t)
    frame = FarmFrame.for_crs(g1.crs)
    vehicles, tot1 = [], {"transfer_distance_m": 0.0, "work_distance_m": 0.0, "fuel_l": 0.0}
    completion = []
    for s in p2.states:
        k = s.vehicle
        segs1 = phase1.timeline.segments[k]
        v1 = tl1.vehicle_totals(k)
        under_way = min(t, phase1.timeline.finish_s(k)) if segs1 else 0.0
        for key in tot1:
            tot1[key] += v1[key]
        route2 = plan2.routes[k]
        if route2:
            done = t + float(ev2.time_s[k])
        elif segs1 and phase1.timeline.finish_s(k) <= t:
            done = phase1.timeline.finish_s(k)
        else:
            done = 0.0
        completion.append(done)
        lonlat = frame.lonlat(s.xy)[0]
        new = [g2.line_ids[i] for i, _ in route2 if p2.kind[i] in ("line", "added")]
        vehicles.append({
            "name": s.name, "removed": s.removed,
            "state_at_t": {"status": s.status, "line": g1.line_ids[s.line] if s.line is not None else None,
                           "along_m": _r(s.along_m), "segment_length_m": _r(s.segment_length_m),
                           "lonlat": [round(float(x), 7) for x in lonlat],
                           "forced_first": g2.line_ids[s.forced] if s.forced is not None else None,
                           **({"connector_m": _r(s.connector_m)} if s.status == "transfer" else {})},
            "phase1": {"lines_done": sum(1 for x in tl1.segments[k] if x.kind == "work" and x.end_s <= t
                                         and x.line in set(p2.done)),
                       "transfer_distance_m": _r(v1["transfer_distance_m"]), "work_distance_m": _r(v1["work_distance_m"]),
                       "time_s": _r(under_way), "fuel_l": _r(v1["fuel_l"], 5)},
            "phase2": {"route": [{"line": g2.line_ids[i], "entrance": e} for i, e in route2], "new_lines": len(new),
                       "transfer_distance_m": _r(ev2.transfer_m[k]), "work_distance_m": _r(ev2.work_m[k]),
                       "time_s": _r(ev2.time_s[k]), "fuel_l": _r(ev2.fuel_l[k], 5)},
            "total": {"transfer_distance_m": _r(v1["transfer_distance_m"] + ev2.transfer_m[k]),
                      "work_distance_m": _r(v1["work_distance_m"] + ev2.work_m[k]),
                      "fuel_l": _r(v1["fuel_l"] + ev2.fuel_l[k], 5), "completion_s": _r(done)},
        })
    p2_totals = {"transfer_distance_m": _r(ev2.distance_m), "work_distance_m": _r(ev2.work_distance_m),
                 "makespan_s": _r(ev2.makespan_s), "fuel_l": _r(ev2.total_fuel_l, 5)}
    doc = {
        "schema": "farmroute.replan/1",
        "t_s": _r(t), "t_fraction_of_planned_makespan": _r(t / phase1.timeline.makespan_s, 4)
        if phase1.timeline.makespan_s > 0 else None,
        "changes": {"removed_vehicles": [g1.vehicle_names[k] for k in p2.removed],
                    "added_plots": list(p2.added_plots), "added_lines": len(p2.added_lines)},
        "lines": {"plan": g1.n_lines, "done_by_t": len(p2.done), "in_progress_at_t": len(p2.in_progress),
                  "not_started": len(p2.remaining), "added": len(p2.added_lines),
                  "done_ids": [g1.line_ids[i] for i in p2.done],
                  "in_progress": [{"line": g1.line_ids[s.line], "vehicle": s.name, "entrance": s.entrance,
                                   "done_m": _r(s.along_m), "rest_m": _r(g2.length_m[s.forced]),
                                   "rest_line": g2.line_ids[s.forced]}
                                  for s in p2.states if s.status == "working"]},
        "phase1": {"time_s": _r(t), **{k: _r(v, 5 if k == "fuel_l" else 3) for k, v in tot1.items()}},
        "phase2": {"solver": plan2.solver, "planned_by": plan2.planned_by, "objective": plan2.objective,
                   "seed": plan2.seed, "checkpoint": plan2.stats.get("checkpoint"),
                   "runtime_s": _r(plan2.runtime_s, 4), "fallback": plan2.fallback, **p2_totals},
        "total": {"transfer_distance_m": _r(tot1["transfer_distance_m"] + ev2.distance_m),
                  "work_distance_m": _r(tot1["work_distance_m"] + ev2.work_distance_m),
                  "makespan_s": _r(max(completion)), "fuel_l": _r(tot1["fuel_l"] + ev2.total_fuel_l, 5)},
        **({"planned": planned_totals} if planned_totals is not None else {}),
        "vehicles": vehicles,
        **({"inputs": inputs} if inputs else {}),
        "definitions": DEFINITIONS,
    }
    return doc
