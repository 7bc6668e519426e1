"""The staged inference pipeline of ``jpds``: greedy, then multi-start (for time also the split
search), then test-time augmentation, each while the deadline allows; the evaluator's best.

The one-instance greedy decoder (:mod:`farmroute.nn.fast`) runs first and times itself; a batched
stage (8 or 7 rows) costs about 4–6 of those runs, so it starts only if that fits the time left.
A stage that raises (RuntimeError from a strategy, PlanError from a plan that does not fit the
task graph) is skipped with a warning and the best plan so far is kept.
"""

from __future__ import annotations

import logging
import time

import torch

from farmroute.errors import summarise_error
from farmroute.nn.decode import Augmented, Greedy, MultiStart, SplitSearch, best_plans
from farmroute.nn.fast import greedy_plan
from farmroute.nn.instance import from_graphs
from farmroute.plan.evaluate import evaluate
from farmroute.plan.objective import Objective
from farmroute.plan.plan import Plan, PlanError, validate
from farmroute.plan.precedence import Precedence, fixed_tasks
from farmroute.problem.task_graph import TaskGraph

log = logging.getLogger("farmroute")

MULTI_STARTS = 8
STAGE_COST = 6.0  # a batched stage's cost in one-instance greedy runs (measured 4–6)


def stages(objective: str, starts: int) -> list[tuple[str, object, float]]:
    """(name, strategy, cost in greedy runs) of the batched stages after greedy, in order."""
    if starts <= 1:
        return []
    out = [(f"multistart x{starts}", MultiStart(starts, need_logp=False), STAGE_COST)]
    if Objective.of(objective) is Objective.TIME:  # for the makespan also the searched split (the network orders)
        out.append(("split x7", SplitSearch(need_logp=False), STAGE_COST))
        # the split searched on exact symmetric copies too: other orders, other splits (on 11
        # farms with headland rounds 1.062 → 1.042 × ls after ordering; ~4 × the split's time)
        out.append(
            (f"augmented split x{starts}", Augmented(SplitSearch(need_logp=False), starts, seed=0), 4 * STAGE_COST)
        )
    # exact symmetries (heading rotations/reflections, entrance relabelling): on the
    # validation farms worth 2.5% of distance beyond multi-start's 0.6%
    out.append((f"augmented x{starts}", Augmented(Greedy(need_logp=False), starts, seed=0), STAGE_COST))
    return out


def decoded_graph(graph: TaskGraph, model) -> TaskGraph:
    """The graph the network decodes: with tanks or shifts the whole graph for a checkpoint
    fine-tuned with them (``resource_context``: it reads the tank and the day, its environment
    runs refills and day breaks), else the graph without them, as that network was trained (on
    the 48 validation farms with tanks, jpds-time.pt's greedy makespan is 12,375 s so against
    12,810 s in the tank environment). The candidates are evaluated on ``graph`` either way."""
    return graph if model.cfg.resource_context else graph.base


def decode(
    graph: TaskGraph,
    objective: str,
    model,
    deadline: float | None = None,
    starts: int = MULTI_STARTS,
    fixed_first: dict | None = None,
) -> tuple[Plan, dict]:
    """Greedy (the one-instance decoder), then multi-start (for time the split search), then
    test-time augmentation, each while there is time; the evaluator's best plan and what was
    run (``after``: the best objective after each stage). ``starts`` = 1: greedy only."""
    with torch.inference_mode():
        inst = from_graphs([decoded_graph(graph, model)], [fixed_first])
        cache = model.encode(inst, objective)
        t0 = time.perf_counter()
        best = Precedence.of(graph).repair(greedy_plan(model, inst, cache), fixed_tasks(fixed_first))
        greedy_s = time.perf_counter() - t0
        best_val = evaluate(graph, best, objective).objective(objective)
        runs, greedy_val, after = ["greedy"], best_val, {"greedy": best_val}
        for name, strategy, cost in stages(objective, starts):
            if deadline is not None and time.perf_counter() + cost * greedy_s >= deadline:
                break
            try:
                plans, vals = best_plans(strategy.run(model, inst, objective, cache), [graph], objective)
                validate(graph, plans[0])
            except (RuntimeError, PlanError) as exc:  # keep the greedy plan, say what failed
                log.warning("jpds: %s decoding failed (%s); kept the best plan so far", name, summarise_error(exc))
                continue
            runs.append(name)
            if vals[0] < best_val:
                best, best_val = plans[0], float(vals[0])
            after[name] = best_val
    return best, {"decoding": runs, "greedy_objective": greedy_val, "objective": best_val, "after": after}


class single_thread:  # noqa: N801 - used as a context manager, like torch's own
    """Decode on one thread: B = 1 rollouts gain nothing from more and lose to the overhead."""

    def __enter__(self):
        self.n = torch.get_num_threads()
        torch.set_num_threads(1)
        return self

    def __exit__(self, *exc):
        torch.set_num_threads(self.n)
