"""Large synthetic farms for scaling runs (issue 19): a grid of fields separated by tracks.

``large_farm(n_fields, width_m, n_vehicles, seed)`` lays ``n_fields`` plots on a near-square grid,
each a convex quadrilateral jittered inside a ``cell_m`` square (about 14.5 ha at the default
420 m, so 144 fields make 2,090 ha), with gaps of 15-40 m between neighbours (free travel: no roads),
the yard at the farm's south-west corner and ``n_vehicles`` tractors of the papers' table. The same
arguments give the same farm.
"""

from __future__ import annotations

import math

import numpy as np
from shapely.geometry import Polygon

from farmroute.scenarios.generator import _fleet_doc, _geojson_polygon, _ll_coords

CELL_M = 420.0  # fields of about 381 m (14.5 ha): 144 of them ≈ 2,090 ha


def _plot(rng: np.random.Generator, x0: float, y0: float, cell_m: float) -> Polygon:
    """A convex quadrilateral inside the cell [x0, x0 + cell] × [y0, y0 + cell], gaps left around."""
    g = rng.uniform(15.0, 40.0, 4) / 2  # half-gaps: W, S, E, N
    j = cell_m * 0.04
    pts = [
        (x0 + g[0] + rng.uniform(0, j), y0 + g[1] + rng.uniform(0, j)),
        (x0 + cell_m - g[2] - rng.uniform(0, j), y0 + g[1] + rng.uniform(0, j)),
        (x0 + cell_m - g[2] - rng.uniform(0, j), y0 + cell_m - g[3] - rng.uniform(0, j)),
        (x0 + g[0] + rng.uniform(0, j), y0 + cell_m - g[3] - rng.uniform(0, j)),
    ]
    return Polygon(pts)


def large_farm(
    n_fields: int, width_m: float = 12.0, n_vehicles: int = 10, seed: int = 0, cell_m: float = CELL_M
) -> tuple[dict, dict]:
    """(field GeoJSON dict, fleet dict) of a grid farm; see the module docstring."""
    if n_fields < 1 or n_vehicles < 1:
        raise ValueError("a farm needs at least one field and one vehicle")
    rng = np.random.default_rng([seed, n_fields, n_vehicles])
    cols = math.ceil(math.sqrt(n_fields))
    feats = []
    for k in range(n_fields):
        r, c = divmod(k, cols)
        poly = _plot(rng, c * cell_m, r * cell_m, cell_m)
        feats.append(
            {"type": "Feature", "properties": {"field_id": f"F{k + 1:03d}"}, "geometry": _geojson_polygon(poly)}
        )
    depot = _ll_coords([(-20.0, -20.0)])[0]
    fleet = _fleet_doc(rng, n_vehicles, float(width_m), None, None, depot)
    fleet["operation"]["headland"] = "skip"
    return {"type": "FeatureCollection", "features": feats}, fleet
