"""``map.png``: the field and each vehicle's route in its own colour, working direction arrows,
the order of the lines, the depot, plots left out, and a legend with per-vehicle totals;
``timeline.png``: each vehicle's work, transfers and waits on the clock."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import shapely  # noqa: E402
from matplotlib import patheffects  # noqa: E402
from matplotlib.collections import LineCollection  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402

from farmroute.plan.evaluate import Evaluation  # noqa: E402
from farmroute.plan.objective import Objective
from farmroute.plan.timeline import Timeline, format_duration  # noqa: E402
from farmroute.plotting.colours import GATE_STYLE, ROAD_STYLE, gate_handle, vehicle_rgb  # noqa: E402
from farmroute.plotting.common import map_frame, save_tight  # noqa: E402


def vehicle_colour(k: int):
    """matplotlib colour of vehicle ``k`` (the shared tab10 palette)."""
    return vehicle_rgb(k)


LEFT_OUT = "#b0413e"


def draw_roads(ax, roads, xy: np.ndarray) -> list:
    """The roads (``Road``s in metres) near the routes ``xy``, by class, under the routes; their
    legend entries."""
    if not roads or len(xy) == 0:
        return []
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    pad = 0.05 * max(hi[0] - lo[0], hi[1] - lo[1], 100.0)
    view = shapely.box(lo[0] - pad, lo[1] - pad, hi[0] + pad, hi[1] + pad)
    shown: dict = {}
    for r in roads:
        part = r.line.intersection(view)
        if part.is_empty:
            continue
        cls = r.highway or ""
        colour, lw = ROAD_STYLE.get(cls, ROAD_STYLE[""])
        for g in shapely.get_parts(part):
            if g.geom_type == "LineString":
                c = np.asarray(g.coords)
                ax.plot(c[:, 0], c[:, 1], color=colour, lw=lw, alpha=0.55, zorder=1.5, solid_capstyle="round")
                shown[cls] = (colour, lw)
    return [
        Line2D([], [], color=c, lw=w, alpha=0.55, label=f"road: {cls}" if cls else "farm road")
        for cls, (c, w) in shown.items()
    ]


def draw_background(ax, plots) -> None:
    """Plots (outline) and working areas (light fill), metres; plots left out hatched."""
    for p in plots:
        if p.skipped:
            for poly in shapely.get_parts(p.polygon):
                ext = np.asarray(poly.exterior.coords)
                ax.fill(ext[:, 0], ext[:, 1], facecolor="#f4e9e6", edgecolor=LEFT_OUT, hatch="////", lw=0.7, zorder=2)
            c = p.polygon.representative_point()
            ax.annotate(f"{p.id} (left out)", (c.x, c.y), fontsize=7, color=LEFT_OUT, ha="center", zorder=3)
            continue
        for poly in shapely.get_parts(p.polygon):
            ext = np.asarray(poly.exterior.coords)
            ax.fill(ext[:, 0], ext[:, 1], color="#efe6cf", zorder=1)
            ax.plot(ext[:, 0], ext[:, 1], color="#a8976b", lw=0.7, zorder=2)
            for r in poly.interiors:
                h = np.asarray(r.coords)
                ax.fill(h[:, 0], h[:, 1], color="white", zorder=2)
                ax.plot(h[:, 0], h[:, 1], color="#a8976b", lw=0.7, zorder=2)
        for piece in p.pieces:
            for poly in shapely.get_parts(piece):
                ext = np.asarray(poly.exterior.coords)
                ax.fill(ext[:, 0], ext[:, 1], color="#dcebd0", zorder=2)
                for r in poly.interiors:
                    h = np.asarray(r.coords)
                    ax.fill(h[:, 0], h[:, 1], color="#efe6cf", zorder=2)
        c = p.polygon.representative_point()
        ax.annotate(p.id, (c.x, c.y), fontsize=7, color="#555555", ha="center", zorder=3)


def path_middle(xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The point halfway along a path and the unit direction of travel there."""
    seg = np.diff(xy, axis=0)
    length = np.linalg.norm(seg, axis=1)
    cum = np.concatenate([[0.0], np.cumsum(length)])
    k = int(np.clip(np.searchsorted(cum, cum[-1] / 2, side="right") - 1, 0, len(seg) - 1))
    r = 0.0 if length[k] == 0 else (cum[-1] / 2 - cum[k]) / length[k]
    return xy[k] + r * seg[k], seg[k] / max(length[k], 1e-12)


def draw_routes(
    ax,
    timeline: Timeline,
    ev: Evaluation | None = None,
    colours=None,
    alpha: float = 1.0,
    arrows: bool = True,
    label: bool = True,
    kinds: tuple[str, ...] | None = None,
) -> list:
    """Each vehicle's segments: work solid with an arrow in the working direction, transfers dashed."""
    handles = []
    for k, segs in enumerate(timeline.segments):
        c = colours[k] if colours is not None else vehicle_colour(k)
        firsts = [s for s in segs if s.kind == "work" and s.offset_m <= 0]  # pieces of a task: once
        n_lines = len(firsts)
        n_rounds = sum(1 for s in firsts if kinds is not None and kinds[s.line] == "headland")
        what = f"{n_lines - n_rounds} lines" + (f" + {n_rounds} rounds" if n_rounds else "")
        work = [s for s in segs if s.kind == "work"]
        # one collection per vehicle and kind: a large farm's thousands of segments draw at once
        ax.add_collection(
            LineCollection([s.xy for s in work], colors=c, lw=1.1, alpha=alpha, zorder=5, capstyle="butt")
        )
        ax.add_collection(
            LineCollection(
                [s.xy for s in segs if s.kind != "work"],
                colors=c,
                lw=0.9,
                linestyles=[(0, (3, 2))],
                alpha=alpha,
                zorder=4,
            )
        )
        if arrows:
            _arrows(ax, [s for s in work if s.length_m > 0], c, alpha, many=len(timeline.line_ids) > ARROWS_ONE_BY_ONE)
        if not label:
            continue
        name = timeline.vehicle_names[k]
        if ev is not None and n_lines:
            text = (
                f"{name}: {what}, work {ev.work_m[k] / 1000:.1f} km, transfer "
                f"{ev.transfer_m[k] / 1000:.1f} km, {format_duration(ev.time_s[k])} h, {ev.fuel_l[k]:.1f} L"
            )
            if ev.use is not None:  # tanks and shifts
                text += f", {ev.use.stops[k]} stops, {ev.use.days[k]} day{'s' if ev.use.days[k] != 1 else ''}"
        else:
            text = f"{name}: " + ("unused" if not n_lines else what)
        handles.append(Line2D([], [], color=c, lw=2, label=text))
    ax.autoscale_view()  # collections extend the data limits but not the view
    return handles


ARROWS_ONE_BY_ONE = 600  # up to this many tasks each arrow is its own annotation; more: one quiver


def _arrows(ax, work: list, c, alpha: float, many: bool) -> None:
    """An arrow at the middle of each working segment, in its working direction."""
    if not work:
        return
    mids, dirs = zip(*(path_middle(s.xy) for s in work))
    size = np.minimum(0.18 * np.array([s.length_m for s in work]), 25.0)
    mid, d = np.array(mids), np.array(dirs) * size[:, None]
    if many:  # one artist for thousands of arrows
        ax.quiver(
            *(mid - d / 2).T,
            *d.T,
            color=c,
            alpha=alpha,
            zorder=6,
            angles="xy",
            scale_units="xy",
            scale=1,
            width=0.0015,
            headwidth=4,
            headlength=5,
            headaxislength=4.5,
        )
        return
    for m, v in zip(mid, d):
        ax.annotate(
            "",
            xy=m + v / 2,
            xytext=m - v / 2,
            zorder=6,
            arrowprops=dict(arrowstyle="-|>", color=c, lw=0.8, alpha=alpha, mutation_scale=7),
        )


def left_out_handles(plots) -> list:
    """The legend entry naming the plots left out (and why), if any."""
    out = [p for p in plots if p.skipped]
    if not out:
        return []
    why = sorted({p.skipped for p in out})
    text = f"left out: {', '.join(p.id for p in out)} ({'; '.join(why)})"
    return [Patch(facecolor="#f4e9e6", edgecolor=LEFT_OUT, hatch="////", label=text)]


MAX_NUMBERS = 150  # sequence numbers on one map; more lines: every k-th


def draw_order(ax, timeline: Timeline, colours=None) -> list:
    """Each vehicle's order: its lines' sequence numbers at their starts (every k-th on large plans,
    the first and last always), a circle at its first line's start and a square at its last line's
    end. Returns the legend entries."""
    works = [[s for s in segs if s.kind == "work" and s.offset_m <= 0] for segs in timeline.segments]
    total = sum(len(w) for w in works)
    if not total:
        return []
    step = max(1, int(np.ceil(total / MAX_NUMBERS)))
    halo = [patheffects.withStroke(linewidth=2.0, foreground="white")]
    for k, w in enumerate(works):
        if not w:
            continue
        c = colours[k] if colours is not None else vehicle_colour(k)
        for n, s in enumerate(w, start=1):
            if n == 1 or n == len(w) or n % step == 0:
                ax.annotate(str(n), s.xy[0], fontsize=6, color=c, ha="center", va="center", zorder=8, path_effects=halo)
        ax.scatter(*w[0].xy[0], marker="o", s=70, facecolor="white", edgecolor=c, lw=1.6, zorder=7)
        ax.scatter(*w[-1].xy[-1], marker="s", s=60, facecolor="white", edgecolor=c, lw=1.6, zorder=7)
    every = "each line" if step == 1 else f"every {step}th line, first and last"
    return [
        Line2D([], [], ls="", marker="$1$", color="grey", markersize=7, label=f"order of the lines ({every})"),
        Line2D([], [], ls="", marker="o", mfc="white", mec="grey", markersize=7, label="first line's start"),
        Line2D([], [], ls="", marker="s", mfc="white", mec="grey", markersize=6, label="last line's end"),
    ]


def draw_points(ax, timeline: Timeline) -> list:
    pts = np.vstack([timeline.start_xy, timeline.end_xy])
    uniq = np.unique(np.round(pts, 2), axis=0)
    ax.scatter(uniq[:, 0], uniq[:, 1], marker="*", s=240, color="black", zorder=10)
    return [Line2D([], [], marker="*", color="black", ls="", markersize=12, label="depot / start / end")]


def draw_stops(ax, timeline: Timeline, colours=None) -> list:
    """Service points as triangles (drawn over the depot's star when they are the yard), each
    with the numbers of the stops every vehicle makes there, in the vehicle's colour."""
    at: dict[tuple, dict[int, list[int]]] = {}
    for k, segs in enumerate(timeline.segments):
        n = 0
        for s in segs:
            if s.leg == "serve":
                n += 1
                at.setdefault(tuple(np.round(s.xy[0], 1)), {}).setdefault(k, []).append(n)
    if not at:
        return []
    names = timeline.vehicle_names
    for (x, y), by in at.items():
        ax.scatter(x, y, marker="^", s=110, facecolor="white", edgecolor="black", lw=1.3, zorder=12)
        for row, (k, nums) in enumerate(sorted(by.items())):
            c = (colours or vehicle_colour)(k)
            text = f"{names[k]} stops {', '.join(map(str, nums))}"
            ax.annotate(
                text, (x, y), xytext=(9, -4 - 10 * row), textcoords="offset points", color=c, fontsize=7, zorder=12
            )
    return [
        Line2D(
            [], [], ls="", marker="^", mfc="white", mec="black", markersize=9, label="service point (stops numbered)"
        )
    ]


def map_figure(xy: np.ndarray, plots):
    """A figure 12 in wide whose height follows the extent of the points ``xy`` and the plots."""
    if plots:
        b = shapely.union_all([p.polygon for p in plots]).bounds
        xy = np.vstack([xy, [[b[0], b[1]], [b[2], b[3]]]])
    w, h = np.ptp(xy[:, 0]), np.ptp(xy[:, 1])
    aspect = min(max(h / max(w, 1.0), 0.45), 1.6)
    return plt.subplots(figsize=(12, 12 * aspect), dpi=110)


def save_plan_map(
    path: Path, plots, timeline: Timeline, ev: Evaluation, title: str, kinds=None, roads=(), gates_xy=None
) -> None:
    """``map.png``; ``kinds``: the task graph's task kinds (the legend counts lines and rounds);
    ``roads`` the field model's roads, drawn by class, ``gates_xy`` its field gates."""
    xy = np.vstack([s.xy for segs in timeline.segments for s in segs] + [timeline.start_xy])
    fig, ax = map_figure(xy, plots)
    if plots:
        draw_background(ax, plots)
    road_handles = draw_roads(ax, roads, xy)
    if gates_xy is not None and len(gates_xy):
        ax.scatter(gates_xy[:, 0], gates_xy[:, 1], **GATE_STYLE)
        road_handles.append(gate_handle())
    handles = draw_routes(ax, timeline, ev, kinds=kinds)
    handles += draw_points(ax, timeline)
    handles += draw_stops(ax, timeline)
    handles += [
        Line2D([], [], color="grey", lw=1.6, label="working line (arrow: direction)"),
        Line2D([], [], color="grey", lw=0.9, ls=(0, (3, 2)), label="transfer (turns as driven)"),
    ]
    handles += draw_order(ax, timeline)
    handles += left_out_handles(plots) + road_handles
    map_frame(ax)
    ax.set_title(title, fontsize=10)
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(0.0, -0.01), ncol=2, fontsize=8, frameon=False)
    save_tight(fig, path)
    plt.close(fig)


def save_compare_map(path: Path, plots, runs: list, objective: str, roads=()) -> None:
    """One map per solver, side by side; ``runs`` = [(solver, timeline, evaluation)]; ``roads``
    drawn by class under the routes."""
    n = len(runs)
    cols = min(n, 3)
    rows = (n + cols - 1) // cols
    aspect = 0.75
    if plots:
        b = shapely.union_all([p.polygon for p in plots]).bounds
        aspect = min(max((b[3] - b[1]) / max(b[2] - b[0], 1.0), 0.3), 1.5)
    fig, axes = plt.subplots(rows, cols, figsize=(6 * cols, (6 * aspect + 0.5) * rows), dpi=100, squeeze=False)
    for ax in axes.ravel()[n:]:
        ax.set_visible(False)
    for ax, (name, tl, ev) in zip(axes.ravel(), runs):
        if plots:
            draw_background(ax, plots)
        draw_roads(ax, roads, np.vstack([s.xy for segs in tl.segments for s in segs] + [tl.start_xy]))
        draw_routes(ax, tl, ev, arrows=False, label=False)
        draw_points(ax, tl)
        map_frame(ax)
        ax.set_title(
            f"{name}: {ev.distance_m / 1000:.2f} km transfer, {format_duration(ev.makespan_s)} h, "
            f"{ev.total_fuel_l:.1f} L",
            fontsize=9,
        )
    fig.suptitle(f"objective: {objective}", fontsize=11)
    save_tight(fig, path)
    plt.close(fig)


def save_convergence(path: Path, curve: list[float], solver: str, objective: str) -> None:
    unit = Objective.of(objective).description
    fig, ax = plt.subplots(figsize=(7, 4), dpi=100)
    ax.plot(np.arange(len(curve)), curve, color="#1f77b4")
    ax.set_xlabel("generation" if solver in ("oga", "ga") else "iteration")
    ax.set_ylabel(f"best {unit}")
    ax.set_title(f"{solver}: best objective so far")
    ax.grid(alpha=0.3)
    save_tight(fig, path)
    plt.close(fig)


TRANSFER_GREY = "#b8b8b8"


SERVICE_COLOUR = "#333333"


def save_timeline_chart(path: Path, timeline: Timeline, title: str, colours=None, mark_s: float | None = None) -> None:
    """``timeline.png``: one bar per vehicle on the clock (h:mm), work in the vehicle's colour,
    transfers grey, waits (time standing between two segments) hatched; ``mark_s``: a moment
    marked across the bars (a replan's T)."""
    m = len(timeline.vehicle_names)
    fig, ax = plt.subplots(figsize=(12, 1.2 + 0.55 * m), dpi=110)
    any_serve = any_night = False
    for k, segs in enumerate(timeline.segments):
        c = colours[k] if colours is not None else vehicle_colour(k)
        y = m - 1 - k
        work = [(s.start_s, s.end_s - s.start_s) for s in segs if s.kind == "work"]
        moves = [(s.start_s, s.end_s - s.start_s) for s in segs if s.kind != "work" and s.leg != "serve"]
        serve = [(s.start_s, s.end_s - s.start_s) for s in segs if s.leg == "serve"]
        gaps = [(a, b) for a, b in zip(segs[:-1], segs[1:]) if b.start_s - a.end_s > 0.5]
        waits = [(a.end_s, b.start_s - a.end_s) for a, b in gaps if a.leg != "home"]
        nights = [(a.end_s, b.start_s - a.end_s) for a, b in gaps if a.leg == "home"]  # a day break: off work
        ax.broken_barh(moves, (y - 0.3, 0.6), facecolors=TRANSFER_GREY, lw=0)
        ax.broken_barh(work, (y - 0.3, 0.6), facecolors=c, lw=0)
        ax.broken_barh(serve, (y - 0.3, 0.6), facecolors=SERVICE_COLOUR, lw=0)
        ax.broken_barh(waits, (y - 0.3, 0.6), facecolors="white", edgecolor="#555555", hatch="////", lw=0.5)
        ax.broken_barh(nights, (y - 0.08, 0.16), facecolors="#dddddd", lw=0)
        any_serve, any_night = any_serve or bool(serve), any_night or bool(nights)
    if mark_s is not None:
        ax.axvline(mark_s, color="black", lw=1.0, ls=(0, (4, 3)), zorder=5)
        ax.annotate("T", (mark_s, m - 0.35), ha="center", va="bottom", fontsize=8)
    end = max(timeline.makespan_s, 1.0)
    ax.set_xlim(0, end * 1.01)
    ax.set_ylim(-0.7, m - 0.3)
    ax.set_yticks(range(m), list(reversed(timeline.vehicle_names)))
    ticks = _clock_ticks(end)
    ax.set_xticks(ticks, [format_duration(t) for t in ticks])
    ax.set_xlabel(
        "working time (h:mm; the days of each vehicle's shift end to end)"
        if any_night
        else "time since the start (h:mm)"
    )
    ax.grid(axis="x", alpha=0.3)
    ax.set_title(title, fontsize=10)
    handles = [
        Patch(facecolor="grey", label="work (vehicle's colour)"),
        Patch(facecolor=TRANSFER_GREY, label="transfer"),
        Patch(facecolor="white", edgecolor="#555555", hatch="////", label="wait"),
    ]
    if any_serve:
        handles.append(Patch(facecolor=SERVICE_COLOUR, label="service stop (refill / unload)"))
    if any_night:
        handles.append(Patch(facecolor="#dddddd", label="after the day's end (break)"))
    ax.legend(
        handles=handles,
        loc="upper left",
        bbox_to_anchor=(0.0, -0.25 if m < 3 else -0.12),
        ncol=len(handles),
        fontsize=8,
        frameon=False,
    )
    save_tight(fig, path)
    plt.close(fig)


def _clock_ticks(end_s: float) -> np.ndarray:
    """Round clock times (15 min, 30 min, 1 h, 2 h … apart) for an axis up to ``end_s``."""
    for step in (300, 900, 1800, 3600, 7200, 14400, 28800, 86400):
        if end_s / step <= 10:
            break
    return np.arange(0.0, end_s + 1.0, step)
