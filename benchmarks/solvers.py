"""Benchmark: random, ga, oga (100×100), ls (1 s) and ortools on paper-like farms and the samples.

Usage: python benchmarks/solvers.py --count 50 --ortools-seconds 30 --out runs/bench-solvers

Instances follow SCENARIOS.md in a simple form: a convex quadrilateral farm inscribed in a
square (side by plot count), cut into 2–6 plots by straight cuts (odd counts merge two
neighbours), farm roads along every plot border, w ∈ {12, 24} m with a 2w headland, the papers'
vehicle distribution, the depot at a random plot corner; rejected unless every plot has more
than 3 lines and the farm at least 20. Each goes through the same field model as user files.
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
import shapely
from pyproj import Transformer
from shapely.geometry import LineString, Polygon, box

from farmroute.errors import InputError
from farmroute.io.fields import FieldInput, PlotInput, read_field_file
from farmroute.io.fleet import Fleet, VehicleParams, load_fleet
from farmroute.plan.evaluate import evaluate
from farmroute.problem.build import problem_from
from farmroute.solvers import solve
from farmroute.solvers.oga import OGAParams, run_oga
from farmroute.solvers.stop import MaxRuntime

ROOT = Path(__file__).resolve().parents[1]
SIDE_M = {1: (400, 500), 2: (400, 600), 3: (500, 700), 4: (650, 750), 5: (700, 800), 6: (800, 900)}
GRID = {2: (1, 0), 3: (1, 1), 4: (1, 1), 5: (2, 1), 6: (2, 1)}  # (cuts along x, cuts along y)
TO_LL = Transformer.from_crs(32632, 4326, always_xy=True)
ORIGIN = (560000.0, 6310000.0)


def _ll(geom):
    return shapely.transform(geom, lambda xy: np.column_stack(TO_LL.transform(xy[:, 0] + ORIGIN[0], xy[:, 1] + ORIGIN[1])))


def generate(rng: np.random.Generator, n_plots: int, n_vehicles: int):
    """One paper-like instance as (FieldInput, Fleet), or None when rejected."""
    w = float(rng.choice([12.0, 24.0]))
    lo, hi = SIDE_M[n_plots]
    side = rng.uniform(lo, hi) * (w / 12.0)
    f = rng.uniform(0.2, 0.8, 4)
    farm = Polygon([(f[0] * side, 0), (side, f[1] * side), ((1 - f[2]) * side, side), (0, (1 - f[3]) * side)])
    cx, cy = GRID[n_plots]
    xs = np.sort(rng.uniform(0.3, 0.7, cx)) if cx == 1 else np.sort(rng.uniform([0.25, 0.55], [0.45, 0.75]))
    ys = np.sort(rng.uniform(0.3, 0.7, cy))
    xb = np.concatenate([[0.0], xs, [1.0]]) * side
    yb = np.concatenate([[0.0], ys, [1.0]]) * side
    cells = [farm.intersection(box(xb[i], yb[j], xb[i + 1], yb[j + 1]))
             for i in range(len(xb) - 1) for j in range(len(yb) - 1)]
    cells = [c for c in cells if c.area > 1.0]
    if n_plots % 2 == 1 and len(cells) > n_plots:  # merge two neighbours
        a = int(rng.integers(len(cells)))
        nb = [k for k in range(len(cells)) if k != a and cells[k].intersection(cells[a]).length > 1.0]
        b = nb[int(rng.integers(len(nb)))]
        merged = shapely.union_all([cells[a], cells[b]]).buffer(0.01).buffer(-0.01)
        cells = [c for k, c in enumerate(cells) if k not in (a, b)] + [merged]
    if len(cells) != n_plots or any(c.geom_type != "Polygon" for c in cells):
        return None
    borders = shapely.line_merge(shapely.union_all([c.boundary for c in cells]))
    roads = [_ll(g) for g in shapely.get_parts(borders)]
    corners = np.unique(np.round(np.vstack([np.asarray(c.exterior.coords) for c in cells]), 1), axis=0)
    depot = corners[int(rng.integers(len(corners)))]
    # the depot sits just outside the farm corner it was drawn at, on the border road
    field = FieldInput("generated", tuple(PlotInput(f"P{k + 1}", _ll(c), f"plot {k + 1}") for k, c in enumerate(cells)),
                       tuple(roads), tuple(np.asarray(_ll(shapely.Point(depot)).coords[0])))
    vehicles = []
    for k in range(n_vehicles):
        vw = rng.uniform(1.0, 3.3)
        vf = rng.uniform(max(2.0, vw), 6.94)
        cf = rng.uniform(0.005, 0.008)
        cw = rng.uniform(max(0.007, cf), 0.01)
        vehicles.append(VehicleParams(f"V{k + 1}", vw, vf, cw, cf, None, None))
    fleet = Fleet(w, 2 * w, max(0.0, w / 2 + rng.uniform(-1, 1)), None, None, tuple(vehicles), "generated")
    return field, fleet


def instances(count: int, seed: int):
    rng = np.random.default_rng(seed)
    combos = [(p, v) for p in range(2, 7) for v in range(2, 7)]
    out, tries = [], 0
    while len(out) < count and tries < count * 20:
        p, v = combos[len(out) % len(combos)]
        tries += 1
        inst = generate(rng, p, v)
        if inst is None:
            continue
        try:
            problem = problem_from(*inst)
        except InputError:
            continue
        counts = [x["lines"] for x in problem.graph.plots]
        if min(counts) <= 3 or sum(counts) < 20:
            continue
        out.append((f"gen{len(out):03d}-p{p}v{v}", problem))
    return out


def run_all(problem, objective, ortools_s, seed):
    g = problem.graph
    res = {}
    runs = {
        "random": lambda: solve(g, objective, seed=seed, solver="random"),
        "ga": lambda: run_oga(g, objective, MaxRuntime(600), seed, OGAParams(100, 100, ordered=False)),
        "oga": lambda: run_oga(g, objective, MaxRuntime(600), seed, OGAParams(100, 100)),
        "ls": lambda: solve(g, objective, stop=MaxRuntime(1.0), seed=seed, solver="ls"),
    }
    if ortools_s > 0:
        runs["ortools"] = lambda: solve(g, objective, stop=MaxRuntime(ortools_s), seed=seed, solver="ortools")
    for name, fn in runs.items():
        t0 = time.perf_counter()
        plan = fn()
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
                row = {"instance": name, "lines": problem.graph.n_lines, "vehicles": problem.graph.n_vehicles,
                       "objective": objective, "results": res}
                rows.append(row)
                logf.write(json.dumps(row) + "\n")
                logf.flush()
                print(name, objective, {k: round(v[objective], 2) for k, v in res.items()}, flush=True)
    report = summarise(rows)
    (out / "benchmark.md").write_text(report)
    print(report)


def summarise(rows) -> str:
    lines = []
    for subset, keep in (("generated", lambda r: r["instance"].startswith("gen")),
                         ("samples", lambda r: r["instance"].startswith("sample"))):
        chosen = [r for r in rows if keep(r)]
        if not chosen:
            continue
        n_inst = len({r["instance"] for r in chosen})
        lines.append(f"## {subset}: {n_inst} instances, "
                     f"{min(r['lines'] for r in chosen)}–{max(r['lines'] for r in chosen)} lines\n")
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
                lines.append(f"| {sv}-{suffix} | {vals[:, 0].mean():,.0f} | {vals[:, 1].mean():,.0f} | "
                             f"{vals[:, 2].mean():.2f} | {vals[:, 3].mean():.2f} | {gap.mean():.2f} (max {gap.max():.1f}) |")
        lines.append("")
    return "\n".join(lines)


if __name__ == "__main__":
    main()
