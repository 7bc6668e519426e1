"""The phase-2 task graph: its lines (rest lines, position tasks, lines not started, added lines),
the distance tables between them, from the vehicles' points and to the end points, and the
drawing of the phase-2 routes along the network (``farmroute.dynamic.phase2`` describes the graph)."""

from __future__ import annotations

from dataclasses import dataclass, replace
from types import SimpleNamespace

import numpy as np

from farmroute.dynamic.states import VehicleAtT, target_entrance
from farmroute.errors import InputError
from farmroute.geometry.paths import NetworkPaths
from farmroute.io.projection import FarmFrame
from farmroute.plan.timeline import Timeline, format_duration, remaining_of, remaining_xy
from farmroute.problem.task_graph import Resources, Resume, TaskGraph, TravelTimes

SUFFIX = "@T"


@dataclass
class GraphInputs:
    """What the phase-2 task graph is built from."""

    g1: TaskGraph  # the plan's
    tl: Timeline  # the plan's
    gf: TaskGraph  # the rebuilt field model's (added plots included)
    frame: FarmFrame
    t_s: float
    states: list[VehicleAtT]  # gets each moving vehicle's forced task
    to_full: np.ndarray  # index in gf of each line of g1
    remaining: list[int]  # phase-1 lines not started by T
    in_progress: list[int]  # phase-1 lines being worked at T
    added_full: list[int]  # index in gf of each added line
    added_ids: tuple[str, ...]  # the added plots
    net: object  # the rebuilt network, the points of the vehicles on a transfer joined
    stub_node: dict  # vehicle on a transfer -> its network node
    paths: NetworkPaths  # shortest paths over ``net``
    road_caps_mps: tuple = ()  # the fleet's caps per road class (the speed profiles, with the vehicles')


@dataclass
class _Anchors:
    """The anchors: the entrances of the lines used (2 each), then the network points (start/end
    points, vehicles' points); ``A`` = the distances between them."""

    needed: list[int]
    lpos: dict
    pnodes: list[int]
    ppos: dict
    A: np.ndarray
    snodes: list[int]  # the service points' network nodes

    def anc(self, f, e):
        return 2 * self.lpos[f] + e


def phase2_graph(x: GraphInputs) -> tuple[TaskGraph, dict, tuple[str, ...]]:
    """The phase-2 task graph, the forced first tasks (vehicle -> (phase-2 line, entrance 0)) and
    the kind of each phase-2 line; ``x.states`` gets each moving vehicle's forced task."""
    g1, gf = x.g1, x.gf
    an = _anchors(x)
    ids, plots, length, heading, ent_ll, kind, opt_a, opt_x, fixed_first, task_kind, work_path = _lines(x, an)
    n2 = len(ids)
    if n2 == 0:
        raise InputError(
            f"at {format_duration(x.t_s)} h every line is worked and every vehicle is back; nothing to replan",
            param="at",
            fix="give an earlier moment, or add plots with {opt:add_plots}",
        )
    opt_a, opt_x = np.asarray(opt_a, dtype=np.int64), np.asarray(opt_x, dtype=float)
    D, rests = _line_table(x, an.A, opt_a, opt_x, ids)
    O, E, start_ll = _start_end_tables(x, an, opt_a, opt_x, fixed_first, D)
    vehicles = tuple(replace(v, start_lonlat=start_ll[k]) for k, v in enumerate(g1.vehicles))
    plots_meta = tuple({**p, "added": p["id"] in x.added_ids} for p in gf.plots)
    drawing = _drawing(x.paths, x.net, an, opt_a, opt_x, x.states, fixed_first, gf)
    drawing.fixed.update(rests)
    res = _resources(x, an, opt_a, opt_x, ids, kind, length) if gf.resources is not None else None
    times = _times(x, an, opt_a, opt_x, fixed_first, ids) if gf.times is not None else None
    g2 = TaskGraph(
        crs=g1.crs,
        line_ids=tuple(ids),
        line_plot=tuple(plots),
        length_m=length,
        heading_deg=heading,
        entrances_lonlat=np.asarray(ent_ll, dtype=float).reshape(n2, 2, 2),
        vehicles=vehicles,
        D=D,
        O=O,
        E=E,
        working_width_m=gf.working_width_m,
        turning_radius_m=gf.turning_radius_m,
        plots=plots_meta,
        turn_kind=_turn_table(gf, an, opt_a, opt_x),
        task_kind=tuple(task_kind),
        work_path_lonlat=tuple(work_path),
        headland=gf.headland,
        paths=drawing,
        start_node=drawing.start_ids,
        end_node=drawing.end_ids,
        resources=res,
        times=times,
        service_node=drawing.point_ids if res is not None and res.n_points else None,
        yard_node=drawing.yard_ids,
    )
    return g2, fixed_first, tuple(kind)


def _here_to_points(an: _Anchors, gf: TaskGraph, s: VehicleAtT, sp: np.ndarray) -> np.ndarray:
    """From where a vehicle stands at T (its start or end point; under way: unused) to each
    service point."""
    if s.status in ("working", "transfer"):
        return np.full(len(sp), np.inf)
    q = gf.end_node[s.vehicle] if s.status in ("finished", "resting") else gf.start_node[s.vehicle]
    return an.A[an.ppos[int(q)], sp]


def _nearest_point(x: GraphInputs, r: Resources, s: VehicleAtT) -> int:
    """The service point a vehicle serving at T stands at."""
    xy = x.frame.xy(r.points_lonlat)
    return int(np.argmin(np.linalg.norm(xy - s.xy[None], axis=1)))


def _resources(x: GraphInputs, an: _Anchors, opt_a, opt_x, ids, kind, length) -> Resources:
    """The phase-2 tanks and shifts: the rebuilt graph's, with each phase-2 task's demand (a rest
    line's pro rata of what is left), the service points' distances to and from the phase-2
    ends, and where every vehicle stands at T (:class:`Resume`: its tank, day and time)."""
    gf, r = x.gf, x.gf.resources
    assert r is not None
    index = {lid: i for i, lid in enumerate(gf.line_ids)}
    demand = []
    for lid, what, L in zip(ids, kind, length):
        if what == "position":
            demand.append(0.0)
        else:
            f = index[lid[: -len(SUFFIX)] if what == "rest" else lid]
            full = float(gf.length_m[f])
            demand.append(float(r.demand[f]) * (L / full if full > 0 else 0.0))
    n2, m, p = len(ids), gf.n_vehicles, r.n_points
    sp = np.array([[an.ppos[int(q)]] * 2 for q in an.snodes], dtype=np.int64).reshape(p, 2)
    yards = np.array([[an.ppos[int(q)]] * 2 for q in gf.start_node], dtype=np.int64)
    ends = np.array([an.ppos[int(q)] for q in gf.end_node], dtype=np.int64)
    to_point = _between(an.A, opt_a, opt_x, sp, np.zeros((p, 2))).reshape(n2, 2, p)
    from_point = _between(an.A, sp, np.zeros((p, 2)), opt_a, opt_x).reshape(p, n2, 2)
    out = _between(an.A, yards, np.zeros((m, 2)), opt_a, opt_x).reshape(m, n2, 2)
    st = x.states
    resume = Resume(
        used=np.array([s.used for s in st]),
        day=np.array([s.day for s in st], dtype=np.int64),
        tau_s=np.array([s.tau_s for s in st]),
        moving=np.array([s.status in ("working", "transfer") for s in st], dtype=bool),
        clock0_s=float(x.t_s),
        out_m=out,
        yard_lonlat=np.array([v.start_lonlat for v in x.g1.vehicles], dtype=float),
        serving_s=np.array([s.serving_s for s in st]),
        serving_point=np.array([_nearest_point(x, r, s) if s.serving_s > 0 else -1 for s in st], dtype=np.int64),
        here_to_point_m=np.array([_here_to_points(an, x.gf, s, sp[:, 0]) for s in st]).reshape(m, p),
    )
    return Resources(
        r.material,
        r.unit,
        r.rate_per_m2,
        np.array(demand),
        r.capacity,
        r.shift_s,
        r.service_s,
        r.idle_fuel_lps,
        r.points_lonlat,
        to_point,
        from_point,
        an.A[yards[:, 0][:, None], sp[:, 0][None, :]].reshape(m, p),
        an.A[sp[:, 0][:, None], ends[None, :]].T.reshape(m, p),
        resume,
    )


def _anchors(x: GraphInputs) -> _Anchors:
    needed = list(dict.fromkeys([int(x.to_full[i]) for i in x.remaining + x.in_progress] + x.added_full))
    lpos = {f: j for j, f in enumerate(needed)}
    snodes = [] if x.gf.service_node is None else [int(q) for q in x.gf.service_node]
    pnodes = list(
        dict.fromkeys(
            [int(q) for q in x.gf.start_node] + [int(q) for q in x.gf.end_node] + list(x.stub_node.values()) + snodes
        )
    )
    ppos = {q: len(needed) * 2 + j for j, q in enumerate(pnodes)}
    A = _anchor_distances(x.gf, x.paths, x.net, needed, pnodes)
    return _Anchors(needed, lpos, pnodes, ppos, A, snodes)


def _lines(x: GraphInputs, an: _Anchors) -> tuple:
    """The phase-2 lines: per line two ends, each with two (anchor, extra metres) options; the
    forced tasks first (a rest line or a position task per moving vehicle), then the others."""
    g1, gf, frame, anc = x.g1, x.gf, x.frame, an.anc
    ids, plots, length, heading, ent_ll, kind = [], [], [], [], [], []
    task_kind, work_path = [], []  # line | headland; a round's path (lon/lat) from its entrance 0
    opt_a, opt_x = [], []  # (2 N2, 2)
    fixed_first = {}
    for s in x.states:
        k = s.vehicle
        if s.status == "working":
            f = int(x.to_full[s.line])
            e_in, e_out = int(s.entrance), 1 - int(s.entrance)
            L = float(gf.length_m[f])
            done_m = min(max(s.along_m, 0.0), L)
            rest_m = L - done_m
            ids.append(g1.line_ids[s.line] + SUFFIX)
            plots.append(gf.line_plot[f])
            length.append(rest_m)
            heading.append(gf.heading_deg[f] if e_in == 0 else (gf.heading_deg[f] + 180.0) % 360.0)
            ent_ll.append([frame.lonlat(s.xy)[0], gf.entrances_lonlat[f, e_out]])
            kind.append("rest")
            task_kind.append(gf.task_kind[f])
            work_path.append(_rest_path(frame, gf.work_path_lonlat[f], e_in, done_m))
            opt_a += [[anc(f, e_in), anc(f, e_out)], [anc(f, e_out)] * 2]
            opt_x += [[done_m, rest_m], [0.0, 0.0]]
        elif s.status == "transfer":
            a = an.ppos[x.stub_node[k]]
            ids.append(s.name + SUFFIX)
            plots.append("")
            length.append(0.0)
            heading.append(0.0)
            ll = frame.lonlat(s.xy)[0]
            ent_ll.append([ll, ll])
            kind.append("position")
            task_kind.append("line")
            work_path.append(None)
            opt_a += [[a, a], [a, a]]
            opt_x += [[0.0, 0.0], [0.0, 0.0]]
        else:
            continue
        fixed_first[k] = (len(ids) - 1, 0)
        x.states[k] = replace(s, forced=len(ids) - 1)
    for f, what in [(int(x.to_full[i]), "line") for i in x.remaining] + [(f, "added") for f in x.added_full]:
        ids.append(gf.line_ids[f])
        plots.append(gf.line_plot[f])
        length.append(float(gf.length_m[f]))
        heading.append(float(gf.heading_deg[f]))
        ent_ll.append(gf.entrances_lonlat[f])
        kind.append(what)
        task_kind.append(gf.task_kind[f])
        work_path.append(gf.work_path_lonlat[f])
        opt_a += [[anc(f, 0)] * 2, [anc(f, 1)] * 2]
        opt_x += [[0.0, 0.0], [0.0, 0.0]]
    return ids, plots, length, heading, ent_ll, kind, opt_a, opt_x, fixed_first, task_kind, work_path


def _rest_path(frame: FarmFrame, path_ll, e_in: int, done_m: float):
    """What is left of a round (path ``path_ll``, entered at ``e_in``) after ``done_m``: its path
    from the vehicle's point on; None for a straight line."""
    if path_ll is None:
        return None
    xy = frame.xy(path_ll)
    xy = xy if e_in == 0 else xy[::-1]
    return frame.lonlat(remaining_of(xy, done_m))


def _between(A, a1, x1, a2, x2):
    """min over the options of x1 + A[a1, a2] + x2; a1 (R, 2), a2 (C, 2) -> (R, C)."""
    out = np.full((len(a1), len(a2)), np.inf)
    for o in range(a1.shape[1]):
        for p in range(a2.shape[1]):
            np.minimum(out, x1[:, o, None] + A[a1[:, o, None], a2[None, :, p]] + x2[None, :, p], out=out)
    return out


def _between_s(A, A_s, a1, x1, a2, x2, inv_field: float):
    """:func:`_between` and the seconds of the option it chooses: ``A_s`` the anchors' seconds,
    the extra metres along a line at the field speed (``inv_field`` s/m)."""
    out = np.full((len(a1), len(a2)), np.inf)
    out_s = np.full((len(a1), len(a2)), np.inf)
    for o in range(a1.shape[1]):
        for p in range(a2.shape[1]):
            x = x1[:, o, None] + x2[None, :, p]
            d = x + A[a1[:, o, None], a2[None, :, p]]
            better = d < out
            out = np.where(better, d, out)
            out_s = np.where(better, x * inv_field + A_s[a1[:, o, None], a2[None, :, p]], out_s)
    return out, out_s


def _profiles(x: GraphInputs) -> list:
    """The speed profile of each of the rebuilt graph's profiles (from a vehicle that has it)."""
    from farmroute.geometry.speeds import SpeedProfile

    tt = x.gf.travel
    out = []
    for p in range(tt.n_profiles):
        v = x.gf.vehicles[int(np.flatnonzero(tt.profile == p)[0])]
        out.append(SpeedProfile(v.transfer_speed_mps, v.field_mps, x.road_caps_mps))
    return out


def _times(x: GraphInputs, an: _Anchors, opt_a, opt_x, fixed_first, ids) -> TravelTimes:
    """The phase-2 travel-time tables (the plan has road and field speeds): the anchors' seconds
    on each profile, each phase-2 leg through the option its metres chose; a vehicle finishing
    the leg it drives at T takes what is left of that leg's time."""
    from farmroute.geometry.speeds import edge_times_s

    gf, tt_f, m, n2 = x.gf, x.gf.travel, x.gf.n_vehicles, len(ids)
    profiles = _profiles(x)
    A_s = []
    for p, prof in enumerate(profiles):
        et = edge_times_s(x.net, prof)
        A_s.append(_anchor_block(tt_f.D_s[p], lambda a, b: x.paths.times(a, b, et, ("phase2", p)), x.net, an))
    P = len(profiles)
    inv = [1.0 / prof.field_mps for prof in profiles]
    D_s = np.empty((P, n2, n2, 2, 2))
    for p in range(P):
        flat = _between_s(an.A, A_s[p], opt_a, opt_x, opt_a, opt_x, inv[p])[1]
        D_s[p] = flat.reshape(n2, 2, n2, 2).transpose(0, 2, 1, 3)
        idx = np.arange(n2)
        D_s[p, idx, idx, 0, 0] = D_s[p, idx, idx, 1, 1] = 0.0
    pt = _point_times(x, an, opt_a, opt_x, A_s, inv, n2)
    home = _finish_as_priced(x, D_s, pt, {lid: i for i, lid in enumerate(ids)})
    profile = tt_f.profile
    O_s, E_s = np.zeros((m, n2, 2)), np.zeros((m, n2, 2))
    ends = np.array([[an.ppos[int(q)]] * 2 for q in gf.end_node], dtype=np.int64)
    for k in range(m):
        p = int(profile[k])
        a = an.ppos[int(gf.end_node[k] if x.states[k].status in ("finished", "resting") else gf.start_node[k])]
        O_s[k] = _between_s(an.A, A_s[p], np.array([[a, a]]), np.zeros((1, 2)), opt_a, opt_x, inv[p])[1].reshape(n2, 2)
        if k in fixed_first:  # the vehicle stands at its forced task's entrance 0
            O_s[k] = D_s[p, fixed_first[k][0], :, 0, :]
        E_s[k] = _between_s(an.A, A_s[p], opt_a, opt_x, ends[k : k + 1], np.zeros((1, 2)), inv[p])[1].reshape(n2, 2)
        if k in home:  # on its drive home at T: as it was priced
            E_s[k, x.states[k].forced, :] = home[k]
    return TravelTimes(profile, D_s, O_s, E_s, **pt)


def _finish_as_priced(x: GraphInputs, D_s: np.ndarray, pt: dict, g2_index: dict) -> dict:
    """A vehicle on a drive at T finishes it in the seconds it was priced (its position at T is
    cut from the drawn leg by the time's share, which is the distance's only at one speed): to
    a line (a plain transfer, out from the yard, from a service point) in ``D_s``, to a service
    point in ``pt["to_point_s"]``; returns the vehicles driving home and their seconds left."""
    home = {}
    r = x.gf.resources
    for s in x.states:
        if s.status != "transfer" or s.forced is None:
            continue
        k = s.vehicle
        segs = x.tl.segments[k]
        q = next(i for i, g in enumerate(segs) if g.kind == "transfer" and g.start_s <= x.t_s < g.end_s)
        left = float(segs[q].end_s - x.t_s)
        nxt = segs[q + 1] if q + 1 < len(segs) else None
        if nxt is not None and nxt.leg == "serve" and r is not None and "to_point_s" in pt:
            p = int(np.argmin(np.linalg.norm(x.frame.xy(r.points_lonlat) - nxt.xy[0][None], axis=1)))
            pt["to_point_s"][:, s.forced, :, p] = left
        elif s.leg == "home" or (nxt is None or nxt.kind != "work") and s.line is None:
            home[k] = left
        elif s.line is not None and x.g1.line_ids[s.line] in g2_index and nxt is not None and nxt.kind == "work":
            j, b = g2_index[x.g1.line_ids[s.line]], target_entrance(x.tl, k, x.t_s)
            D_s[:, s.forced, j, :, b] = left
    return home


def _segment_left_s(tl: Timeline, k: int, t_s: float) -> float:
    """What is left at ``t_s`` of the transfer vehicle ``k`` drives then (its end − t_s)."""
    seg = next(x for x in tl.segments[k] if x.kind == "transfer" and x.start_s <= t_s < x.end_s)
    return float(seg.end_s - t_s)


def _point_times(x: GraphInputs, an: _Anchors, opt_a, opt_x, A_s, inv, n2: int) -> dict:
    """The service-point legs in seconds, like :func:`_resources`' metres (none without tanks)."""
    gf, r = x.gf, x.gf.resources
    if r is None:
        return {}
    m, q, P = gf.n_vehicles, r.n_points, len(A_s)
    sp = np.array([[an.ppos[int(v)]] * 2 for v in an.snodes], dtype=np.int64).reshape(q, 2)
    yards = np.array([[an.ppos[int(v)]] * 2 for v in gf.start_node], dtype=np.int64)
    ends = np.array([an.ppos[int(v)] for v in gf.end_node], dtype=np.int64)
    zq = np.zeros((q, 2))
    to = np.stack([_between_s(an.A, A_s[p], opt_a, opt_x, sp, zq, inv[p])[1].reshape(n2, 2, q) for p in range(P)])
    frm = np.stack([_between_s(an.A, A_s[p], sp, zq, opt_a, opt_x, inv[p])[1].reshape(q, n2, 2) for p in range(P)])
    prof = gf.travel.profile
    out_s = np.zeros((m, n2, 2))
    here = np.zeros((m, q))
    for k in range(m):
        p = int(prof[k])
        out_s[k] = _between_s(an.A, A_s[p], yards[k : k + 1], np.zeros((1, 2)), opt_a, opt_x, inv[p])[1].reshape(n2, 2)
        here[k] = _here_to_points(SimpleNamespace(A=A_s[p], ppos=an.ppos), gf, x.states[k], sp[:, 0])
    return {
        "to_point_s": to,
        "from_point_s": frm,
        "start_to_point_s": np.array([A_s[int(prof[k])][yards[k, 0], sp[:, 0]] for k in range(m)]).reshape(m, q),
        "point_to_end_s": np.array([A_s[int(prof[k])][sp[:, 0], ends[k]] for k in range(m)]).reshape(m, q),
        "out_s": out_s,
        "here_to_point_s": here,
    }


def _turn_table(gf: TaskGraph, an: _Anchors, opt_a, opt_x) -> np.ndarray | None:
    """The turn of each phase-2 leg between ends that are ends of the plan's lines (a rest line's
    exit, a line's entrances): the plan's turn there, since D holds the plan's length there."""
    if gf.turn_kind is None or not an.needed:
        return None
    n_ends = len(opt_a)
    a0 = opt_a[:, 0]
    plain = (opt_a[:, 0] == opt_a[:, 1]) & (opt_x == 0).all(axis=1) & (a0 < 2 * len(an.needed))
    full = np.asarray(an.needed, dtype=np.int64)[np.where(plain, a0 // 2, 0)]
    flat = gf.turn_kind.transpose(0, 2, 1, 3)[full, a0 % 2][:, full, a0 % 2]
    flat = np.where(plain[:, None] & plain[None, :], flat, 0)
    n2 = n_ends // 2
    return flat.reshape(n2, 2, n2, 2).transpose(0, 2, 1, 3).astype(np.int8)


def _line_table(x: GraphInputs, A, opt_a, opt_x, ids) -> tuple[np.ndarray, dict]:
    """D between the phase-2 lines, and the drawn rest of the legs vehicles are driving at T
    (``{(from end, to end): xy}``, ends numbered ``2 line + entrance``)."""
    n2 = len(ids)
    flat = _between(A, opt_a, opt_x, opt_a, opt_x)
    D = flat.reshape(n2, 2, n2, 2).transpose(0, 2, 1, 3).copy()
    idx = np.arange(n2)
    D[idx, idx, 0, 0] = 0.0
    D[idx, idx, 1, 1] = 0.0
    g2_index = {lid: i for i, lid in enumerate(ids)}
    rests = {}
    for s in x.states:  # a vehicle on its way to a line may finish that leg as it was drawn and priced
        plain = not s.leg  # not a service leg, nor the drive home or out of a day break
        if s.status == "transfer" and plain and s.line is not None and x.g1.line_ids[s.line] in g2_index:
            j, b = g2_index[x.g1.line_ids[s.line]], target_entrance(x.tl, s.vehicle, x.t_s)
            D[s.forced, j, :, b] = s.segment_length_m - s.along_m
            rest_xy = remaining_xy(x.tl, s.vehicle, x.t_s)
            rests.update({(2 * s.forced + a, 2 * j + b): rest_xy for a in (0, 1)})
    return D, rests


def _start_end_tables(x: GraphInputs, an: _Anchors, opt_a, opt_x, fixed_first, D) -> tuple:
    """O (from each vehicle's start), E (to each vehicle's end point) and the start points."""
    g1, gf, ppos = x.g1, x.gf, an.ppos
    n2, m = D.shape[0], g1.n_vehicles
    starts, start_ll = [], []  # a moving vehicle starts at its forced task (its O row: below)
    for s in x.states:
        k, v = s.vehicle, g1.vehicles[s.vehicle]
        if s.status in ("working", "transfer"):
            start_ll.append(tuple(float(c) for c in x.frame.lonlat(s.xy)[0]))
        elif s.status in ("finished", "resting"):
            starts.append((k, ppos[int(gf.end_node[k])]))
            start_ll.append(v.end_lonlat)
        else:  # at its start, or unused
            starts.append((k, ppos[int(gf.start_node[k])]))
            start_ll.append(v.start_lonlat)
    O = np.zeros((m, n2, 2))
    for k, a in starts:
        O[k] = _between(an.A, np.array([[a, a]]), np.zeros((1, 2)), opt_a, opt_x).reshape(n2, 2)
    for k, (i, _) in fixed_first.items():  # the vehicle stands at its forced task's entrance 0
        O[k] = D[i, :, 0, :]
    ends = np.array([[ppos[int(q)]] * 2 for q in gf.end_node], dtype=np.int64)
    E = _between(an.A, opt_a, opt_x, ends, np.zeros((m, 2))).reshape(n2, 2, m).transpose(2, 0, 1)
    return O, E, start_ll


def _anchor_distances(gf: TaskGraph, paths: NetworkPaths, net, needed: list[int], pnodes: list[int]) -> np.ndarray:
    """Distances between the anchors: the entrances of the needed lines (2 each, the plan's D with
    its turning model) and the network points (start/end points, vehicles' points)."""
    return _anchor_block(gf.D, paths.distances, net, SimpleNamespace(needed=needed, pnodes=pnodes))


def _anchor_block(D_like, between, net, an) -> np.ndarray:
    """The anchors' table from ``D_like`` between the needed lines' entrances and ``between(a,
    b)`` between network nodes: metres (D, distances) or a profile's seconds (D_s, times)."""
    needed, pnodes = an.needed, an.pnodes
    nl = len(needed)
    ent = D_like[np.ix_(needed, needed)].transpose(0, 2, 1, 3).reshape(2 * nl, 2 * nl)
    ent_nodes = net.entrance_node[needed].reshape(-1)
    pe = between(np.asarray(pnodes), ent_nodes) if nl else np.zeros((len(pnodes), 0))
    pp = between(np.asarray(pnodes), np.asarray(pnodes))
    return np.block([[ent, pe.T], [pe, pp]])


def _drawing(paths, net, an: _Anchors, opt_a, opt_x, states, fixed_first, gf) -> _AnchorPaths:
    needed, pnodes, ppos = an.needed, an.pnodes, an.ppos
    anchor_node = np.concatenate([net.entrance_node[needed].reshape(-1), np.asarray(pnodes)]).astype(np.int64)
    anchor_xy = net.node_xy[anchor_node]
    n2, m = len(opt_a) // 2, len(states)
    inner = {2 * s.forced: s.xy for s in states if s.status == "working"}  # a rest line's entrance 0
    options = [list(zip(opt_a[e].tolist(), opt_x[e].tolist())) for e in range(2 * n2)]
    points = [inner.get(e, anchor_xy[opt_a[e, 0]]) for e in range(2 * n2)]
    for s in states:  # starts
        k = s.vehicle
        if k in fixed_first:
            e = 2 * fixed_first[k][0]
            options.append(options[e])
            points.append(points[e])
        else:
            a = ppos[int(gf.end_node[k] if s.status in ("finished", "resting") else gf.start_node[k])]
            options.append([(a, 0.0)])
            points.append(anchor_xy[a])
    for q in [int(q) for q in gf.end_node] + [int(q) for q in gf.start_node] + an.snodes:  # ends, yards, points
        options.append([(ppos[q], 0.0)])
        points.append(anchor_xy[ppos[q]])
    return _AnchorPaths(paths, anchor_node, points, options, n2, m)


class _AnchorPaths:
    """Draws the phase-2 routes along the network for ``build_timeline``, which asks for the path
    between two *ends* (a line's entrance, a vehicle's start or end point). Each end is a point
    with up to two (anchor, extra metres) options: a network node, or a point inside a line
    reached along the line from one of its ends."""

    def __init__(self, paths: NetworkPaths, anchor_node: np.ndarray, points: list, options: list, n2: int, m: int):
        self.paths, self.anchor_node, self.points, self.options = paths, anchor_node, points, options
        self.start_ids = 2 * n2 + np.arange(m)
        self.end_ids = 2 * n2 + m + np.arange(m)
        self.yard_ids = 2 * n2 + 2 * m + np.arange(m)  # where the days start (tanks and shifts)
        self.point_ids = 2 * n2 + 3 * m + np.arange(len(points) - 2 * n2 - 3 * m)  # service points
        self.net = SimpleNamespace(entrance_node=np.arange(2 * n2).reshape(n2, 2))
        self.fixed: dict = {}  # (end, end) -> the drawn rest of a leg being driven at T

    def path_xy(self, a: int, b: int) -> np.ndarray:
        if (a, b) in self.fixed:
            return self.fixed[(a, b)]
        pa, pb = self.points[a], self.points[b]
        if np.allclose(pa, pb, rtol=0.0, atol=1e-6):  # metres: no relative tolerance on UTM coordinates
            return np.vstack([pa, pa])
        best = None
        for oa, xa in self.options[a]:
            for ob, xb in self.options[b]:
                na, nb = int(self.anchor_node[oa]), int(self.anchor_node[ob])
                d = xa + float(self.paths.distances([na], [nb])[0, 0]) + xb
                if best is None or d < best[0]:
                    best = (d, xa, xb, na, nb)
        _, xa, xb, na, nb = best
        parts = ([pa[None]] if xa > 0 else []) + [self.paths.path_xy(na, nb)] + ([pb[None]] if xb > 0 else [])
        return np.vstack(parts)
