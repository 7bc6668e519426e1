"""Where a tank runs out inside a task larger than it (docs/PROBLEM.md, "A task larger than the
tank"); the drive, the split and the checks of the build share it."""

from __future__ import annotations

TANK_EPS = 2e-3  # material: tank levels are written (and a replan's levels read) at 1e-3


def inner_cuts(cap: float, demand: float, length: float, used: float) -> tuple[float, ...] | None:
    """Where a tank of ``cap`` runs out in a task of ``demand`` over ``length`` metres, entered
    with ``used`` since the last service and refilled to full each time (metres from the
    entrance); None when the task fits a full tank."""
    if demand <= cap + TANK_EPS or length <= 0:
        return None
    per_m = demand / length
    x = max(cap - used, 0.0) / per_m  # where what is left runs out
    cuts = [x]
    while (length - x - cap / per_m) * per_m > TANK_EPS:  # a full tank does not finish it
        x += cap / per_m
        cuts.append(x)
    return tuple(cuts)
