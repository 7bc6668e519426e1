"""What the commands' use cases share: checking the planning options, one solver run with its
errors made input errors, and how a written folder names the files it was made from."""

from __future__ import annotations

import hashlib
import math
import os
from pathlib import Path

from farmroute.errors import InputError
from farmroute.plan.plan import OBJECTIVES
from farmroute.plan.result import SolveResult
from farmroute.solvers import available, solve
from farmroute.solvers.stop import MaxRuntime


def check_plan_options(objective: str, solver: str, time_limit_s: float | None) -> None:
    """An unknown objective or solver, or a time limit that is negative or not a number."""
    if objective not in OBJECTIVES:
        raise InputError(
            f"unknown objective {objective!r}", param="objective", fix=f"choose one of {', '.join(OBJECTIVES)}"
        )
    names = sorted(available())
    if solver not in names:
        raise InputError(f"unknown solver {solver!r}", param="solver", fix=f"choose one of {', '.join(names)}")
    if time_limit_s is not None and not (time_limit_s >= 0 and math.isfinite(time_limit_s)):
        raise InputError(
            f"time limit {time_limit_s:g} s is negative or not a number",
            param="time_limit_s",
            fix="give a time limit in seconds ≥ 0",
        )


def default_time_limit(solver: str, n_tasks: int = 0) -> float:
    """Without a time limit: the table in farmroute.solvers.budgets (auto 2 s, growing on farms of
    more than 300 tasks; the others 10 s)."""
    from farmroute.solvers.budgets import plan_time_limit

    return plan_time_limit(solver, n_tasks)


def run_solver(
    graph,
    objective: str,
    solver: str,
    seed: int,
    time_limit_s: float | None,
    progress=None,
    fixed_first: dict | None = None,
    allow_fallback: bool = True,
) -> SolveResult:
    """One solver run; a missing optional dependency or an unsupported request becomes a clear
    input error. With ``allow_fallback=False`` a solver that cannot plan raises
    :class:`farmroute.errors.FallbackRefused` instead of handing over."""
    from farmroute.plan.stops import Infeasible
    from farmroute.solvers import UnsupportedSolver
    from farmroute.solvers.base import OptionalSolverMissing

    stop = MaxRuntime(time_limit_s if time_limit_s is not None else default_time_limit(solver, graph.n_lines))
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
    except OptionalSolverMissing as exc:
        raise InputError(
            str(exc), item=f"{{opt:solver}} {solver}", fix="install the extra or choose another solver"
        ) from None
    except UnsupportedSolver as exc:
        raise InputError(str(exc), item=f"{{opt:solver}} {solver}", fix="choose another solver") from None
    except Infeasible as exc:  # tanks and shifts: a day too short for a task with its detours
        raise InputError(
            str(exc), item="shift_h", fix="give a longer shift_h, or service points nearer the fields"
        ) from None


def farm_name(field: str | Path) -> str:
    """What the exports call the farm: the field file's folder (``dk_farm``), else its stem."""
    src = Path(field)
    return src.parent.name or src.stem


def sha256(path: str | Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def relative_to(path: str | Path, out: str | Path) -> str:
    """``path`` relative to the output folder ``out`` (so that a project moved whole still works)."""
    return Path(os.path.relpath(Path(path).resolve(), Path(out).resolve())).as_posix()


def input_files(out: str | Path, field: str | Path, fleet: str | Path, settings: dict | None) -> dict:
    """summary.json's ``inputs``: the field and fleet files (relative to the output folder) with
    their SHA-256, and the overrides the field model ran with (a roads file, relative to the
    output folder, with its SHA-256)."""
    doc = {
        "field": relative_to(field, out),
        "fleet": relative_to(fleet, out),
        "field_sha256": sha256(field),
        "fleet_sha256": sha256(fleet),
        **{k: v for k, v in (settings or {}).items()},
    }
    if doc.get("roads"):
        doc["roads_sha256"] = sha256(doc["roads"])
        doc["roads"] = relative_to(doc["roads"], out)
    return doc


def offroad(model, free_travel_max_m: float, source: str | Path, timeline):
    """The cross-country share of ``timeline``'s transfer on the field model ``model``
    (:mod:`farmroute.plan.offroad`), warned about (naming ``source``) when it drives
    cross-country farther than ``free_travel_max_m`` at a stretch."""
    import logging

    from farmroute.plan.offroad import cross_country

    cc = cross_country(
        timeline,
        [(p.id, p.polygon) for p in model.active_plots],
        [r.line for r in model.roads],
        free_travel_max_m,
    )
    msg = cc.warning(has_roads=bool(model.roads))
    if msg:
        logging.getLogger("farmroute").warning("%s: %s", source, msg)
    return cc
