"""A task graph in the plane: straight-line distances between given points (no field model, no
turning model) — for tests, benchmarks and experiments with synthetic instances."""

from __future__ import annotations

import numpy as np

from farmroute.problem.task_graph import TaskGraph, Vehicle


def plane_graph(ends: np.ndarray, starts: np.ndarray, stops: np.ndarray, vehicles: tuple[Vehicle, ...]) -> TaskGraph:
    """Lines with ends ``ends`` (n, 2, 2) in metres, vehicles leaving from ``starts`` (m, 2) and
    returning to ``stops`` (m, 2); every distance is the straight line between the points."""
    n = len(ends)
    flat = ends.reshape(-1, 2)
    dd = np.linalg.norm(flat[:, None] - flat[None, :], axis=-1).reshape(n, 2, n, 2).transpose(0, 2, 1, 3)
    return TaskGraph(
        crs="EPSG:32632",
        line_ids=tuple(f"L{i}" for i in range(n)),
        line_plot=("P",) * n,
        length_m=np.linalg.norm(ends[:, 1] - ends[:, 0], axis=1),
        heading_deg=np.zeros(n),
        entrances_lonlat=np.zeros((n, 2, 2)),
        vehicles=vehicles,
        D=dd,
        O=np.linalg.norm(starts[:, None, None, :] - ends[None], axis=-1),
        E=np.linalg.norm(stops[:, None, None, :] - ends[None], axis=-1),
        working_width_m=12.0,
        turning_radius_m=0.0,
    )
