"""What the commands print: Rich tables on stdout and a progress bar on stderr."""

from __future__ import annotations

from rich.table import Table
from rich.text import Text

from farmroute.cli.main import err, out
from farmroute.cli.options import fallback_note


def plot_table(rows: list[dict], model) -> None:
    t = Table(title=f"Working lines (w = {model.working_width_m:g} m)")
    cols = ("plot", "area ha", "headland m", "worked ha", "direction °", "lines", "length m", "dropped m", "note")
    for col in cols:
        t.add_column(col, justify="left" if col in ("plot", "note") else "right")
    tot = dict(area=0.0, worked=0.0, lines=0, length=0.0, dropped=0.0)
    for r in rows:
        t.add_row(
            Text(r["plot"]),
            f"{r['area_ha']:.2f}",
            f"{r['headland_m']:g}",
            f"{r['worked_ha']:.2f}",
            "–" if r["heading_deg"] is None else f"{r['heading_deg']:.1f}",
            str(r["lines"]),
            f"{r['length_m']:.0f}",
            f"{r['dropped_m']:.0f}",
            "skipped" if r["skipped"] else "",
        )
        tot["area"] += r["area_ha"]
        tot["worked"] += r["worked_ha"]
        tot["lines"] += r["lines"]
        tot["length"] += r["length_m"]
        tot["dropped"] += r["dropped_m"]
    t.add_section()
    t.add_row(
        "total",
        f"{tot['area']:.2f}",
        "",
        f"{tot['worked']:.2f}",
        "",
        str(tot["lines"]),
        f"{tot['length']:.0f}",
        f"{tot['dropped']:.0f}",
        "",
    )
    out.print(t)


class solver_progress:
    """A Rich progress bar on stderr (interactive terminals only) fed by the solver's callback."""

    def __init__(self, solver: str):
        self.solver = solver
        self.bar = None

    def __enter__(self):
        if not err.is_terminal:
            return None
        from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

        self.bar = Progress(
            TextColumn("{task.description}"),
            BarColumn(),
            TextColumn("{task.fields[best]}"),
            TimeElapsedColumn(),
            TextColumn("ETA"),
            TimeRemainingColumn(),
            console=err,
            transient=True,
        )
        self.bar.start()
        self.task = self.bar.add_task(f"{self.solver}", total=None, best="")
        return self.update

    def update(self, step: int, total: int, best: float) -> None:
        self.bar.update(
            self.task, completed=step, total=total or None, best="" if best != best else f"best {best:,.1f}"
        )

    def __exit__(self, *exc):
        if self.bar is not None:
            self.bar.stop()
        return False


def vehicle_table(summary: dict) -> None:
    from farmroute.plan.timeline import format_duration

    t = Table(
        title=f"Plan — objective {summary['objective']}, solver {summary['solver']}"
        + fallback_note(summary.get("fallback"))
    )
    tanks = any("service_stops" in v for v in summary["vehicles"])
    unit = next((v["unit"] for v in summary["vehicles"] if "unit" in v), "")
    extra = ("stops", "days") + ((f"material ({unit})",) if unit else ()) if tanks else ()
    for col in ("vehicle", "lines", "rounds", "work (km)", "transfer (km)", "time (h:mm)", "fuel (L)", *extra):
        t.add_column(col, justify="left" if col == "vehicle" else "right")

    def use(v) -> list[str]:
        if not tanks:
            return []
        out = [str(v.get("service_stops", 0)), str(v.get("days", 0))]
        return out + ([f"{v.get('material', 0.0):,.0f}"] if unit else [])

    for v in summary["vehicles"]:
        rounds = v.get("rounds", 0)
        t.add_row(
            v["name"],
            str(v["lines"] - rounds),
            str(rounds),
            f"{v['work_distance_m'] / 1000:.2f}",
            f"{v['transfer_distance_m'] / 1000:.2f}",
            format_duration(v["time_s"]),
            f"{v['fuel_l']:.1f}",
            *use(v),
        )
    tot = summary["totals"]
    t.add_section()
    rounds = sum(v.get("rounds", 0) for v in summary["vehicles"])
    t.add_row(
        "total",
        str(sum(v["lines"] for v in summary["vehicles"]) - rounds),
        str(rounds),
        f"{tot['work_distance_m'] / 1000:.2f}",
        f"{tot['transfer_distance_m'] / 1000:.2f}",
        format_duration(tot["makespan_s"]) + " (makespan)",
        f"{tot['fuel_l']:.1f}",
        *(
            [
                str(sum(v.get("service_stops", 0) for v in summary["vehicles"])),
                str(max(v.get("days", 0) for v in summary["vehicles"])),
            ]
            + ([f"{sum(v.get('material', 0.0) for v in summary['vehicles']):,.0f}"] if unit else [])
            if tanks
            else []
        ),
    )
    t.caption = turns_note(summary.get("turns") or {})
    out.print(t)


def area_table(plots: list[dict]) -> None:
    """Per plot: its area, the area the plan works and the area left out (and why)."""
    if not plots:
        return
    t = Table(title="Plots — area worked")
    for col in ("plot", "area (ha)", "worked (ha)", "left out (ha)", "note"):
        t.add_column(col, justify="left" if col in ("plot", "note") else "right")
    for p in plots:
        rounds = p.get("rounds", 0)
        if p.get("left_out"):
            note = f"left out: {p['left_out']}"
        elif rounds:
            note = f"{rounds} headland round(s)"
        else:
            note = "" if p.get("headland_planned", False) else "headland not planned"
        t.add_row(Text(p["id"]), f"{p['area_ha']:.2f}", f"{p['worked_ha']:.2f}", f"{p['left_out_ha']:.2f}", note)
    area, worked = sum(p["area_ha"] for p in plots), sum(p["worked_ha"] for p in plots)
    t.add_section()
    t.add_row("total", f"{area:.2f}", f"{worked:.2f}", f"{area - worked:.2f}", f"{worked / area:.0%} worked")
    out.print(t)


def turns_note(turns: dict) -> str | None:
    """How the turns between lines are driven, e.g. ``turns: 80 Π, 12 bulb, 3 three-point``."""
    names = {"pi": "Π", "omega": "bulb", "three-point": "three-point"}
    parts = [f"{turns[k]} {v}" for k, v in names.items() if turns.get(k)]
    if not parts:
        return None
    note = "turns between lines: " + ", ".join(parts)
    if turns.get("three-point"):
        note += " (three-point where the headland cannot hold a bulb)"
    return note


def replan_table(report: dict) -> None:
    from farmroute.plan.timeline import format_duration

    t = report["t_s"]
    ph2 = report["phase2"]
    table = Table(
        title=f"Replanned at {format_duration(t)} h ({t:.0f} s) — phase 2: {ph2['solver']}, "
        f"objective {ph2['objective']}" + fallback_note(ph2.get("fallback"))
    )
    for col in (
        "vehicle",
        "at T",
        "new lines",
        "transfer (km) before / after T",
        "fuel (L) before / after T",
        "back at (h:mm)",
    ):
        table.add_column(col, justify="left" if col in ("vehicle", "at T") else "right")
    for v in report["vehicles"]:
        st = v["state_at_t"]
        where = st["status"] + (f" {st['line']}" if st["line"] else "")
        if "tank_level" in st:
            where += f", {st['tank_level']:,.0f} {st['unit']}"
        if "day" in st:
            where += f", day {st['day']} at {format_duration(st['day_time_s'])}"
        p1, p2, tot = v["phase1"], v["phase2"], v["total"]
        table.add_row(
            v["name"] + (" (withdrawn)" if v["removed"] else ""),
            where,
            str(p2["new_lines"]),
            f"{p1['transfer_distance_m'] / 1000:.2f} / {p2['transfer_distance_m'] / 1000:.2f}",
            f"{p1['fuel_l']:.1f} / {p2['fuel_l']:.1f}",
            format_duration(tot["completion_s"]),
        )
    out.print(table)
    t2 = Table(title="Figures (phase 1 = up to T, phase 2 = from T, total = both)")
    for col in ("", "transfer (km)", "work (km)", "time (h:mm)", "fuel (L)"):
        t2.add_column(col, justify="left" if not col else "right")
    rows = [
        ("phase 1", report["phase1"], "time_s"),
        ("phase 2", report["phase2"], "makespan_s"),
        ("total", report["total"], "makespan_s"),
    ]
    if "planned" in report:
        rows.append(("as planned", report["planned"], "makespan_s"))
    for name, d, tk in rows:
        t2.add_row(
            name,
            f"{d['transfer_distance_m'] / 1000:.2f}",
            f"{d['work_distance_m'] / 1000:.2f}",
            format_duration(d[tk]),
            f"{d['fuel_l']:.1f}",
        )
    out.print(t2)


def compare_table(rows, objective: str) -> None:
    ok = [r for r in rows if r.evaluation is not None]
    cols = {
        "distance (m)": [r.evaluation.distance_m for r in ok],
        "time (s)": [r.evaluation.makespan_s for r in ok],
        "fuel (L)": [r.evaluation.total_fuel_l for r in ok],
        "runtime (s)": [r.runtime_s for r in ok],
    }
    best = {c: min(v) for c, v in cols.items() if v}
    t = Table(title=f"Solvers compared — objective {objective} (best in bold)")
    t.add_column("solver")
    for c in cols:
        t.add_column(c, justify="right")
    fmt = {"distance (m)": "{:,.0f}", "time (s)": "{:,.0f}", "fuel (L)": "{:.2f}", "runtime (s)": "{:.2f}"}
    for i, r in enumerate(ok):
        cells = []
        for c, vals in cols.items():
            text = fmt[c].format(vals[i])
            cells.append(Text(text, style="bold") if abs(vals[i] - best[c]) <= 1e-9 * max(1.0, abs(best[c])) else text)
        fb = r.result.fallback
        label = Text(f"{r.solver} → {fb.to} (fallback)", style="yellow") if fb is not None else r.solver
        t.add_row(label, *cells)
    for r in rows:
        if r.evaluation is None:
            t.add_row(r.solver, Text(f"failed: {r.error}", style="red"), "", "", "")
    out.print(t)


def road_table(roads, dropped: dict) -> None:
    """Per road class: the pieces, their length and how many carry a maxspeed; then the ways left out."""
    from pyproj import Geod

    from farmroute.io.osm import TRACTOR_CLASSES

    geod = Geod(ellps="WGS84")
    t = Table(title="Roads a tractor may use")
    for col in ("class", "pieces", "length (km)", "with maxspeed"):
        t.add_column(col, justify="left" if col == "class" else "right")
    for cls in TRACTOR_CLASSES:
        mine = [r for r in roads if r.highway == cls]
        if mine:
            km = sum(geod.geometry_length(r.line) for r in mine) / 1000
            t.add_row(cls, str(len(mine)), f"{km:,.2f}", str(sum(r.maxspeed_kmh is not None for r in mine)))
    out.print(t)
    if dropped:
        parts = ", ".join(f"{n} {why}" for why, n in sorted(dropped.items(), key=lambda kv: -kv[1]))
        err.print(Text(f"left out: {parts}", style="dim"))
