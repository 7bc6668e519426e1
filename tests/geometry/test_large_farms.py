"""Large farms (issue 19): the block shortest paths, the reduced visibility graph, the plots'
metres by crossings, the tables file and the fallback of a network too small for the farm.

Truth here is the exact all-pairs computation (NetworkPaths over the full visibility graph, a
segment cut by shapely against the union of the plots) on farms small enough for it."""

from __future__ import annotations

import json

import numpy as np
import pytest
import shapely
from shapely.geometry import Polygon, box

import farmroute.geometry.network as network
from farmroute.geometry.block_paths import BlockPaths, shortest_paths
from farmroute.geometry.network import FreeTravel
from farmroute.geometry.paths import NetworkPaths
from farmroute.io.fields import read_field_file
from farmroute.io.fleet import load_fleet
from farmroute.plan.evaluate import evaluate
from farmroute.problem.build import problem_from
from farmroute.scenarios.generator import dump_field, dump_fleet
from farmroute.scenarios.large import large_farm


def _farm(tmp_path, n_fields=9, width_m=24.0, n_vehicles=3, seed=0):
    field, fleet = large_farm(n_fields, width_m, n_vehicles, seed=seed)
    (tmp_path / "f.geojson").write_text(dump_field(field))
    (tmp_path / "fleet.yaml").write_text(dump_fleet(fleet))
    return problem_from(read_field_file(tmp_path / "f.geojson"), load_fleet(tmp_path / "fleet.yaml"))


@pytest.fixture(scope="module")
def farm(tmp_path_factory):
    return _farm(tmp_path_factory.mktemp("farm"))


def _length(xy: np.ndarray) -> float:
    return float(np.hypot(*np.diff(xy, axis=0).T).sum())


def test_the_generator_lays_a_grid_of_separate_fields_the_same_every_time():
    a, fleet = large_farm(12, 12.0, 4, seed=3)
    b, _ = large_farm(12, 12.0, 4, seed=3)
    assert a == b and len(a["features"]) == 12 and len(fleet["vehicles"]) == 4
    polys = [shapely.geometry.shape(f["geometry"]) for f in a["features"]]
    assert all(p.is_valid and p.area > 0 for p in polys)
    assert not any(p.intersects(q) for i, p in enumerate(polys) for q in polys[i + 1 :])  # gaps between


def test_block_paths_are_real_paths_never_shorter_than_the_exact_and_exact_inside_a_plot(farm):
    net = farm.model.network
    exact, block = NetworkPaths.compute(net), BlockPaths.compute(net)
    src = np.r_[net.entrance_node.reshape(-1), net.point_node]
    d0, d1 = exact.distances(src, src), block.distances(src, src)
    assert np.array_equal(np.isfinite(d0), np.isfinite(d1))
    fin = np.isfinite(d0)
    assert (d1[fin] >= d0[fin] - 1e-6).all()
    g = net.node_group[src]
    same = (g[:, None] == g[None, :]) & (g[:, None] >= 0)
    assert np.allclose(d1[same & fin], d0[same & fin], rtol=0, atol=1e-6)  # inside a plot: exact
    pts = np.isin(src, net.point_node)
    assert np.allclose(d1[pts][:, fin[pts].all(0)], d0[pts][:, fin[pts].all(0)], atol=1e-6)  # from the yard: exact
    cross = fin & ~same & (d0 > 1)
    assert d1[cross].sum() / d0[cross].sum() < 1.02  # between plots: close
    rng = np.random.default_rng(0)
    for i, j in rng.integers(len(src), size=(150, 2)):
        a, b = int(src[i]), int(src[j])
        assert _length(block.path_xy(a, b)) == pytest.approx(d1[i, j], abs=1e-6, rel=1e-9)


def test_block_times_are_the_edges_seconds_along_the_path_drawn(farm):
    net = farm.model.network
    block = BlockPaths.compute(net)
    src = np.r_[net.entrance_node.reshape(-1), net.point_node]
    et = np.random.default_rng(1).uniform(0.1, 1.0, len(net.edge_u)) * net.edge_length_m
    t = block.times(src, src, et, "test")
    rng = np.random.default_rng(2)
    for i, j in rng.integers(len(src), size=(150, 2)):
        steps = block._best_steps(int(src[i]), int(src[j]))
        want = sum(et[(block.edge_of1 if c else block.edge_of0)[(min(x, y), max(x, y))]] for x, y, c in steps)
        assert t[i, j] == pytest.approx(want, abs=1e-6, rel=1e-9)


def test_large_networks_switch_to_block_paths(farm):
    net = farm.model.network
    assert isinstance(shortest_paths(net), NetworkPaths)
    assert isinstance(shortest_paths(net, block_min_sources=10), BlockPaths)


def test_the_reduced_visibility_graph_keeps_the_farm_joined_and_never_shortens(tmp_path, monkeypatch):
    full = _farm(tmp_path, n_fields=4, seed=1)
    monkeypatch.setattr(network, "VISIBILITY_ALL_PAIRS_MAX", 10)
    reduced = _farm(tmp_path, n_fields=4, seed=1)
    assert len(reduced.model.network.edge_u) < len(full.model.network.edge_u)
    d0, d1 = full.graph.D, reduced.graph.D
    assert np.isfinite(d1).all() and (d1 >= d0 - 1e-6).all()
    assert d1.sum() / d0.sum() < 1.01


def test_metres_inside_plots_by_crossings_equal_shapely_cutting_the_union():
    plots = [
        box(0, 0, 300, 300),
        Polygon([(400, 0), (700, 50), (650, 300), (500, 200), (420, 320)], holes=[[(500, 50), (600, 60), (560, 120)]]),
    ]
    rng = np.random.default_rng(1)
    a, b = rng.uniform(-100, 800, (3000, 2)), rng.uniform(-100, 400, (3000, 2))
    a[:5], b[:5] = [0, 0], [300, 0]  # along a side, corner to corner
    got = FreeTravel(plots)._inside_share(a, b) * np.hypot(*(b - a).T)
    segs = shapely.linestrings(np.stack([a, b], axis=1))
    want = shapely.length(shapely.intersection(segs, shapely.union_all(plots)))
    assert np.allclose(got, want, atol=1e-6)


def test_large_task_graphs_keep_their_tables_in_a_file_and_read_back(farm, tmp_path, monkeypatch):
    from farmroute.outputs import plan_folder
    from farmroute.problem import task_graph

    g = farm.graph
    monkeypatch.setattr(task_graph, "INLINE_TABLES_MAX_LINES", 10)
    plan_folder.write_task_graph(tmp_path, g)
    doc = json.loads((tmp_path / "task_graph.json").read_text())
    assert doc["tables_file"] == "task_graph.npz" and "D" not in doc
    back = plan_folder._graph(doc, tmp_path / "task_graph.json")
    for name in ("D", "O", "E", "length_m"):
        assert np.array_equal(getattr(back, name), getattr(g, name))
    assert (back.turn_kind is None) == (g.turn_kind is None)
    if g.turn_kind is not None:
        assert np.array_equal(back.turn_kind, g.turn_kind)
    (tmp_path / "task_graph.npz").unlink()
    with pytest.raises(Exception, match="task_graph.npz is missing"):
        plan_folder._graph(doc, tmp_path / "task_graph.json")


def test_jpds_on_a_farm_larger_than_the_network_falls_back_to_ls(farm, monkeypatch):
    from farmroute.solvers import jpds, solve
    from farmroute.solvers.stop import MaxRuntime

    monkeypatch.setattr(jpds, "MAX_LINES", 5)
    for name in ("jpds", "jpds-greedy", "auto"):
        res = solve(farm.graph, "distance", MaxRuntime(0.3), solver=name)
        assert res.planned_by == "ls" and res.fallback.to == "ls", name
        assert "more than the network supports" in res.fallback.reason


def test_plan_and_replan_on_block_paths_read_back_and_agree(tmp_path, monkeypatch):
    """A farm planned and replanned with the block paths (threshold lowered) and the tables file:
    the plan folder reads back, its makespan recomputes from the files it wrote, and the replan
    (its network joined anew for the vehicles on a transfer) plans every remaining line."""
    from typer.testing import CliRunner

    from farmroute.cli import app
    from farmroute.geometry import block_paths
    from farmroute.outputs.plan_folder import PlanFolder
    from farmroute.problem import task_graph

    monkeypatch.setattr(block_paths, "BLOCK_MIN_SOURCES", 10)
    monkeypatch.setattr(task_graph, "INLINE_TABLES_MAX_LINES", 10)
    field, fleet = large_farm(6, 24.0, 3, seed=4)
    (tmp_path / "f.geojson").write_text(dump_field(field))
    (tmp_path / "fleet.yaml").write_text(dump_fleet(fleet))
    quick = ["--solver", "ls", "--time-limit", "0.5"]
    cmd = ["plan", str(tmp_path / "f.geojson"), str(tmp_path / "fleet.yaml"), "--objective", "time", *quick]
    r = CliRunner().invoke(app, [*cmd, "--out", str(tmp_path / "p")])
    assert r.exit_code == 0, r.stderr
    folder = PlanFolder.read(tmp_path / "p")
    assert (tmp_path / "p" / "task_graph.npz").exists()
    ev = evaluate(folder.graph, folder.plan)
    summary = json.loads((tmp_path / "p" / "summary.json").read_text())
    assert summary["totals"]["makespan_s"] == pytest.approx(float(ev.time_s.max()), abs=0.01)
    gone = fleet["vehicles"][0]["name"]
    r = CliRunner().invoke(
        app,
        ["replan", str(tmp_path / "p"), "--at", "40%", "--remove-vehicle", gone, *quick, "--out", str(tmp_path / "r")],
    )
    assert r.exit_code == 0, r.stderr
    back = PlanFolder.read(tmp_path / "r")
    assert sum(len(x) for x in back.plan.routes) == back.graph.n_lines
