"""``farmroute compare``: several solvers on the same task graph, written as compare.csv,
compare.json and compare.png."""

from __future__ import annotations

import csv
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path

from farmroute.app.common import run_solver
from farmroute.errors import FallbackRefused, InputError
from farmroute.outputs.atomic import atomic_output_dir, write_json
from farmroute.outputs.plan_files import summary_dict
from farmroute.plan.evaluate import Evaluation, evaluate
from farmroute.plan.plan import Plan
from farmroute.plan.result import SolveResult
from farmroute.plan.timeline import build_timeline
from farmroute.problem.build import Problem

CSV_COLUMNS = ["solver", "planned_by", "transfer_distance_m", "makespan_s", "fuel_l", "runtime_s", "fallback", "error"]


@dataclass
class CompareRow:
    solver: str
    result: SolveResult | None
    evaluation: Evaluation | None
    runtime_s: float
    error: str | None = None

    @property
    def plan(self) -> Plan | None:
        return self.result.plan if self.result is not None else None


def known_solvers(names: list[str], warn: Callable[[str], None] | None = None) -> list[str]:
    """The registered solvers among ``names``, in order; ``warn`` hears of each unknown one. None
    known is an input error."""
    from farmroute.solvers import available

    known = available()
    for n in names:
        if n not in known and warn is not None:
            warn(n)
    ok = [n for n in names if n in known]
    if not ok:
        raise InputError("no known solver given", param="solvers", fix=f"choose from {', '.join(sorted(known))}")
    return ok


def compare_solvers(
    problem: Problem,
    objective: str,
    solvers: list[str],
    seed: int = 0,
    time_limit_s: float | None = None,
    progress: Callable[[str], None] | None = None,
    allow_fallback: bool = True,
    names: Mapping[str, str] | None = None,
) -> list[CompareRow]:
    """Run each solver on the same task graph; a failing solver is reported, the others run.
    With ``allow_fallback=False`` a solver that would fall back counts as failed. ``names``: how
    the failures' messages name settings (the command line passes its flags)."""
    rows = []
    for name in solvers:
        try:
            result = run_solver(problem.graph, objective, name, seed, time_limit_s, allow_fallback=allow_fallback)
        except FallbackRefused as exc:
            rows.append(CompareRow(name, None, None, 0.0, exc.render(names)))
            continue
        except InputError as exc:
            rows.append(CompareRow(name, None, None, 0.0, exc.reason))
            continue
        except Exception as exc:  # a solver bug must not sink the comparison
            rows.append(CompareRow(name, None, None, 0.0, f"{type(exc).__name__}: {exc}"))
            continue
        rows.append(CompareRow(name, result, evaluate(problem.graph, result.plan), result.runtime_s))
        if progress is not None:
            progress(name)
    return rows


def default_compare_dir(field: str | Path, objective: str) -> Path:
    field = Path(field)
    return field.parent / f"{field.stem}-compare-{objective}"


def compare_doc(problem: Problem, objective: str, rows: list[CompareRow]) -> dict:
    """compare.json: every plan's figures and routes, every failure's reason."""
    graph = problem.graph
    doc: dict = {
        "schema": "farmroute.compare/1",
        "objective": objective,
        "field": str(problem.field.path),
        "lines": graph.n_lines,
        "vehicles": graph.n_vehicles,
        "solvers": [],
    }
    from farmroute.plan.offroad import cross_country

    model = problem.model
    plots = [(p.id, p.polygon) for p in model.active_plots]
    roads = [r.line for r in model.roads]
    for r in rows:
        entry: dict = {"solver": r.solver, "error": r.error}
        if r.result is not None and r.evaluation is not None:
            entry.update(summary_dict(graph, r.result, r.evaluation))
            entry["runtime_s"] = round(r.runtime_s, 4)
            tl = build_timeline(graph, r.result.plan)
            entry["cross_country"] = cross_country(tl, plots, roads, problem.fleet.free_travel_max_m).to_json()
        doc["solvers"].append(entry)
    return doc


def _csv_row(r: CompareRow) -> list:
    ev = r.evaluation
    fb = r.result.fallback if r.result is not None else None
    return [
        r.solver,
        r.result.planned_by if r.result is not None else "",
        *(("", "", "") if ev is None else (f"{ev.distance_m:.3f}", f"{ev.makespan_s:.3f}", f"{ev.total_fuel_l:.5f}")),
        f"{r.runtime_s:.4f}",
        fb.reason if fb is not None else "",
        r.error or "",
    ]


def write_compare_dir(
    problem: Problem, objective: str, rows: list[CompareRow], out: str | Path, force: bool, inputs: tuple = ()
) -> dict:
    """compare.csv, compare.json (every plan's figures and routes) and compare.png (maps side by side)."""
    from farmroute.plotting.plan_map import save_compare_map

    doc = compare_doc(problem, objective, rows)
    with atomic_output_dir(out, force, inputs) as tmp:
        write_json(tmp / "compare.json", doc)
        with open(tmp / "compare.csv", "w", newline="", encoding="utf-8") as f:
            w = csv.writer(f)
            w.writerow(CSV_COLUMNS)
            for r in rows:
                w.writerow(_csv_row(r))
        ok = [r for r in rows if r.plan is not None]
        if ok:
            save_compare_map(
                tmp / "compare.png",
                problem.model.active_plots,
                [(r.solver, build_timeline(problem.graph, r.plan), r.evaluation) for r in ok if r.plan is not None],
                objective,
                roads=problem.model.roads,
            )
    return doc
