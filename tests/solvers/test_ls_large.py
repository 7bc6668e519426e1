"""ls on large farms (issue 19): the vectorised relocation against brute force, the granular
relocations and exchanges against the cost of the plan they make, several moves per scan, the
the balanced split of a tour against every split, and auto's hand-over to ls. The size
thresholds are lowered so that small farms take the large farms' paths."""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pytest

import farmroute.solvers.jpds as jpds
import farmroute.solvers.ls as ls
from farmroute.plan.evaluate import evaluate
from farmroute.plan.plan import Plan, validate
from farmroute.problem.task_graph import derived_times
from farmroute.solvers.ls_granular import best_relocations, exchanges, flat_routes, two_opt_moves
from farmroute.solvers.split import split_tour
from farmroute.solvers.stop import MaxRuntime
from tests.conftest import large_farm_problem

OBJECTIVES = ("distance", "time", "fuel")


@pytest.fixture(scope="module")
def farm(tmp_path_factory):
    g = large_farm_problem(tmp_path_factory.mktemp("farm"), 6, 24.0, 3, seed=4).graph
    timed = dataclasses.replace(g, times=derived_times(g))  # one profile per transfer speed
    assert timed.travel.n_profiles > 1
    return g, timed


def _random_routes(g, rng, empty_one=False):
    lines = rng.permutation(g.n_lines)
    cuts = np.sort(rng.integers(0, g.n_lines + 1, g.n_vehicles - 1))
    routes = [[(int(x), int(rng.integers(2))) for x in part] for part in np.split(lines, cuts)]
    if empty_one:
        routes[0], routes[-1] = [], routes[-1] + routes[0]
    return routes


def _all_relocations(rs):
    """Every relocation of a stretch of 1-3 lines (either way round) and the cost it leads to."""
    for ka in range(rs.m):
        na, lock = len(rs.lines[ka]), rs._lock(ka)
        for L in range(1, min(3, na - lock) + 1):
            for p in range(lock, na - L + 1):
                for kb in range(rs.m):
                    n_t = len(rs.lines[kb]) - (L if kb == ka else 0)
                    lock_b = rs._lock(ka) if kb == ka else rs._lock(kb)
                    for u in range(lock_b, n_t + 1):
                        for rev in (False, True):
                            snap = rs.snapshot()
                            rs._apply_relocate((ka, p, L, kb, u, rev))
                            yield rs.cost()
                            rs.restore(snap)


@pytest.mark.parametrize("objective", OBJECTIVES)
def test_relocate_applies_the_best_relocation_there_is(farm, objective):
    g, timed = farm
    rng = np.random.default_rng(3)
    for graph in (g, timed):
        for trial in range(2):
            routes = _random_routes(graph, rng, empty_one=trial == 1)
            fixed = {1: routes[1][0]} if routes[1] else None
            rs = ls.RouteSearch(graph, objective, routes, fixed)
            base = rs.cost()
            best = min(_all_relocations(rs))
            assert rs.relocate() == (best < base - ls.EPS)
            assert rs.cost() == pytest.approx(min(best, base), rel=1e-12, abs=1e-9)


@pytest.mark.parametrize("objective", ["time"])  # the makespan's scan (distance and fuel go route by route)
def test_relocations_into_every_other_route_at_once_are_bitwise_those_route_by_route(farm, objective):
    """The makespan's relocation scan prices every other route in one array
    (``_other_routes_costs``): the same forwards, reversed and objective values, bit for bit, as
    one route at a time — untimed and on several speed profiles, with a forced first task and
    an empty route."""
    rng = np.random.default_rng(11)
    checked = 0
    for g in farm:
        routes = _random_routes(g, rng, empty_one=True)
        first = {1: routes[1][0]} if routes[1] else None
        for fixed in (None, first):
            rs = ls.RouteSearch(g, objective, routes, fixed)
            slots = rs._slots()
            for ka in range(rs.m):
                lock, na = rs._lock(ka), len(rs.lines[ka])
                for L in range(1, min(3, na - lock) + 1):
                    st = rs._stretches(ka, L, lock)
                    flat = rs._other_routes_costs(ka, L, st, slots[ka])
                    for kb in set(range(rs.m)) - {ka}:
                        one = rs._relocation_costs(ka, kb, L, st)
                        assert all(np.array_equal(a, b) for a, b in zip(flat[kb], one))
                        checked += 1
    assert checked >= 30


@pytest.mark.parametrize("objective", OBJECTIVES)
def test_granular_relocations_and_exchanges_cost_what_they_make(farm, objective, monkeypatch):
    monkeypatch.setattr(ls, "GRANULAR_MIN_LINES", 0)
    g, timed = farm
    rng = np.random.default_rng(5)
    for graph in (g, timed):
        routes = _random_routes(graph, rng)
        rs = ls.RouteSearch(graph, objective, routes, {0: routes[0][0]})
        assert rs.near is not None
        flat = flat_routes(rs)
        for ka in range(rs.m):
            for L in (1, 2, 3):
                lock = rs._lock(ka)
                if L > len(rs.lines[ka]) - lock:
                    continue
                st = rs._stretches(ka, L, lock)
                value, rows, kb, u, rev, *_ = best_relocations(rs, ka, L, st, flat)
                for j in rng.choice(len(value), 12):
                    if not np.isfinite(value[j]):
                        continue
                    snap = rs.snapshot()
                    rs._apply_relocate((ka, int(st["p"][rows[j]]), L, int(kb[j]), int(u[j]), bool(rev[j])))
                    assert rs.cost() == pytest.approx(value[j], rel=1e-12)
                    rs.restore(snap)
        for value_j, action, _, _ in two_opt_moves(rs, flat, np.inf, kept=40):
            snap = rs.snapshot()
            assert rs._reverse_lines(action)
            assert rs.cost() == pytest.approx(value_j, rel=1e-12)
            rs.restore(snap)
        value, ka, kb, p, q, eA, eB, *_ = exchanges(rs, flat)
        assert len(value) and not (p[ka == 0] == 0).any()  # the forced first task stays
        for j in rng.choice(len(value), 30):
            snap = rs.snapshot()
            rs._apply_exchange((int(ka[j]), int(kb[j]), int(p[j]), int(q[j]), int(eA[j]), int(eB[j])))
            assert rs.cost() == pytest.approx(value[j], rel=1e-12)
            rs.restore(snap)


@pytest.mark.parametrize("objective", OBJECTIVES)
def test_a_large_farms_descent_applies_many_moves_per_scan_and_ends_at_a_valid_plan(farm, objective, monkeypatch):
    monkeypatch.setattr(ls, "GRANULAR_MIN_LINES", 0)
    monkeypatch.setattr(ls, "BATCH_MIN_LINES", 0)
    g, _ = farm
    routes = _random_routes(g, np.random.default_rng(8))
    rs = ls.RouteSearch(g, objective, routes, {2: routes[2][0]})
    applied = []
    apply = rs._relocate_lines

    def counting(action):
        applied.append(action)
        return apply(action)

    rs._relocate_lines = counting
    before = rs.cost()
    assert rs.relocate() and len(applied) > 1  # a random plan: many independent improvements
    assert rs.cost() < before
    assert rs.descend()
    plan = Plan.from_lists(rs.routes())
    validate(g, plan)
    assert plan.routes[2][0] == routes[2][0]
    want = evaluate(g, plan, objective).objective(objective)
    if objective == "time":
        want += rs.tie * float((rs.s * rs.unit).sum())
    assert rs.cost() == pytest.approx(want, rel=1e-9)


def _brute_split(g, tour, order):
    """The least makespan over every way to cut the tour into consecutive stretches for the
    vehicles in ``order`` (a vehicle may take none)."""
    n, best = len(tour), np.inf
    for cuts in itertools.combinations_with_replacement(range(n + 1), len(order) - 1):
        bounds = (0, *cuts, n)
        routes = [[] for _ in range(g.n_vehicles)]
        for k, a, b in zip(order, bounds[:-1], bounds[1:]):
            routes[k] = tour[a:b]
        best = min(best, evaluate(g, Plan.from_lists(routes), "time").makespan_s)
    return best


@pytest.mark.parametrize("timed", (False, True))
def test_the_balanced_split_is_the_best_split_of_the_tour(farm, timed):
    g = farm[1] if timed else farm[0]
    rng = np.random.default_rng(2)
    graph = g.subset(np.sort(rng.permutation(g.n_lines)[:9]), np.arange(g.n_vehicles))  # every split can be tried
    tour = [(int(i), int(rng.integers(2))) for i in rng.permutation(9)]
    for order in ([0, 1, 2], [2, 0, 1]):
        routes = split_tour(graph, tour, order)
        assert [t for k in order for t in routes[k]] == tour
        got = evaluate(graph, Plan.from_lists(routes), "time").makespan_s
        assert got == pytest.approx(_brute_split(graph, tour, order), rel=1e-6)


def test_auto_plans_a_large_farm_with_ls_records_it_and_loads_no_network(farm, monkeypatch):
    monkeypatch.setattr(jpds, "AUTO_LS_FROM_LINES", 10)
    g, _ = farm

    def no_network(*args, **kwargs):
        raise AssertionError("auto loaded the network for a large farm")

    monkeypatch.setattr(jpds, "load_for", no_network)
    monkeypatch.setattr(jpds, "_load_checked", no_network)
    jpds._prepare_auto(g, "time")
    stop = MaxRuntime(0.5)
    stop.start()
    res = jpds.solve_auto(g, "time", stop, seed=0)
    validate(g, res.plan)
    assert res.fallback is None and res.stats.details["auto"] == jpds.LARGE_FARM_CHOICE
    start = Plan.from_lists(ls.large_farm_start(g, "time"))  # ls's search ran from ls's start
    assert res.stats.convergence and evaluate(g, res.plan, "time").makespan_s < evaluate(g, start, "time").makespan_s
