"""The replan ``map.png``: phase 1 (driven before T) in grey, every vehicle's position at T as a
star, phase 2 in each vehicle's colour; added plots outlined, withdrawn vehicles named."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import shapely
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from farmroute.plan.timeline import format_duration
from farmroute.plotting.colours import GATE_STYLE, gate_handle
from farmroute.plotting.common import map_frame, save_tight
from farmroute.plotting.plan_map import (  # sets the Agg backend
    draw_background,
    draw_roads,
    draw_routes,
    draw_stops,
    map_figure,
    vehicle_colour,
)

GREY = "#767676"
ADDED = "#222222"


def _draw_added(ax, plots, added_ids) -> list:
    """Outline the added plots (dashed, dark); returns them."""
    added = [p for p in plots if p.id in set(added_ids)]
    for p in added:
        for poly in shapely.get_parts(p.polygon):
            ext = np.asarray(poly.exterior.coords)
            ax.plot(ext[:, 0], ext[:, 1], color=ADDED, lw=2.2, ls=(0, (6, 3)), zorder=3)
    return added


def _vehicle_label(s, v: dict, graph) -> str:
    """A vehicle's legend entry: its state at T and its figures after T and over both phases."""
    tot, ph2 = v["total"], v["phase2"]
    where = s.status if s.line is None else f"{s.status} {graph.line_ids[s.line]}"
    st = v.get("state_at_t", {})
    if "tank_level" in st:
        where += f", {st['tank_level']:,.0f} {st['unit']}"
    if "day" in st:
        where += f", day {st['day']}"
    if ph2.get("service_stops"):
        where += f"; after T {ph2['service_stops']} service stop(s)"
    return (
        f"{s.name}{' (withdrawn)' if s.removed else ''}: at T {where}; after T {ph2['new_lines']} new "
        f"lines, transfer {ph2['transfer_distance_m'] / 1000:.1f} km; total transfer "
        f"{tot['transfer_distance_m'] / 1000:.1f} km, {tot['fuel_l']:.1f} L, back at "
        f"{format_duration(tot['completion_s'])} h"
    )


def _draw_positions(ax, p1, p2, report: dict) -> list:
    """Each vehicle's position at T (a named star in its colour); returns their legend handles."""
    handles = []
    for s, v in zip(p2.states, report["vehicles"]):
        c = vehicle_colour(s.vehicle)
        ax.scatter([s.xy[0]], [s.xy[1]], marker="*", s=420, color=c, edgecolors="black", linewidths=0.9, zorder=12)
        ax.annotate(
            s.name,
            (s.xy[0], s.xy[1]),
            xytext=(7, 7),
            textcoords="offset points",
            fontsize=9,
            fontweight="bold",
            color=c,
            zorder=13,
            bbox={"boxstyle": "round,pad=0.15", "fc": "white", "ec": "none", "alpha": 0.75},
        )
        handles.append(Line2D([], [], color=c, lw=2.5, label=_vehicle_label(s, v, p1.graph)))
    return handles


def _key_handles(t: float, added: list) -> list:
    """The legend's key: phase 1, the positions at T, the depot, transfers and the added plots."""
    handles = [
        Line2D([], [], color=GREY, lw=1.6, label=f"driven before T = {format_duration(t)} h (phase 1)"),
        Line2D(
            [],
            [],
            marker="*",
            color="white",
            markeredgecolor="black",
            markerfacecolor=GREY,
            ls="",
            markersize=15,
            label="position at T",
        ),
        Line2D([], [], marker="s", color="black", ls="", markersize=7, label="depot / start / end"),
        Line2D([], [], color="grey", lw=0.9, ls=(0, (3, 2)), label="transfer (solid: work)"),
    ]
    if added:
        handles.append(Patch(facecolor="none", edgecolor=ADDED, lw=2, ls=(0, (6, 3)), label="added plot (from T)"))
    return handles


def _map_title(result, report: dict, t: float) -> str:
    """The title: the moment T, the changes, phase 2's solver and the two-phase totals."""
    tot = report["total"]
    changes = []
    if report["changes"]["removed_vehicles"]:
        changes.append("withdrawn " + ", ".join(report["changes"]["removed_vehicles"]))
    if report["changes"]["added_plots"]:
        changes.append(
            f"added plots {', '.join(report['changes']['added_plots'])} ({report['changes']['added_lines']} lines)"
        )
    frac = report.get("t_fraction_of_planned_makespan")
    return (
        f"{result.plan_dir.name}: replanned at {format_duration(t)} h"
        f"{f' ({100 * frac:.0f}% of the plan)' if frac is not None else ''}"
        f"{'; ' + '; '.join(changes) if changes else ''}\n"
        f"phase 2: {report['phase2']['solver']}, objective {report['phase2']['objective']} — both phases: "
        f"transfer {tot['transfer_distance_m'] / 1000:.2f} km, makespan {tot['makespan_s'] / 3600:.2f} h, "
        f"fuel {tot['fuel_l']:.1f} L"
    )


def save_replan_map(path: Path, result, report: dict) -> None:
    """Draw the replan's map (phase 1 in grey, positions at T, phase 2 in colour) into ``path``."""
    import matplotlib.pyplot as plt

    p1, p2 = result.phase1, result.phase2
    t = p2.t_s
    before = p1.timeline.until(t)
    after = result.timeline
    plots = p2.model.active_plots
    xy = np.vstack(
        [s.xy for tl in (before, after) for segs in tl.segments for s in segs] + [before.start_xy, before.end_xy]
    )
    fig, ax = map_figure(xy, plots)
    draw_background(ax, plots)
    road_handles = draw_roads(ax, p2.model.roads, xy)
    gxy = p2.model.gates.xy
    if len(gxy):
        ax.scatter(gxy[:, 0], gxy[:, 1], **GATE_STYLE)
        road_handles.append(gate_handle())
    added = _draw_added(ax, plots, p2.added_plots)
    m = len(p1.graph.vehicles)
    draw_routes(ax, before, colours=[GREY] * m, alpha=0.9, arrows=False, label=False)
    draw_routes(ax, after, label=False)
    pts = np.unique(np.round(np.vstack([before.start_xy, before.end_xy]), 2), axis=0)
    ax.scatter(pts[:, 0], pts[:, 1], marker="s", s=70, color="black", zorder=10)
    handles = _draw_positions(ax, p1, p2, report)
    handles += draw_stops(ax, after)  # phase 2's service stops, numbered from T
    handles += _key_handles(t, added) + road_handles
    map_frame(ax)
    ax.set_title(_map_title(result, report, t), fontsize=10)
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(0.0, -0.01), ncol=1, fontsize=8, frameon=False)
    save_tight(fig, path)
    plt.close(fig)
