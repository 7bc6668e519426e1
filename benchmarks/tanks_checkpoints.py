"""Compare JPDS-NN checkpoint folders on farms with tanks and shifts (issue 17's fine-tunes).

Usage: python benchmarks/tanks_checkpoints.py --models before=DIR --models after=DIR
       [--objective distance] [--solvers jpds,jpds-greedy] [--count 10] [--seed 7] [--val SET …]
       [--seconds 2] [--capacity apply|collect] [--out runs/bench-tank-checkpoints]

Each folder is used as ``FARMROUTE_MODELS`` in turn (``jpds`` picks ``jpds-tanks-<objective>.pt``
there if present). The farms: ``--count`` generated with ``farmroute generate --capacity apply``'s
distribution (``--capacity``) and headland rounds ``last`` (seed ``--seed``, as ``benchmarks/tanks.py``), plus the
first 8 farms of each ``--val`` set. Prints, per solver and folder, the mean objective, the ratio
of means and the mean of per-farm ratios to the first folder; writes ``results.json``.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
from pathlib import Path

import numpy as np
import torch

from farmroute.plan.evaluate import evaluate
from farmroute.scenarios.dataset import Dataset
from farmroute.scenarios.generator import ScenarioSpec, scenario_texts
from farmroute.solvers import solve
from farmroute.solvers.stop import MaxRuntime


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--models", action="append", required=True, help="NAME=DIR, the first is the reference")
    ap.add_argument("--objective", default="distance")
    ap.add_argument("--solvers", default="jpds,jpds-greedy")
    ap.add_argument("--count", type=int, default=10)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--val", action="append", default=[])
    ap.add_argument("--seconds", type=float, default=2.0)
    ap.add_argument("--capacity", default="apply", choices=["apply", "collect"], help="the generated farms' tanks")
    ap.add_argument("--out", default="runs/bench-tank-checkpoints")
    a = ap.parse_args()
    logging.getLogger("farmroute").setLevel(logging.ERROR)
    torch.set_num_threads(1)
    spec = ScenarioSpec(headland="last", capacity=a.capacity)
    folders = [m.split("=", 1) for m in a.models]
    graphs = [scenario_texts(a.seed, i, spec)[2].graph for i in range(a.count)]
    for v in a.val:
        ds = Dataset(Path(v) / "dataset.npz")
        graphs += [ds.graph(i) for i in range(min(8, len(ds)))]
    # the folders by name only (no machine paths in the results)
    res: dict = {
        "provenance": "python benchmarks/tanks_checkpoints.py " + " ".join(f"--models {n}=DIR" for n, _ in folders)
    }
    res["provenance"] += f" --objective {a.objective} --solvers {a.solvers} --count {a.count} --seed {a.seed}"
    res["provenance"] += f" --capacity {a.capacity}"
    res["provenance"] += "".join(f" --val {v}" for v in a.val) + f" --seconds {a.seconds}"
    res["farms"] = [g.n_lines for g in graphs]
    for solver in a.solvers.split(","):
        res[solver] = {}
        for name, folder in folders:
            os.environ["FARMROUTE_MODELS"] = folder
            vals, used = [], set()
            for g in graphs:
                r = solve(g, a.objective, MaxRuntime(a.seconds), seed=0, solver=solver)
                vals.append(evaluate(g, r.plan).objective(a.objective))
                used.add((r.stats.checkpoint or {}).get("name"))
            res[solver][name] = {"values": vals, "checkpoints": sorted(str(u) for u in used)}
        ref = np.array(res[solver][folders[0][0]]["values"])
        for name, _ in folders:
            v = np.array(res[solver][name]["values"])
            entry = res[solver][name]
            entry["mean"] = float(v.mean())
            entry["ratio_of_means"] = float(v.mean() / ref.mean())
            entry["mean_of_ratios"] = float(np.mean(v / ref))
            entry["better_on"] = int((v < ref - 1e-6).sum())
            print(
                f"{solver:12s} {name:10s} mean {v.mean():,.1f}  ratio of means {entry['ratio_of_means']:.3f}  "
                f"mean of ratios {entry['mean_of_ratios']:.3f}  better on {entry['better_on']}/{len(v)}  "
                f"({', '.join(entry['checkpoints'])})",
                flush=True,
            )
    Path(a.out).mkdir(parents=True, exist_ok=True)
    (Path(a.out) / "results.json").write_text(json.dumps(res, indent=1) + "\n")


if __name__ == "__main__":
    main()
