"""Turns between the working lines of a plot, as driven: the path a head-on transfer (leaving one
line, entering another line of the plot in the opposite direction) is priced *and* drawn with.

A vehicle leaves line ``i`` at ``p`` heading ``u`` and enters line ``j`` at ``q`` heading ``-u``
(the lines of a plot are parallel). In the turn's own frame (``x`` across towards ``j``, ``y``
along ``u``, ``p`` at the origin) ``q = (d, s)``: ``d`` the spacing, ``s`` the stagger of the two
line ends. With the fleet's turning radius ``R`` the shapes are

- ``pi`` (``d >= 2R``): a quarter circle, ``d - 2R`` straight, a quarter circle: ``πR + d - 2R``;
- ``omega`` (bulb, ``d < 2R``): three arcs of radius ``R`` (out, round, back in):
  ``R (π + 4α)``, ``α = acos((2R + d) / 4R)``;
- ``three-point`` (``d < 2R``, where the bulb does not fit): forward quarter circle, reverse
  ``|2R - d|`` straight, forward quarter circle: ``πR + |2R - d|``;

each with ``|s|`` straight along the line's axis added (before the turn when ``q`` lies further
out than ``p``, after it otherwise). A turn is used only where it lies inside the plot and
outside every working area (in the headland); otherwise the transfer follows the network.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry.base import BaseGeometry

NETWORK, PI, OMEGA, THREE_POINT = 0, 1, 2, 3
KINDS = ("network", "pi", "omega", "three-point")  # index = the code in a turn table
ARC_SEGMENTS = 12  # chords per quarter circle: drawn arcs are 0.07% shorter than the true ones
SAME_M = 1e-3  # lines 2R apart within a millimetre take a Π turn (the bulb would have no bulge)
MAX_SPACING_LINES = 10  # turns are tried between lines up to 2R + 10 working widths apart


def base_length_m(kind: int, d: np.ndarray, radius_m: float) -> np.ndarray:
    """Length of the turn shape without the stagger (see the module)."""
    d = np.asarray(d, dtype=float)
    r = radius_m
    if kind == PI:
        return np.pi * r + (d - 2 * r)
    if kind == OMEGA:
        return r * (np.pi + 4.0 * np.arccos(np.clip((2 * r + d) / (4 * r), -1.0, 1.0)))
    if kind == THREE_POINT:
        return np.pi * r + np.abs(2 * r - d)
    raise ValueError(f"no turn shape {kind}")


def _arc(cx, cy, r, t0, t1, n=ARC_SEGMENTS) -> np.ndarray:
    """Points (K, n+1, 2) on arcs from angle t0 to t1 (arrays (K,)) about (cx, cy)."""
    t = np.asarray(t0)[:, None] + np.linspace(0.0, 1.0, n + 1)[None, :] * (np.asarray(t1) - np.asarray(t0))[:, None]
    return np.stack([np.asarray(cx)[:, None] + r * np.cos(t), np.asarray(cy)[:, None] + r * np.sin(t)], axis=-1)


def local_points(kind: int, d: np.ndarray, s: np.ndarray, radius_m: float) -> np.ndarray:
    """Points (K, P, 2) of K turns in their own frames (start at the origin, end at (d, s)); every
    turn of a kind has the same number of points (some repeated where the stagger is 0)."""
    d, s = np.asarray(d, dtype=float), np.asarray(s, dtype=float)
    r, k = radius_m, len(d)
    lift = np.maximum(s, 0.0)
    half = np.full(k, np.pi / 2)
    if kind in (PI, THREE_POINT):  # clockwise quarter circles about (R, 0) and (d - R, 0)
        first = _arc(np.full(k, r), np.zeros(k), r, np.full(k, np.pi), half)
        second = _arc(d - r, np.zeros(k), r, half, np.zeros(k))
        body = np.concatenate([first, second], axis=1)
    elif kind == OMEGA:
        a = np.arccos(np.clip((2 * r + d) / (4 * r), -1.0, 1.0))
        out = _arc(np.full(k, -r), np.zeros(k), r, np.zeros(k), a)
        round_ = _arc(d / 2, 2 * r * np.sin(a), r, np.pi + a, -a, 4 * ARC_SEGMENTS)
        back = _arc(d + r, np.zeros(k), r, np.pi - a, np.full(k, np.pi))
        body = np.concatenate([out, round_[:, 1:], back[:, 1:]], axis=1)
    else:
        raise ValueError(f"no turn shape {kind}")
    body = body + np.stack([np.zeros(k), lift], axis=-1)[:, None, :]
    start = np.zeros((k, 1, 2))
    end = np.stack([d, s], axis=-1)[:, None, :]
    return np.concatenate([start, body, end], axis=1)


def to_world(local: np.ndarray, p: np.ndarray, u: np.ndarray, n: np.ndarray) -> np.ndarray:
    """Local turn points (K, P, 2) to metric coordinates: origin ``p`` (K, 2), ``y`` along ``u``,
    ``x`` along ``n`` (towards the next line)."""
    return p[:, None, :] + local[..., :1] * n[:, None, :] + local[..., 1:] * u[:, None, :]


def _frame(p: np.ndarray, u: np.ndarray, q: np.ndarray):
    """Spacing, stagger and the across axis towards q of turns from p (heading u) to q."""
    right = np.stack([u[:, 1], -u[:, 0]], axis=-1)
    v = q - p
    across = np.einsum("ij,ij->i", v, right)
    n = np.where((across >= 0)[:, None], right, -right)
    return np.abs(across), np.einsum("ij,ij->i", v, u), n


def turn_xy(p, u, q, radius_m: float, kind: int) -> np.ndarray:
    """The drawn turn (k, 2) from ``p`` heading ``u`` to ``q`` (entered heading ``-u``), repeated
    points dropped."""
    p, u, q = (np.asarray(a, dtype=float).reshape(1, 2) for a in (p, u, q))
    d, s, n = _frame(p, u, q)
    xy = to_world(local_points(kind, d, s, radius_m), p, u, n)[0]
    keep = np.ones(len(xy), bool)
    keep[1:] = np.linalg.norm(np.diff(xy, axis=0), axis=1) > 1e-4  # metres: a tenth of a millimetre
    return xy[keep]


@dataclass(frozen=True)
class Turns:
    """The turns chosen between the lines: ``kind[i, j, a, b]`` (a code of :data:`KINDS`) for the
    leg from entrance ``a`` of line ``i`` to entrance ``b`` of line ``j``, ``length_m`` its length
    (where ``kind > 0``)."""

    kind: np.ndarray  # (N, N, 2, 2) int8
    length_m: np.ndarray  # (N, N, 2, 2)


def plan_turns(
    ends_xy: np.ndarray,
    line_plot: np.ndarray,
    offset_m: np.ndarray,
    radius_m: float,
    width_m: float,
    headlands: dict[str, BaseGeometry],
) -> Turns:
    """The turn of every head-on leg between lines of one plot at most ``2R + 10 w`` apart: the
    bulb or Π that fits in the plot's ``headlands`` region (plot minus working areas), else a
    three-point turn that fits, else none (the network path)."""
    n = len(ends_xy)
    kind = np.zeros((n, n, 2, 2), np.int8)
    length = np.zeros((n, n, 2, 2))
    if radius_m <= 0 or n == 0:
        return Turns(kind, length)
    plot = np.asarray(line_plot)
    cap = 2 * radius_m + MAX_SPACING_LINES * width_m
    i, j = np.nonzero(
        (plot[:, None] == plot[None, :])
        & (np.abs(offset_m[:, None] - offset_m[None, :]) <= cap)
        & ~np.eye(n, dtype=bool)
    )
    direction = ends_xy[:, 1] - ends_xy[:, 0]
    direction = direction / np.maximum(np.linalg.norm(direction, axis=1), 1e-12)[:, None]
    for a in (0, 1):
        b = a  # leaving i at entrance a heads 1-a -> a; entering j at a heads a -> 1-a: head-on
        u = direction[i] if a == 1 else -direction[i]
        head_on = np.einsum("ij,ij->i", u, direction[j] if b == 0 else -direction[j]) < -0.999
        ii, jj, uu = i[head_on], j[head_on], u[head_on]
        p, q = ends_xy[ii, a], ends_xy[jj, b]
        d, s, across = _frame(p, uu, q)
        todo = np.ones(len(ii), bool)
        for k in (PI, OMEGA, THREE_POINT):
            shape_ok = d >= 2 * radius_m - SAME_M if k == PI else d < 2 * radius_m - SAME_M
            cand = np.flatnonzero(todo & shape_ok)
            if not len(cand):
                continue
            pts = to_world(local_points(k, d[cand], s[cand], radius_m), p[cand], uu[cand], across[cand])
            fits = _fits(pts, plot[ii[cand]], headlands)
            done = cand[fits]
            kind[ii[done], jj[done], a, b] = k
            length[ii[done], jj[done], a, b] = base_length_m(k, d[done], radius_m) + np.abs(s[done])
            todo[done] = False
    return Turns(kind, length)


def _fits(pts: np.ndarray, plots: np.ndarray, headlands: dict[str, BaseGeometry]) -> np.ndarray:
    """Whether each turn (K, P, 2) lies inside its plot's headland region."""
    out = np.zeros(len(pts), bool)
    lines = shapely.linestrings(pts)
    for pid in np.unique(plots):
        sel = np.flatnonzero(plots == pid)
        region = headlands[str(pid)]
        shapely.prepare(region)
        out[sel] = shapely.covers(region, lines[sel])
    return out


def headland_region(plot_polygon: BaseGeometry, pieces, tolerance_m: float) -> BaseGeometry:
    """Where a turn may run: inside the plot (holes excluded) and outside its working areas, both
    with ``tolerance_m`` of slack (the line ends lie on the working areas' edge)."""
    inner = shapely.union_all([pc.buffer(-tolerance_m) for pc in pieces]) if pieces else None
    outer = plot_polygon.buffer(tolerance_m)
    return outer if inner is None or inner.is_empty else outer.difference(inner)
