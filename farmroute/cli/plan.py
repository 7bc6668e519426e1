"""``farmroute lines``, ``plan``, ``export``, ``simulate`` and ``solvers``."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Optional

import typer
from rich.table import Table

from farmroute.cli.main import app, err, log, out
from farmroute.cli.options import (
    BasemapOpt,
    CrsOpt,
    FieldArg,
    FleetArg,
    ForceOpt,
    HeadlandOpt,
    JsonOpt,
    NoFallbackOpt,
    NoFreeTravelOpt,
    ObjectiveOpt,
    PlanDirArg,
    RoadsOpt,
    SeedOpt,
    TimeLimitOpt,
    WidthOpt,
    check_out,
    handles_input_errors,
    out_option,
    value,
)
from farmroute.cli.tables import area_table, plot_table, solver_progress, vehicle_table
from farmroute.plan.objective import Objective


@app.command()
@handles_input_errors
def lines(
    field: FieldArg,
    fleet: FleetArg,
    out_dir: Annotated[Path, out_option("Output folder (created; see --force).")],
    width: WidthOpt = None,
    headland: HeadlandOpt = None,
    crs: CrsOpt = None,
    roads: RoadsOpt = None,
    no_free_travel: NoFreeTravelOpt = False,
    force: ForceOpt = False,
    as_json: JsonOpt = False,
):
    """Working lines, entrances, network and task graph of a field.

    Writes lines.geojson, task_graph.json and lines.png into --out and prints a table per plot.

    \b
    Example:
      farmroute lines samples/dk_farm/fields.geojson samples/dk_farm/fleet.yaml --out runs/lines
    """
    from farmroute.app.lines import write_lines

    problem, rows = write_lines(
        field,
        fleet,
        out_dir,
        force,
        width,
        headland,
        crs,
        status=err.status if err.is_terminal else None,
        roads=roads,
        free_travel=not no_free_travel,
    )
    model, graph = problem.model, problem.graph
    log.debug("timings: %s", {k: round(v, 3) for k, v in model.timings_s.items()})
    if as_json:
        doc = {"working_width_m": model.working_width_m, "network": model.network.mode, "lines": graph.n_lines}
        typer.echo(json.dumps({**doc, "plots": rows}, indent=2))
    else:
        plot_table(rows, model)
    mode = "roads" if model.network.mode == "roads" else "free travel around the fields (no roads given)"
    net = model.network
    if net.mode == "roads":
        from farmroute.geometry.network import EDGE_FREE

        links = (net.edge_kind == EDGE_FREE).nonzero()[0]
        if len(links):
            longest = float(net.edge_length_m[links].max())
            log.info(
                f"{len(links)} straight cross-country link(s) join what the roads do not reach (the longest "
                f"{longest:,.0f} m; {len(set(links) & set(net.long_free_edges()))} longer than free_travel_max_m, "
                f"{net.free_travel_max_m:,.0f} m)"
            )
    log.info(
        "wrote %s: lines.geojson, task_graph.json, lines.png (%d lines; network: %s)", out_dir, graph.n_lines, mode
    )


@app.command()
@handles_input_errors
def plan(
    field: FieldArg,
    fleet: FleetArg,
    objective: ObjectiveOpt = Objective.TIME,
    solver: Annotated[
        str,
        typer.Option(
            "--solver",
            "-s",
            help="Solver name (see 'farmroute solvers'); auto = JPDS-NN + local search when a checkpoint is present, else ls.",
        ),
    ] = "auto",
    out_dir: Annotated[
        Optional[Path], out_option("Output folder; default: FIELD's folder, named after it and the objective.")
    ] = None,
    seed: SeedOpt = 0,
    time_limit: TimeLimitOpt = None,
    width: WidthOpt = None,
    headland: HeadlandOpt = None,
    crs: CrsOpt = None,
    roads: RoadsOpt = None,
    no_free_travel: NoFreeTravelOpt = False,
    as_json: Annotated[bool, typer.Option("--json", help="Print summary.json to stdout instead of the table.")] = False,
    polish: Annotated[
        bool, typer.Option("--polish", help="Improve the solver's plan with the local search (ls) afterwards.")
    ] = False,
    plot_convergence: Annotated[
        bool,
        typer.Option(
            "--plot-convergence", help="Also write convergence.png (best objective per generation/iteration)."
        ),
    ] = False,
    formats: Annotated[
        str,
        typer.Option("--format", help="Comma-separated: geojson (always), isoxml (taskdata.zip), kml (routes.kml)."),
    ] = "geojson",
    basemap: BasemapOpt = None,
    no_fallback: NoFallbackOpt = False,
    force: ForceOpt = False,
):
    """Plan the fleet's routes for one objective.

    Writes summary.json, task_graph.json, routes.geojson, plan.csv, plots.geojson, map.png and
    map.html (and taskdata.zip, routes.kml with --format) and prints a table per vehicle.

    \b
    Example:
      farmroute plan samples/dk_farm/fields.geojson samples/dk_farm/fleet.yaml --objective fuel --format geojson,isoxml,kml
    """
    from farmroute.app.common import check_plan_options
    from farmroute.app.plan import PLAN_FORMATS, default_plan_dir, plan_field, write_plan_dir
    from farmroute.outputs.atomic import check_output_dir
    from farmroute.outputs.exports import parse_formats

    check_out(out_dir)
    obj = objective.value
    out_dir = out_dir or default_plan_dir(field, obj)
    check_plan_options(obj, solver, time_limit)
    fmts = tuple(parse_formats(formats, PLAN_FORMATS))
    check_output_dir(out_dir, force, (field, fleet))
    with solver_progress(solver) as progress:
        result = plan_field(
            field,
            fleet,
            obj,
            solver=solver,
            seed=seed,
            time_limit_s=time_limit,
            width_m=width,
            headland_m=headland,
            source_crs=crs,
            polish=polish,
            progress=progress,
            allow_fallback=not no_fallback,
            roads=roads,
            free_travel=not no_free_travel,
        )
    summary = write_plan_dir(
        result, out_dir, force, (field, fleet), plot_convergence=plot_convergence, formats=fmts, basemap=value(basemap)
    )
    if as_json:
        typer.echo(json.dumps(summary, indent=2))
    else:
        vehicle_table(summary)
        area_table(summary.get("plots") or [])
    log.info(
        "wrote %s: %s (%s, %.2f s)",
        out_dir,
        ", ".join(sorted(p.name for p in Path(out_dir).iterdir())),
        result.result.solver,
        result.result.runtime_s,
    )


@app.command()
@handles_input_errors
def export(
    plan_dir: PlanDirArg,
    formats: Annotated[
        str, typer.Option("--format", help="Comma-separated: isoxml (taskdata.zip), kml (routes.kml), html (map.html).")
    ] = "isoxml,kml",
    out_dir: Annotated[Optional[Path], out_option("Write into this new folder instead of PLAN_DIR.")] = None,
    basemap: BasemapOpt = None,
    force: Annotated[
        bool, typer.Option("--force", help="Replace existing export files (or an --out folder of farmroute's files).")
    ] = False,
):
    """Export an existing plan for farm software: ISOXML TaskData, KML, an interactive map.

    ISOXML carries the fields and every working line in working order per vehicle, not the travel
    between fields: routes.geojson and plan.csv stay the authoritative route.

    \b
    Example:
      farmroute export runs/dk_farm-fuel --format isoxml,kml
    """
    from farmroute.app.export import EXPORT_FORMATS, export_plan_dir
    from farmroute.outputs.exports import parse_formats

    fmts = parse_formats(formats, EXPORT_FORMATS)
    if basemap is not None and "html" not in fmts:
        log.warning("--basemap is for map.html; add html to --format")
    folder, written = export_plan_dir(plan_dir, fmts, out=out_dir, force=force, basemap=value(basemap))
    log.info("wrote %s: %s", folder, ", ".join(written))


@app.command()
@handles_input_errors
def simulate(
    plan_dir: PlanDirArg,
    at: Annotated[
        str, typer.Option("--at", help="A moment: 50% (of the makespan), 1h30m, 90m, 5400s or 1:30:00.")
    ] = "50%",
    as_json: Annotated[bool, typer.Option("--json", help="Print the states as JSON.")] = False,
):
    """Where every vehicle is at a moment of a plan (on which line or transfer, how far along).

    \b
    Example:
      farmroute simulate samples/dk_farm/fields-plan-fuel --at 1h30m
    """
    from farmroute.app.simulate import states_at
    from farmroute.plan.timeline import format_duration

    snap = states_at(plan_dir, at)
    if as_json:
        typer.echo(json.dumps({"t_s": snap.t_s, "makespan_s": snap.makespan_s, "vehicles": snap.vehicles}, indent=2))
        return
    t = snap.t_s
    table = Table(title=f"State at {format_duration(t)} h ({t:.0f} s of {snap.makespan_s:.0f} s)")
    for col in ("vehicle", "status", "line", "along (m)", "of (m)", "lon", "lat"):
        table.add_column(col)
    for r in snap.vehicles:
        table.add_row(
            r["vehicle"],
            r["status"],
            r["line"] or "–",
            f"{r['along_m']:.0f}",
            f"{r['segment_length_m']:.0f}",
            f"{r['lonlat'][0]:.6f}",
            f"{r['lonlat'][1]:.6f}",
        )
    out.print(table)


@app.command()
def solvers():
    """List the available solvers."""
    from farmroute.solvers import available

    for name, info in sorted(available().items()):
        tanks = "tanks/days: own" if "resources" in info.capabilities else "tanks/days: stops placed"
        typer.echo(f"{name:12s} {info.description} [{tanks}]")
