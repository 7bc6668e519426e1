"""Where each vehicle is at the replanning moment T, read off its phase-1 timeline; the points of
the vehicles on a transfer joined to the drivable network."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from farmroute.geometry.field import FieldModel, obstacle_holes
from farmroute.geometry.join import join_point
from farmroute.geometry.network import Blocker
from farmroute.geometry.paths import NetworkPaths
from farmroute.plan.timeline import Timeline
from farmroute.problem.task_graph import TaskGraph


@dataclass(frozen=True)
class VehicleAtT:
    vehicle: int
    name: str
    status: str  # "at start" | "working" | "transfer" | "finished" | "unused"
    xy: np.ndarray  # metres, the task graph's CRS
    line: int | None  # phase-1 line: the one being worked, or the one the transfer leads to
    entrance: int | None  # working: the entrance the line was entered at
    along_m: float  # driven along the current segment
    segment_length_m: float
    removed: bool
    forced: int | None = None  # phase-2 line index of its forced first task
    connector_m: float = 0.0  # transfer: straight drive from its point to the network (0: on it)


def states_at(
    g1: TaskGraph, tl: Timeline, t_s: float, removed: set[str]
) -> tuple[list[VehicleAtT], list[int], list[int], list[int]]:
    """Each vehicle's state at ``t_s``, and the phase-1 lines done, in progress and not started."""
    raw = tl.state_at(t_s)
    done = sorted({s.line for segs in tl.segments for s in segs if s.kind == "work" and s.end_s <= t_s})
    states = []
    for k, s in enumerate(raw):
        line = g1.line_index(s.line) if s.line is not None else None
        waiting = s.status == "waiting"  # at the next line's entrance: a transfer with nothing left
        states.append(
            VehicleAtT(
                k,
                s.vehicle,
                "transfer" if waiting else s.status,
                np.asarray(s.xy, dtype=float),
                line,
                s.entrance if s.status == "working" else None,
                0.0 if waiting else float(s.along_m),
                0.0 if waiting else float(s.segment_length_m),
                s.vehicle in removed,
            )
        )
    in_progress = [s.line for s in states if s.status == "working"]
    remaining = [i for i in range(g1.n_lines) if i not in set(done) | set(in_progress)]
    return states, done, in_progress, remaining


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
    paths = NetworkPaths.compute(net) if stub_node else model.paths
    return net, stub_node, paths


def target_entrance(tl: Timeline, k: int, t_s: float) -> int:
    """The entrance the transfer running (or the wait) at ``t_s`` leads to: the next work segment's."""
    return int(next(x for x in tl.segments[k] if x.kind == "work" and x.start_s > t_s).entrance)
