"""The plots' tour (farmroute.solvers.plot_tour): its cost is the evaluator's, the sweep choice
is the best of every choice, 2-opt and or-opt stop where no move of theirs improves (checked by
recomputing every move's tour, on asymmetric random tables where a delta formula that assumed
symmetry would be wrong), and ls's large-farm starts built from it are valid plans."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

import farmroute.solvers.ls as ls
from farmroute.plan.evaluate import evaluate
from farmroute.plan.plan import Plan, validate
from farmroute.solvers import plot_tour as pt
from farmroute.solvers.greedy import plot_greedy_routes
from tests.conftest import large_farm_problem


@pytest.fixture(scope="module")
def graph(tmp_path_factory):
    return large_farm_problem(tmp_path_factory.mktemp("farm"), 6, 24.0, 3, seed=5).graph


def _sweeps(graph, vehicle=0):
    plots: dict[str, list[int]] = {}
    for i, p in enumerate(graph.line_plot):
        plots.setdefault(p, []).append(i)
    return pt.PlotSweeps(graph.D, graph.O[vehicle], graph.E[vehicle], [np.array(v) for v in plots.values()])


def _random_sweeps(seed: int, n_plots: int = 6, per_plot: int = 3):
    """Sweeps over random asymmetric tables (D[i, j, a, b] != D[j, i, b, a])."""
    rng = np.random.default_rng(seed)
    n = n_plots * per_plot
    D = rng.uniform(10, 500, (n, n, 2, 2))
    O, E = rng.uniform(10, 500, (n, 2)), rng.uniform(10, 500, (n, 2))
    plots = [np.arange(p * per_plot, (p + 1) * per_plot) for p in range(n_plots)]
    return pt.PlotSweeps(D, O, E, plots)


def test_the_tour_works_every_line_once_and_costs_what_the_evaluator_says(graph):
    sw = _sweeps(graph)
    seq = pt.improve(sw, pt.nearest_neighbour(sw))
    tour = [t for s in seq for t in sw.routes[int(s)]]
    assert sorted(j for j, _ in tour) == list(range(graph.n_lines))
    assert tour == pt.plot_tour(graph, 0)
    plan = Plan.from_lists([tour] + [[] for _ in range(graph.n_vehicles - 1)])
    validate(graph, plan)
    assert sw.cost(seq) == pytest.approx(evaluate(graph, plan, "distance").distance_m, abs=1e-6)
    # each sweep and its reverse work the same lines, the reverse from the other end
    for v, r in enumerate(sw.routes):
        assert sw.routes[v ^ 2] == [(j, 1 - e) for j, e in reversed(r)]


def test_the_tour_is_shorter_than_the_greedy_by_whole_plots(graph):
    greedy = plot_greedy_routes(graph, "distance")
    tour = pt.plot_tour(graph, 0)
    one = Plan.from_lists([tour] + [[] for _ in range(graph.n_vehicles - 1)])
    assert evaluate(graph, one, "distance").distance_m < evaluate(graph, Plan.from_lists(greedy), "distance").distance_m


@pytest.mark.parametrize("seed", range(3))
def test_the_sweep_choice_is_the_best_of_every_choice(seed):
    sw = _random_sweeps(seed, n_plots=4)
    order = np.random.default_rng(seed).permutation(4) * 4
    chosen = pt.choose_sweeps(sw, order)
    best = min(sw.cost(order + np.array(v)) for v in itertools.product(range(4), repeat=4))
    assert sw.cost(chosen) == pytest.approx(best)
    assert sorted(chosen // 4) == list(range(4))


@pytest.mark.parametrize("seed", range(3))
def test_two_opt_stops_where_no_reversal_improves(seed):
    sw = _random_sweeps(seed)
    seq, _ = pt.two_opt(sw, pt.nearest_neighbour(sw))
    c = sw.cost(seq)
    n = len(seq)
    for i in range(n):
        for j in range(i, n):
            cand = np.concatenate([seq[:i], seq[i : j + 1][::-1] ^ 2, seq[j + 1 :]])
            assert sw.cost(cand) >= c - 1e-6


@pytest.mark.parametrize("seed", range(3))
def test_or_opt_stops_where_no_move_of_a_stretch_improves(seed):
    sw = _random_sweeps(seed)
    seq, _ = pt.or_opt(sw, pt.nearest_neighbour(sw))
    c = sw.cost(seq)
    n = len(seq)
    for length in range(1, pt.OR_OPT_MAX + 1):
        for i in range(n - length + 1):
            piece, rest = seq[i : i + length], np.concatenate([seq[:i], seq[i + length :]])
            for p in (piece, piece[::-1] ^ 2):
                for q in range(len(rest) + 1):
                    assert sw.cost(np.concatenate([rest[:q], p, rest[q:]])) >= c - 1e-6


def test_improve_never_lengthens_the_tour():
    for seed in range(5):
        sw = _random_sweeps(seed, n_plots=8)
        start = pt.nearest_neighbour(sw)
        assert sw.cost(pt.improve(sw, start)) <= sw.cost(start) + 1e-9


@pytest.mark.parametrize("objective", ("distance", "time", "fuel"))
def test_the_tour_starts_are_valid_plans_and_lead_the_large_farm_start(graph, objective, monkeypatch):
    starts = ls.tour_starts(graph, objective)
    assert len(starts) >= graph.n_vehicles  # the whole tour for each vehicle (one yard)
    for routes in starts:
        validate(graph, Plan.from_lists(routes))
    monkeypatch.setattr(ls, "GRANULAR_MIN_LINES", 10)
    start = ls.large_farm_start(graph, objective)
    value = evaluate(graph, Plan.from_lists(start), objective).objective(objective)
    assert value <= min(evaluate(graph, Plan.from_lists(r), objective).objective(objective) for r in starts) + 1e-9
    if objective == "time":  # the balanced split of the tour over several vehicles
        assert sum(1 for r in start if r) > 1
