"""``farmroute generate``, ``farmroute benchmark`` and ``farmroute roads``."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Annotated, Optional

import typer

from farmroute.cli.main import app, err, log, out
from farmroute.cli.options import (
    Capacity,
    CrsOpt,
    Depot,
    Dynamic,
    FieldArg,
    ForceOpt,
    Headland,
    SchedulerOpt,
    SeedOpt,
    Size,
    Source,
    WorkersOpt,
    handles_input_errors,
    names,
    out_option,
    value,
)
from farmroute.cli.tables import solver_progress


@app.command()
@handles_input_errors
def generate(
    out_dir: Annotated[Path, out_option("Output folder (new, or --force).")],
    count: Annotated[int, typer.Option("--count", min=1, help="Number of scenarios.")] = 25,
    seed: SeedOpt = 0,
    plots: Annotated[str, typer.Option("--plots", help="Plots per farm, a count or a range (1-6).")] = "2-6",
    vehicles: Annotated[str, typer.Option("--vehicles", help="Vehicles per fleet, a count or a range (1-10).")] = "2-6",
    width: Annotated[
        str, typer.Option("--width", help="Working widths to draw from, comma-separated metres.")
    ] = "12,24",
    depot: Annotated[
        Depot, typer.Option("--depot", help="shared | per-vehicle | shared-end (random starts, one end).")
    ] = Depot.SHARED,
    source: Annotated[
        Source, typer.Option("--source", help="synthetic (the papers' farms) or real (cut from real field maps).")
    ] = Source.SYNTHETIC,
    headland: Annotated[
        Headland,
        typer.Option(
            "--headland-rounds",
            help="The fleets' headland setting: skip (the papers' problem, lines only) | last | first | any.",
        ),
    ] = Headland.SKIP,
    capacity: Annotated[
        Capacity,
        typer.Option(
            "--capacity",
            help="Tanks and shifts: none | apply (sprayers, 100-300 L/ha, 1,000-4,000 L) | "
            "collect (combines, 6-10 t/ha, 8-14 t); shifts 4-10 h, stops 5-15 min.",
        ),
    ] = Capacity.NONE,
    workers: WorkersOpt = 2,
    scheduler: SchedulerOpt = None,
    force: ForceOpt = False,
):
    """Generate a scenario set with the papers' distribution (or real-shaped farms).

    Writes scenarios/NNNN/fields.geojson + fleet.yaml (each runs through 'farmroute plan'),
    manifest.json and dataset.npz (every task graph, for training and benchmarks).

    \b
    Example:
      farmroute generate --plots 2-6 --vehicles 2-6 --count 100 --seed 1 --out runs/set-a
      farmroute generate --capacity apply --headland-rounds last --count 20 --out runs/set-tanks
      farmroute generate --count 7500 --scheduler tcp://10.0.0.5:8786 --out runs/set-paper
    """
    from farmroute.app.generate import generate as generate_fn
    from farmroute.app.generate import scenario_spec

    spec = scenario_spec(plots, vehicles, width, depot.value, source.value, headland.value)
    if capacity is not Capacity.NONE:
        spec = dataclasses.replace(spec, capacity=capacity.value)
    result = generate_fn(out_dir, count, seed, spec, workers, force, scheduler)
    lines = result.lines
    log.info(
        "wrote %s: %d scenarios (%d–%d lines) in %.1f s (%.1f scenarios/s)",
        out_dir,
        count,
        min(lines),
        max(lines),
        result.wall_s,
        count / result.wall_s,
    )


@app.command()
@handles_input_errors
def benchmark(
    out_dir: Annotated[Path, out_option("Output folder (new, or --force).")],
    set_: Annotated[
        str, typer.Option("--set", help="'test' (the fixed test set) or a folder made by 'farmroute generate'.")
    ] = "test",
    size: Annotated[
        Size,
        typer.Option(
            "--size", help="quick (25), medium (100), standard (250) or paper (7,500) scenarios of the test set."
        ),
    ] = Size.QUICK,
    solver_names: Annotated[
        Optional[str],
        typer.Option(
            "--solvers", help="Comma-separated solver names (default random,ga,oga,ls; with --dynamic oga,ls,jpds)."
        ),
    ] = None,
    objectives: Annotated[str, typer.Option("--objectives", help="Comma-separated objectives.")] = "distance,time,fuel",
    dynamic: Annotated[
        Optional[Dynamic],
        typer.Option(
            "--dynamic",
            help="field-increase or vehicle-decrease: plan, run to --at, replan (the papers' dynamic arrangement).",
        ),
    ] = None,
    at: Annotated[
        Optional[str],
        typer.Option(
            "--at",
            help="With --dynamic: when to replan, comma-separated % of the planned makespan (default 50%; vehicle-decrease 50%,25%).",
        ),
    ] = None,
    seed: SeedOpt = 0,
    workers: WorkersOpt = 2,
    scheduler: SchedulerOpt = None,
    force: ForceOpt = False,
):
    """Every solver optimises every objective on a scenario set: the papers' Table and more.

    Writes benchmark.md, benchmark.csv, benchmark.json (every scenario's figures, machine,
    versions, seeds, commit) and benchmark.png. With --dynamic, each solver plans, the plan runs
    to --at, plots are added or vehicles withdrawn, and the same solver replans (two-phase totals).

    \b
    Example:
      farmroute benchmark --size quick --solvers random,oga,ls --out runs/bench-quick
      farmroute benchmark --size quick --dynamic vehicle-decrease --out runs/bench-dyn
      farmroute benchmark --size paper --scheduler tcp://10.0.0.5:8786 --out runs/bench-paper
    """
    from farmroute import benchmark as bm
    from farmroute.app import benchmark as app_bench
    from farmroute.outputs.atomic import check_output_dir

    solvers = None if solver_names is None else names(solver_names)[0]
    objs = names(objectives)[0]
    spec = app_bench.make_spec(set_, size.value, solvers, objs, value(dynamic), at, seed, workers, scheduler)
    check_output_dir(out_dir, force, spec.inputs())  # never replace the scenario set being benchmarked
    with solver_progress("benchmark") as update:
        tick = (lambda done, total: update(done, total, float("nan"))) if update else None
        report = app_bench.run(spec, out_dir, progress=tick, status=err.status if err.is_terminal else None)
    app_bench.write(report, out_dir, force, objs, spec.inputs())
    for name, n in bm.fallback_count(report.rows).items():
        log.warning(
            "solver %s fell back on %d of %d runs (marked † in benchmark.md; each reason in benchmark.json)",
            name,
            n,
            sum(1 for r in report.rows if r["solver"] == name),
        )
    out.print(report.md)
    log.info("wrote %s: benchmark.md, benchmark.csv, benchmark.json, benchmark.png (%.0f s)", out_dir, report.wall_s)


@app.command()
@handles_input_errors
def roads(
    field: FieldArg,
    out_file: Annotated[Path, out_option("Output GeoJSON file (new, or --force).")],
    roads_from: Annotated[
        str,
        typer.Option(
            "--from",
            help="'overpass' (the Overpass API; needs internet and the osm extra; answers cached) or an "
            "OpenStreetMap file (.osm XML or .osm.pbf).",
        ),
    ] = "overpass",
    margin_m: Annotated[
        float, typer.Option("--margin-m", help="Take the ways within this many metres of the plots.")
    ] = 1500.0,
    keep_private: Annotated[
        bool, typer.Option("--private", help="Keep ways tagged access=private (your own farm tracks).")
    ] = False,
    crs: CrsOpt = None,
    force: Annotated[bool, typer.Option("--force", help="Replace the output file.")] = False,
):
    """The OpenStreetMap roads a tractor may use around a farm, as farmroute road features.

    Classes track, service, unclassified, residential, tertiary, secondary, primary (and their
    links); no motorways or trunk roads; access tags respected. Each road keeps its class, name
    and maxspeed. Give the file to plan, lines, compare and replan with --roads.

    \b
    Example:
      farmroute roads samples/dk_farm/fields.geojson --from samples/dk_farm/roads.osm --out runs/roads.geojson
      farmroute roads fields.geojson --out roads.geojson   (fetches from Overpass)
    """
    from farmroute.app.roads import write_roads
    from farmroute.cli.tables import road_table
    from farmroute.io.osm import ATTRIBUTION

    found, dropped = write_roads(field, out_file, roads_from, margin_m, keep_private, force, crs)
    road_table(found, dropped)
    log.info("wrote %s: %d road pieces; map data %s, licence ODbL", out_file, len(found), ATTRIBUTION)
