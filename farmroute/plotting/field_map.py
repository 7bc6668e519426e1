"""``lines.png``: plots, working areas, working lines, entrances, network and depot."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import shapely  # noqa: E402
from matplotlib.collections import LineCollection  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402

from farmroute.geometry.field import FieldModel  # noqa: E402
from farmroute.geometry.network import EDGE_CORRIDOR, EDGE_VISIBILITY  # noqa: E402
from farmroute.plotting.colours import GATE_STYLE, ROAD_STYLE, gate_handle  # noqa: E402
from farmroute.plotting.common import map_frame, save_tight  # noqa: E402
from farmroute.plotting.titles import file_label  # noqa: E402


def _rings(geom):
    for poly in shapely.get_parts(geom):
        yield np.asarray(poly.exterior.coords), [np.asarray(r.coords) for r in poly.interiors]


def draw_field(model: FieldModel, ax=None, network: bool = True, labels: bool = True):
    """Draw the field model in UTM metres on ``ax`` (a new figure if None); returns legend handles."""
    if ax is None:
        _, ax = plt.subplots(figsize=(10, 10))
    for p in model.plots:
        for ext, holes in _rings(p.polygon):
            ax.fill(ext[:, 0], ext[:, 1], color="#e8dcc0" if p.skipped is None else "#dddddd", zorder=1)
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
            ax.annotate(
                p.id,
                (c.x, c.y),
                fontsize=8,
                ha="center",
                va="center",
                color="#222222",
                zorder=9,
                bbox=dict(boxstyle="round,pad=0.15", fc="white", ec="none", alpha=0.7),
            )
    for r in model.roads:
        xy = np.asarray(r.line.coords)
        colour, lw = ROAD_STYLE.get(r.highway or "", ROAD_STYLE[""])
        ax.plot(xy[:, 0], xy[:, 1], color=colour, lw=lw, zorder=4, solid_capstyle="round")
    net = model.network
    if network:
        # the straight free-travel legs are left out: with many entrances they hide the field
        segs = [
            net.edge_geometry(int(e))
            for e in range(len(net.edge_u))
            if net.edge_kind[e] not in (EDGE_CORRIDOR, EDGE_VISIBILITY)
        ]
        ax.add_collection(LineCollection(segs, colors="#7f7f7f", linewidths=0.5, alpha=0.8, zorder=5))
    rounds = [r for p in model.active_plots if p.rounds is not None for r in (*p.rounds.rings, *p.rounds.cores)]
    if rounds:
        ax.add_collection(LineCollection(rounds, colors="#2f6b1f", linewidths=0.7, linestyles=(0, (4, 2)), zorder=6))
    ends = [p.lines.ends_xy for p in model.active_plots if p.has_lines and p.lines is not None]
    if ends:
        ends = np.concatenate(ends)
        ax.add_collection(LineCollection(ends, colors="#2f6b1f", linewidths=0.8, zorder=6))
        ax.scatter(ends[:, 0, 0], ends[:, 0, 1], s=5, color="#1f4fb4", zorder=7)
        ax.scatter(ends[:, 1, 0], ends[:, 1, 1], s=5, color="#c0392b", zorder=7)
    pts = model.points_xy
    if model.depot_index is not None:
        d = pts[model.depot_index]
        ax.scatter([d[0]], [d[1]], marker="*", s=260, color="black", zorder=10)
    others = [q for q in range(len(pts)) if q != model.depot_index]
    if others:
        ax.scatter(pts[others, 0], pts[others, 1], marker="^", s=60, color="black", zorder=10)
    gxy = model.gates.xy
    if len(gxy):
        ax.scatter(gxy[:, 0], gxy[:, 1], **GATE_STYLE)

    handles = [
        Patch(fc="#e8dcc0", ec="#8a7a55", label="headland"),
        Patch(fc="#b9dca0", label="working area"),
        Line2D([], [], color="#2f6b1f", lw=1.2, label="working line"),
        Line2D([], [], color="#2f6b1f", lw=0.9, ls=(0, (4, 2)), label="headland round (small plot: core line)"),
        Line2D([], [], marker="o", ls="", color="#1f4fb4", markersize=4, label="line start (entrance 0)"),
        Line2D([], [], marker="o", ls="", color="#c0392b", markersize=4, label="line end (entrance 1)"),
    ]
    if any(p.skipped for p in model.plots):
        handles.append(Patch(fc="#dddddd", ec="#8a7a55", label="plot skipped (too small)"))
    for cls in dict.fromkeys(r.highway or "" for r in model.roads):
        colour, lw = ROAD_STYLE.get(cls, ROAD_STYLE[""])
        handles.append(Line2D([], [], color=colour, lw=lw, label=f"road: {cls}" if cls else "farm road"))
    if network:
        what = "headland rings and connectors" if net.mode == "roads" else "along the working-area edges"
        handles.append(Line2D([], [], color="#7f7f7f", lw=0.8, label=f"drivable: {what}"))
    if model.depot_index is not None:
        handles.append(Line2D([], [], marker="*", ls="", color="black", markersize=13, label="depot"))
    if others:
        handles.append(Line2D([], [], marker="^", ls="", color="black", markersize=7, label="vehicle start/end"))
    if len(gxy):
        handles.append(gate_handle())
    return handles


def save_field_map(model: FieldModel, path: Path, title: str = "") -> None:
    xmin, ymin, xmax, ymax = shapely.union_all([p.polygon for p in model.plots]).bounds
    aspect = min(max((ymax - ymin) / max(xmax - xmin, 1.0), 0.4), 1.6)
    fig, ax = plt.subplots(figsize=(12, 12 * aspect + 1.0), dpi=110)
    handles = draw_field(model, ax)
    map_frame(ax)
    n = sum(p.lines.count for p in model.active_plots if p.has_lines and p.lines is not None)
    n += sum(len(p.rounds.cores) for p in model.active_plots if p.rounds is not None)  # core lines
    n_rounds = sum(len(p.rounds.rings) for p in model.active_plots if p.rounds is not None)
    src = Path(model.source)
    travel = "roads" if model.network.mode == "roads" else "free travel (straight, around the working areas)"
    ax.set_title(
        title
        or f"{file_label(src)}: {n} working lines, {n_rounds} headland rounds, "
        f"w = {model.working_width_m:g} m; travel: {travel}",
        fontsize=10,
    )
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)
    save_tight(fig, path)
    plt.close(fig)
