"""The library functions behind the commands: field → task graph → plan → files."""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass
from pathlib import Path

from farmroute.dynamic import Phase1, Phase2
from farmroute.errors import InputError
from farmroute.outputs.atomic import atomic_output_dir, write_json
from farmroute.outputs.plan_files import routes_feature_collection, summary_dict, write_plan_csv
from farmroute.plan.evaluate import Evaluation, evaluate
from farmroute.plan.plan import OBJECTIVES, Plan
from farmroute.plan.timeline import Timeline, build_timeline
from farmroute.problem.build import Problem, build_problem
from farmroute.solvers import available, solve
from farmroute.solvers.stop import MaxRuntime


@dataclass
class PlanResult:
    problem: Problem
    plan: Plan
    evaluation: Evaluation
    timeline: Timeline
    settings: dict | None = None  # width/headland/crs overrides the field model ran with


def check_plan_options(objective: str, solver: str, time_limit_s: float | None) -> None:
    if objective not in OBJECTIVES:
        raise InputError(
            f"unknown objective {objective!r}", item="--objective", fix=f"choose one of {', '.join(OBJECTIVES)}"
        )
    names = sorted(available())
    if solver not in names:
        raise InputError(f"unknown solver {solver!r}", item="--solver", fix=f"choose one of {', '.join(names)}")
    if time_limit_s is not None and not (time_limit_s >= 0 and math.isfinite(time_limit_s)):
        raise InputError(
            f"time limit {time_limit_s:g} s is negative or not a number",
            item="--time-limit",
            fix="give a time limit in seconds ≥ 0",
        )


log = logging.getLogger("farmroute")


def default_time_limit(solver: str) -> float:
    """Without --time-limit: the table in farmroute.solvers.budgets (auto 2 s, the others 10 s)."""
    from farmroute.solvers.budgets import plan_time_limit

    return plan_time_limit(solver)


def run_solver(
    graph,
    objective: str,
    solver: str,
    seed: int,
    time_limit_s: float | None,
    progress=None,
    fixed_first: dict | None = None,
    allow_fallback: bool = True,
) -> Plan:
    """One solver run; a missing optional dependency or an unsupported request becomes a clear
    input error. With ``allow_fallback=False`` a solver that cannot plan raises
    :class:`farmroute.solvers.FallbackRefused` instead of handing over."""
    from farmroute.solvers import UnsupportedSolver
    from farmroute.solvers.ortools_solver import OrToolsMissing

    stop = MaxRuntime(time_limit_s if time_limit_s is not None else default_time_limit(solver))
    try:
        return solve(
            graph,
            objective,
            stop=stop,
            seed=seed,
            solver=solver,
            progress=progress,
            fixed_first=fixed_first,
            allow_fallback=allow_fallback,
        )
    except OrToolsMissing as exc:
        raise InputError(
            str(exc), item=f"--solver {solver}", fix="install the extra or choose another solver"
        ) from None
    except UnsupportedSolver as exc:
        raise InputError(str(exc), item=f"--solver {solver}", fix="choose another solver") from None


def plan_field(
    field: str | Path,
    fleet: str | Path,
    objective: str,
    solver: str = "auto",
    seed: int = 0,
    time_limit_s: float | None = None,
    width_m: float | None = None,
    headland_m: float | None = None,
    source_crs: str | None = None,
    polish: bool = False,
    progress=None,
    allow_fallback: bool = True,
) -> PlanResult:
    check_plan_options(objective, solver, time_limit_s)
    problem = build_problem(field, fleet, width_m=width_m, headland_m=headland_m, source_crs=source_crs)
    plan = run_solver(problem.graph, objective, solver, seed, time_limit_s, progress, allow_fallback=allow_fallback)
    if polish:
        from farmroute.plan.plan import validate
        from farmroute.solvers.budgets import POLISH_S
        from farmroute.solvers.ls import polish as ls_polish

        t0 = time.perf_counter()
        polished = ls_polish(
            problem.graph, objective, plan, MaxRuntime(time_limit_s if time_limit_s is not None else POLISH_S), seed
        )
        validate(problem.graph, polished)
        plan = polished.with_meta(
            solver=f"{plan.solver}+ls",
            objective=objective,
            seed=seed,
            runtime_s=plan.runtime_s + time.perf_counter() - t0,
            fallback=plan.fallback,
            stats={
                **polished.stats,
                **({"checkpoint": plan.stats["checkpoint"]} if "checkpoint" in plan.stats else {}),
            },
        )
    ev = evaluate(problem.graph, plan)
    return PlanResult(
        problem,
        plan,
        ev,
        build_timeline(problem.graph, plan),
        {"width_m": width_m, "headland_m": headland_m, "crs": source_crs},
    )


@dataclass
class CompareRow:
    solver: str
    plan: Plan | None
    evaluation: Evaluation | None
    runtime_s: float
    error: str | None = None


def compare_solvers(
    problem: Problem,
    objective: str,
    solvers: list[str],
    seed: int = 0,
    time_limit_s: float | None = None,
    progress=None,
    allow_fallback: bool = True,
) -> list[CompareRow]:
    """Run each solver on the same task graph; a failing solver is reported, the others run.
    With ``allow_fallback=False`` a solver that would fall back counts as failed."""
    from farmroute.solvers import FallbackRefused

    rows = []
    for name in solvers:
        try:
            plan = run_solver(problem.graph, objective, name, seed, time_limit_s, allow_fallback=allow_fallback)
        except FallbackRefused as exc:
            rows.append(CompareRow(name, None, None, 0.0, str(exc)))
            continue
        except InputError as exc:
            rows.append(CompareRow(name, None, None, 0.0, exc.reason))
            continue
        except Exception as exc:  # a solver bug must not sink the comparison
            rows.append(CompareRow(name, None, None, 0.0, f"{type(exc).__name__}: {exc}"))
            continue
        rows.append(CompareRow(name, plan, evaluate(problem.graph, plan), plan.runtime_s))
        if progress is not None:
            progress(name)
    return rows


PLAN_FORMATS = ("geojson", "isoxml", "kml", "html")
EXPORT_FORMATS = ("isoxml", "kml", "html")


def farm_name(field: str | Path) -> str:
    """What the exports call the farm: the field file's folder (``dk_farm``), else its stem."""
    src = Path(field)
    return src.parent.name or src.stem


def write_plan_dir(
    result: PlanResult,
    out: str | Path,
    force: bool,
    inputs: tuple = (),
    plot_convergence: bool = False,
    formats: tuple[str, ...] = ("geojson",),
    basemap: str | None = None,
) -> dict:
    """Write summary.json, task_graph.json, routes.geojson, plan.csv, plots.geojson, map.png and
    map.html atomically (and convergence.png when asked and the solver kept a curve); ``formats``
    adds taskdata.zip (``isoxml``) and routes.kml (``kml``)."""
    from farmroute.outputs.exports import write_exports
    from farmroute.outputs.lines_geojson import plots_feature_collection
    from farmroute.plotting.plan_map import save_convergence, save_plan_map

    graph = result.problem.graph
    summary = summary_dict(graph, result.plan, result.evaluation)
    summary["inputs"] = input_files(out, result.problem.field.path, result.problem.fleet.path, result.settings)
    farm = farm_name(result.problem.field.path)
    plots_fc = {"type": "FeatureCollection", "name": farm, **plots_feature_collection(result.problem.model)}
    routes_fc = routes_feature_collection(graph, result.timeline)
    with atomic_output_dir(out, force, inputs) as tmp:
        write_json(tmp / "summary.json", summary)
        write_json(tmp / "task_graph.json", graph.to_json_dict(), compact=True)
        write_json(tmp / "routes.geojson", routes_fc, compact=True)
        write_json(tmp / "plots.geojson", plots_fc, compact=True)
        write_plan_csv(tmp / "plan.csv", graph, result.timeline)
        ev = result.evaluation
        src = Path(result.problem.field.path)
        title = (
            f"{src.parent.name}/{src.name}: {result.plan.label}, objective {result.plan.objective} — "
            f"transfer {ev.distance_m / 1000:.2f} km, makespan {ev.makespan_s / 3600:.2f} h, "
            f"fuel {ev.total_fuel_l:.1f} L"
        )
        save_plan_map(tmp / "map.png", result.problem.model.active_plots, result.timeline, ev, title)
        extra = ["html"] + [f for f in formats if f in ("isoxml", "kml")]
        write_exports(tmp, extra, graph, summary, plots_fc, routes_fc, farm, basemap=basemap)
        curve = result.plan.stats.get("convergence") or result.plan.stats.get("polish", {}).get("convergence")
        if plot_convergence:
            if curve:
                save_convergence(tmp / "convergence.png", curve, result.plan.solver, result.plan.objective)
            else:
                log.warning("solver %s keeps no convergence curve; no convergence.png", result.plan.solver)
    return summary


def _sha256(path: str | Path) -> str:
    import hashlib

    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def input_files(out: str | Path, field: str | Path, fleet: str | Path, settings: dict | None) -> dict:
    """summary.json's ``inputs``: the field and fleet files (paths relative to the output folder,
    so that a project moved as a whole still works) with their SHA-256, and the overrides."""
    import os

    base = Path(out).resolve()

    def rel(f):
        return Path(os.path.relpath(Path(f).resolve(), base)).as_posix()

    return {
        "field": rel(field),
        "fleet": rel(fleet),
        "field_sha256": _sha256(field),
        "fleet_sha256": _sha256(fleet),
        **{k: v for k, v in (settings or {}).items()},
    }


def default_plan_dir(field: str | Path, objective: str) -> Path:
    field = Path(field)
    return field.parent / f"{field.stem}-plan-{objective}"


def write_compare_dir(
    problem: Problem, objective: str, rows: list[CompareRow], out: str | Path, force: bool, inputs: tuple = ()
) -> dict:
    """compare.csv, compare.json (every plan's figures and routes) and compare.png (maps side by side)."""
    import csv

    from farmroute.plotting.plan_map import save_compare_map

    graph = problem.graph
    doc = {
        "schema": "farmroute.compare/1",
        "objective": objective,
        "field": str(problem.field.path),
        "lines": graph.n_lines,
        "vehicles": graph.n_vehicles,
        "solvers": [],
    }
    for r in rows:
        entry = {"solver": r.solver, "error": r.error}
        if r.plan is not None:
            entry.update(summary_dict(graph, r.plan, r.evaluation))
            entry["runtime_s"] = round(r.runtime_s, 4)
        doc["solvers"].append(entry)
    with atomic_output_dir(out, force, inputs) as tmp:
        write_json(tmp / "compare.json", doc)
        with open(tmp / "compare.csv", "w", newline="", encoding="utf-8") as f:
            w = csv.writer(f)
            w.writerow(
                [
                    "solver",
                    "planned_by",
                    "transfer_distance_m",
                    "makespan_s",
                    "fuel_l",
                    "runtime_s",
                    "fallback",
                    "error",
                ]
            )
            for r in rows:
                ev = r.evaluation
                fb = r.plan.fallback if r.plan is not None else None
                w.writerow(
                    [
                        r.solver,
                        r.plan.planned_by if r.plan is not None else "",
                        *(
                            ("", "", "")
                            if ev is None
                            else (f"{ev.distance_m:.3f}", f"{ev.makespan_s:.3f}", f"{ev.total_fuel_l:.5f}")
                        ),
                        f"{r.runtime_s:.4f}",
                        fb["reason"] if isinstance(fb, dict) else (fb or ""),
                        r.error or "",
                    ]
                )
        ok = [r for r in rows if r.plan is not None]
        if ok:
            save_compare_map(
                tmp / "compare.png",
                problem.model.active_plots,
                [(r.solver, build_timeline(graph, r.plan), r.evaluation) for r in ok],
                objective,
            )
    return doc


def default_compare_dir(field: str | Path, objective: str) -> Path:
    field = Path(field)
    return field.parent / f"{field.stem}-compare-{objective}"


def export_plan_dir(
    plan_dir: str | Path,
    formats: list[str],
    out: str | Path | None = None,
    force: bool = False,
    basemap: str | None = None,
) -> tuple[Path, list[str]]:
    """Export a written plan folder (``formats`` of EXPORT_FORMATS): into the folder itself, or
    into a new folder ``out``. An existing file is replaced only with ``force``; nothing is left
    half-written (every file goes to a temporary folder first)."""
    import json
    import os
    import shutil
    import tempfile

    from farmroute.outputs.exports import EXPORT_FILES, write_exports
    from farmroute.outputs.plan_files import load_plan_dir

    pdir = load_plan_dir(plan_dir)
    plan_dir = Path(plan_dir)
    docs = {}
    for name in ("plots.geojson", "routes.geojson"):
        f = plan_dir / name
        if not f.exists():
            raise InputError(
                f"{name} is missing (the plan was written by an older farmroute)",
                path=plan_dir,
                fix="plan again with this version of farmroute",
            )
        try:
            docs[name] = json.loads(f.read_text(encoding="utf-8"))
        except json.JSONDecodeError as exc:
            raise InputError(f"not JSON ({exc.msg})", path=f, fix="the plan folder is damaged; plan again") from None
    plots_fc = docs["plots.geojson"]
    if not isinstance(plots_fc, dict) or not any(
        isinstance(f, dict) and (f.get("properties") or {}).get("kind") == "plot" for f in plots_fc.get("features", [])
    ):
        raise InputError("holds no plot", path=plan_dir / "plots.geojson", fix="the plan folder is damaged; plan again")
    farm = str(plots_fc.get("name") or plan_dir.resolve().name)
    names = [EXPORT_FILES[f] for f in formats]

    def write(folder: Path) -> list[str]:
        try:
            return write_exports(
                folder, formats, pdir.graph, pdir.summary, plots_fc, docs["routes.geojson"], farm, basemap=basemap
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError(
                f"damaged plan files ({type(exc).__name__}: {exc})", path=plan_dir, fix="plan again"
            ) from None

    if out is not None:
        with atomic_output_dir(out, force, ()) as tmp:
            written = write(tmp)
        return Path(out), written
    existing = [n for n in names if (plan_dir / n).exists()]
    if existing and not force:
        raise InputError(
            f"{', '.join(existing)} already exist(s)",
            path=plan_dir,
            fix="add --force to replace, or give --out a new folder",
        )
    tmp = Path(tempfile.mkdtemp(prefix=".export.", suffix=".tmp", dir=plan_dir))
    try:
        written = write(tmp)
        for n in written:
            os.replace(tmp / n, plan_dir / n)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return plan_dir, written


# ---------------------------------------------------------------- replan


@dataclass
class ReplanResult:
    plan_dir: Path
    phase1: Phase1
    phase2: Phase2
    plan: Plan  # phase 2, on phase2.graph
    evaluation: Evaluation  # phase 2
    timeline: Timeline  # phase 2, on the operation's clock (from T)
    report: dict  # replan.json
    inputs: dict  # the field/fleet/added files used


def _recorded_inputs(pdir, field: str | Path | None, fleet: str | Path | None) -> tuple[Path, Path, dict]:
    rec = pdir.summary.get("inputs") or {}
    fix = "give them with --field FIELD --fleet FLEET"
    paths = []
    for key, given in (("field", field), ("fleet", fleet)):
        if given is not None:
            paths.append(Path(given))
            continue
        if not rec.get(key):
            raise InputError(
                f"summary.json does not name the {key} file the plan was made from (a plan written "
                "by an older farmroute)",
                path=pdir.path / "summary.json",
                fix=fix,
            )
        f = (pdir.path / rec[key]).resolve()
        if not f.exists():
            raise InputError(
                f"the plan's {key} file {rec[key]} (relative to the plan folder) is not there", path=pdir.path, fix=fix
            )
        paths.append(f)
        if rec.get(f"{key}_sha256") and _sha256(f) != rec[f"{key}_sha256"]:
            log.warning("%s changed since the plan was made; the lines are checked against the plan", f)
    return paths[0], paths[1], rec


def replan(
    plan_dir: str | Path,
    at: str,
    remove: tuple[str, ...] = (),
    add_plots: str | Path | None = None,
    solver: str | None = None,
    objective: str | None = None,
    seed: int = 0,
    time_limit_s: float | None = None,
    field: str | Path | None = None,
    fleet: str | Path | None = None,
    progress=None,
    allow_fallback: bool = True,
) -> ReplanResult:
    """Replan a written plan at moment ``at`` (``50%``, ``2h15m``, …): vehicles withdrawn, plots
    added; the phase-2 plan with the chosen solver and the figures over both phases."""
    from farmroute.dynamic import build_phase2, check_changes, replan_report, solve_phase2
    from farmroute.io.fields import read_field_file
    from farmroute.io.fleet import load_fleet
    from farmroute.outputs.plan_files import load_plan_dir
    from farmroute.plan.plan import validate
    from farmroute.plan.timeline import parse_time
    from farmroute.solvers import supports_fixed_first
    from farmroute.solvers.base import FIXED_FIRST, able

    pdir = load_plan_dir(plan_dir)
    if pdir.summary.get("replan"):
        raise InputError(
            "this folder was written by 'farmroute replan'; replanning a replan is not supported",
            path=pdir.path,
            fix="replan the original plan folder (replan.json names it) at the later moment",
        )
    makespan = pdir.timeline.makespan_s
    try:
        t_s = parse_time(at, makespan)
    except ValueError:
        raise InputError(
            f"cannot read the moment {at!r}",
            item="--at",
            fix="give e.g. 50% (of the planned makespan), 2h15m, 90m, 5400s or 1:30:00",
        ) from None
    remove = tuple(dict.fromkeys(remove))
    check_changes(pdir.graph, pdir.timeline, t_s, remove)
    objective = objective or (pdir.plan.objective if pdir.plan.objective in OBJECTIVES else "time")
    if solver is None:
        base = (pdir.plan.solver or "").split("+")[0]
        solver = base if base in available() and supports_fixed_first(base) else "greedy"
        log.info(
            "replanning with solver %s, objective %s (the plan's; --solver/--objective to change)", solver, objective
        )
    check_plan_options(objective, solver, time_limit_s)
    if not supports_fixed_first(solver):
        raise InputError(
            f"solver {solver!r} cannot keep a vehicle's first task fixed, which replanning needs",
            item="--solver",
            fix=f"choose one of {', '.join(able(FIXED_FIRST))}",
        )
    field_path, fleet_path, rec = _recorded_inputs(pdir, field, fleet)
    fleet_in = load_fleet(fleet_path)
    field_in = read_field_file(field_path, source_crs=rec.get("crs"))
    added = read_field_file(add_plots) if add_plots is not None else None
    phase1 = Phase1(field_in, fleet_in, pdir.graph, pdir.plan, pdir.timeline, rec.get("width_m"), rec.get("headland_m"))
    p2 = build_phase2(phase1, t_s, remove, added)
    plan2 = solve_phase2(
        p2,
        lambda g, ff: run_solver(
            g, objective, solver, seed, time_limit_s, progress, fixed_first=ff, allow_fallback=allow_fallback
        ),
    )
    plan2 = plan2.with_meta(objective=objective, solver=plan2.solver if plan2.solver != "none" else solver)
    validate(p2.graph, plan2)
    ev2 = evaluate(p2.graph, plan2)
    tl2 = build_timeline(p2.graph, plan2, start_s=t_s)
    used = {
        "plan_dir": str(pdir.path),
        "field": str(field_path),
        "fleet": str(fleet_path),
        "added_plots": str(add_plots) if add_plots is not None else None,
        "at": at,
        "width_m": rec.get("width_m"),
        "headland_m": rec.get("headland_m"),
        "crs": rec.get("crs"),
    }
    report = replan_report(phase1, p2, plan2, ev2, planned_totals=pdir.summary.get("totals"))
    return ReplanResult(pdir.path, phase1, p2, plan2, ev2, tl2, report, used)


def default_replan_dir(plan_dir: str | Path) -> Path:
    plan_dir = Path(plan_dir)
    return plan_dir.parent / f"{plan_dir.name}-replan"


def write_replan_dir(result: ReplanResult, out: str | Path, force: bool) -> dict:
    """The same files as a plan (for phase 2; routes on the operation's clock) plus replan.json
    and maps of both phases: map.png and map.html (phase 1, driven up to T, in grey; phase 2 per
    vehicle in its colour)."""
    import os

    import numpy as np

    from farmroute.outputs.lines_geojson import plots_feature_collection
    from farmroute.plan.timeline import format_duration
    from farmroute.plotting.replan_map import save_replan_map
    from farmroute.plotting.web_map import save_web_map

    graph = result.phase2.graph
    used = result.inputs
    base = Path(out).resolve()

    def rel(f):
        return Path(os.path.relpath(Path(f).resolve(), base)).as_posix()

    summary = summary_dict(graph, result.plan, result.evaluation)
    summary["replan"] = {
        "plan_dir": rel(result.plan_dir),
        "t_s": round(result.phase2.t_s, 3),
        "note": "phase 2 only: figures from T on (times are durations from T); "
        "routes.geojson and plan.csv are on the operation's clock; replan.json has "
        "both phases",
    }
    summary["inputs"] = input_files(
        out, used["field"], used["fleet"], {k: used[k] for k in ("width_m", "headland_m", "crs")}
    )
    report = dict(result.report)
    report["inputs"] = {
        "plan_dir": rel(result.plan_dir),
        "field": rel(used["field"]),
        "fleet": rel(used["fleet"]),
        "added_plots": rel(used["added_plots"]) if used["added_plots"] else None,
        "at": used["at"],
    }
    inputs = tuple(x for x in (used["field"], used["fleet"], used["added_plots"]) if x) + (
        result.plan_dir / "summary.json",
    )
    p1, p2 = result.phase1, result.phase2
    routes_fc = routes_feature_collection(graph, result.timeline)
    # map.html: phase 1 is what was driven up to T (on the plan's graph, as map.png draws it)
    phase1_fc = routes_feature_collection(p1.graph, p1.timeline.until(p2.t_s))
    farm = farm_name(used["field"])
    plots_fc = {"type": "FeatureCollection", "name": farm, **plots_feature_collection(p2.model)}

    def line_ends(g, lines):
        e = np.round(np.asarray(g.entrances_lonlat, dtype=float), 7)
        return [(g.line_ids[i], k, float(e[i, k, 0]), float(e[i, k, 1])) for i in lines for k in (0, 1)]

    # every line of the field: the plan's and the added ones (not the phase-2 rests of lines cut at T)
    entrances = line_ends(p1.graph, range(len(p1.graph.line_ids))) + line_ends(
        graph, [i for i, kind in enumerate(p2.kind) if kind == "added"]
    )
    changes = []
    if report["changes"]["removed_vehicles"]:
        changes.append("withdrawn " + ", ".join(report["changes"]["removed_vehicles"]))
    if report["changes"]["added_plots"]:
        changes.append("added plots " + ", ".join(report["changes"]["added_plots"]))
    frac = report.get("t_fraction_of_planned_makespan")
    tot = report["total"]
    title = (
        f"{farm}: replanned at {format_duration(p2.t_s)} h"
        f"{f' ({100 * frac:.0f}% of the plan)' if frac is not None else ''}"
        f"{'; ' + '; '.join(changes) if changes else ''} — phase 2: {report['phase2']['solver']}, "
        f"objective {report['phase2']['objective']} — both phases: transfer "
        f"{tot['transfer_distance_m'] / 1000:.2f} km, makespan {tot['makespan_s'] / 3600:.2f} h, "
        f"fuel {tot['fuel_l']:.1f} L"
    )
    with atomic_output_dir(out, force, inputs) as tmp:
        write_json(tmp / "summary.json", summary)
        write_json(tmp / "task_graph.json", graph.to_json_dict(), compact=True)
        write_json(tmp / "routes.geojson", routes_fc, compact=True)
        write_json(tmp / "plots.geojson", plots_fc, compact=True)  # as plan's: 'export' reads it
        write_plan_csv(tmp / "plan.csv", graph, result.timeline)
        write_json(tmp / "replan.json", report)
        save_replan_map(tmp / "map.png", result, report)
        save_web_map(
            tmp / "map.html", plots_fc, routes_fc, summary["vehicles"], entrances, title, phase1_routes_fc=phase1_fc
        )
    return report
