"""The files of a plan folder: summary.json, task_graph.json, routes.geojson, plan.csv.

``load_plan_dir`` reads them back (for ``simulate`` and ``replan``).
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pyproj import Transformer

from farmroute.errors import InputError
from farmroute.plan.evaluate import Evaluation
from farmroute.plan.plan import Plan, PlanError, validate
from farmroute.plan.timeline import Timeline, timeline_from_routes
from farmroute.problem.task_graph import SCHEMA as TASK_GRAPH_SCHEMA
from farmroute.problem.task_graph import TaskGraph

PLAN_SCHEMA = "farmroute.plan/1"


def summary_dict(graph: TaskGraph, plan: Plan, ev: Evaluation) -> dict:
    r = lambda x, d=3: round(float(x), d)  # noqa: E731
    return {
        "schema": PLAN_SCHEMA,
        # the solver asked for, the one that planned, and why they differ (null: no fallback)
        "objective": plan.objective,
        "solver": plan.solver,
        "planned_by": plan.planned_by,
        "fallback": plan.fallback,
        "checkpoint": plan.stats.get("checkpoint"),  # the network's file and SHA-256, when one planned
        "runtime_s": r(plan.runtime_s, 4),
        "seed": plan.seed,
        "totals": {k: r(v, 4 if k == "fuel_l" else 3) for k, v in ev.totals().items()},
        "vehicles": [
            {
                "name": v.name,
                "route": [{"line": graph.line_ids[i], "entrance": e} for i, e in plan.routes[k]],
                "lines": len(plan.routes[k]),
                "transfer_distance_m": r(ev.transfer_m[k]),
                "work_distance_m": r(ev.work_m[k]),
                "time_s": r(ev.time_s[k]),
                "fuel_l": r(ev.fuel_l[k], 4),
            }
            for k, v in enumerate(graph.vehicles)
        ],
        **({"stats": plan.stats} if plan.stats else {}),
    }


def plan_from_summary(graph: TaskGraph, doc: dict, path: str = "summary.json") -> Plan:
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
    plan = Plan.from_lists(
        routes,
        solver=doc.get("solver", ""),
        objective=doc.get("objective", ""),
        seed=doc.get("seed"),
        runtime_s=doc.get("runtime_s", 0.0),
        fallback=doc.get("fallback"),
    )
    try:
        validate(graph, plan)
    except PlanError as exc:
        raise InputError(str(exc), path=path, fix="the plan folder is damaged; plan again") from None
    return plan


def routes_feature_collection(graph: TaskGraph, timeline: Timeline) -> dict:
    tr = Transformer.from_crs(graph.crs, 4326, always_xy=True)
    feats = []
    for segs in timeline.segments:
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
            else:
                props["to_line"] = graph.line_ids[s.line] if s.line is not None else None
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


@dataclass
class PlanDir:
    path: Path
    graph: TaskGraph
    plan: Plan
    summary: dict
    timeline: Timeline


def load_plan_dir(path: str | Path) -> PlanDir:
    path = Path(path)
    if not path.is_dir():
        raise InputError("no such plan folder", path=path, fix="give a folder written by 'farmroute plan'")
    docs = {}
    for name in ("summary.json", "task_graph.json", "routes.geojson"):
        f = path / name
        if not f.exists():
            raise InputError(f"{name} is missing", path=path, fix="give a folder written by 'farmroute plan'")
        try:
            docs[name] = json.loads(f.read_text(encoding="utf-8"))
        except json.JSONDecodeError as exc:
            raise InputError(f"not JSON ({exc.msg})", path=f, fix="the plan folder is damaged; plan again") from None
    tg = docs["task_graph.json"]
    if tg.get("schema") != TASK_GRAPH_SCHEMA:
        raise InputError(
            f"schema {tg.get('schema')!r} is not {TASK_GRAPH_SCHEMA}",
            path=path / "task_graph.json",
            fix="plan again with this version of farmroute",
        )
    try:
        graph = TaskGraph.from_json_dict(tg)
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(
            f"damaged task graph ({type(exc).__name__}: {exc})", path=path / "task_graph.json", fix="plan again"
        ) from None
    try:
        plan = plan_from_summary(graph, docs["summary.json"], str(path / "summary.json"))
        timeline = timeline_from_routes(graph, docs["routes.geojson"])
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(f"damaged plan files ({type(exc).__name__}: {exc})", path=path, fix="plan again") from None
    _check_routes_match(plan, timeline, graph, path)
    return PlanDir(path, graph, plan, docs["summary.json"], timeline)


def _check_routes_match(plan: Plan, timeline: Timeline, graph: TaskGraph, path: Path) -> None:
    """routes.geojson must work the summary's lines in the summary's order and directions."""
    for k, segs in enumerate(timeline.segments):
        worked = [(s.line, s.entrance) for s in segs if s.kind == "work"]
        if worked != list(plan.routes[k]) or (segs and len(segs) != 2 * len(worked) + 1):
            raise InputError(
                f"routes.geojson does not match summary.json for vehicle {graph.vehicle_names[k]}",
                path=path,
                fix="the plan folder was edited or damaged; plan again",
            )
