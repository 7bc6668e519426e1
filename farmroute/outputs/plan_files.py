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
            }
            for k, v in enumerate(graph.vehicles)
        ],
        **({"stats": stats} if stats else {}),
    }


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
    try:
        validate(graph, plan)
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
    for segs in timeline.segments:
        prev_end = segs[0].start_s if segs else 0.0
        for s in segs:
            lon, lat = tr.transform(s.xy[:, 0], s.xy[:, 1])
            coords = np.round(np.column_stack([lon, lat]), 7)
            if len(coords) < 2:
                coords = np.vstack([coords, coords])
            props = {
                "vehicle": graph.vehicle_names[s.vehicle],
                "seq": s.seq,
                "kind": s.kind,
                "line": graph.line_ids[s.line] if s.kind == "work" else None,
                "length_m": round(s.length_m, 3),
                "start_s": round(s.start_s, 3),
                "end_s": round(s.end_s, 3),
                "fuel_l": round(s.fuel_l, 5),
            }
            if s.kind == "work":
                props["entrance"] = s.entrance
                props["plot"] = graph.line_plot[s.line]
                props["task"] = graph.task_kind[s.line]
                props["wait_s"] = round(max(s.start_s - prev_end, 0.0), 3)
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


CSV_COLUMNS = ["vehicle", "seq", "line", "plot", "entrance", "start_s", "end_s", "transfer_before_m", "fuel_l"]


def write_plan_csv(path: Path, graph: TaskGraph, timeline: Timeline) -> None:
    """One row per working line in order; ``fuel_l`` = the transfer before it + its work.

    The drive back to the end point follows the last row (see routes.geojson).
    """
    with open(path, "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(CSV_COLUMNS)
        for segs in timeline.segments:
            n = 0
            for a, b in zip(segs[:-1], segs[1:]):
                if b.kind != "work":
                    continue
                n += 1
                w.writerow(
                    [
                        graph.vehicle_names[b.vehicle],
                        n,
                        graph.line_ids[b.line],
                        graph.line_plot[b.line],
                        b.entrance,
                        f"{b.start_s:.3f}",
                        f"{b.end_s:.3f}",
                        f"{a.length_m:.3f}",
                        f"{a.fuel_l + b.fuel_l:.5f}",
                    ]
                )
