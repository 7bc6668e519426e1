"""Evaluator against brute force, the population evaluator, the timeline and the plan files."""

from __future__ import annotations

import csv
import itertools
import json

import numpy as np
import pytest
from typer.testing import CliRunner

from farmroute.cli import app
from farmroute.plan.evaluate import evaluate, evaluate_population
from farmroute.plan.plan import Plan, PlanError, validate
from farmroute.plan.timeline import build_timeline, parse_time
from farmroute.problem.task_graph import TaskGraph, Vehicle
from farmroute.solvers import solve
from farmroute.solvers.random import random_arrays
from farmroute.solvers.stop import MaxIterations, MaxRuntime, MultipleCriteria, NoImprovement
from tests.conftest import SAMPLES, assert_refused, plane_graph, tree

runner = CliRunner()


def random_graph(n: int, m: int, seed: int = 0) -> TaskGraph:
    """A random EDVRP instance: entrances in the plane, straight-line distances, random fleet."""
    rng = np.random.default_rng(seed)
    ends = rng.uniform(0, 1000, size=(n, 2, 2))
    starts = rng.uniform(0, 1000, size=(m, 2))
    stops = rng.uniform(0, 1000, size=(m, 2))
    vw = rng.uniform(1, 3.3, m)
    vf = rng.uniform(np.maximum(2, vw), 6.94)
    cf = rng.uniform(0.005, 0.008, m)
    cw = rng.uniform(np.maximum(0.007, cf), 0.01)
    vehicles = tuple(Vehicle(f"V{k}", vw[k], vf[k], cw[k], cf[k], (0.0, 0.0), (0.0, 0.0)) for k in range(m))
    return plane_graph(ends, starts, stops, vehicles)


def json_times(tg: dict) -> dict | None:
    """task_graph.json's travel-time tables (docs/PROBLEM.md "Speeds") as arrays, or None when
    the graph has none (every leg at the transfer speed)."""
    t = tg.get("times")
    if t is None:
        return None

    def table(name):
        rows = [[np.inf if x is None else x for x in row] for row in t[name]]
        return np.array(rows, dtype=float).reshape(t[name + "_shape"])

    return {"profile": t["profile"], **{n: table(n) for n in ("D_s", "O_s", "E_s")}}


def leg_s_by_hand(tg: dict, times: dict | None, k: int, prev, nxt) -> float:
    """Seconds of vehicle ``k``'s leg from ``prev`` (line, entrance it was entered at; None: its
    start) to ``nxt`` (line, entrance; None: its end), read from task_graph.json: the
    travel-time tables where it has them, else metres over the transfer speed."""
    vf = tg["vehicles"][k]["transfer_speed_mps"]
    if prev is None:
        i, e = nxt
        return tg["O"][k][i][e] / vf if times is None else float(times["O_s"][k, i, e])
    a, ea = prev
    if nxt is None:
        return tg["E"][k][a][1 - ea] / vf if times is None else float(times["E_s"][k, a, 1 - ea])
    i, e = nxt
    if times is None:
        return tg["D"][a][i][1 - ea][e] / vf
    return float(times["D_s"][times["profile"][k], a, i, 1 - ea, e])


def by_hand(g: TaskGraph, routes) -> tuple[list, list, list, list]:
    """The formulas of docs/PROBLEM.md written out with plain loops (independent of the evaluator)."""
    S, L, T, C = [], [], [], []
    for k, r in enumerate(routes):
        v = g.vehicles[k]
        s = work = 0.0
        for n, (i, e) in enumerate(r):
            s += g.O[k, i, e] if n == 0 else g.D[r[n - 1][0], i, 1 - r[n - 1][1], e]
            work += g.length_m[i]
        if r:
            s += g.E[k, r[-1][0], 1 - r[-1][1]]
        t = s / v.transfer_speed_mps + work / v.work_speed_mps
        c = v.transfer_fuel_lps * s / v.transfer_speed_mps + v.work_fuel_lps * work / v.work_speed_mps
        S.append(s), L.append(work), T.append(t), C.append(c)
    return S, L, T, C


def all_plans(n: int, m: int):
    """Every plan: each ordered sequence of lines with entrances, split among m vehicles."""
    for perm in itertools.permutations(range(n)):
        for ents in itertools.product((0, 1), repeat=n):
            for cuts in itertools.combinations_with_replacement(range(n + 1), m - 1):
                bounds = (0, *cuts, n)
                yield [[(perm[p], ents[p]) for p in range(bounds[k], bounds[k + 1])] for k in range(m)]


def test_evaluator_equals_brute_force_on_every_plan_of_3_lines_2_vehicles():
    g = random_graph(3, 2, seed=3)
    plans = list(all_plans(3, 2))
    assert len(plans) == 6 * 8 * 4  # orders × entrances × split points (each plan once)
    orders, ents, vehs = [], [], []
    for routes in plans:
        S, L, T, C = by_hand(g, routes)
        ev = evaluate(g, Plan.from_lists(routes))
        np.testing.assert_allclose(ev.transfer_m, S)
        np.testing.assert_allclose(ev.work_m, L)
        np.testing.assert_allclose(ev.time_s, T)
        np.testing.assert_allclose(ev.fuel_l, C)
        assert ev.distance_m == pytest.approx(sum(S))
        assert ev.makespan_s == pytest.approx(max(T))
        assert ev.total_fuel_l == pytest.approx(sum(C))
        o, e, v = Plan.from_lists(routes).to_arrays()
        orders.append(o), ents.append(e), vehs.append(v)
    pe = evaluate_population(g, np.array(orders), np.array(ents), np.array(vehs))
    want = np.array([by_hand(g, r)[2] for r in plans]).max(axis=1)
    np.testing.assert_allclose(pe.makespan, want)


def test_population_evaluator_equals_single_with_shuffled_vehicle_blocks():
    g = random_graph(40, 5, seed=1)
    rng = np.random.default_rng(0)
    order, ent, veh = random_arrays(g, rng, 200)
    veh = rng.permutation(5)[veh]  # blocks in any vehicle order
    pe = evaluate_population(g, order, ent, veh)
    for p in range(0, 200, 17):
        plan = Plan.from_arrays(order[p], ent[p], veh[p], 5)
        ev = evaluate(g, plan)
        np.testing.assert_allclose(pe.transfer_m[p], ev.transfer_m)
        np.testing.assert_allclose(pe.fuel_l[p], ev.fuel_l)
        assert pe.objective("time")[p] == pytest.approx(ev.makespan_s)


def test_unused_vehicle_costs_nothing():
    g = random_graph(5, 3)
    ev = evaluate(g, Plan.from_lists([[(i, 0) for i in range(5)], [], []]))
    assert ev.transfer_m[1] == ev.time_s[2] == ev.fuel_l[1] == 0.0


def test_validate():
    g = random_graph(4, 2)
    validate(g, Plan.from_lists([[(0, 0), (1, 1)], [(2, 0), (3, 1)]]))
    with pytest.raises(PlanError, match="never worked"):
        validate(g, Plan.from_lists([[(0, 0), (1, 1)], [(2, 0)]]))
    with pytest.raises(PlanError, match="more than once"):
        validate(g, Plan.from_lists([[(0, 0), (1, 1), (3, 0)], [(2, 0), (3, 1)]]))
    with pytest.raises(PlanError, match="entrance 2"):
        validate(g, Plan.from_lists([[(0, 2), (1, 1)], [(2, 0), (3, 1)]]))
    with pytest.raises(PlanError, match="3 routes"):
        validate(g, Plan.from_lists([[(0, 0)], [(1, 1)], [(2, 0), (3, 1)]]))


@pytest.mark.parametrize("solver", ["random", "greedy"])
@pytest.mark.parametrize("n, m", [(1, 1), (1, 4), (7, 3), (60, 6), (300, 2)])
def test_solvers_return_valid_plans(solver, n, m):
    g = random_graph(n, m, seed=n + m)
    for objective in ("distance", "time", "fuel"):
        res = solve(g, objective, seed=5, solver=solver)
        plan = res.plan
        validate(g, plan)
        assert res.solver == solver and res.objective == objective
        assert plan.routes == solve(g, objective, seed=5, solver=solver).plan.routes  # deterministic for a seed


def test_greedy_beats_random_and_balances_time():
    g = random_graph(60, 4, seed=9)
    rnd = [evaluate(g, solve(g, "time", seed=s, solver="random").plan).makespan_s for s in range(20)]
    gr = evaluate(g, solve(g, "time", solver="greedy").plan)
    assert gr.makespan_s < min(rnd)
    assert (gr.time_s > 0).sum() == 4  # every vehicle is used for the makespan
    for obj in ("distance", "fuel"):
        rnd = [evaluate(g, solve(g, obj, seed=s, solver="random").plan).objective(obj) for s in range(20)]
        assert evaluate(g, solve(g, obj, solver="greedy").plan).objective(obj) < min(rnd)


def test_stop_criteria():
    it = MaxIterations(3)
    assert [it(0.0) for _ in range(4)] == [False, False, False, True]
    ni = NoImprovement(2)
    assert [ni(v) for v in (5, 4, 4, 4, 4)] == [False, False, False, False, True]
    rt = MaxRuntime(0.0)
    assert rt(1.0)
    both = MultipleCriteria([MaxIterations(10), NoImprovement(1)])
    assert [both(1.0) for _ in range(3)] == [False, False, True]
    with pytest.raises(ValueError):
        MaxRuntime(-1)


def test_parse_time():
    assert parse_time("50%", 7200) == 3600
    assert parse_time("1h30m", 0) == 5400
    assert parse_time("90m", 0) == 5400
    assert parse_time("5400s", 0) == 5400
    assert parse_time("5400", 0) == 5400
    assert parse_time("1:30:00", 0) == 5400
    assert parse_time("2h", 0) == 7200
    with pytest.raises(ValueError):
        parse_time("soon", 0)


# ------------------------------------------------------------ timeline on a real sample


@pytest.fixture(scope="module")
def dk_plan(dk_problem):
    g = dk_problem.graph
    plan = solve(g, "time", solver="greedy").plan
    return g, plan, build_timeline(g, plan)


def test_timeline_totals_equal_evaluator(dk_plan):
    g, plan, tl = dk_plan
    ev = evaluate(g, plan)
    tot = tl.totals()
    for k, v in ev.totals().items():
        assert tot[k] == pytest.approx(v, rel=1e-9)
    for k in range(g.n_vehicles):
        assert tl.finish_s(k) == pytest.approx(ev.time_s[k])


def test_positions_at_start_mid_line_and_end(dk_plan):
    g, plan, tl = dk_plan
    for s in tl.state_at(0.0):
        assert s.status in ("at start", "unused")
    k = next(k for k, r in enumerate(plan.routes) if r)
    work = next(s for s in tl.segments[k] if s.kind == "work")
    mid = (work.start_s + work.end_s) / 2
    st = tl.state_at(mid)[k]
    assert st.status == "working" and st.line == g.line_ids[work.line]
    assert st.along_m == pytest.approx(work.length_m / 2)
    np.testing.assert_allclose(st.xy, work.xy.mean(axis=0), atol=1e-6)
    # working from the entrance it was entered at
    assert st.entrance == plan.routes[k][0][1]
    for s in tl.state_at(tl.makespan_s + 1):
        assert s.status in ("finished", "unused")
    np.testing.assert_allclose(tl.state_at(tl.makespan_s + 1)[k].xy, tl.end_xy[k])


def test_transfer_paths_follow_the_network_and_join(dk_plan):
    g, plan, tl = dk_plan
    for segs in tl.segments:
        for a, b in zip(segs[:-1], segs[1:]):
            np.testing.assert_allclose(a.xy[-1], b.xy[0], atol=1e-6)
            if b.kind == "work" and g.task_kind[b.line] == "headland":  # a round may wait for its plot
                assert b.start_s >= a.end_s - 1e-6
            else:
                assert a.end_s == pytest.approx(b.start_s)


# ------------------------------------------------------------ plan files, end to end


def _waits_by_hand(tg: dict, summary: dict) -> list[float]:
    """Each vehicle's waiting time from the files alone: a headland round may start only when every
    line of its plot has ended (headland: last), on whichever vehicle; vehicles advance in turn."""
    index = {x["id"]: k for k, x in enumerate(tg["lines"])}
    kind = [x["kind"] for x in tg["lines"]]
    plot = [x["plot"] for x in tg["lines"]]
    routes = [[(index[s["line"]], s["entrance"]) for s in v["route"]] for v in summary["vehicles"]]
    left = {p: sum(1 for i in range(len(kind)) if plot[i] == p and kind[i] == "line") for p in set(plot)}
    last_end = dict.fromkeys(left, 0.0)
    clock, pos, wait = [0.0] * len(routes), [0] * len(routes), [0.0] * len(routes)
    times = json_times(tg)
    while any(pos[k] < len(r) for k, r in enumerate(routes)):
        moved = False
        for k, r in enumerate(routes):
            vt = tg["vehicles"][k]
            while pos[k] < len(r):
                i, e = r[pos[k]]
                if kind[i] == "headland" and left[plot[i]] > 0:
                    break
                prev = r[pos[k] - 1] if pos[k] else None
                arrive = clock[k] + leg_s_by_hand(tg, times, k, prev, (i, e))
                start = max(arrive, last_end[plot[i]]) if kind[i] == "headland" else arrive
                wait[k] += start - arrive
                clock[k] = start + tg["lines"][i]["length_m"] / vt["work_speed_mps"]
                if kind[i] == "line":
                    left[plot[i]] -= 1
                    last_end[plot[i]] = max(last_end[plot[i]], clock[k])
                pos[k] += 1
                moved = True
        assert moved, "the routes wait for each other"
    return wait


@pytest.mark.parametrize("objective", ["distance", "time", "fuel"])
def test_plan_cli_files_recomputed_independently(objective, tmp_path):
    out = tmp_path / "plan"
    r = runner.invoke(
        app,
        [
            "plan",
            str(SAMPLES / "dk_farm" / "fields.geojson"),
            str(SAMPLES / "dk_farm" / "fleet.yaml"),
            "--objective",
            objective,
            "--out",
            str(out),
        ],
    )
    assert r.exit_code == 0, r.stderr
    assert {p.name for p in out.iterdir()} == {
        "summary.json",
        "task_graph.json",
        "routes.geojson",
        "plan.csv",
        "plots.geojson",
        "map.png",
        "timeline.png",
        "map.html",
    }
    summary = json.loads((out / "summary.json").read_text())
    tg = json.loads((out / "task_graph.json").read_text())
    assert summary["schema"] == "farmroute.plan/1" and summary["objective"] == objective
    # recompute every figure from task_graph.json with plain Python (not the evaluator)
    lines = {x["id"]: (k, x["length_m"]) for k, x in enumerate(tg["lines"])}
    D, O, E = tg["D"], tg["O"], tg["E"]
    waits = _waits_by_hand(tg, summary)
    times = json_times(tg)
    assert tg["headland"] == "last" and any(x["kind"] == "headland" for x in tg["lines"])
    seen = []
    tot_s = tot_c = makespan = 0.0
    for k, (v, vt) in enumerate(zip(summary["vehicles"], tg["vehicles"])):
        assert v["name"] == vt["name"]
        route = [(lines[s["line"]][0], s["entrance"]) for s in v["route"]]
        seen += [i for i, _ in route]
        s = work = 0.0
        for n, (i, e) in enumerate(route):
            s += O[k][i][e] if n == 0 else D[route[n - 1][0]][i][1 - route[n - 1][1]][e]
            work += tg["lines"][i]["length_m"]
        if route:
            s += E[k][route[-1][0]][1 - route[-1][1]]
        legs = list(itertools.pairwise([None, *route, None])) if route else []
        s_t = sum(leg_s_by_hand(tg, times, k, a, b) for a, b in legs)  # the transfer's seconds
        t = s_t + work / vt["work_speed_mps"] + waits[k]
        c = vt["transfer_fuel_lps"] * s_t + vt["work_fuel_lps"] * work / vt["work_speed_mps"]
        assert v["wait_s"] == pytest.approx(waits[k], abs=1e-3)
        assert v["transfer_distance_m"] == pytest.approx(s, abs=1e-3)
        assert v["work_distance_m"] == pytest.approx(work, abs=1e-3)
        assert v["time_s"] == pytest.approx(t, abs=1e-3)
        assert v["fuel_l"] == pytest.approx(c, abs=1e-4)
        tot_s, tot_c, makespan = tot_s + s, tot_c + c, max(makespan, t)
    assert sorted(seen) == list(range(len(tg["lines"])))
    assert summary["totals"]["transfer_distance_m"] == pytest.approx(tot_s, abs=0.05)
    assert summary["totals"]["makespan_s"] == pytest.approx(makespan, abs=0.05)
    assert summary["totals"]["fuel_l"] == pytest.approx(tot_c, abs=1e-3)

    # routes.geojson: consecutive segments join, work segments are their lines, transfers = D/O/E
    routes = json.loads((out / "routes.geojson").read_text())["features"]
    by_v = {}
    for f in routes:
        by_v.setdefault(f["properties"]["vehicle"], []).append(f)
    ent = {x["id"]: np.array(x["entrances_lonlat"]) for x in tg["lines"]}
    for k, v in enumerate(summary["vehicles"]):
        feats = sorted(by_v.get(v["name"], []), key=lambda f: f["properties"]["seq"])
        assert len(feats) == (2 * len(v["route"]) + 1 if v["route"] else 0)
        for a, b in zip(feats[:-1], feats[1:]):
            np.testing.assert_allclose(a["geometry"]["coordinates"][-1], b["geometry"]["coordinates"][0], atol=2e-7)
            wait = b["properties"].get("wait_s", 0.0)  # a work segment may wait for its plot's lines
            assert a["properties"]["end_s"] + wait == pytest.approx(b["properties"]["start_s"], abs=2e-3)
        route = [(s["line"], s["entrance"]) for s in v["route"]]
        works = [f for f in feats if f["properties"]["kind"] == "work"]
        transfers = [f for f in feats if f["properties"]["kind"] == "transfer"]
        for f, (lid, e) in zip(works, route):
            c = np.array(f["geometry"]["coordinates"])
            np.testing.assert_allclose(c[0], ent[lid][e], atol=2e-7)
            np.testing.assert_allclose(c[-1], ent[lid][1 - e], atol=2e-7)
        idx = [(lines[lid][0], e) for lid, e in route]
        want = (
            [O[k][idx[0][0]][idx[0][1]]]
            + [D[a[0]][b[0]][1 - a[1]][b[1]] for a, b in zip(idx[:-1], idx[1:])]
            + [E[k][idx[-1][0]][1 - idx[-1][1]]]
            if idx
            else []
        )
        np.testing.assert_allclose([f["properties"]["length_m"] for f in transfers], want, atol=0.01)
        if feats:
            assert feats[-1]["properties"]["end_s"] == pytest.approx(v["time_s"], abs=0.01)
    # plan.csv: one row per line in order
    with open(out / "plan.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == len(tg["lines"])
    assert (out / "map.png").stat().st_size > 30_000


def test_simulate_cli(tmp_path):
    out = tmp_path / "plan"
    r = runner.invoke(
        app,
        [
            "plan",
            str(SAMPLES / "synthetic" / "fields.geojson"),
            str(SAMPLES / "synthetic" / "fleet.yaml"),
            "--objective",
            "time",
            "--out",
            str(out),
        ],
    )
    assert r.exit_code == 0, r.stderr
    r = runner.invoke(app, ["simulate", str(out), "--at", "50%", "--json"])
    assert r.exit_code == 0, r.stderr
    doc = json.loads(r.stdout)
    assert doc["t_s"] == pytest.approx(doc["makespan_s"] / 2)
    statuses = {"working", "transfer", "waiting", "finished", "unused", "at start"}  # waiting: for a round
    assert {v["status"] for v in doc["vehicles"]} <= statuses
    r = runner.invoke(app, ["simulate", str(out), "--at", "0h20m"])
    assert r.exit_code == 0 and "State at 0:20" in r.stdout
    snap = tree(out)
    for bad in ("-5", "soon"):  # simulate writes nothing: the plan folder stays as it was
        r = runner.invoke(app, ["simulate", str(out), "--at", bad])
        assert_refused(r, out, "--at", bad, before=snap)
    r = runner.invoke(app, ["simulate", str(out), "--at", "999h", "--json"])  # after the end: all finished
    assert r.exit_code == 0 and {v["status"] for v in json.loads(r.stdout)["vehicles"]} <= {"finished", "unused"}
    r = runner.invoke(app, ["simulate", str(tmp_path / "nothing")])
    assert_refused(r, tmp_path / "nothing", "nothing", "no such plan folder")


@pytest.mark.parametrize(
    "args, needles",
    [
        (["--objective", "speed"], ["--objective", "'speed' is not one of 'distance', 'time', 'fuel'"]),
        (
            ["--solver", "magic"],
            [
                "--solver",
                "unknown solver 'magic'",
                "choose one of " + ", ".join(sorted(__import__("farmroute.solvers", fromlist=["x"]).available())),
            ],
        ),
        (["--time-limit", "-1"], ["--time-limit", "negative"]),
        (["--time-limit", "nan"], ["--time-limit", "not a number"]),
        (["--seed", "-1"], ["--seed", "greater than or equal to 0"]),
    ],
)
def test_plan_bad_options(tmp_path, args, needles):
    out = tmp_path / "p"
    r = runner.invoke(
        app,
        [
            "plan",
            str(SAMPLES / "synthetic" / "fields.geojson"),
            str(SAMPLES / "synthetic" / "fleet.yaml"),
            "--out",
            str(out),
            *args,
        ],
    )
    assert_refused(r, out, *needles)


def test_plan_default_out_and_json(tmp_path):
    import shutil

    field = tmp_path / "farm.geojson"
    shutil.copy(SAMPLES / "synthetic" / "fields.geojson", field)
    args = ["plan", str(field), str(SAMPLES / "synthetic" / "fleet.yaml"), "--objective", "fuel", "--json"]
    r = runner.invoke(app, args)
    assert r.exit_code == 0, r.stderr
    assert json.loads(r.stdout)["objective"] == "fuel"
    assert (tmp_path / "farm-plan-fuel" / "summary.json").exists()
    snap = tree(tmp_path / "farm-plan-fuel")
    r = runner.invoke(app, args)
    assert_refused(r, tmp_path / "farm-plan-fuel", "farm-plan-fuel", "already exists", "--force", before=snap)


def test_simulate_refuses_damaged_or_edited_plan_folders(tmp_path):
    out = tmp_path / "plan"
    r = runner.invoke(
        app,
        [
            "plan",
            str(SAMPLES / "synthetic" / "fields.geojson"),
            str(SAMPLES / "synthetic" / "fleet.yaml"),
            "--objective",
            "time",
            "--out",
            str(out),
        ],
    )
    assert r.exit_code == 0, r.stderr
    routes = json.loads((out / "routes.geojson").read_text())

    def refused(*needles, args=()):  # simulate writes nothing: the plan folder stays as it was
        snap = tree(out)
        assert_refused(runner.invoke(app, ["simulate", str(out), *args]), out, *needles, before=snap)

    for bad in ("nan", "nan%", "inf"):
        refused("--at", bad, args=("--at", bad))
    cut = dict(routes, features=routes["features"][:5])
    (out / "routes.geojson").write_text(json.dumps(cut))
    refused("routes.geojson", "does not match summary.json")
    routes["features"][0]["properties"]["vehicle"] = "NOBODY"
    (out / "routes.geojson").write_text(json.dumps(routes))
    refused("routes.geojson", "NOBODY")
    (out / "task_graph.json").write_text('{"schema": "farmroute.task_graph/1"}')
    refused("task_graph.json", "damaged task graph")
    (out / "task_graph.json").write_text('{"schema": "other/9"}')
    refused("task_graph.json", "schema", "other/9")


def test_transfer_geometry_has_the_length_of_the_table(dk_problem):
    # without turning correction a transfer's drawn path is as long as its D/O/E entry
    import dataclasses

    from farmroute.problem.build import problem_from

    p = problem_from(dk_problem.field, dataclasses.replace(dk_problem.fleet, turning_radius_m=0.0))
    g = p.graph
    plan = solve(g, "time", solver="greedy").plan
    tl = build_timeline(g, plan)
    for segs in tl.segments:
        for s in segs:
            drawn = float(np.linalg.norm(np.diff(s.xy, axis=0), axis=1).sum())
            assert drawn == pytest.approx(s.length_m, abs=2e-3), s
