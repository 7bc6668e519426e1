"""``farmroute replan`` and ``farmroute compare``."""

from __future__ import annotations

import contextlib
import json
from pathlib import Path
from typing import Annotated, Optional

import typer
from rich.text import Text

from farmroute.cli.main import app, err, log
from farmroute.cli.options import (
    FLAGS,
    FieldArg,
    FleetArg,
    ForceOpt,
    HeadlandOpt,
    NoFallbackOpt,
    NoFreeTravelOpt,
    ObjectiveOpt,
    PlanDirArg,
    RoadsOpt,
    SeedOpt,
    WidthOpt,
    check_out,
    handles_input_errors,
    names,
    out_option,
    value,
)
from farmroute.cli.tables import compare_table, replan_table, solver_progress
from farmroute.plan.objective import Objective


@app.command()
@handles_input_errors
def replan(
    plan_dir: PlanDirArg,
    at: Annotated[
        str,
        typer.Option("--at", help="The moment to replan: 50% (of the planned makespan), 2h15m, 90m, 5400s or 1:30:00."),
    ],
    remove_vehicle: Annotated[
        Optional[list[str]],
        typer.Option(
            "--remove-vehicle",
            help="A vehicle withdrawn at that moment (it finishes its line and drives to its end point); repeatable.",
        ),
    ] = None,
    add_plots: Annotated[
        Optional[Path],
        typer.Option("--add-plots", help="A field file with plots that become available at that moment."),
    ] = None,
    solver: Annotated[
        Optional[str], typer.Option("--solver", "-s", help="Solver for phase 2 (default: the plan's, else greedy).")
    ] = None,
    objective: Annotated[
        Optional[Objective], typer.Option("--objective", help="distance, time or fuel (default: the plan's).")
    ] = None,
    out_dir: Annotated[Optional[Path], out_option("Output folder; default: PLAN_DIR-replan beside it.")] = None,
    seed: SeedOpt = 0,
    time_limit: Annotated[Optional[float], typer.Option("--time-limit", help="Solver time limit in seconds.")] = None,
    field: Annotated[
        Optional[Path],
        typer.Option("--field", help="The field file the plan was made from (default: the one summary.json names)."),
    ] = None,
    fleet: Annotated[
        Optional[Path],
        typer.Option("--fleet", help="The fleet file the plan was made from (default: the one summary.json names)."),
    ] = None,
    roads: Annotated[
        Optional[Path],
        typer.Option(
            "--roads",
            help="Roads file (GeoJSON from 'farmroute roads', .osm, .osm.pbf); default: the one the plan was made with.",
        ),
    ] = None,
    no_free_travel: NoFreeTravelOpt = False,
    as_json: Annotated[bool, typer.Option("--json", help="Print replan.json instead of the table.")] = False,
    no_fallback: NoFallbackOpt = False,
    force: ForceOpt = False,
):
    """Replan a plan in progress: from a moment on, with vehicles withdrawn or plots added.

    Finds where every vehicle is at that moment, keeps what was worked, lets a vehicle inside a
    line finish it, and plans the rest. Writes the phase-2 plan files (summary.json,
    task_graph.json, routes.geojson, plots.geojson, plan.csv), replan.json (both phases), map.png and map.html
    (both phases: what was driven up to that moment in grey, the new routes in the vehicles'
    colours).

    \b
    Example:
      farmroute replan runs/dk_farm-time --at 50% --remove-vehicle T3 --solver ls --time-limit 2
    """
    from farmroute.app.replan import default_replan_dir, write_replan_dir
    from farmroute.app.replan import replan as replan_fn
    from farmroute.outputs.atomic import check_output_dir

    check_out(out_dir)
    out_dir = out_dir or default_replan_dir(plan_dir)
    check_output_dir(out_dir, force, (plan_dir / "summary.json", field, fleet, add_plots, roads))
    with solver_progress(solver or "phase 2") as progress:
        result = replan_fn(
            plan_dir,
            at,
            tuple(remove_vehicle or ()),
            add_plots,
            solver=solver,
            objective=value(objective),
            seed=seed,
            time_limit_s=time_limit,
            field=field,
            fleet=fleet,
            progress=progress,
            allow_fallback=not no_fallback,
            roads=roads,
            free_travel=False if no_free_travel else None,
        )
    report = write_replan_dir(result, out_dir, force)
    if as_json:
        typer.echo(json.dumps(report, indent=2))
    else:
        replan_table(report)
    log.info("wrote %s: %s", out_dir, ", ".join(sorted(p.name for p in Path(out_dir).iterdir())))


@app.command()
@handles_input_errors
def compare(
    field: FieldArg,
    fleet: FleetArg,
    objective: ObjectiveOpt = Objective.TIME,
    solver_names: Annotated[
        str, typer.Option("--solvers", help="Comma-separated solver names.")
    ] = "random,greedy,ga,oga,ls",
    time_limit: Annotated[
        Optional[float], typer.Option("--time-limit", help="Time limit per solver in seconds.")
    ] = None,
    seed: SeedOpt = 0,
    out_dir: Annotated[
        Optional[Path], out_option("Output folder; default: FIELD's folder, <field>-compare-<objective>.")
    ] = None,
    width: WidthOpt = None,
    headland: HeadlandOpt = None,
    roads: RoadsOpt = None,
    no_free_travel: NoFreeTravelOpt = False,
    as_json: Annotated[bool, typer.Option("--json", help="Print compare.json instead of the table.")] = False,
    no_fallback: Annotated[
        bool, typer.Option("--no-fallback", help="A solver that would fall back to another counts as failed.")
    ] = False,
    force: ForceOpt = False,
):
    """Run several solvers on the same task graph and compare them (the papers' table).

    Writes compare.csv, compare.json and compare.png (the solvers' maps side by side).

    \b
    Example:
      farmroute compare samples/dk_farm/fields.geojson samples/dk_farm/fleet.yaml --objective fuel --solvers random,oga,ls
    """
    from farmroute.app.common import check_plan_options
    from farmroute.app.compare import compare_solvers, default_compare_dir, known_solvers, write_compare_dir
    from farmroute.outputs.atomic import check_output_dir
    from farmroute.problem.build import build_problem
    from farmroute.solvers import available

    check_out(out_dir)
    obj = objective.value
    given, twice = names(solver_names)
    if twice:
        log.warning("solvers named twice are run once: %s", ", ".join(twice))
    choices = ", ".join(sorted(available()))
    chosen = known_solvers(given, lambda n: log.warning("unknown solver %r skipped (choose from %s)", n, choices))
    check_plan_options(obj, chosen[0], time_limit)
    out_dir = out_dir or default_compare_dir(field, obj)
    check_output_dir(out_dir, force, (field, fleet))
    problem = build_problem(
        field, fleet, width_m=width, headland_m=headland, roads=roads, free_travel=not no_free_travel
    )
    with err.status("comparing solvers…") if err.is_terminal else contextlib.nullcontext():
        rows = compare_solvers(
            problem,
            obj,
            chosen,
            seed=seed,
            time_limit_s=time_limit,
            progress=lambda name: log.debug("%s done", name),
            allow_fallback=not no_fallback,
            names=FLAGS,
        )
    for r in rows:
        if r.error:
            log.warning("solver %s failed: %s", r.solver, r.error)
    if all(r.plan is None for r in rows):
        err.print(Text("error: ", style="bold red") + Text("no solver produced a plan; nothing written"))
        raise typer.Exit(1)
    doc = write_compare_dir(problem, obj, rows, out_dir, force, (field, fleet))
    if as_json:
        typer.echo(json.dumps(doc, indent=2))
    else:
        compare_table(rows, obj)
    log.info("wrote %s: %s", out_dir, ", ".join(sorted(p.name for p in Path(out_dir).iterdir())))
