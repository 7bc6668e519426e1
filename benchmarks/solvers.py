"""Benchmark: random, ga, oga (100×100), ls (1 s) and ortools on paper-like farms and the samples.

Usage: python benchmarks/solvers.py --count 50 --ortools-seconds 30 --out runs/bench-solvers

Instances come from farmroute.scenarios (the papers' distribution, docs/PROBLEM.md: 2–6 plots,
2–6 vehicles, farm roads on the plot borders, w ∈ {12, 24} m, the rejection rule), through the
same field model as user files.
For every objective, each solver's mean distance (m), makespan (s), fuel (L) and runtime (s),
and its mean gap (%) to the best plan any solver found on the same instance.
"""

from __future__ import annotations

import argparse
import json
import logging
import time
from pathlib import Path

import numpy as np

from farmroute.io.fields import read_field_file
from farmroute.io.fleet import load_fleet
from farmroute.plan.evaluate import evaluate
from farmroute.problem.build import problem_from
from farmroute.scenarios.generator import ScenarioSpec, scenario_texts
from farmroute.solvers import solve
from farmroute.solvers.stop import MaxRuntime

ROOT = Path(__file__).resolve().parents[1]


def instances(count: int, seed: int):
    """``count`` paper-like scenarios from the package's generator (farmroute.scenarios)."""
    out = []
    for i in range(count):
        _, _, problem = scenario_texts(seed, i, ScenarioSpec())
        plots = len({p for p in problem.graph.line_plot})
        out.append((f"gen{i:03d}-p{plots}v{problem.graph.n_vehicles}", problem))
    return out


OGA_100 = {"population": 100, "generations": 100}  # the papers' setting


def run_all(problem, objective, ortools_s, seed):
    g = problem.graph
    res = {}
    runs = {
        "random": lambda: solve(g, objective, seed=seed, solver="random"),
        "ga": lambda: solve(g, objective, MaxRuntime(600), seed, solver="ga", params=OGA_100),
        "oga": lambda: solve(g, objective, MaxRuntime(600), seed, solver="oga", params=OGA_100),
        "ls": lambda: solve(g, objective, stop=MaxRuntime(1.0), seed=seed, solver="ls"),
    }
    if ortools_s > 0:
        runs["ortools"] = lambda: solve(g, objective, stop=MaxRuntime(ortools_s), seed=seed, solver="ortools")
    for name, fn in runs.items():
        t0 = time.perf_counter()
        plan = fn().plan
        dt = time.perf_counter() - t0
        ev = evaluate(g, plan)
        res[name] = {"distance": ev.distance_m, "time": ev.makespan_s, "fuel": ev.total_fuel_l, "runtime": dt}
    return res


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--count", type=int, default=50)
    ap.add_argument("--seed", type=int, default=2026)
    ap.add_argument("--ortools-seconds", type=float, default=30.0)
    ap.add_argument("--out", default=str(ROOT / "runs" / "bench-solvers"))
    ap.add_argument("--no-samples", action="store_true")
    args = ap.parse_args()
    logging.getLogger("farmroute").setLevel(logging.ERROR)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    todo = instances(args.count, args.seed)
    if not args.no_samples:
        for s in ("dk_farm", "synthetic"):
            field = read_field_file(ROOT / "samples" / s / "fields.geojson")
            todo.append((f"sample-{s}", problem_from(field, load_fleet(ROOT / "samples" / s / "fleet.yaml"))))
    rows = []
    log_path = out / "runs.jsonl"
    with open(log_path, "w") as logf:
        for name, problem in todo:
            for objective in ("distance", "time", "fuel"):
                res = run_all(problem, objective, args.ortools_seconds, args.seed)
                row = {
                    "instance": name,
                    "lines": problem.graph.n_lines,
                    "vehicles": problem.graph.n_vehicles,
                    "objective": objective,
                    "results": res,
                }
                rows.append(row)
                logf.write(json.dumps(row) + "\n")
                logf.flush()
                print(name, objective, {k: round(v[objective], 2) for k, v in res.items()}, flush=True)
    report = summarise(rows)
    (out / "benchmark.md").write_text(report)
    print(report)


def summarise(rows) -> str:
    lines = []
    for subset, keep in (
        ("generated", lambda r: r["instance"].startswith("gen")),
        ("samples", lambda r: r["instance"].startswith("sample")),
    ):
        chosen = [r for r in rows if keep(r)]
        if not chosen:
            continue
        n_inst = len({r["instance"] for r in chosen})
        lines.append(
            f"## {subset}: {n_inst} instances, "
            f"{min(r['lines'] for r in chosen)}–{max(r['lines'] for r in chosen)} lines\n"
        )
        lines.append("| solver-objective | distance (m) | time (s) | fuel (L) | runtime (s) | gap to best (%) |")
        lines.append("|---|---|---|---|---|---|")
        for objective, suffix in (("distance", "s"), ("time", "t"), ("fuel", "c")):
            rs = [r for r in chosen if r["objective"] == objective]
            solvers = list(rs[0]["results"])
            for sv in solvers:
                vals = np.array([[r["results"][sv][k] for k in ("distance", "time", "fuel", "runtime")] for r in rs])
                best = np.array([min(r["results"][x][objective] for x in solvers) for r in rs])
                own = np.array([r["results"][sv][objective] for r in rs])
                gap = 100 * (own / best - 1)
                lines.append(
                    f"| {sv}-{suffix} | {vals[:, 0].mean():,.0f} | {vals[:, 1].mean():,.0f} | "
                    f"{vals[:, 2].mean():.2f} | {vals[:, 3].mean():.2f} | {gap.mean():.2f} (max {gap.max():.1f}) |"
                )
        lines.append("")
    return "\n".join(lines)


if __name__ == "__main__":
    main()
