"""replan.json: the state at T and the figures of phase 1, phase 2 and both phases together."""

from __future__ import annotations

import numpy as np

from farmroute.dynamic.phase2 import Phase1, Phase2
from farmroute.io.projection import FarmFrame
from farmroute.plan.evaluate import Evaluation
from farmroute.plan.plan import Plan
from farmroute.plan.result import SolveResult

DEFINITIONS = {
    "t_s": "the replanning moment T, seconds since the operation began",
    "phase1": "what was driven up to T, from the phase-1 timeline (a segment running at T counts pro rata); "
    "time_s = T, a vehicle's time_s = the time it was under way before T",
    "phase2": "the evaluator on the phase-2 task graph (task_graph.json in this folder); times are durations from "
    "T, makespan_s = the last vehicle back, counted from T",
    "total": "phase 1 + phase 2 (the papers' two-phase totals); makespan_s = the clock time (from the operation's "
    "start) when the last vehicle is back; a vehicle's completion_s likewise",
    "planned": "the phase-1 plan as written, had nothing changed",
    "state_at_t": "where each vehicle is at T; with tanks its tank_level (in unit), with shifts its working day "
    "(1-based) and day_time_s, the time into that day on the working clock (day d begins at (d-1) x shift)",
    "service_stops": "phase 2's service stops (a stop under way at T is finished first and not counted again); "
    "last_day: the working day (1-based) on which the vehicle ends",
}


def _r(x, d=3):
    return round(float(x), d)


def _completion_s(phase1: Phase1, t: float, k: int, route2, ev2: Evaluation) -> float:
    """When vehicle ``k`` is back, on the operation's clock (0 for a vehicle never under way): a
    vehicle with nothing left after T came back when its last piece before T ended (its end, or
    the drive home before a break)."""
    segs1 = phase1.timeline.segments[k]
    if route2:
        return t + float(ev2.time_s[k])
    ended = [s.end_s for s in segs1 if s.end_s <= t]
    return max(ended) if ended else 0.0


def _state_at_t(s, g1, g2, lonlat) -> dict:
    """A vehicle's state at T: what it was doing, where, and the line it must finish first."""
    return {
        "status": s.status,
        "line": g1.line_ids[s.line] if s.line is not None else None,
        "along_m": _r(s.along_m),
        "segment_length_m": _r(s.segment_length_m),
        "lonlat": [round(float(x), 7) for x in lonlat],
        "forced_first": g2.line_ids[s.forced] if s.forced is not None else None,
        **({"connector_m": _r(s.connector_m)} if s.status == "transfer" else {}),
        **_resources_at_t(s, g1),
    }


def _phase2_use(ev2: Evaluation, k: int) -> dict:
    """Tanks and shifts: phase 2's service stops, last working day and material of vehicle ``k``."""
    use = ev2.use
    if use is None:
        return {}
    return {
        "service_stops": int(use.stops[k]),
        "last_day": int(use.days[k]),
        "material": _r(use.material[k]),
        "service_s": _r(use.service_s[k]),
    }


def _resources_at_t(s, g1) -> dict:
    """Tanks and shifts: the vehicle's tank level (a service stop under way at T counted as
    served), its working day (1-based) and the time into that day at T."""
    r = g1.resources
    if r is None:
        return {}
    out: dict = {}
    if r.has_tanks:
        level = float(r.capacity[s.vehicle]) - s.used if r.material == "apply" else s.used
        out["tank_level"] = _r(level)
        out["unit"] = r.unit
    if np.isfinite(float(r.shift_s[s.vehicle])):
        out["day"] = int(s.day) + 1
        out["day_time_s"] = _r(s.tau_s)
    return out


def _vehicle_entry(s, phase1: Phase1, tl1, p2: Phase2, plan2: Plan, ev2: Evaluation, frame) -> tuple[dict, dict, float]:
    """(a vehicle's replan.json entry, its phase-1 totals up to T, its completion time)."""
    g1, g2, t = phase1.graph, p2.graph, p2.t_s
    k = s.vehicle
    segs1 = phase1.timeline.segments[k]
    v1 = tl1.vehicle_totals(k)
    under_way = min(t, phase1.timeline.finish_s(k)) if segs1 else 0.0
    route2 = plan2.routes[k]
    done = _completion_s(phase1, t, k, route2, ev2)
    lonlat = frame.lonlat(s.xy)[0]
    new = [g2.line_ids[i] for i, _ in route2 if p2.kind[i] in ("line", "added")]
    entry = {
        "name": s.name,
        "removed": s.removed,
        "state_at_t": _state_at_t(s, g1, g2, lonlat),
        "phase1": {
            "lines_done": len(
                {x.line for x in tl1.segments[k] if x.kind == "work" and x.end_s <= t and x.line in set(p2.done)}
            ),
            "transfer_distance_m": _r(v1["transfer_distance_m"]),
            "work_distance_m": _r(v1["work_distance_m"]),
            "time_s": _r(under_way),
            "fuel_l": _r(v1["fuel_l"], 5),
        },
        "phase2": {
            "route": [{"line": g2.line_ids[i], "entrance": e} for i, e in route2],
            "new_lines": len(new),
            "transfer_distance_m": _r(ev2.transfer_m[k]),
            "work_distance_m": _r(ev2.work_m[k]),
            "time_s": _r(ev2.time_s[k]),
            "fuel_l": _r(ev2.fuel_l[k], 5),
            **_phase2_use(ev2, k),
        },
        "total": {
            "transfer_distance_m": _r(v1["transfer_distance_m"] + ev2.transfer_m[k]),
            "work_distance_m": _r(v1["work_distance_m"] + ev2.work_m[k]),
            "fuel_l": _r(v1["fuel_l"] + ev2.fuel_l[k], 5),
            "completion_s": _r(done),
        },
    }
    return entry, v1, done


def _lines_section(g1, g2, p2: Phase2) -> dict:
    """The plan's lines at T: done, in progress (and by whom), not started, added."""
    return {
        "plan": g1.n_lines,
        "done_by_t": len(p2.done),
        "in_progress_at_t": len(p2.in_progress),
        "not_started": len(p2.remaining),
        "added": len(p2.added_lines),
        "done_ids": [g1.line_ids[i] for i in p2.done],
        "in_progress": [
            {
                "line": g1.line_ids[s.line],
                "vehicle": s.name,
                "entrance": s.entrance,
                "done_m": _r(s.along_m),
                "rest_m": _r(g2.length_m[s.forced]),
                "rest_line": g2.line_ids[s.forced],
            }
            for s in p2.states
            if s.status == "working"
        ],
    }


def _phase2_section(res2: SolveResult, ev2: Evaluation) -> dict:
    """Phase 2's solver, its run and its figures from T."""
    rec = res2.record()
    return {
        "solver": rec["solver"],
        "planned_by": rec["planned_by"],
        "objective": rec["objective"],
        "seed": rec["seed"],
        "checkpoint": rec["checkpoint"],
        "runtime_s": _r(res2.runtime_s, 4),
        "fallback": rec["fallback"],
        "transfer_distance_m": _r(ev2.distance_m),
        "work_distance_m": _r(ev2.work_distance_m),
        "makespan_s": _r(ev2.makespan_s),
        "fuel_l": _r(ev2.total_fuel_l, 5),
    }


def replan_report(
    phase1: Phase1,
    p2: Phase2,
    res2: SolveResult,
    ev2: Evaluation,
    planned_totals: dict | None = None,
    inputs: dict | None = None,
) -> dict:
    """replan.json: the state at T, phase-1, phase-2 and two-phase figures (``DEFINITIONS``)."""
    g1, g2, t = phase1.graph, p2.graph, p2.t_s
    tl1 = phase1.timeline.until(t)
    frame = FarmFrame.for_crs(g1.crs)
    vehicles, tot1 = [], {"transfer_distance_m": 0.0, "work_distance_m": 0.0, "fuel_l": 0.0}
    completion = []
    for s in p2.states:
        entry, v1, done = _vehicle_entry(s, phase1, tl1, p2, res2.plan, ev2, frame)
        for key in tot1:
            tot1[key] += v1[key]
        completion.append(done)
        vehicles.append(entry)
    doc = {
        "schema": "farmroute.replan/1",
        "t_s": _r(t),
        "t_fraction_of_planned_makespan": _r(t / phase1.timeline.makespan_s, 4)
        if phase1.timeline.makespan_s > 0
        else None,
        "changes": {
            "removed_vehicles": [g1.vehicle_names[k] for k in p2.removed],
            "added_plots": list(p2.added_plots),
            "added_lines": len(p2.added_lines),
        },
        "lines": _lines_section(g1, g2, p2),
        "phase1": {"time_s": _r(t), **{k: _r(v, 5 if k == "fuel_l" else 3) for k, v in tot1.items()}},
        "phase2": _phase2_section(res2, ev2),
        "total": {
            "transfer_distance_m": _r(tot1["transfer_distance_m"] + ev2.distance_m),
            "work_distance_m": _r(tot1["work_distance_m"] + ev2.work_distance_m),
            "makespan_s": _r(max(completion)),
            "fuel_l": _r(tot1["fuel_l"] + ev2.total_fuel_l, 5),
        },
        **({"planned": planned_totals} if planned_totals is not None else {}),
        "vehicles": vehicles,
        **({"inputs": inputs} if inputs else {}),
        "definitions": DEFINITIONS,
    }
    return doc
