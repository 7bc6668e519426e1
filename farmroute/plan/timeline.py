"""The execution timeline (the papers' "simulator"): who is where, when.

Per vehicle a sequence of segments — transfer along the drivable network, work along a line —
with start/end times and fuel; and the state of every vehicle at any time t. Lengths come from
the task graph's tables (D/O/E include the turning model), geometry from the network paths.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, replace

import numpy as np

from farmroute.plan.costs import leg_s
from farmroute.plan.plan import Plan
from farmroute.plan.precedence import schedule
from farmroute.problem.task_graph import TaskGraph


@dataclass(frozen=True)
class Segment:
    vehicle: int
    seq: int
    kind: str  # "transfer" | "work"
    line: int | None  # line index for work segments (and the line a transfer leads to, if any)
    entrance: int | None  # entrance the line is entered at (work segments)
    xy: np.ndarray  # (k, 2) metres in the task graph's CRS, in driving direction
    length_m: float
    start_s: float
    end_s: float
    fuel_l: float
    turn: str | None = None  # a transfer driven as a turn shape ("pi", "omega", "three-point")
    leg: str = ""  # tanks and shifts: "service" (to/from a service point), "serve" (standing there), "home", "out"
    day: int = 1  # the working day (1-based); times are on the working clock (day d starts at (d-1) x shift)
    level: float | None = None  # the tank after the segment
    offset_m: float = 0.0  # a piece of a task larger than the tank: where it starts, metres from its entrance

    def point_at(self, t: float) -> tuple[np.ndarray, float]:
        """Position at time t within the segment and the distance driven along it (m)."""
        dur = self.end_s - self.start_s
        frac = 0.0 if dur <= 0 else min(max((t - self.start_s) / dur, 0.0), 1.0)
        along = frac * self.length_m
        return _interpolate(self.xy, frac), along


def _interpolate(xy: np.ndarray, frac: float) -> np.ndarray:
    seg = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    total = seg.sum()
    if total <= 0:
        return xy[0].copy()
    target = frac * total
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    k = int(np.clip(np.searchsorted(cum, target, side="right") - 1, 0, len(seg) - 1))
    r = 0.0 if seg[k] == 0 else (target - cum[k]) / seg[k]
    return xy[k] + r * (xy[k + 1] - xy[k])


@dataclass(frozen=True)
class VehicleState:
    vehicle: str
    status: str  # "at start" | "transfer" | "waiting" | "working" | "finished" | "unused"
    xy: np.ndarray
    line: str | None  # line being worked, or the line the transfer (or wait) leads to
    along_m: float  # distance driven along the current segment (working: along the task, from its entrance)
    segment_length_m: float  # working a piece of a task larger than the tank: to the piece's end
    seq: int | None
    entrance: int | None = None


@dataclass(frozen=True)
class Timeline:
    vehicle_names: tuple[str, ...]
    line_ids: tuple[str, ...]
    segments: tuple[tuple[Segment, ...], ...]  # per vehicle
    start_xy: np.ndarray  # (M, 2)
    end_xy: np.ndarray

    @property
    def makespan_s(self) -> float:
        ends = [s[-1].end_s for s in self.segments if s]
        return max(ends) if ends else 0.0

    def finish_s(self, k: int) -> float:
        return self.segments[k][-1].end_s if self.segments[k] else 0.0

    def until(self, t: float) -> Timeline:
        """The part driven up to time ``t``: whole segments that ended by then and the running one
        cut at ``t`` (its length, fuel and geometry pro rata)."""
        out = []
        for segs in self.segments:
            keep = []
            for s in segs:
                if s.end_s <= t:
                    keep.append(s)
                elif s.start_s < t:
                    frac = (t - s.start_s) / (s.end_s - s.start_s)
                    keep.append(
                        Segment(
                            s.vehicle,
                            s.seq,
                            s.kind,
                            s.line,
                            s.entrance,
                            _cut(s.xy, frac),
                            s.length_m * frac,
                            s.start_s,
                            t,
                            s.fuel_l * frac,
                            s.turn,
                            s.leg,
                            s.day,
                            s.level,
                        )
                    )
            out.append(tuple(keep))
        return Timeline(self.vehicle_names, self.line_ids, tuple(out), self.start_xy, self.end_xy)

    def vehicle_totals(self, k: int) -> dict:
        """Transfer and work metres and litres of vehicle ``k``'s segments."""
        segs = self.segments[k]
        return {
            "transfer_distance_m": sum(s.length_m for s in segs if s.kind == "transfer"),
            "work_distance_m": sum(s.length_m for s in segs if s.kind == "work"),
            "fuel_l": sum(s.fuel_l for s in segs),
        }

    def totals(self) -> dict:
        """Totals recomputed from the segments (must equal the evaluator's)."""
        transfer = sum(s.length_m for v in self.segments for s in v if s.kind == "transfer")
        work = sum(s.length_m for v in self.segments for s in v if s.kind == "work")
        fuel = sum(s.fuel_l for v in self.segments for s in v)
        return {"transfer_distance_m": transfer, "work_distance_m": work, "makespan_s": self.makespan_s, "fuel_l": fuel}

    def state_at(self, t: float) -> list[VehicleState]:
        out = []
        for k, segs in enumerate(self.segments):
            name = self.vehicle_names[k]
            if not segs:
                out.append(VehicleState(name, "unused", self.start_xy[k], None, 0.0, 0.0, None))
                continue
            if t <= segs[0].start_s:
                out.append(VehicleState(name, "at start", self.start_xy[k], None, 0.0, 0.0, None))
                continue
            if t >= segs[-1].end_s:
                out.append(VehicleState(name, "finished", self.end_xy[k], None, 0.0, 0.0, None))
                continue
            # the segment running at t (zero-length segments are never "running"); none: waiting
            seg = next((s for s in segs if s.start_s <= t < s.end_s), None)
            if seg is None:
                nxt = next(s for s in segs if s.start_s > t)
                line = self.line_ids[nxt.line] if nxt.line is not None else None
                xy = nxt.xy[0]
                out.append(VehicleState(name, "waiting", xy, line, 0.0, nxt.length_m, nxt.seq, nxt.entrance))
                continue
            xy, along = seg.point_at(t)
            line = self.line_ids[seg.line] if seg.line is not None else None
            status = "working" if seg.kind == "work" else "transfer"
            off = seg.offset_m if seg.kind == "work" else 0.0  # along the task, for a piece of one
            out.append(VehicleState(name, status, xy, line, off + along, off + seg.length_m, seg.seq, seg.entrance))
        return out


def along_xy(xy: np.ndarray, a_m: float, b_m: float) -> np.ndarray:
    """Polyline ``xy`` from ``a_m`` to ``b_m`` metres along it."""
    from shapely import LineString
    from shapely.ops import substring

    piece = substring(LineString(xy), a_m, b_m)
    out = np.asarray(piece.coords, dtype=float)
    return out if len(out) >= 2 else np.vstack([out, out])


def _cut(xy: np.ndarray, frac: float) -> np.ndarray:
    """The first ``frac`` of polyline ``xy`` (by length)."""
    seg = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    target = frac * cum[-1]
    k = int(np.searchsorted(cum, target, side="right"))
    return np.vstack([xy[: max(k, 1)], _interpolate(xy, frac)[None]])


def remaining_of(xy: np.ndarray, done_m: float) -> np.ndarray:
    """Polyline ``xy`` without its first ``done_m`` metres."""
    total = float(np.linalg.norm(np.diff(xy, axis=0), axis=1).sum())
    if total <= 0:
        return xy[[-1, -1]]
    return _cut(xy[::-1], max(0.0, 1.0 - done_m / total))[::-1]


def remaining_xy(tl: Timeline, k: int, t: float) -> np.ndarray:
    """What is left at ``t`` of vehicle ``k``'s segment running then (its drawn path from ``t`` on;
    a vehicle waiting at an entrance: that point)."""
    s = next((x for x in tl.segments[k] if x.start_s <= t < x.end_s), None)
    if s is None:
        at = next(x for x in tl.segments[k] if x.start_s > t).xy[0]
        return np.vstack([at, at])
    frac = (t - s.start_s) / (s.end_s - s.start_s)
    return _cut(s.xy[::-1], 1.0 - frac)[::-1]


def build_timeline(graph: TaskGraph, plan: Plan, start_s: float = 0.0) -> Timeline:
    """Segments of every vehicle; transfer geometry follows the network when the graph has it.

    Every vehicle sets off at ``start_s`` (seconds on the operation's clock; 0 for a plan, the
    replanning moment for a second phase)."""
    if graph.has_resources:
        return _driven_timeline(graph, plan, start_s)
    vw = graph.work_speed_mps
    cf, cw = graph.transfer_fuel_lps, graph.work_fuel_lps
    ends_xy = _entrances_xy(graph)
    work_xy = _work_paths_xy(graph)
    start_xy, end_xy = _points_xy(graph)
    net = graph.paths.net if graph.paths is not None else None
    sched = schedule(graph, plan, start_s) if graph.has_precedence else None
    all_segs = []
    for k, route in enumerate(plan.routes):
        segs: list[Segment] = []
        t = float(start_s)
        prev = None  # (line, exit entrance)

        def transfer(length, dur, a_node, b_node, a_xy, b_xy, to_line, turn=None):
            nonlocal t
            if turn is not None:
                xy, turn = turn
            elif net is not None:
                xy = graph.paths.path_xy(int(a_node), int(b_node))
            else:
                xy = np.vstack([a_xy, b_xy])
            dur = float(dur)
            segs.append(
                Segment(
                    k, len(segs), "transfer", to_line, None, xy, float(length), t, t + dur, float(cf[k] * dur), turn
                )
            )
            t += dur

        for p, (i, e) in enumerate(route):
            transfer(*_route_leg(graph, k, prev, (i, e), ends_xy, start_xy, end_xy))
            if sched is not None:
                t = float(sched.start_s[k][p])  # after a wait, if it had to
            dur = graph.length_m[i] / vw[k]
            path = np.vstack([ends_xy[i, e], ends_xy[i, 1 - e]]) if work_xy[i] is None else work_xy[i]
            segs.append(
                Segment(
                    k,
                    len(segs),
                    "work",
                    i,
                    e,
                    path if e == 0 or work_xy[i] is None else path[::-1],
                    float(graph.length_m[i]),
                    t,
                    t + dur,
                    float(cw[k] * dur),
                )
            )
            t += dur
            prev = (i, 1 - e)
        if prev is not None:
            transfer(*_route_leg(graph, k, prev, None, ends_xy, start_xy, end_xy))
        all_segs.append(tuple(segs))
    return Timeline(graph.vehicle_names, graph.line_ids, tuple(all_segs), start_xy, end_xy)


def _route_leg(graph: TaskGraph, k: int, prev, nxt, ends_xy, start_xy, end_xy) -> tuple:
    """The transfer of vehicle ``k`` from ``prev`` (line, exit entrance; None: its start) to
    ``nxt`` (line, entrance; None: its end): (metres, seconds on its speed profile, from node, to
    node, from xy, to xy, the line it goes to, the drawn turn or None)."""
    t = leg_s(graph, k, prev, nxt)
    if prev is None:
        i, e = nxt
        a = (graph.O[k, i, e], t, _start_node(graph, k), _ent_node(graph, i, e))
        return (*a, start_xy[k], ends_xy[i, e], i, None)
    pi, pe = prev
    if nxt is None:
        a = (graph.E[k, pi, pe], t, _ent_node(graph, pi, pe), _end_node(graph, k))
        return (*a, ends_xy[pi, pe], end_xy[k], None, None)
    i, e = nxt
    a = (graph.D[pi, i, pe, e], t, _ent_node(graph, pi, pe), _ent_node(graph, i, e))
    return (*a, ends_xy[pi, pe], ends_xy[i, e], i, graph.turn_path(pi, i, pe, e, ends_xy))


def _driven_timeline(graph: TaskGraph, plan: Plan, start_s: float = 0.0) -> Timeline:
    """The timeline of a plan with tanks or shifts: the pieces of :func:`farmroute.plan.stops.simulate`
    with their geometry (service legs and the drives home and out of a day break included)."""
    from farmroute.plan.stops import simulate

    res = graph.resources
    if plan.stops is None or res is None:
        raise ValueError("the plan's stops are not placed")
    geo = _Geometry(graph)
    out = []
    for k, drive in enumerate(simulate(graph, plan)):
        segs: list[Segment] = []
        nxt = [s.task[0] for s in drive.segments if s.task is not None]
        for s in drive.segments:
            if s.kind == "wait":
                continue
            line: int | None
            ent: int | None
            day0 = start_s + res.origin_s(k, s.day)
            t0, t1 = day0 + s.start_s, day0 + s.end_s
            offset = 0.0
            if s.task is not None:
                i, e = s.task
                xy, length, kind, line, ent, turn, leg = (
                    geo.work(i, e),
                    float(graph.length_m[i]),
                    "work",
                    i,
                    e,
                    None,
                    "",
                )
                if s.along is not None:  # a piece of a task larger than the tank
                    offset, length = s.along[0], s.along[1] - s.along[0]
                    xy = along_xy(xy, *s.along)
                nxt.pop(0)
            else:
                xy, turn = geo.leg(k, s)
                length, kind, line, ent = s.distance_m, "transfer", (nxt[0] if nxt else None), None
                leg = "" if s.kind == "transfer" else s.kind
            segs.append(
                Segment(k, len(segs), kind, line, ent, xy, length, t0, t1, s.fuel_l, turn, leg, s.day, s.level, offset)
            )
        out.append(tuple(segs))
    return Timeline(graph.vehicle_names, graph.line_ids, tuple(out), geo.start_xy, geo.end_xy)


class _Geometry:
    """Where the pieces of a driven route lie (metres): tasks, service points, starts and ends."""

    def __init__(self, graph: TaskGraph):
        self.g = graph
        self.ends_xy = _entrances_xy(graph)
        self.work_xy = _work_paths_xy(graph)
        self.start_xy, self.end_xy = _points_xy(graph)
        pts = graph.resources.points_lonlat if graph.resources is not None else np.zeros((0, 2))
        tr = _transformer(graph)
        self.point_xy = np.column_stack(tr.transform(pts[:, 0], pts[:, 1])) if len(pts) else np.zeros((0, 2))
        self.net = graph.paths.net if graph.paths is not None else None
        rs = graph.resources.resume if graph.resources is not None else None
        self.yard_xy = self.start_xy if rs is None else np.column_stack(tr.transform(*rs.yard_lonlat.T))

    def work(self, i: int, e: int) -> np.ndarray:
        w = self.work_xy[i]
        if w is None:
            return np.vstack([self.ends_xy[i, e], self.ends_xy[i, 1 - e]])
        return w if e == 0 else w[::-1]

    def place(self, k: int, where: str):
        g = self.g
        kind, *rest = where.split(":")
        if kind == "start":
            return _start_node(g, k), self.start_xy[k]
        if kind == "yard":  # a replan: where the vehicle's days start
            node = _start_node(g, k) if g.yard_node is None else g.yard_node[k]
            return node, self.yard_xy[k]
        if kind == "end":
            return _end_node(g, k), self.end_xy[k]
        if kind == "point":
            q = int(rest[0])
            return (None if g.service_node is None else g.service_node[q]), self.point_xy[q]
        i, e = int(rest[0]), int(rest[1])
        return _ent_node(g, i, e), self.ends_xy[i, e]

    def leg(self, k: int, s):
        """(xy, turn name) of a driven leg or a stop (a point drawn as a zero-length line); a leg
        from or to the point inside a task where the tank ran out runs along the worked part."""
        if s.frm.startswith("cut:") or s.to.startswith("cut:"):
            cut = s.frm if s.frm.startswith("cut:") else s.to
            _, i, e, x = cut.split(":")
            back = along_xy(self.work(int(i), int(e)), 0.0, float(x))[::-1]  # the cut back to the entrance
            ent = f"task:{i}:{e}"
            if s.frm == cut:
                rest, _ = self.leg(k, replace(s, frm=ent))
                return np.vstack([back, rest[1:]]), None
            rest, _ = self.leg(k, replace(s, to=ent))
            return np.vstack([rest, back[::-1][1:]]), None
        (an, axy), (bn, bxy) = self.place(k, s.frm), self.place(k, s.to)
        if s.kind == "transfer" and s.frm.startswith("task") and s.to.startswith("task"):
            fi, fa = s.frm.split(":")[1:]
            ti, tb = s.to.split(":")[1:]
            turn = self.g.turn_path(int(fi), int(ti), int(fa), int(tb), self.ends_xy)
            if turn is not None:
                return turn
        if s.kind == "serve":
            return np.vstack([axy, axy]), None
        if self.net is not None and an is not None and bn is not None:
            return self.g.paths.path_xy(int(an), int(bn)), None
        return np.vstack([axy, bxy]), None


def _work_paths_xy(graph: TaskGraph) -> list:
    """Each task's worked path in metres (entrance 0's direction) where it is not straight."""
    tr = _transformer(graph)
    out: list = []
    for q in graph.work_path_lonlat:
        out.append(None if q is None else np.column_stack(tr.transform(q[:, 0], q[:, 1])))
    return out


def _ent_node(graph, i, e):
    return None if graph.paths is None else graph.paths.net.entrance_node[i, e]


def _start_node(graph, k):
    return None if graph.start_node is None else graph.start_node[k]


def _end_node(graph, k):
    return None if graph.end_node is None else graph.end_node[k]


def _transformer(graph: TaskGraph):
    from pyproj import Transformer

    return Transformer.from_crs(4326, graph.crs, always_xy=True)


def _entrances_xy(graph: TaskGraph) -> np.ndarray:
    ll = graph.entrances_lonlat.reshape(-1, 2)
    tr = _transformer(graph)
    x, y = tr.transform(ll[:, 0], ll[:, 1])
    return np.column_stack([x, y]).reshape(-1, 2, 2)


def _points_xy(graph: TaskGraph):
    tr = _transformer(graph)
    s = np.array([v.start_lonlat for v in graph.vehicles], dtype=float)
    e = np.array([v.end_lonlat for v in graph.vehicles], dtype=float)
    return np.column_stack(tr.transform(s[:, 0], s[:, 1])), np.column_stack(tr.transform(e[:, 0], e[:, 1]))


def timeline_from_routes(graph: TaskGraph, routes: dict) -> Timeline:
    """Rebuild the timeline from a written ``routes.geojson`` (the authoritative route)."""
    tr = _transformer(graph)
    index = {lid: i for i, lid in enumerate(graph.line_ids)}
    names = graph.vehicle_names
    per: list[list] = [[] for _ in names]
    for f in routes["features"]:
        p = f["properties"]
        if p["vehicle"] not in names:
            raise ValueError(f"vehicle {p['vehicle']!r} of routes.geojson is not in the task graph")
        k = names.index(p["vehicle"])
        ll = np.asarray(f["geometry"]["coordinates"], dtype=float).reshape(-1, 2)
        xy = np.column_stack(tr.transform(ll[:, 0], ll[:, 1]))
        line = p.get("line") if p["kind"] == "work" else p.get("to_line")
        day = int(p.get("day", 1))
        day0 = 0.0 if graph.resources is None else graph.resources.day_start_s(k, day)
        per[k].append(
            Segment(
                k,
                int(p["seq"]),
                "work" if p["kind"] == "work" else "transfer",
                index.get(line) if line else None,
                p.get("entrance"),
                xy,
                float(p["length_m"]),
                day0 + float(p["start_s"]),
                day0 + float(p["end_s"]),
                float(p["fuel_l"]),
                p.get("turn"),
                p.get("leg") or "",  # written as null for a plain transfer
                day,
                p.get("level"),
                float(p.get("from_m") or 0.0),
            )
        )
    start_xy, end_xy = _points_xy(graph)
    return Timeline(names, graph.line_ids, tuple(tuple(sorted(s, key=lambda x: x.seq)) for s in per), start_xy, end_xy)


_DURATION = re.compile(
    r"^\s*(?:(?P<h>\d+(?:\.\d+)?)h)?\s*(?:(?P<m>\d+(?:\.\d+)?)m(?:in)?)?\s*(?:(?P<s>\d+(?:\.\d+)?)s)?\s*$"
)


def parse_time(spec: str, makespan_s: float) -> float:
    """``50%`` (of the makespan), ``1h30m``, ``90m``, ``5400s``, ``5400`` or ``1:30:00`` → seconds."""
    value = _parse_time(spec.strip(), makespan_s)
    if not np.isfinite(value):
        raise ValueError(spec)
    return value


def _parse_time(s: str, makespan_s: float) -> float:
    if s.endswith("%"):
        return float(s[:-1]) / 100.0 * makespan_s
    if ":" in s:
        parts = [float(p) for p in s.split(":")]
        if len(parts) not in (2, 3):
            raise ValueError(s)
        parts = [0.0] * (3 - len(parts)) + parts
        return parts[0] * 3600 + parts[1] * 60 + parts[2]
    try:
        return float(s)
    except ValueError:
        pass
    m = _DURATION.match(s)
    if not m or not any(m.groupdict().values()):
        raise ValueError(s)
    h, mi, se = (float(m.group(g) or 0) for g in ("h", "m", "s"))
    return h * 3600 + mi * 60 + se


def format_duration(seconds: float) -> str:
    seconds = max(0.0, float(seconds))
    h, rem = divmod(int(round(seconds)), 3600)
    return f"{h}:{rem // 60:02d}"


def format_hms(seconds: float) -> str:
    """``h:mm:ss`` (negative times as 0:00:00)."""
    s = round(max(0.0, seconds))
    return f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}"
