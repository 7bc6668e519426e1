"""A plan folder, written and read back in one place: the one list of its files.

``farmroute plan`` and ``farmroute replan`` write one (:meth:`PlanFolder.write_documents` inside
an atomic output folder); ``simulate``, ``replan`` and ``export`` read it
(:meth:`PlanFolder.read`), checking that its documents agree with each other.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from farmroute.errors import InputError
from farmroute.outputs.plan_files import result_from_summary, write_plan_csv
from farmroute.plan.plan import Plan
from farmroute.plan.result import SolveResult
from farmroute.plan.timeline import Timeline, timeline_from_routes
from farmroute.problem.task_graph import SCHEMA as TASK_GRAPH_SCHEMA
from farmroute.problem.task_graph import TABLES_FILE, TaskGraph

# Every file a plan folder may hold, and what it is.
DOCUMENTS = {
    "summary.json": "figures per vehicle and in total, the routes, who planned them (read back)",
    "task_graph.json": "the task graph the plan is for (read back)",
    "routes.geojson": "every work and transfer segment in lon/lat with its times and litres (read back)",
    "plots.geojson": "the plots, headlands and working lines (read back by export)",
    "plan.csv": "one row per working line in working order",
}
MAPS = {
    "map.png": "the plan drawn per vehicle, with the order of its lines",
    "timeline.png": "each vehicle's work, transfers and waits on the clock",
    "map.html": "the interactive map",
}
OPTIONAL = {
    "convergence.png": "best objective per iteration (plan --plot-convergence)",
    "taskdata.zip": "ISOXML TaskData (--format isoxml, export)",
    "routes.kml": "KML (--format kml, export)",
    "replan.json": "both phases of a replan (replan)",
    TABLES_FILE: "the task graph's tables on a farm of more than 400 tasks (read back)",
}
FILES = {**DOCUMENTS, **MAPS, **OPTIONAL}
READ_BACK = ("summary.json", "task_graph.json", "routes.geojson")
_NOT_A_PLAN = "give a folder written by 'farmroute plan'"


@dataclass
class PlanFolder:
    """A plan folder read back: its task graph, the plan with its record, summary.json and the
    timeline."""

    path: Path
    graph: TaskGraph
    result: SolveResult
    summary: dict
    timeline: Timeline

    @property
    def plan(self) -> Plan:
        return self.result.plan

    @staticmethod
    def write_documents(
        folder: Path, graph: TaskGraph, summary: dict, routes_fc: dict, plots_fc: dict, timeline: Timeline
    ) -> None:
        """The data files (DOCUMENTS) into ``folder``; the maps are the caller's (plan and replan
        draw different ones)."""
        from farmroute.outputs.atomic import write_json

        write_json(folder / "summary.json", summary)
        write_task_graph(folder, graph)
        write_json(folder / "routes.geojson", routes_fc, compact=True)
        write_json(folder / "plots.geojson", plots_fc, compact=True)
        write_plan_csv(folder / "plan.csv", graph, timeline)

    @classmethod
    def read(cls, path: str | Path) -> PlanFolder:
        """Read and check READ_BACK: a missing, damaged or inconsistent file is an InputError."""
        path = Path(path)
        if not path.is_dir():
            raise InputError("no such plan folder", path=path, fix=_NOT_A_PLAN)
        docs = {}
        for name in READ_BACK:
            if not (path / name).exists():
                raise InputError(f"{name} is missing", path=path, fix=_NOT_A_PLAN)
            docs[name] = _read_json(path / name)
        graph = _graph(docs["task_graph.json"], path / "task_graph.json")
        try:
            result = result_from_summary(graph, docs["summary.json"], str(path / "summary.json"))
            timeline = timeline_from_routes(graph, docs["routes.geojson"])
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError(f"damaged plan files ({type(exc).__name__}: {exc})", path=path, fix="plan again") from None
        _check_routes_match(result.plan, timeline, graph, path)
        return cls(path, graph, result, docs["summary.json"], timeline)

    def document(self, name: str) -> dict:
        """One more JSON document of the folder (plots.geojson, routes.geojson), read on demand; a
        folder written before the file existed is named as such."""
        f = self.path / name
        if not f.exists():
            raise InputError(
                f"{name} is missing (the plan was written by an older farmroute)",
                path=self.path,
                fix="plan again with this version of farmroute",
            )
        return _read_json(f)

    def plots(self) -> dict:
        """plots.geojson, checked to hold at least one plot."""
        fc = self.document("plots.geojson")
        if not isinstance(fc, dict) or not any(
            isinstance(f, dict) and (f.get("properties") or {}).get("kind") == "plot" for f in fc.get("features", [])
        ):
            raise InputError(
                "holds no plot", path=self.path / "plots.geojson", fix="the plan folder is damaged; plan again"
            )
        return fc


def _read_json(f: Path):
    try:
        return json.loads(f.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise InputError(f"not JSON ({exc.msg})", path=f, fix="the plan folder is damaged; plan again") from None


def write_task_graph(folder: Path, graph: TaskGraph) -> None:
    """task_graph.json, and on a large farm its tables file beside it (TaskGraph.tables_external)."""
    import numpy as np

    from farmroute.outputs.atomic import write_json

    write_json(folder / "task_graph.json", graph.to_json_dict(), compact=True)
    if graph.tables_external:
        with open(folder / TABLES_FILE, "wb") as f:
            np.savez(f, **graph.table_arrays())


def _graph(doc: dict, path: Path) -> TaskGraph:
    if doc.get("schema") != TASK_GRAPH_SCHEMA:
        raise InputError(
            f"schema {doc.get('schema')!r} is not {TASK_GRAPH_SCHEMA}",
            path=path,
            fix="plan again with this version of farmroute",
        )
    tables = None
    if isinstance(doc.get("tables_file"), str):
        tables = _tables(path.parent / Path(doc["tables_file"]).name)
    try:
        return TaskGraph.from_json_dict(doc, tables)
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(f"damaged task graph ({type(exc).__name__}: {exc})", path=path, fix="plan again") from None


def _tables(path: Path) -> dict:
    """The arrays of a task graph's tables file."""
    import numpy as np

    if not path.exists():
        raise InputError(
            f"{path.name} is missing (task_graph.json keeps its tables there)", path=path.parent, fix="plan again"
        )
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except (OSError, ValueError) as exc:
        raise InputError(f"damaged tables file ({type(exc).__name__}: {exc})", path=path, fix="plan again") from None


def _check_routes_match(plan: Plan, timeline: Timeline, graph: TaskGraph, path: Path) -> None:
    """routes.geojson must work the summary's lines in the summary's order and directions."""
    for k, segs in enumerate(timeline.segments):
        pieces = [s for s in segs if s.kind == "work"]
        worked = [(s.line, s.entrance) for s in pieces if s.offset_m <= 0]  # a task's first piece
        legs = 2 * len(worked) + 1  # a transfer before each task and the drive to the end
        legs += 4 * (len(pieces) - len(worked))  # a stop inside a task: two legs, the stop, the next piece
        if plan.stops is not None:  # a service adds a leg and the stop; a break the drive home
            legs += sum(
                {"service": 2, "break": 1, "service_break": 3, "break_service": 3}[s.kind] for s in plan.stops[k]
            )
        rs = graph.resources.resume if graph.resources is not None else None
        if rs is not None and rs.serving_s[k] > 0:  # a replan: the rest of a service stop under way at T
            legs += 1
        if worked != list(plan.routes[k]) or (segs and len(segs) != legs):
            raise InputError(
                f"routes.geojson does not match summary.json for vehicle {graph.vehicle_names[k]}",
                path=path,
                fix="the plan folder was edited or damaged; plan again",
            )
