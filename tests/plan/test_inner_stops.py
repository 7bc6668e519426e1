"""Tasks larger than the tank: worked until the tank runs out, refilled (unloaded) from the point
where it ran out, and on from there. Checked against hand sums, brute force over every placement
of the other stops, every solver, and the written plan read back alone."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from farmroute.cli import app
from farmroute.plan.evaluate import evaluate
from farmroute.plan.plan import Plan
from farmroute.plan.stops import TANK_EPS, inner_cuts, inner_stops, simulate, split_route
from farmroute.problem.task_graph import Resources, Vehicle
from farmroute.solvers import solve
from farmroute.solvers.stop import MaxRuntime
from tests.conftest import SAMPLES, plane_graph
from tests.plan.test_stops import brute_force, tank_graph

runner = CliRunner()


@settings(max_examples=200, deadline=None)
@given(
    cap=st.floats(10.0, 5000.0),
    ratio=st.floats(1.001, 9.0),
    length=st.floats(20.0, 5000.0),
    left=st.floats(0.0, 1.0),
)
def test_the_tank_runs_out_exactly_at_each_cut(cap, ratio, length, left):
    """First piece = what was left, each middle piece = a full tank, the last one no more than a
    tank, and no placement with fewer refills exists (ceil((used + demand) / cap) − 1)."""
    demand, used = ratio * cap, (1.0 - left) * cap
    cuts = inner_cuts(cap, demand, length, used)
    assert cuts is not None
    per_m = demand / length
    bounds = [0.0, *cuts, length]
    pieces = [(b - a) * per_m for a, b in zip(bounds[:-1], bounds[1:])]
    assert pieces[0] == pytest.approx(cap - used, abs=1e-6)
    for p in pieces[1:-1]:
        assert p == pytest.approx(cap, rel=1e-9)
    assert 0.0 < pieces[-1] <= cap + TANK_EPS
    assert len(cuts) == max(1, math.ceil((used + demand - TANK_EPS) / cap) - 1)
    assert inner_cuts(cap, 0.999 * cap, length, used) is None  # fits a full tank: no cut inside


def one_long_task(material: str = "apply"):
    """One straight 1,000 m task from (0, 0) to (1000, 0), 480 L (0.48 L/m), a 300 L tank, the
    yard at (0, −100), the service point at (−50, 0)."""
    ends = np.array([[[0.0, 0.0], [1000.0, 0.0]]])
    home = np.array([[0.0, -100.0]])
    v = (Vehicle("V0", 2.0, 5.0, 0.01, 0.006, (0.0, 0.0), (0.0, 0.0)),)
    g = plane_graph(ends, home, home, v)
    pt = np.array([[-50.0, 0.0]])
    dist = lambda a, b: np.linalg.norm(a[..., None, :] - b, axis=-1)  # noqa: E731
    res = Resources(
        material=material,
        unit="L",
        rate_per_m2=0.0,
        demand=np.array([480.0]),
        capacity=np.array([300.0]),
        shift_s=np.array([np.inf]),
        service_s=300.0,
        idle_fuel_lps=np.array([0.001]),
        points_lonlat=np.zeros((1, 2)),
        to_point_m=dist(ends, pt),
        from_point_m=dist(ends, pt).transpose(2, 0, 1),
        start_to_point_m=dist(home, pt),
        point_to_end_m=dist(home, pt),
    )
    return replace(g, resources=res)


@pytest.mark.parametrize("material", ["apply", "collect"])
def test_a_long_task_is_refilled_where_the_tank_runs_out(material):
    g = one_long_task(material)
    route = [(0, 0)]
    stops = () if material == "apply" else ((1, "service", 0),)  # collect: unload before the end
    d = simulate(g, Plan.from_lists([route]).with_stops([stops]))[0]
    assert not d.violations
    works = [s for s in d.segments if s.kind == "work"]
    assert [s.along for s in works] == [(0.0, 625.0), (625.0, 1000.0)]  # 300 L / 0.48 L/m = 625 m
    # by hand: yard -> (0, 0) 100 m; back 625 m, to the point 50 m and back, 625 m again; home
    # from (1000, 0) to (0, -100); collect: via the point (1050 m + 50 + 100 = √(50² + 100²))
    home = math.hypot(1000.0, 100.0) if material == "apply" else 1050.0 + math.hypot(50.0, 100.0)
    assert d.transfer_m == pytest.approx(100.0 + 2 * 625.0 + 100.0 + home)
    assert d.stops == (1 if material == "apply" else 2) and d.inner_stops == 1
    cut = [s for s in d.segments if s.frm.startswith("cut:")][0]
    assert cut.distance_m == pytest.approx(625.0 + 50.0) and cut.level == pytest.approx(
        0.0 if material == "apply" else 300.0
    )
    assert works[-1].level == pytest.approx(300.0 - 180.0 if material == "apply" else 180.0)
    v = g.vehicles[0]
    t = d.transfer_m / v.transfer_speed_mps + 1000.0 / v.work_speed_mps + d.stops * 300.0
    assert d.time_s == pytest.approx(t)
    # entered with 100 L used: it runs out 200 / 0.48 m in; a full tank does the other 280 L
    inn = inner_stops(g, 0, (0, 0), 100.0)
    assert inn is not None and inn.cuts_m == pytest.approx((200.0 / 0.48,)) and inn.used_after == pytest.approx(280.0)
    inn = inner_stops(g, 0, (0, 1), 250.0)  # 50 L left: out after 104 m, then 625 m more
    assert inn.cuts_m == pytest.approx((50.0 / 0.48, 50.0 / 0.48 + 625.0)) and inn.distance_m == pytest.approx(
        2 * sum(inn.cuts_m) + 2 * 2 * 1050.0
    )


@pytest.mark.parametrize("material", ["apply", "collect"])
@pytest.mark.parametrize("seed", range(3))
def test_split_with_tasks_larger_than_the_tank_is_optimal_against_brute_force(material, seed):
    """Some tasks need up to 2.5 tanks: the stops between tasks the split places are the best of
    every placement (driven by the simulator, stops inside tasks included)."""
    rng = np.random.default_rng(300 + seed)
    shift = [None, 3600.0][seed % 2]
    g = tank_graph(4, 1, seed, material=material, shift=shift, cap=100.0)
    r = g.resources
    demand = r.demand.copy()
    demand[rng.choice(4, 2, replace=False)] *= 2.1  # 105..250 L in a 100 L tank
    g = replace(g, resources=replace(r, demand=demand))
    route = [(int(i), int(rng.integers(2))) for i in rng.permutation(4)]
    for objective in ("distance", "time", "fuel"):
        want = brute_force(g, 0, route, objective)
        stops, got = split_route(g, 0, route, objective)
        assert got == pytest.approx(want, rel=1e-9, abs=1e-6), objective
        d = simulate(g, Plan.from_lists([route]).with_stops([stops]))[0]
        assert not d.violations and d.inner_stops >= 2


@pytest.mark.parametrize("solver", ["greedy", "ls", "oga", "ortools", "pyvrp", "jpds", "jpds-greedy", "auto"])
def test_every_solver_plans_tasks_larger_than_the_tank(solver):
    g = tank_graph(8, 2, 21, cap=60.0, shift=6000.0)  # tasks of 50..120 L, tanks of 60 L
    assert (g.resources.demand > 60.0).sum() >= 3
    res = solve(g, "distance", MaxRuntime(0.3), seed=1, solver=solver)
    assert res.fallback is None, res.fallback
    ev = evaluate(g, res.plan)
    assert not ev.use.violations and ev.use.inner_stops.sum() >= 3


@pytest.fixture(scope="module")
def small_tanks(tmp_path_factory) -> Path:
    """The dk sample with 400 L tanks: the headland rounds and the longest lines need more."""
    d = tmp_path_factory.mktemp("small")
    fleet = yaml.safe_load((SAMPLES / "dk_farm" / "sprayers.yaml").read_text())
    for v in fleet["vehicles"]:
        v["capacity"] = 400
    (d / "fleet.yaml").write_text(yaml.safe_dump(fleet))
    r = runner.invoke(
        app,
        [
            "plan",
            str(SAMPLES / "dk_farm" / "fields.geojson"),
            str(d / "fleet.yaml"),
            "--solver",
            "ls",
            "--time-limit",
            "0.5",
            "--out",
            str(d / "plan"),
        ],
    )
    assert r.exit_code == 0, r.output
    assert "need more than vehicle S1's capacity (400 L" in r.output  # said so
    return d / "plan"


def test_pieces_from_routes_geojson_alone(small_tanks):
    """Every task worked exactly once, piece after piece; the tank never below 0; each stop
    inside a task leaves from where the last piece ended and returns there; drawn = priced."""
    routes = json.loads((small_tanks / "routes.geojson").read_text())
    graph = json.loads((small_tanks / "task_graph.json").read_text())
    res = graph["resources"]
    ids = [x["id"] for x in graph["lines"]]
    length = dict(zip(ids, [x["length_m"] for x in graph["lines"]]))
    demand = dict(zip(ids, res["demand"]))
    cap = dict(zip([v["name"] for v in graph["vehicles"]], res["capacity"]))
    points = np.array(res["points_lonlat"])
    worked: dict[str, list] = {}
    from pyproj import Geod

    geod = Geod(ellps="WGS84")
    by: dict[str, list] = {}
    for f in routes["features"]:
        by.setdefault(f["properties"]["vehicle"], []).append(f)
    inside = 0
    for name, feats in by.items():
        feats.sort(key=lambda f: f["properties"]["seq"])
        level = cap[name]
        for q, f in enumerate(feats):
            p, xy = f["properties"], f["geometry"]["coordinates"]
            drawn = geod.line_length([c[0] for c in xy], [c[1] for c in xy])
            assert drawn == pytest.approx(p["length_m"], rel=0.02, abs=1.0), p  # drawn as priced
            if p["kind"] == "work":
                a, b = p.get("from_m", 0.0), p.get("to_m", length[p["line"]])
                worked.setdefault(p["line"], []).append((a, b))
                level -= demand[p["line"]] * (b - a) / length[p["line"]]
                assert level >= -1e-3 and p["level"] == pytest.approx(level, abs=2e-3)
                if b < length[p["line"]] - 1e-3:  # the tank ran out here: a stop from this point
                    inside += 1
                    out, serve, back, nxt = feats[q + 1 : q + 5]
                    assert out["properties"]["leg"] == "service" and serve["properties"]["leg"] == "serve"
                    assert out["geometry"]["coordinates"][0] == pytest.approx(xy[-1], abs=1e-7)
                    assert back["geometry"]["coordinates"][-1] == pytest.approx(xy[-1], abs=1e-7)
                    assert nxt["properties"]["line"] == p["line"] and nxt["properties"]["from_m"] == pytest.approx(b)
            if p["leg"] == "serve":
                at = np.array(xy[0])
                assert np.min(np.abs(points - at).sum(axis=1)) < 1e-6
                level = cap[name]
    assert inside >= 5
    for lid in ids:
        iv = sorted(worked[lid])
        assert iv[0][0] == pytest.approx(0.0, abs=1e-3) and iv[-1][1] == pytest.approx(length[lid], abs=1e-2)
        assert all(b1 == pytest.approx(a2, abs=1e-2) for (_, b1), (a2, _) in zip(iv, iv[1:]))
    summary = json.loads((small_tanks / "summary.json").read_text())
    assert sum(v.get("stops_inside_tasks", 0) for v in summary["vehicles"]) == inside


def test_simulate_export_and_replan_read_pieces(small_tanks, tmp_path):
    for args in (
        ["simulate", str(small_tanks), "--at", "40%"],
        ["export", str(small_tanks), "--out", str(tmp_path / "x")],
    ):
        r = runner.invoke(app, args)
        assert r.exit_code == 0, r.output
    tl = json.loads((small_tanks / "routes.geojson").read_text())["features"]
    first = next(f["properties"] for f in tl if f["properties"].get("from_m"))  # a piece after a stop inside
    v = first["vehicle"]
    mine = sorted((f["properties"] for f in tl if f["properties"]["vehicle"] == v), key=lambda p: p["seq"])
    q = next(i for i, p in enumerate(mine) if p["seq"] == first["seq"])
    prev = max(i for i in range(q) if mine[i]["kind"] == "work")  # the piece where the tank ran out
    stop_mid = 0.5 * (mine[prev]["end_s"] + mine[q]["start_s"])  # away from the task on the stop inside it
    piece_mid = 0.5 * (mine[q]["start_s"] + mine[q]["end_s"])  # working the piece after it
    assert mine[q]["day"] == 1
    out = tmp_path / "r1"
    r = runner.invoke(app, ["replan", str(small_tanks), "--at", f"{stop_mid:.0f}s", "--out", str(out)])
    assert r.exit_code == 2 and "on a refill inside it" in r.output and not out.exists()
    out = tmp_path / "r2"
    r = runner.invoke(
        app, ["replan", str(small_tanks), "--at", f"{piece_mid:.0f}s", "--time-limit", "0.5", "--out", str(out)]
    )
    assert r.exit_code == 0, r.output
    state = json.loads((out / "replan.json").read_text())
    at = next(x for x in state["vehicles"] if x["name"] == v)["state_at_t"]
    assert at["status"] == "working" and at["line"] == first["line"]
    assert at["along_m"] > first["from_m"]  # along the task, the pieces before included
