"""Benchmark: the whole 20-field Danish farm at 12 m working width → lines + task graph.

Usage: python benchmarks/field_model.py [FIELD.geojson] [--width 12] [--repeat 3]

Reports the wall time of reading, geometry (headlands, directions, lines), network, shortest
paths and the distance tables (best of --repeat runs), excluding Python start-up and imports.
The target (issue 2) is ≤ 5 s in all on the project's 2-core machine.
"""

from __future__ import annotations

import argparse
import json
import logging
import tempfile
import time
from pathlib import Path

from farmroute.io.fields import read_field_file
from farmroute.io.fleet import load_fleet
from farmroute.problem.build import problem_from

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_FIELD = ROOT.parent / "shared" / "data" / "dk_farm_b_20_fields.geojson"
FLEET = """
operation: {working_width_m: WIDTH, turning_radius_m: 6}
depot: [9.934, 56.9962]
vehicles:
  - {name: T1, work_speed_kmh: 9, transfer_speed_kmh: 25, work_fuel_lph: 38, transfer_fuel_lph: 24}
  - {name: T2, work_speed_kmh: 8, transfer_speed_kmh: 22, work_fuel_lph: 30, transfer_fuel_lph: 20}
  - {name: T3, work_speed_kmh: 7, transfer_speed_kmh: 18, work_fuel_lph: 27, transfer_fuel_lph: 19}
  - {name: T4, work_speed_kmh: 6.5, transfer_speed_kmh: 20, work_fuel_lph: 18, transfer_fuel_lph: 12}
"""


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("field", nargs="?", default=str(DEFAULT_FIELD))
    ap.add_argument("--width", type=float, default=12.0)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    if not Path(args.field).exists():
        ap.error(f"{args.field} not found: give the path of dk_farm_b_20_fields.geojson (shared/data)")
    logging.getLogger("farmroute").setLevel(logging.ERROR)
    tmp = tempfile.TemporaryDirectory()
    fleet_path = Path(tmp.name) / "fleet.yaml"
    fleet_path.write_text(FLEET.replace("WIDTH", str(args.width)))

    best = None
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        field = read_field_file(args.field)
        fleet = load_fleet(fleet_path)
        t1 = time.perf_counter()
        problem = problem_from(field, fleet)
        t2 = time.perf_counter()
        tm = problem.model.timings_s
        row = {
            "read_s": t1 - t0,
            **{f"{k}_s": v for k, v in tm.items()},
            "tables_s": (t2 - t1) - sum(tm.values()),
            "total_s": t2 - t0,
        }
        if best is None or row["total_s"] < best["total_s"]:
            best = row
    g = problem.graph
    active = problem.model.active_plots
    result = {
        "field": Path(args.field).name,
        "width_m": args.width,
        "plots": len(problem.model.plots),
        "plots_with_lines": len(active),
        "lines": g.n_lines,
        "vehicles": g.n_vehicles,
        "network_nodes": problem.model.network.n_nodes,
        "network_edges": int(len(problem.model.network.edge_u)),
        "network_mode": problem.model.network.mode,
        **{k: round(v, 3) for k, v in best.items()},
    }
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
