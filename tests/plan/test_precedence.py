"""The headland precedence: waits by hand on a tiny instance, deadlocks found and repaired, and
every solver planning with rounds (checked from the timeline alone)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from shapely.geometry import box

from farmroute.plan.evaluate import evaluate
from farmroute.plan.plan import Plan
from farmroute.plan.precedence import Deadlock, Precedence, schedule
from farmroute.plan.timeline import build_timeline
from farmroute.problem.build import build_problem
from farmroute.problem.task_graph import Vehicle
from farmroute.solvers import available, solve
from farmroute.solvers.stop import MaxRuntime
from tests.conftest import plane_graph, write_field, write_fleet


def _tiny(mode: str):
    """Plot P: lines 0, 1 and round 2; plot Q: line 3 and round 4 (in the plane, 1 m/s)."""
    ends = np.array(
        [[[0, 0], [0, 100]], [[10, 0], [10, 100]], [[0, -5], [0, -5]], [[200, 0], [200, 100]], [[190, -5], [190, -5]]],
        dtype=float,
    )
    vehicles = tuple(Vehicle(f"V{k}", 2.0, 5.0, 0.01, 0.005, (0.0, 0.0), (0.0, 0.0)) for k in range(2))
    g = plane_graph(ends, np.array([[0.0, -50.0]] * 2), np.array([[0.0, -50.0]] * 2), vehicles)
    return dataclasses.replace(
        g,
        length_m=np.array([100.0, 100.0, 50.0, 100.0, 50.0]),
        line_plot=("P", "P", "P", "Q", "Q"),
        task_kind=("line", "line", "headland", "line", "headland"),
        work_path_lonlat=(None,) * 5,
        headland=mode,
    )


def test_a_round_waits_for_the_last_line_of_its_plot():
    g = _tiny("last")
    vf, vw = g.transfer_speed_mps, g.work_speed_mps
    plan = Plan.from_lists([[(0, 0), (2, 0), (3, 0), (4, 0)], [(1, 0)]])
    s = schedule(g, plan)
    # vehicle 1 ends line 1 at O/vf + 100/vw; vehicle 0 reaches round 2 earlier and waits for it
    end_1 = g.O[1, 1, 0] / vf[1] + 100 / vw[1]
    arrive_2 = g.O[0, 0, 0] / vf[0] + 100 / vw[0] + g.D[0, 2, 1, 0] / vf[0]
    assert s.start_s[0][1] == pytest.approx(max(arrive_2, end_1))
    assert s.wait_s[0][1] == pytest.approx(max(end_1 - arrive_2, 0.0))
    # round 4 waits only for line 3, worked just before it on the same route: no wait
    assert s.wait_s[0][3] == pytest.approx(0.0)
    ev = evaluate(g, plan)
    assert ev.wait_s[0] == pytest.approx(s.total_wait_s[0])
    no_wait = evaluate(dataclasses.replace(g, headland="any"), plan)
    assert ev.time_s[0] == pytest.approx(no_wait.time_s[0] + s.total_wait_s[0])
    assert ev.distance_m == pytest.approx(no_wait.distance_m) and ev.total_fuel_l == pytest.approx(no_wait.total_fuel_l)
    # the timeline shows the wait as a gap before the round
    tl = build_timeline(g, plan)
    work = [x for x in tl.segments[0] if x.kind == "work"]
    assert work[1].start_s == pytest.approx(s.start_s[0][1])


def test_first_makes_the_lines_wait_for_the_rounds():
    g = _tiny("first")
    plan = Plan.from_lists([[(2, 0), (0, 0), (1, 0)], [(4, 0), (3, 0)]])
    assert schedule(g, plan).total_wait_s.sum() == pytest.approx(0.0)
    with pytest.raises(Deadlock):
        schedule(g, Plan.from_lists([[(0, 0), (2, 0), (1, 0)], [(4, 0), (3, 0)]]))


def test_deadlocks_are_found_and_repaired():
    g = _tiny("last")
    prec = Precedence.of(g)
    own = Plan.from_lists([[(2, 0), (0, 0), (1, 0)], [(4, 0), (3, 0)]])  # rounds before their own lines
    cross = Plan.from_lists([[(2, 0), (3, 0)], [(4, 0), (0, 0), (1, 0)]])  # each waits for the other
    for plan in (own, cross):
        with pytest.raises(Deadlock):
            schedule(g, plan)
        fixed = prec.repair(plan)
        schedule(g, fixed)  # drivable
        assert sorted(t for r in fixed.routes for t in r) == sorted(t for r in plan.routes for t in r)
    assert prec.repair(own).routes[0] == ((0, 0), (1, 0), (2, 0))  # the round after its own lines
    assert not Precedence.of(dataclasses.replace(g, headland="any")).any


@pytest.fixture(scope="module")
def farm(tmp_path_factory):
    """Two rectangles and a small plot, headland last, two vehicles with a turning radius."""
    d = tmp_path_factory.mktemp("prec")
    plots = {"A": box(0, 0, 300, 200), "B": box(400, 0, 640, 150), "S": box(0, 300, 50, 340)}
    field = write_field(d / "f.geojson", plots, depot=(350, -40))
    return build_problem(field, write_fleet(d / "t.yaml", width=12.0, radius=6.0, mode="last")).graph


@pytest.mark.parametrize("solver", sorted(available()))
@pytest.mark.parametrize("objective", ["distance", "time"])
def test_every_solver_plans_the_rounds_after_their_lines(farm, solver, objective):
    r = solve(
        farm,
        objective,
        stop=MaxRuntime(1.0),
        solver=solver,
        params={"population": 20, "generations": 3} if solver in ("oga", "ga") else None,
    )
    tl = build_timeline(farm, r.plan)
    work = [s for segs in tl.segments for s in segs if s.kind == "work"]
    assert sorted(s.line for s in work) == list(range(farm.n_lines))  # every task once
    for plot in set(farm.line_plot):
        lines = [s for s in work if farm.line_plot[s.line] == plot and farm.task_kind[s.line] == "line"]
        rounds = [s for s in work if farm.line_plot[s.line] == plot and farm.task_kind[s.line] == "headland"]
        assert rounds
        if lines:
            assert min(s.start_s for s in rounds) >= max(s.end_s for s in lines) - 1e-6, (solver, plot)
    ev = evaluate(farm, r.plan)
    assert np.isfinite(ev.makespan_s) and ev.makespan_s == pytest.approx(tl.makespan_s, rel=1e-9)


def test_ordering_keeps_a_fixed_first_round(farm):
    """Replanning fixes a vehicle's first task (the rest of a round it is in): ordering for the
    makespan moves every other round, never that one."""
    g = farm
    r = solve(g, "time", stop=MaxRuntime(0.5), solver="greedy").plan
    head = [i for i, k in enumerate(g.task_kind) if k == "headland" and g.line_plot[i] == "A"][0]
    routes = [[t for t in route if t[0] != head and g.line_plot[t[0]] != "A"] for route in r.routes]
    routes[1] += [(i, 0) for i in range(g.n_lines) if g.line_plot[i] == "A" and i != head]
    routes[0].insert(0, (head, 0))
    plan = Plan.from_lists(routes)
    ordered = Precedence.of(g).order(plan, "time", keep=frozenset({(head, 0)}))
    assert ordered.routes[0][0] == (head, 0)
    schedule(g, ordered)  # drivable: the fixed round waits for plot A's lines on the other vehicle


@pytest.mark.parametrize("solver", ["greedy", "ls"])
def test_headland_first_works_the_rounds_before_the_lines(farm, solver):
    g = dataclasses.replace(farm, headland="first")
    r = solve(g, "time", stop=MaxRuntime(0.5), solver=solver)
    work = [s for segs in build_timeline(g, r.plan).segments for s in segs if s.kind == "work"]
    for plot in set(g.line_plot):
        lines = [s for s in work if g.line_plot[s.line] == plot and g.task_kind[s.line] == "line"]
        rounds = [s for s in work if g.line_plot[s.line] == plot and g.task_kind[s.line] == "headland"]
        if lines:
            assert min(s.start_s for s in lines) >= max(s.end_s for s in rounds) - 1e-6, plot
