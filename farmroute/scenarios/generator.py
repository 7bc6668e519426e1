"""Scenarios: a field GeoJSON and a fleet YAML each, with the papers' distribution (docs/PROBLEM.md)
or cut from real field maps.

Synthetic: a convex quadrilateral farm inscribed in a square (side by plot count, doubled for
24 m), cut into convex plots by straight cuts (odd counts merge two neighbours), farm roads along
every plot border, working width 12 or 24 m with a 2w headland, vehicles from the papers' table,
the depot (or every start/end point) at a random plot corner; rejected unless every plot has
more than 3 lines and the farm at least 20. Real: a cluster of neighbouring fields of the Danish
farm map (concave, holes) or one Dutch field, free travel, a random fleet.

Scenario ``i`` of a set draws from its own random stream (seed, i), so a set is the same
whatever the number of worker processes.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from importlib import resources

import numpy as np
import shapely
import yaml
from pyproj import Transformer
from shapely.geometry import Polygon, box

from farmroute.errors import InputError

SIDE_M = {1: (400, 500), 2: (400, 600), 3: (500, 700), 4: (650, 750), 5: (700, 800), 6: (800, 900)}
GRID = {1: (0, 0), 2: (1, 0), 3: (1, 1), 4: (1, 1), 5: (2, 1), 6: (2, 1)}  # cuts across x, across y
ORIGIN_UTM32 = (560000.0, 6310000.0)  # a real place in Denmark (UTM 32N)
DEPOT_MODES = ("shared", "per-vehicle", "shared-end")
_TO_LL = Transformer.from_crs(32632, 4326, always_xy=True)


@dataclass(frozen=True)
class ScenarioSpec:
    plots: tuple[int, int] = (2, 6)
    vehicles: tuple[int, int] = (2, 6)
    widths_m: tuple[float, ...] = (12.0, 24.0)
    depot: str = "shared"
    source: str = "synthetic"  # or "real"
    headland: str = "skip"  # the fleets' headland setting (io.fleet.HEADLAND_MODES); skip: the papers' problem
    capacity: str = ""  # "" no tanks | "apply" (sprayers) | "collect" (combines): TANK_RANGES


def _ll_coords(xy) -> list:
    a = np.asarray(xy, dtype=float).reshape(-1, 2)
    lon, lat = _TO_LL.transform(a[:, 0] + ORIGIN_UTM32[0], a[:, 1] + ORIGIN_UTM32[1])
    return [[round(float(x), 7), round(float(y), 7)] for x, y in zip(lon, lat)]


def _geojson_polygon(poly: Polygon) -> dict:
    poly = shapely.geometry.polygon.orient(poly, 1.0)
    return {
        "type": "Polygon",
        "coordinates": [_ll_coords(poly.exterior.coords)] + [_ll_coords(r.coords) for r in poly.interiors],
    }


def sample_vehicle(rng: np.random.Generator) -> tuple[float, float, float, float]:
    """One vehicle of docs/PROBLEM.md: (work speed m/s, transfer speed m/s, work fuel L/s, transfer fuel L/s)."""
    vw = rng.uniform(1.0, 3.3)
    vf = rng.uniform(max(2.0, vw), 6.94)
    cf = rng.uniform(0.005, 0.008)
    cw = rng.uniform(max(0.007, cf), 0.01)
    return vw, vf, cw, cf


def _fleet_doc(rng: np.random.Generator, n_vehicles: int, width: float, starts, ends, depot) -> dict:
    vehicles = []
    for k in range(n_vehicles):
        vw, vf, cw, cf = sample_vehicle(rng)
        v = {
            "name": f"V{k + 1}",
            "work_speed_mps": round(vw, 4),
            "transfer_speed_mps": round(vf, 4),
            "work_fuel_lps": round(cw, 6),
            "transfer_fuel_lps": round(cf, 6),
            # the papers' model: one transfer speed everywhere, inside the plots too
            "field_speed_mps": round(vf, 4),
        }
        if starts is not None:
            v["start"] = starts[k]
        if ends is not None:
            v["end"] = ends[k]
        vehicles.append(v)
    doc = {
        "operation": {
            "working_width_m": width,
            "headland_width_m": 2 * width,
            "turning_radius_m": round(max(0.0, width / 2 + rng.uniform(-1, 1)), 3),
        }
    }
    if depot is not None:
        doc["depot"] = depot
    doc["vehicles"] = vehicles
    return doc


def _points(rng, corners_ll, n_vehicles, mode):
    """(depot, starts, ends) as lon/lat lists for the depot setting."""
    pick = lambda: corners_ll[int(rng.integers(len(corners_ll)))]  # noqa: E731
    if mode == "shared":
        return pick(), None, None
    if mode == "per-vehicle":
        return None, [pick() for _ in range(n_vehicles)], [pick() for _ in range(n_vehicles)]
    if mode == "shared-end":
        end = pick()
        return None, [pick() for _ in range(n_vehicles)], [end] * n_vehicles
    raise ValueError(f"unknown depot setting {mode!r}")


def synthetic_scenario(rng: np.random.Generator, n_plots: int, n_vehicles: int, widths, depot_mode: str):
    """One farm of the papers' distribution as (field GeoJSON dict, fleet dict), or None (retry)."""
    w = float(rng.choice(widths))
    lo, hi = SIDE_M[n_plots]
    side = rng.uniform(lo, hi) * (w / 12.0)
    f = rng.uniform(0.2, 0.8, 4)
    farm = Polygon([(f[0] * side, 0), (side, f[1] * side), ((1 - f[2]) * side, side), (0, (1 - f[3]) * side)])
    cx, cy = GRID[n_plots]
    xs = np.sort(rng.uniform(0.3, 0.7, cx)) if cx < 2 else np.sort(rng.uniform([0.25, 0.55], [0.45, 0.75]))
    ys = np.sort(rng.uniform(0.3, 0.7, cy))
    xb = np.concatenate([[0.0], xs, [1.0]]) * side
    yb = np.concatenate([[0.0], ys, [1.0]]) * side
    cells = [
        farm.intersection(box(xb[i], yb[j], xb[i + 1], yb[j + 1]))
        for i in range(len(xb) - 1)
        for j in range(len(yb) - 1)
    ]
    cells = [c for c in cells if c.area > 1.0]
    if n_plots % 2 == 1 and len(cells) == n_plots + 1:  # odd counts: merge two neighbours
        a = int(rng.integers(len(cells)))
        nb = [k for k in range(len(cells)) if k != a and cells[k].intersection(cells[a]).length > 1.0]
        if not nb:
            return None
        b = nb[int(rng.integers(len(nb)))]
        merged = (
            shapely.union_all([cells[a], cells[b]]).buffer(0.01, join_style="mitre").buffer(-0.01, join_style="mitre")
        )
        cells = [c for k, c in enumerate(cells) if k not in (a, b)] + [merged]
    if len(cells) != n_plots or any(c.geom_type != "Polygon" for c in cells):
        return None
    cells = [shapely.set_precision(c, 0.01) for c in cells]
    borders = shapely.line_merge(shapely.union_all([c.boundary for c in cells]))
    feats = [
        {"type": "Feature", "properties": {"field_id": f"P{k + 1}"}, "geometry": _geojson_polygon(c)}
        for k, c in enumerate(cells)
    ]
    feats += [
        {
            "type": "Feature",
            "properties": {"role": "road"},
            "geometry": {"type": "LineString", "coordinates": _ll_coords(g.coords)},
        }
        for g in shapely.get_parts(borders)
    ]
    corners = np.unique(np.round(np.vstack([np.asarray(c.exterior.coords) for c in cells]), 2), axis=0)
    depot, starts, ends = _points(rng, [_ll_coords([c])[0] for c in corners], n_vehicles, depot_mode)
    field = {"type": "FeatureCollection", "features": feats}
    return field, _fleet_doc(rng, n_vehicles, w, starts, ends, depot)


def _real_fields():
    out = {}
    for name in ("dk_farm_b_20_fields.geojson", "nl_brp_2023_fields_ge_1ha.geojson"):
        doc = json.loads(resources.files("farmroute.data").joinpath(name).read_text(encoding="utf-8"))
        out[name] = doc["features"]
    return out


def real_scenario(rng: np.random.Generator, n_plots: int, n_vehicles: int, widths, depot_mode: str):
    """Neighbouring real fields (Danish farm), or one Dutch field for a single plot; free travel."""
    fields = _real_fields()
    w = float(rng.choice(widths))
    if n_plots == 1 and rng.random() < 0.5:
        pool = fields["nl_brp_2023_fields_ge_1ha.geojson"]
        chosen = [pool[int(rng.integers(len(pool)))]]
    else:
        pool = fields["dk_farm_b_20_fields.geojson"]
        cents = np.array([shapely.geometry.shape(f["geometry"]).centroid.coords[0] for f in pool])
        seed_i = int(rng.integers(len(pool)))
        d = np.hypot(*(cents - cents[seed_i]).T * np.array([[np.cos(np.radians(57.0))], [1.0]]))
        chosen = [pool[k] for k in np.argsort(d)[:n_plots]]
    polys = [shapely.geometry.shape(f["geometry"]) for f in chosen]
    hull = shapely.union_all(polys).convex_hull
    # the yard: 30 m outside the fields' hull, at a random point of its rim (degrees ≈ m / 111 km)
    rim = hull.buffer(30 / 111_000.0).exterior
    p = rim.interpolate(float(rng.uniform(0, rim.length)))
    depot = [round(p.x, 7), round(p.y, 7)]
    corner_pts = [
        [round(x, 7), round(y, 7)]
        for x, y in (rim.interpolate(float(rng.uniform(0, rim.length))).coords[0] for _ in range(2 * n_vehicles + 1))
    ]
    if depot_mode == "shared":
        starts = ends = None
    else:
        depot = None
        starts = corner_pts[:n_vehicles]
        ends = corner_pts[n_vehicles : 2 * n_vehicles] if depot_mode == "per-vehicle" else [corner_pts[-1]] * n_vehicles
    feats = [
        {"type": "Feature", "properties": {"field_id": f["properties"]["field_id"]}, "geometry": f["geometry"]}
        for f in chosen
    ]
    return {"type": "FeatureCollection", "features": feats}, _fleet_doc(rng, n_vehicles, w, starts, ends, depot)


# Tanks of generated fleets (docs/SCENARIOS.md in the repository's docs: sources and reasoning):
# sprayers apply 100-300 L/ha of water and product from 1,000-4,000 L tanks (mounted 1,000-1,800
# L, trailed 2,000-4,000 L); combines collect 6-10 t/ha of grain into 8-14 t grain tanks. A stop
# takes 5-15 min; shifts (spraying windows, working days) last 4-10 h.
TANK_RANGES = {
    "apply": {"unit": "L", "rate_per_ha": (100.0, 300.0), "capacity": (1000.0, 4000.0)},
    "collect": {"unit": "t", "rate_per_ha": (6.0, 10.0), "capacity": (8.0, 14.0)},
}
SERVICE_MIN = (5.0, 15.0)
SHIFT_H = (4.0, 10.0)
TANK_STREAM = 17  # the tanks' random stream: a set with tanks has the same farms as one without


def add_tanks(doc: dict, material: str, rng: np.random.Generator) -> None:
    """Tanks, service points (the depot, else the vehicles' starts) and shifts into a fleet doc."""
    r = TANK_RANGES[material]
    op = doc["operation"]
    op["material"] = material
    op["unit"] = r["unit"]
    op["rate_per_ha"] = round(float(rng.uniform(*r["rate_per_ha"])), 1)
    op["service_time_min"] = round(float(rng.uniform(*SERVICE_MIN)), 1)
    if "depot" not in doc:
        starts = [v["start"] for v in doc["vehicles"] if isinstance(v.get("start"), list)]
        op["service_points"] = [list(p) for p in dict.fromkeys(tuple(p) for p in starts)]
    for v in doc["vehicles"]:
        v["capacity"] = round(float(rng.uniform(*r["capacity"])), 1 if r["unit"] == "t" else 0)
        v["shift_h"] = round(float(rng.uniform(*SHIFT_H)), 1)


def parse_range(text: str, param: str, lo: int, hi: int) -> tuple[int, int]:
    try:
        parts = [int(x) for x in text.split("-")] if "-" in text else [int(text)] * 2
        a, b = parts
    except ValueError:
        raise InputError(f"cannot read {text!r}", param=param, fix="give a count or a range like 2-6") from None
    if not lo <= a <= b <= hi:
        raise InputError(f"{text} is outside {lo}-{hi}", param=param, fix=f"give a range within {lo}-{hi}")
    return a, b


def dump_field(doc: dict) -> str:
    return json.dumps(doc, separators=(",", ":")) + "\n"


def dump_fleet(doc: dict) -> str:
    return yaml.safe_dump(doc, sort_keys=False)


def scenario_texts(seed: int, index: int, spec: ScenarioSpec, max_tries: int = 200):
    """Scenario ``index`` of a set: (field text, fleet text, problem), drawn from stream (seed, index)."""
    import tempfile
    from pathlib import Path

    from farmroute.io.fields import read_field_file
    from farmroute.io.fleet import load_fleet
    from farmroute.problem.build import problem_from

    rng = np.random.default_rng([seed, index])
    make = synthetic_scenario if spec.source == "synthetic" else real_scenario
    for _ in range(max_tries):
        n_plots = int(rng.integers(spec.plots[0], spec.plots[1] + 1))
        n_vehicles = int(rng.integers(spec.vehicles[0], spec.vehicles[1] + 1))
        made = make(rng, n_plots, n_vehicles, spec.widths_m, spec.depot)
        if made is None:
            continue
        made[1]["operation"]["headland"] = spec.headland
        if spec.capacity:
            add_tanks(made[1], spec.capacity, np.random.default_rng([seed, index, TANK_STREAM]))
        field_text, fleet_text = dump_field(made[0]), dump_fleet(made[1])
        # through the files and the same reader as user fields: one source of truth
        with tempfile.TemporaryDirectory() as tmp:
            (Path(tmp) / "fields.geojson").write_text(field_text)
            (Path(tmp) / "fleet.yaml").write_text(fleet_text)
            try:
                problem = problem_from(
                    read_field_file(Path(tmp) / "fields.geojson"), load_fleet(Path(tmp) / "fleet.yaml")
                )
            except InputError:
                continue
        counts = [p["lines"] for p in problem.graph.plots if p["skipped"] is None]  # sweep lines, rounds aside
        if sum(counts) < 20 or (spec.source == "synthetic" and (min(counts) <= 3 or len(counts) < n_plots)):
            continue
        return field_text, fleet_text, problem
    raise RuntimeError(f"scenario {index}: no acceptable farm in {max_tries} tries")
