"""Solvers and outputs on large farms (issue 19), on farms small enough to test quickly with the
size thresholds lowered: the granular greedy, the greedy by whole plots, ls in metres, the
seconds of a leg without travel-time tables, the default budget rule and the maps' large-plan
drawing. Truth: the evaluator, and the derived travel-time tables."""

from __future__ import annotations

import numpy as np
import pytest

import farmroute.solvers.greedy as greedy
import farmroute.solvers.ls as ls
from farmroute.plan.costs import leg_s
from farmroute.plan.evaluate import evaluate
from farmroute.plan.plan import Plan, validate
from farmroute.problem.task_graph import derived_times
from farmroute.scenarios.generator import dump_field, dump_fleet
from farmroute.scenarios.large import large_farm
from farmroute.solvers.budgets import plan_time_limit
from farmroute.solvers.stop import MaxIterations
from tests.conftest import large_farm_problem


@pytest.fixture(scope="module")
def grid(tmp_path_factory):
    problem = large_farm_problem(tmp_path_factory.mktemp("grid"), 9, 24.0, 3, seed=2)
    assert problem.graph.times is None  # the papers' fleet: one speed everywhere
    return problem


OBJECTIVES = ("distance", "time", "fuel")


@pytest.mark.parametrize("objective", OBJECTIVES)
def test_granular_greedy_plans_every_line_once_and_stays_close_to_the_full_greedy(grid, objective, monkeypatch):
    g = grid.graph
    full = evaluate(g, Plan.from_lists(greedy.greedy_routes(g, objective)), objective).objective(objective)
    monkeypatch.setattr(greedy, "GRANULAR_MIN_LINES", 0)
    monkeypatch.setattr(greedy, "NEAR_LINES", 6)
    plan = Plan.from_lists(greedy.greedy_routes(g, objective))
    validate(g, plan)
    assert evaluate(g, plan, objective).objective(objective) <= 1.15 * full


@pytest.mark.parametrize("objective", OBJECTIVES)
def test_the_greedy_by_whole_plots_gives_each_plot_to_one_vehicle(grid, objective):
    g = grid.graph
    plan = Plan.from_lists(greedy.plot_greedy_routes(g, objective))
    validate(g, plan)
    owner: dict = {}
    for k, route in enumerate(plan.routes):
        for i, _ in route:
            owner.setdefault(g.line_plot[i], set()).add(k)
    assert all(len(v) == 1 for v in owner.values())
    forced = {1: (int(np.flatnonzero(np.asarray(g.line_plot) == g.line_plot[-1])[0]), 1)}
    plan = Plan.from_lists(greedy.plot_greedy_routes(g, objective, forced))
    validate(g, plan)
    assert plan.routes[1][0] == forced[1]


def test_ls_starts_from_the_best_of_the_greedy_plans_and_the_plots_tour_on_a_large_farm(grid, monkeypatch):
    g = grid.graph
    monkeypatch.setattr(ls, "GRANULAR_MIN_LINES", 0)
    start = ls.large_farm_start(g, "distance")
    by_line = evaluate(g, Plan.from_lists(greedy.greedy_routes(g, "distance")), "distance").distance_m
    by_plot = evaluate(g, Plan.from_lists(greedy.plot_greedy_routes(g, "distance")), "distance").distance_m
    by_tour = min(evaluate(g, Plan.from_lists(r), "distance").distance_m for r in ls.tour_starts(g, "distance"))
    got = evaluate(g, Plan.from_lists(start), "distance").distance_m
    assert got == pytest.approx(min(by_line, by_plot, by_tour))
    assert got < min(by_line, by_plot)  # the tour of the plots is the best start here


@pytest.mark.parametrize("objective", ("time", "fuel"))
def test_ls_in_metres_costs_its_plans_as_the_evaluator(grid, objective, monkeypatch):
    """A large farm without travel-time tables: ls keeps its legs in metres and each vehicle's
    seconds per metre; its objective is the evaluator's."""
    g = grid.graph
    monkeypatch.setattr(ls, "METRES_MIN_LINES", 0)
    rs = ls.RouteSearch(g, objective, greedy.greedy_routes(g, objective))
    assert np.shares_memory(rs.Dk[0], g.D) and not np.all(rs.unit == 1.0)
    routes = [list(zip(li.tolist(), en.tolist())) for li, en in zip(rs.lines, rs.ents)]
    want = evaluate(g, Plan.from_lists(routes), objective).objective(objective)
    if objective == "time":  # ls's time: the makespan plus a small tie-break on the transfer time
        want += rs.tie * float((rs.s * rs.unit).sum())
    assert rs.cost() == pytest.approx(want, rel=1e-9)
    res = ls.solve_ls(g, objective, MaxIterations(3), seed=0)
    validate(g, res.plan)


def test_leg_seconds_without_tables_are_the_derived_tables_entries(grid):
    g = grid.graph
    tt = derived_times(g)
    rng = np.random.default_rng(0)
    for _ in range(50):
        k, i, j = int(rng.integers(g.n_vehicles)), *map(int, rng.integers(g.n_lines, size=2))
        a, b = map(int, rng.integers(2, size=2))
        assert leg_s(g, k, (i, a), (j, b)) == tt.D_s[tt.profile[k], i, j, a, b]
        assert leg_s(g, k, None, (j, b)) == tt.O_s[k, j, b]
        assert leg_s(g, k, (i, a), None) == tt.E_s[k, i, a]


def test_autos_default_budget_grows_with_the_farm_and_the_others_keep_theirs():
    assert plan_time_limit("auto", 100) == plan_time_limit("auto", 300) == 2.0
    assert plan_time_limit("auto", 900) == pytest.approx(4.1)
    assert plan_time_limit("auto", 4000) == pytest.approx(14.9)
    assert plan_time_limit("auto", 50_000) == 30.0
    assert plan_time_limit("ls", 4000) == plan_time_limit("ls") == 10.0


def test_large_plans_draw_their_maps_in_one_go(tmp_path, monkeypatch):
    """The maps' large-plan drawing (thresholds lowered): one line per vehicle and kind on
    map.html, the arrows as one quiver on map.png; both files are written."""
    import farmroute.plotting.plan_map as plan_map
    import farmroute.plotting.web_map as web_map
    from farmroute.app.plan import plan_field, write_plan_dir

    monkeypatch.setattr(web_map, "WEB_DETAIL_MAX", 5)
    monkeypatch.setattr(plan_map, "ARROWS_ONE_BY_ONE", 5)
    field, fleet = large_farm(4, 24.0, 2, seed=1)
    (tmp_path / "f.geojson").write_text(dump_field(field))
    (tmp_path / "fleet.yaml").write_text(dump_fleet(fleet))
    result = plan_field(tmp_path / "f.geojson", tmp_path / "fleet.yaml", "time", "ls", 0, 0.2)
    out = tmp_path / "p"
    write_plan_dir(result, out, force=False)
    page = (out / "map.html").read_text()
    assert "working segments" in page and "fr-arrow" not in page and "fr-entrance" not in page
    assert (out / "map.png").stat().st_size > 10_000
