"""``--scheduler``: generate, benchmark (static and dynamic) and teacher plans on a Dask cluster
give what this machine's process pool gives (deterministic solvers), tested on a LocalCluster and
on a scheduler reached by its tcp:// address on the loopback interface."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from farmroute.cli import app
from farmroute.errors import InputError
from farmroute.parallel import check_scheduler, task_pool
from farmroute.scenarios.dataset import Dataset, generate_set
from farmroute.scenarios.generator import ScenarioSpec
from tests.conftest import assert_refused

distributed = pytest.importorskip("distributed")
runner = CliRunner()
SPEC = ScenarioSpec(plots=(2, 3), vehicles=(2, 3))


@pytest.fixture(scope="module")
def scheduler_address():
    """A scheduler with two worker processes on 127.0.0.1, reached as a remote one would be."""
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, host="127.0.0.1", dashboard_address=":0", silence_logs=40
    ) as cluster:
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
        yield cluster.scheduler_address


@pytest.fixture(scope="module")
def small_set(tmp_path_factory):
    out = tmp_path_factory.mktemp("set")
    generate_set(out, 4, 5, SPEC, workers=2)
    return out


def _plus(item, shared):
    return item + shared["add"], shared["name"]


def test_check_scheduler_accepts_addresses_and_refuses_others():
    assert check_scheduler(None) is None and check_scheduler("") is None
    assert check_scheduler("local") == "local"
    assert check_scheduler("tcp://10.0.0.5:8786") == "tcp://10.0.0.5:8786"
    assert check_scheduler("10.0.0.5:8786") == "tcp://10.0.0.5:8786"
    for bad in ("my-cluster", "10.0.0.5", "http//x:1"):
        with pytest.raises(InputError, match="not a Dask scheduler address"):
            check_scheduler(bad)


def test_task_pool_keeps_the_order_and_sends_the_shared_objects(scheduler_address):
    items = list(range(25))
    shared = {"add": 100, "name": "x"}
    with task_pool(2, None, shared) as pool:
        here = list(pool.map(_plus, items, chunksize=3))
    with task_pool(2, scheduler_address, shared) as pool:
        there = list(pool.map(_plus, items))
    assert here == there == [(i + 100, "x") for i in items]


def test_generate_on_a_local_cluster_writes_the_same_set(tmp_path, small_set):
    out = tmp_path / "dask"
    generate_set(out, 4, 5, SPEC, workers=2, scheduler="local")
    assert (out / "manifest.json").read_text() == (small_set / "manifest.json").read_text()
    for d in sorted((small_set / "scenarios").iterdir()):
        for name in ("fields.geojson", "fleet.yaml"):
            assert (out / "scenarios" / d.name / name).read_bytes() == (d / name).read_bytes()
    a, b = Dataset(small_set / "dataset.npz"), Dataset(out / "dataset.npz")
    for i in range(len(a)):
        assert np.array_equal(a.graph(i).D, b.graph(i).D)


def _same(rows_a, rows_b, drop=("runtime_s", "runtime_phase1_s")):
    strip = [{k: v for k, v in r.items() if k not in drop} for r in rows_a]
    assert strip == [{k: v for k, v in r.items() if k not in drop} for r in rows_b]


def test_benchmark_on_a_cluster_gives_the_process_pool_rows(small_set, scheduler_address):
    from farmroute import benchmark as bm
    from farmroute import benchmark_dynamic as bd

    solvers, objectives = ["greedy", "oga"], ["distance", "time"]
    here = bm.run_benchmark([small_set], solvers, objectives, seed=3, workers=2)
    there = bm.run_benchmark([small_set], solvers, objectives, seed=3, workers=2, scheduler=scheduler_address)
    assert len(here) == 4 * 2 * 2
    _same(here, there)
    dirs = bd.scenario_dirs([small_set])
    here = bd.run_dynamic(dirs, ["greedy"], ["time"], "vehicle-decrease", (0.5,), seed=1, workers=2)
    there = bd.run_dynamic(
        dirs, ["greedy"], ["time"], "vehicle-decrease", (0.5,), seed=1, workers=2, scheduler=scheduler_address
    )
    assert here and all(not r.get("error") for r in here)
    _same(here, there)


def test_teacher_plans_on_a_cluster_are_the_serial_lines(tmp_path, small_set, scheduler_address):
    from farmroute.nn import imitation
    from farmroute.nn.data import TrainData
    from farmroute.plan.plan import Plan
    from farmroute.solvers.greedy import greedy_routes

    def teacher(g, o):  # a closure: the cluster pickles it by value
        return Plan.from_lists(greedy_routes(g, o))

    data, names = TrainData([small_set]), [str(small_set)]
    serial, pooled = tmp_path / "serial.jsonl", tmp_path / "pooled.jsonl"
    assert imitation.make_plans(data, names, "time", teacher, serial, seed=2) == 4
    assert imitation.make_plans(data, names, "time", teacher, pooled, seed=2, limit=2, scheduler=scheduler_address) == 2
    assert imitation.make_plans(data, names, "time", teacher, pooled, seed=2, workers=2) == 2  # resumed, processes
    assert pooled.read_text() == serial.read_text()


def test_cli_benchmark_with_a_scheduler_address(tmp_path, small_set, scheduler_address):
    out = tmp_path / "bench"
    r = runner.invoke(
        app,
        ["benchmark", "--set", str(small_set), "--solvers", "greedy", "--objectives", "distance"]
        + ["--scheduler", scheduler_address, "--out", str(out)],
    )
    assert r.exit_code == 0, r.output
    doc = json.loads((out / "benchmark.json").read_text())
    assert f"--scheduler {scheduler_address}" in doc["meta"]["command"]
    assert len(doc["runs"]) == 4


def test_unreachable_or_bad_scheduler_is_refused_without_output(tmp_path, small_set, monkeypatch):
    import farmroute.parallel as parallel

    monkeypatch.setattr(parallel, "CONNECT_TIMEOUT_S", 2.0)  # nothing listens on port 9: no need to wait 20 s
    out = tmp_path / "gen"
    r = runner.invoke(app, ["generate", "--count", "2", "--scheduler", "tcp://127.0.0.1:9", "--out", str(out)])
    assert_refused(r, out, "--scheduler", "cannot reach the Dask scheduler at tcp://127.0.0.1:9", "dask scheduler")
    r = runner.invoke(app, ["benchmark", "--set", str(small_set), "--scheduler", "cluster-1", "--out", str(out)])
    assert_refused(r, out, "--scheduler", "not a Dask scheduler address", "tcp://HOST:PORT")
