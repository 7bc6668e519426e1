"""``farmroute benchmark --dynamic``: the papers' dynamic arrangement (Table III protocol).

On every scenario of a set, each solver plans phase 1 for its objective, the plan runs until a
fraction of its makespan, and the same solver replans the rest for the same objective:

- **field increase**: phase 1 plans all plots but one (farms of 2–3 plots) or two (4–6 plots);
  those are added at T;
- **vehicle decrease**: at T every vehicle but two is withdrawn (farms with 3 or more vehicles;
  the two that stay are drawn per scenario).

The figures are the totals over both phases (``farmroute.dynamic``): transfer distance,
makespan on the operation's clock, fuel. The plots held back and the vehicles kept are drawn
from a generator seeded by the scenario, the same for every solver.
"""

from __future__ import annotations

import zlib
from pathlib import Path

import numpy as np

from farmroute.parallel import task_pool

MODES = ("field-increase", "vehicle-decrease")
DEFAULT_AT = {"field-increase": (0.5,), "vehicle-decrease": (0.5, 0.25)}


DEFAULT_SOLVERS = ("oga", "ls", "jpds")  # the README's default for --dynamic


def _scenario_rng(name: str, seed: int) -> np.random.Generator:
    return np.random.default_rng([zlib.crc32(name.encode()), seed])


def dynamic_case(field, fleet, mode: str, name: str, seed: int):
    """(phase-1 field, added plots or None, withdrawn vehicle names) for one scenario, or None
    when the mode does not apply (fewer than 3 vehicles, fewer than 2 plots with lines)."""
    from farmroute.io.fields import FieldInput
    from farmroute.problem.build import problem_from

    rng = _scenario_rng(name, seed)
    if mode == "vehicle-decrease":
        names = [v.name for v in fleet.vehicles]
        if len(names) < 3:
            return None
        keep = set(rng.choice(len(names), size=2, replace=False).tolist())
        return field, None, tuple(n for k, n in enumerate(names) if k not in keep)
    with_lines = sorted(set(problem_from(field, fleet).graph.line_plot))
    if len(with_lines) < 2:
        return None
    hold = 1 if len(with_lines) <= 3 else 2
    held = set(rng.choice(with_lines, size=hold, replace=False).tolist())
    first = FieldInput(field.path, tuple(p for p in field.plots if p.id not in held), field.roads, field.depot_lonlat)
    added = FieldInput(field.path, tuple(p for p in field.plots if p.id in held), (), None)
    return first, added, ()


def _run(task, files: dict) -> list[dict]:
    """One (scenario, objective, solver) in a worker: the scenario's two files (``files``: name →
    field and fleet text, sent once to each worker) are read from a folder of the worker's own."""
    import tempfile

    from farmroute.benchmark import collect_warnings

    with collect_warnings() as warnings, tempfile.TemporaryDirectory(prefix="farmroute-dyn-") as tmp:
        folder = Path(tmp)
        field_text, fleet_text = files[task[0]]
        (folder / "fields.geojson").write_text(field_text, encoding="utf-8")
        (folder / "fleet.yaml").write_text(fleet_text, encoding="utf-8")
        rows = _run_case(task, folder)
    for r in rows:  # the field model's and the solvers' warnings (fallbacks included) stay in the rows
        r["warnings"] = list(dict.fromkeys(warnings))
    return rows


def _run_case(task, scen_dir: Path) -> list[dict]:
    """One (scenario, objective, solver): phase 1, then a row for the replan at each fraction."""
    name, objective, solver, mode, fractions, seed = task
    from farmroute.benchmark import run_solver
    from farmroute.dynamic import Phase1
    from farmroute.io.fields import read_field_file
    from farmroute.io.fleet import load_fleet
    from farmroute.plan.evaluate import evaluate
    from farmroute.plan.timeline import build_timeline
    from farmroute.problem.build import problem_from

    field = read_field_file(scen_dir / "fields.geojson")
    fleet = load_fleet(scen_dir / "fleet.yaml")
    case = dynamic_case(field, fleet, mode, name, seed)
    if case is None:
        return []
    first, added, removed = case
    problem = problem_from(first, fleet)
    g = problem.graph
    res1 = run_solver(g, objective, solver, seed)
    tl = build_timeline(g, res1.plan)
    phase1 = Phase1(first, fleet, g, res1.plan, tl)
    ev1 = evaluate(g, res1.plan)
    rows = []
    for frac in fractions:
        t_s = frac * tl.makespan_s
        row = _phase1_row(task, frac, field, fleet, case, g, res1, ev1)
        try:
            p2, plan2, rep = _replan(phase1, t_s, removed, added, objective, solver, seed)
        except Exception as exc:  # noqa: BLE001 - one failing replan must not sink the benchmark
            rows.append(_error_row(row, exc, scen_dir))
            continue
        rows.append(_replan_row(row, t_s, p2, plan2, rep))
    return rows


def _phase1_row(task, frac: float, field, fleet, case, g, res1, ev1) -> dict:
    """A row's scenario and setting columns and its phase-1 figures, for the replan at ``frac``."""
    from farmroute.benchmark import run_record

    name, objective, solver, mode, _, _ = task
    _, added, removed = case
    return {
        "scenario": name,
        "objective": objective,
        "solver": solver,
        "mode": mode,
        "at": frac,
        "plots": len(field.plots),
        "vehicles": len(fleet.vehicles),
        "lines_phase1": g.n_lines,
        "removed": list(removed),
        "added_plots": [p.id for p in added.plots] if added else [],
        "runtime_phase1_s": res1.runtime_s,
        "planned_time_s": ev1.makespan_s,
        **{f"{k}_phase1": v for k, v in run_record(res1).items()},
    }


def _replan(phase1, t_s: float, removed, added, objective: str, solver: str, seed: int):
    """(phase 2, its plan, replan.json's figures): the same solver replans the rest at ``t_s``."""
    from farmroute.benchmark import run_solver
    from farmroute.dynamic import build_phase2, replan_report, solve_phase2
    from farmroute.plan.evaluate import evaluate

    p2 = build_phase2(phase1, t_s, removed, added)
    plan2 = solve_phase2(p2, lambda sub, ff: run_solver(sub, objective, solver, seed, ff), objective)
    ev2 = evaluate(p2.graph, plan2.plan)
    rep = replan_report(phase1, p2, plan2, ev2)
    return p2, plan2, rep


def _error_row(row: dict, exc: Exception, scen_dir: Path) -> dict:
    """The row of a replan that failed: phase 1's solver and checkpoint, and the error."""
    where = str(scen_dir) + "/"  # name files as in the scenario's folder, not by a worker's temporary one
    fb1 = row["fallback_phase1"]
    return {
        **row,
        "planned_by": row["planned_by_phase1"],
        "fallback": fb1 and f"phase 1: {fb1}",
        "fallback_to": [row["planned_by_phase1"]] if fb1 else [],
        "checkpoint": row["checkpoint_phase1"],
        "checkpoint_sha256": row["checkpoint_sha256_phase1"],
        "error": f"{type(exc).__name__}: {exc}".replace(where, ""),
    }


def _replan_row(row: dict, t_s: float, p2, plan2, rep: dict) -> dict:
    """The row of a replan: phase 2's solver and checkpoint, the two-phase totals and each phase's."""
    from farmroute.benchmark import run_record

    tot = rep["total"]
    rec2 = run_record(plan2)
    # the row's planned_by/checkpoint are phase 2's; fallback and fallback_to name either phase's
    both = "; ".join(f"phase {n}: {fb}" for n, fb in ((1, row["fallback_phase1"]), (2, rec2["fallback"])) if fb)
    to = sorted(
        {
            pb
            for pb, fb in (
                (row["planned_by_phase1"], row["fallback_phase1"]),
                (rec2["planned_by"], rec2["fallback"]),
            )
            if fb
        }
    )
    return {
        **row,
        **rec2,
        "fallback_phase2": rec2["fallback"],
        "fallback": both or None,
        "fallback_to": to,
        "error": None,
        "t_s": t_s,
        "lines_phase2": p2.graph.n_lines,
        "added_lines": len(p2.added_lines),
        "distance_m": tot["transfer_distance_m"],
        "time_s": tot["makespan_s"],
        "fuel_l": tot["fuel_l"],
        "runtime_s": plan2.runtime_s,
        "phase1": rep["phase1"],
        "phase2": {k: rep["phase2"][k] for k in ("transfer_distance_m", "makespan_s", "fuel_l")},
    }


def run_dynamic(
    scenario_dirs: list[tuple[Path, str]],
    solvers: list[str],
    objectives: list[str],
    mode: str,
    fractions: tuple[float, ...],
    seed: int = 0,
    workers: int = 2,
    progress=None,
    scheduler: str | None = None,
) -> list[dict]:
    """Every (scenario, objective, solver): phase 1, then a replan at each fraction; in a pool
    (``scheduler``: see :func:`farmroute.parallel.task_pool`)."""
    tasks = [
        (name, o, s, mode, tuple(fractions), seed) for _, name in scenario_dirs for o in objectives for s in solvers
    ]
    files = {
        name: ((d / "fields.geojson").read_text(encoding="utf-8"), (d / "fleet.yaml").read_text(encoding="utf-8"))
        for d, name in scenario_dirs
    }
    rows: list[dict] = []
    with task_pool(workers, scheduler, shared=files) as pool:
        for done, r in enumerate(pool.map(_run, tasks, chunksize=1), 1):
            rows.extend(r)
            if progress:
                progress(done, len(tasks))
    return rows


def scenario_dirs(set_dirs: list[Path]) -> list[tuple[Path, str]]:
    """(folder, name) of every scenario of the sets (each a folder made by ``generate``)."""
    out = []
    for d in set_dirs:
        for s in sorted((d / "scenarios").iterdir()):
            out.append((s, f"{d.name}/{s.name}" if len(set_dirs) > 1 else s.name))
    return out


def summarise_dynamic(rows: list[dict], solvers: list[str], objectives: list[str], fractions) -> dict:
    """Per fraction the papers' table of two-phase totals (``farmroute.benchmark.summarise``),
    over the scenarios where every solver replanned."""
    from farmroute.benchmark import summarise

    out = {}
    for frac in fractions:
        ok = [r for r in rows if r["at"] == frac and not r.get("error")]
        complete = {(r["scenario"], r["objective"]) for r in ok}
        complete = {
            c for c in complete if {r["solver"] for r in ok if (r["scenario"], r["objective"]) == c} >= set(solvers)
        }
        use = [r for r in ok if (r["scenario"], r["objective"]) in complete]
        key = f"{round(100 * frac):d}%"
        out[key] = summarise(use, solvers, objectives) if use else {"table": [], "by_plots": {}, "by_vehicles": {}}
        out[key]["scenarios"] = len({r["scenario"] for r in use})
        out[key]["errors"] = sum(1 for r in rows if r["at"] == frac and r.get("error"))
    return out


def markdown_dynamic(summary: dict, meta: dict) -> str:
    from farmroute.benchmark import header_lines, table_lines

    what = {
        "field-increase": (
            "field increase: phase 1 plans all plots but 1 (2–3 plots) or 2 (4–6 plots), the rest are added at T"
        ),
        "vehicle-decrease": ("vehicle decrease: at T every vehicle but two is withdrawn (scenarios with ≥ 3 vehicles)"),
    }[meta["mode"]]
    lines = [
        f"# Dynamic benchmark ({meta['mode']}): {meta['set']}, {meta['date']}",
        "",
        *header_lines(meta),
        (
            f"Protocol — {what}. Each solver plans phase 1 and replans phase 2 for its own objective (budgets "
            "above, per phase). Figures: means of the totals over both phases (transfer distance, "
            "makespan on the operation's clock, fuel); runtime = the phase-2 solve."
        ),
        "",
    ]
    for key, s in summary.items():
        failed = f", {s['errors']} failed runs" if s["errors"] else ""
        lines += [f"## Replanned at {key} of the planned makespan ({s['scenarios']} scenarios{failed})", ""]
        lines += table_lines(s) if s["table"] else ["(no scenario)"]
        lines.append("")
    return "\n".join(lines)
