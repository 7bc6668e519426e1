"""The scenario generator: the papers' distribution, the rejection rule, determinism, round trips."""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from farmroute.cli import app
from farmroute.problem.build import build_problem
from farmroute.scenarios.dataset import Dataset, generate_set
from farmroute.scenarios.generator import SIDE_M, ScenarioSpec
from tests.conftest import assert_refused, tree

runner = CliRunner()


@pytest.fixture(scope="module")
def small_set(tmp_path_factory):
    out = tmp_path_factory.mktemp("set")
    manifest = generate_set(out, 15, 7, ScenarioSpec(plots=(2, 6), vehicles=(2, 6)), workers=1)
    return out, manifest


def test_distribution_and_rejection_rule(small_set):
    out, manifest = small_set
    ds = Dataset(out / "dataset.npz")
    assert len(ds) == 15 == len(manifest["scenarios"])
    for k, sc in enumerate(manifest["scenarios"]):
        d = out / "scenarios" / sc["id"]
        field = json.loads((d / "fields.geojson").read_text())
        fleet = yaml.safe_load((d / "fleet.yaml").read_text())
        plots = [f for f in field["features"] if f["geometry"]["type"] == "Polygon"]
        roads = [f for f in field["features"] if f["properties"].get("role") == "road"]
        assert 2 <= len(plots) <= 6 and roads
        op = fleet["operation"]
        w = op["working_width_m"]
        assert w in (12.0, 24.0) and op["headland_width_m"] == 2 * w
        assert w / 2 - 1 - 1e-9 <= op["turning_radius_m"] <= w / 2 + 1 + 1e-9
        assert 2 <= len(fleet["vehicles"]) <= 6
        for v in fleet["vehicles"]:
            vw, vf, cw, cf = v["work_speed_mps"], v["transfer_speed_mps"], v["work_fuel_lps"], v["transfer_fuel_lps"]
            assert 1.0 <= vw <= 3.3 and max(2.0, vw) - 1e-4 <= vf <= 6.94
            assert 0.005 <= cf <= 0.008 and max(0.007, cf) - 1e-6 <= cw <= 0.01
        # the rejection rule: every plot > 3 lines, ≥ 20 in all
        g = ds.graph(k)
        counts = np.unique(np.array(g.line_plot), return_counts=True)[1]
        assert len(counts) == len(plots) and counts.min() > 3 and g.n_lines >= 20
        # farm size by plot count (side doubled for 24 m)
        xs = np.array([c for f in plots for c in f["geometry"]["coordinates"][0]])
        span_m = max(np.ptp(xs[:, 0]) * 111_000 * np.cos(np.radians(xs[:, 1].mean())), np.ptp(xs[:, 1]) * 111_000)
        assert span_m <= SIDE_M[len(plots)][1] * (w / 12) * 1.01


def test_same_seed_same_bytes_whatever_the_workers(tmp_path, small_set):
    out, _ = small_set
    again = tmp_path / "again"
    generate_set(again, 15, 7, ScenarioSpec(plots=(2, 6), vehicles=(2, 6)), workers=2)
    assert (again / "dataset.npz").read_bytes() == (out / "dataset.npz").read_bytes()
    assert (again / "manifest.json").read_bytes() == (out / "manifest.json").read_bytes()
    for d in (out / "scenarios").iterdir():
        for f in ("fields.geojson", "fleet.yaml"):
            assert (again / "scenarios" / d.name / f).read_bytes() == (d / f).read_bytes()
    other = tmp_path / "other"
    generate_set(other, 3, 8, ScenarioSpec(), workers=1)
    assert (other / "scenarios" / "0000" / "fields.geojson").read_bytes() != (
        out / "scenarios" / "0000" / "fields.geojson"
    ).read_bytes()


def test_scenario_round_trips_through_the_field_model(small_set):
    out, manifest = small_set
    ds = Dataset(out / "dataset.npz")
    for k in (0, 7):
        d = out / "scenarios" / manifest["scenarios"][k]["id"]
        p = build_problem(d / "fields.geojson", d / "fleet.yaml")
        g = ds.graph(k)
        assert p.graph.n_lines == g.n_lines and p.graph.n_vehicles == g.n_vehicles
        np.testing.assert_allclose(p.graph.D, g.D, rtol=1e-6, atol=1e-2)  # float32 cache
        np.testing.assert_allclose(p.graph.O, g.O, rtol=1e-6, atol=1e-2)
        np.testing.assert_allclose(p.graph.work_speed_mps, g.work_speed_mps)
        assert p.model.network.mode == "roads"


def test_the_papers_sets_skip_the_headland_and_a_set_may_plan_it(small_set, tmp_path):
    out, manifest = small_set
    assert manifest["spec"]["headland"] == "skip"
    d = out / "scenarios" / manifest["scenarios"][0]["id"]
    assert yaml.safe_load((d / "fleet.yaml").read_text())["operation"]["headland"] == "skip"
    assert set(Dataset(out / "dataset.npz").graph(0).task_kind) == {"line"}
    generate_set(tmp_path, 2, 1, ScenarioSpec(plots=(2, 3), vehicles=(2, 3), headland="last"), workers=1)
    ds = Dataset(tmp_path / "dataset.npz")
    for k, d in enumerate(sorted((tmp_path / "scenarios").iterdir())):
        p = build_problem(d / "fields.geojson", d / "fleet.yaml")
        g = ds.graph(k)
        assert g.headland == p.graph.headland == "last" and g.has_precedence
        assert g.task_kind == p.graph.task_kind and "headland" in g.task_kind
        np.testing.assert_allclose(p.graph.D, g.D, rtol=1e-6, atol=1e-2)


@pytest.mark.parametrize("mode", ["per-vehicle", "shared-end"])
def test_depot_settings(tmp_path, mode):
    generate_set(tmp_path, 3, 1, ScenarioSpec(plots=(2, 3), vehicles=(3, 3), depot=mode), workers=1)
    for d in (tmp_path / "scenarios").iterdir():
        fleet = yaml.safe_load((d / "fleet.yaml").read_text())
        assert "depot" not in fleet
        ends = [tuple(v["end"]) for v in fleet["vehicles"]]
        assert all("start" in v for v in fleet["vehicles"])
        if mode == "shared-end":
            assert len(set(ends)) == 1
        build_problem(d / "fields.geojson", d / "fleet.yaml")  # runs through the field model


def test_real_source(tmp_path):
    generate_set(tmp_path, 3, 2, ScenarioSpec(plots=(1, 4), vehicles=(2, 3), source="real"), workers=1)
    ds = Dataset(tmp_path / "dataset.npz")
    for k, d in enumerate(sorted((tmp_path / "scenarios").iterdir())):
        p = build_problem(d / "fields.geojson", d / "fleet.yaml")
        assert p.model.network.mode == "free" and p.graph.n_lines >= 20
        assert p.graph.n_lines == ds.graph(k).n_lines


def test_generate_cli_and_bad_options(tmp_path):
    out = tmp_path / "g"
    r = runner.invoke(
        app,
        [
            "generate",
            "--count",
            "3",
            "--seed",
            "5",
            "--plots",
            "3",
            "--vehicles",
            "2-3",
            "--workers",
            "1",
            "--out",
            str(out),
        ],
    )
    assert r.exit_code == 0, r.stderr
    m = json.loads((out / "manifest.json").read_text())
    assert [s["plots"] for s in m["scenarios"]] == [3, 3, 3]  # odd count: two neighbours merged
    assert "scenarios/s" in r.stderr
    snap = tree(out)  # every refusal below leaves the set as it was
    for args, needles in (
        (["--depot", "nowhere"], ["--depot", "'nowhere' is not one of 'shared', 'per-vehicle', 'shared-end'"]),
        (["--plots", "0-9"], ["--plots", "0-9 is outside 1-6"]),
        (["--width", "abc"], ["--width", "cannot read 'abc'"]),
        ([], [str(out), "already exists", "--force"]),
    ):
        r = runner.invoke(app, ["generate", "--count", "1", "--out", str(out), *args])
        assert_refused(r, out, *needles, before=snap)
    (out / "mine.txt").write_text("x")
    snap = tree(out)
    r = runner.invoke(app, ["generate", "--count", "1", "--out", str(out), "--force"])
    assert_refused(r, out, str(out), "--force would delete", "mine.txt", before=snap)


def test_benchmark_quick_run_with_two_solvers(tmp_path):
    import csv

    out = tmp_path / "bench"
    r = runner.invoke(app, ["benchmark", "--size", "quick", "--solvers", "random,greedy", "--out", str(out)])
    assert r.exit_code == 0, r.stderr
    assert {p.name for p in out.iterdir()} == {"benchmark.md", "benchmark.csv", "benchmark.json", "benchmark.png"}
    doc = json.loads((out / "benchmark.json").read_text())
    runs, table = doc["runs"], doc["summary"]["table"]
    assert doc["meta"]["scenarios"] == 25 and len(runs) == 25 * 3 * 2
    assert {(r["plots"], r["vehicles"]) for r in runs} == {(p, v) for p in range(2, 7) for v in range(2, 7)}
    key = {"distance": "distance_m", "time": "time_s", "fuel": "fuel_l"}
    for row in table:  # recompute every mean and gap from the per-scenario figures
        mine = [r for r in runs if r["solver"] == row["solver"] and r["objective"] == row["objective"]]
        assert len(mine) == 25
        for k in ("distance_m", "time_s", "fuel_l"):
            assert row[k] == pytest.approx(np.mean([m[k] for m in mine]))
        gaps = []
        for m in mine:
            both = [r for r in runs if r["scenario"] == m["scenario"] and r["objective"] == m["objective"]]
            best = min(b[key[m["objective"]]] for b in both)
            gaps.append(100 * (m[key[m["objective"]]] / best - 1))
        assert row["gap_to_best_pct"] == pytest.approx(np.mean(gaps))
    g = {r["label"]: r for r in table}
    assert g["greedy-s"]["distance_m"] < g["random-s"]["distance_m"]
    with open(out / "benchmark.csv") as f:
        assert len(list(csv.DictReader(f))) == len(runs)
    assert "| greedy-t |" in (out / "benchmark.md").read_text()
    r = runner.invoke(app, ["benchmark", "--solvers", "nope", "--out", str(tmp_path / "b2")])
    assert_refused(r, tmp_path / "b2", "--solvers", "unknown solver(s) nope")
