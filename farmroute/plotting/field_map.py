"""``lines.png``: plots, working areas, working lines, entrances, network and depot."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import shapely  # noqa: E402
from matplotlib.collections import LineCollection  # noqa: E402

from farmroute.geometry.field import FieldModel  # noqa: E402
from farmroute.geometry.network import EDGE_CORRIDOR  # noqa: E402


def _rings(geom):
    for poly in shapely.get_parts(geom):
        yield np.asarray(poly.exterior.coords), [np.asarray(r.coords) for r in poly.interiors]


def draw_field(model: FieldModel, ax=None, network: bool = True, labels: bool = True):
    """Draw the field model in UTM metres on ``ax`` (a new figure if None)."""
    if ax is None:
        _, ax = plt.subplots(figsize=(10, 10))
    for p in model.plots:
        for ext, holes in _rings(p.polygon):
            ax.fill(ext[:, 0], ext[:, 1], color="#e8dcc0" if p.skipped is None else "#eeeeee", zorder=1)
            ax.plot(ext[:, 0], ext[:, 1], color="#8a7a55", lw=0.8, zorder=2)
            for h in holes:
                ax.fill(h[:, 0], h[:, 1], color="white", zorder=2)
                ax.plot(h[:, 0], h[:, 1], color="#8a7a55", lw=0.8, zorder=2)
        for piece in p.pieces:
            for ext, holes in _rings(piece):
                ax.fill(ext[:, 0], ext[:, 1], color="#b9dca0", zorder=3)
                for h in holes:
                    ax.fill(h[:, 0], h[:, 1], color="#e8dcc0", zorder=3)
        if labels:
            c = p.polygon.representative_point()
            ax.annotate(p.id, (c.x, c.y), fontsize=8, ha="center", color="#333333", zorder=9)
    for r in model.roads:
        xy = np.asarray(r.coords)
        ax.plot(xy[:, 0], xy[:, 1], color="#666666", lw=2.0, zorder=4)
    net = model.network
    if network:
        segs = [net.edge_geometry(int(e)) for e in model.paths.drawn_edges()
                if net.edge_kind[e] != EDGE_CORRIDOR]
        ax.add_collection(LineCollection(segs, colors="#7f7f7f", linewidths=0.5, alpha=0.7, zorder=5,
                                         label="drivable network"))
    ends = [p.lines.ends_xy for p in model.active_plots]
    if ends:
        ends = np.concatenate(ends)
        ax.add_collection(LineCollection(ends, colors="#2f6b1f", linewidths=0.8, zorder=6))
        ax.scatter(ends[:, 0, 0], ends[:, 0, 1], s=4, color="#1f4fb4", zorder=7, label="entrance 0")
        ax.scatter(ends[:, 1, 0], ends[:, 1, 1], s=4, color="#c0392b", zorder=7, label="entrance 1")
    pts = model.points_xy
    if model.depot_index is not None:
        d = pts[model.depot_index]
        ax.scatter([d[0]], [d[1]], marker="*", s=220, color="black", zorder=10, label="depot")
    others = [q for q in range(len(pts)) if q != model.depot_index]
    if others:
        ax.scatter(pts[others, 0], pts[others, 1], marker="^", s=60, color="black", zorder=10,
                   label="start/end")
    ax.set_aspect("equal")
    ax.autoscale_view()
    ax.set_xlabel(f"easting (m, {model.frame.epsg})")
    ax.set_ylabel("northing (m)")
    ax.ticklabel_format(useOffset=False, style="plain")
    ax.legend(loc="best", fontsize=8, framealpha=0.85)
    return ax


def save_field_map(model: FieldModel, path: Path, title: str = "") -> None:
    xmin, ymin, xmax, ymax = shapely.union_all([p.polygon for p in model.plots]).bounds
    aspect = min(max((ymax - ymin) / max(xmax - xmin, 1.0), 0.4), 1.6)
    fig, ax = plt.subplots(figsize=(12, 12 * aspect + 1.0), dpi=110)
    draw_field(model, ax)
    n = sum(p.lines.count for p in model.active_plots)
    ax.set_title(title or f"{Path(model.source).name}: {n} working lines, w = {model.working_width_m:g} m")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
