"""What a solver run gives: the plan and its record (who planned it, for which objective, how
long, what the solver reports). ``solve()`` returns a :class:`SolveResult`; a plan folder's
summary.json is one written out (docs/ARCHITECTURE.md, "Adding a solver")."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Any

from farmroute.plan.plan import Plan


@dataclass(frozen=True)
class Fallback:
    """The solver asked for (``asked``) could not plan (``reason``) and ``to`` planned instead."""

    asked: str
    to: str
    reason: str

    def as_dict(self) -> dict:
        """summary.json's ``fallback``."""
        return {"from": self.asked, "to": self.to, "reason": self.reason}

    @classmethod
    def from_record(cls, record, asked: str = "") -> Fallback | None:
        """From summary.json's ``fallback``: the dict, or the one-line text plan folders held
        before it had fields (``"oga (jpds: no checkpoint)"``), or null."""
        if isinstance(record, dict):
            return cls(str(record.get("from", asked)), str(record.get("to", "")), str(record.get("reason", "")))
        if isinstance(record, str) and record:
            return cls(asked, record.split(" ", 1)[0], record)
        return None


@dataclass(frozen=True)
class SolveStats:
    """What a solver reports beside the plan.

    ``convergence``: the best objective after each iteration or generation (convergence.png);
    ``iterations``: iterations (ls) or generations (oga/ga) run, 0 for a one-shot solver;
    ``checkpoint``: the network that planned (``{"file", "sha256", "name"}``), None otherwise;
    ``details``: the solver's own record, by solver: ``generations`` (oga/ga), ``chains`` and
    ``winner`` (ls's portfolio), ``jpds`` (decoding stages and their objectives), ``auto`` with
    ``jpds_objective``/``greedy_objective``/``polish``, ``ortools_objective``/``time_limit_s``,
    ``polish`` (--polish)."""

    convergence: tuple[float, ...] = ()
    iterations: int = 0
    checkpoint: Mapping[str, Any] | None = None
    details: Mapping[str, Any] = field(default_factory=dict)

    def as_dict(self) -> dict:
        """summary.json's ``stats``: the details, then iterations, convergence and checkpoint
        when there are any (empty for a solver that reports nothing)."""
        out = dict(self.details)
        if self.iterations:
            out["iterations"] = self.iterations
        if self.convergence:
            out["convergence"] = list(self.convergence)
        if self.checkpoint:
            out["checkpoint"] = dict(self.checkpoint)
        return out


@dataclass(frozen=True)
class SolveResult:
    """A plan and its record. A solver function returns one with ``plan``, ``stats`` and
    ``fallback``; ``solve()`` fills in ``solver``, ``objective``, ``seed`` and ``runtime_s``."""

    plan: Plan
    solver: str = ""
    objective: str = ""
    seed: int | None = None
    runtime_s: float = 0.0
    stats: SolveStats = field(default_factory=SolveStats, compare=False)
    fallback: Fallback | None = None

    @property
    def iterations(self) -> int:
        return self.stats.iterations

    @property
    def planned_by(self) -> str:
        """The solver that made the plan: the fallback's, if the one asked for handed over (and
        ``+ls`` after it when the plan was polished)."""
        after = self.solver[self.solver.index("+") :] if "+" in self.solver else ""
        if self.fallback is not None and self.fallback.to:
            return self.fallback.to + after
        return self.solver

    @property
    def label(self) -> str:
        """The solver for a title: the one that planned, and the one asked for if it fell back."""
        return solver_label(self.solver, self.planned_by)

    def replace(self, **changes) -> SolveResult:
        return replace(self, **changes)

    def record(self) -> dict:
        """summary.json's run fields (objective, solver, planned_by, fallback, checkpoint,
        runtime_s, seed), in that order."""
        return {
            "objective": self.objective,
            "solver": self.solver,
            "planned_by": self.planned_by,
            "fallback": self.fallback.as_dict() if self.fallback is not None else None,
            "checkpoint": dict(self.stats.checkpoint) if self.stats.checkpoint else None,
            "runtime_s": round(float(self.runtime_s), 4),
            "seed": self.seed,
        }


def solver_label(solver: str, planned_by: str) -> str:
    """``planned_by``, saying which solver was asked for when they differ (a fallback)."""
    return solver if planned_by == solver else f"{planned_by} (fallback from {solver})"
