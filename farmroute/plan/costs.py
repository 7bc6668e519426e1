"""The route-cost formula in pieces, shared by the evaluator and the solvers' incremental costs.

docs/PROBLEM.md (objectives): a vehicle entering line ``i`` at entrance ``e`` leaves it at
``1 - e``; its transfer is the leg from its start ``O[k, i_1, e_1]``, the legs between lines
``D[i_j, i_{j+1}, 1 - e_j, e_{j+1}]`` (turning costs included in D) and the leg to its end
``E[k, i_n, 1 - e_n]``; its time is ``S + W / vw`` and its fuel ``cf · S + cw · W / vw`` (rate ×
time), where ``S`` is the same sum over the travel-time tables of the vehicle's speed profile
(``graph.travel``: ``D_s[p]``, ``O_s``, ``E_s``; each edge at its speed, docs/PROBLEM.md
"Speeds"). The evaluator (:mod:`farmroute.plan.evaluate`) and the solvers that update costs
move by move (greedy, ls) take these pieces from here; the figures the solvers sum up
differently are tested against the evaluator (tests/plan/test_cost_model.py).

Every function works on numpy arrays of any matching shape (or scalars) and is a plain gather
or a fixed sequence of operations, so that callers get bit-identical results.
"""

from __future__ import annotations

import numpy as np


def between_legs(D: np.ndarray, lines: np.ndarray, ents: np.ndarray) -> np.ndarray:
    """Transfer between consecutive lines along the last axis: ``D[i_j, i_{j+1}, 1 - e_j, e_{j+1}]``
    (one fewer than the positions)."""
    return D[lines[..., :-1], lines[..., 1:], 1 - ents[..., :-1], ents[..., 1:]]


def end_legs(E: np.ndarray, vehicle, lines, ents):
    """Transfer from the exit of line ``lines`` entered at ``ents`` to the vehicle's end point:
    ``E[k, i, 1 - e]``."""
    return E[vehicle, lines, 1 - ents]


def timed_between_legs(D_s: np.ndarray, profile: np.ndarray, lines: np.ndarray, ents: np.ndarray) -> np.ndarray:
    """:func:`between_legs` in seconds: ``D_s[p, i_j, i_{j+1}, 1 - e_j, e_{j+1}]`` with ``p`` the
    profile of each leg's vehicle (``profile`` shaped like the legs)."""
    return D_s[profile, lines[..., :-1], lines[..., 1:], 1 - ents[..., :-1], ents[..., 1:]]


def vehicle_time_s(transfer_s, work_m, vw):
    """Time of transfer taking ``transfer_s`` and work ``work_m`` at speed ``vw``: ``S + W / vw``
    (also for changes of S and W)."""
    return transfer_s + work_m / vw


def vehicle_fuel_l(transfer_s, work_m, vw, cf, cw):
    """Fuel of transfer taking ``transfer_s`` and work ``work_m``: rate × time, ``cf · S + cw · (W / vw)``."""
    return cf * transfer_s + cw * (work_m / vw)


def leg_s(graph, k: int, prev, nxt) -> float:
    """Seconds of vehicle ``k``'s leg from ``prev`` (line, the entrance it leaves by; None: its
    start) to ``nxt`` (line, entrance; None: its end), on its speed profile's tables: the graph's
    own (``graph.times``), or, without them, the leg's metres over its transfer speed (the
    derived tables' entry, without building them: a table per speed is gigabytes on a large farm)."""
    tt, vf = graph.times, graph.transfer_speed_mps
    if prev is None:
        i, e = nxt
        return float(tt.O_s[k, i, e] if tt is not None else graph.O[k, i, e] / vf[k])
    pi, pe = prev
    if nxt is None:
        return float(tt.E_s[k, pi, pe] if tt is not None else graph.E[k, pi, pe] / vf[k])
    i, e = nxt
    return float(tt.D_s[tt.profile[k], pi, i, pe, e] if tt is not None else graph.D[pi, i, pe, e] / vf[k])
