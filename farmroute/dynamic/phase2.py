"""Dynamic replanning (docs/PROBLEM.md, "Dynamic replanning"): the second-phase problem at a moment T.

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

import numpy as np
import shapely

from farmroute.dynamic.graph import GraphInputs, phase2_graph
from farmroute.dynamic.states import VehicleAtT, join_transfers, states_at
from farmroute.errors import InputError
from farmroute.geometry.field import FieldModel
from farmroute.io.fields import FieldInput, PlotInput
from farmroute.io.fleet import Fleet
from farmroute.io.projection import FarmFrame
from farmroute.plan.plan import Plan
from farmroute.plan.result import SolveResult
from farmroute.plan.timeline import Timeline, format_duration
from farmroute.problem.build import problem_from
from farmroute.problem.task_graph import TaskGraph

log = logging.getLogger("farmroute")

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
    free_travel: bool = True  # False: no cross-country drive longer than the fleet's limit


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
            raise InputError(
                f"plot id {p.id!r} is already a plot of the plan",
                path=added.path,
                item=p.feature,
                fix="give the added plot its own field_id",
            )
        poly = shapely.make_valid(frame.project(p.polygon))
        for q, qpoly in old:
            area = poly.intersection(qpoly).area
            if area > OVERLAP_SHARE * min(poly.area, qpoly.area):
                raise InputError(
                    f"plot {p.id} overlaps plot {q.id} of the plan by {area:,.0f} m² "
                    f"({100 * area / min(poly.area, qpoly.area):.0f}% of the smaller)",
                    path=added.path,
                    item=p.feature,
                    fix="add only plots that are not in the plan yet",
                )
        plots.append(PlotInput(p.id, p.polygon, f"{added.path}: {p.feature}", p.swath_angle_deg, p.headland_width_m))
    if added.depot_lonlat is not None:
        log.warning("%s: the depot point is ignored (the plan's depot stays)", added.path)
    # the plan's depot and service points stay; the added file's roads, service points and
    # gates join them
    return replace(
        field,
        plots=field.plots + tuple(plots),
        roads=field.roads + added.roads,
        service_lonlat=field.service_lonlat + added.service_lonlat,
        gates_lonlat=field.gates_lonlat + added.gates_lonlat,
    )


def _check_same_lines(g1: TaskGraph, g: TaskGraph, field_path: str, added_ids=()) -> np.ndarray:
    """Index in ``g`` of each line of ``g1``; the rebuilt field model must give the plan's lines."""
    index = {lid: i for i, lid in enumerate(g.line_ids)}
    fix = "give the field and fleet files the plan was made from ({opt:field}, {opt:fleet})"
    missing = [lid for lid in g1.line_ids if lid not in index]
    if missing:
        raise InputError(
            f"the field model no longer gives the plan's line {missing[0]} "
            f"({len(missing)} line(s) missing); the inputs changed since the plan",
            path=field_path,
            fix=fix,
        )
    idx = np.array([index[lid] for lid in g1.line_ids], dtype=np.int64)
    dl = np.abs(g.length_m[idx] - g1.length_m)
    de = np.abs(g.entrances_lonlat[idx] - g1.entrances_lonlat).max(axis=(1, 2))
    bad = np.flatnonzero((dl > 0.01) | (de > 2e-7))
    if len(bad):
        i = int(bad[0])
        raise InputError(
            f"line {g1.line_ids[i]} is not where the plan has it (length {g.length_m[idx[i]]:.2f} m "
            f"vs {g1.length_m[i]:.2f} m); the inputs changed since the plan",
            path=field_path,
            fix=fix,
        )
    extra = sorted(set(g.line_plot) - set(g1.line_plot) - set(added_ids))
    if extra:
        raise InputError(
            f"the field file has plot(s) {', '.join(extra)} that the plan does not; the inputs changed since the plan",
            path=field_path,
            fix="give the field file the plan was made from ({opt:field}), and new plots with {opt:add_plots}",
        )
    if g.vehicle_names != g1.vehicle_names:
        raise InputError(
            f"the fleet has vehicles {', '.join(g.vehicle_names)}, the plan {', '.join(g1.vehicle_names)}", fix=fix
        )
    return idx


def check_changes(graph: TaskGraph, timeline: Timeline, t_s: float, remove: tuple[str, ...]) -> None:
    """Bad input for a replan: unknown or every vehicle removed, T outside the plan."""
    names = graph.vehicle_names
    for r in remove:
        if r not in names:
            raise InputError(
                f"unknown vehicle {r!r}",
                param="remove_vehicle",
                fix=f"choose from the plan's vehicles: {', '.join(names)}",
            )
    if set(remove) >= set(names):
        raise InputError(
            "removing every vehicle leaves nobody to finish the work",
            param="remove_vehicle",
            fix="keep at least one vehicle",
        )
    span = timeline.makespan_s
    if not np.isfinite(t_s) or t_s < 0 or t_s > span:
        raise InputError(
            f"{t_s:,.0f} s is outside the plan (0 to {span:,.0f} s, {format_duration(span)} h)",
            param="at",
            fix="give a moment within the plan, e.g. 50% or 1h30m",
        )


def build_phase2(phase1: Phase1, t_s: float, remove: tuple[str, ...] = (), added: FieldInput | None = None) -> Phase2:
    """The second-phase problem at ``t_s`` seconds (see the module docstring)."""
    g1, tl = phase1.graph, phase1.timeline
    check_changes(g1, tl, t_s, tuple(remove))
    removed = set(remove)
    states, done, in_progress, remaining = states_at(g1, tl, t_s, removed)
    frame = FarmFrame.for_crs(g1.crs)
    model, gf, to_full, added_ids, added_full = _rebuild(phase1, added, frame)
    net, stub_node, paths = join_transfers(model, states)
    g2, fixed_first, kind = phase2_graph(
        GraphInputs(
            g1,
            tl,
            gf,
            frame,
            t_s,
            states,
            to_full,
            remaining,
            in_progress,
            added_full,
            added_ids,
            net,
            stub_node,
            paths,
            phase1.fleet.road_speeds_mps,
        )
    )
    m = g1.n_vehicles
    active = tuple(k for k in range(m) if k not in {g1.vehicle_names.index(r) for r in removed})
    return Phase2(
        t_s=float(t_s),
        graph=g2,
        fixed_first=fixed_first,
        active=active,
        states=tuple(states),
        model=model,
        done=tuple(done),
        in_progress=tuple(in_progress),
        remaining=tuple(remaining),
        added_plots=added_ids,
        added_lines=tuple(gf.line_ids[f] for f in added_full),
        kind=kind,
    )


def _rebuild(phase1: Phase1, added: FieldInput | None, frame: FarmFrame) -> tuple:
    """The field model and task graph rebuilt with the added plots, checked against the plan's:
    the model, its graph, the index in it of each plan line, the added plots and their lines."""
    g1 = phase1.graph
    field = _merge_fields(phase1.field, added, frame)
    # the plan's headland setting (a plan written before the rounds: skip), not the fleet file's now
    fleet = replace(phase1.fleet, headland=g1.headland)
    problem = problem_from(field, fleet, phase1.width_m, phase1.headland_m, frame=frame, free_travel=phase1.free_travel)
    model, gf = problem.model, problem.graph
    added_ids = tuple(p.id for p in added.plots) if added is not None else ()
    to_full = _check_same_lines(g1, gf, phase1.field.path, added_ids)
    added_full = [i for i, p in enumerate(gf.line_plot) if p in set(added_ids)]
    if added is not None and not added_full:
        log.warning("%s: the added plots give no working lines", added.path)
    return model, gf, to_full, added_ids, added_full


def solve_phase2(
    p2: Phase2, solve_fn: Callable[[TaskGraph, dict], SolveResult], objective: str = "time"
) -> SolveResult:
    """Solve phase 2: the vehicles that stay share every line (their forced tasks first); a
    withdrawn vehicle does its forced task only. ``solve_fn(graph, fixed_first)`` runs a solver;
    with nothing left to plan the result's solver is ``none``. With tanks or shifts the stops of
    every route are placed for ``objective`` on the whole phase-2 graph (a withdrawn vehicle's
    too, and the headland waits between all of them)."""
    g, fixed = p2.graph, p2.fixed_first
    removed = set(p2.removed)
    routes: list[list[tuple[int, int]]] = [[] for _ in range(g.n_vehicles)]
    for k in removed:
        if k in fixed:
            routes[k] = [fixed[k]]
    skip = {fixed[k][0] for k in removed if k in fixed}
    lines = [i for i in range(g.n_lines) if i not in skip]
    if not lines:
        return SolveResult(_stops(g, Plan.from_lists(routes), objective), solver="none")
    active = list(p2.active)
    sub = g.subset(lines, active)
    pos = {i: j for j, i in enumerate(lines)}
    ff = {a: (pos[fixed[k][0]], fixed[k][1]) for a, k in enumerate(active) if k in fixed}
    result = solve_fn(sub, ff)
    for a, k in enumerate(active):
        routes[k] = [(lines[i], e) for i, e in result.plan.routes[a]]
    return result.replace(plan=_stops(g, Plan.from_lists(routes), objective))


def _stops(g: TaskGraph, plan: Plan, objective: str) -> Plan:
    if not g.has_resources:
        return plan
    from farmroute.plan.stops import place_stops

    return place_stops(g, plan, objective)
