"""Default budgets, in one table: what each solver gets when the user gives no time limit, and
in the benchmarks. ``--time-limit`` always wins."""

from __future__ import annotations

# farmroute plan / compare / replan without --time-limit (seconds)
PLAN_TIME_LIMIT_S = {
    "auto": 2.0
}  # auto: the network decodes in well under a second, ls polishes the rest (grows with the farm: plan_time_limit)
PLAN_DEFAULT_S = 10.0  # every other solver (jpds stops well before)
POLISH_S = 1.0  # --polish without --time-limit
SOLVE_DEFAULT_S = 10.0  # solve() called with no stopping criterion
ORTOOLS_UNLIMITED_S = 30.0  # ortools asked without any time limit

# farmroute benchmark (static and dynamic; per run, or per phase)
BENCHMARK_TIME_S = {"ls": 1.0, "auto": 1.0, "ortools": 30.0, "pyvrp": 30.0}
BENCHMARK_DEFAULT_S = 10.0  # other time-limited solvers (jpds stops well before)
BENCHMARK_OGA = {"population": 100, "generations": 100}  # ga/oga: the papers' comparison setting


# auto's default grows with the farm (issue 19): AUTO_BASE_S up to AUTO_BASE_TASKS tasks, then
# AUTO_PER_1000_TASKS_S more per 1,000 tasks, at most AUTO_MAX_S (900 tasks: 4.1 s; 4,000: 14.9 s)
AUTO_BASE_TASKS = 300
AUTO_PER_1000_TASKS_S = 3.5
AUTO_MAX_S = 30.0


def plan_time_limit(solver: str, n_tasks: int = 0) -> float:
    """The default time limit of ``solver`` for a farm of ``n_tasks`` lines and rounds."""
    base = PLAN_TIME_LIMIT_S.get(solver, PLAN_DEFAULT_S)
    if solver != "auto":
        return base
    extra = AUTO_PER_1000_TASKS_S * max(0, n_tasks - AUTO_BASE_TASKS) / 1000.0
    return round(min(base + extra, max(base, AUTO_MAX_S)), 1)


def benchmark_budget(solver: str):
    """(stopping criterion, solver parameters) of ``solver`` in the benchmarks."""
    from farmroute.solvers.stop import MaxIterations, MaxRuntime

    if solver in ("oga", "ga"):
        return MaxIterations(10**9), dict(BENCHMARK_OGA)
    return MaxRuntime(BENCHMARK_TIME_S.get(solver, BENCHMARK_DEFAULT_S)), None
