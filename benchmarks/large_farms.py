"""Benchmark: large farms (issue 19) — cost growth of the field model and the solvers, and the
default plan's quality against ls run for 60 s.

Usage:
    python benchmarks/large_farms.py growth [--sizes 4,11,32,72,144] [--out FILE.json]
    python benchmarks/large_farms.py quality [--sizes 32,144] [--ls-seconds 60] [--out FILE.json]
    python benchmarks/large_farms.py end-to-end [--fields 156] [--out FILE.json]

The farms come from ``farmroute.scenarios.large.large_farm`` (a grid of 14.5-ha fields with
15-40 m gaps, free travel, 12 m working width, 10 tractors of the papers' table, seed 0): 4, 11,
32, 72 and 144 fields make about 110, 310, 890, 2,000 and 4,000 lines. Every measurement runs in
a fresh Python process (``--one``), so that its peak memory (``ru_maxrss``) is its own; times
are wall clock on this machine, one process at a time.

- ``growth``: per size, the field model (reading, geometry, network, shortest paths, tables)
  and each solver's ``solve`` (greedy; ls and auto at the default budget of ``farmroute plan``;
  jpds where the network takes the farm), the time and the peak memory of the process, and per
  column the exponent b of time ≈ a · lines^b fitted over the sizes (least squares in log-log).
- ``quality``: per size and objective, the default plan (auto at its default budget) over ls
  with 60 s, same seed.
- ``end-to-end``: ``farmroute plan`` on one farm (default 156 fields ≈ 4,300 lines) as a user
  runs it, objective time: wall time and peak memory of the command.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
WIDTH_M, VEHICLES, SEED = 12.0, 10, 0


def _write_farm(folder: Path, n_fields: int) -> tuple[Path, Path]:
    from farmroute.scenarios.generator import dump_field, dump_fleet
    from farmroute.scenarios.large import large_farm

    field, fleet = large_farm(n_fields, WIDTH_M, VEHICLES, seed=SEED)
    (folder / "fields.geojson").write_text(dump_field(field))
    (folder / "fleet.yaml").write_text(dump_fleet(fleet))
    return folder / "fields.geojson", folder / "fleet.yaml"


def _peak_gb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6  # kB on Linux


def one(task: str, n_fields: int, solver: str, objective: str, seconds: float | None) -> dict:
    """One measurement in this process: the field model, or the field model then one solver."""
    import logging

    from farmroute.io.fields import read_field_file
    from farmroute.io.fleet import load_fleet
    from farmroute.plan.evaluate import evaluate
    from farmroute.problem.build import problem_from
    from farmroute.solvers import solve
    from farmroute.solvers.budgets import plan_time_limit
    from farmroute.solvers.stop import MaxRuntime

    logging.getLogger("farmroute").setLevel(logging.ERROR)
    with tempfile.TemporaryDirectory() as tmp:
        field, fleet = _write_farm(Path(tmp), n_fields)
        t0 = time.perf_counter()
        problem = problem_from(read_field_file(field), load_fleet(fleet))
        model_s = time.perf_counter() - t0
    g = problem.graph
    row = {"fields": n_fields, "lines": g.n_lines, "vehicles": g.n_vehicles, "model_s": round(model_s, 2)}
    if task == "model":
        return {**row, "peak_gb": round(_peak_gb(), 2)}
    budget = seconds if seconds is not None else plan_time_limit(solver, g.n_lines)
    import farmroute.solvers  # noqa: F401 - registers the solvers before the clock starts

    t0 = time.perf_counter()
    res = solve(g, objective, stop=MaxRuntime(budget), seed=SEED, solver=solver)
    solve_s = time.perf_counter() - t0
    ev = evaluate(g, res.plan, objective)
    return {
        **row,
        "solver": solver,
        "objective": objective,
        "budget_s": budget,
        "solve_s": round(float(res.runtime_s), 2),  # the solver's clock (a network loaded before it)
        "call_s": round(solve_s, 2),
        "peak_gb": round(_peak_gb(), 2),
        "planned_by": res.planned_by,
        "value": round(float(ev.objective(objective)), 3),
    }


def _run_one(*args) -> dict:
    cmd = [sys.executable, __file__, "--one", *map(str, args)]
    out = subprocess.run(cmd, check=True, capture_output=True, text=True, cwd=ROOT).stdout
    return json.loads(out.strip().splitlines()[-1])


def _exponent(lines: list, values: list) -> float | None:
    x, y = np.log(np.asarray(lines, float)), np.log(np.maximum(np.asarray(values, float), 1e-3))
    return round(float(np.polyfit(x, y, 1)[0]), 2) if len(x) >= 2 else None


def growth(sizes: list[int]) -> dict:
    rows = []
    for n in sizes:
        rows.append({"what": "field model", **_run_one("model", n, "-", "-", "-")})
        for solver in ("greedy", "ls", "auto", "jpds"):
            r = _run_one("solve", n, solver, "time", "-")
            rows.append({"what": solver, **r})
            print(json.dumps(rows[-1]), flush=True)
    fits = {}
    for what in ("field model", "greedy", "ls", "auto", "jpds"):
        rs = [r for r in rows if r["what"] == what]
        key = "model_s" if what == "field model" else "solve_s"
        fits[what] = {
            "time_exponent": _exponent([r["lines"] for r in rs], [r[key] for r in rs]),
            "memory_exponent": _exponent([r["lines"] for r in rs], [r["peak_gb"] for r in rs]),
        }
    return {"rows": rows, "fits": fits}


def quality(sizes: list[int], ls_seconds: float) -> dict:
    rows = []
    for n in sizes:
        for objective in ("distance", "time", "fuel"):
            default = _run_one("solve", n, "auto", objective, "-")
            ref = _run_one("solve", n, "ls", objective, ls_seconds)
            rows.append(
                {
                    "fields": n,
                    "lines": default["lines"],
                    "objective": objective,
                    "default": default,
                    "ls_60s": ref,
                    "ratio": round(default["value"] / ref["value"], 4),
                }
            )
            print(json.dumps(rows[-1]), flush=True)
    return {"rows": rows}


def end_to_end(n_fields: int) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        field, fleet = _write_farm(Path(tmp), n_fields)
        out = Path(tmp) / "plan"
        cmd = [
            "/usr/bin/time",
            "-f",
            "%e %M",
            sys.executable,
            "-m",
            "farmroute",
            "plan",
            str(field),
            str(fleet),
            "--objective",
            "time",
            "--out",
            str(out),
        ]
        t0 = time.perf_counter()
        p = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
        wall = time.perf_counter() - t0
        summary = json.loads((out / "summary.json").read_text()) if p.returncode == 0 else {}
        wall_s, peak_kb = p.stderr.strip().splitlines()[-1].split()
    lines = sum(v.get("lines", 0) for v in summary.get("vehicles", [])) if summary else None
    return {
        "fields": n_fields,
        "lines": lines,
        "rc": p.returncode,
        "wall_s": round(float(wall_s), 1),
        "peak_gb": round(int(peak_kb) / 1e6, 2),
        "makespan_s": summary.get("totals", {}).get("makespan_s"),
        "planned_by": summary.get("planned_by"),
        "python_wall_s": round(wall, 1),
    }


def main() -> None:
    if len(sys.argv) > 1 and sys.argv[1] == "--one":
        task, n, solver, objective, seconds = sys.argv[2:7]
        print(json.dumps(one(task, int(n), solver, objective, None if seconds == "-" else float(seconds))))
        return
    ap = argparse.ArgumentParser()
    ap.add_argument("what", choices=("growth", "quality", "end-to-end"))
    ap.add_argument("--sizes", default=None, help="field counts, comma-separated")
    ap.add_argument("--fields", type=int, default=156)
    ap.add_argument("--ls-seconds", type=float, default=60.0)
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    if args.what == "growth":
        doc = growth([int(x) for x in (args.sizes or "4,11,32,72,144").split(",")])
    elif args.what == "quality":
        doc = quality([int(x) for x in (args.sizes or "32,144").split(",")], args.ls_seconds)
    else:
        doc = end_to_end(args.fields)
    doc["meta"] = {"command": " ".join(sys.argv), "width_m": WIDTH_M, "vehicles": VEHICLES, "seed": SEED}
    text = json.dumps(doc, indent=2)
    print(text)
    if args.out:
        Path(args.out).write_text(text + "\n")


if __name__ == "__main__":
    main()
