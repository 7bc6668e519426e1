"""Working direction and working lines of one working area (metric coordinates).

Conventions
- A direction is a grid bearing in degrees, clockwise from grid north, in [0, 180).
- Along-track unit vector ``u = (sin b, cos b)``; across-track ``n = (cos b, -sin b)``.
- Lines are parallel to ``u``, spaced exactly ``width`` apart across ``n``; the first pass is
  centred ``width/2`` inside the working area's edge. When the working area's extent across is
  not a multiple of the width, the last pass is centred ``width/2`` inside the far edge (it
  overlaps its neighbour) so that the area is covered.
- Entrance 0 of a line is its end with the smaller along-track coordinate: working from
  entrance 0 to entrance 1 runs along the bearing ``b``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry import MultiPolygon, Polygon


@dataclass(frozen=True)
class SweepLines:
    """The working lines of one direction over a set of working-area pieces."""

    bearing_deg: float
    ends_xy: np.ndarray  # (n, 2, 2): [line, entrance, xy]
    offset_m: np.ndarray  # (n,) across-track coordinate of each line
    piece: np.ndarray  # (n,) index of the working-area piece it lies in
    dropped_length_m: float
    dropped_count: int

    @property
    def count(self) -> int:
        return len(self.offset_m)

    @property
    def length_m(self) -> np.ndarray:
        return np.linalg.norm(self.ends_xy[:, 1] - self.ends_xy[:, 0], axis=1)


def axes(bearing_deg: float) -> tuple[np.ndarray, np.ndarray]:
    b = np.radians(bearing_deg)
    return np.array([np.sin(b), np.cos(b)]), np.array([np.cos(b), -np.sin(b)])


def _edges(pieces: list[Polygon]) -> np.ndarray:
    """All ring edges of the pieces as vectors (E, 2)."""
    vecs = []
    for p in pieces:
        for ring in [p.exterior, *p.interiors]:
            c = np.asarray(ring.coords)
            vecs.append(np.diff(c, axis=0))
    return np.concatenate(vecs) if vecs else np.zeros((0, 2))


def crossing_estimate(pieces: list[Polygon], bearings_deg: np.ndarray) -> np.ndarray:
    """Fast estimate of the number of line crossings per candidate bearing.

    Σ |edge · n| is twice the extent across for a convex piece and counts every boundary
    crossing of the sweep for a concave one: fewer crossings, fewer (and longer) lines.
    """
    e = _edges(pieces)
    b = np.radians(bearings_deg)
    normals = np.stack([np.cos(b), -np.sin(b)], axis=1)  # (A, 2)
    return np.abs(e @ normals.T).sum(axis=0)


FINAL_PASS_MIN_STRIP = 0.02  # × width: a narrower uncovered strip gets no extra (near-copy) pass
MAX_SWEEPS = 20_000


def sweep(
    pieces: list[Polygon],
    bearing_deg: float,
    width_m: float,
    min_length_m: float,
    final_pass_min_strip: float = FINAL_PASS_MIN_STRIP,
) -> SweepLines:
    """Cut the working-area pieces into lines along ``bearing_deg`` spaced ``width_m``.

    When the strip left after the last whole pass is wider than ``final_pass_min_strip`` × w,
    one more pass is centred w/2 inside the far edge.
    """
    u, n = axes(bearing_deg)
    ends, offsets, piece_idx = [], [], []
    dropped_len, dropped_n = 0.0, 0
    for k, piece in enumerate(pieces):
        coords = np.asarray(piece.exterior.coords)
        along = coords @ u
        across = coords @ n
        a0, a1 = along.min() - 1.0, along.max() + 1.0
        v0, v1 = across.min(), across.max()
        extent = v1 - v0
        if extent / width_m > MAX_SWEEPS:
            raise ValueError(f"{extent / width_m:.0f} passes across one working area")
        if extent <= width_m:
            vs = np.array([v0 + extent / 2.0])
        else:
            count = int(np.floor(extent / width_m + 1e-9))
            vs = v0 + width_m / 2.0 + width_m * np.arange(count)
            if v1 - (vs[-1] + width_m / 2.0) > final_pass_min_strip * width_m:
                vs = np.append(vs, v1 - width_m / 2.0)
        starts = vs[:, None] * n + a0 * u
        stops = vs[:, None] * n + a1 * u
        sweeps = shapely.linestrings(np.stack([starts, stops], axis=1))
        cut = shapely.intersection(sweeps, piece)
        for v, geom in zip(vs, cut):
            for part in _segments(geom):
                c = np.asarray(part.coords)
                t = c @ u
                p0, p1 = c[np.argmin(t)], c[np.argmax(t)]
                length = float(t.max() - t.min())
                if length < min_length_m:
                    dropped_len += length
                    dropped_n += 1
                    continue
                ends.append([p0, p1])
                offsets.append(v)
                piece_idx.append(k)
    ends_arr = np.asarray(ends, dtype=float).reshape(-1, 2, 2)
    offsets_arr = np.asarray(offsets, dtype=float)
    piece_arr = np.asarray(piece_idx, dtype=int)
    # serpentine-friendly order: by piece, then across, then along
    if len(offsets_arr):
        along0 = ends_arr[:, 0] @ u
        order = np.lexsort((along0, offsets_arr, piece_arr))
        ends_arr, offsets_arr, piece_arr = ends_arr[order], offsets_arr[order], piece_arr[order]
    return SweepLines(bearing_deg % 180.0, ends_arr, offsets_arr, piece_arr, dropped_len, dropped_n)


def extend_to_swaths(lines: SweepLines, pieces: list[Polygon], width_m: float) -> SweepLines:
    """The lines lengthened at both ends until their whole swath (``width_m`` wide) has left the
    working area: where the edge is not square to the lines, the centre line alone stops short and
    leaves a wedge unworked. An end moves at most ``w / 2`` (measured square to the edge) into the
    headland, which its rounds work too. A line whose swath meets another line's of the same pass
    (a notch between two pieces of one sweep) keeps its ends."""
    if lines.count == 0:
        return lines
    u, n = axes(lines.bearing_deg)
    ends = lines.ends_xy.copy()
    t = ends @ u  # (N, 2) along-track positions of the ends
    for k, piece in enumerate(pieces):
        idx = np.flatnonzero(lines.piece == k)
        if not len(idx):
            continue
        coords = np.asarray(piece.exterior.coords)
        lo, hi = (coords @ u).min() - width_m, (coords @ u).max() + width_m
        for i in idx:
            v = lines.offset_m[i]
            corners = [(v - width_m / 2, lo), (v + width_m / 2, lo), (v + width_m / 2, hi), (v - width_m / 2, hi)]
            strip = Polygon([a * n + b * u for a, b in corners])
            centre = shapely.LineString(ends[i])
            parts = [g for g in shapely.get_parts(strip.intersection(piece)) if isinstance(g, Polygon)]
            own = [g for g in parts if g.intersects(centre)]
            if len(own) != 1:
                continue
            same = [j for j in idx if j != i and abs(lines.offset_m[j] - v) < 1e-6]
            if any(own[0].intersects(shapely.LineString(ends[j])) for j in same):
                continue
            along = np.asarray(own[0].exterior.coords) @ u
            lo_i, hi_i = min(t[i].min(), along.min()), max(t[i].max(), along.max())
            first = int(np.argmin(t[i]))
            ends[i, first] = v * n + lo_i * u
            ends[i, 1 - first] = v * n + hi_i * u
    return SweepLines(lines.bearing_deg, ends, lines.offset_m, lines.piece, lines.dropped_length_m, lines.dropped_count)


def _segments(geom) -> list:
    """The straight pieces of a sweep line cut by a polygon (points and empties dropped)."""
    if geom.is_empty:
        return []
    if shapely.get_type_id(geom) == 1:  # the common case: one straight piece
        return [geom]
    parts = shapely.get_parts(geom)
    lines = parts[np.isin(shapely.get_type_id(parts), (1, 5))]
    if len(lines) == 0:
        return []
    merged = shapely.line_merge(shapely.union_all(lines))
    return list(shapely.get_parts(merged))


def best_direction(
    pieces: list[Polygon], width_m: float, min_length_m: float, step_deg: float = 1.0, refine: int = 6
) -> SweepLines:
    """Direction with the fewest lines: estimate over all bearings, count the best few exactly.

    Candidates are the best local minima of the crossing estimate and the bearings of the
    longest edges. A direction that drops much of the area as too-short pieces is no candidate:
    only directions within 2% of the longest total line length compete on the number of lines;
    ties go to the longer total, then the smaller bearing.
    """
    bearings = np.arange(0.0, 180.0, step_deg)
    est = crossing_estimate(pieces, bearings)
    left, right = np.roll(est, 1), np.roll(est, -1)
    minima = np.flatnonzero((est <= left) & (est <= right))
    cands = list(bearings[minima[np.argsort(est[minima])][:refine]])
    e = _edges(pieces)
    if len(e):
        lengths = np.linalg.norm(e, axis=1)
        for idx in np.argsort(-lengths)[:refine]:
            cands.append(float(np.degrees(np.arctan2(e[idx, 0], e[idx, 1])) % 180.0))
    tried = [sweep(pieces, b, width_m, min_length_m) for b in dict.fromkeys(round(c, 6) for c in cands)]
    reference = sum(p.area for p in pieces) / width_m
    least = min(t.dropped_length_m for t in tried)
    fair = [
        (t.count == 0, t.count, t.dropped_length_m, t.bearing_deg, k)
        for k, t in enumerate(tried)
        if t.dropped_length_m <= least + 0.02 * reference
    ]
    return tried[min(fair)[4]]


def polygon_pieces(geom) -> list[Polygon]:
    if geom is None or geom.is_empty:
        return []
    if isinstance(geom, Polygon):
        return [geom]
    if isinstance(geom, MultiPolygon):
        return list(geom.geoms)
    return [g for g in shapely.get_parts(geom) if isinstance(g, Polygon) and not g.is_empty]
