"""Road and field speeds (docs/PROBLEM.md "Speeds"): the travel-time tables are the seconds along
the same shortest paths as D/O/E, each edge at its speed, checked against independent sums."""

from __future__ import annotations

import json

import geopandas as gpd
import numpy as np
import pytest
import shapely
import yaml
from typer.testing import CliRunner

from farmroute.cli import app
from farmroute.geometry.speeds import KMH_TO_MPS, SpeedProfile, edge_times_s
from farmroute.plan.evaluate import evaluate
from farmroute.problem.build import speed_profiles
from farmroute.solvers import solve
from tests.conftest import SAMPLES, TIMED_FARM_ROAD_KMH, TIMED_FIELD_KMH, assert_refused


def test_tree_times_equal_the_edges_along_each_shortest_path(timed_problem):
    """paths.times (pointer doubling over the shortest-path trees) = the edge times summed along
    the node path that paths.path_xy draws, for every profile and random pairs."""
    model, fleet = timed_problem.model, timed_problem.fleet
    net, paths = model.network, model.paths
    profiles, _ = speed_profiles(fleet)
    assert len(profiles) == 3
    rng = np.random.default_rng(3)
    src = rng.choice(paths.sources, 12)
    dst = rng.choice(paths.sources, 12)
    for prof in profiles:
        et = edge_times_s(net, prof)
        got = paths.times(src, dst, et, prof)
        for i, a in enumerate(src):
            for j, b in enumerate(dst):
                nodes = paths.node_path(int(a), int(b))
                edge_of = paths.edge_of0 if paths.comp[a] == paths.comp[b] else paths.edge_of1  # corridors
                want = sum(et[edge_of[(min(x, y), max(x, y))]] for x, y in zip(nodes[:-1], nodes[1:]))
                assert got[i, j] == pytest.approx(want, rel=1e-9, abs=1e-9)


def test_seconds_summed_by_kind_of_metres_are_the_edges_seconds(timed_problem):
    """Each edge's metres split by what sets their speed (field, transfer, each road class and
    limit) give its seconds for every profile; the tables summed by kind along the paths (the
    build's way with more profiles than kinds) are those summed edge by edge."""
    from farmroute.geometry.speeds import edge_metres_by_speed, speed_of
    from farmroute.problem.build import _timer

    model, fleet = timed_problem.model, timed_problem.fleet
    net, paths = model.network, model.paths
    profiles, _ = speed_profiles(fleet)
    metres, keys = edge_metres_by_speed(net)
    assert len(keys) > 2  # field, transfer and at least one road kind
    np.testing.assert_allclose(metres.sum(0), net.edge_length_m, rtol=1e-12)
    for prof in profiles:
        by_kind = sum(metres[c] / speed_of(prof, key) for c, key in enumerate(keys))
        np.testing.assert_allclose(by_kind, edge_times_s(net, prof), rtol=1e-12)
    flat = net.entrance_node.reshape(-1)
    by_edge, by_sum = _timer(net, paths, profiles, by_kind=False), _timer(net, paths, profiles, by_kind=True)
    for p in range(len(profiles)):
        want = by_edge(flat, flat, p)
        got = by_sum(flat, flat, p)
        assert (np.isfinite(got) == np.isfinite(want)).all()
        f = np.isfinite(want)
        np.testing.assert_allclose(got[f], want[f], rtol=1e-9, atol=1e-9)


def test_uniform_profile_times_are_distances_over_the_speed(synthetic_problem):
    model = synthetic_problem.model
    prof = SpeedProfile(6.0, 6.0, ())
    assert prof.uniform_on(model.network)
    src = model.network.entrance_node.reshape(-1)[:20]
    got = model.paths.times(src, src, edge_times_s(model.network, prof), prof)
    np.testing.assert_allclose(got, model.paths.distances(src, src) / 6.0, rtol=1e-9, atol=1e-9)


def test_speed_of_each_edge_kind(timed_problem):
    """Roads at min(transfer, cap), rings and corridors at the field speed, straight edges split
    by their metres inside a plot."""
    net = timed_problem.model.network
    profiles, _ = speed_profiles(timed_problem.fleet)
    prof = profiles[0]  # T1: 25 km/h transfer, 10 km/h in plots, farm roads 15 km/h
    assert prof.road_mps("", None) == pytest.approx(TIMED_FARM_ROAD_KMH * KMH_TO_MPS)
    assert prof.road_mps("primary", 20.0) == pytest.approx(20 * KMH_TO_MPS)  # a way's maxspeed
    et = edge_times_s(net, prof)
    v = net.edge_length_m / np.maximum(et, 1e-12)
    road = np.array([c >= 0 and net.chain_highway[c] is not None for c in net.edge_chain])
    ring = (net.edge_chain >= 0) & ~road
    assert road.any() and ring.any()
    np.testing.assert_allclose(v[road & (net.edge_length_m > 1)], TIMED_FARM_ROAD_KMH * KMH_TO_MPS)
    np.testing.assert_allclose(v[ring & (net.edge_length_m > 1)], TIMED_FIELD_KMH[0] * KMH_TO_MPS)


def test_graph_times_and_every_solver_figure(timed_problem):
    """The graph carries times (the fleet's speeds differ); ls and greedy plan on them and the
    evaluator's time is the travel-time tables' sum, not metres over the transfer speed."""
    g = timed_problem.graph
    assert g.times is not None and g.times.n_profiles == 3
    for solver in ("greedy", "ls"):
        res = solve(g, "time", solver=solver, seed=0)
        e = evaluate(g, res.plan)
        naive = e.transfer_m / g.transfer_speed_mps + e.work_m / g.work_speed_mps
        assert (e.time_s >= naive - 1e-6).all() and (e.time_s > naive + 1).any()  # slower in plots and on roads


def _pieces_time_s(line_xy: np.ndarray, plots, roads, field_mps: float, road_mps: float, vf: float) -> float:
    """A drawn leg's time from its geometry alone: cut into 0.25 m pieces, each inside a plot at
    the field speed, else on a road (within 0.5 m) at the road's speed, else at the transfer speed."""
    line = shapely.LineString(line_xy)
    n = max(int(np.ceil(line.length / 0.25)), 1)
    step = line.length / n
    mids = shapely.line_interpolate_point(line, (np.arange(n) + 0.5) * step)
    inside = shapely.contains(plots, mids)
    on_road = shapely.dwithin(roads, mids, 0.5)
    speed = np.where(inside, field_mps, np.where(on_road, road_mps, vf))
    return float((step / speed).sum())


def test_a_legs_time_is_its_pieces_over_their_speeds(timed_problem, tmp_path):
    """From routes.geojson alone (and the field file's plots and roads): every transfer leg's
    duration equals its drawn pieces' lengths over their speeds (to 2 %: the pieces where a
    connector meets a road or a plot edge are classed by a 0.5 m tolerance)."""
    out = tmp_path / "plan"
    field = SAMPLES / "synthetic" / "fields.geojson"
    r = CliRunner().invoke(
        app,
        ["plan", str(field), timed_problem.fleet.path, "--out", str(out), "--objective", "time", "--solver", "ls"]
        + ["--time-limit", "1"],
    )
    assert r.exit_code == 0, r.output
    routes = gpd.read_file(out / "routes.geojson")
    crs = routes.estimate_utm_crs()
    routes = routes.to_crs(crs)
    src = gpd.read_file(field).to_crs(crs)
    role = src["role"] if "role" in src else None
    plots = shapely.union_all(src[role.isna() | (role == "")].geometry if role is not None else src.geometry)
    roads = shapely.union_all(src[role == "road"].geometry)

    def mps(v, key):
        return v[key + "_mps"] if key + "_mps" in v else v[key + "_kmh"] * KMH_TO_MPS

    speeds = {  # transfer speed, field speed (default: the working speed)
        v["name"]: (mps(v, "transfer_speed"), mps(v, "field_speed" if "field_speed_kmh" in v else "work_speed"))
        for v in yaml.safe_load(open(timed_problem.fleet.path))["vehicles"]
    }
    checked = 0
    for _, f in routes[routes["kind"] == "transfer"].iterrows():
        vf, field_mps = speeds[f["vehicle"]]
        road_mps = min(vf, TIMED_FARM_ROAD_KMH * KMH_TO_MPS)
        want = _pieces_time_s(np.asarray(f.geometry.coords), plots, roads, field_mps, road_mps, vf)
        got = f["end_s"] - f["start_s"]
        assert got == pytest.approx(want, rel=0.02, abs=2.0), (f["vehicle"], f["seq"], got, want)
        checked += f.geometry.length > 50
    assert checked > 5
    summary = json.loads((out / "summary.json").read_text())
    assert summary["totals"]["makespan_s"] == pytest.approx(float(routes["end_s"].max()), abs=0.01)


def test_fleet_speed_keys_are_checked(tmp_path):
    doc = yaml.safe_load((SAMPLES / "synthetic" / "fleet.yaml").read_text())
    doc["operation"]["road_speeds_kmh"] = {"motorway": 60}
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(doc))
    out = tmp_path / "out"
    r = CliRunner().invoke(app, ["plan", str(SAMPLES / "synthetic" / "fields.geojson"), str(bad), "--out", str(out)])
    assert_refused(r, out, "unknown road class 'motorway'", str(bad))
