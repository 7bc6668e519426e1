"""The ``farmroute`` command line: parses, calls one library function per command, renders.

Data go to stdout, progress and messages to stderr. Exit codes: 0 ok, 1 failure, 2 bad input,
130 interrupted (Ctrl-C: one line on stderr saying what was kept, no traceback).
"""

from __future__ import annotations

import contextlib
import functools
import logging
import sys
from pathlib import Path
from typing import Annotated, Optional

import typer
from rich.console import Console
from rich.logging import RichHandler
from rich.table import Table
from rich.text import Text
from typer.core import TyperGroup

from farmroute import __version__
from farmroute.errors import FallbackRefused, InputError

INTERRUPTED = "interrupted; nothing written"


class Interrupted(KeyboardInterrupt):
    """Ctrl-C in a command that kept something; the message says what (instead of INTERRUPTED)."""


def _report_interrupt(exc: BaseException | None = None) -> None:
    msg = str(exc) if isinstance(exc, Interrupted) and str(exc) else INTERRUPTED
    if sys.stderr.isatty():
        msg = "\r\033[K" + msg  # over the "^C" (or a progress line) on a terminal
    sys.stderr.write(msg + "\n")
    sys.stderr.flush()


class _Group(TyperGroup):
    """The app's commands, with Ctrl-C (SIGINT, KeyboardInterrupt) anywhere in one of them turned
    into one line on stderr and exit code 130. Every output folder is written atomically, so an
    interrupted command leaves no partial folder (``train`` keeps its last checkpoint: Interrupted)."""

    def make_context(self, *args, **kwargs):  # parsing the options
        try:
            return super().make_context(*args, **kwargs)
        except KeyboardInterrupt as exc:
            _report_interrupt(exc)
            raise typer.Exit(130) from None

    def invoke(self, ctx):  # the command itself
        try:
            return super().invoke(ctx)
        except KeyboardInterrupt as exc:
            _report_interrupt(exc)
            raise typer.Exit(130) from None


app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    rich_markup_mode=None,
    cls=_Group,
    help="Plan multi-vehicle field work from field maps: working lines, entrances, routes.",
)
out = Console(soft_wrap=True)
if not out.is_terminal:  # piped: do not squeeze tables into 80 columns
    out = Console(soft_wrap=True, width=160)
err = Console(stderr=True, soft_wrap=True, highlight=False)
log = logging.getLogger("farmroute")


class _PlainFormatter(logging.Formatter):
    def format(self, record):
        level = "" if record.levelno == logging.INFO else record.levelname.lower() + ": "
        return level + record.getMessage()


def _setup_logging(verbose: bool) -> None:
    """Messages to stderr: Rich on a terminal, one plain line each when piped."""
    for h in list(log.handlers):
        log.removeHandler(h)
    if err.is_terminal:
        handler = RichHandler(console=err, show_time=False, show_path=False, markup=False)
    else:
        handler = logging.StreamHandler()  # resolves sys.stderr at emit time
        handler.setFormatter(_PlainFormatter())
    log.addHandler(handler)
    log.setLevel(logging.DEBUG if verbose else logging.INFO)
    log.propagate = False


def handles_input_errors(fn):
    """Turn InputError into one clear message on stderr and exit code 2 (no traceback); a
    fallback refused with --no-fallback into one line and exit code 1."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except InputError as exc:
            err.print(Text("error: ", style="bold red") + Text(str(exc)))
            raise typer.Exit(2) from None
        except FallbackRefused as exc:
            err.print(Text("error: ", style="bold red") + Text(f"{exc}; nothing written"))
            raise typer.Exit(1) from None

    return wrapper


def _names(text: str) -> tuple[list[str], list[str]]:
    """A comma-separated list (``--solvers``, ``--objectives``): the names in order, each once, and
    those given more than once."""
    given = [n.strip() for n in text.split(",") if n.strip()]
    return list(dict.fromkeys(given)), sorted({n for n in given if given.count(n) > 1})


NoFallbackOpt = Annotated[
    bool,
    typer.Option(
        "--no-fallback",
        help="Fail (exit 1) instead of letting another solver plan when the one asked for cannot "
        "(jpds → oga, auto → ls, ortools → greedy).",
    ),
]


def _fallback_note(fallback) -> str:
    """The fallback for a table title: '' when there was none."""
    if not fallback:
        return ""
    if isinstance(fallback, dict):
        return f" — FALLBACK: {fallback['from']} did not plan ({fallback['reason']}); {fallback['to']} planned"
    return f" — FALLBACK: {fallback}"


def _version(value: bool):
    if value:
        typer.echo(f"farmroute {__version__}")
        raise typer.Exit()


@app.callback()
def main(
    version: Annotated[
        Optional[bool], typer.Option("--version", callback=_version, is_eager=True, help="Print the version and exit.")
    ] = None,
    verbose: Annotated[bool, typer.Option("--verbose", "-v", help="More messages on stderr.")] = False,
):
    _setup_logging(verbose)


# Options shared by several commands (one definition each).
ForceOpt = Annotated[
    bool, typer.Option("--force", help="Replace the output folder if it holds only farmroute's files.")
]
SeedOpt = Annotated[int, typer.Option("--seed", min=0, help="Random seed ≥ 0 (same seed, same result).")]
WidthOpt = Annotated[Optional[float], typer.Option("--width", help="Working width in m (overrides the fleet file).")]
HeadlandOpt = Annotated[
    Optional[float], typer.Option("--headland", help="Headland width in m (overrides the fleet file).")
]
CrsOpt = Annotated[
    Optional[str],
    typer.Option("--crs", help="CRS of the field file's coordinates when it declares none, e.g. EPSG:25832."),
]


FieldArg = Annotated[
    Path,
    typer.Argument(
        metavar="FIELD",
        show_default=False,
        help="Field file: GeoJSON, KML/KMZ, zipped shapefile, GeoPackage or ISOXML (TASKDATA.XML or its zip).",
    ),
]
FleetArg = Annotated[
    Path, typer.Argument(metavar="FLEET", show_default=False, help="Fleet file (YAML): operation, depot, vehicles.")
]


@app.command()
@handles_input_errors
def lines(
    field: FieldArg,
    fleet: FleetArg,
    out_dir: Annotated[Path, typer.Option("--out", help="Output folder (created; see --force).")],
    width: WidthOpt = None,
    headland: HeadlandOpt = None,
    crs: CrsOpt = None,
    force: ForceOpt = False,
    as_json: Annotated[
        bool, typer.Option("--json", help="Print the per-plot rows as JSON instead of the table.")
    ] = False,
):
    """Working lines, entrances, network and task graph of a field.

    Writes lines.geojson, task_graph.json and lines.png into --out and prints a table per plot.

    \b
    Example:
      farmroute lines samples/dk_farm/fields.geojson samples/dk_farm/fleet.yaml --out runs/lines
    """
    from farmroute.outputs.atomic import atomic_output_dir, check_output_dir, write_json
    from farmroute.outputs.lines_geojson import lines_feature_collection, plot_summary_rows
    from farmroute.plotting.field_map import save_field_map
    from farmroute.problem.build import build_problem

    check_output_dir(out_dir, force, (field, fleet))
    with err.status("building the field model…"):
        problem = build_problem(field, fleet, width_m=width, headland_m=headland, source_crs=crs)
    model, graph = problem.model, problem.graph
    log.debug("timings: %s", {k: round(v, 3) for k, v in model.timings_s.items()})
    with atomic_output_dir(out_dir, force, (field, fleet)) as tmp:
        write_json(tmp / "lines.geojson", lines_feature_collection(model, graph))
        write_json(tmp / "task_graph.json", graph.to_json_dict(), compact=True)
        save_field_map(model, tmp / "lines.png")
    rows = plot_summary_rows(model)
    if as_json:
        import json

        typer.echo(
            json.dumps(
                {
                    "working_width_m": model.working_width_m,
                    "network": model.network.mode,
                    "lines": graph.n_lines,
                    "plots": rows,
                },
                indent=2,
            )
        )
    else:
        _print_plot_table(rows, model)
    mode = "roads" if model.network.mode == "roads" else "free travel around the fields (no roads given)"
    log.info(
        "wrote %s: lines.geojson, task_graph.json, lines.png (%d lines; network: %s)", out_dir, graph.n_lines, mode
    )


def _print_plot_table(rows: list[dict], model) -> None:
    t = Table(title=f"Working lines (w = {model.working_width_m:g} m)")
    cols = ("plot", "area ha", "headland m", "worked ha", "direction °", "lines", "length m", "dropped m", "note")
    for col in cols:
        t.add_column(col, justify="left" if col in ("plot", "note") else "right")
    tot = dict(area=0.0, worked=0.0, lines=0, length=0.0, dropped=0.0)
    for r in rows:
        t.add_row(
            Text(r["plot"]),
            f"{r['area_ha']:.2f}",
            f"{r['headland_m']:g}",
            f"{r['worked_ha']:.2f}",
            "–" if r["heading_deg"] is None else f"{r['heading_deg']:.1f}",
            str(r["lines"]),
            f"{r['length_m']:.0f}",
            f"{r['dropped_m']:.0f}",
            "skipped" if r["skipped"] else "",
        )
        tot["area"] += r["area_ha"]
        tot["worked"] += r["worked_ha"]
        tot["lines"] += r["lines"]
        tot["length"] += r["length_m"]
        tot["dropped"] += r["dropped_m"]
    t.add_section()
    t.add_row(
        "total",
        f"{tot['area']:.2f}",
        "",
        f"{tot['worked']:.2f}",
        "",
        str(tot["lines"]),
        f"{tot['length']:.0f}",
        f"{tot['dropped']:.0f}",
        "",
    )
    out.print(t)


@app.command()
@handles_input_errors
def plan(
    field: FieldArg,
    fleet: FleetArg,
    objective: Annotated[
        str,
        typer.Option("--objective", "-o", help="distance (transfer m), time (makespan s) or fuel (L); default time."),
    ] = "time",
    solver: Annotated[
        str,
        typer.Option(
            "--solver",
            "-s",
            help="Solver name (see 'farmroute solvers'); auto = JPDS-NN + local search when a checkpoint is present, else ls.",
        ),
    ] = "auto",
    out_dir: Annotated[
        Optional[Path],
        typer.Option("--out", help="Output folder; default: FIELD's folder, named after it and the objective."),
    ] = None,
    seed: SeedOpt = 0,
    time_limit: Annotated[
        Optional[float],
        typer.Option("--time-limit", help="Solver time limit in seconds (default 2 for auto, 10 for the others)."),
    ] = None,
    width: WidthOpt = None,
    headland: HeadlandOpt = None,
    crs: CrsOpt = None,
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
    basemap: Annotated[
        Optional[str],
        typer.Option(
            "--basemap", help="Tiles under map.html, fetched when it is viewed: osm or satellite. Default none."
        ),
    ] = None,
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
    import json

    from farmroute.outputs.atomic import check_output_dir
    from farmroute.outputs.exports import parse_formats
    from farmroute.pipeline import PLAN_FORMATS, check_plan_options, default_plan_dir, plan_field, write_plan_dir

    out_dir = out_dir or default_plan_dir(field, objective)
    check_plan_options(objective, solver, time_limit)
    fmts = tuple(parse_formats(formats, PLAN_FORMATS))
    _check_basemap(basemap)
    check_output_dir(out_dir, force, (field, fleet))
    with _solver_progress(solver) as progress:
        result = plan_field(
            field,
            fleet,
            objective,
            solver=solver,
            seed=seed,
            time_limit_s=time_limit,
            width_m=width,
            headland_m=headland,
            source_crs=crs,
            polish=polish,
            progress=progress,
            allow_fallback=not no_fallback,
        )
    summary = write_plan_dir(
        result, out_dir, force, (field, fleet), plot_convergence=plot_convergence, formats=fmts, basemap=basemap
    )
    if as_json:
        typer.echo(json.dumps(summary, indent=2))
    else:
        _print_vehicle_table(summary)
    log.info(
        "wrote %s: %s (%s, %.2f s)",
        out_dir,
        ", ".join(sorted(p.name for p in Path(out_dir).iterdir())),
        result.plan.solver,
        result.plan.runtime_s,
    )


def _check_basemap(basemap: str | None) -> None:
    from farmroute.plotting.web_map import BASEMAPS

    if basemap is not None and basemap not in BASEMAPS:
        raise InputError(
            f"unknown basemap {basemap!r}",
            item="--basemap",
            fix=f"choose {' or '.join(BASEMAPS)}, or leave it out for a map that fetches nothing",
        )


@app.command()
@handles_input_errors
def export(
    plan_dir: Annotated[Path, typer.Argument(help="A plan folder written by 'farmroute plan'.")],
    formats: Annotated[
        str, typer.Option("--format", help="Comma-separated: isoxml (taskdata.zip), kml (routes.kml), html (map.html).")
    ] = "isoxml,kml",
    out_dir: Annotated[
        Optional[Path], typer.Option("--out", help="Write into this new folder instead of PLAN_DIR.")
    ] = None,
    basemap: Annotated[
        Optional[str], typer.Option("--basemap", help="Tiles under map.html (html only): osm or satellite.")
    ] = None,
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
    from farmroute.outputs.exports import parse_formats
    from farmroute.pipeline import EXPORT_FORMATS, export_plan_dir

    fmts = parse_formats(formats, EXPORT_FORMATS)
    _check_basemap(basemap)
    if basemap is not None and "html" not in fmts:
        log.warning("--basemap is for map.html; add html to --format")
    folder, written = export_plan_dir(plan_dir, fmts, out=out_dir, force=force, basemap=basemap)
    log.info("wrote %s: %s", folder, ", ".join(written))


class _solver_progress:
    """A Rich progress bar on stderr (interactive terminals only) fed by the solver's callback."""

    def __init__(self, solver: str):
        self.solver = solver
        self.bar = None

    def __enter__(self):
        if not err.is_terminal:
            return None
        from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

        self.bar = Progress(
            TextColumn("{task.description}"),
            BarColumn(),
            TextColumn("{task.fields[best]}"),
            TimeElapsedColumn(),
            TextColumn("ETA"),
            TimeRemainingColumn(),
            console=err,
            transient=True,
        )
        self.bar.start()
        self.task = self.bar.add_task(f"{self.solver}", total=None, best="")
        return self.update

    def update(self, step: int, total: int, best: float) -> None:
        self.bar.update(
            self.task, completed=step, total=total or None, best="" if best != best else f"best {best:,.1f}"
        )

    def __exit__(self, *exc):
        if self.bar is not None:
            self.bar.stop()
        return False


def _print_vehicle_table(summary: dict) -> None:
    from farmroute.plan.timeline import format_duration

    t = Table(
        title=f"Plan — objective {summary['objective']}, solver {summary['solver']}"
        + _fallback_note(summary.get("fallback"))
    )
    for col in ("vehicle", "lines", "work (km)", "transfer (km)", "time (h:mm)", "fuel (L)"):
        t.add_column(col, justify="left" if col == "vehicle" else "right")
    for v in summary["vehicles"]:
        t.add_row(
            v["name"],
            str(v["lines"]),
            f"{v['work_distance_m'] / 1000:.2f}",
            f"{v['transfer_distance_m'] / 1000:.2f}",
            format_duration(v["time_s"]),
            f"{v['fuel_l']:.1f}",
        )
    tot = summary["totals"]
    t.add_section()
    t.add_row(
        "total",
        str(sum(v["lines"] for v in summary["vehicles"])),
        f"{tot['work_distance_m'] / 1000:.2f}",
        f"{tot['transfer_distance_m'] / 1000:.2f}",
        format_duration(tot["makespan_s"]) + " (makespan)",
        f"{tot['fuel_l']:.1f}",
    )
    out.print(t)


@app.command()
@handles_input_errors
def simulate(
    plan_dir: Annotated[Path, typer.Argument(help="A plan folder written by 'farmroute plan'.")],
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
    import json

    from farmroute.outputs.plan_files import load_plan_dir
    from farmroute.plan.timeline import format_duration, parse_time

    pdir = load_plan_dir(plan_dir)
    tl = pdir.timeline
    try:
        t = parse_time(at, tl.makespan_s)
    except ValueError:
        raise InputError(
            f"cannot read the moment {at!r}", item="--at", fix="give e.g. 50%, 1h30m, 90m, 5400s or 1:30:00"
        ) from None
    if t < 0:
        raise InputError(
            f"{at} is before the start of the plan",
            item="--at",
            fix="give a moment from 0 on, e.g. 50% or 1h30m (after the makespan every vehicle is finished)",
        )
    from pyproj import Transformer

    tr = Transformer.from_crs(pdir.graph.crs, 4326, always_xy=True)
    states = tl.state_at(t)
    rows = []
    for s in states:
        lon, lat = tr.transform(s.xy[0], s.xy[1])
        rows.append(
            {
                "vehicle": s.vehicle,
                "status": s.status,
                "line": s.line,
                "seq": s.seq,
                "along_m": round(s.along_m, 2),
                "segment_length_m": round(s.segment_length_m, 2),
                "lonlat": [round(lon, 7), round(lat, 7)],
            }
        )
    if as_json:
        typer.echo(json.dumps({"t_s": t, "makespan_s": tl.makespan_s, "vehicles": rows}, indent=2))
        return
    table = Table(title=f"State at {format_duration(t)} h ({t:.0f} s of {tl.makespan_s:.0f} s)")
    for col in ("vehicle", "status", "line", "along (m)", "of (m)", "lon", "lat"):
        table.add_column(col)
    for r in rows:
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
@handles_input_errors
def replan(
    plan_dir: Annotated[Path, typer.Argument(help="A plan folder written by 'farmroute plan'.")],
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
        Optional[str], typer.Option("--objective", "-o", help="distance, time or fuel (default: the plan's).")
    ] = None,
    out_dir: Annotated[
        Optional[Path], typer.Option("--out", help="Output folder; default: PLAN_DIR-replan beside it.")
    ] = None,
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
    import json

    from farmroute.outputs.atomic import check_output_dir
    from farmroute.pipeline import default_replan_dir, write_replan_dir
    from farmroute.pipeline import replan as replan_fn

    out_dir = out_dir or default_replan_dir(plan_dir)
    check_output_dir(out_dir, force, (plan_dir / "summary.json", field, fleet, add_plots))
    with _solver_progress(solver or "phase 2") as progress:
        result = replan_fn(
            plan_dir,
            at,
            tuple(remove_vehicle or ()),
            add_plots,
            solver=solver,
            objective=objective,
            seed=seed,
            time_limit_s=time_limit,
            field=field,
            fleet=fleet,
            progress=progress,
            allow_fallback=not no_fallback,
        )
    report = write_replan_dir(result, out_dir, force)
    if as_json:
        typer.echo(json.dumps(report, indent=2))
    else:
        _print_replan_table(report)
    log.info("wrote %s: %s", out_dir, ", ".join(sorted(p.name for p in Path(out_dir).iterdir())))


def _print_replan_table(report: dict) -> None:
    from farmroute.plan.timeline import format_duration

    t = report["t_s"]
    ph2 = report["phase2"]
    table = Table(
        title=f"Replanned at {format_duration(t)} h ({t:.0f} s) — phase 2: {ph2['solver']}, "
        f"objective {ph2['objective']}" + _fallback_note(ph2.get("fallback"))
    )
    for col in (
        "vehicle",
        "at T",
        "new lines",
        "transfer (km) before / after T",
        "fuel (L) before / after T",
        "back at (h:mm)",
    ):
        table.add_column(col, justify="left" if col in ("vehicle", "at T") else "right")
    for v in report["vehicles"]:
        st = v["state_at_t"]
        where = st["status"] + (f" {st['line']}" if st["line"] else "")
        p1, p2, tot = v["phase1"], v["phase2"], v["total"]
        table.add_row(
            v["name"] + (" (withdrawn)" if v["removed"] else ""),
            where,
            str(p2["new_lines"]),
            f"{p1['transfer_distance_m'] / 1000:.2f} / {p2['transfer_distance_m'] / 1000:.2f}",
            f"{p1['fuel_l']:.1f} / {p2['fuel_l']:.1f}",
            format_duration(tot["completion_s"]),
        )
    out.print(table)
    t2 = Table(title="Figures (phase 1 = up to T, phase 2 = from T, total = both)")
    for col in ("", "transfer (km)", "work (km)", "time (h:mm)", "fuel (L)"):
        t2.add_column(col, justify="left" if not col else "right")
    rows = [
        ("phase 1", report["phase1"], "time_s"),
        ("phase 2", report["phase2"], "makespan_s"),
        ("total", report["total"], "makespan_s"),
    ]
    if "planned" in report:
        rows.append(("as planned", report["planned"], "makespan_s"))
    for name, d, tk in rows:
        t2.add_row(
            name,
            f"{d['transfer_distance_m'] / 1000:.2f}",
            f"{d['work_distance_m'] / 1000:.2f}",
            format_duration(d[tk]),
            f"{d['fuel_l']:.1f}",
        )
    out.print(t2)


@app.command()
@handles_input_errors
def compare(
    field: FieldArg,
    fleet: FleetArg,
    objective: Annotated[str, typer.Option("--objective", "-o", help="distance, time or fuel; default time.")] = "time",
    solver_names: Annotated[
        str, typer.Option("--solvers", help="Comma-separated solver names.")
    ] = "random,greedy,ga,oga,ls",
    time_limit: Annotated[
        Optional[float], typer.Option("--time-limit", help="Time limit per solver in seconds.")
    ] = None,
    seed: SeedOpt = 0,
    out_dir: Annotated[
        Optional[Path],
        typer.Option("--out", help="Output folder; default: FIELD's folder, <field>-compare-<objective>."),
    ] = None,
    width: WidthOpt = None,
    headland: HeadlandOpt = None,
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
      farmroute compare samples/dk_farm/fields.geojson samples/dk_farm/fleet.yaml -o fuel --solvers random,oga,ls
    """
    import json

    from farmroute.outputs.atomic import check_output_dir
    from farmroute.pipeline import check_plan_options, compare_solvers, default_compare_dir, write_compare_dir
    from farmroute.problem.build import build_problem
    from farmroute.solvers import available

    names, twice = _names(solver_names)
    if twice:
        log.warning("solvers named twice are run once: %s", ", ".join(twice))
    known = available()
    unknown = [n for n in names if n not in known]
    for n in unknown:
        log.warning("unknown solver %r skipped (choose from %s)", n, ", ".join(sorted(known)))
    names = [n for n in names if n in known]
    if not names:
        raise InputError("no known solver given", item="--solvers", fix=f"choose from {', '.join(sorted(known))}")
    check_plan_options(objective, names[0], time_limit)
    out_dir = out_dir or default_compare_dir(field, objective)
    check_output_dir(out_dir, force, (field, fleet))
    problem = build_problem(field, fleet, width_m=width, headland_m=headland)
    with err.status("comparing solvers…") if err.is_terminal else contextlib.nullcontext():
        rows = compare_solvers(
            problem,
            objective,
            names,
            seed=seed,
            time_limit_s=time_limit,
            progress=lambda name: log.debug("%s done", name),
            allow_fallback=not no_fallback,
        )
    for r in rows:
        if r.error:
            log.warning("solver %s failed: %s", r.solver, r.error)
    if all(r.plan is None for r in rows):
        err.print(Text("error: ", style="bold red") + Text("no solver produced a plan; nothing written"))
        raise typer.Exit(1)
    doc = write_compare_dir(problem, objective, rows, out_dir, force, (field, fleet))
    if as_json:
        typer.echo(json.dumps(doc, indent=2))
    else:
        _print_compare_table(rows, objective)
    log.info("wrote %s: %s", out_dir, ", ".join(sorted(p.name for p in Path(out_dir).iterdir())))


def _print_compare_table(rows, objective: str) -> None:
    ok = [r for r in rows if r.evaluation is not None]
    cols = {
        "distance (m)": [r.evaluation.distance_m for r in ok],
        "time (s)": [r.evaluation.makespan_s for r in ok],
        "fuel (L)": [r.evaluation.total_fuel_l for r in ok],
        "runtime (s)": [r.runtime_s for r in ok],
    }
    best = {c: min(v) for c, v in cols.items() if v}
    t = Table(title=f"Solvers compared — objective {objective} (best in bold)")
    t.add_column("solver")
    for c in cols:
        t.add_column(c, justify="right")
    fmt = {"distance (m)": "{:,.0f}", "time (s)": "{:,.0f}", "fuel (L)": "{:.2f}", "runtime (s)": "{:.2f}"}
    for i, r in enumerate(ok):
        cells = []
        for c, vals in cols.items():
            text = fmt[c].format(vals[i])
            cells.append(Text(text, style="bold") if abs(vals[i] - best[c]) <= 1e-9 * max(1.0, abs(best[c])) else text)
        fb = r.plan.fallback
        label = Text(f"{r.solver} → {fb['to']} (fallback)", style="yellow") if isinstance(fb, dict) else r.solver
        t.add_row(label, *cells)
    for r in rows:
        if r.evaluation is None:
            t.add_row(r.solver, Text(f"failed: {r.error}", style="red"), "", "", "")
    out.print(t)


@app.command()
@handles_input_errors
def generate(
    out_dir: Annotated[Path, typer.Option("--out", help="Output folder (new, or --force).")],
    count: Annotated[int, typer.Option("--count", min=1, help="Number of scenarios.")] = 25,
    seed: SeedOpt = 0,
    plots: Annotated[str, typer.Option("--plots", help="Plots per farm, a count or a range (1-6).")] = "2-6",
    vehicles: Annotated[str, typer.Option("--vehicles", help="Vehicles per fleet, a count or a range (1-10).")] = "2-6",
    width: Annotated[
        str, typer.Option("--width", help="Working widths to draw from, comma-separated metres.")
    ] = "12,24",
    depot: Annotated[
        str, typer.Option("--depot", help="shared | per-vehicle | shared-end (random starts, one end).")
    ] = "shared",
    source: Annotated[
        str, typer.Option("--source", help="synthetic (the papers' farms) or real (cut from real field maps).")
    ] = "synthetic",
    workers: Annotated[int, typer.Option("--workers", min=1, help="Worker processes.")] = 2,
    force: ForceOpt = False,
):
    """Generate a scenario set with the papers' distribution (or real-shaped farms).

    Writes scenarios/NNNN/fields.geojson + fleet.yaml (each runs through 'farmroute plan'),
    manifest.json and dataset.npz (every task graph, for training and benchmarks).

    \b
    Example:
      farmroute generate --plots 2-6 --vehicles 2-6 --count 100 --seed 1 --out runs/set-a
    """
    import time as _time

    from farmroute.scenarios.dataset import generate_set
    from farmroute.scenarios.generator import DEPOT_MODES, ScenarioSpec, parse_range

    if depot not in DEPOT_MODES:
        raise InputError(
            f"unknown depot setting {depot!r}", item="--depot", fix=f"choose one of {', '.join(DEPOT_MODES)}"
        )
    if source not in ("synthetic", "real"):
        raise InputError(f"unknown source {source!r}", item="--source", fix="choose synthetic or real")
    try:
        widths = tuple(float(x) for x in width.split(","))
    except ValueError:
        raise InputError(f"cannot read {width!r}", item="--width", fix="give metres, e.g. 12,24") from None
    if not widths or any(not (0 < w < 100) for w in widths):
        raise InputError(f"{width} is not a list of working widths", item="--width", fix="give metres, e.g. 12,24")
    spec = ScenarioSpec(
        parse_range(plots, "--plots", 1, 6), parse_range(vehicles, "--vehicles", 1, 10), widths, depot, source
    )
    from farmroute.outputs.atomic import atomic_output_dir

    t0 = _time.perf_counter()
    with atomic_output_dir(out_dir, force) as tmp:  # checks --out first; the old folder survives a failure
        manifest = generate_set(tmp, count, seed, spec, workers=workers)
    dt = _time.perf_counter() - t0
    lines = [s["lines"] for s in manifest["scenarios"]]
    log.info(
        "wrote %s: %d scenarios (%d–%d lines) in %.1f s (%.1f scenarios/s)",
        out_dir,
        count,
        min(lines),
        max(lines),
        dt,
        count / dt,
    )


@app.command()
@handles_input_errors
def benchmark(
    out_dir: Annotated[Path, typer.Option("--out", help="Output folder (new, or --force).")],
    set_: Annotated[
        str, typer.Option("--set", help="'test' (the fixed test set) or a folder made by 'farmroute generate'.")
    ] = "test",
    size: Annotated[
        str,
        typer.Option(
            "--size", help="quick (25), medium (100), standard (250) or paper (7,500) scenarios of the test set."
        ),
    ] = "quick",
    solver_names: Annotated[
        Optional[str],
        typer.Option(
            "--solvers", help="Comma-separated solver names (default random,ga,oga,ls; with --dynamic oga,ls,jpds)."
        ),
    ] = None,
    objectives: Annotated[str, typer.Option("--objectives", help="Comma-separated objectives.")] = "distance,time,fuel",
    dynamic: Annotated[
        Optional[str],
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
    workers: Annotated[int, typer.Option("--workers", min=1, help="Worker processes.")] = 2,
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
    """
    from farmroute import benchmark as bm
    from farmroute import benchmark_dynamic as bd
    from farmroute.plan.plan import OBJECTIVES
    from farmroute.solvers import available, supports_fixed_first
    from farmroute.solvers.base import FIXED_FIRST, able

    if dynamic is not None and dynamic not in bd.MODES:
        raise InputError(
            f"unknown dynamic scenario {dynamic!r}", item="--dynamic", fix=f"choose {' or '.join(bd.MODES)}"
        )
    if at is not None and dynamic is None:
        raise InputError(
            "--at is for the dynamic benchmark", item="--at", fix="add --dynamic field-increase|vehicle-decrease"
        )
    if solver_names is None:
        names = list(bd.DEFAULT_SOLVERS) if dynamic else list(bm.DEFAULT_SOLVERS)
    else:
        names, _ = _names(solver_names)
    unknown = [n for n in names if n not in available()]
    if unknown or not names:
        raise InputError(
            f"unknown solver(s) {', '.join(unknown) or '(none)'}",
            item="--solvers",
            fix=f"choose from {', '.join(sorted(available()))}",
        )
    if dynamic:
        unable = [n for n in names if not supports_fixed_first(n)]
        if unable:
            raise InputError(
                f"solver(s) {', '.join(unable)} cannot replan (keep a vehicle's first task fixed)",
                item="--solvers",
                fix=f"choose from {', '.join(able(FIXED_FIRST))}",
            )
        fractions = bd.DEFAULT_AT[dynamic] if at is None else _fractions(at)
    objs, _ = _names(objectives)
    if not objs or any(o not in OBJECTIVES for o in objs):
        raise InputError(f"{objectives!r}", item="--objectives", fix=f"choose from {', '.join(OBJECTIVES)}")
    if size not in bm.SIZES:
        raise InputError(f"unknown size {size!r}", item="--size", fix=f"choose {', '.join(bm.SIZES)}")
    from farmroute.app import benchmark as app_bench
    from farmroute.outputs.atomic import check_output_dir

    spec = app_bench.BenchmarkSpec(
        set_, size, tuple(names), tuple(objs), dynamic, tuple(fractions) if dynamic else (), seed, workers
    )
    check_output_dir(out_dir, force, spec.inputs())  # never replace the scenario set being benchmarked
    with _solver_progress("benchmark") as update:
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


def _fractions(text: str) -> tuple[float, ...]:
    fracs = []
    for part in (p.strip() for p in text.split(",") if p.strip()):
        try:
            value = float(part.rstrip("%")) / 100.0
        except ValueError:
            value = float("nan")
        if not part.endswith("%") or not 0.0 < value < 1.0:
            raise InputError(
                f"{part!r} is not a share of the makespan between 0% and 100%",
                item="--at",
                fix="give percentages, e.g. 50% or 50%,25%",
            )
        fracs.append(value)
    if not fracs:
        raise InputError("no moment given", item="--at", fix="give percentages, e.g. 50% or 50%,25%")
    return tuple(dict.fromkeys(fracs))


def _trainer_for(objective, data, val, out_dir, seed, config, steps, hours, resume, init):
    """``train``'s Trainer (the config file read, an existing run refused); the validation's
    baseline is the greedy heuristic."""
    import yaml

    from farmroute.nn.checkpoint import CheckpointError
    from farmroute.nn.train import trainer_from
    from farmroute.solvers.greedy import greedy_routes

    cfg_doc = None
    if config is not None:
        try:
            cfg_doc = yaml.safe_load(config.read_text(encoding="utf-8")) or {}
        except (OSError, yaml.YAMLError) as exc:
            raise InputError(
                f"cannot read the training config: {exc}", path=str(config), fix="give a YAML/JSON file"
            ) from None
    if resume is None and (out_dir / "checkpoint.pt").exists():
        raise InputError(
            "already holds a training run",
            path=str(out_dir),
            fix=f"continue it with --resume {out_dir / 'checkpoint.pt'}, or choose another --out",
        )
    try:
        tr = trainer_from(
            objective,
            data,
            val or [],
            out_dir,
            seed=seed,
            config=cfg_doc,
            steps=steps,
            hours=hours,
            resume=resume,
            init=init,
            baseline=greedy_routes,
        )
    except CheckpointError as exc:
        raise InputError(
            str(exc), path=str(resume or init), fix="give a checkpoint.pt written by 'farmroute train'"
        ) from None
    except ValueError as exc:
        raise InputError(str(exc), item="--config/--resume", fix="check the file") from None
    return tr


@app.command()
@handles_input_errors
def train(
    objective: Annotated[
        str,
        typer.Option(
            "--objective", "-o", help="distance, time, fuel, or all (one network conditioned on the objective)."
        ),
    ],
    data: Annotated[list[Path], typer.Option("--data", help="A scenario set from 'farmroute generate' (repeatable).")],
    val: Annotated[Optional[list[Path]], typer.Option("--val", help="Validation scenario set(s) (repeatable).")] = None,
    hours: Annotated[Optional[float], typer.Option("--hours", help="Training budget in hours of wall time.")] = None,
    steps: Annotated[Optional[int], typer.Option("--steps", min=1, help="Training budget in PPO steps.")] = None,
    resume: Annotated[Optional[Path], typer.Option("--resume", help="Continue from a training checkpoint.pt.")] = None,
    init: Annotated[
        Optional[Path],
        typer.Option(
            "--init", help="Fine-tune: start PPO from this model's weights (e.g. models/jpds.pt for one objective)."
        ),
    ] = None,
    out_dir: Annotated[
        Path, typer.Option("--out", help="Training folder (checkpoint.pt, model.pt, train_log.csv).")
    ] = Path("runs/train"),
    seed: Annotated[int, typer.Option("--seed", min=0, help="Random seed.")] = 0,
    config: Annotated[
        Optional[Path], typer.Option("--config", help="YAML/JSON with 'train' and 'model' sections.")
    ] = None,
):
    """Train JPDS-NN: node-clustering pre-training, then PPO (resumable, checkpoints every few minutes).

    Ctrl-C stops it and keeps the last checkpoint (continue with --resume).

    \b
    Example:
      farmroute generate --plots 1-6 --vehicles 1-6 --count 2000 --seed 9001 --out runs/train-data/a
      farmroute generate --plots 1-6 --vehicles 1-6 --count 64 --seed 9101 --out runs/train-data/val
      farmroute train -o distance --data runs/train-data/a --val runs/train-data/val --hours 2 --out runs/train-distance
      farmroute train -o distance --data runs/train-data/a --val runs/train-data/val --resume runs/train-distance/checkpoint.pt --out runs/train-distance
      farmroute train -o distance --data runs/train-data/a --val runs/train-data/val --init models/jpds.pt --hours 1 --out runs/ft-distance
    """
    import time as _time

    from farmroute.nn.train import eta_s
    from farmroute.plan.plan import OBJECTIVES

    if objective not in (*OBJECTIVES, "all"):
        raise InputError(
            f"unknown objective {objective!r}", item="--objective", fix=f"choose one of {', '.join(OBJECTIVES)} or all"
        )
    if hours is not None and steps is not None:
        raise InputError("both --hours and --steps given", item="--hours/--steps", fix="give one budget")
    if hours is not None and not (hours > 0):
        raise InputError(f"--hours {hours:g} is not positive", item="--hours", fix="give a positive number of hours")
    if resume is not None and init is not None:
        raise InputError(
            "both --resume and --init given",
            item="--resume/--init",
            fix="--resume continues a run, --init starts a new one from a model: give one",
        )
    if init is not None and not init.is_file():
        raise InputError("no such model file", path=str(init), fix="give a model.pt or checkpoint.pt")
    if hours is None and steps is None and resume is None:
        raise InputError("no training budget", item="--hours/--steps", fix="give --hours H or --steps N")
    for p in [*data, *(val or [])]:
        if not (p / "dataset.npz").is_file() and not (p.is_file() and p.suffix == ".npz"):
            raise InputError(
                "not a scenario set (no dataset.npz)", path=str(p), fix="create one with 'farmroute generate --out DIR'"
            )
    tr = _trainer_for(objective, data, val, out_dir, seed, config, steps, hours, resume, init)
    t_start, s_start = _time.perf_counter(), tr.state.step + tr.state.pretrain_step
    last = [0.0]

    def progress(trainer, phase, stats):
        now = _time.perf_counter()
        if now - last[0] < (0.5 if err.is_terminal else 60):
            return
        last[0] = now
        done = trainer.state.step + trainer.state.pretrain_step - s_start
        rate = done / max(now - t_start, 1e-9)
        v = trainer.state.last_val.get("val_vs_greedy")
        msg = (
            f"{phase} step {trainer.state.step} (pre {trainer.state.pretrain_step}) | "
            f"{trainer.cfg.instances_per_batch * rate:.1f} inst/s | loss {stats.get('loss', float('nan')):.4g} | "
            f"validation / greedy heuristic {'-' if v is None else f'{v:.3f}'} | ETA {eta_s(trainer, rate) / 60:.0f} min"
        )
        if err.is_terminal:
            err.print(msg, end="\r")
        else:
            log.info(msg)

    try:
        state = tr.run(progress)
    except KeyboardInterrupt:  # checkpoints are written atomically: the last complete one survives
        ckpt = out_dir / "checkpoint.pt"
        if ckpt.is_file():
            raise Interrupted(
                f"interrupted; the last checkpoint is kept in {ckpt} (continue with --resume {ckpt})"
            ) from None
        kept = [n for n in ("config.json", "train_log.csv") if (out_dir / n).is_file()]
        raise Interrupted(
            f"interrupted before the first checkpoint; {out_dir} holds only {' and '.join(kept)}"
            if kept
            else INTERRUPTED
        ) from None
    out.print(
        f"trained {state.step} PPO steps ({state.instances} instances, {state.pretrain_step} pre-training steps) "
        f"in {state.wall_s / 60:.1f} min; validation {tr.state.last_val}"
    )
    log.info("wrote %s: checkpoint.pt, model.pt, train_log.csv, config.json", out_dir)


@app.command("train-report")
@handles_input_errors
def train_report(
    run_dir: Annotated[Path, typer.Argument(help="A folder written by 'farmroute train'.")],
):
    """Plot the training and validation curves of a training run (training.png in the folder).

    \b
    Example:
      farmroute train-report runs/train-distance
    """
    from farmroute.nn.report import plot_report

    log_path = run_dir / "train_log.csv"
    if not log_path.is_file():
        raise InputError(
            f"{run_dir}: no train_log.csv", path=str(run_dir), fix="give a folder written by 'farmroute train'"
        )
    plot_report(log_path, run_dir / "training.png")
    out.print(f"wrote {run_dir / 'training.png'}")


@app.command()
def solvers():
    """List the available solvers."""
    from farmroute.solvers import available

    for name, info in sorted(available().items()):
        typer.echo(f"{name:12s} {info.description}")


def run() -> None:
    """``app()`` for the console script (``farmroute.__main__.main``) and ``python -m farmroute.cli``:
    a Ctrl-C while typer builds the commands is also reported as one line, exit code 130 (in a
    command or while parsing, ``_Group`` does it, under CliRunner too)."""
    try:
        app()
    except KeyboardInterrupt as exc:
        _report_interrupt(exc)
        sys.exit(130)


if __name__ == "__main__":  # pragma: no cover
    run()
