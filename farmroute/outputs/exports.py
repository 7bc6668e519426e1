"""The formats a plan can be exported to, from the plan's own files (so ``plan`` and ``export``
write the same bytes): ``taskdata.zip`` (ISOXML), ``routes.kml`` and ``map.html``."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from farmroute.errors import InputError
from farmroute.plan.result import solver_label
from farmroute.problem.task_graph import TaskGraph

# format name -> the file it writes
EXPORT_FILES = {"isoxml": "taskdata.zip", "kml": "routes.kml", "html": "map.html"}


def parse_formats(text: str, allowed: tuple[str, ...], param: str = "format") -> list[str]:
    """``geojson,isoxml,kml`` → the names, checked, duplicates dropped, order kept."""
    names = list(dict.fromkeys(n.strip().lower() for n in text.split(",") if n.strip()))
    bad = [n for n in names if n not in allowed]
    if bad or not names:
        raise InputError(
            f"unknown format(s) {', '.join(bad) or '(none)'}",
            param=param,
            fix=f"give a comma-separated list of {', '.join(allowed)}",
        )
    return names


def plan_title(farm: str, summary: dict) -> str:
    t = summary["totals"]
    solver = str(summary.get("solver"))
    who = solver_label(solver, summary.get("planned_by") or solver)
    return (
        f"{farm}: {who}, objective {summary.get('objective')} — transfer "
        f"{t['transfer_distance_m'] / 1000:.2f} km, makespan {t['makespan_s'] / 3600:.2f} h, "
        f"fuel {t['fuel_l']:.1f} L"
    )


def write_exports(
    folder: Path,
    formats: list[str],
    graph: TaskGraph,
    summary: dict,
    plots_fc: dict,
    routes_fc: dict,
    farm: str,
    basemap: str | None = None,
    phase1_routes_fc: dict | None = None,
) -> list[str]:
    """Write the files of ``formats`` (keys of EXPORT_FILES) into ``folder``; returns their names."""
    written = []
    title = plan_title(farm, summary)
    for fmt in formats:
        name = EXPORT_FILES[fmt]
        if fmt == "isoxml":
            from farmroute.outputs.taskdata import build_taskdata, write_taskdata_zip

            write_taskdata_zip(folder / name, build_taskdata(plots_fc, graph, summary, farm))
        elif fmt == "kml":
            from farmroute.outputs.kml import write_routes_kml

            write_routes_kml(folder / name, plots_fc, routes_fc, summary, title)
        elif fmt == "html":
            from farmroute.plotting.web_map import save_web_map

            ends = np.round(np.asarray(graph.entrances_lonlat, dtype=float), 7)
            entrances = [
                (lid, e, float(ends[i, e, 0]), float(ends[i, e, 1]))
                for i, lid in enumerate(graph.line_ids)
                for e in (0, 1)
            ]
            save_web_map(
                folder / name,
                plots_fc,
                routes_fc,
                summary["vehicles"],
                entrances,
                title,
                phase1_routes_fc=phase1_routes_fc,
                basemap=basemap,
            )
        written.append(name)
    return written
