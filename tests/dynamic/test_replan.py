"""`farmroute replan` against truth: every line once over both phases, withdrawn vehicles, rest
lines, T = 0, phase totals recomputed from the written files, and every bad input."""

from __future__ import annotations

import dataclasses
import itertools
import json
import logging
from pathlib import Path

import numpy as np
import pytest
import yaml
from shapely.geometry import box
from typer.testing import CliRunner

from farmroute.cli import app
from farmroute.dynamic import Phase1, build_phase2, solve_phase2
from farmroute.plan.plan import Plan, validate
from farmroute.plan.timeline import build_timeline
from farmroute.problem.build import build_problem, problem_from
from farmroute.problem.task_graph import TaskGraph
from farmroute.solvers import solve
from tests.conftest import SAMPLES, assert_refused, tree, write_field, write_fleet

runner = CliRunner()


def run(*args):
    return runner.invoke(app, [str(a) for a in args])


def load(folder: Path, name: str):
    return json.loads((folder / name).read_text())


# ------------------------------------------------------------------ independent recomputation


def by_formula(tg: dict, summary: dict) -> dict:
    """docs/PROBLEM.md's formulas in plain Python on task_graph.json + summary.json (not the evaluator)."""
    from tests.plan.test_plan import _waits_by_hand, json_times, leg_s_by_hand

    idx = {x["id"]: k for k, x in enumerate(tg["lines"])}
    D, O, E = tg["D"], tg["O"], tg["E"]
    times = json_times(tg)
    rounds = tg.get("headland") == "last" and any(x.get("kind") == "headland" for x in tg["lines"])
    waits = _waits_by_hand(tg, summary) if rounds else [0.0] * len(tg["vehicles"])
    out = {}
    for k, (v, vt) in enumerate(zip(summary["vehicles"], tg["vehicles"])):
        route = [(idx[s["line"]], s["entrance"]) for s in v["route"]]
        s = sum(D[a][b][1 - ea][eb] for (a, ea), (b, eb) in itertools.pairwise(route))
        if route:
            s += O[k][route[0][0]][route[0][1]] + E[k][route[-1][0]][1 - route[-1][1]]
        work = sum(tg["lines"][i]["length_m"] for i, _ in route)
        vw = vt["work_speed_mps"]
        legs = list(itertools.pairwise([None, *route, None])) if route else []
        s_t = sum(leg_s_by_hand(tg, times, k, a, b) for a, b in legs)  # the transfer's seconds
        out[v["name"]] = {
            "transfer": s,
            "work": work,
            "time": s_t + work / vw + waits[k],  # a round waits for its plot's last line
            "fuel": vt["transfer_fuel_lps"] * s_t + vt["work_fuel_lps"] * work / vw,
        }
    return out


def phase1_from_routes(routes: dict, t: float) -> dict:
    """Per vehicle: what routes.geojson says was driven by t (a running segment pro rata), the
    lines finished and the line being worked (with the entrance and the share done)."""
    out = {}
    for f in routes["features"]:
        p = f["properties"]
        v = out.setdefault(
            p["vehicle"], {"transfer": 0.0, "work": 0.0, "fuel": 0.0, "done": [], "working": None, "segments": []}
        )
        v["segments"].append(f)
        a, b = p["start_s"], p["end_s"]
        share = 1.0 if b <= t else (t - a) / (b - a) if a < t else 0.0
        v["transfer" if p["kind"] == "transfer" else "work"] += share * p["length_m"]
        v["fuel"] += share * p["fuel_l"]
        if p["kind"] == "work" and b <= t:
            v["done"].append(p["line"])
        elif p["kind"] == "work" and a <= t < b:
            v["working"] = (p["line"], p["entrance"], share, f["geometry"]["coordinates"])
    return out


def moment_with(routes: dict, kinds=("work", "transfer")) -> float:
    """A moment at which some vehicle works a line and another is on a transfer (from the file)."""
    feats = routes["features"]
    span = max(f["properties"]["end_s"] for f in feats)
    for t in np.linspace(0.2, 0.8, 61) * span:
        running = {
            f["properties"]["kind"]
            for f in feats
            if f["properties"]["start_s"] < t < f["properties"]["end_s"]
            and f["properties"]["end_s"] - f["properties"]["start_s"] > 5
        }
        if running >= set(kinds):
            return float(t)
    raise AssertionError("no such moment")


@pytest.fixture(scope="module")
def plans(tmp_path_factory):
    root = tmp_path_factory.mktemp("plans")
    out = {}
    for sample in ("dk_farm", "synthetic"):
        d = root / sample
        r = run(
            "plan",
            SAMPLES / sample / "fields.geojson",
            SAMPLES / sample / "fleet.yaml",
            "--objective",
            "time",
            "--solver",
            "greedy",
            "--out",
            d,
        )
        assert r.exit_code == 0, r.stderr
        out[sample] = d
    return out


# ------------------------------------------------------------------ end to end, checked from the files


def _along(coords, share: float, crs: str) -> np.ndarray:
    """The lon/lat point ``share`` of the way along a lon/lat path (measured in metres)."""
    from pyproj import Transformer

    ll = np.asarray(coords, dtype=float)
    xy = np.column_stack(Transformer.from_crs(4326, crs, always_xy=True).transform(ll[:, 0], ll[:, 1]))
    cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(xy, axis=0), axis=1))])
    target = share * cum[-1]
    k = int(np.clip(np.searchsorted(cum, target, side="right") - 1, 0, len(xy) - 2))
    r = 0.0 if cum[k + 1] == cum[k] else (target - cum[k]) / (cum[k + 1] - cum[k])
    p = xy[k] + r * (xy[k + 1] - xy[k])
    return np.array(Transformer.from_crs(crs, 4326, always_xy=True).transform(p[0], p[1]))


@pytest.mark.parametrize("sample, remove", [("dk_farm", ["T2"]), ("synthetic", ["T1", "T3"])])
def test_replan_files_against_truth(plans, sample, remove, tmp_path):
    plan_dir = plans[sample]
    routes1 = load(plan_dir, "routes.geojson")
    tg1 = load(plan_dir, "task_graph.json")
    t = moment_with(routes1)
    out = tmp_path / "re"
    r = run(
        "replan",
        plan_dir,
        "--at",
        f"{t:.3f}s",
        *[a for n in remove for a in ("--remove-vehicle", n)],
        "--solver",
        "ls",
        "--time-limit",
        "0.5",
        "--out",
        out,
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
        "replan.json",
    }
    rep, summary, tg2 = load(out, "replan.json"), load(out, "summary.json"), load(out, "task_graph.json")
    assert rep["schema"] == "farmroute.replan/1" and rep["t_s"] == pytest.approx(t, abs=1e-3)
    p1 = phase1_from_routes(routes1, t)
    lines1 = {x["id"]: x for x in tg1["lines"]}
    lines2 = {x["id"]: x for x in tg2["lines"]}
    route2 = {v["name"]: [s["line"] for s in v["route"]] for v in summary["vehicles"]}

    # every line of the plan exactly once over both phases: finished before T, or finished from
    # its rest in phase 2 (a split line), or worked whole in phase 2
    done = [x for v in p1.values() for x in v["done"]]
    split = {v["working"][0]: name for name, v in p1.items() if v["working"]}
    whole = [x for r in route2.values() for x in r if x in lines1]
    rests = [x for r in route2.values() for x in r if x.endswith("@T") and x[:-2] in lines1]
    assert sorted(done + whole + [x[:-2] for x in rests]) == sorted(lines1)
    assert sorted(x[:-2] for x in rests) == sorted(split)
    for lid, name in split.items():  # the vehicle inside a line finishes it first, same direction
        _, entrance, share, coords = p1[name]["working"]
        assert route2[name][0] == lid + "@T"
        first = next(s for v in summary["vehicles"] if v["name"] == name for s in v["route"][:1])
        assert first["entrance"] == 0
        rest = lines2[lid + "@T"]
        assert rest["length_m"] == pytest.approx((1 - share) * lines1[lid]["length_m"], abs=2e-3)
        np.testing.assert_allclose(
            rest["entrances_lonlat"][1], lines1[lid]["entrances_lonlat"][1 - entrance], atol=1e-7
        )
        here = _along(coords, share, tg1["crs"])  # a line's or a round's path, by length
        np.testing.assert_allclose(rest["entrances_lonlat"][0], here, atol=2e-6)
    for name, v in p1.items():  # a vehicle on a transfer starts from its point (a task of length 0)
        running = [
            f
            for f in v["segments"]
            if f["properties"]["kind"] == "transfer" and f["properties"]["start_s"] < t < f["properties"]["end_s"]
        ]
        if running:
            assert route2[name][0] == name + "@T" and lines2[name + "@T"]["length_m"] == 0
    # a withdrawn vehicle takes nothing new; it ends at its end point
    for name in remove:
        assert all(x.endswith("@T") for x in route2[name]) and len(route2[name]) <= 1
        info = next(v for v in rep["vehicles"] if v["name"] == name)
        assert info["removed"] and info["phase2"]["new_lines"] == 0

    # the figures: phase 1 from the plan's routes.geojson, phase 2 by the formulas, totals = sums
    f2 = by_formula(tg2, summary)
    for v in rep["vehicles"]:
        a, b = p1.get(v["name"], {"transfer": 0, "work": 0, "fuel": 0}), f2[v["name"]]
        assert v["phase1"]["transfer_distance_m"] == pytest.approx(a["transfer"], abs=0.01)
        assert v["phase1"]["work_distance_m"] == pytest.approx(a["work"], abs=0.01)
        assert v["phase1"]["fuel_l"] == pytest.approx(a["fuel"], abs=1e-4)
        assert v["phase2"]["transfer_distance_m"] == pytest.approx(b["transfer"], abs=1e-3)
        assert v["phase2"]["time_s"] == pytest.approx(b["time"], abs=1e-3)
        assert v["total"]["fuel_l"] == pytest.approx(a["fuel"] + b["fuel"], abs=2e-4)
    tot = rep["total"]
    assert tot["transfer_distance_m"] == pytest.approx(
        sum(v["transfer"] for v in p1.values()) + sum(v["transfer"] for v in f2.values()), abs=0.05
    )
    assert tot["work_distance_m"] == pytest.approx(sum(x["length_m"] for x in tg1["lines"]), abs=0.05)
    assert tot["fuel_l"] == pytest.approx(
        sum(v["fuel"] for v in p1.values()) + sum(v["fuel"] for v in f2.values()), abs=1e-3
    )
    assert tot["makespan_s"] == pytest.approx(t + max(v["time"] for v in f2.values()), abs=0.01)
    assert rep["phase1"]["time_s"] == pytest.approx(t, abs=1e-3)
    # phase-2 routes.geojson runs on the operation's clock, from T
    routes2 = load(out, "routes.geojson")["features"]
    assert min(f["properties"]["start_s"] for f in routes2) == pytest.approx(t, abs=1e-3)
    assert max(f["properties"]["end_s"] for f in routes2) == pytest.approx(tot["makespan_s"], abs=0.01)
    assert (out / "map.png").stat().st_size > 30_000
    # the phase-2 folder reads back (simulate), but is not replanned again
    assert run("simulate", out, "--at", "75%").exit_code == 0
    snap = tree(out)
    assert_bad(
        run("replan", out, "--at", "10%", "--out", tmp_path / "again"),
        str(out),
        "replanning a replan",
        out=tmp_path / "again",
    )
    assert tree(out) == snap


def test_replan_at_zero_with_nothing_changed_reproduces_a_valid_plan(plans, tmp_path):
    plan_dir = plans["dk_farm"]
    out = tmp_path / "re0"
    r = run("replan", plan_dir, "--at", "0", "--solver", "greedy", "--objective", "time", "--out", out, "--json")
    assert r.exit_code == 0, r.stderr
    rep = json.loads(r.stdout)
    tg1, s1, s2 = load(plan_dir, "task_graph.json"), load(plan_dir, "summary.json"), load(out, "summary.json")
    # the phase-2 routes are a valid plan of the original task graph, with the same figures there
    g1 = TaskGraph.from_json_dict(tg1)
    idx = {lid: i for i, lid in enumerate(g1.line_ids)}
    plan = Plan.from_lists([[(idx[s["line"]], s["entrance"]) for s in v["route"]] for v in s2["vehicles"]])
    validate(g1, plan)
    f_orig = by_formula(tg1, s2)
    f_new = by_formula(load(out, "task_graph.json"), s2)
    for name in f_orig:
        for key in ("transfer", "work", "time", "fuel"):
            assert f_new[name][key] == pytest.approx(f_orig[name][key], abs=1e-3)
    # greedy on the same problem from the same starts gives the plan greedy made
    assert [v["route"] for v in s2["vehicles"]] == [v["route"] for v in s1["vehicles"]]
    assert rep["phase1"]["transfer_distance_m"] == 0 and rep["phase1"]["fuel_l"] == 0
    assert rep["total"]["makespan_s"] == pytest.approx(s1["totals"]["makespan_s"], abs=0.01)


@pytest.mark.parametrize("sample", ["dk_farm", "synthetic"])
def test_continuing_the_plan_costs_what_was_planned(sample):
    """Phase 1's own continuation, evaluated by the formulas on the phase-2 tables, adds up to the
    plan's figures at any moment: rest lines, vehicles joined to the network mid-transfer
    (roads and free travel) and their turns are all priced as the plan priced them."""
    logging.getLogger("farmroute").setLevel(logging.ERROR)
    pr = build_problem(SAMPLES / sample / "fields.geojson", SAMPLES / sample / "fleet.yaml")
    # the formulas have no waits: the plan with its rounds in any order (the waits: test_precedence)
    pr = problem_from(pr.field, dataclasses.replace(pr.fleet, headland="any"))
    g = pr.graph
    plan = solve(g, "time", solver="greedy").plan
    tl = build_timeline(g, plan)
    phase1 = Phase1(pr.field, pr.fleet, g, plan, tl)
    planned = by_formula(g.to_json_dict(), _summary(g, plan))
    statuses = set()
    for frac in np.linspace(0.0, 0.97, 16):
        t = frac * tl.makespan_s
        p2 = build_phase2(phase1, t)
        g2 = p2.graph
        idx = {lid: i for i, lid in enumerate(g2.line_ids)}
        routes = [
            ([p2.fixed_first[k]] if k in p2.fixed_first else [])
            + [(idx[g.line_ids[i]], e) for i, e in r if g.line_ids[i] in idx]
            for k, r in enumerate(plan.routes)
        ]
        cont = Plan.from_lists(routes)
        validate(g2, cont)
        after = by_formula(g2.to_json_dict(), _summary(g2, cont))
        before = tl.until(t)
        for k, name in enumerate(g.vehicle_names):
            b = before.vehicle_totals(k)
            assert b["transfer_distance_m"] + after[name]["transfer"] == pytest.approx(
                planned[name]["transfer"], abs=0.01
            )
            assert b["work_distance_m"] + after[name]["work"] == pytest.approx(planned[name]["work"], abs=0.01)
            assert b["fuel_l"] + after[name]["fuel"] == pytest.approx(planned[name]["fuel"], abs=1e-4)
            if cont.routes[k]:
                assert t + after[name]["time"] == pytest.approx(planned[name]["time"], abs=0.01)
        statuses |= {s.status for s in p2.states}
    assert {"working", "transfer", "at start"} <= statuses


def _summary(g, plan) -> dict:
    return {
        "vehicles": [
            {"name": v.name, "route": [{"line": g.line_ids[i], "entrance": e} for i, e in plan.routes[k]]}
            for k, v in enumerate(g.vehicles)
        ]
    }


# ------------------------------------------------------------------ field increase


@pytest.fixture(scope="module")
def farm(tmp_path_factory):
    d = tmp_path_factory.mktemp("farm")
    fleet = write_fleet(
        d / "fleet.yaml",
        width=12,
        depot=(-40, -40),
        radius=4.0,
        vehicles=[
            {
                "name": n,
                "work_speed_kmh": w,
                "transfer_speed_kmh": 20.0,
                "work_fuel_lph": 30.0,
                "transfer_fuel_lph": 20.0,
            }
            for n, w in (("T1", 8.0), ("T2", 10.0), ("T3", 9.0))
        ],
    )
    plots = {"A": box(0, 0, 300, 200), "B": box(340, 0, 600, 240), "C": box(0, 260, 280, 480)}
    full = write_field(d / "full.geojson", plots, depot=(-40, -40))
    first = write_field(d / "first.geojson", {k: plots[k] for k in "AB"}, depot=(-40, -40))
    added = write_field(d / "added.geojson", {"C": plots["C"]})
    overlap = write_field(d / "overlap.geojson", {"X": box(250, 150, 330, 300)})
    plan_dir = d / "plan"
    r = run("plan", first, fleet, "--objective", "time", "--out", plan_dir)
    assert r.exit_code == 0, r.stderr
    return {"fleet": fleet, "full": full, "added": added, "overlap": overlap, "plan": plan_dir}


def test_added_plots_join_the_problem(farm, tmp_path):
    out = tmp_path / "re"
    r = run(
        "replan",
        farm["plan"],
        "--at",
        "50%",
        "--add-plots",
        farm["added"],
        "--solver",
        "ls",
        "--time-limit",
        "0.5",
        "--out",
        out,
    )
    assert r.exit_code == 0, r.stderr
    rep, s2, tg2 = load(out, "replan.json"), load(out, "summary.json"), load(out, "task_graph.json")
    t = rep["t_s"]
    # the lines of the whole farm, from the field model run on one file with all three plots
    truth = build_problem(farm["full"], farm["fleet"]).graph
    p1 = phase1_from_routes(load(farm["plan"], "routes.geojson"), t)
    done = [x for v in p1.values() for x in v["done"]]
    worked2 = [s["line"] for v in s2["vehicles"] for s in v["route"]]
    rests = [x[:-2] for x in worked2 if x.endswith("@T") and "-" in x]
    full = [x for x in worked2 if not x.endswith("@T")]
    assert sorted(done + rests + full) == sorted(truth.line_ids)
    lines2 = {x["id"]: x for x in tg2["lines"]}
    for i, lid in enumerate(truth.line_ids):
        if lid.startswith("C-"):
            assert lines2[lid]["length_m"] == pytest.approx(truth.length_m[i], abs=1e-3)
            np.testing.assert_allclose(lines2[lid]["entrances_lonlat"], truth.entrances_lonlat[i], atol=1e-7)
    assert rep["changes"]["added_plots"] == ["C"] and rep["changes"]["added_lines"] == sum(
        lid.startswith("C-") for lid in truth.line_ids
    )
    assert [p["id"] for p in tg2["plots"] if p["added"]] == ["C"]
    f2 = by_formula(tg2, s2)
    assert rep["phase2"]["transfer_distance_m"] == pytest.approx(sum(v["transfer"] for v in f2.values()), abs=0.01)


# ------------------------------------------------------------------ bad input: one message, exit 2, nothing written


def assert_bad(r, *needles, out, before=None):
    """Exit 2, every needle in the one message on stderr, no traceback, nothing written to
    ``out`` (see tests.conftest.assert_refused)."""
    return assert_refused(r, out, *needles, before=before)


@pytest.mark.parametrize(
    "args, needles",
    [
        (["--at", "50%", "--remove-vehicle", "T9"], ["--remove-vehicle", "unknown vehicle 'T9'", "T1, T2, T3"]),
        (
            ["--at", "50%", "--remove-vehicle", "T1", "--remove-vehicle", "T2", "--remove-vehicle", "T3"],
            ["--remove-vehicle", "removing every vehicle"],
        ),
        (["--at", "150%"], ["--at", "outside the plan"]),
        (["--at", "99h"], ["--at", "356,400 s is outside the plan"]),
        (["--at", "soon"], ["--at", "cannot read the moment 'soon'"]),
        (["--at", "100%"], ["--at", "nothing to replan"]),
        (["--at", "50%", "--solver", "nope"], ["--solver", "unknown solver 'nope'"]),
        (["--at", "50%", "--objective", "speed"], ["--objective", "'speed' is not one of"]),
    ],
)
def test_bad_replan_options(farm, tmp_path, args, needles):
    out = tmp_path / "re"
    assert_bad(run("replan", farm["plan"], *args, "--out", out), *needles, out=out)


def test_added_plots_overlapping_the_plan_are_refused(farm, tmp_path):
    out = tmp_path / "re"
    assert_bad(
        run("replan", farm["plan"], "--at", "50%", "--add-plots", farm["overlap"], "--out", out),
        "overlap.geojson",
        "plot X overlaps plot A of the plan",
        out=out,
    )
    same_id = write_field(tmp_path / "same.geojson", {"A": box(0, 600, 200, 800)})
    assert_bad(
        run("replan", farm["plan"], "--at", "50%", "--add-plots", same_id, "--out", out),
        "plot id 'A' is already a plot of the plan",
        out=out,
    )


def test_neighbouring_added_plots_may_share_a_boundary(farm, tmp_path):
    """A sliver along a shared boundary (rounded coordinates) is no overlap; a real one is."""
    from farmroute.dynamic.phase2 import _merge_fields
    from farmroute.errors import InputError
    from farmroute.io.fields import read_field_file
    from farmroute.io.projection import FarmFrame

    plan = read_field_file(farm["full"].parent / "first.geojson")
    frame = FarmFrame.for_crs("EPSG:32632")
    sliver = read_field_file(write_field(tmp_path / "n.geojson", {"N": box(299.9, -300, 600, 0.05)}))
    merged = _merge_fields(plan, sliver, frame)
    assert [q.id for q in merged.plots] == ["A", "B", "N"]
    real = read_field_file(write_field(tmp_path / "o.geojson", {"O": box(200, -300, 600, 20)}))
    with pytest.raises(InputError, match="plot O overlaps plot A"):
        _merge_fields(plan, real, frame)


def test_plan_folders_of_another_schema_or_without_inputs(farm, tmp_path):
    import shutil

    out = tmp_path / "re"
    other = tmp_path / "other"
    shutil.copytree(farm["plan"], other)
    doc = load(other, "summary.json")
    (other / "summary.json").write_text(json.dumps({**doc, "schema": "farmroute.plan/9"}))
    assert_bad(run("replan", other, "--at", "50%", "--out", out), "farmroute.plan/1", out=out)
    tg = load(farm["plan"], "task_graph.json")
    shutil.copy(farm["plan"] / "summary.json", other / "summary.json")
    (other / "task_graph.json").write_text(json.dumps({**tg, "schema": "farmroute.task_graph/0"}))
    assert_bad(run("replan", other, "--at", "50%", "--out", out), "farmroute.task_graph/1", out=out)
    # a plan folder that does not name its inputs: say how to give them, then it works with them
    shutil.copy(farm["plan"] / "task_graph.json", other / "task_graph.json")
    (other / "summary.json").write_text(json.dumps({k: v for k, v in doc.items() if k != "inputs"}))
    assert_bad(run("replan", other, "--at", "50%", "--out", out), "--field FIELD --fleet FLEET", out=out)
    first = farm["full"].parent / "first.geojson"
    r = run("replan", other, "--at", "50%", "--field", first, "--fleet", farm["fleet"], "--out", out)
    assert r.exit_code == 0, r.stderr
    # inputs that no longer give the plan's lines, or more plots than the plan has
    out2 = tmp_path / "re2"
    moved = write_field(
        tmp_path / "moved.geojson", {"A": box(0, 0, 330, 200), "B": box(340, 0, 600, 240)}, depot=(-40, -40)
    )
    assert_bad(
        run("replan", other, "--at", "50%", "--field", moved, "--fleet", farm["fleet"], "--out", out2),
        "moved.geojson",
        "the inputs changed since the plan",
        out=out2,
    )
    assert_bad(
        run("replan", other, "--at", "50%", "--field", farm["full"], "--fleet", farm["fleet"], "--out", out2),
        "plot(s) C that the plan does not",
        "--add-plots",
        out=out2,
    )


def test_solve_phase2_keeps_withdrawn_vehicles_out():
    logging.getLogger("farmroute").setLevel(logging.ERROR)
    pr = build_problem(SAMPLES / "synthetic" / "fields.geojson", SAMPLES / "synthetic" / "fleet.yaml")
    g = pr.graph
    plan = solve(g, "time", solver="greedy").plan
    tl = build_timeline(g, plan)
    p2 = build_phase2(Phase1(pr.field, pr.fleet, g, plan, tl), 0.4 * tl.makespan_s, ("T2",))
    seen = []

    def fake_solver(sub, fixed):
        seen.append((sub.vehicle_names, fixed))
        return solve(sub, "distance", solver="greedy", fixed_first=fixed)

    plan2 = solve_phase2(p2, fake_solver).plan
    validate(p2.graph, plan2)
    names, _ = seen[0]
    assert names == ("T1", "T3")  # the solver sees only the vehicles that stay
    k2 = g.vehicle_names.index("T2")
    assert list(plan2.routes[k2]) == ([p2.fixed_first[k2]] if k2 in p2.fixed_first else [])


# ------------------------------------------------------------------ the dynamic benchmark


def test_dynamic_benchmark_on_a_small_set(tmp_path):
    from farmroute.benchmark_dynamic import dynamic_case
    from farmroute.io.fields import read_field_file
    from farmroute.io.fleet import load_fleet

    sets = tmp_path / "set"
    assert (
        run(
            "generate",
            "--count",
            "2",
            "--seed",
            "4",
            "--plots",
            "4",
            "--vehicles",
            "3-4",
            "--out",
            sets,
            "--workers",
            "1",
        ).exit_code
        == 0
    )
    scen = min((sets / "scenarios").iterdir())
    field, fleet = read_field_file(scen / "fields.geojson"), load_fleet(scen / "fleet.yaml")
    first, added, removed = dynamic_case(field, fleet, "field-increase", "x", 0)
    assert len(added.plots) == 2 and len(first.plots) == len(field.plots) - 2 and removed == ()
    assert {p.id for p in first.plots} | {p.id for p in added.plots} == {p.id for p in field.plots}
    _, none, removed = dynamic_case(field, fleet, "vehicle-decrease", "x", 0)
    assert none is None and len(removed) == len(fleet.vehicles) - 2
    assert dynamic_case(field, fleet, "vehicle-decrease", "x", 0)[2] == removed  # drawn per scenario, repeatable

    for mode, at in (("field-increase", "50%"), ("vehicle-decrease", "50%,25%")):
        out = tmp_path / mode
        r = run(
            "benchmark",
            "--set",
            sets,
            "--dynamic",
            mode,
            "--at",
            at,
            "--solvers",
            "greedy,random",
            "--objectives",
            "time",
            "--workers",
            "1",
            "--out",
            out,
        )
        assert r.exit_code == 0, r.stderr
        doc = load(out, "benchmark.json")
        assert doc["schema"] == "farmroute.benchmark.dynamic/1" and doc["meta"]["mode"] == mode
        runs = doc["runs"]
        assert len(runs) == 2 * 2 * len(at.split(",")) and not any(x["error"] for x in runs)
        for x in runs:  # two-phase totals: phase 1 + phase 2, makespan from T on
            assert x["distance_m"] == pytest.approx(
                x["phase1"]["transfer_distance_m"] + x["phase2"]["transfer_distance_m"], abs=0.01
            )
            assert x["time_s"] == pytest.approx(x["t_s"] + x["phase2"]["makespan_s"], abs=0.01)
        assert "greedy-t" in (out / "benchmark.md").read_text() and (out / "benchmark.png").exists()
    assert_bad(
        run("benchmark", "--set", sets, "--dynamic", "vehicle-decrease", "--at", "120%", "--out", tmp_path / "x"),
        "--at",
        "120%",
        out=tmp_path / "x",
    )


def _drawn_m(xy: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(xy, axis=0), axis=1).sum()) if len(xy) > 1 else 0.0


@pytest.fixture(scope="module")
def generated_plan(tmp_path_factory):
    """A generated farm (turning radius > 0) planned with greedy."""
    root = tmp_path_factory.mktemp("generated")
    args = ["--count", "1", "--seed", "11", "--plots", "3", "--vehicles", "3", "--workers", "1"]
    assert run("generate", *args, "--out", root / "set").exit_code == 0
    scen = min((root / "set" / "scenarios").iterdir())
    fleet = yaml.safe_load((scen / "fleet.yaml").read_text())
    assert fleet["operation"]["turning_radius_m"] > 0
    out = root / "plan"
    r = run(
        "plan", scen / "fields.geojson", scen / "fleet.yaml", "--objective", "time", "--solver", "greedy", "--out", out
    )
    assert r.exit_code == 0, r.stderr
    return out, [v["name"] for v in fleet["vehicles"]]


MOMENTS = (5, 15, 25, 35, 45, 50, 55, 65, 75, 85, 95)  # % of the makespan


@pytest.mark.parametrize(
    "sample, remove",
    [
        ("dk_farm", ()),
        ("dk_farm", ("T1",)),
        ("synthetic", ()),
        ("synthetic", ("T2",)),
        ("generated", ()),
        ("generated", 1),
    ],
)
def test_replanned_legs_are_drawn_as_priced_and_every_line_is_worked_once(plans, generated_plan, sample, remove):
    """At 11 moments: every phase-2 transfer starts where the previous task ends, ends where the
    next begins and is drawn as long as it is priced (1% + 0.5 m), turns included; over both phases
    every line of the plan is worked exactly once, whole. Regression: phase-2 legs between points
    less than ~60 m apart were drawn as one point (np.allclose's relative tolerance on UTM
    northings) while priced at their full length."""
    from farmroute.app.replan import replan
    from farmroute.dynamic.graph import SUFFIX

    logging.getLogger("farmroute").setLevel(logging.ERROR)
    plan_dir = generated_plan[0] if sample == "generated" else plans[sample]
    if remove == 1:
        remove = (generated_plan[1][0],)
    for pct in MOMENTS:
        r = replan(plan_dir, f"{pct}%", remove, solver="greedy")
        g1, t = r.phase1.graph, r.phase2.t_s
        worked = dict.fromkeys(g1.line_ids, 0.0)
        for tl in (r.phase1.timeline.until(t), r.timeline):
            ids = tl.line_ids
            for segs in tl.segments:
                for s in segs:
                    if s.kind == "work" and ids[s.line] != "" and s.length_m > 0:
                        worked[ids[s.line].removesuffix(SUFFIX)] += s.length_m
        for k, lid in enumerate(g1.line_ids):
            assert worked[lid] == pytest.approx(float(g1.length_m[k]), abs=0.01), (sample, pct, lid)
        for segs in r.timeline.segments:
            for n, s in enumerate(segs):
                if s.kind != "transfer":
                    continue
                drawn = _drawn_m(s.xy)
                assert drawn == pytest.approx(s.length_m, rel=0.01, abs=0.5), (sample, pct, s.seq, s.turn)
                if n > 0:
                    assert np.allclose(s.xy[0], segs[n - 1].xy[-1], rtol=0, atol=0.5), (sample, pct, s.seq)
                if n + 1 < len(segs):
                    assert np.allclose(s.xy[-1], segs[n + 1].xy[0], rtol=0, atol=0.5), (sample, pct, s.seq)


def test_replan_keeps_the_plans_headland_setting(tmp_path):
    """A plan made with `headland: skip` (or before rounds existed) replans as it was planned,
    even when the fleet file given now says (or defaults to) `last`."""
    from farmroute.app.replan import replan
    from tests.conftest import write_field, write_fleet

    field = write_field(
        tmp_path / "f.geojson", {"A": box(0, 0, 300, 200), "B": box(350, 0, 600, 180)}, depot=(320, -40)
    )
    skip = write_fleet(tmp_path / "skip.yaml", width=12.0, radius=6.0, mode="skip")
    r = run("plan", field, skip, "--solver", "greedy", "--out", tmp_path / "plan")
    assert r.exit_code == 0, r.stderr
    later = write_fleet(tmp_path / "later.yaml", width=12.0, radius=6.0, mode=None)  # the default: last
    res = replan(tmp_path / "plan", "50%", solver="greedy", fleet=later)
    assert res.phase2.graph.headland == "skip" and "headland" not in res.phase2.graph.task_kind
