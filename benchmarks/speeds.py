"""Benchmark: road and field speeds (issue 18, step 4).

Usage: python benchmarks/speeds.py [--seconds 2] [--out runs/bench-speeds]

On the Danish sample farm with its roads (``samples/dk_farm`` + ``roads.osm``, 4 tractors), three
fleets: the sample's with ``field_speed_kmh`` set to each tractor's transfer speed (every leg at
the transfer speed, the model before issue 18), the sample's as it is (inside plots at the
working speed, the default), and that with tracks capped at 15 km/h (``road_speeds_kmh``).
For each: the field model's build time (travel-time tables included),
and per objective the plans of greedy, ls, jpds and auto (``--seconds`` each): their objective,
and for the default plan (auto) its makespan as the tables price it against what the same plan
costs at the transfer speeds (how far off the old figures are). The ratios to ls show whether
every solver plans as well on the tables.

Prints a table and writes ``results.json`` into ``--out``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import tempfile
import time
from pathlib import Path

import yaml

from farmroute.plan.evaluate import evaluate
from farmroute.problem.build import build_problem
from farmroute.solvers import solve
from farmroute.solvers.stop import MaxRuntime

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "samples" / "dk_farm"
OBJECTIVES = ("distance", "time", "fuel")
SOLVERS = ("greedy", "ls", "jpds", "auto")


def fleets(tmp: Path) -> dict[str, Path]:
    doc = yaml.safe_load((SAMPLE / "fleet.yaml").read_text())
    for v in doc["vehicles"]:
        v["field_speed_kmh"] = v["transfer_speed_kmh"]
    field = yaml.safe_load((SAMPLE / "fleet.yaml").read_text())  # the default: the working speed
    capped = yaml.safe_load(yaml.safe_dump(field))
    capped["operation"]["road_speeds_kmh"] = {"track": 15}
    out = {}
    for name, d in (
        ("transfer speed everywhere", doc),
        ("field at working speed", field),
        ("+ tracks 15 km/h", capped),
    ):
        p = tmp / f"{len(out)}.yaml"
        p.write_text(yaml.safe_dump(d, sort_keys=False))
        out[name] = p
    return out


def run(seconds: float) -> list[dict]:
    rows = []
    with tempfile.TemporaryDirectory() as d:
        for name, fleet in fleets(Path(d)).items():
            t0 = time.perf_counter()
            pr = build_problem(SAMPLE / "fields.geojson", fleet, roads=SAMPLE / "roads.osm")
            build_s = time.perf_counter() - t0
            g = pr.graph
            untimed = dataclasses.replace(g, times=None)  # the same plan, every leg at the transfer speed
            row = {
                "fleet": name,
                "build_s": round(build_s, 2),
                "profiles": 0 if g.times is None else g.times.n_profiles,
            }
            for obj in OBJECTIVES:
                vals = {}
                for solver in SOLVERS:
                    res = solve(g, obj, MaxRuntime(seconds), seed=0, solver=solver)
                    vals[solver] = evaluate(g, res.plan, obj).objective(obj)
                    if solver == "auto" and obj == "time":
                        row["auto_makespan_s"] = round(vals[solver], 1)
                        row["same_plan_at_transfer_speeds_s"] = round(evaluate(untimed, res.plan, obj).makespan_s, 1)
                row[obj] = {s: round(v, 3) for s, v in vals.items()}
                row[obj + "_vs_ls"] = {s: round(v / vals["ls"], 3) for s, v in vals.items()}
            rows.append(row)
            print(json.dumps(row), flush=True)
    return rows


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=2.0)
    ap.add_argument("--out", type=Path, default=Path("runs/bench-speeds"))
    a = ap.parse_args()
    logging.getLogger("farmroute").setLevel(logging.ERROR)
    rows = run(a.seconds)
    a.out.mkdir(parents=True, exist_ok=True)
    (a.out / "results.json").write_text(json.dumps({"seconds": a.seconds, "rows": rows}, indent=1))
    print("| fleet | build s | profiles | auto makespan | same plan at transfer speeds |")
    print("|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['fleet']} | {r['build_s']} | {r['profiles']} | {r['auto_makespan_s']:,.0f} s "
            f"| {r['same_plan_at_transfer_speeds_s']:,.0f} s |"
        )
    print("\n| fleet | objective | " + " | ".join(f"{s} / ls" for s in SOLVERS) + " |")
    print("|---|---|" + "---|" * len(SOLVERS))
    for r in rows:
        for obj in OBJECTIVES:
            print(f"| {r['fleet']} | {obj} | " + " | ".join(f"{r[obj + '_vs_ls'][s]:.3f}" for s in SOLVERS) + " |")


if __name__ == "__main__":
    main()
