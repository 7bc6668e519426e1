"""Where a tank runs out inside a task larger than it (docs/PROBLEM.md, "A task larger than the
tank"); the drive, the split and the checks of the build share it."""

from __future__ import annotations

import math

TANK_EPS = 2e-3  # material: tank levels are written (and a replan's levels read) at 1e-3


def inner_sums(cap: float, demand: float, length: float, used: float) -> tuple[int, float, float]:
    """For a task of ``demand`` over ``length`` metres entered with ``used`` since the last
    service by a vehicle whose tank holds ``cap``: how many times the tank runs out inside it
    (0 when the task fits a full tank), the sum of those points' distances from the entrance,
    and the material since the last refill when the task is done. Refills are to full; the
    first is where what was left runs out, the others a full tank apart, while a full tank
    does not finish the task. (``farmroute.nn.env`` has the same in torch.)"""
    if demand <= cap + TANK_EPS or length <= 0:
        return 0, 0.0, used + demand
    per_m = demand / length
    first, step = max(cap - used, 0.0) / per_m, cap / per_m
    n = 1 + max(math.ceil((length - first - TANK_EPS / per_m) / step) - 1, 0)
    return n, n * first + step * n * (n - 1) / 2, (length - first - (n - 1) * step) * per_m


def inner_cuts(cap: float, demand: float, length: float, used: float) -> tuple[float, ...] | None:
    """Where the tank runs out inside the task (:func:`inner_sums`), metres from the entrance;
    None when the task fits a full tank."""
    n, _, _ = inner_sums(cap, demand, length, used)
    if not n:
        return None
    per_m = demand / length
    first, step = max(cap - used, 0.0) / per_m, cap / per_m
    return tuple(first + q * step for q in range(n))
