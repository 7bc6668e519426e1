"""How much of a plan's transfer drives cross-country: outside every plot and off every road.

Measured on the drawn legs of the timeline (the geometry ``routes.geojson`` holds), so it is
the same figure a reader recomputes from the written files: a leg's metres farther than
:data:`ROAD_TOLERANCE_M` from every road and outside every plot. A stretch of it longer than the
fleet's ``free_travel_max_m`` (a drive through other people's land, not the gap between two
neighbouring plots) is *beyond the limit*: the plan warns and names the plots it joins.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import shapely
from shapely.geometry import LineString

ROAD_TOLERANCE_M = 2.0  # a leg this close to a road drives on it
NEAR_PLOT_M = 5.0  # a stretch that ends this close to a plot joins it


@dataclass(frozen=True)
class Stretch:
    """One cross-country stretch beyond the limit."""

    vehicle: str
    length_m: float
    between: tuple[str, str]  # the plots (or "the yard") at its two ends


@dataclass(frozen=True)
class CrossCountry:
    transfer_m: float  # every transfer metre of the plan (legs between tasks, to and from the yard)
    cross_country_m: float  # of them outside every plot and off every road
    beyond_limit_m: float  # of those in stretches longer than ``limit_m``
    limit_m: float
    stretches: list[Stretch] = field(default_factory=list)

    @property
    def share(self) -> float:
        return self.cross_country_m / self.transfer_m if self.transfer_m > 0 else 0.0

    @property
    def plots(self) -> list[str]:
        """The plots the stretches beyond the limit join, each once."""
        return sorted({p for s in self.stretches for p in s.between if p not in ("the yard", "a road")})

    def to_json(self) -> dict:
        return {
            "transfer_m": round(self.transfer_m, 1),
            "cross_country_m": round(self.cross_country_m, 1),
            "share": round(self.share, 4),
            "free_travel_max_m": None if not np.isfinite(self.limit_m) else self.limit_m,
            "beyond_limit_m": round(self.beyond_limit_m, 1),
            "beyond_limit": [
                {"vehicle": s.vehicle, "length_m": round(s.length_m, 1), "between": list(s.between)}
                for s in self.stretches
            ],
        }

    def warning(self, has_roads: bool = False) -> str | None:
        """The plan's warning when it drives cross-country beyond the limit, else None
        (``has_roads``: the plan had roads, which do not reach the plots concerned)."""
        if not self.stretches:
            return None
        longest = max(self.stretches, key=lambda s: s.length_m)
        km, total_km = self.cross_country_m / 1000, self.transfer_m / 1000
        return (
            f"{self.share:.0%} of the transfer ({km:,.1f} of {total_km:,.1f} km) "
            f"drives cross-country, {self.beyond_limit_m / 1000:,.1f} km of it in {len(self.stretches)} stretch(es) "
            f"longer than {self.limit_m:,.0f} m (the longest {longest.length_m:,.0f} m, {longest.between[0]} – "
            f"{longest.between[1]}); plots concerned: {_listed(self.plots)}. "
            + ("Add roads that reach them" if has_roads else "Add roads")
            + " (the 'farmroute roads' command takes them from OpenStreetMap; give the file with {opt:roads}) "
            "or refuse such plans with {opt:no_free_travel}"
        )


def _listed(names: list[str], most: int = 8) -> str:
    """``A, B, C`` (the first ``most``, then how many more), or ``none``."""
    if not names:
        return "none"
    more = len(names) - most
    return ", ".join(names[:most]) + (f" and {more} more" if more > 0 else "")


def cross_country(timeline, plots: list, roads: list[LineString], limit_m: float) -> CrossCountry:
    """The cross-country share of ``timeline``'s transfer legs; ``plots`` are (id, polygon) pairs
    in the timeline's metres, ``roads`` the roads' lines."""
    legs, who = [], []
    for k, segs in enumerate(timeline.segments):
        for s in segs:
            if s.kind != "work" and s.length_m > 0 and len(s.xy) >= 2:
                legs.append(LineString(s.xy))
                who.append(timeline.vehicle_names[k])
    if not legs:
        return CrossCountry(0.0, 0.0, 0.0, limit_m)
    cover = shapely.union_all([p for _, p in plots] + [r.buffer(ROAD_TOLERANCE_M) for r in roads])
    shapely.prepare(cover)
    outside = shapely.difference(np.asarray(legs, dtype=object), cover)
    total = float(shapely.length(np.asarray(legs, dtype=object)).sum())
    cc = float(shapely.length(outside).sum())
    stretches: list[Stretch] = []
    poly_tree = shapely.STRtree([p for _, p in plots])
    road_lines = shapely.union_all(roads) if roads else None
    for g, name in zip(outside, who):
        for part in shapely.get_parts(shapely.line_merge(g) if g.geom_type == "MultiLineString" else g):
            if part.length > limit_m + 1e-6:
                ends = (shapely.Point(part.coords[0]), shapely.Point(part.coords[-1]))
                between = (_near(ends[0], plots, poly_tree, road_lines), _near(ends[1], plots, poly_tree, road_lines))
                stretches.append(Stretch(name, float(part.length), between))
    beyond = sum(s.length_m for s in stretches)
    return CrossCountry(total, cc, beyond, limit_m, stretches)


def _near(pt, plots, tree, road_lines) -> str:
    """What a stretch's end joins: a plot (its id), a road, else the yard (a start or end point)."""
    i, d = tree.query_nearest(pt, return_distance=True, all_matches=False)
    if len(i) and float(d[0]) <= NEAR_PLOT_M:
        return plots[int(i[0])][0]
    if road_lines is not None and road_lines.distance(pt) <= ROAD_TOLERANCE_M + NEAR_PLOT_M:
        return "a road"
    return "the yard"
