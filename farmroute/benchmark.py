"""``farmroute benchmark``: every solver optimises every objective on a scenario set; the papers'
Table (means over the set), breakdowns by plot and vehicle count, win rates against OGA and the
gap of each solver to the best plan found on each scenario.

Solvers run in a process pool, or on a Dask cluster (``scheduler``). ``random``, ``greedy``,
``ga`` and ``oga`` (100 × 100, the papers' comparison) give the same plans whatever the pool;
``ls`` (1 s per run) and ``ortools`` (30 s) are time-limited, so their plans depend a little on
how busy the machine is.
"""

from __future__ import annotations

import platform
import subprocess
import time
from pathlib import Path

import numpy as np

from farmroute import __version__
from farmroute.parallel import task_pool
from farmroute.plan.evaluate import evaluate
from farmroute.plan.objective import Objective
from farmroute.plan.result import SolveResult
from farmroute.scenarios.dataset import Dataset, generate_set
from farmroute.scenarios.generator import ScenarioSpec
from farmroute.solvers.budgets import BENCHMARK_TIME_S, benchmark_budget

SIZES = {"quick": 1, "medium": 4, "standard": 10, "paper": 300}  # scenarios per (plots, vehicles) combination
TEST_SEED = 20_250_302  # the test set's seed (the JPDS-NN paper's arXiv month)
SUFFIX = {"distance": "s", "time": "t", "fuel": "c"}


def make_test_set(out: Path, size: str, workers: int, scheduler: str | None = None) -> Path:
    """The test set: ``SIZES[size]`` scenarios for each of the 25 plots × vehicles combinations."""
    per = SIZES[size]
    out.mkdir(parents=True, exist_ok=True)
    parts = []
    for p in range(2, 7):
        for v in range(2, 7):
            d = out / f"p{p}v{v}"
            generate_set(
                d,
                per,
                TEST_SEED + 10 * p + v,
                ScenarioSpec(plots=(p, p), vehicles=(v, v)),
                workers,
                scheduler=scheduler,
            )
            parts.append(d)
    return out


DEFAULT_SOLVERS = ("random", "ga", "oga", "ls")  # the README's default


def run_record(result: SolveResult) -> dict:
    """What a benchmark row records of who planned: the solver asked for, the one that planned,
    the fallback's reason (None without one), the checkpoint file and its SHA-256 (network runs)."""
    fb = result.fallback
    ckpt = result.stats.checkpoint or {}
    return {
        "planned_by": result.planned_by,
        "fallback": (fb.reason if fb is not None else None) or None,
        "checkpoint": ckpt.get("file"),
        "checkpoint_sha256": ckpt.get("sha256"),
    }


def run_solver(graph, objective: str, solver: str, seed: int, fixed_first: dict | None = None) -> SolveResult:
    """One benchmark run through :func:`farmroute.solvers.solve` (validated, fallbacks recorded)."""
    from farmroute.solvers import solve

    stop, params = benchmark_budget(solver)
    return solve(graph, objective, stop=stop, seed=seed, solver=solver, fixed_first=fixed_first, params=params)


class collect_warnings:
    """In a pool worker: every warning of farmroute's logger during one run goes into a list
    (the row keeps them) instead of the terminal, where hundreds of workers' lines would be
    noise; the parent reports fallbacks once, from the rows."""

    def __enter__(self) -> list[str]:
        import logging

        self.messages: list[str] = []
        self.log = logging.getLogger("farmroute")
        self.saved = (list(self.log.handlers), self.log.level, self.log.propagate)
        handler = logging.Handler(logging.WARNING)
        handler.emit = lambda record: self.messages.append(record.getMessage())
        self.log.handlers[:] = [handler]
        self.log.setLevel(logging.WARNING)
        self.log.propagate = False
        return self.messages

    def __exit__(self, *exc):
        self.log.handlers[:], level, self.log.propagate = self.saved
        self.log.setLevel(level)
        return False


def _run(task, sets: list[Dataset]):
    part, index, objective, solver, seed = task
    g = sets[part].graph(index)
    with collect_warnings() as warnings:
        t0 = time.perf_counter()
        result = run_solver(g, objective, solver, seed)
        dt = time.perf_counter() - t0
    ev = evaluate(g, result.plan)
    return {
        "part": part,
        "index": index,
        "objective": objective,
        "solver": solver,
        **run_record(result),
        "lines": g.n_lines,
        "vehicles": g.n_vehicles,
        "plots": len(set(g.line_plot)),
        "distance_m": ev.distance_m,
        "time_s": ev.makespan_s,
        "fuel_l": ev.total_fuel_l,
        "runtime_s": dt,
        "warnings": list(dict.fromkeys(warnings)),
    }


def run_benchmark(
    set_dirs: list[Path],
    solvers: list[str],
    objectives: list[str],
    seed: int = 0,
    workers: int = 2,
    progress=None,
    scheduler: str | None = None,
) -> list[dict]:
    """Every (scenario, objective, solver) of the sets, in a pool (``scheduler``: see
    :func:`farmroute.parallel.task_pool`; the sets travel to the workers once)."""
    sets = [Dataset(d / "dataset.npz") for d in set_dirs]
    tasks = [(k, i, o, s, seed) for k, d in enumerate(sets) for i in range(len(d)) for o in objectives for s in solvers]
    rows = []
    with task_pool(workers, scheduler, shared=sets) as pool:
        for r in pool.map(_run, tasks, chunksize=1):
            rows.append(r)
            if progress:
                progress(len(rows), len(tasks))
    for r in rows:
        r["scenario"] = f"{set_dirs[r['part']].name}/{r['index']:04d}"
    return rows


KEY = {"distance": "distance_m", "time": "time_s", "fuel": "fuel_l"}


def summarise(rows: list[dict], solvers: list[str], objectives: list[str]) -> dict:
    """Means, breakdowns, win rates against OGA and gaps to the best, per solver-objective."""
    out = {"table": [], "by_plots": {}, "by_vehicles": {}}
    by = {}
    for r in rows:
        by.setdefault((r["scenario"], r["objective"]), {})[r["solver"]] = r
    for o in objectives:
        cells = [c for (sc, oo), c in by.items() if oo == o]
        for s in solvers:
            mine = [c[s] for c in cells]
            own = np.array([m[KEY[o]] for m in mine])
            best = np.array([min(c[x][KEY[o]] for x in solvers) for c in cells])
            fell_back = [m for m in mine if m.get("fallback")]
            row = {
                "solver": s,
                "objective": o,
                "label": f"{s}-{SUFFIX[o]}",
                "fallbacks": len(fell_back),
                "runs": len(mine),
                "fallback_to": sorted({t for m in fell_back for t in (m.get("fallback_to") or [m["planned_by"]])}),
                "checkpoints": sorted(
                    {f"{m['checkpoint']} {m['checkpoint_sha256'][:12]}" for m in mine if m.get("checkpoint")}
                ),
                "distance_m": float(np.mean([m["distance_m"] for m in mine])),
                "time_s": float(np.mean([m["time_s"] for m in mine])),
                "fuel_l": float(np.mean([m["fuel_l"] for m in mine])),
                "runtime_s": float(np.mean([m["runtime_s"] for m in mine])),
                "gap_to_best_pct": float(np.mean(100 * (own / np.maximum(best, 1e-12) - 1))),
                "win_rate_vs_oga": (
                    float(np.mean([c[s][KEY[o]] < c["oga"][KEY[o]] - 1e-9 for c in cells]))
                    if "oga" in solvers and s != "oga"
                    else None
                ),
            }
            out["table"].append(row)
            for group, field in (("by_plots", "plots"), ("by_vehicles", "vehicles")):
                for key in sorted({m[field] for m in mine}):
                    vals = [m[KEY[o]] for m in mine if m[field] == key]
                    out[group].setdefault(row["label"], {})[str(key)] = float(np.mean(vals))
    return out


def header_lines(meta: dict) -> list[str]:
    """Who made the file: command, commit, machine, budgets (every results file names them)."""
    lines = [
        f"farmroute {meta['farmroute']}, commit {meta['git_commit']}, {meta['machine']}; wall time "
        f"{meta['wall_s']:.0f} s",
        "",
    ]
    if meta.get("command"):
        lines += [f"Made by: `{meta['command']}`", ""]
    if meta.get("budgets"):
        lines += ["Budgets per run: " + ", ".join(f"{s} {b}" for s, b in meta["budgets"].items()), ""]
    return lines


def markdown(summary: dict, meta: dict) -> str:
    lines = [f"# Benchmark: {meta['set']} ({meta['scenarios']} scenarios), {meta['date']}", "", *header_lines(meta)]
    return "\n".join(lines + table_lines(summary)) + "\n"


def fallback_count(rows: list[dict]) -> dict[str, int]:
    """Runs that fell back, per solver asked for."""
    out: dict[str, int] = {}
    for r in rows:
        if r.get("fallback"):
            out[r["solver"]] = out.get(r["solver"], 0) + 1
    return out


def table_lines(summary: dict) -> list[str]:
    """The papers' table (best in bold, gap to best, wins vs OGA) and the breakdowns, as markdown."""
    table = summary["table"]
    cols = [
        ("distance_m", "distance (m)", "{:,.0f}"),
        ("time_s", "time (s)", "{:,.0f}"),
        ("fuel_l", "fuel (L)", "{:.2f}"),
        ("runtime_s", "runtime (s)", "{:.2f}"),
    ]
    best = {c: min(r[c] for r in table) for c, _, _ in cols}
    lines = [
        "| approach | " + " | ".join(h for _, h, _ in cols) + " | gap to best (%) | wins vs OGA |",
        "|---" * (len(cols) + 3) + "|",
    ]
    for r in table:
        cells = []
        for c, _, f in cols:
            text = f.format(r[c])
            cells.append(f"**{text}**" if abs(r[c] - best[c]) <= 1e-9 * max(1.0, abs(best[c])) else text)
        win = "" if r["win_rate_vs_oga"] is None else f"{100 * r['win_rate_vs_oga']:.0f}%"
        mark = " †" if r.get("fallbacks") else ""
        lines.append(f"| {r['label']}{mark} | " + " | ".join(cells) + f" | {r['gap_to_best_pct']:.2f} | {win} |")
    lines += fallback_lines(table)
    for group, title in (("by_plots", "plots"), ("by_vehicles", "vehicles")):
        keys = sorted({k for v in summary[group].values() for k in v}, key=int)
        lines += [
            "",
            f"## Mean own objective by number of {title}",
            "",
            "| approach | " + " | ".join(keys) + " |",
            "|---" * (len(keys) + 1) + "|",
        ]
        for label, vals in summary[group].items():
            lines.append(f"| {label} | " + " | ".join(f"{vals.get(k, float('nan')):,.1f}" for k in keys) + " |")
    return lines


def fallback_lines(table: list[dict]) -> list[str]:
    """Footnotes under a table: the rows that fell back (†) and the checkpoints that planned."""
    out = []
    for r in table:
        if r.get("fallbacks"):
            out.append(
                f"† {r['label']}: the solver fell back to {', '.join(r['fallback_to'])} on {r['fallbacks']} "
                f"of {r['runs']} runs (benchmark.json's runs give each reason)"
            )
    ckpts = sorted({c for r in table for c in r.get("checkpoints", [])})
    if ckpts:
        out.append("Checkpoints (file, SHA-256 prefix): " + "; ".join(ckpts))
    return [""] + out if out else []


def metadata(
    set_name: str, n_scenarios: int, seed: int, wall_s: float, solvers, objectives, command: str | None = None
) -> dict:
    try:
        commit = (
            subprocess.run(
                ["git", "rev-parse", "--short", "HEAD"],
                capture_output=True,
                text=True,
                cwd=Path(__file__).parent,
                timeout=5,
            ).stdout.strip()
            or "unknown"
        )
    except Exception:
        commit = "unknown"
    import os

    return {
        "set": set_name,
        "scenarios": n_scenarios,
        "seed": seed,
        "test_seed": TEST_SEED,
        "solvers": solvers,
        "objectives": objectives,
        "budgets": {s: _budget_text(s) for s in solvers},
        "ls_seconds": BENCHMARK_TIME_S["ls"],
        "oga": "100 x 100",
        "farmroute": __version__,
        "git_commit": commit,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "machine": f"{platform.machine()}, {os.cpu_count()} CPUs, {platform.system()}",
        "date": time.strftime("%Y-%m-%d"),
        "wall_s": wall_s,
        "command": command,
    }


def _budget_text(solver: str) -> str:
    stop, params = benchmark_budget(solver)
    if params:
        return f"{params['population']} x {params['generations']} generations"
    return f"{stop.seconds:g} s"


def bar_chart(path: Path, summary: dict, objectives: list[str]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(objectives), figsize=(5 * len(objectives), 4), dpi=100, squeeze=False)
    for ax, o in zip(axes[0], objectives):
        rows = [r for r in summary["table"] if r["objective"] == o]
        ax.bar([r["solver"] for r in rows], [r[KEY[o]] for r in rows], color="#4c78a8")
        ax.set_title(
            Objective.of(o).description + f", optimised for {o}",
            fontsize=9,
        )
        ax.tick_params(axis="x", rotation=30)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
