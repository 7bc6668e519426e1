"""OGA operators on hand-made chromosomes, ls against brute force, every solver on random instances."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from farmroute.cli import app
from farmroute.plan.evaluate import evaluate, evaluate_population
from farmroute.plan.plan import Plan, validate
from farmroute.plan.result import SolveResult
from farmroute.problem.task_graph import TaskGraph
from farmroute.solvers import available, solve
from farmroute.solvers.oga import OGA, OGAParams, _Population
from farmroute.solvers.stop import MaxIterations, MaxRuntime
from tests.conftest import SAMPLES
from tests.plan.test_plan import all_plans, random_graph

runner = CliRunner()


def with_plots(g: TaskGraph, plots) -> TaskGraph:
    import dataclasses

    return dataclasses.replace(g, line_plot=tuple(plots))


def oga(g, objective="distance", seed=0, **kw):
    return OGA(g, objective, OGAParams(**kw), seed)


def lines_of(child):
    return sorted(i for r in child for i, _ in r)


# ------------------------------------------------------------------ OGA operators


def test_sorting_gives_back_and_forth_per_plot_run():
    g = with_plots(random_graph(8, 1), ["A"] * 4 + ["B"] * 4)
    o = oga(g)
    child = [[(3, 1), (0, 0), (2, 0), (1, 1), (6, 0), (7, 1), (4, 1)]]
    o.sorting(child)
    # run A (3, 0, 2, 1) sorted, alternating from the run's first entrance 1; then run B from 0
    assert child == [[(0, 1), (1, 0), (2, 1), (3, 0), (4, 0), (6, 1), (7, 0)]]


def test_sorting_keeps_separate_runs_of_one_plot():
    g = with_plots(random_graph(6, 1), ["A", "A", "B", "B", "A", "A"])
    o = oga(g)
    child = [[(1, 0), (0, 0), (3, 1), (2, 1), (5, 1), (4, 0)]]
    o.sorting(child)
    assert child == [[(0, 0), (1, 1), (2, 1), (3, 0), (4, 1), (5, 0)]]


def test_crossover_keeps_every_line_exactly_once():
    g = random_graph(30, 4)
    o = oga(g, seed=3)
    pop = _Population(*__import__("farmroute.solvers.random", fromlist=["x"]).random_arrays(g, o.rng, 20), 4)
    for _t in range(200):
        a, b = o.rng.integers(20, size=2)
        child = o.crossover(pop.routes(int(a)), pop.routes(int(b)))
        assert len(child) == 4
        assert lines_of(child) == list(range(30))


def test_crossover_takes_whole_routes_from_the_parents():
    g = random_graph(6, 2)
    o = oga(g, seed=1)
    a = [[(0, 0), (1, 1), (2, 0)], [(3, 1), (4, 0), (5, 1)]]
    b = [[(5, 0), (4, 1)], [(0, 1), (1, 0), (2, 1), (3, 0)]]
    for _ in range(50):
        child = o.crossover(a, b)
        assert lines_of(child) == list(range(6))
        # each vehicle's route is its route in one parent, order preserved (less lines the other
        # vehicle took, plus missing lines inserted at random places)
        for k in range(2):
            assert any(
                [x for x in child[k] if x in p[k]] == [x for x in p[k] if x in child[k]]
                and len([x for x in child[k] if x in p[k]]) >= len(child[k]) - 3
                for p in (a, b)
            )


def test_move_exchange_inversion_reversal():
    g = random_graph(9, 3)
    o = oga(g, seed=2)
    base = [[(0, 0), (1, 1), (2, 0)], [(3, 1), (4, 0), (5, 1)], [(6, 0), (7, 1), (8, 0)]]
    c = [list(r) for r in base]
    o.move(c)
    assert lines_of(c) == list(range(9)) and sorted(len(r) for r in c) == [2, 3, 4]
    c = [list(r) for r in base]
    o.exchange(c)
    assert lines_of(c) == list(range(9)) and [len(r) for r in c] == [3, 3, 3]
    assert sum(x != y for r, s in zip(c, base) for x, y in zip(r, s)) <= 3  # one element per vehicle
    c = [list(r) for r in base]
    o.inversion(c)
    changed = [k for k in range(3) if c[k] != base[k]]
    assert len(changed) == 1
    k = changed[0]
    assert all(e == 1 - base[k][0][1] for _, e in c[k])
    c = [list(r) for r in base]
    o.reversal(c)
    k = next(k for k in range(3) if c[k] != base[k])
    diff = [p for p in range(3) if c[k][p] != base[k][p]]
    lo, hi = diff[0], diff[-1]
    assert c[k][lo : hi + 1] == base[k][lo : hi + 1][::-1]  # entrances travel with their lines, unflipped


def test_greedy_entrances_pick_the_nearer_entrance():
    g = random_graph(12, 3, seed=5)
    o = oga(g, seed=0)
    from farmroute.solvers.random import random_arrays

    pop = _Population(*random_arrays(g, o.rng, 10), 3)
    o.greedy_entrances(pop, np.arange(10))
    for p in range(10):
        for k, route in enumerate(pop.routes(p)):
            prev = None
            for i, e in route:
                cost = g.O[k, i] if prev is None else g.D[prev[0], i, 1 - prev[1]]
                assert cost[e] <= cost[1 - e]
                prev = (i, e)


@pytest.mark.parametrize("ordered", [True, False])
def test_elitism_never_loses_the_best(ordered):
    g = random_graph(25, 3, seed=7)
    plan, curve = oga(g, "time", seed=4, population=30, generations=40, ordered=ordered).run(MaxRuntime(60))
    assert all(b <= a + 1e-9 for a, b in zip(curve, curve[1:]))
    assert evaluate(g, plan).makespan_s == pytest.approx(curve[-1])
    assert curve[-1] < curve[0]


def test_oga_beats_ga_and_random_on_a_farm(synthetic_problem):
    g = synthetic_problem.graph
    res = {}
    for name, ordered in (("oga", True), ("ga", False)):
        plan, _ = OGA(g, "distance", OGAParams(60, 60, ordered=ordered), 0).run(MaxRuntime(60))
        res[name] = evaluate(g, plan).distance_m
    rnd = min(evaluate(g, solve(g, "distance", seed=s, solver="random").plan).distance_m for s in range(30))
    assert res["oga"] < res["ga"] < rnd


# ------------------------------------------------------------------ ls against brute force


def brute_force(g, objective):
    """The best objective over every plan (orders × entrances × splits), enumerated in numpy."""
    import itertools

    n, m = g.n_lines, g.n_vehicles
    perms = np.array(list(itertools.permutations(range(n))))
    ents = np.array(list(itertools.product((0, 1), repeat=n)))
    cuts = np.array(list(itertools.combinations_with_replacement(range(n + 1), m - 1)), dtype=int)
    cuts = cuts.reshape(len(cuts), m - 1)
    veh = (np.arange(n)[None, :, None] >= cuts[:, None, :]).sum(axis=2)  # (C, n)
    best = np.inf
    for v in veh:
        order = np.repeat(perms, len(ents), axis=0)
        ent = np.tile(ents, (len(perms), 1))
        pe = evaluate_population(g, order, ent, np.broadcast_to(v, order.shape))
        best = min(best, float(pe.objective(objective).min()))
    return best


def test_brute_force_enumerates_every_plan():
    g = random_graph(3, 2, seed=0)
    want = min(evaluate(g, Plan.from_lists(r)).makespan_s for r in all_plans(3, 2))
    assert brute_force(g, "time") == pytest.approx(want)


@pytest.mark.parametrize("n, m, seed", [(3, 2, 0), (4, 2, 1), (5, 2, 2), (5, 1, 3), (4, 3, 4)])
@pytest.mark.parametrize("objective", ["distance", "time", "fuel"])
def test_ls_finds_the_optimum_on_tiny_instances(n, m, seed, objective):
    g = random_graph(n, m, seed=seed)
    plan = solve(g, objective, stop=MaxRuntime(0.4), seed=0, solver="ls").plan
    assert evaluate(g, plan).objective(objective) == pytest.approx(brute_force(g, objective), rel=1e-9)


def test_ls_finds_the_optimum_with_six_lines():
    g = random_graph(6, 2, seed=11)
    for objective in ("distance", "time", "fuel"):
        plan = solve(g, objective, stop=MaxRuntime(1.0), seed=0, solver="ls").plan
        assert evaluate(g, plan).objective(objective) == pytest.approx(brute_force(g, objective), rel=1e-9)


# ------------------------------------------------------------------ every solver

FAST = {
    "oga": MaxIterations(3),
    "ga": MaxIterations(3),
    "ls": MaxRuntime(0.1),
    "ortools": MaxRuntime(0.3),
    "pyvrp": MaxRuntime(0.3),
    "jpds": MaxIterations(3),
    "auto": MaxRuntime(0.1),
}


@pytest.mark.parametrize("n, m", [(1, 1), (1, 3), (2, 6), (17, 4), (80, 6), (300, 2)])
def test_every_solver_returns_a_valid_plan(n, m):
    g = random_graph(n, m, seed=n * 7 + m)
    for name in available():  # ortools included: the test extra installs OR-Tools
        for objective in ("distance", "time", "fuel"):
            stop = FAST.get(name, MaxRuntime(1.0))
            stop = type(stop)(*([stop.seconds] if hasattr(stop, "seconds") else [stop.iterations]))
            res = solve(g, objective, stop=stop, seed=1, solver=name)
            validate(g, res.plan)
            # (OR-Tools or PyVRP at 0.3 s on 300 lines may legitimately find nothing: a recorded fallback)
            assert res.fallback is None or (name in ("ortools", "pyvrp") and n >= 300), (name, objective, res.fallback)


@pytest.mark.parametrize(
    "name, stop",
    [
        ("oga", lambda: MaxIterations(8)),
        ("ga", lambda: MaxIterations(8)),
        ("ls", lambda: MaxIterations(15)),
        ("random", lambda: None),
    ],
)
def test_determinism_for_a_fixed_seed(name, stop):
    g = random_graph(40, 3, seed=2)
    a = solve(g, "fuel", stop=stop(), seed=9, solver=name)
    b = solve(g, "fuel", stop=stop(), seed=9, solver=name)
    assert a.plan.routes == b.plan.routes


def test_ls_beats_greedy_and_oga(synthetic_problem):
    g = synthetic_problem.graph
    for objective in ("distance", "time", "fuel"):
        ls = evaluate(g, solve(g, objective, stop=MaxRuntime(0.5), solver="ls").plan).objective(objective)
        gr = evaluate(g, solve(g, objective, solver="greedy").plan).objective(objective)
        og = evaluate(g, solve(g, objective, stop=MaxIterations(10), solver="oga").plan).objective(objective)
        assert ls <= gr + 1e-9 and ls < og


def test_ls_respects_a_forced_first_task():
    from farmroute.solvers.ls import iterated_local_search

    g = random_graph(12, 2, seed=3)
    routes = [[(i, 0) for i in range(6)], [(i, 1) for i in range(6, 12)]]
    out, _ = iterated_local_search(g, "time", routes, MaxRuntime(0.3), 0, fixed_first={0: (0, 0), 1: (6, 1)})
    assert out[0][0] == (0, 0) and out[1][0] == (6, 1)  # line and direction kept
    assert sorted(i for r in out for i, _ in r) == list(range(12))


def test_ortools_model_agrees_with_the_evaluator():
    # the OR-Tools arc costs (line work folded into the outgoing arc, entrance 1 - e on exit)
    # must add up to the evaluator's figures for the plan it returns
    from farmroute.solvers.ortools_solver import SCALE  # the test extra installs OR-Tools

    g = random_graph(10, 3, seed=1)
    for objective in ("distance", "fuel"):
        res = solve(g, objective, stop=MaxRuntime(0.5), solver="ortools")
        arcs = sum(len(r) + 1 for r in res.plan.routes if r)
        value = res.stats.details["ortools_objective"] / SCALE[objective]
        assert value == pytest.approx(evaluate(g, res.plan).objective(objective), abs=arcs / SCALE[objective])
    # on 5 lines it finds the optimum
    g = random_graph(5, 2, seed=2)
    for objective in ("distance", "fuel", "time"):
        plan = solve(g, objective, stop=MaxRuntime(0.5), solver="ortools").plan
        assert evaluate(g, plan).objective(objective) == pytest.approx(brute_force(g, objective), rel=1e-3)


def test_ortools_missing_is_a_clear_message(monkeypatch, tmp_path):
    import builtins

    real = builtins.__import__

    def fake(name, *a, **kw):
        if name.startswith("ortools"):
            raise ImportError(name)
        return real(name, *a, **kw)

    monkeypatch.setattr(builtins, "__import__", fake)
    r = runner.invoke(
        app,
        [
            "plan",
            str(SAMPLES / "synthetic" / "fields.geojson"),
            str(SAMPLES / "synthetic" / "fleet.yaml"),
            "--solver",
            "ortools",
            "--out",
            str(tmp_path / "o"),
        ],
    )
    assert r.exit_code == 2 and "farmroute[ortools]" in r.stderr


# ------------------------------------------------------------------ CLI: compare, --polish, --plot-convergence


def test_compare_cli(tmp_path):
    out = tmp_path / "cmp"
    r = runner.invoke(
        app,
        [
            "compare",
            str(SAMPLES / "synthetic" / "fields.geojson"),
            str(SAMPLES / "synthetic" / "fleet.yaml"),
            "--objective",
            "fuel",
            "--solvers",
            "random,greedy,bogus,ls",
            "--time-limit",
            "0.5",
            "--out",
            str(out),
        ],
    )
    assert r.exit_code == 0, r.stderr
    assert "bogus" in r.stderr and "skipped" in r.stderr
    assert {p.name for p in out.iterdir()} == {"compare.csv", "compare.json", "compare.png"}
    doc = json.loads((out / "compare.json").read_text())
    assert [s["solver"] for s in doc["solvers"]] == ["random", "greedy", "ls"]
    fuel = {s["solver"]: s["totals"]["fuel_l"] for s in doc["solvers"]}
    assert fuel["ls"] <= fuel["greedy"] < fuel["random"]
    for line in ("random", "greedy", "ls"):
        assert line in r.stdout
    r = runner.invoke(
        app,
        [
            "compare",
            str(SAMPLES / "synthetic" / "fields.geojson"),
            str(SAMPLES / "synthetic" / "fleet.yaml"),
            "--solvers",
            "bogus",
            "--out",
            str(tmp_path / "c2"),
        ],
    )
    assert r.exit_code == 2 and "no known solver" in r.stderr
    r = runner.invoke(
        app,
        [
            "compare",
            str(SAMPLES / "synthetic" / "fields.geojson"),
            str(SAMPLES / "synthetic" / "fleet.yaml"),
            "--solvers",
            "greedy,greedy",
            "--out",
            str(tmp_path / "c3"),
        ],
    )
    assert r.exit_code == 0 and "named twice" in r.stderr
    assert len(json.loads((tmp_path / "c3" / "compare.json").read_text())["solvers"]) == 1


def test_plan_polish_and_convergence(tmp_path):
    base = [
        "plan",
        str(SAMPLES / "synthetic" / "fields.geojson"),
        str(SAMPLES / "synthetic" / "fleet.yaml"),
        "--objective",
        "distance",
    ]
    r = runner.invoke(app, base + ["--solver", "random", "--out", str(tmp_path / "a")])
    assert r.exit_code == 0, r.stderr
    r = runner.invoke(
        app, base + ["--solver", "random", "--polish", "--time-limit", "0.5", "--out", str(tmp_path / "b")]
    )
    assert r.exit_code == 0, r.stderr
    a = json.loads((tmp_path / "a" / "summary.json").read_text())
    b = json.loads((tmp_path / "b" / "summary.json").read_text())
    assert b["solver"] == "random+ls"
    assert b["totals"]["transfer_distance_m"] < 0.5 * a["totals"]["transfer_distance_m"]
    r = runner.invoke(
        app, base + ["--solver", "oga", "--time-limit", "1", "--plot-convergence", "--out", str(tmp_path / "c")]
    )
    assert r.exit_code == 0, r.stderr
    assert (tmp_path / "c" / "convergence.png").stat().st_size > 5000
    assert "convergence.png" in r.stderr
    r = runner.invoke(
        app,
        base
        + ["--solver", "greedy", "--polish", "--time-limit", "0.3", "--plot-convergence", "--out", str(tmp_path / "d")],
    )
    assert r.exit_code == 0 and (tmp_path / "d" / "convergence.png").exists()


def test_two_opt_stays_exact_on_an_asymmetric_table():
    # D need not be symmetric (e.g. after replanning); a move must never make the plan worse
    import dataclasses

    from farmroute.solvers.ls import RouteSearch

    rng = np.random.default_rng(0)
    for seed in range(10):
        g = random_graph(7, 1, seed=seed)
        g = dataclasses.replace(g, D=g.D * rng.uniform(0.5, 1.5, g.D.shape))
        rs = RouteSearch(g, "distance", [[(i, int(rng.integers(2))) for i in rng.permutation(7)]])
        before = evaluate(g, Plan.from_lists(rs.routes())).distance_m
        rs.descend()
        after = evaluate(g, Plan.from_lists(rs.routes())).distance_m
        assert after <= before + 1e-9
        assert rs.cost() == pytest.approx(after)


# ------------------------------------------------------------------ forced first tasks (replanning)


def brute_force_fixed(g, objective, fixed: dict):
    """The best objective over every plan whose vehicle k starts with ``fixed[k]`` (line, entrance)."""
    import itertools

    n, m = g.n_lines, g.n_vehicles
    perms = np.array(list(itertools.permutations(range(n))))
    ents = np.array(list(itertools.product((0, 1), repeat=n)))
    order = np.repeat(perms, len(ents), axis=0)
    ent = np.tile(ents, (len(perms), 1))
    best = np.inf
    for cuts in itertools.combinations_with_replacement(range(n + 1), m - 1):
        bounds = (0, *cuts, n)
        ok = np.ones(len(order), dtype=bool)
        for k, (i, e) in fixed.items():
            if bounds[k] == bounds[k + 1]:
                ok[:] = False
            else:
                ok &= (order[:, bounds[k]] == i) & (ent[:, bounds[k]] == e)
        if not ok.any():
            continue
        veh = np.repeat(np.arange(m), np.diff(bounds))
        pe = evaluate_population(g, order[ok], ent[ok], np.broadcast_to(veh, order[ok].shape))
        best = min(best, float(pe.objective(objective).min()))
    return best


@pytest.mark.parametrize(
    "n, m, seed, fixed",
    [(4, 2, 5, {0: (2, 1)}), (5, 2, 6, {1: (0, 0)}), (5, 2, 7, {0: (3, 0), 1: (1, 1)}), (4, 3, 8, {2: (0, 1)})],
)
@pytest.mark.parametrize("objective", ["distance", "time", "fuel"])
def test_ls_finds_the_optimum_with_forced_first_tasks(n, m, seed, fixed, objective):
    g = random_graph(n, m, seed=seed)
    plan = solve(g, objective, stop=MaxRuntime(0.3), seed=0, solver="ls", fixed_first=fixed).plan
    for k, task in fixed.items():
        assert plan.routes[k][0] == task
    assert evaluate(g, plan).objective(objective) == pytest.approx(brute_force_fixed(g, objective, fixed), rel=1e-9)


@pytest.mark.parametrize("n, m", [(3, 3), (17, 4), (60, 5)])
def test_every_solver_keeps_forced_first_tasks(n, m):
    g = random_graph(n, m, seed=n + m)
    fixed = {k: (k * 2 % n, k % 2) for k in range(0, m, 2)}
    from farmroute.solvers.base import able

    assert set(available()) - set(able("fixed_first")) == {"pyvrp"}  # PyVRP cannot fix a first visit
    for name in able("fixed_first"):  # ortools included: the test extra installs OR-Tools
        for objective in ("distance", "time"):
            stop = FAST.get(name, MaxRuntime(1.0))
            stop = type(stop)(*([stop.seconds] if hasattr(stop, "seconds") else [stop.iterations]))
            plan = solve(g, objective, stop=stop, seed=2, solver=name, fixed_first=fixed).plan
            validate(g, plan)
            for k, task in fixed.items():
                assert plan.routes[k][0] == task, (name, k)
    # only forced tasks: nothing left to search
    g1 = random_graph(2, 2, seed=1)
    for name in ("greedy", "random", "oga", "ls"):
        plan = solve(g1, "time", stop=MaxIterations(3), solver=name, fixed_first={0: (1, 0), 1: (0, 1)}).plan
        assert plan.routes == (((1, 0),), ((0, 1),))


def test_a_solver_without_forced_first_tasks_is_refused(monkeypatch):
    from farmroute.solvers import SOLVERS, UnsupportedSolver, supports_fixed_first
    from farmroute.solvers.base import SolverInfo

    available()
    monkeypatch.setitem(
        SOLVERS,
        "plain",
        SolverInfo(
            "plain",
            lambda g, o, stop, seed: SolveResult(
                Plan.from_lists([[(i, 0) for i in range(g.n_lines)]] + [[] for _ in range(g.n_vehicles - 1)])
            ),
            "test",
        ),
    )
    g = random_graph(4, 2)
    assert not supports_fixed_first("plain") and supports_fixed_first("ls")
    validate(g, solve(g, "time", solver="plain").plan)
    with pytest.raises(UnsupportedSolver, match="cannot keep a vehicle's first task"):
        solve(g, "time", solver="plain", fixed_first={1: (2, 0)})


def test_portfolio_chain_zero_is_ls_own_chain():
    """auto's portfolio: chain 0 follows ls's trajectory step for step (same seed, same start),
    and the result is the best chain's plan, no worse than any start."""
    from farmroute.solvers.greedy import greedy_routes
    from farmroute.solvers.ls import iterated_local_search, portfolio_search

    g = random_graph(30, 3, seed=21)
    for objective in ("distance", "time"):
        start = [list(r) for r in greedy_routes(g, objective)]
        other = [list(r) for r in reversed(start)]  # another start: the routes handed round
        _, one = iterated_local_search(g, objective, start, MaxIterations(40), 0)
        routes, st = portfolio_search(g, objective, [start, other], [0, 1], MaxIterations(40))
        chains = st["chains"]
        assert sum(c["iterations"] for c in chains) + 2 == st["iterations"] == 40  # + each chain's descent
        assert all(c["iterations"] > 0 for c in chains)
        plan = Plan.from_lists(routes)
        validate(g, plan)
        value = evaluate(g, plan).objective(objective)
        assert value == pytest.approx(min(c["objective"] for c in chains), rel=1e-4)  # ls adds a tie-break
        for s in (start, other):
            assert value <= evaluate(g, Plan.from_lists(s)).objective(objective) + 1e-6
        # chain 0's best after k of its steps = ls's best after k steps
        k = chains[0]["iterations"]
        ls_k = one["convergence"][k]
        if st["winner"] == 0:
            assert st["convergence"] == one["convergence"][: k + 1]
        assert chains[0]["objective"] == pytest.approx(ls_k, abs=1e-9)


def test_capabilities_are_declared_at_registration_and_checked_in_one_place():
    from farmroute.solvers import UnsupportedSolver
    from farmroute.solvers.base import able, register, supports

    # every built-in solver but pyvrp keeps forced first tasks; only oga/ga take parameters;
    # auto, jpds (its candidates compete with their stops), ls and pyvrp see the tanks and days
    assert able("fixed_first") == sorted(set(available()) - {"pyvrp"})
    assert able("resources") == ["auto", "jpds", "jpds-greedy", "ls", "pyvrp"]
    assert able("params") == ["ga", "oga"]
    assert supports("ls", "progress") and not supports("greedy", "params")
    g = random_graph(4, 2)
    with pytest.raises(UnsupportedSolver, match="does not support solver parameters"):
        solve(g, "time", solver="greedy", params={"population": 3})
    with pytest.raises(ValueError, match="unknown OGA parameter"):
        solve(g, "time", stop=MaxIterations(1), solver="oga", params={"populations": 3})
    with pytest.raises(ValueError, match="declares \\['fixed_first'\\] but its function takes no such keyword"):
        register("broken", "test", capabilities=("fixed_first",))(lambda g, o, stop, seed: None)
    with pytest.raises(ValueError, match="unknown capabilities"):
        register("broken", "test", capabilities=("teleport",))(lambda g, o, stop, seed, teleport=None: None)


def test_stopping_criteria_say_how_much_is_left():
    import time

    from farmroute.solvers.stop import MaxIterations, MaxRuntime, MultipleCriteria, NoImprovement

    t = MaxRuntime(0.2)
    assert t.deadline() == pytest.approx(time.perf_counter() + 0.2, abs=0.05)
    assert 0.7 < t.fraction_remaining() <= 1.0
    time.sleep(0.25)
    assert t.fraction_remaining() == 0.0 and t(0.0)
    it = MaxIterations(4)
    it(0.0)
    assert it.fraction_remaining() == 0.75 and it.deadline() is None
    both = MultipleCriteria([MaxIterations(10), MaxRuntime(100.0)])
    assert both.fraction_remaining() == pytest.approx(1.0, abs=1e-3) and both.deadline() is not None
    assert NoImprovement(3).fraction_remaining() is None
