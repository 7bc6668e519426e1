"""``farmroute simulate``: where every vehicle of a written plan is at a moment."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from farmroute.errors import InputError
from farmroute.outputs.plan_folder import PlanFolder


@dataclass
class Snapshot:
    t_s: float
    makespan_s: float
    vehicles: list[dict]  # vehicle, status, line, seq, along_m, segment_length_m, lonlat


def states_at(plan_dir: str | Path, at: str) -> Snapshot:
    """Every vehicle's state at ``at`` (``50%`` of the makespan, ``1h30m``, ``5400s``, …)."""
    from pyproj import Transformer

    from farmroute.plan.timeline import parse_time

    folder = PlanFolder.read(plan_dir)
    tl = folder.timeline
    try:
        t = parse_time(at, tl.makespan_s)
    except ValueError:
        raise InputError(
            f"cannot read the moment {at!r}", param="at", fix="give e.g. 50%, 1h30m, 90m, 5400s or 1:30:00"
        ) from None
    if t < 0:
        raise InputError(
            f"{at} is before the start of the plan",
            param="at",
            fix="give a moment from 0 on, e.g. 50% or 1h30m (after the makespan every vehicle is finished)",
        )
    tr = Transformer.from_crs(folder.graph.crs, 4326, always_xy=True)
    rows = []
    for s in tl.state_at(t):
        lon, lat = tr.transform(s.xy[0], s.xy[1])
        rows.append(
            {
                "vehicle": s.vehicle,
                "status": s.status,
                "line": s.line,
                "seq": s.seq,
                "along_m": round(s.along_m, 2),
                "segment_length_m": round(s.segment_length_m, 2),
                "lonlat": [round(lon, 7), round(lat, 7)],
            }
        )
    return Snapshot(t, tl.makespan_s, rows)
