"""Stopping criteria: small callables asked once per iteration with the best objective so far."""

from __future__ import annotations

import time
from dataclasses import dataclass, field


class StoppingCriterion:
    def __call__(self, best: float) -> bool:  # pragma: no cover - interface
        raise NotImplementedError

    def start(self) -> None:
        """Start any clock now (``solve`` calls this before the solver runs)."""

    def deadline(self) -> float | None:
        """The ``time.perf_counter()`` moment a time limit runs out (starting its clock now), or
        None without one."""
        return None

    def fraction_remaining(self) -> float | None:
        """How much of the budget is left, 1 → 0 (None when the criterion has no budget, such as
        NoImprovement): solvers that stage their work (jpds's decodings) plan with it."""
        return None


@dataclass
class MaxRuntime(StoppingCriterion):
    """Stop after ``seconds`` of wall time since the first call."""

    seconds: float
    _start: float | None = field(default=None, repr=False)

    def __post_init__(self):
        if self.seconds < 0:
            raise ValueError("a time limit must be ≥ 0 seconds")

    def _t0(self) -> float:
        if self._start is None:
            self._start = time.perf_counter()
        return self._start

    def start(self) -> None:
        self._t0()

    def __call__(self, best: float) -> bool:
        t0 = self._t0()  # first: starting the clock now must count as no time used
        return time.perf_counter() - t0 >= self.seconds

    def deadline(self) -> float:
        return self._t0() + self.seconds

    def fraction_remaining(self) -> float:
        t0 = self._t0()
        if self.seconds <= 0:
            return 0.0
        return max(0.0, 1.0 - (time.perf_counter() - t0) / self.seconds)


@dataclass
class MaxIterations(StoppingCriterion):
    iterations: int
    _count: int = field(default=0, repr=False)

    def __call__(self, best: float) -> bool:
        self._count += 1
        return self._count > self.iterations

    def fraction_remaining(self) -> float:
        return max(0.0, 1.0 - self._count / self.iterations) if self.iterations > 0 else 0.0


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

    def deadline(self) -> float | None:
        times = [d for d in (c.deadline() for c in self.criteria) if d is not None]
        return min(times) if times else None

    def fraction_remaining(self) -> float | None:
        left = [f for f in (c.fraction_remaining() for c in self.criteria) if f is not None]
        return min(left) if left else None


def deadline_of(stop) -> float | None:
    """``stop.deadline()`` for any criterion (None for None or a criterion without one)."""
    return stop.deadline() if isinstance(stop, StoppingCriterion) else None
