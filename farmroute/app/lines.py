"""``farmroute lines``: the field model of a farm (working lines, entrances, network, task graph)
written as lines.geojson, task_graph.json and lines.png."""

from __future__ import annotations

from pathlib import Path

from farmroute.problem.build import Problem, build_problem


def write_lines(
    field: str | Path,
    fleet: str | Path,
    out: str | Path,
    force: bool = False,
    width_m: float | None = None,
    headland_m: float | None = None,
    source_crs: str | None = None,
    status=None,
    roads: str | Path | None = None,
    free_travel: bool = True,
) -> tuple[Problem, list[dict]]:
    """Build the field model and write its folder atomically; the per-plot rows for a table.
    ``status(text)`` (a context manager) wraps the field model's construction."""
    import contextlib

    from farmroute.outputs.atomic import atomic_output_dir, check_output_dir, write_json
    from farmroute.outputs.lines_geojson import lines_feature_collection, plot_summary_rows
    from farmroute.outputs.plan_folder import write_task_graph
    from farmroute.plotting.field_map import save_field_map

    check_output_dir(out, force, (field, fleet))
    with status("building the field model…") if status else contextlib.nullcontext():
        problem = build_problem(
            field,
            fleet,
            width_m=width_m,
            headland_m=headland_m,
            source_crs=source_crs,
            roads=roads,
            free_travel=free_travel,
        )
    with atomic_output_dir(out, force, (field, fleet)) as tmp:
        write_json(tmp / "lines.geojson", lines_feature_collection(problem.model, problem.graph))
        write_task_graph(tmp, problem.graph)
        save_field_map(problem.model, tmp / "lines.png")
    return problem, plot_summary_rows(problem.model)
