"""Benchmark: the whole job (headland rounds) against the inner lines only, and the solvers on it.

Usage: python benchmarks/headland.py [--count 8] [--seed 5] [--seconds 2] [--out runs/bench-headland]

1. On the dk sample and on the 20-field farm bundled in farmroute/data (the dk fleet, its depot
   at the farm yard): per ``headland`` setting (skip, last) the area its passes cover / the plot
   area, and the default plan's (auto, 2 s) makespan and fuel for ``time`` and ``fuel``.
2. On a generated set with ``headland: last`` (the papers' distribution otherwise): ls, jpds,
   jpds-greedy (the network's greedy plan alone) and auto for each objective, their ratio to ls
   per scenario (mean, worst) and how often each fell back from the network.
   ``FARMROUTE_MODELS=DIR`` benchmarks the checkpoints in DIR (an older model, say).

Prints a table and writes ``results.json`` into ``--out``. Figures depend on the machine only
through the time limits (ls, auto; jpds decodes within the same limit).
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import logging
import tempfile
from pathlib import Path

import numpy as np

from farmroute.io.fields import read_field_file
from farmroute.io.fleet import load_fleet
from farmroute.outputs.plan_files import plot_areas
from farmroute.plan.evaluate import evaluate
from farmroute.problem.build import problem_from
from farmroute.scenarios.dataset import Dataset, generate_set
from farmroute.scenarios.generator import ScenarioSpec
from farmroute.solvers import solve
from farmroute.solvers.jpds import models_dir
from farmroute.solvers.stop import MaxRuntime

ROOT = Path(__file__).resolve().parents[1]
FARMS = {
    "dk_farm": (ROOT / "samples" / "dk_farm" / "fields.geojson", None),
    "dk_farm_b_20_fields": (ROOT / "farmroute" / "data" / "dk_farm_b_20_fields.geojson", (9.9285, 56.9270)),
}


def farm_figures(seconds: float) -> dict:
    out = {}
    fleet0 = load_fleet(ROOT / "samples" / "dk_farm" / "fleet.yaml")
    for name, (path, depot) in FARMS.items():
        field = read_field_file(path)
        for mode in ("skip", "last"):
            fleet = dataclasses.replace(fleet0, headland=mode, depot_lonlat=depot or fleet0.depot_lonlat)
            g = problem_from(field, fleet).graph
            areas = plot_areas(g)
            row = {
                "plot_ha": sum(p["area_ha"] for p in areas),
                "worked_ha": sum(p["worked_ha"] for p in areas),
                "tasks": g.n_lines,
            }
            for objective in ("time", "fuel"):
                r = solve(g, objective, MaxRuntime(seconds), seed=0, solver="auto")
                ev = evaluate(g, r.plan)
                row[objective] = {"makespan_h": ev.makespan_s / 3600, "fuel_l": ev.total_fuel_l}
            out[f"{name}/{mode}"] = row
    return out


SOLVERS = ("jpds", "jpds-greedy", "auto")


def solver_figures(count: int, seed: int, seconds: float) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        generate_set(Path(tmp), count, seed, ScenarioSpec(headland="last"), workers=2)
        ds = Dataset(Path(tmp) / "dataset.npz")
        graphs = [ds.graph(i) for i in range(len(ds))]
    out = {}
    for objective in ("distance", "time", "fuel"):
        ratios: dict[str, list[float]] = {n: [] for n in SOLVERS}
        fell_back = dict.fromkeys(SOLVERS, 0)
        for g in graphs:
            ls = evaluate(g, solve(g, objective, MaxRuntime(seconds), seed=0, solver="ls").plan).objective(objective)
            for name in ratios:
                r = solve(g, objective, MaxRuntime(seconds), seed=0, solver=name)
                ratios[name].append(evaluate(g, r.plan).objective(objective) / ls)
                fell_back[name] += r.fallback is not None
        out[objective] = {
            n: {"mean": float(np.mean(v)), "worst": float(np.max(v)), "fell_back": fell_back[n]}
            for n, v in ratios.items()
        }
    out["tasks"] = [g.n_lines for g in graphs]
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--count", type=int, default=8)
    ap.add_argument("--seed", type=int, default=5)
    ap.add_argument("--seconds", type=float, default=2.0)
    ap.add_argument("--out", default="runs/bench-headland")
    ap.add_argument("--no-farms", action="store_true", help="only the generated set")
    a = ap.parse_args()
    logging.getLogger("farmroute").setLevel(logging.ERROR)
    res = {
        "farms": {} if a.no_farms else farm_figures(a.seconds),
        "generated": solver_figures(a.count, a.seed, a.seconds),
        "models": {p.name: hashlib.sha256(p.read_bytes()).hexdigest()[:12] for p in sorted(models_dir().glob("*.pt"))},
    }
    for key, row in res["farms"].items():
        share = row["worked_ha"] / row["plot_ha"]
        print(
            f"{key:30s} worked {row['worked_ha']:6.1f} / {row['plot_ha']:6.1f} ha ({share:.0%}), {row['tasks']} "
            f"tasks; time: {row['time']['makespan_h']:.2f} h; fuel: {row['fuel']['fuel_l']:.1f} L"
        )
    for objective in ("distance", "time", "fuel"):
        r = res["generated"][objective]
        print(
            f"generated ({a.count}, headland last) {objective:8s} "
            + ", ".join(f"{n}/ls mean {v['mean']:.3f} worst {v['worst']:.3f}" for n, v in r.items())
        )
    Path(a.out).mkdir(parents=True, exist_ok=True)
    (Path(a.out) / "results.json").write_text(json.dumps(res, indent=1) + "\n")


if __name__ == "__main__":
    main()
