"""From a field file and a fleet file to the field model and the task graph."""

from __future__ import annotations

import dataclasses
import logging
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from farmroute.errors import InputError
from farmroute.geometry.field import FieldModel, build_field_model
from farmroute.geometry.paths import distance_tables
from farmroute.geometry.speeds import SpeedProfile, edge_metres_by_speed, edge_times_s, speed_of
from farmroute.geometry.turns import headland_region, plan_turns
from farmroute.io.fields import FieldInput, read_field_file, read_roads_file
from farmroute.io.fleet import Fleet, load_fleet
from farmroute.problem.task_graph import TaskGraph, TravelTimes, Vehicle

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
    services = _service_points(field, fleet, depot, depot_label, index)
    return points, labels, depot_index, starts, ends, services


def _service_points(field: FieldInput, fleet: Fleet, depot, depot_label, index) -> list[int]:
    """The refill / unload points (indices into the points): the fleet file's
    ``operation.service_points`` (or the depot) and the field file's Points with role "service"."""
    op = fleet.operation
    if not op.has_tanks:
        return []
    out: list[int] = []
    if op.service_points_lonlat is None:
        if depot is None and not field.service_lonlat:
            raise InputError(
                "the tanks are refilled at the depot (operation.service_points: depot), but no depot is given",
                path=fleet.path,
                item="operation.service_points",
                fix="add 'depot: [lon, lat]', or list the service points as [[lon, lat], ...]",
            )
        if depot is not None:
            out.append(index(depot, depot_label))
    else:
        for q, p in enumerate(op.service_points_lonlat):
            out.append(index(p, (f"service point {q + 1} (operation.service_points[{q}])", fleet.path)))
    for q, p in enumerate(field.service_lonlat):
        out.append(index(p, (f"service point (the Point with role 'service', {q + 1} of the file)", field.path)))
    return list(dict.fromkeys(out))


def build_problem(
    field_path: str | Path,
    fleet_path: str | Path,
    width_m: float | None = None,
    headland_m: float | None = None,
    source_crs: str | None = None,
    roads: str | Path | None = None,
    free_travel: bool = True,
) -> Problem:
    """Read both files and run the field model; ``width_m``/``headland_m`` override the fleet file;
    ``roads`` names a roads file (GeoJSON or OSM) whose roads join the field file's;
    ``free_travel`` False refuses cross-country drives longer than the fleet's ``free_travel_max_m``."""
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
    field = with_roads(read_field_file(field_path, source_crs=source_crs), roads, source_crs)
    return problem_from(field, fleet, width_m, headland_m, free_travel=free_travel)


def with_roads(field: FieldInput, roads: str | Path | None, source_crs: str | None = None) -> FieldInput:
    """``field`` with the roads of the roads file ``roads`` added (none: as it is)."""
    if roads is None:
        return field
    extra = read_roads_file(roads, field.plots, source_crs)
    return dataclasses.replace(field, roads=field.roads + extra)


def problem_from(
    field: FieldInput,
    fleet: Fleet,
    width_m: float | None = None,
    headland_m: float | None = None,
    frame=None,
    free_travel: bool = True,
) -> Problem:
    """The field model and task graph of read inputs; ``frame`` forces the metric frame."""
    width = width_m if width_m is not None else fleet.working_width_m
    headland = headland_m if headland_m is not None else fleet.headland_width_m
    points, labels, depot_index, starts, ends, services = _resolve_points(field, fleet)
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
        headland_mode=fleet.headland,
        free_travel_max_m=fleet.free_travel_max_m,
        free_travel=free_travel,
    )
    _check_service_points(model, services, labels)
    return Problem(field, fleet, model, task_graph_from_model(model, fleet, starts, ends, services))


def _plot_meta(p) -> dict:
    return {
        "id": p.id,
        "area_ha": round(p.area_ha, 4),
        "headland_width_m": p.headland_m,
        "working_area_ha": round(p.working_area_ha, 4),
        "heading_deg": None if p.bearing_true_deg is None else round(p.bearing_true_deg % 180.0, 3),
        "lines": (p.lines.count if p.has_lines and p.lines is not None else 0)
        + (0 if p.rounds is None else len(p.rounds.cores)),  # a small plot's core line is a line
        "rounds": 0 if p.rounds is None else len(p.rounds.rings),
        "skipped": p.skipped,
    }


def _tasks(model: FieldModel):
    """Every task of the active plots in task order: per plot its lines, then its rounds, then
    its core lines. Returns ids, plots, kinds, entrances (N, 2, 2), lengths, sweep offsets (NaN
    for headland tasks), grid bearings and the rounds' paths (None for straight tasks)."""
    ids: list[str] = []
    plot_of: list[str] = []
    kinds: list[str] = []
    ends: list[np.ndarray] = []
    lengths: list[float] = []
    offsets: list[float] = []
    bearings: list[float | None] = []
    paths: list[np.ndarray | None] = []
    for p in model.active_plots:
        if p.has_lines:
            lines = p.lines
            assert lines is not None and p.bearing_true_deg is not None
            for k in range(lines.count):
                ids.append(f"{p.id}-{k + 1:04d}")
            plot_of += [p.id] * lines.count
            kinds += ["line"] * lines.count
            ends += list(lines.ends_xy)
            lengths += list(lines.length_m)
            offsets += list(lines.offset_m)
            bearings += [p.bearing_true_deg % 360.0] * lines.count
            paths += [None] * lines.count
        if p.rounds is None:
            continue
        for suffix, kind, path, _ in p.rounds.tasks():
            ids.append(f"{p.id}-{suffix}")
            plot_of.append(p.id)
            kinds.append(kind)
            ends.append(path[[0, -1]])  # a round: its entry point twice
            lengths.append(float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum()))
            offsets.append(np.nan)
            bearings.append(None)
            paths.append(path if kind == "headland" else None)
    return ids, plot_of, kinds, np.asarray(ends).reshape(-1, 2, 2), lengths, offsets, bearings, paths


def _true_bearings(model: FieldModel, ends_xy: np.ndarray, bearings: list, work_paths: list) -> np.ndarray:
    """True bearing of entrance 0 -> 1 of every task; a round's: of its first stretch."""
    out = np.zeros(len(bearings))
    for i, b in enumerate(bearings):
        if b is not None:
            out[i] = b
            continue
        path = work_paths[i]
        a, c = (path[0], path[1]) if path is not None else (ends_xy[i, 0], ends_xy[i, 1])
        grid = float(np.degrees(np.arctan2(c[0] - a[0], c[1] - a[1])))
        lon, lat = model.frame.lonlat(a.reshape(1, 2))[0]
        out[i] = model.frame.grid_to_true_bearing(grid, float(lon), float(lat))
    return out


def task_graph_from_model(
    model: FieldModel, fleet: Fleet, starts: list[int], ends: list[int], services: tuple[int, ...] | list[int] = ()
) -> TaskGraph:
    plots_meta = [_plot_meta(p) for p in model.plots]
    ids, plot_of, kinds, ends_xy, lengths, offsets, bearings, work_paths = _tasks(model)
    headings = _true_bearings(model, ends_xy, bearings, work_paths)
    net, paths = model.network, model.paths
    start_node = net.point_node[np.asarray(starts)]
    end_node = net.point_node[np.asarray(ends)]
    D, O, E = distance_tables(paths, start_node, end_node)
    regions = {p.id: headland_region(p.polygon, p.pieces, model.tolerance_m) for p in model.active_plots}
    offsets_arr = np.asarray(offsets, dtype=float)
    turns = plan_turns(
        ends_xy, np.asarray(plot_of), offsets_arr, model.turning_radius_m, model.working_width_m, regions
    )
    D = np.where(turns.kind > 0, turns.length_m, D)
    _check_reachable(D, O, E, ids, model)
    lonlat = model.frame.lonlat(ends_xy.reshape(-1, 2)).reshape(-1, 2, 2)
    profiles, profile_of = speed_profiles(fleet)
    vehicles = tuple(
        Vehicle(
            v.name,
            v.work_speed_mps,
            v.transfer_speed_mps,
            v.work_fuel_lps,
            v.transfer_fuel_lps,
            model.points_lonlat[s],
            model.points_lonlat[e],
            profiles[profile_of[k]].field_mps,
        )
        for k, (v, s, e) in enumerate(zip(fleet.vehicles, starts, ends))
    )
    service_node = net.point_node[np.asarray(list(services), dtype=np.int64)] if len(services) else None
    times = None  # every leg at the transfer speed: the times are D/O/E over it (TaskGraph.travel)
    if not all(p.uniform_on(net) for p in profiles):
        times = travel_times(model, profiles, profile_of, start_node, end_node, service_node, turns)
    return TaskGraph(
        crs=model.frame.epsg,
        line_ids=tuple(ids),
        line_plot=tuple(plot_of),
        length_m=np.asarray(lengths, dtype=float),
        heading_deg=headings,
        entrances_lonlat=lonlat,
        vehicles=vehicles,
        D=D,
        O=O,
        E=E,
        working_width_m=model.working_width_m,
        turning_radius_m=model.turning_radius_m,
        plots=tuple(plots_meta),
        turn_kind=turns.kind,
        task_kind=tuple(kinds),
        work_path_lonlat=tuple(None if q is None else model.frame.lonlat(q) for q in work_paths),
        headland=model.headland_mode,
        resources=_resources(
            model, fleet, starts, ends, list(services), np.asarray(lengths, dtype=float), ids, (O, E, times)
        ),
        times=times,
        paths=paths,
        start_node=start_node,
        end_node=end_node,
        service_node=service_node,
    )


def speed_profiles(fleet: Fleet) -> tuple[list[SpeedProfile], np.ndarray]:
    """The distinct speed profiles of the fleet's vehicles and each vehicle's (docs/PROBLEM.md
    "Speeds"): its transfer speed, its field speed (default its working speed) and the road caps."""
    profiles: list[SpeedProfile] = []
    out = []
    for v in fleet.vehicles:
        field_mps = v.field_speed_mps if v.field_speed_mps is not None else v.work_speed_mps
        prof = SpeedProfile(v.transfer_speed_mps, field_mps, fleet.road_speeds_mps)
        if prof not in profiles:
            profiles.append(prof)
        out.append(profiles.index(prof))
    return profiles, np.asarray(out, dtype=np.int64)


def travel_times(model: FieldModel, profiles, profile_of, start_node, end_node, service_node, turns) -> TravelTimes:
    """Seconds along the shortest paths of D/O/E (and of the service-point tables) for every
    speed profile: each edge at its speed (:mod:`farmroute.geometry.speeds`), a turn between
    lines at the field speed."""
    net, paths = model.network, model.paths
    flat = net.entrance_node.reshape(-1)
    n, m = len(flat) // 2, len(profile_of)
    snode = np.zeros(0, dtype=np.int64) if service_node is None else np.asarray(service_node)
    q = len(snode)
    tt = _timer(net, paths, profiles)
    D_s = np.empty((len(profiles), n, n, 2, 2))
    to_s, from_s = np.zeros((len(profiles), n, 2, q)), np.zeros((len(profiles), q, n, 2))
    idx = np.arange(n)
    for p, prof in enumerate(profiles):
        T = tt(flat, flat, p).reshape(n, 2, n, 2).transpose(0, 2, 1, 3)
        T[idx, idx, 0, 0] = 0.0
        T[idx, idx, 1, 1] = 0.0
        D_s[p] = np.where(turns.kind > 0, turns.length_m / prof.field_mps, T)
        if q:
            to_s[p] = tt(flat, snode, p).reshape(n, 2, q)
            from_s[p] = tt(snode, flat, p).reshape(q, n, 2)
    O_s, E_s = np.empty((m, n, 2)), np.empty((m, n, 2))
    start_to, to_end = np.zeros((m, q)), np.zeros((m, q))
    for k, p in enumerate(profile_of):
        O_s[k] = tt(start_node[k : k + 1], flat, p).reshape(n, 2)
        E_s[k] = tt(end_node[k : k + 1], flat, p).reshape(n, 2)
        if q:
            start_to[k] = tt(start_node[k : k + 1], snode, p)[0]
            to_end[k] = tt(snode, end_node[k : k + 1], p)[:, 0]
    return TravelTimes(profile_of, D_s, O_s, E_s, to_s, from_s, start_to, to_end)


def _timer(net, paths, profiles, by_kind: bool | None = None):
    """``tt(a, b, p)``: seconds from nodes a to nodes b along the shortest paths for profile p.
    With more profiles than kinds of metres (field, transfer, each road class and limit) the
    metres of each kind are summed along the paths once and every profile's seconds are their
    sum over the speeds: the same seconds (up to rounding in the last bits) for a fraction of the
    work (the task graph of 888 lines, 10 profiles, 2 kinds: 3.9 s, was 8.1 s). ``by_kind`` forces
    either way."""
    metres, keys = edge_metres_by_speed(net)
    if not (len(keys) < len(profiles) if by_kind is None else by_kind):
        edge_t = [edge_times_s(net, prof) for prof in profiles]
        return lambda a, b, p: paths.times(a, b, edge_t[p], profiles[p])
    speeds = [[speed_of(prof, key) for key in keys] for prof in profiles]
    memo: dict = {}  # (a, b) -> the metres of each kind along the paths, shared by the profiles

    def tt(a, b, p):
        key = (np.asarray(a).tobytes(), np.asarray(b).tobytes())
        if key not in memo:  # a few pairs: every task to every task, the yard, the service points
            memo[key] = [paths.times(a, b, metres[c], ("metres", c)) for c in range(len(keys))]
        out = None
        for part, v in zip(memo[key], speeds[p]):
            out = part / v if out is None else out + part / v
        return out

    return tt


def _check_reachable(D, O, E, ids, model: FieldModel) -> None:
    """Every task reachable from every vehicle's start and back to its end; the message names the
    plots that are not (the network is undirected: those reachable from the starts reach each
    other, so the plots cut off from the others are named only when the starts reach them all)."""
    bad = ~np.isfinite(O).all(axis=(0, 2)) | ~np.isfinite(E).all(axis=(0, 2))
    if not bad.any():
        bad = ~np.isfinite(D).all(axis=(1, 2, 3))
    if bad.any():
        plots = sorted({ids[i].rsplit("-", 1)[0] for i in np.flatnonzero(bad)})
        net = model.network
        if not net.free_travel_allowed:
            hint = (
                "add roads that reach them (the 'farmroute roads' command takes them from OpenStreetMap; give "
                f"the file with {{opt:roads}}), raise free_travel_max_m ({net.free_travel_max_m:,.0f} m) in "
                "the fleet file, or allow cross-country travel (leave {opt:no_free_travel} out)"
            )
        elif net.mode == "roads":
            hint = "add a road that reaches them, or leave the roads out for free travel"
        else:
            hint = "check the depot and the vehicle start/end points"
        if len(model.gates.xy):
            hint += "; a plot with gates is entered only through them: give each of its parts a gate"
        what = f"plot(s) {', '.join(plots)} cannot be reached on the drivable network"
        if bad.all() and len(model.active_plots) > 1:
            what = (
                "no plot can be reached from the depot or the vehicles' start points on the drivable network "
                "(they are cut off from the plots)"
            )
        raise InputError(what, path=model.source, fix=hint)


SERVICE_OFF_NETWORK_M = 250.0  # a service point this far from every road and headland cannot be reached


def _check_service_points(model: FieldModel, services: list[int], labels) -> None:
    """Service points inside a working area are refused with the depot's check; with roads, one
    far from every road and plot edge is off the network."""
    if not services or model.network.mode != "roads":
        return
    import shapely

    reach = shapely.union_all([*(r.line for r in model.roads), *[p.polygon.boundary for p in model.active_plots]])
    for q in services:
        xy = model.points_xy[q]
        d = reach.distance(shapely.Point(xy))
        if d > SERVICE_OFF_NETWORK_M:
            what, path = labels[q]
            lon, lat = model.points_lonlat[q]
            raise InputError(
                f"{what} at [{lon:.6f}, {lat:.6f}] is {d:,.0f} m from the nearest road or plot edge: "
                "off the drivable network",
                path=path,
                fix="move it onto a farm road or the yard, or draw the road that reaches it",
            )


def _resources(model: FieldModel, fleet: Fleet, starts, ends, services: list[int], lengths, ids, tables):
    """The task graph's tanks and shifts (None without either); checks that every task fits a
    tank and a day."""
    if not fleet.has_resources:
        return None
    from farmroute.problem.task_graph import Resources

    op = fleet.operation
    vs = fleet.vehicles
    demand = op.rate_per_m2 * model.working_width_m * lengths if op.has_tanks else np.zeros(len(lengths))
    capacity = np.array([np.inf if v.capacity is None else v.capacity for v in vs])
    shift = np.array([np.inf if v.shift_s is None else v.shift_s for v in vs])
    net, paths = model.network, model.paths
    snode = net.point_node[np.asarray(services, dtype=np.int64)]
    n, m, p = len(lengths), len(vs), len(services)
    if p:
        frm = paths.distances(snode, net.entrance_node.reshape(-1))
        to = paths.distances(net.entrance_node.reshape(-1), snode)
        start_to = paths.distances(net.point_node[np.asarray(starts)], snode)
        to_end = paths.distances(snode, net.point_node[np.asarray(ends)]).T
    else:
        frm, to = np.zeros((0, 2 * n)), np.zeros((2 * n, 0))
        start_to, to_end = np.zeros((m, 0)), np.zeros((m, 0))
    res = Resources(
        material=op.material,
        unit=op.unit,
        rate_per_m2=op.rate_per_m2,
        demand=demand,
        capacity=capacity,
        shift_s=shift,
        service_s=op.service_s,
        idle_fuel_lps=np.array([v.idle_fuel_lps for v in vs]),
        points_lonlat=np.array([model.points_lonlat[q] for q in services], dtype=float).reshape(p, 2),
        to_point_m=np.asarray(to).reshape(n, 2, p),
        from_point_m=np.asarray(frm).reshape(p, n, 2),
        start_to_point_m=start_to,
        point_to_end_m=to_end,
    )
    _check_fits(res, fleet, ids)
    O, E, times = tables
    if times is None:  # every leg at the vehicle's transfer speed
        vf = np.array([v.transfer_speed_mps for v in vs])
        times = TravelTimes(
            np.arange(m),
            np.zeros((m, 0, 0, 2, 2)),
            O / vf[:, None, None],
            E / vf[:, None, None],
            np.stack([res.to_point_m / x for x in vf]),
            np.stack([res.from_point_m / x for x in vf]),
        )
    _check_shifts(res, fleet, ids, lengths, times)
    return res


def _check_shifts(res, fleet: Fleet, ids, lengths, times: TravelTimes) -> None:
    """Every vehicle's day fits the drive from its start to every task, a refill (with tanks),
    the task and back, in either direction: then every sequence has stops and breaks that work."""
    for k, v in enumerate(fleet.vehicles):
        if v.shift_s is None:
            continue
        trip = times.O_s[k] + times.E_s[k][:, ::-1] + (lengths / v.work_speed_mps)[:, None]
        field_mps = v.field_speed_mps if v.field_speed_mps is not None else v.work_speed_mps
        trip = trip + _inner_s(res, times, k, lengths, field_mps)
        # per task, in either direction (a plan may work it either way), with a refill before it
        need = trip.max(axis=1) + (res.service_s if res.has_tanks else 0.0)
        i = int(np.argmax(need))
        if need[i] > v.shift_s:
            nearest = float(need.min())
            what = (
                f"even the nearest task takes {nearest / 3600:.2f} h there, worked and back (with a refill)"
                if nearest > v.shift_s
                else f"task {ids[i]} takes {need[i] / 3600:.2f} h there, worked and back (with a refill)"
            )
            raise InputError(
                f"vehicle {v.name}'s shift is {v.shift_s / 3600:g} h, but {what}",
                path=fleet.path,
                item=f"vehicles[{k}].shift_h",
                fix=f"give a shift of at least {math.ceil(need[i] / 360) / 10:g} h, or start the vehicle nearer",
            )


def _inner_s(res, times: TravelTimes, k: int, lengths, field_mps: float) -> np.ndarray:
    """(N, 2): the time of the stops inside each task larger than vehicle ``k``'s tank, entered
    full at either entrance (0 for the others)."""
    from farmroute.problem.tanks import inner_sums

    out = np.zeros((len(lengths), 2))
    if not res.has_tanks:
        return out
    p = int(times.profile[k])
    assert times.to_point_s is not None and times.from_point_s is not None
    for i in np.flatnonzero(res.demand > res.capacity[k] + 1e-9):
        n, sum_x, _ = inner_sums(float(res.capacity[k]), float(res.demand[i]), float(lengths[i]), 0.0)
        for e in (0, 1):
            q = int(np.argmin(res.to_point_m[i, e] + res.from_point_m[:, i, e]))  # as the plan chooses it
            trip = float(times.to_point_s[p, i, e, q] + times.from_point_s[p, q, i, e])
            out[i, e] = 2 * sum_x / field_mps + n * trip + n * res.service_s
    return out


def _check_fits(res, fleet: Fleet, ids) -> None:
    """Say which tasks are larger than a vehicle's tank: those are worked until the tank runs out,
    with a refill (an unload, collecting) inside them (:func:`farmroute.plan.stops.inner_stops`)."""
    if not res.has_tanks:
        return
    for k, v in enumerate(fleet.vehicles):
        big = np.flatnonzero(res.demand > res.capacity[k] + 1e-9)
        if not len(big):
            continue
        i = int(big[np.argmax(res.demand[big])])
        what = "a refill" if res.material == "apply" else "an unload"
        log.warning(
            "%d task(s) need more than vehicle %s's capacity (%s %s; the largest, %s, %s %s): it works them "
            "until the tank runs out, drives back along the worked part for %s and goes on where it stopped",
            len(big),
            v.name,
            f"{res.capacity[k]:,.0f}",
            res.unit,
            ids[i],
            f"{res.demand[i]:,.0f}",
            res.unit,
            what,
        )
