"""Training data for JPDS-NN: task graphs from generated scenario sets, drawn in buckets of
similar line counts, and fleet variations (fresh vehicle parameters, vehicle subsets) that leave
the geometry exact."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from farmroute.problem.task_graph import TaskGraph, Vehicle


class TrainData:
    """Task graphs from generated scenario sets, drawn in buckets of similar line counts, with
    fleet variations (fresh vehicle parameters, vehicle subsets) that leave the geometry exact."""

    def __init__(self, paths: list[Path]):
        from farmroute.scenarios.dataset import Dataset

        self.sets = []
        for p in paths:
            p = Path(p)
            npz = p / "dataset.npz" if p.is_dir() else p
            self.sets.append(Dataset(npz))
        self.items = [(s, i) for s in range(len(self.sets)) for i in range(len(self.sets[s]))]
        if not self.items:
            raise ValueError("no training scenarios")
        self.n_lines = np.array([int(self.sets[s].n_lines[i]) for s, i in self.items])
        self._cache: dict = {}

    def __len__(self) -> int:
        return len(self.items)

    def graph(self, k: int) -> TaskGraph:
        g = self._cache.get(k)
        if g is None:
            s, i = self.items[k]
            g = self._cache[k] = self.sets[s].graph(i)
        return g

    def sample(self, rng: np.random.Generator, count: int, max_lines: int, bucket_width: int) -> list[int]:
        ok = np.flatnonzero(self.n_lines <= max_lines)
        if len(ok) == 0:
            ok = np.array([int(np.argmin(self.n_lines))])
        anchor = self.n_lines[rng.choice(ok)]
        near = ok[np.abs(self.n_lines[ok] - anchor) <= bucket_width // 2]
        return rng.choice(near, size=count, replace=len(near) < count).tolist()


def vary_fleet(g: TaskGraph, rng: np.random.Generator, resample: float, subset: float) -> TaskGraph:
    from farmroute.scenarios.generator import sample_vehicle

    m = g.n_vehicles
    keep = np.arange(m)
    if m > 1 and rng.random() < subset:
        keep = np.sort(rng.choice(m, size=int(rng.integers(1, m + 1)), replace=False))
    vehicles = [g.vehicles[k] for k in keep]
    if rng.random() < resample:
        vehicles = [Vehicle(v.name, *sample_vehicle(rng), v.start_lonlat, v.end_lonlat) for v in vehicles]
    if len(keep) == m and vehicles == list(g.vehicles):
        return g
    res = None if g.resources is None else g.resources.subset(np.arange(g.n_lines), keep)  # tanks, shifts kept
    # the training farms' legs are at the transfer speeds (the network has no speed tables yet)
    return dataclasses.replace(g, vehicles=tuple(vehicles), O=g.O[keep], E=g.E[keep], resources=res, times=None)


def sample_batch(
    data: TrainData,
    rng: np.random.Generator,
    count: int,
    max_lines: int,
    bucket_width: int,
    resample: float,
    subset: float,
) -> list[TaskGraph]:
    """``count`` graphs of similar line counts (at most ``max_lines``), each fleet varied."""
    idx = data.sample(rng, count, max_lines, bucket_width)
    return [vary_fleet(data.graph(k), rng, resample, subset) for k in idx]
