"""From a field file and a fleet file to the field model and the task graph."""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from farmroute.errors import InputError
from farmroute.geometry.field import FieldModel, build_field_model
from farmroute.geometry.paths import distance_tables
from farmroute.io.fields import FieldInput, read_field_file
from farmroute.io.fleet import Fleet, load_fleet
from farmroute.problem.task_graph import TaskGraph, Vehicle

log = logging.getLogger("farmroute")


@dataclass
class Problem:
    field: FieldInput
    fleet: Fleet
    model: FieldModel
    graph: TaskGraph


def _resolve_points(field: FieldInput, fleet: Fleet):
    """Depot and start/end points, deduplicated, each with a label naming where it came from."""
    if fleet.depot_lonlat and field.depot_lonlat and fleet.depot_lonlat != field.depot_lonlat:
        log.warning("%s names a depot and so does %s; using the fleet file's", fleet.path, field.path)
    if fleet.depot_lonlat:
        depot, depot_label = fleet.depot_lonlat, ("the depot (key 'depot')", fleet.path)
    elif field.depot_lonlat:
        depot, depot_label = field.depot_lonlat, ("the depot (the Point with role 'depot')", field.path)
    else:
        depot, depot_label = None, None
    points: list[tuple[float, float]] = []
    labels: list[tuple[str, str]] = []

    def index(p, label):
        p = (float(p[0]), float(p[1]))
        if p not in points:
            points.append(p)
            labels.append(label)
        return points.index(p)

    depot_index = index(depot, depot_label) if depot is not None else None
    starts: list[int] = []
    ends: list[int] = []
    for k, v in enumerate(fleet.vehicles):
        for attr, key, out in (("start_lonlat", "start", starts), ("end_lonlat", "end", ends)):
            p = getattr(v, attr)
            if p is None:
                if depot is None:
                    raise InputError(
                        f"vehicle {v.name!r} starts or ends at the depot, but no depot is given",
                        path=fleet.path,
                        item="depot",
                        fix="add 'depot: [lon, lat]' to the fleet file or a Point with role 'depot' to the field file",
                    )
                assert depot_index is not None  # set whenever depot is
                out.append(depot_index)
            else:
                out.append(index(p, (f"vehicle {v.name!r}'s {key} (vehicles[{k}].{key})", fleet.path)))
    return points, labels, depot_index, starts, ends


def build_problem(
    field_path: str | Path,
    fleet_path: str | Path,
    width_m: float | None = None,
    headland_m: float | None = None,
    source_crs: str | None = None,
) -> Problem:
    """Read both files and run the field model; ``width_m``/``headland_m`` override the fleet file."""
    for param, v in (("width_m", width_m), ("headland_m", headland_m)):
        if v is not None and not math.isfinite(v):
            raise InputError(f"must be a finite number (got {v})", param=param, fix="give metres, e.g. 12")
    if width_m is not None and width_m <= 0:
        raise InputError(
            f"must be > 0 (got {width_m:g})",
            param="width_m",
            fix="give the working width in metres, e.g. {opt:width_m} 12",
        )
    if headland_m is not None and headland_m <= 0:
        raise InputError(
            f"must be > 0 (got {headland_m:g})",
            param="headland_m",
            fix="give the headland width in metres, e.g. {opt:headland_m} 24",
        )
    fleet = load_fleet(fleet_path)
    field = read_field_file(field_path, source_crs=source_crs)
    return problem_from(field, fleet, width_m, headland_m)


def problem_from(
    field: FieldInput, fleet: Fleet, width_m: float | None = None, headland_m: float | None = None, frame=None
) -> Problem:
    """The field model and task graph of read inputs; ``frame`` forces the metric frame."""
    width = width_m if width_m is not None else fleet.working_width_m
    headland = headland_m if headland_m is not None else fleet.headland_width_m
    points, labels, depot_index, starts, ends = _resolve_points(field, fleet)
    model = build_field_model(
        field,
        width,
        headland,
        fleet.turning_radius_m,
        fleet.min_line_length_m,
        points,
        depot_index,
        point_labels=labels,
        frame=frame,
    )
    return Problem(field, fleet, model, task_graph_from_model(model, fleet, starts, ends))


def task_graph_from_model(model: FieldModel, fleet: Fleet, starts: list[int], ends: list[int]) -> TaskGraph:
    ids: list[str] = []
    plot_of: list[str] = []
    offset_parts: list[np.ndarray] = []
    end_parts: list[np.ndarray] = []
    headings: list[np.ndarray] = []
    plots_meta = []
    for p in model.plots:
        meta = {
            "id": p.id,
            "area_ha": round(p.area_ha, 4),
            "headland_width_m": p.headland_m,
            "working_area_ha": round(p.working_area_ha, 4),
            "heading_deg": None if p.bearing_true_deg is None else round(p.bearing_true_deg % 180.0, 3),
            "lines": 0 if p.lines is None else p.lines.count,
            "skipped": p.skipped,
        }
        plots_meta.append(meta)
        if p.skipped:
            continue
        lines, bearing = p.lines, p.bearing_true_deg
        assert lines is not None and bearing is not None  # a plot that is not skipped has lines
        for k in range(lines.count):
            ids.append(f"{p.id}-{k + 1:04d}")
            plot_of.append(p.id)
        offset_parts.append(lines.offset_m)
        end_parts.append(lines.ends_xy)
        headings.append(np.full(lines.count, bearing % 360.0))
    ends_xy = np.concatenate(end_parts)
    offsets = np.concatenate(offset_parts)
    net, paths = model.network, model.paths
    start_node = net.point_node[np.asarray(starts)]
    end_node = net.point_node[np.asarray(ends)]
    D, O, E = distance_tables(paths, np.asarray(plot_of), offsets, start_node, end_node, model.turning_radius_m)
    _check_reachable(D, O, E, ids, model)
    lonlat = model.frame.lonlat(ends_xy.reshape(-1, 2)).reshape(-1, 2, 2)
    vehicles = tuple(
        Vehicle(
            v.name,
            v.work_speed_mps,
            v.transfer_speed_mps,
            v.work_fuel_lps,
            v.transfer_fuel_lps,
            model.points_lonlat[s],
            model.points_lonlat[e],
        )
        for v, s, e in zip(fleet.vehicles, starts, ends)
    )
    return TaskGraph(
        crs=model.frame.epsg,
        line_ids=tuple(ids),
        line_plot=tuple(plot_of),
        length_m=np.linalg.norm(ends_xy[:, 1] - ends_xy[:, 0], axis=1),
        heading_deg=np.concatenate(headings),
        entrances_lonlat=lonlat,
        vehicles=vehicles,
        D=D,
        O=O,
        E=E,
        working_width_m=model.working_width_m,
        turning_radius_m=model.turning_radius_m,
        plots=tuple(plots_meta),
        paths=paths,
        start_node=start_node,
        end_node=end_node,
    )


def _check_reachable(D, O, E, ids, model: FieldModel) -> None:
    bad = ~np.isfinite(O).all(axis=(0, 2)) | ~np.isfinite(E).all(axis=(0, 2)) | ~np.isfinite(D).all(axis=(1, 2, 3))
    if bad.any():
        plots = sorted({ids[i].rsplit("-", 1)[0] for i in np.flatnonzero(bad)})
        hint = (
            "add a road that reaches them, or leave the roads out for free travel"
            if model.network.mode == "roads"
            else "check the depot and the vehicle start/end points"
        )
        raise InputError(
            f"plot(s) {', '.join(plots)} cannot be reached on the drivable network", path=model.source, fix=hint
        )
