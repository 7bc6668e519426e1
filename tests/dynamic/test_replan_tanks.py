"""Replanning a plan with tanks and working days: each vehicle's tank level, day and time at T.

The truth: phase 1's own continuation from T (the rest of every route with the rest of its stops)
driven on the phase-2 task graph adds up, with what was driven up to T, to the plan's figures for
every vehicle, whatever it is doing at T (working, on a service leg, serving, driving home, home
between days, driving out); and the split on the phase-2 graph finds stops no worse."""

from __future__ import annotations

import dataclasses
import json
import logging

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from farmroute.cli import app
from farmroute.dynamic import Phase1, build_phase2
from farmroute.io.fields import read_field_file
from farmroute.io.fleet import load_fleet
from farmroute.plan.plan import Plan, Stop
from farmroute.plan.stops import place_stops, simulate
from farmroute.plan.timeline import build_timeline
from farmroute.problem.build import problem_from
from farmroute.solvers import solve
from tests.conftest import SAMPLES

runner = CliRunner()
FIELD = SAMPLES / "dk_farm" / "fields.geojson"
SPRAYERS = SAMPLES / "dk_farm" / "sprayers.yaml"


def _fleet(tmp_path, material: str, capacity: float, shift_h: float | None, speeds: bool = False):
    doc = yaml.safe_load(SPRAYERS.read_text())
    doc["operation"]["material"] = material
    for v in doc["vehicles"]:
        v["capacity"] = capacity
        if speeds:  # inside plots at half the transfer speed: the legs on the travel-time tables
            v["field_speed_kmh"] = 0.5 * v["transfer_speed_kmh"]
        if shift_h is None:
            v.pop("shift_h", None)
        else:
            v["shift_h"] = shift_h
    path = tmp_path / "fleet.yaml"
    path.write_text(yaml.safe_dump(doc))
    return load_fleet(path)


def _moments(tl) -> list[float]:
    """A moment inside the first piece of every kind each vehicle drives, and in its nights."""
    out = []
    for segs in tl.segments:
        seen = set()
        for a, b in zip(segs, segs[1:]):
            key = (a.kind, a.leg)
            if key not in seen and a.end_s > a.start_s:
                seen.add(key)
                out.append(0.5 * (a.start_s + a.end_s))
            if a.leg == "home" and b.start_s > a.end_s + 1.0:  # home between two days
                out.append(0.5 * (a.end_s + b.start_s))
    return sorted(set(out))


def _rest_of_stop(stop: Stop, legs_begun: set[str]) -> str | None:
    """What is left at T of a stop whose gap is being driven (``legs_begun``: the legs of the gap
    begun by T: "service" for the way to the point, "serve", "home", "out")."""
    served, out = "serve" in legs_begun, "out" in legs_begun
    if stop.kind == "service":
        return None if served else "service"
    if stop.kind == "break":
        return None if out else "break"
    if stop.kind == "service_break":
        return None if out else ("break" if served else "service_break")
    # break_service: home, the night, out to the point, serve, on to the task
    if served:
        return None
    return "service" if out else "break_service"


def _continuation(g1, plan1, tl1, p2, t: float) -> Plan:
    """Phase 1's routes and stops from ``t`` on, as a plan on the phase-2 graph."""
    g2 = p2.graph
    idx = {lid: i for i, lid in enumerate(g2.line_ids)}
    routes, stops = [], []
    for k, (route, st) in enumerate(zip(plan1.routes, plan1.stops)):
        s = p2.states[k]
        segs = tl1.segments[k]
        c = sum(1 for x in segs if x.kind == "work" and x.end_s <= t)  # tasks done
        if s.status in ("finished", "unused") or c == len(route) and s.status != "transfer":
            routes.append([])
            stops.append(())
            continue
        by_gap = {x.before: x for x in st}
        if s.status in ("working", "transfer"):
            first = 1 if s.status == "transfer" else 0
            r2 = [p2.fixed_first[k]] + [(idx[g1.line_ids[i]], e) for i, e in route[c + 1 - first :]]
            shift = c - first  # phase-1 gap g is phase-2 gap g - shift
        else:  # at start, or home between days: the rest from its yard
            r2 = [(idx[g1.line_ids[i]], e) for i, e in route[c:]]
            shift = c
        s2 = [Stop(b - shift, x.kind, x.point) for b, x in by_gap.items() if b - shift >= 1 and b > c]
        if c in by_gap and s.status != "working":  # the gap being driven (or slept in) at T
            last_work = max((x.end_s for x in segs if x.kind == "work" and x.end_s <= t), default=-np.inf)
            begun = {x.leg for x in segs if x.start_s >= last_work and x.start_s <= t and x.kind == "transfer"}
            if s.status == "resting":
                begun |= {"home", "serve"} if by_gap[c].kind == "service_break" else {"home"}
            rest = _rest_of_stop(by_gap[c], begun)
            gap = c - shift
            if rest is not None and (gap >= 1 or s.status == "resting"):
                s2.append(Stop(gap, rest, by_gap[c].point))
        routes.append(r2)
        stops.append(tuple(sorted(s2, key=lambda x: x.before)))
    return Plan.from_lists(routes).with_stops(stops)


CASES = {
    "apply, tanks and days": ("apply", 1500.0, 1.5),
    "collect, tanks and days": ("collect", 1800.0, 1.5),
    "apply, tanks only": ("apply", 1500.0, None),
    "days only": (None, None, 1.0),
    "apply, tanks and days, field speeds": ("apply", 1500.0, 1.5, True),
}


@pytest.mark.parametrize("case", list(CASES))
def test_continuing_a_plan_with_tanks_and_days_costs_what_was_planned(case, tmp_path):
    logging.getLogger("farmroute").setLevel(logging.ERROR)
    material, capacity, shift_h, *speeds = CASES[case]
    if material is None:
        doc = yaml.safe_load(SPRAYERS.read_text())
        for key in ("material", "rate_per_ha", "unit", "service_time_min", "service_points"):
            doc["operation"].pop(key)
        for v in doc["vehicles"]:
            v.pop("capacity")
            v["shift_h"] = shift_h
        (tmp_path / "fleet.yaml").write_text(yaml.safe_dump(doc))
        fleet = load_fleet(tmp_path / "fleet.yaml")
    else:
        fleet = _fleet(tmp_path, material, capacity, shift_h, bool(speeds))
    fleet = dataclasses.replace(fleet, headland="any")  # no waits: the continuation is the plan's exactly
    field = read_field_file(FIELD)
    g = problem_from(field, fleet).graph
    assert g.times is not None  # inside plots at the working speed (the default) or at half the transfer speed
    plan = solve(g, "distance", solver="greedy").plan
    tl = build_timeline(g, plan)
    planned = simulate(g, plan)
    phase1 = Phase1(field, fleet, g, plan, tl)
    statuses, legs = set(), set()
    for t in _moments(tl):
        p2 = build_phase2(phase1, t)
        g2 = p2.graph
        cont = _continuation(g, plan, tl, p2, t)
        after = simulate(g2, cont)
        before = tl.until(t)
        for k, name in enumerate(g.vehicle_names):
            assert not after[k].violations, (t, after[k].violations)
            b = before.vehicle_totals(k)
            assert b["transfer_distance_m"] + after[k].transfer_m == pytest.approx(planned[k].transfer_m, abs=0.05), (
                name,
                t,
            )
            assert b["work_distance_m"] + after[k].work_m == pytest.approx(planned[k].work_m, abs=0.05)
            assert b["fuel_l"] + after[k].fuel_l == pytest.approx(planned[k].fuel_l, abs=1e-3), (name, t)
            if cont.routes[k]:
                assert t + after[k].time_s == pytest.approx(planned[k].time_s, abs=0.05), (name, t)
                assert after[k].days == planned[k].days
        # the split on the phase-2 graph: no worse than the plan's own stops from T on
        placed = place_stops(g2, cont.without_stops(), "distance")
        assert sum(d.transfer_m for d in simulate(g2, placed)) <= sum(d.transfer_m for d in after) + 1e-6
        statuses |= {s.status for s in p2.states}
        legs |= {s.leg for s in p2.states if s.status == "transfer"}
    assert {"working", "transfer"} <= statuses
    if shift_h is not None:
        assert "resting" in statuses and "out" in legs  # (the drive home from the depot is 0 m here)
    if material is not None:
        assert {"service", "serve"} <= legs


@pytest.fixture(scope="module")
def sprayed(tmp_path_factory):
    d = tmp_path_factory.mktemp("replan-tanks")
    doc = yaml.safe_load(SPRAYERS.read_text())
    for v in doc["vehicles"]:
        v["capacity"] = 1500
        v["shift_h"] = 1.5
    (d / "fleet.yaml").write_text(yaml.safe_dump(doc))
    out = d / "plan"
    args = ["plan", str(FIELD), str(d / "fleet.yaml"), "--objective", "time", "--time-limit", "1", "--out", str(out)]
    r = runner.invoke(app, args)
    assert r.exit_code == 0, r.output
    return out


def test_replan_with_tanks_writes_levels_days_and_drivable_routes(sprayed, tmp_path):
    """The replan command: a vehicle withdrawn at 60%; replan.json has every vehicle's tank
    level and day at T; the phase-2 routes.geojson, checked alone, keeps every tank within its
    capacity from the level at T, every day within its shift, and works every line left."""
    out = tmp_path / "r"
    r = runner.invoke(app, ["replan", str(sprayed), "--at", "60%", "--remove-vehicle", "S2", "--out", str(out)])
    assert r.exit_code == 0, r.output
    rep = json.loads((out / "replan.json").read_text())
    graph = json.loads((out / "task_graph.json").read_text())
    res = graph["resources"]
    caps = dict(zip([v["name"] for v in graph["vehicles"]], res["capacity"]))
    demand = dict(zip([x["id"] for x in graph["lines"]], res["demand"]))
    level = {}
    for v in rep["vehicles"]:
        st = v["state_at_t"]
        assert 0 <= st["tank_level"] <= caps[v["name"]] + 1e-6 and st["unit"] == "L"
        assert st["day"] >= 1 and 0 <= st["day_time_s"] <= 1.5 * 3600 + 1e-6
        level[v["name"]] = st["tank_level"]
    routes = json.loads((out / "routes.geojson").read_text())
    names = {f"{v['name']}@T" for v in graph["vehicles"]}
    worked = set()
    day_span: dict = {}
    for f in sorted(routes["features"], key=lambda f: (f["properties"]["vehicle"], f["properties"]["seq"])):
        p = f["properties"]
        name = p["vehicle"]
        if p["kind"] == "work":
            level[name] -= demand[p["line"]]
            if p["line"] not in names:  # not a vehicle's position task (a vehicle on a transfer at T)
                worked.add(p["line"].removesuffix("@T"))
            assert p["level"] == pytest.approx(level[name], abs=1e-2)
            assert level[name] >= -1e-6
        if p.get("leg") == "serve":
            level[name] = caps[name]
        lo, hi = day_span.get((name, p["day"]), (np.inf, -np.inf))
        day_span[(name, p["day"])] = (min(lo, p["start_s"]), max(hi, p["end_s"]))
    for (name, day), (lo, hi) in day_span.items():
        assert -1e-6 <= lo and hi <= 1.5 * 3600 + 1e-3, (name, day, lo, hi)  # on the clock of its day
    # every line: worked by T in phase 1 (its routes.geojson, on the working clock) or in phase 2
    t = rep["t_s"]
    done, planned = set(), set()
    for f in json.loads((sprayed / "routes.geojson").read_text())["features"]:
        p = f["properties"]
        if p["kind"] == "work":
            planned.add(p["line"])
            if (p["day"] - 1) * 1.5 * 3600 + p["end_s"] <= t + 1e-6:
                done.add(p["line"])
    assert done and worked and not done & worked and done | worked == planned
    r = runner.invoke(app, ["simulate", str(out), "--at", "90%"])  # read back: stops and routes agree
    assert r.exit_code == 0, r.output


def test_a_plan_folder_read_back_has_the_legs_of_its_timeline(sprayed):
    """routes.geojson writes a plain transfer's leg as null; read back it is "" again, as in the
    timeline the plan was written from (replan tells a plain transfer by it)."""
    from farmroute.outputs.plan_folder import PlanFolder

    legs = {s.leg for segs in PlanFolder.read(sprayed).timeline.segments for s in segs}
    assert "" in legs and legs <= {"", "service", "serve", "home", "out"}


def test_a_vehicle_home_between_days_at_t_is_resting_and_back_when_it_came_home(tmp_path):
    """Replanned in a night: the vehicle that worked is `resting` with its tank as it came home;
    given nothing more, it is back when its drive home ended (not at 0)."""
    doc = yaml.safe_load(SPRAYERS.read_text())
    for v in doc["vehicles"]:
        v["shift_h"] = 1.0
    (tmp_path / "fleet.yaml").write_text(yaml.safe_dump(doc))
    plan = tmp_path / "plan"
    args = ["plan", str(FIELD), str(tmp_path / "fleet.yaml"), "--objective", "distance", "--time-limit", "1"]
    assert runner.invoke(app, [*args, "--out", str(plan)]).exit_code == 0
    feats = json.loads((plan / "routes.geojson").read_text())["features"]
    home = [f["properties"] for f in feats if f["properties"].get("leg") == "home"]
    assert home, "the plan has no day break"
    h = home[0]
    came_home = (h["day"] - 1) * 3600 + h["end_s"]
    at = came_home + min(60.0, (h["day"] * 3600 - came_home) / 2)  # after it came home, in the same day
    out = tmp_path / "r"
    r = runner.invoke(app, ["replan", str(plan), "--at", f"{at:.0f}s", "--time-limit", "1", "--out", str(out)])
    assert r.exit_code == 0, r.output
    rep = json.loads((out / "replan.json").read_text())
    v = next(x for x in rep["vehicles"] if x["name"] == h["vehicle"])
    assert v["state_at_t"]["status"] == "resting" and v["state_at_t"]["day"] == h["day"]
    if not v["phase2"]["route"]:
        assert v["total"]["completion_s"] == pytest.approx(came_home, abs=0.01)
    else:
        assert v["total"]["completion_s"] > at


def test_a_withdrawn_vehicle_serving_at_t_reads_back(sprayed, tmp_path):
    """A vehicle withdrawn while it stands at a service point: its phase-2 route is the rest of
    the stop, then its position; the replan folder reads back (simulate) with that extra piece."""
    feats = json.loads((sprayed / "routes.geojson").read_text())["features"]
    serve = [
        f["properties"]
        for f in feats
        if f["properties"].get("leg") == "serve" and f["properties"]["end_s"] > f["properties"]["start_s"] + 2
    ]
    if not serve:
        pytest.skip("the plan has no service stop")
    p = serve[0]
    t = (p["day"] - 1) * 1.5 * 3600 + 0.5 * (p["start_s"] + p["end_s"])
    out = tmp_path / "r"
    args = ["replan", str(sprayed), "--at", f"{t:.0f}s", "--remove-vehicle", p["vehicle"], "--out", str(out)]
    r = runner.invoke(app, args)
    assert r.exit_code == 0, r.output
    legs = [f["properties"] for f in json.loads((out / "routes.geojson").read_text())["features"]]
    mine = [q for q in legs if q["vehicle"] == p["vehicle"]]
    assert mine[0].get("leg") == "serve"
    r = runner.invoke(app, ["simulate", str(out), "--at", "90%"])
    assert r.exit_code == 0, r.output
