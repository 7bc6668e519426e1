"""Refactors keep behaviour: the deterministic solvers (greedy, random, oga/ga with an iteration
limit, jpds-greedy with the shipped checkpoints) give the same routes on both samples as the
recorded ones (tests/data/golden_routes.json, made with
`python tests/test_behaviour_unchanged.py --write`; last rewritten when the vehicles began to
drive inside plots at their working speed by default, issue 18: the time and fuel routes
changed, the distance routes did not). A deliberate change of a solver rewrites the
file in the same commit, saying why."""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

import pytest

GOLDEN = Path(__file__).parent / "data" / "golden_routes.json"
RUNS = [
    (solver, objective)
    for solver in ("greedy", "random", "oga", "ga", "jpds-greedy")
    for objective in ("distance", "time", "fuel")
]


def routes_digest(graph, solver: str, objective: str) -> str:
    from farmroute.solvers import solve
    from farmroute.solvers.stop import MaxIterations, MaxRuntime

    stop = MaxIterations(5) if solver in ("oga", "ga") else MaxRuntime(60.0)
    params = {"population": 30, "generations": 5} if solver in ("oga", "ga") else None
    plan = solve(graph, objective, stop=stop, seed=7, solver=solver, params=params, allow_fallback=False).plan
    text = json.dumps([[graph.line_ids[i] + f":{e}" for i, e in r] for r in plan.routes])
    return hashlib.sha256(text.encode()).hexdigest()


def _graphs():
    from farmroute.problem.build import build_problem

    root = Path(__file__).resolve().parents[1] / "samples"
    return {
        s: build_problem(root / s / "fields.geojson", root / s / "fleet.yaml").graph for s in ("dk_farm", "synthetic")
    }


@pytest.fixture(scope="module")
def graphs(dk_problem, synthetic_problem):
    return {"dk_farm": dk_problem.graph, "synthetic": synthetic_problem.graph}


@pytest.mark.parametrize("solver, objective", RUNS)
def test_deterministic_solvers_give_the_recorded_routes(graphs, solver, objective, monkeypatch):
    monkeypatch.delenv("FARMROUTE_MODELS", raising=False)
    golden = json.loads(GOLDEN.read_text())
    for sample, graph in graphs.items():
        assert routes_digest(graph, solver, objective) == golden[f"{sample}/{solver}/{objective}"], sample


if __name__ == "__main__" and "--write" in sys.argv:
    import os

    os.environ.pop("FARMROUTE_MODELS", None)  # the shipped checkpoints, as the test uses
    gs = _graphs()
    doc = {f"{s}/{solver}/{o}": routes_digest(g, solver, o) for s, g in gs.items() for solver, o in RUNS}
    GOLDEN.write_text(json.dumps(doc, indent=1, sort_keys=True) + "\n")
    print(f"wrote {GOLDEN} ({len(doc)} digests)")
