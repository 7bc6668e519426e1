"""Benchmark: cross-country travel with and without roads (issue 18).

Usage: python benchmarks/roads.py [--seconds 2] [--roads-20 FILE] [--out runs/bench-roads]

For each farm and objective, the default plan (auto, ``--seconds``) without roads and with a
roads file: transfer km, the share of it cross-country (outside every plot, farther than 2 m
from every road), the km of it in stretches longer than the fleet's ``free_travel_max_m``, the
longest such stretch, makespan and fuel, and the field model's build time.

- ``dk sample``: ``samples/dk_farm`` (7 fields, 4 tractors), with ``samples/dk_farm/roads.osm``
  (drawn for farmroute, not OpenStreetMap data).
- ``dk 20 fields``: the whole 20-field farm the sample comes from (``farmroute/data``, 8.7 ×
  10.9 km), with the sample's yard and fleet; with roads only when ``--roads-20`` gives an OSM
  extract or roads file for it (none is bundled: fetching one needs internet).

Prints a table and writes ``results.json`` into ``--out``.
"""

from __future__ import annotations

import argparse
import json
import logging
import tempfile
import time
from pathlib import Path

from farmroute.app.common import offroad
from farmroute.plan.evaluate import evaluate
from farmroute.plan.timeline import build_timeline
from farmroute.problem.build import build_problem
from farmroute.solvers import solve
from farmroute.solvers.stop import MaxRuntime

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "samples" / "dk_farm"
OBJECTIVES = ("distance", "time", "fuel")


def twenty_fields(tmp: Path) -> Path:
    """The 20-field farm with the sample's yard as its depot."""
    src = json.loads((ROOT / "farmroute" / "data" / "dk_farm_b_20_fields.geojson").read_text())
    depot = next(
        f
        for f in json.loads((SAMPLE / "fields.geojson").read_text())["features"]
        if f["properties"].get("role") == "depot"
    )
    src["features"].append(depot)
    path = tmp / "dk_20_fields.geojson"
    path.write_text(json.dumps(src))
    return path


def run(field: Path, fleet: Path, roads: Path | None, seconds: float) -> dict:
    t0 = time.perf_counter()
    problem = build_problem(field, fleet, roads=roads)
    build_s = time.perf_counter() - t0
    out: dict = {"build_s": round(build_s, 2), "lines": problem.graph.n_lines}
    for objective in OBJECTIVES:
        res = solve(problem.graph, objective, MaxRuntime(seconds), seed=0, solver="auto")
        ev = evaluate(problem.graph, res.plan)
        cc = offroad(problem.model, problem.fleet.free_travel_max_m, field, build_timeline(problem.graph, res.plan))
        out[objective] = {
            "transfer_km": round(ev.distance_m / 1000, 2),
            "cross_country_share": round(cc.share, 4),
            "beyond_limit_km": round(cc.beyond_limit_m / 1000, 2),
            "longest_stretch_m": round(max((s.length_m for s in cc.stretches), default=0.0), 0),
            "plots_concerned": cc.plots,
            "makespan_h": round(ev.makespan_s / 3600, 2),
            "fuel_l": round(ev.total_fuel_l, 1),
        }
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=2.0)
    ap.add_argument("--roads-20", type=Path, default=None)
    ap.add_argument("--out", type=Path, default=Path("runs/bench-roads"))
    a = ap.parse_args()
    logging.getLogger("farmroute").setLevel(logging.ERROR)
    fleet = SAMPLE / "fleet.yaml"
    with tempfile.TemporaryDirectory() as tmp:
        big = twenty_fields(Path(tmp))
        cases = [
            ("dk sample, no roads", SAMPLE / "fields.geojson", None),
            ("dk sample, roads.osm", SAMPLE / "fields.geojson", SAMPLE / "roads.osm"),
            ("dk 20 fields, no roads", big, None),
        ]
        if a.roads_20 is not None:
            cases.append((f"dk 20 fields, {a.roads_20.name}", big, a.roads_20))
        res: dict = {"provenance": f"python benchmarks/roads.py --seconds {a.seconds}", "cases": {}}
        head = ("case", "objective", "transfer km", "cross-country", "beyond km", "longest m", "makespan h", "fuel L")
        print("{:28s} {:9s} {:>11s} {:>13s} {:>9s} {:>9s} {:>10s} {:>7s}".format(*head))
        for name, field, roads in cases:
            r = run(field, fleet, roads, a.seconds)
            res["cases"][name] = r
            for o in OBJECTIVES:
                x = r[o]
                print(
                    f"{name:28s} {o:9s} {x['transfer_km']:11.2f} {x['cross_country_share']:13.1%} "
                    f"{x['beyond_limit_km']:9.2f} {x['longest_stretch_m']:9.0f} {x['makespan_h']:10.2f} "
                    f"{x['fuel_l']:7.1f}",
                    flush=True,
                )
    a.out.mkdir(parents=True, exist_ok=True)
    (a.out / "results.json").write_text(json.dumps(res, indent=1) + "\n")


if __name__ == "__main__":
    main()
