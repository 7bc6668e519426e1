"""The documents of a plan folder: summary.json's content, routes.geojson's features, plan.csv.

:class:`farmroute.outputs.plan_folder.PlanFolder` writes them into a folder and reads them back.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
from pyproj import Transformer

from farmroute.errors import InputError
from farmroute.plan.evaluate import Evaluation
from farmroute.plan.plan import Plan, PlanError, validate
from farmroute.plan.result import Fallback, SolveResult, SolveStats
from farmroute.plan.timeline import Timeline
from farmroute.problem.task_graph import TaskGraph

PLAN_SCHEMA = "farmroute.plan/1"


def summary_dict(graph: TaskGraph, result: SolveResult, ev: Evaluation) -> dict:
    """summary.json: the run's record (the solver asked for, the one that planned and why they
    differ, the network's file and SHA-256 when one planned), the totals and every route."""
    r = lambda x, d=3: round(float(x), d)  # noqa: E731
    plan = result.plan
    stats = result.stats.as_dict()
    return {
        "schema": PLAN_SCHEMA,
        **result.record(),
        "totals": {k: r(v, 4 if k == "fuel_l" else 3) for k, v in ev.totals().items()},
        "headland": graph.headland,
        "turns": turn_counts(graph, plan),
        "plots": plot_areas(graph),
        "vehicles": [
            {
                "name": v.name,
                "route": [{"line": graph.line_ids[i], "entrance": e} for i, e in plan.routes[k]],
                "lines": len(plan.routes[k]),  # tasks: lines and rounds
                "rounds": sum(1 for i, _ in plan.routes[k] if graph.task_kind[i] == "headland"),
                "transfer_distance_m": r(ev.transfer_m[k]),
                "work_distance_m": r(ev.work_m[k]),
                "time_s": r(ev.time_s[k]),
                "wait_s": r(0.0 if ev.wait_s is None else ev.wait_s[k]),
                "fuel_l": r(ev.fuel_l[k], 4),
                **_use(graph, ev, k, plan),
            }
            for k, v in enumerate(graph.vehicles)
        ],
        **({"stats": stats} if stats else {}),
    }


def _use(graph: TaskGraph, ev: Evaluation, k: int, plan: Plan) -> dict:
    """Tanks and shifts of vehicle ``k``: service stops, material, days, its plan of stops."""
    res, use = graph.resources, ev.use
    if res is None or use is None:
        return {}
    out: dict = {
        "days": int(use.days[k]),
        "service_stops": int(use.stops[k]),
        "service_s": round(float(use.service_s[k]), 3),
    }
    if use.inner_stops is not None and use.inner_stops[k]:  # tasks larger than the tank: stops inside them
        out["stops_inside_tasks"] = int(use.inner_stops[k])
    if res.has_tanks:
        out["material"] = round(float(use.material[k]), 3)
        out["unit"] = res.unit
        out["capacity"] = float(res.capacity[k])
    if np.isfinite(res.shift_s[k]):
        out["shift_s"] = float(res.shift_s[k])
    stops = () if plan.stops is None else plan.stops[k]
    out["stops"] = [{"before": s.before, "kind": s.kind, "point": s.point} for s in stops]
    return out


def plot_areas(graph: TaskGraph) -> list[dict]:
    """Per plot: its area, the area its planned passes cover (the union of every line's swath,
    ``w`` wide, flat at the ends) and the rest, left out (the headland, a plot left out whole)."""
    import shapely

    tr = Transformer.from_crs(4326, graph.crs, always_xy=True)
    ll = graph.entrances_lonlat.reshape(-1, 2)
    xy = np.column_stack(tr.transform(ll[:, 0], ll[:, 1])).reshape(-1, 2, 2)
    passes = [
        xy[i] if q is None else np.column_stack(tr.transform(q[:, 0], q[:, 1]))
        for i, q in enumerate(graph.work_path_lonlat)
    ]
    swaths = np.array(
        [shapely.LineString(p).buffer(graph.working_width_m / 2, cap_style="flat") for p in passes], dtype=object
    )
    plot_of = np.asarray(graph.line_plot)
    out = []
    for meta in graph.plots:
        mine = swaths[plot_of == meta["id"]] if len(plot_of) else swaths[:0]
        worked = min(shapely.union_all(mine).area / 1e4 if len(mine) else 0.0, meta["area_ha"])
        out.append(
            {
                "id": meta["id"],
                "area_ha": round(meta["area_ha"], 4),
                "worked_ha": round(worked, 4),
                "left_out_ha": round(meta["area_ha"] - worked, 4),
                "left_out": meta.get("skipped"),
                "rounds": meta.get("rounds", 0),
                "headland_planned": graph.headland != "skip",
            }
        )
    return out


def turn_counts(graph: TaskGraph, plan: Plan) -> dict[str, int]:
    """How the plan's legs between lines are driven: as Π, bulb or three-point turns, or along the
    network (transfers to a line at its other end, or to another plot)."""
    legs = [(i, j, 1 - a, b) for route in plan.routes for (i, a), (j, b) in zip(route[:-1], route[1:])]
    return graph.turn_counts(legs)


def result_from_summary(graph: TaskGraph, doc: dict, path: str = "summary.json") -> SolveResult:
    """The plan and its record back from summary.json (the solver's stats are not read back)."""
    if doc.get("schema") != PLAN_SCHEMA:
        raise InputError(
            f"not a {PLAN_SCHEMA} document (schema {doc.get('schema')!r})",
            path=path,
            fix="give a plan folder written by 'farmroute plan'",
        )
    index = {lid: i for i, lid in enumerate(graph.line_ids)}
    names = graph.vehicle_names
    routes = [[] for _ in names]
    for v in doc["vehicles"]:
        if v["name"] not in names:
            raise InputError(
                f"vehicle {v['name']!r} is not in the task graph",
                path=path,
                fix="the summary and task_graph.json must come from the same plan",
            )
        try:
            routes[names.index(v["name"])] = [(index[s["line"]], int(s["entrance"])) for s in v["route"]]
        except KeyError as exc:
            raise InputError(
                f"line {exc.args[0]!r} is not in the task graph",
                path=path,
                fix="the summary and task_graph.json must come from the same plan",
            ) from None
    plan = Plan.from_lists(routes)
    if graph.resources is not None:
        names_order = {v["name"]: v for v in doc["vehicles"]}
        plan = plan.with_stops(
            [[(s["before"], s["kind"], s["point"]) for s in names_order.get(n, {}).get("stops", [])] for n in names]
        )
    try:
        validate(graph, plan)
        if plan.stops is not None:
            from farmroute.plan.stops import check_stops

            check_stops(graph, plan)
    except PlanError as exc:
        raise InputError(str(exc), path=path, fix="the plan folder is damaged; plan again") from None
    solver = doc.get("solver", "")
    ckpt = doc.get("checkpoint")
    return SolveResult(
        plan,
        solver=solver,
        objective=doc.get("objective", ""),
        seed=doc.get("seed"),
        runtime_s=doc.get("runtime_s", 0.0),
        stats=SolveStats(checkpoint=ckpt if isinstance(ckpt, dict) else None),
        fallback=Fallback.from_record(doc.get("fallback"), solver),
    )


def routes_feature_collection(graph: TaskGraph, timeline: Timeline) -> dict:
    tr = Transformer.from_crs(graph.crs, 4326, always_xy=True)
    feats = []
    res = graph.resources
    for segs in timeline.segments:
        prev_end = segs[0].start_s if segs else 0.0
        for s in segs:
            day0 = _day_start(graph, s)
            lon, lat = tr.transform(s.xy[:, 0], s.xy[:, 1])
            coords = np.round(np.column_stack([lon, lat]), 7)
            if len(coords) < 2:
                coords = np.vstack([coords, coords])
            props = {
                "vehicle": graph.vehicle_names[s.vehicle],
                "seq": s.seq,
                "kind": "service" if s.leg in ("service", "serve") else s.kind,
                "line": graph.line_ids[s.line] if s.kind == "work" else None,
                "length_m": round(s.length_m, 3),
                "start_s": round(s.start_s - day0, 3),
                "end_s": round(s.end_s - day0, 3),
                "fuel_l": round(s.fuel_l, 5),
            }
            if res is not None:  # tanks and shifts: the day (times on its clock), the leg, the tank
                props["day"] = s.day
                props["leg"] = s.leg or None
                if res.has_tanks:
                    props["level"] = None if s.level is None else round(float(s.level), 3)
                    props["unit"] = res.unit
            if s.kind == "work":
                props["entrance"] = s.entrance
                props["plot"] = graph.line_plot[s.line]
                props["task"] = graph.task_kind[s.line]
                props["wait_s"] = round(max(s.start_s - prev_end, 0.0), 3)
                full = float(graph.length_m[s.line])
                if s.offset_m > 0 or s.length_m < full - 1e-6:  # a piece of a task larger than the tank
                    props["from_m"], props["to_m"] = round(s.offset_m, 3), round(s.offset_m + s.length_m, 3)
                if res is not None and res.has_tanks:
                    share = s.length_m / full if full > 0 else 1.0
                    props["material"] = round(float(res.demand[s.line]) * share, 3)
            else:
                props["to_line"] = graph.line_ids[s.line] if s.line is not None else None
                props["turn"] = s.turn
            prev_end = s.end_s
            feats.append(
                {
                    "type": "Feature",
                    "properties": props,
                    "geometry": {"type": "LineString", "coordinates": coords.tolist()},
                }
            )
    return {"type": "FeatureCollection", "features": feats}


def _day_start(graph: TaskGraph, s) -> float:
    """Where segment ``s``'s day begins on the working clock (0 without shifts)."""
    return 0.0 if graph.resources is None else graph.resources.day_start_s(s.vehicle, s.day)


CSV_COLUMNS = ["vehicle", "seq", "line", "plot", "entrance", "start_s", "end_s", "transfer_before_m", "fuel_l"]


def write_plan_csv(path: Path, graph: TaskGraph, timeline: Timeline) -> None:
    """One row per working line in order (per piece of a task larger than the tank, the stop
    inside it before the next piece); ``fuel_l`` = the transfer before it + its work.

    The drive back to the end point follows the last row (see routes.geojson).
    """
    res = graph.resources
    extra = [] if res is None else ["day", "stop_before"] + (["material", "level_after"] if res.has_tanks else [])
    with open(path, "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(CSV_COLUMNS + extra)
        for segs in timeline.segments:
            n = 0
            since = []  # the segments since the last work: a service stop or a day break among them
            for a, b in zip(segs[:-1], segs[1:]):
                since.append(a)
                if b.kind != "work":
                    continue
                n += 1
                more = []
                if res is not None:
                    legs = {x.leg for x in since}
                    stop = (
                        ("service+break" if "serve" in legs else "break")
                        if legs & {"home", "out"}  # (a replan's break before the first task has no drive home)
                        else ("service" if "serve" in legs else "")
                    )
                    day0 = _day_start(graph, b)
                    full = float(graph.length_m[b.line])
                    share = b.length_m / full if full > 0 else 1.0  # a piece of a task larger than the tank
                    mat = [f"{res.demand[b.line] * share:.3f}", f"{b.level:.3f}"] if res.has_tanks else []
                    more = [b.day, stop, *mat]
                    b_start, b_end = b.start_s - day0, b.end_s - day0
                else:
                    b_start, b_end = b.start_s, b.end_s
                before_m, before_fuel = sum(x.length_m for x in since), sum(x.fuel_l for x in since)
                since = []
                w.writerow(
                    [
                        graph.vehicle_names[b.vehicle],
                        n,
                        graph.line_ids[b.line],
                        graph.line_plot[b.line],
                        b.entrance,
                        f"{b_start:.3f}",
                        f"{b_end:.3f}",
                        f"{before_m:.3f}",
                        f"{before_fuel + b.fuel_l:.5f}",
                    ]
                    + more
                )
