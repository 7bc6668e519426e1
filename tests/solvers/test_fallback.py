"""Every run says truthfully what planned it: one fallback record for every solver (jpds → oga,
auto → ls, ortools → greedy), in summary.json, on stderr, in the tables, in compare, replan and
the benchmarks; --no-fallback turns it into exit code 1."""

from __future__ import annotations

import csv
import hashlib
import json

import pytest
from hypothesis import given
from hypothesis import strategies as st
from typer.testing import CliRunner

from farmroute.cli import app
from farmroute.errors import summarise_error
from farmroute.plan.plan import validate
from farmroute.solvers import FallbackRefused, solve
from farmroute.solvers.stop import MaxRuntime
from tests.conftest import ROOT, SAMPLES
from tests.solvers.test_solvers import random_graph

DK = [str(SAMPLES / "dk_farm" / "fields.geojson"), str(SAMPLES / "dk_farm" / "fleet.yaml")]
SYN = [str(SAMPLES / "synthetic" / "fields.geojson"), str(SAMPLES / "synthetic" / "fleet.yaml")]


def run(*args):
    return CliRunner().invoke(app, [str(a) for a in args])


def error_lines(r) -> list[str]:
    return [line for line in r.stderr.splitlines() if line.startswith("error:")]


@pytest.fixture
def no_models(tmp_path, monkeypatch):
    d = tmp_path / "models-empty"
    d.mkdir()
    monkeypatch.setenv("FARMROUTE_MODELS", str(d))
    return d


@pytest.fixture
def garbage_models(tmp_path, monkeypatch):
    """The shipped models with jpds.pt replaced by garbage (and no per-objective file)."""
    d = tmp_path / "models-garbage"
    d.mkdir()
    (d / "jpds.pt").write_bytes(bytes(range(256)) * 40)
    monkeypatch.setenv("FARMROUTE_MODELS", str(d))
    return d


# ---- messages never cut mid-word ----


@given(st.lists(st.text(alphabet="abcdefghij", min_size=1, max_size=30), min_size=1, max_size=60))
def test_summarise_error_cuts_only_between_words(words):
    text = " ".join(words)
    out = summarise_error(RuntimeError(text), limit=80)
    assert out.startswith("RuntimeError: ")
    body = out[len("RuntimeError: ") :]
    if body.endswith(" …"):
        kept = body[:-2]
        assert len(kept) <= 80 and text.startswith(kept) and text[len(kept)] == " "
    else:
        assert body == text


def test_a_damaged_checkpoint_is_reported_whole_words(tmp_path):
    import torch

    from farmroute.nn.checkpoint import CheckpointError, load_model

    bad = tmp_path / "jpds.pt"
    data = bytearray((ROOT / "models" / "jpds.pt").read_bytes())
    data[2000:60000] = b"\x00" * 58000  # still a zip archive, its members damaged
    bad.write_bytes(bytes(data))
    try:
        torch.load(bad, map_location="cpu", weights_only=True)
        original = None
    except Exception as exc:  # noqa: BLE001
        original = " ".join(str(exc).split())
    with pytest.raises(CheckpointError) as info:
        load_model(bad)
    msg = str(info.value)
    assert msg.startswith(f"{bad}: ") and msg.endswith(")")
    if original is not None:  # the library's words, whole or shortened between words
        inner = msg[msg.index("(") + 1 : -1].split(": ", 1)[1]
        if inner.endswith(" …"):
            inner = inner[:-2]
            assert original.startswith(inner) and original[len(inner)] == " "
        else:
            assert inner == original


# ---- plan: garbage in models/jpds.pt ----


def test_plan_with_a_garbage_checkpoint_falls_back_and_says_so(garbage_models, tmp_path):
    out = tmp_path / "p"
    r = run("plan", *DK, "--objective", "fuel", "--time-limit", "0.5", "--out", out)
    assert r.exit_code == 0, r.stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["solver"] == "auto" and s["planned_by"] == "ls" and s["checkpoint"] is None
    assert s["fallback"]["from"] == "auto" and s["fallback"]["to"] == "ls"
    assert s["fallback"]["reason"].startswith(f"{garbage_models / 'jpds.pt'}: not a readable checkpoint")
    assert "warning: solver auto did not plan" in r.stderr and "ls planned instead" in r.stderr
    assert "FALLBACK: auto did not plan" in r.stdout  # the table's title

    refused = tmp_path / "q"
    r = run("plan", *DK, "--objective", "fuel", "--time-limit", "0.5", "--out", refused, "--no-fallback")
    assert r.exit_code == 1
    [line] = error_lines(r)
    assert "solver auto did not plan" in line and "not a readable checkpoint" in line and "--no-fallback" in line
    assert "nothing written" in line and "Traceback" not in r.stderr + r.stdout
    assert not refused.exists() and not list(tmp_path.glob(".q*"))


def test_polish_keeps_the_fallback_and_the_maps_name_it(no_models, tmp_path):
    out = tmp_path / "p"
    r = run(
        "plan",
        *SYN,
        "--objective",
        "distance",
        "--solver",
        "jpds",
        "--polish",
        "--time-limit",
        "0.3",
        "--format",
        "geojson,kml",
        "--out",
        out,
    )
    assert r.exit_code == 0, r.stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["solver"] == "jpds+ls" and s["planned_by"] == "oga+ls" and s["fallback"]["to"] == "oga"
    assert "FALLBACK: jpds did not plan" in r.stdout
    for name in ("map.html", "routes.kml"):  # the exports' titles name who planned
        assert "oga+ls (fallback from jpds+ls)" in (out / name).read_text(encoding="utf-8")


def test_benchmark_never_replaces_the_set_it_reads(tiny_set):
    before = sorted(p.relative_to(tiny_set).as_posix() for p in tiny_set.rglob("*"))
    r = run(
        "benchmark",
        "--set",
        tiny_set,
        "--solvers",
        "greedy",
        "--objectives",
        "time",
        "--workers",
        "1",
        "--out",
        tiny_set,
        "--force",
    )
    assert r.exit_code == 2 and "holds the input file dataset.npz" in r.stderr
    assert sorted(p.relative_to(tiny_set).as_posix() for p in tiny_set.rglob("*")) == before


def test_plan_with_the_shipped_models_has_no_fallback(tmp_path):
    out = tmp_path / "p"
    r = run("plan", *SYN, "--objective", "time", "--time-limit", "1", "--out", out, "--no-fallback")
    assert r.exit_code == 0, r.stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["fallback"] is None and s["planned_by"] == "auto" and "FALLBACK" not in r.stdout
    assert s["checkpoint"]["file"] == "jpds-time.pt"  # the makespan's own network
    assert s["checkpoint"]["sha256"] == hashlib.sha256((ROOT / "models" / "jpds-time.pt").read_bytes()).hexdigest()


# ---- ortools: no solution is a recorded fallback to the greedy plan ----


def test_ortools_without_a_solution_falls_back_to_greedy(monkeypatch, caplog):
    from farmroute.solvers import ortools_solver
    from farmroute.solvers.greedy import greedy_routes

    monkeypatch.setattr(ortools_solver, "_search", lambda routing, warm, params: None)
    g = random_graph(9, 3, seed=5)
    with caplog.at_level("WARNING", logger="farmroute"):
        plan = solve(g, "distance", MaxRuntime(0.5), solver="ortools")
    validate(g, plan.plan)
    assert plan.solver == "ortools" and plan.planned_by == "greedy"
    assert plan.fallback.asked == "ortools" and "no solution" in plan.fallback.reason
    assert [list(r) for r in plan.plan.routes] == [list(r) for r in greedy_routes(g, "distance", None)]
    assert "solver ortools did not plan" in caplog.text
    with pytest.raises(FallbackRefused, match="ortools did not plan"):
        solve(g, "distance", MaxRuntime(0.5), solver="ortools", allow_fallback=False)


def test_ortools_really_plans_in_ci():
    g = random_graph(12, 3, seed=2)
    plan = solve(g, "time", MaxRuntime(1.0), solver="ortools", allow_fallback=False)
    assert plan.fallback is None and plan.planned_by == "ortools" and "ortools_objective" in plan.stats.details


# ---- compare and replan ----


def test_compare_marks_and_refuses_fallbacks(no_models, tmp_path):
    out = tmp_path / "c"
    r = run("compare", *SYN, "--objective", "distance", "--solvers", "jpds,greedy", "--time-limit", "0.3", "--out", out)
    assert r.exit_code == 0, r.stderr
    rows = {row["solver"]: row for row in csv.DictReader((out / "compare.csv").open())}
    assert rows["jpds"]["planned_by"] == "oga" and rows["jpds"]["fallback"].startswith("no JPDS-NN checkpoint")
    assert rows["greedy"]["planned_by"] == "greedy" and rows["greedy"]["fallback"] == ""
    assert "jpds → oga (fallback)" in r.stdout
    doc = json.loads((out / "compare.json").read_text())
    assert doc["solvers"][0]["fallback"]["to"] == "oga"

    out2 = tmp_path / "c2"
    r = run(
        "compare",
        *SYN,
        "--objective",
        "distance",
        "--solvers",
        "jpds,greedy",
        "--time-limit",
        "0.3",
        "--out",
        out2,
        "--no-fallback",
    )
    assert r.exit_code == 0, r.stderr
    rows = {row["solver"]: row for row in csv.DictReader((out2 / "compare.csv").open())}
    assert rows["jpds"]["planned_by"] == "" and "--no-fallback refuses" in rows["jpds"]["error"]
    assert rows["greedy"]["planned_by"] == "greedy"


def test_replan_records_and_refuses_a_phase2_fallback(no_models, tmp_path):
    plan_dir = tmp_path / "p"
    assert run("plan", *SYN, "--objective", "time", "--solver", "greedy", "--out", plan_dir).exit_code == 0
    out = tmp_path / "r"
    r = run(
        "replan",
        plan_dir,
        "--at",
        "50%",
        "--remove-vehicle",
        "T2",
        "--solver",
        "jpds",
        "--time-limit",
        "0.3",
        "--out",
        out,
        "--no-fallback",
    )
    assert r.exit_code == 1 and len(error_lines(r)) == 1 and "solver jpds did not plan" in r.stderr
    assert not out.exists()
    r = run(
        "replan",
        plan_dir,
        "--at",
        "50%",
        "--remove-vehicle",
        "T2",
        "--solver",
        "jpds",
        "--time-limit",
        "0.3",
        "--out",
        out,
    )
    assert r.exit_code == 0, r.stderr
    rep = json.loads((out / "replan.json").read_text())
    assert rep["phase2"]["fallback"]["from"] == "jpds" and rep["phase2"]["fallback"]["to"] == "oga"
    assert json.loads((out / "summary.json").read_text())["planned_by"] == "oga"
    assert "FALLBACK: jpds did not plan" in r.stdout


# ---- the benchmarks record who planned each row ----


@pytest.fixture(scope="module")
def tiny_set(tmp_path_factory):
    out = tmp_path_factory.mktemp("set") / "s"
    r = run(
        "generate", "--count", "2", "--plots", "2", "--vehicles", "3", "--seed", "4", "--workers", "1", "--out", out
    )
    assert r.exit_code == 0, r.stderr
    return out


@pytest.fixture
def quick_budgets(monkeypatch):
    """jpds (and its oga fallback) at 0.5 s instead of the benchmark's 10 s (forked workers inherit it)."""
    monkeypatch.setattr("farmroute.solvers.budgets.BENCHMARK_DEFAULT_S", 0.5)


def test_benchmark_records_fallbacks_and_checkpoints(tiny_set, tmp_path, monkeypatch, quick_budgets):
    out = tmp_path / "b"
    r = run(
        "benchmark",
        "--set",
        tiny_set,
        "--solvers",
        "jpds,oga",
        "--objectives",
        "distance",
        "--workers",
        "1",
        "--out",
        out,
    )
    assert r.exit_code == 0, r.stderr
    doc = json.loads((out / "benchmark.json").read_text())
    sha = hashlib.sha256((ROOT / "models" / "jpds-distance.pt").read_bytes()).hexdigest()
    for row in doc["runs"]:
        assert row["fallback"] is None and row["planned_by"] == row["solver"]
        if row["solver"] == "jpds":
            assert row["checkpoint"] == "jpds-distance.pt" and row["checkpoint_sha256"] == sha
        else:
            assert row["checkpoint"] is None
    assert doc["meta"]["command"] == (
        f"farmroute benchmark --set {tiny_set} --size quick --solvers jpds,oga "
        f"--objectives distance --seed 0 --workers 1 --out {out}"
    )
    assert doc["meta"]["budgets"]["oga"] == "100 x 100 generations"
    md = (out / "benchmark.md").read_text()
    assert "†" not in md and f"jpds-distance.pt {sha[:12]}" in md and "Made by: `farmroute benchmark" in md

    empty = tmp_path / "empty"
    empty.mkdir()
    monkeypatch.setenv("FARMROUTE_MODELS", str(empty))
    out2 = tmp_path / "b2"
    r = run(
        "benchmark",
        "--set",
        tiny_set,
        "--solvers",
        "jpds,oga",
        "--objectives",
        "distance",
        "--workers",
        "1",
        "--out",
        out2,
    )
    assert r.exit_code == 0, r.stderr
    runs = json.loads((out2 / "benchmark.json").read_text())["runs"]
    jp = [row for row in runs if row["solver"] == "jpds"]
    assert len(jp) == 2 and all(row["planned_by"] == "oga" and row["checkpoint"] is None for row in jp)
    assert all(row["fallback"].startswith("no JPDS-NN checkpoint") for row in jp)
    assert all(any("solver jpds did not plan" in w for w in row["warnings"]) for row in jp)
    md = (out2 / "benchmark.md").read_text()
    assert "| jpds-s † |" in md and "jpds-s: the solver fell back to oga on 2 of 2 runs" in md
    assert "solver jpds fell back on 2 of 2 runs" in r.stderr
    with (out2 / "benchmark.csv").open() as f:
        assert {row["planned_by"] for row in csv.DictReader(f) if row["solver"] == "jpds"} == {"oga"}


def test_benchmark_oga_runs_through_solve_with_the_papers_budget():
    from farmroute import benchmark as bm

    g = random_graph(7, 2, seed=3)
    plan = bm.run_solver(g, "fuel", "oga", 0)
    validate(g, plan.plan)
    assert plan.solver == "oga" and plan.iterations == 100 and plan.fallback is None


def test_dynamic_benchmark_keeps_both_phases_fallbacks(tiny_set, no_models, tmp_path, quick_budgets):
    out = tmp_path / "d"
    r = run(
        "benchmark",
        "--set",
        tiny_set,
        "--dynamic",
        "vehicle-decrease",
        "--at",
        "50%",
        "--solvers",
        "jpds",
        "--objectives",
        "time",
        "--workers",
        "1",
        "--out",
        out,
    )
    assert r.exit_code == 0, r.stderr
    runs = json.loads((out / "benchmark.json").read_text())["runs"]
    assert runs and all(row["error"] is None for row in runs)
    for row in runs:
        assert row["fallback_phase1"].startswith("no JPDS-NN checkpoint") and row["planned_by_phase1"] == "oga"
        assert row["fallback_phase2"].startswith("no JPDS-NN checkpoint") and row["planned_by"] == "oga"
        assert row["fallback"].startswith("phase 1: ") and "; phase 2: " in row["fallback"]
        assert row["fallback_to"] == ["oga"]
        assert any("solver jpds did not plan" in w for w in row["warnings"])
    assert "†" in (out / "benchmark.md").read_text()


def test_dynamic_benchmark_default_solvers_match_the_readme():
    from farmroute import benchmark as bm
    from farmroute import benchmark_dynamic as bd

    readme = (ROOT / "README.md").read_text()
    assert f"The solvers default to `{','.join(bd.DEFAULT_SOLVERS)}`" in readme  # --dynamic
    assert f"[--solvers {','.join(bm.DEFAULT_SOLVERS)}]" in readme  # the static benchmark's synopsis


@pytest.fixture(autouse=True)
def _fresh_jpds_cache():
    """Checkpoints are cached by path and mtime: tests that swap folders start clean."""
    from farmroute.solvers import jpds

    jpds._load.cache_clear()
    yield
    jpds._load.cache_clear()
