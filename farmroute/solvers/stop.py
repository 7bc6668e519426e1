"""Stopping criteria: small callables asked once per iteration with the best objective so far."""

from __future__ import annotations

import time
from dataclasses import dataclass, field


class StoppingCriterion:
    def __call__(self, best: float) -> bool:  # pragma: no cover - interface
        raise NotImplementedError

    def start(self) -> None:
        """Start any clock now (``solve`` calls this before the solver runs)."""


@dataclass
class MaxRuntime(StoppingCriterion):
    """Stop after ``seconds`` of wall time since the first call."""

    seconds: float
    _start: float | None = field(default=None, repr=False)

    def __post_init__(self):
        if self.seconds < 0:
            raise ValueError("a time limit must be ≥ 0 seconds")

    def start(self) -> None:
        if self._start is None:
            self._start = time.perf_counter()

    def __call__(self, best: float) -> bool:
        self.start()
        return time.perf_counter() - self._start >= self.seconds


@dataclass
class MaxIterations(StoppingCriterion):
    iterations: int
    _count: int = field(default=0, repr=False)

    def __call__(self, best: float) -> bool:
        self._count += 1
        return self._count > self.iterations


@dataclass
class NoImprovement(StoppingCriterion):
    """Stop after ``iterations`` calls without the best objective improving."""

    iterations: int
    _best: float = field(default=float("inf"), repr=False)
    _since: int = field(default=0, repr=False)

    def __call__(self, best: float) -> bool:
        if best < self._best - 1e-12:
            self._best, self._since = best, 0
        else:
            self._since += 1
        return self._since > self.iterations


@dataclass
class MultipleCriteria(StoppingCriterion):
    """Stop as soon as any of the criteria says so."""

    criteria: list

    def start(self) -> None:
        for c in self.criteria:
            c.start()

    def __call__(self, best: float) -> bool:
        stops = [c(best) for c in self.criteria]  # every criterion sees every call
        return any(stops)


def deadline_of(stop) -> float | None:
    """The ``time.perf_counter()`` moment a time limit in ``stop`` runs out (starting it now)."""
    if isinstance(stop, MaxRuntime):
        stop.start()
        return stop._start + stop.seconds
    if isinstance(stop, MultipleCriteria):
        times = [d for d in (deadline_of(c) for c in stop.criteria) if d is not None]
        return min(times) if times else None
    return None
