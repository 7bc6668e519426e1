"""Headland rounds: the passes that work a plot's headland, and plots too small for one.

A plot's headland (``h`` wide) is worked in ``ceil(h / w)`` rounds of the working width ``w``:
round ``k`` (1 = the outermost) is the closed pass ``(k − ½) w`` inside the boundary, and around
every hole. Where a round splits (a narrow neck), each part is a round of its own. A plot with
no working area left inside its headland is worked in concentric rounds down to its core; the
last core, narrower than two rounds, is worked as one straight line along its length. Only a
plot narrower than one working width is left out.

Every round is entered and left at one point of its ring (the point nearest ``toward``: the
depot, where the vehicles come from); entrance 0 works the ring anticlockwise, entrance 1
clockwise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely
import shapely.ops
from shapely.geometry import LineString, Point, Polygon
from shapely.geometry.base import BaseGeometry

MIN_RING_WIDTHS = 1.0  # rounds shorter than one working width are dropped
NARROW = "narrower than one working width"


@dataclass(frozen=True)
class Rounds:
    """A plot's headland work: closed rounds (each (k, 2), first point = last = the entry point,
    anticlockwise), their round number (1 = outermost), and core lines ((2, 2) each) of a small
    plot; ``left_out`` says why a plot gets nothing."""

    rings: tuple[np.ndarray, ...]
    number: tuple[int, ...]
    cores: tuple[np.ndarray, ...] = ()
    left_out: str | None = None

    def tasks(self) -> list[tuple[str, str, np.ndarray, np.ndarray]]:
        """The plot's headland tasks in task order, the one order everyone uses: (name suffix —
        ``H1``, ``H2a``, ``C1`` —, kind — "headland" or a core's "line" —, its path, its network
        points: a round's entry point, a core line's two ends)."""
        out, seen = [], {}
        for ring, n in zip(self.rings, self.number):
            seen[n] = seen.get(n, 0) + 1
            part = chr(ord("a") + seen[n] - 1) if self.number.count(n) > 1 else ""
            out.append((f"H{n}{part}", "headland", ring, ring[:1]))
        out += [(f"C{c + 1}", "line", core, core) for c, core in enumerate(self.cores)]
        return out


def _parts(g: BaseGeometry) -> list[Polygon]:
    return [p for p in shapely.get_parts(g) if isinstance(p, Polygon) and not p.is_empty and p.area > 1e-6]


def _ring_from(coords: np.ndarray, toward: np.ndarray) -> np.ndarray:
    """The closed ring ``coords`` (anticlockwise) restarted at its point nearest ``toward``."""
    ring = LineString(coords)
    s = float(ring.project(Point(toward)))
    start = np.asarray(ring.interpolate(s).coords[0])
    a = np.asarray(shapely.ops.substring(ring, s, ring.length).coords)
    b = np.asarray(shapely.ops.substring(ring, 0.0, s).coords) if s > 0 else np.zeros((0, 2))
    xy = np.vstack([a, b[1:]]) if len(b) else a
    xy[0] = xy[-1] = start
    return xy


def _rings_of(region: BaseGeometry, toward: np.ndarray, min_len: float) -> list[np.ndarray]:
    """Every boundary ring (outer and around holes) of ``region``, anticlockwise, from the entry."""
    out = []
    for part in _parts(region):
        part = shapely.geometry.polygon.orient(part, 1.0)
        for r in [part.exterior, *part.interiors]:
            if r.length >= min_len:
                coords = np.asarray(r.coords)
                if not shapely.LinearRing(coords).is_ccw:
                    coords = coords[::-1]
                out.append(_ring_from(coords, toward))
    return out


def _core_line(part: Polygon, width_m: float) -> np.ndarray | None:
    """A straight line along the long axis of a narrow core, ``w / 2`` short of its ends."""
    rect = np.asarray(part.minimum_rotated_rectangle.exterior.coords)[:4]
    e1, e2 = rect[1] - rect[0], rect[2] - rect[1]
    axis = e1 if np.linalg.norm(e1) >= np.linalg.norm(e2) else e2
    u = axis / max(np.linalg.norm(axis), 1e-12)
    c = np.asarray(part.centroid.coords[0])
    span = float(np.linalg.norm(axis)) + width_m
    cut = LineString([c - span * u, c + span * u]).intersection(part)
    pieces = [g for g in shapely.get_parts(cut) if isinstance(g, LineString) and g.length > 0]
    if not pieces:
        return None
    best = max(pieces, key=lambda g: g.length)
    xy = np.asarray(best.coords)[[0, -1]]
    length = float(np.linalg.norm(xy[1] - xy[0]))
    trim = min(width_m / 2, max(length / 2 - 0.5, 0.0))
    d = (xy[1] - xy[0]) / max(length, 1e-12)
    xy = np.array([xy[0] + trim * d, xy[1] - trim * d])
    return xy if np.linalg.norm(xy[1] - xy[0]) >= 1.0 else None


def headland_rounds(polygon: BaseGeometry, headland_m: float, width_m: float, has_working_area: bool, toward) -> Rounds:
    """The rounds of one plot (see the module): ``ceil(h / w)`` rounds around a working area, or
    concentric rounds down to a core line for a plot without one."""
    toward = np.asarray(toward, dtype=float)
    w = width_m
    if polygon.buffer(-w / 2).is_empty:
        return Rounds((), (), (), NARROW)
    rings: list[np.ndarray] = []
    number: list[int] = []
    cores: list[np.ndarray] = []
    n = max(1, math.ceil(headland_m / w - 1e-6)) if has_working_area else 10_000
    for k in range(n):
        rest = polygon.buffer(-k * w) if k else polygon
        if rest.is_empty:
            break
        if not has_working_area and rest.buffer(-w).is_empty:  # narrower than two rounds: the core
            for part in _parts(rest):
                line = _core_line(part, w)
                if line is not None:
                    cores.append(line)
            break
        found = _rings_of(polygon.buffer(-(k + 0.5) * w), toward, MIN_RING_WIDTHS * w)
        rings += found
        number += [k + 1] * len(found)
    return Rounds(tuple(rings), tuple(number), tuple(cores), None if rings or cores else NARROW)
