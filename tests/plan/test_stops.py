"""Service stops and day breaks: the split against brute force, the drive against hand sums,
and every solver's plans drivable with tanks and shifts."""

from __future__ import annotations

import itertools
from dataclasses import replace

import numpy as np
import pytest

from farmroute.plan.evaluate import evaluate
from farmroute.plan.plan import Plan, PlanError
from farmroute.plan.stops import Infeasible, _options, place_stops, simulate, split_route
from farmroute.problem.task_graph import Resources, TaskGraph, Vehicle
from farmroute.solvers import solve
from farmroute.solvers.stop import MaxIterations, MaxRuntime
from tests.conftest import plane_graph


def tank_graph(n: int, m: int, seed: int, material="apply", cap=None, shift=None, n_points=2) -> TaskGraph:
    """A plane instance (straight-line distances) with tanks at ``n_points`` service points."""
    rng = np.random.default_rng(seed)
    ends = rng.uniform(0, 1000, size=(n, 2, 2))
    home = rng.uniform(0, 1000, size=(m, 2))
    pts = rng.uniform(0, 1000, size=(n_points, 2))
    vehicles = tuple(Vehicle(f"V{k}", 2.0 + k * 0.3, 5.0, 0.01, 0.006, (0.0, 0.0), (0.0, 0.0)) for k in range(m))
    g = plane_graph(ends, home, home, vehicles)
    demand = rng.uniform(50, 120, n)
    dist = lambda a, b: np.linalg.norm(a[..., None, :] - b, axis=-1)  # noqa: E731
    res = Resources(
        material=material,
        unit="L",
        rate_per_m2=0.0,
        demand=demand,
        capacity=np.full(m, 250.0 if cap is None else cap),
        shift_s=np.full(m, np.inf if shift is None else shift),
        service_s=300.0,
        idle_fuel_lps=np.full(m, 0.001),
        points_lonlat=np.zeros((n_points, 2)),
        to_point_m=dist(ends, pts),  # (n, 2, P)
        from_point_m=dist(ends, pts).transpose(2, 0, 1),
        start_to_point_m=dist(home, pts),
        point_to_end_m=dist(home, pts),
    )
    return replace(g, resources=res)


def brute_force(g: TaskGraph, k: int, route, objective: str) -> float:
    """The best value over every placement of stops and breaks (each driven by the simulator)."""
    n = len(route)
    per_gap = [_options(g, k, gap, n, g.resources.material) for gap in range(n + 1)]
    best = np.inf
    others = [[] for _ in range(g.n_vehicles)]
    for choice in itertools.product(*per_gap):
        stops = [(gap, kind, p) for gap, (kind, p) in enumerate(choice) if kind != "none"]
        routes = [list(r) for r in others]
        routes[k] = list(route)
        all_stops = [[] for _ in range(g.n_vehicles)]
        all_stops[k] = stops
        plan = Plan.from_lists(routes).with_stops(all_stops)
        d = simulate(g, plan)[k]
        if d.violations:
            continue
        v = {"distance": d.transfer_m, "time": d.time_s, "fuel": d.fuel_l}[objective]
        best = min(best, v)
    return best


@pytest.mark.parametrize("material", ["apply", "collect"])
@pytest.mark.parametrize("seed", range(4))
def test_split_is_optimal_against_brute_force(material, seed):
    rng = np.random.default_rng(100 + seed)
    shift = [None, 2400.0][seed % 2]  # days: 40 min, so that breaks are needed
    g = tank_graph(4, 1, seed, material=material, shift=shift)
    route = [(int(i), int(rng.integers(2))) for i in rng.permutation(4)]
    for objective in ("distance", "time", "fuel"):
        want = brute_force(g, 0, route, objective)
        try:
            stops, got = split_route(g, 0, route, objective)
        except Infeasible:
            assert not np.isfinite(want)
            continue
        assert got == pytest.approx(want, rel=1e-9, abs=1e-6), objective
        plan = Plan.from_lists([route]).with_stops([stops])
        d = simulate(g, plan)[0]
        assert not d.violations
        assert {"distance": d.transfer_m, "time": d.time_s, "fuel": d.fuel_l}[objective] == pytest.approx(got)


def test_a_stop_costs_its_detour_service_and_idling():
    g = tank_graph(2, 1, 7, cap=130.0, n_points=1)  # two tasks of 50..120 L do not fit one tank
    r = g.resources
    assert r.demand.sum() > 130.0
    route = [(0, 0), (1, 1)]
    stops, _ = split_route(g, 0, route, "distance")
    assert [s.kind for s in stops] == ["service"] and stops[0].before == 1
    d = simulate(g, Plan.from_lists([route]).with_stops([stops]))[0]
    leg = r.to_point_m[0, 1, 0] + r.from_point_m[0, 1, 1]  # exit of task 0 (side 1) -> point -> task 1 at 1
    by_hand = g.O[0, 0, 0] + leg + g.E[0, 1, 0]
    assert d.transfer_m == pytest.approx(by_hand)
    v = g.vehicles[0]
    t = by_hand / v.transfer_speed_mps + g.length_m.sum() / v.work_speed_mps + r.service_s
    assert d.time_s == pytest.approx(t)
    fuel = v.transfer_fuel_lps * by_hand / v.transfer_speed_mps + v.work_fuel_lps * g.length_m.sum() / v.work_speed_mps
    assert d.fuel_l == pytest.approx(fuel + r.idle_fuel_lps[0] * r.service_s)
    assert d.stops == 1 and d.material == pytest.approx(r.demand.sum())


def test_days_count_whole_shifts_and_levels_carry_over():
    g = tank_graph(5, 1, 3, shift=1800.0, cap=10_000.0)
    route = [(i, 0) for i in range(5)]
    stops, value = split_route(g, 0, route, "time")
    d = simulate(g, Plan.from_lists([route]).with_stops([stops]))[0]
    assert d.days >= 2 and not d.violations
    last_day = [s for s in d.segments if s.day == d.days]
    assert d.time_s == pytest.approx((d.days - 1) * 1800.0 + last_day[-1].end_s) == pytest.approx(value)
    for day in range(1, d.days + 1):
        segs = [s for s in d.segments if s.day == day]
        assert segs[0].start_s == 0.0 and segs[-1].end_s <= 1800.0 + 1e-6
        assert segs[0].frm == "start" and segs[-1].to == "end"


def test_collect_unloads_before_its_end():
    g = tank_graph(3, 1, 5, material="collect", cap=1000.0, n_points=1)
    route = [(0, 0), (1, 0), (2, 0)]
    stops, _ = split_route(g, 0, route, "distance")
    assert stops[-1].before == 3 and stops[-1].kind == "service"
    bad = Plan.from_lists([route]).with_stops([()])
    assert any("unloads" in v for v in simulate(g, bad)[0].violations)


def test_violations_and_bad_stops_are_reported():
    g = tank_graph(3, 1, 2, cap=130.0)
    route = [(0, 0), (1, 0), (2, 0)]
    d = simulate(g, Plan.from_lists([route]).with_stops([()]))[0]
    assert any("runs out" in v for v in d.violations)
    with pytest.raises(PlanError):
        simulate(g, Plan.from_lists([route]).with_stops([[(1, "break", -1)]]))  # no shift
    with pytest.raises(PlanError):
        simulate(g, Plan.from_lists([route]).with_stops([[(1, "service", 5)]]))  # no such point
    with pytest.raises(PlanError):
        evaluate(g, Plan.from_lists([route]))  # stops not placed and no objective


@pytest.mark.parametrize("solver", ["greedy", "random", "ls", "oga", "ga", "ortools", "pyvrp", "jpds", "auto"])
def test_every_solver_plans_drivable_routes_with_tanks_and_days(solver):
    g = tank_graph(10, 2, 11, cap=300.0, shift=3000.0)
    for objective in ("distance", "time"):
        res = solve(g, objective, MaxRuntime(0.3), seed=1, solver=solver)
        ev = evaluate(g, res.plan)
        assert res.plan.stops is not None and not ev.use.violations
        assert ev.use.stops.sum() >= 1  # 10 tasks of 50..120 L in two 300 L tanks
        # the stops are the best for the sequence (placing them again changes nothing)
        again = place_stops(g, res.plan.without_stops(), objective)
        assert evaluate(g, again).objective(objective) == pytest.approx(ev.objective(objective))


def all_plans(n: int, m: int):
    """Every plan: each order of the tasks with entrances, cut into m routes."""
    for perm in itertools.permutations(range(n)):
        for ents in itertools.product((0, 1), repeat=n):
            seq = list(zip(perm, ents))
            for cuts in itertools.combinations_with_replacement(range(n + 1), m - 1):
                bounds = [0, *cuts, n]
                yield [seq[a:b] for a, b in zip(bounds[:-1], bounds[1:])]


def best_by_brute_force(g: TaskGraph, objective: str) -> float:
    best = np.inf
    for routes in all_plans(g.n_lines, g.n_vehicles):
        vals = []
        for k, r in enumerate(routes):
            try:
                vals.append(split_route(g, k, r, objective)[1])
            except Infeasible:
                vals.append(np.inf)
        best = min(best, max(vals) if objective == "time" else sum(vals))
    return best


@pytest.mark.parametrize("seed", range(3))
def test_ls_with_tanks_and_days_equals_brute_force(seed):
    g = tank_graph(4, 2, 40 + seed, cap=200.0, shift=[None, 2400.0, 1800.0][seed])
    for objective in ("distance", "time", "fuel"):
        want = best_by_brute_force(g, objective)
        # a count of iterations, not seconds: the same search on a loaded machine (0.6 s missed
        # the optimum of seed 2 under load)
        res = solve(g, objective, MaxIterations(10), seed=seed, solver="ls")
        got = evaluate(g, res.plan).objective(objective)
        assert got == pytest.approx(want, rel=1e-6), (objective, got, want)


def test_a_first_task_that_waits_for_days_starts_on_its_day():
    """A generated farm whose vehicle's first task is a round waiting for another vehicle's lines
    that end days later (on its working clock): it sets off on that day, every day fits."""
    from farmroute.scenarios.generator import ScenarioSpec, scenario_texts

    g = scenario_texts(7, 3, ScenarioSpec(headland="last", capacity="apply"))[2].graph
    for objective in ("distance", "time"):
        res = solve(g, objective, MaxRuntime(1.0), seed=0, solver="ls")
        ev = evaluate(g, res.plan)
        assert not ev.use.violations and ev.use.days.max() >= 1


def test_a_round_released_late_in_the_day_waits_for_the_next_day():
    """Vehicle V0's only task is a round waiting for V1's two lines; the shift is long enough to
    work the round after the release but not to drive home after it: V0 sets off on day 2."""
    g0 = tank_graph(3, 2, 21, cap=10_000.0)
    g0 = replace(g0, task_kind=("line", "line", "headland"), headland="last")
    lines = Plan.from_lists([[], [(0, 0), (1, 0)]]).with_stops([[], []])
    release = simulate(g0, lines)[1].segments[-2].end_s  # V1's last line ends (before its drive home)
    v0 = g0.vehicles[0]
    work2, home2 = g0.length_m[2] / v0.work_speed_mps, g0.E[0, 2, 1] / v0.transfer_speed_mps
    shift = release + work2 + 0.5 * home2  # the round fits after the release, the drive home does not
    res = replace(g0.resources, shift_s=np.full(2, max(shift, release + g0.E[1, 1, 1] / 5.0 + 1.0)))
    g = replace(g0, resources=res)
    plan = place_stops(g, Plan.from_lists([[(2, 0)], [(0, 0), (1, 0)]]), "time")
    d = simulate(g, plan)
    assert not d[0].violations and not d[1].violations
    assert d[0].days == 2 and d[1].days == 1
    assert [s.day for s in d[0].segments if s.kind == "work"] == [2]


def test_a_collecting_vehicle_that_ends_its_day_full_unloads_the_next_morning():
    """The last task ends so late that unloading and driving home no longer fit the day, but
    driving home does: the vehicle goes home full and, the next day, drives out to a service
    point, unloads and goes back to its end (a break_service after the last task). Before,
    no placement existed (the split raised Infeasible)."""
    from dataclasses import replace

    g0 = tank_graph(1, 1, seed=5, material="collect")
    route = [(0, 0)]
    long = replace(g0, resources=replace(g0.resources, shift_s=np.array([1e9])))
    d = simulate(long, Plan.from_lists([route]).with_stops([split_route(long, 0, route, "time")[0]]))[0]
    work_end = next(s.end_s for s in d.segments if s.kind == "work")
    r, vf = g0.resources, g0.transfer_speed_mps[0]
    home_s = g0.E[0, 0, 1] / vf
    unload_s = min(r.to_point_m[0, 1, p] + r.point_to_end_m[0, p] for p in range(r.n_points)) / vf + r.service_s
    assert unload_s > home_s + 60
    shift = work_end + home_s + 30  # home fits, the unloading on the way does not
    g = replace(g0, resources=replace(g0.resources, shift_s=np.array([shift])))
    stops, _ = split_route(g, 0, route, "time")
    assert [s.kind for s in stops] == ["break_service"] and stops[0].before == 1
    drive = simulate(g, Plan.from_lists([route]).with_stops([stops]))[0]
    assert not drive.violations and drive.days == 2 and drive.stops == 1
    assert [s.kind for s in drive.segments][-3:] == ["out", "serve", "service"] and drive.segments[-1].to == "end"
    assert drive.segments[-1].level == 0.0


@pytest.mark.parametrize("seed", range(3))
def test_routes_go_to_the_vehicles_that_suit_them_as_brute_force_says(seed):
    """assign_routes with exact splits = the best of every way to give the routes to vehicles
    (tanks of 120, 250 and 600 L, different shifts), for each objective; never worse than the
    plan as it came."""
    from farmroute.plan.stops import LABEL_CAP, assign_routes

    g = tank_graph(6, 3, 40 + seed, cap=0.0, shift=None)
    r = g.resources
    g = replace(g, resources=replace(r, capacity=np.array([120.0, 250.0, 600.0]), shift_s=np.array([9e3, 4e3, 6e3])))
    rng = np.random.default_rng(seed)
    order = [(int(i), int(rng.integers(2))) for i in rng.permutation(6)]
    plan = Plan.from_lists([order[:1], order[1:3], order[3:]])
    for objective in ("distance", "fuel", "time"):
        best = np.inf
        for perm in itertools.permutations(range(3)):
            routes = [plan.routes[perm[k]] for k in range(3)]
            try:
                p = place_stops(g, Plan.from_lists(routes), objective)
            except Infeasible:
                continue
            ev = evaluate(g, p)
            if not ev.use.violations:
                best = min(best, ev.objective(objective))
        got = assign_routes(g, plan, objective, labels=LABEL_CAP)
        assert evaluate(g, got).objective(objective) == pytest.approx(best, rel=1e-9)
        fast = assign_routes(g, plan, objective)
        asis = evaluate(g, place_stops(g, plan, objective)).objective(objective)
        assert evaluate(g, fast).objective(objective) <= asis + 1e-9
    kept = assign_routes(g, plan, "distance", keep=frozenset({0, 1}))  # only vehicle 2 is free: nothing moves
    assert kept.routes == plan.routes
