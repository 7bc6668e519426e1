"""Benchmark: tanks and working days (issue 17).

Usage: python benchmarks/tanks.py [--count 12] [--seed 7] [--seconds 2] [--references 30]
       [--solvers oga,jpds,jpds-greedy,auto] [--out runs/bench-tanks]

1. The dk sample with its two 24 m sprayers (``samples/dk_farm/sprayers.yaml``): per objective
   the default plan (auto, ``--seconds``): service stops, litres applied, days, makespan, fuel.
2. A generated set with tanks (``farmroute generate --capacity apply``'s distribution, headland
   rounds ``last``): ls and ``--solvers`` per objective, each as a ratio to ls on the same
   farm (mean, worst), the fallbacks counted, the checkpoints the network solvers loaded named;
   with ``--references S`` also pyvrp and ortools for S seconds each (distance and fuel; pyvrp's
   ``time`` is its total duration, reported too).

Prints a table and writes ``results.json`` into ``--out``. ls, auto, pyvrp and ortools are
time-limited: figures depend a little on the machine's load.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import logging
import time
from pathlib import Path

import numpy as np

from farmroute.plan.evaluate import evaluate
from farmroute.problem.build import build_problem
from farmroute.scenarios.generator import ScenarioSpec, scenario_texts
from farmroute.solvers import solve
from farmroute.solvers.jpds import models_dir
from farmroute.solvers.stop import MaxIterations, MaxRuntime

ROOT = Path(__file__).resolve().parents[1]
OBJECTIVES = ("distance", "time", "fuel")


def sample_figures(seconds: float) -> dict:
    g = build_problem(ROOT / "samples/dk_farm/fields.geojson", ROOT / "samples/dk_farm/sprayers.yaml").graph
    out = {"tasks": g.n_lines, "material_l": float(g.resources.demand.sum())}
    for objective in OBJECTIVES:
        r = solve(g, objective, MaxRuntime(seconds), seed=0, solver="auto")
        ev = evaluate(g, r.plan)
        out[objective] = {
            "stops": ev.use.stops.tolist(),
            "material_l": [round(x, 1) for x in ev.use.material.tolist()],
            "days": ev.use.days.tolist(),
            "makespan_h": ev.makespan_s / 3600,
            "fuel_l": ev.total_fuel_l,
            "transfer_km": ev.distance_m / 1000,
        }
    return out


def _run(g, objective: str, solver: str, seconds: float):
    stop = MaxIterations(100) if solver == "oga" else MaxRuntime(seconds)  # oga: 100 generations
    params = {"population": 100} if solver == "oga" else None
    t0 = time.perf_counter()
    r = solve(g, objective, stop, seed=0, solver=solver, params=params)
    if r.stats.checkpoint:
        CHECKPOINTS.setdefault(solver, set()).add(r.stats.checkpoint["name"])
    return evaluate(g, r.plan), r.fallback is not None, time.perf_counter() - t0


CHECKPOINTS: dict[str, set] = {}  # solver -> the checkpoints it loaded


def solver_figures(count: int, seed: int, seconds: float, references: float, solvers: list[str]) -> dict:
    spec = ScenarioSpec(headland="last", capacity="apply")
    graphs = [scenario_texts(seed, i, spec)[2].graph for i in range(count)]
    solvers = solvers + (["pyvrp", "ortools"] if references else [])
    out: dict = {"tasks": [g.n_lines for g in graphs], "stops_ls": {}}
    for objective in OBJECTIVES:
        ratios: dict[str, list[float]] = {n: [] for n in solvers}
        fell_back = dict.fromkeys(solvers, 0)
        failed = dict.fromkeys(solvers, 0)
        stops = []
        for g in graphs:
            ev_ls, _, _ = _run(g, objective, "ls", seconds)
            ls = ev_ls.objective(objective)
            stops.append(int(ev_ls.use.stops.sum()))
            for name in solvers:
                try:
                    ev, fb, _ = _run(g, objective, name, references if name in ("pyvrp", "ortools") else seconds)
                except Exception as exc:  # reported, not hidden: a failed run counts in "failed"
                    print(f"FAILED {name} {objective} farm {graphs.index(g)}: {type(exc).__name__}: {exc}")
                    failed[name] += 1
                    continue
                ratios[name].append(ev.objective(objective) / ls)
                fell_back[name] += fb
        out[objective] = {
            n: {
                "mean": float(np.mean(v)) if v else None,
                "worst": float(np.max(v)) if v else None,
                "fell_back": fell_back[n],
                "failed": failed[n],
                "per_farm": [round(x, 4) for x in v],
            }
            for n, v in ratios.items()
        }
        out["stops_ls"][objective] = stops
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--count", type=int, default=12)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--seconds", type=float, default=2.0)
    ap.add_argument("--references", type=float, default=0.0, help="seconds for pyvrp and ortools (0: skip them)")
    ap.add_argument("--solvers", default="oga,jpds,jpds-greedy,auto", help="compared with ls (comma-separated)")
    ap.add_argument("--out", default="runs/bench-tanks")
    a = ap.parse_args()
    logging.getLogger("farmroute").setLevel(logging.ERROR)
    res = {
        "provenance": "python benchmarks/tanks.py "
        + " ".join(
            f"--{k} {v}"
            for k, v in (
                ("count", a.count),
                ("seed", a.seed),
                ("seconds", a.seconds),
                ("references", a.references),
                ("solvers", a.solvers),
            )
        ),
        "sample": sample_figures(a.seconds),
        "generated": solver_figures(a.count, a.seed, a.seconds, a.references, a.solvers.split(",")),
        "models": {p.name: hashlib.sha256(p.read_bytes()).hexdigest()[:12] for p in sorted(models_dir().glob("*.pt"))},
    }
    res["checkpoints_used"] = {k: sorted(v) for k, v in CHECKPOINTS.items()}
    s = res["sample"]
    for objective in OBJECTIVES:
        r = s[objective]
        print(
            f"dk sprayers {objective:8s} stops {r['stops']} litres {r['material_l']} days {r['days']} "
            f"makespan {r['makespan_h']:.2f} h fuel {r['fuel_l']:.1f} L transfer {r['transfer_km']:.1f} km"
        )
    for objective in OBJECTIVES:
        r = res["generated"][objective]
        print(
            f"generated ({a.count}, tanks) {objective:8s} "
            + ", ".join(
                f"{n}/ls mean {v['mean']:.3f} worst {v['worst']:.3f} fb {v['fell_back']} failed {v['failed']}"
                for n, v in r.items()
                if v["mean"] is not None
            )
        )
    Path(a.out).mkdir(parents=True, exist_ok=True)
    (Path(a.out) / "results.json").write_text(json.dumps(res, indent=1) + "\n")


if __name__ == "__main__":
    main()
