"""The checkpoints in models/ as committed: jpds, jpds-greedy and auto plan both samples for every
objective with no fallback, from the shipped file, and meet quality floors that a broken or
untrained network fails (the last test shows that a random network of the same shape does).

Floors, as ratios to ls (1 s) on the same task graph, each with a margin over what the shipped
models reach (measured on 2 cores: jpds 0.99–1.12, jpds-greedy 1.01–1.14 on distance and fuel,
2.6–4.3 on time before jpds-time.pt, auto 0.97–1.00) and under what a random network reaches on distance (jpds
1.6–2.0, jpds-greedy 1.7–2.1, auto 1.04–1.08).
"""

from __future__ import annotations

import hashlib

import pytest

from farmroute.plan.evaluate import evaluate
from farmroute.plan.plan import OBJECTIVES
from farmroute.solvers import solve
from farmroute.solvers.jpds import checkpoint_path, models_dir
from farmroute.solvers.stop import MaxRuntime
from tests.conftest import ROOT

JPDS_FLOOR = 1.15  # every objective
GREEDY_FLOOR = {"distance": 1.25, "fuel": 1.25, "time": 5.0}  # greedy does not split work: poor for time
# with headland rounds on the dk sample (measured: distance 0.95, fuel 1.00, time 1.17; time
# was 1.30 with jpds-time.pt before the augmented split stage, 1.19 with jpds.pt; auto 1.00)
HEADLAND_FLOOR = {"distance": JPDS_FLOOR, "fuel": JPDS_FLOOR, "time": 1.3}
AUTO_FLOOR = 1.05  # auto at its default 2 s (decoding + two chains) against ls at 1 s; time-limited both


@pytest.fixture(autouse=True)
def _shipped(monkeypatch):
    monkeypatch.delenv("FARMROUTE_MODELS", raising=False)


def lines_only(problem):
    """The sample's task graph with ``headland: skip``: the inner lines, the problem the shipped
    checkpoints were trained for (with rounds: tests/plan/test_precedence.py)."""
    import dataclasses

    from farmroute.problem.build import problem_from

    return problem_from(problem.field, dataclasses.replace(problem.fleet, headland="skip")).graph


def test_the_shipped_models_are_the_repositorys():
    assert models_dir().resolve() == (ROOT / "models").resolve()
    assert checkpoint_path("distance").name == "jpds-distance.pt"
    assert checkpoint_path("time").name == "jpds-time.pt"
    assert checkpoint_path("fuel").name == "jpds.pt"
    # with tanks or shifts, distance plans with the network fine-tuned on them; time and fuel with
    # the networks above (models/README.md, "Tanks and shifts")
    assert checkpoint_path("distance", resources=True).name == "jpds-tanks-distance.pt"
    assert all(checkpoint_path(o, resources=True) == checkpoint_path(o) for o in ("time", "fuel"))


def ratios(graph, objective: str) -> dict:
    ls = evaluate(graph, solve(graph, objective, MaxRuntime(1.0), seed=0, solver="ls").plan).objective(objective)
    out = {}
    for name, seconds in (("jpds", 10.0), ("jpds-greedy", 10.0), ("auto", 2.0)):  # auto: its default
        plan = solve(graph, objective, MaxRuntime(seconds), seed=0, solver=name, allow_fallback=False)
        out[name] = (evaluate(graph, plan.plan).objective(objective) / ls, plan)
    return out


@pytest.mark.parametrize("sample", ["dk_problem", "synthetic_problem"])
def test_shipped_models_plan_the_samples_with_no_fallback(sample, request):
    graph = lines_only(request.getfixturevalue(sample))
    for objective in OBJECTIVES:
        path = checkpoint_path(objective)
        sha = hashlib.sha256(path.read_bytes()).hexdigest()
        got = ratios(graph, objective)
        for name, (_ratio, plan) in got.items():
            assert plan.fallback is None and plan.planned_by == name, (name, objective, plan.fallback)
            assert plan.stats.checkpoint == {
                "file": path.name,
                "sha256": sha,
                "name": plan.stats.checkpoint["name"],
            }
        jr, jp = got["jpds"]
        assert jp.stats.details["jpds"]["decoding"][0] == "greedy" and len(jp.stats.details["jpds"]["decoding"]) >= 3
        assert jr <= JPDS_FLOOR, (sample, objective, "jpds", jr)
        gr, gp = got["jpds-greedy"]
        assert gp.stats.details["jpds"]["decoding"] == ["greedy"]
        assert gr <= GREEDY_FLOOR[objective], (sample, objective, "jpds-greedy", gr)
        ar, ap = got["auto"]
        assert ar <= AUTO_FLOOR, (sample, objective, "auto", ar)
        # auto ran the network's chain: its decoding, and two ILS chains (the network's first)
        assert ap.stats.details["auto"] in ("jpds+ls", "ls (the greedy start's chain won)")
        assert ap.stats.details["jpds"]["decoding"][0] == "greedy"
        chains = ap.stats.details["polish"]["chains"]
        assert len(chains) == 2 and chains[0]["time_s"] > 0
        assert chains[0]["objective"] <= ap.stats.details["jpds_objective"] + 1e-6


def test_a_random_network_fails_the_floors(tmp_path, monkeypatch, synthetic_problem):
    """The floors above are not vacuous: the same checks fail with an untrained network."""
    import torch

    from farmroute.nn.checkpoint import read_checkpoint, save_checkpoint
    from farmroute.nn.config import ModelConfig
    from farmroute.nn.model import JPDSNet
    from farmroute.solvers import jpds

    cfg = ModelConfig.from_dict(read_checkpoint(ROOT / "models" / "jpds.pt")["config"])
    torch.manual_seed(0)
    save_checkpoint(tmp_path / "jpds.pt", JPDSNet(cfg).eval(), {"name": "random"})
    monkeypatch.setenv("FARMROUTE_MODELS", str(tmp_path))
    jpds._load.cache_clear()
    got = ratios(lines_only(synthetic_problem), "distance")
    assert got["jpds"][1].stats.checkpoint["name"] == "random"
    # (auto, time-limited, also falls short — 1.04–1.08 — but by too little to assert without flakiness)
    assert got["jpds"][0] > JPDS_FLOOR and got["jpds-greedy"][0] > GREEDY_FLOOR["distance"]
    jpds._load.cache_clear()


@pytest.mark.parametrize("objective", OBJECTIVES)
def test_shipped_models_plan_headland_rounds_with_no_fallback(dk_problem, objective):
    """On the dk sample as a farmer plans it (headland rounds after each plot's lines): the
    network's greedy plan can be driven as decoded (no repair moves anything), jpds plans with
    no fallback and meets the floor against ls."""
    import torch

    from farmroute.nn.checkpoint import load_model
    from farmroute.nn.fast import greedy_plan
    from farmroute.nn.instance import from_graphs
    from farmroute.plan.precedence import Precedence, schedule

    graph = dk_problem.graph
    assert graph.has_precedence
    model, _ = load_model(checkpoint_path(objective))
    with torch.inference_mode():
        inst = from_graphs([graph])
        plan = greedy_plan(model, inst, model.encode(inst, objective))
    schedule(graph, plan)
    assert Precedence.of(graph).repair(plan).routes == plan.routes
    ls = evaluate(graph, solve(graph, objective, MaxRuntime(1.0), seed=0, solver="ls").plan).objective(objective)
    r = solve(graph, objective, MaxRuntime(10.0), seed=0, solver="jpds", allow_fallback=False)
    assert r.fallback is None and r.planned_by == "jpds"
    ratio = evaluate(graph, r.plan).objective(objective) / ls
    assert ratio <= HEADLAND_FLOOR[objective], (objective, ratio)
