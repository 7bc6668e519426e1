"""Where each vehicle is at the replanning moment T, read off its phase-1 timeline; the points of
the vehicles on a transfer joined to the drivable network."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from farmroute.errors import InputError
from farmroute.geometry.block_paths import shortest_paths
from farmroute.geometry.field import FieldModel, obstacle_holes
from farmroute.geometry.join import join_point
from farmroute.geometry.network import Blocker
from farmroute.geometry.paths import NetworkPaths
from farmroute.plan.timeline import Timeline, format_duration
from farmroute.problem.task_graph import TaskGraph


@dataclass(frozen=True)
class VehicleAtT:
    vehicle: int
    name: str
    status: str  # "at start" | "working" | "transfer" | "finished" | "resting" (home between days) | "unused"
    xy: np.ndarray  # metres, the task graph's CRS
    line: int | None  # phase-1 line: the one being worked, or the one the transfer leads to
    entrance: int | None  # working: the entrance the line was entered at
    along_m: float  # driven along the current segment
    segment_length_m: float
    removed: bool
    forced: int | None = None  # phase-2 line index of its forced first task
    connector_m: float = 0.0  # transfer: straight drive from its point to the network (0: on it)
    leg: str = ""  # transfer: the kind of leg driven (tanks and shifts: "service", "serve", "home", "out")
    used: float = 0.0  # tanks: the material used (apply) or held (collect) since its last service
    day: int = 0  # shifts: its working day (0-based)
    tau_s: float = 0.0  # shifts: the time into that day (no shift: 0, T)
    serving_s: float = 0.0  # tanks: what is left of a service stop under way at T


def states_at(
    g1: TaskGraph, tl: Timeline, t_s: float, removed: set[str]
) -> tuple[list[VehicleAtT], list[int], list[int], list[int]]:
    """Each vehicle's state at ``t_s``, and the phase-1 lines done, in progress and not started."""
    raw = tl.state_at(t_s)
    last_end: dict[int, float] = {}  # a task larger than the tank is done when its last piece is
    for segs in tl.segments:
        for s in segs:
            if s.kind == "work" and s.line is not None:
                last_end[s.line] = max(last_end.get(s.line, -np.inf), s.end_s)
    done = sorted(i for i, end in last_end.items() if end <= t_s)
    for k in range(len(tl.segments)):
        _check_not_inside_stop(g1, tl, k, t_s)
    states = []
    for k, s in enumerate(raw):
        line = g1.line_index(s.line) if s.line is not None else None
        waiting = s.status == "waiting"  # at the next line's entrance: a transfer with nothing left
        status = "transfer" if waiting else s.status
        if waiting and _resting(tl, k, t_s):
            status, line = "resting", None
        xy = tl.end_xy[k] if status == "resting" else np.asarray(s.xy, dtype=float)
        at = VehicleAtT(
            k,
            s.vehicle,
            status,
            np.asarray(xy, dtype=float),
            line,
            s.entrance if s.status == "working" else None,
            0.0 if waiting else float(s.along_m),
            0.0 if waiting else float(s.segment_length_m),
            s.vehicle in removed,
        )
        states.append(with_resources(g1, tl, at, t_s) if g1.has_resources else at)
    in_progress = [s.line for s in states if s.status == "working"]
    remaining = [i for i in range(g1.n_lines) if i not in set(done) | set(in_progress)]
    return states, done, in_progress, remaining


def _check_not_inside_stop(g1: TaskGraph, tl: Timeline, k: int, t_s: float) -> None:
    """Refuse a moment when vehicle ``k`` is on a stop inside a task larger than its tank (gone
    from the point where its tank ran out, not yet back): name the moments around the stop."""
    segs = tl.segments[k]
    nxt = next((i for i, x in enumerate(segs) if x.kind == "work" and x.start_s > t_s), None)
    if nxt is None or segs[nxt].offset_m <= 0:
        return
    prev = max((i for i in range(nxt) if segs[i].kind == "work"), default=None)
    if prev is None or segs[prev].end_s > t_s:
        return
    raise InputError(
        f"at {format_duration(t_s)} h vehicle {tl.vehicle_names[k]} is away from task "
        f"{g1.line_ids[segs[nxt].line]} on a {'refill' if _apply(g1) else 'unload'} inside it (its tank ran out "
        f"{segs[prev].offset_m + segs[prev].length_m:,.0f} m into it); farmroute replans from a vehicle "
        "working, driving between tasks or standing, not from the middle of such a stop",
        param="at",
        fix=f"give a moment before {format_duration(segs[prev].end_s)} or after {format_duration(segs[nxt].start_s)}",
    )


def _apply(g1: TaskGraph) -> bool:
    return g1.resources is None or g1.resources.material == "apply"


def _resting(tl: Timeline, k: int, t_s: float) -> bool:
    """Whether vehicle ``k`` is home between two working days at ``t_s`` (its last piece driven
    was the drive home before a break)."""
    before = [x for x in tl.segments[k] if x.end_s <= t_s]
    return bool(before) and before[-1].leg == "home"


def _used(g1: TaskGraph, k: int, level: float | None) -> float:
    """The material used (apply) or held (collect) at tank ``level``."""
    r = g1.resources
    if r is None or not r.has_tanks or level is None:
        return 0.0
    return float(r.capacity[k]) - level if r.material == "apply" else level


def with_resources(g1: TaskGraph, tl: Timeline, s: VehicleAtT, t_s: float) -> VehicleAtT:
    """``s`` with the vehicle's tank, day and time at ``t_s`` read off the phase-1 timeline.

    Under way (working, on a transfer, standing at an entrance or a service point): the day of
    the piece it is on and the time into it; a service stop under way counts as served, the
    vehicle standing there for the rest of it (``serving_s``). Standing at its start or end point (or home
    between days): the day on the working clock at ``t_s``, from which it may set off."""
    r = g1.resources
    assert r is not None
    k = s.vehicle
    shift = float(r.shift_s[k])
    segs = tl.segments[k]
    before = [x for x in segs if x.end_s <= t_s]
    running = next((x for x in segs if x.start_s <= t_s < x.end_s), None)
    level = before[-1].level if before else None
    used = _used(g1, k, level) if before else 0.0
    if s.status not in ("working", "transfer"):
        d = int(t_s // shift) if np.isfinite(shift) else 0
        tau = t_s - d * shift if np.isfinite(shift) else 0.0
        return replace(s, used=used, day=d, tau_s=tau)
    at = running if running is not None else before[-1]  # standing at an entrance: its last piece's day
    d = at.day - 1
    serving = 0.0
    leg = at.leg if running is not None and running.kind == "transfer" else ""
    if running is not None and running.kind == "work":
        frac = (t_s - running.start_s) / (running.end_s - running.start_s)
        used = used + frac * (_used(g1, k, running.level) - used)
    elif leg == "serve":
        used, serving = _used(g1, k, running.level), running.end_s - t_s
    tau = t_s - r.day_start_s(k, at.day) if np.isfinite(shift) else 0.0
    return replace(s, used=float(used), day=int(d), tau_s=float(tau), leg=leg, serving_s=float(serving))


def join_transfers(model: FieldModel, states: list[VehicleAtT]) -> tuple[object, dict, NetworkPaths]:
    """The points of the vehicles on a transfer join the network (``states`` gets their connector
    lengths): the network, each such vehicle's node, and the shortest paths over the network."""
    net = model.network
    blocker = Blocker([pc for p in model.active_plots for pc in p.pieces] + obstacle_holes(model.active_plots), 0.5)
    stub_node = {}
    for s in states:
        if s.status == "transfer":
            net, q, conn = join_point(net, s.xy, blocker, f"vehicle {s.name}")
            stub_node[s.vehicle] = q
            states[s.vehicle] = replace(s, connector_m=conn)
    paths = shortest_paths(net) if stub_node else model.paths
    return net, stub_node, paths


def target_entrance(tl: Timeline, k: int, t_s: float) -> int:
    """The entrance the transfer running (or the wait) at ``t_s`` leads to: the next work segment's."""
    return int(next(x for x in tl.segments[k] if x.kind == "work" and x.start_s > t_s).entrance)
