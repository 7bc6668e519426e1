"""What the commands share: option types (one definition each), choices as enums, the flag of
every setting the library's messages name, and input errors turned into one message."""

from __future__ import annotations

import functools
from enum import Enum, StrEnum
from pathlib import Path
from typing import Annotated, Optional

import typer
from rich.text import Text

from farmroute.cli.main import err
from farmroute.errors import FallbackRefused, InputError
from farmroute.plan.objective import OBJECTIVES, Objective

# The flag of each setting a library message names as {opt:NAME} (farmroute.errors).
FLAGS = {
    "objective": "--objective",
    "solver": "--solver",
    "solvers": "--solvers",
    "objectives": "--objectives",
    "time_limit_s": "--time-limit",
    "width_m": "--width",
    "headland_m": "--headland",
    "headland": "--headland-rounds",
    "crs": "--crs",
    "at": "--at",
    "remove_vehicle": "--remove-vehicle",
    "add_plots": "--add-plots",
    "field": "--field",
    "fleet": "--fleet",
    "out": "--out",
    "force": "--force",
    "no_fallback": "--no-fallback",
    "format": "--format",
    "basemap": "--basemap",
    "plots": "--plots",
    "vehicles": "--vehicles",
    "widths": "--width",
    "hours": "--hours",
    "steps": "--steps",
    "resume": "--resume",
    "init": "--init",
    "config": "--config",
    "fractions": "--at",
    "depot": "--depot",
    "source": "--source",
    "size": "--size",
    "dynamic": "--dynamic",
    "set": "--set",
    "margin_m": "--margin-m",
    "roads_from": "--from",
    "roads": "--roads",
    "no_free_travel": "--no-free-travel",
    "scheduler": "--scheduler",
}


def handles_input_errors(fn):
    """Turn InputError into one clear message on stderr and exit code 2 (no traceback); a
    fallback refused with --no-fallback into one line and exit code 1."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except InputError as exc:
            err.print(Text("error: ", style="bold red") + Text(exc.render(FLAGS)))
            raise typer.Exit(2) from None
        except FallbackRefused as exc:
            err.print(Text("error: ", style="bold red") + Text(f"{exc.render(FLAGS)}; nothing written"))
            raise typer.Exit(1) from None

    return wrapper


def names(text: str) -> tuple[list[str], list[str]]:
    """A comma-separated list (``--solvers``, ``--objectives``): the names in order, each once, and
    those given more than once."""
    given = [n.strip() for n in text.split(",") if n.strip()]
    return list(dict.fromkeys(given)), sorted({n for n in given if given.count(n) > 1})


def check_out(out_dir: Path | None) -> None:
    """``-o`` named the objective before farmroute 0.2 and names the output folder now (as in most
    tools): a bare objective name given as the folder is refused, not planned into ./time."""
    if out_dir is not None and str(out_dir) in OBJECTIVES and not out_dir.exists():
        raise InputError(
            f"'-o {out_dir}' names the output folder now; the objective is --objective {out_dir}",
            item="-o/--out",
            fix=f"write --objective {out_dir}, and give the folder as a path (e.g. runs/{out_dir})",
        )


def fallback_note(fallback) -> str:
    """The fallback for a table title: '' when there was none."""
    if not fallback:
        return ""
    if isinstance(fallback, dict):
        return f" — FALLBACK: {fallback['from']} did not plan ({fallback['reason']}); {fallback['to']} planned"
    return f" — FALLBACK: {fallback}"


class TrainObjective(StrEnum):
    DISTANCE = "distance"
    TIME = "time"
    FUEL = "fuel"
    ALL = "all"


class Depot(StrEnum):  # farmroute.scenarios.generator.DEPOT_MODES (a test keeps them equal)
    SHARED = "shared"
    PER_VEHICLE = "per-vehicle"
    SHARED_END = "shared-end"


class Headland(StrEnum):  # farmroute.io.fleet.HEADLAND_MODES
    LAST = "last"
    FIRST = "first"
    ANY = "any"
    SKIP = "skip"


class Capacity(StrEnum):  # farmroute.scenarios.generator.TANK_RANGES
    NONE = "none"
    APPLY = "apply"
    COLLECT = "collect"


class Source(StrEnum):  # farmroute.app.generate.SOURCES
    SYNTHETIC = "synthetic"
    REAL = "real"


class Size(StrEnum):  # farmroute.benchmark.SIZES
    QUICK = "quick"
    MEDIUM = "medium"
    STANDARD = "standard"
    PAPER = "paper"


class Dynamic(StrEnum):  # farmroute.benchmark_dynamic.MODES
    FIELD_INCREASE = "field-increase"
    VEHICLE_DECREASE = "vehicle-decrease"


class Basemap(StrEnum):  # farmroute.plotting.web_map.BASEMAPS
    OSM = "osm"
    SATELLITE = "satellite"


def value(choice: Enum | None) -> str | None:
    """An enum option's plain name for the library (None stays None)."""
    return None if choice is None else str(choice.value)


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
ObjectiveOpt = Annotated[
    Objective,
    typer.Option("--objective", help="distance (transfer m), time (makespan s) or fuel (L)."),
]
TimeLimitOpt = Annotated[
    Optional[float],
    typer.Option(
        "--time-limit",
        help="Solver time limit in seconds (default: auto 2, plus 3.5 per 1,000 tasks beyond 300, at most 30; "
        "the others 10).",
    ),
]
JsonOpt = Annotated[bool, typer.Option("--json", help="Print the result as JSON instead of the table.")]
NoFallbackOpt = Annotated[
    bool,
    typer.Option(
        "--no-fallback",
        help="Fail (exit 1) instead of letting another solver plan when the one asked for cannot "
        "(jpds → oga, or ls on a farm larger than the network takes; auto → ls; ortools → greedy).",
    ),
]
BasemapOpt = Annotated[
    Optional[Basemap],
    typer.Option("--basemap", help="Tiles under map.html, fetched when it is viewed. Default none."),
]
WorkersOpt = Annotated[
    int, typer.Option("--workers", min=1, help="Worker processes (with --scheduler local: the cluster's).")
]
SchedulerOpt = Annotated[
    Optional[str],
    typer.Option(
        "--scheduler",
        help="Run on a Dask cluster: tcp://HOST:8786 (a running 'dask scheduler') or local (a LocalCluster "
        "of --workers processes). Default: this machine's process pool. Needs farmroute[cluster].",
    ),
]
RoadsOpt = Annotated[
    Optional[Path],
    typer.Option(
        "--roads",
        help="Roads file added to the field file's roads: GeoJSON from 'farmroute roads', or an OpenStreetMap "
        "file (.osm, .osm.pbf).",
    ),
]
NoFreeTravelOpt = Annotated[
    bool,
    typer.Option(
        "--no-free-travel",
        help="Refuse to drive cross-country (outside plots, off roads) farther than the fleet's "
        "free_travel_max_m (default 300 m) at a stretch.",
    ),
]
PlanDirArg = Annotated[Path, typer.Argument(help="A plan folder written by 'farmroute plan'.")]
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


def out_option(help_text: str):
    """``-o``/``--out`` with the command's own help."""
    return typer.Option("--out", "-o", help=help_text)
