"""The ``farmroute`` command line: parses, calls one library function per command, renders.

Data go to stdout, progress and messages to stderr. Exit codes: 0 ok, 1 failure, 2 bad input.
"""

from __future__ import annotations

import functools
import logging
from pathlib import Path
from typing import Annotated, Optional

import typer
from rich.console import Console
from rich.logging import RichHandler
from rich.table import Table

from farmroute import __version__
from farmroute.errors import InputError

app = typer.Typer(add_completion=False, no_args_is_help=True,
                  help="Plan multi-vehicle field work: working lines, entrances and routes from field maps.")
out = Console()
err = Console(stderr=True)
log = logging.getLogger("farmroute")


def _setup_logging(verbose: bool) -> None:
    if not log.handlers:
        handler = RichHandler(console=err, show_time=False, show_path=False, markup=False)
        log.addHandler(handler)
    log.setLevel(logging.DEBUG if verbose else logging.INFO)
    log.propagate = False


def handles_input_errors(fn):
    """Turn InputError into one clear message on stderr and exit code 2 (no traceback)."""
    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except InputError as exc:
            err.print(f"[bold red]error:[/] {exc}", highlight=False, soft_wrap=True)
            raise typer.Exit(2) from None
    return wrapper


def _version(value: bool):
    if value:
        typer.echo(f"farmroute {__version__}")
        raise typer.Exit()


@app.callback()
def main(
    version: Annotated[Optional[bool], typer.Option("--version", callback=_version, is_eager=True,
                                                    help="Print the version and exit.")] = None,
    verbose: Annotated[bool, typer.Option("--verbose", "-v", help="More messages on stderr.")] = False,
):
    _setup_logging(verbose)


FieldArg = Annotated[Path, typer.Argument(help="Field file: GeoJSON, KML/KMZ, zipped shapefile or GeoPackage.")]
FleetArg = Annotated[Path, typer.Argument(help="Fleet file (YAML): operation, depot, vehicles.")]


@app.command()
@handles_input_errors
def lines(
    field: FieldArg,
    fleet: FleetArg,
    out_dir: Annotated[Path, typer.Option("--out", help="Output folder (created; see --force).")],
    width: Annotated[Optional[float], typer.Option("--width", help="Working width in m (overrides the fleet file).")] = None,
    headland: Annotated[Optional[float], typer.Option("--headland", help="Headland width in m (overrides the fleet file).")] = None,
    crs: Annotated[Optional[str], typer.Option("--crs", help="CRS of the field file's coordinates when it declares none, e.g. EPSG:25832.")] = None,
    force: Annotated[bool, typer.Option("--force", help="Replace the output folder if it exists.")] = False,
):
    """Working lines, entrances, network and task graph of a field: writes lines.geojson,
    task_graph.json and lines.png, and prints a table per plot.

    Example: farmroute lines samples/dk_farm/fields.geojson samples/dk_farm/fleet.yaml --out runs/lines
    """
    from farmroute.outputs.atomic import atomic_output_dir, check_output_dir, write_json
    from farmroute.outputs.lines_geojson import lines_feature_collection, plot_summary_rows
    from farmroute.plotting.field_map import save_field_map
    from farmroute.problem.build import build_problem

    check_output_dir(out_dir, force)
    with err.status("building the field model…"):
        problem = build_problem(field, fleet, width_m=width, headland_m=headland, source_crs=crs)
    model, graph = problem.model, problem.graph
    with atomic_output_dir(out_dir, force) as tmp:
        write_json(tmp / "lines.geojson", lines_feature_collection(model, graph))
        write_json(tmp / "task_graph.json", graph.to_json_dict(), compact=True)
        save_field_map(model, tmp / "lines.png")
    _print_plot_table(plot_summary_rows(model), model)
    err.print(f"wrote {out_dir}/lines.geojson, task_graph.json, lines.png "
              f"({graph.n_lines} lines, network: {model.network.mode} travel)", highlight=False)


def _print_plot_table(rows: list[dict], model) -> None:
    t = Table(title=f"Working lines (w = {model.working_width_m:g} m)")
    for col, just in (("plot", "left"), ("area (ha)", "right"), ("direction (°)", "right"),
                      ("lines", "right"), ("line length (m)", "right"), ("dropped (m)", "right"),
                      ("note", "left")):
        t.add_column(col, justify=just)
    tot_area = tot_lines = tot_len = tot_drop = 0.0
    for r in rows:
        t.add_row(r["plot"], f"{r['area_ha']:.2f}",
                  "–" if r["heading_deg"] is None else f"{r['heading_deg']:.1f}",
                  str(r["lines"]), f"{r['length_m']:.0f}", f"{r['dropped_m']:.0f}",
                  "skipped" if r["skipped"] else "")
        tot_area += r["area_ha"]
        tot_lines += r["lines"]
        tot_len += r["length_m"]
        tot_drop += r["dropped_m"]
    t.add_section()
    t.add_row("total", f"{tot_area:.2f}", "", str(int(tot_lines)), f"{tot_len:.0f}", f"{tot_drop:.0f}", "")
    out.print(t)


if __name__ == "__main__":  # pragma: no cover
    app()
