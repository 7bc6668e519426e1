"""``farmroute benchmark``: run a scenario set (the fixed test set or a generated one), summarise
it (static or dynamic protocol) and write benchmark.md/.json/.csv/.png atomically."""

from __future__ import annotations

import contextlib
import shlex
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from farmroute.errors import InputError

WHO = ["planned_by", "fallback", "checkpoint", "checkpoint_sha256"]  # who planned each row, and why


@dataclass(frozen=True)
class BenchmarkSpec:
    """What to run: ``set_`` is "test" (the fixed test set of ``size``) or a folder made by
    ``farmroute generate``; ``dynamic`` a mode of farmroute.benchmark_dynamic or None."""

    set_: str
    size: str
    solvers: tuple[str, ...]
    objectives: tuple[str, ...]
    dynamic: str | None = None
    fractions: tuple[float, ...] = ()
    seed: int = 0
    workers: int = 2
    scheduler: str | None = None  # None: this machine's process pool; else see farmroute.parallel.task_pool

    def inputs(self) -> tuple:
        """Files the output folder must never replace (the set being read)."""
        return () if self.set_ == "test" else (Path(self.set_) / "dataset.npz",)

    def command(self, out_dir: Path) -> str:
        """The command that reproduces the run, every setting spelled out (defaults included)."""
        cmd = [
            "farmroute",
            "benchmark",
            "--set",
            str(self.set_),
            "--size",
            self.size,
            "--solvers",
            ",".join(self.solvers),
            "--objectives",
            ",".join(self.objectives),
            "--seed",
            str(self.seed),
            "--workers",
            str(self.workers),
            "--out",
            str(out_dir),
        ]
        if self.scheduler:
            cmd[-2:-2] = ["--scheduler", self.scheduler]
        if self.dynamic:
            cmd[2:2] = ["--dynamic", self.dynamic, "--at", ",".join(f"{100 * f:g}%" for f in self.fractions)]
        return shlex.join(cmd)


def make_spec(
    set_: str,
    size: str,
    solvers: list[str] | None,
    objectives: list[str],
    dynamic: str | None = None,
    at: str | None = None,
    seed: int = 0,
    workers: int = 2,
    scheduler: str | None = None,
) -> BenchmarkSpec:
    """The run's settings checked: known solvers (able to replan with ``dynamic``), objectives,
    size, dynamic mode; ``at`` (``"50%,25%"``) only with ``dynamic``; the scheduler's address.
    ``solvers`` None: the defaults of the protocol."""
    from farmroute import benchmark as bm
    from farmroute import benchmark_dynamic as bd
    from farmroute.parallel import check_scheduler
    from farmroute.plan.objective import OBJECTIVES
    from farmroute.solvers import available, supports_fixed_first
    from farmroute.solvers.base import FIXED_FIRST, able

    if dynamic is not None and dynamic not in bd.MODES:
        raise InputError(
            f"unknown dynamic scenario {dynamic!r}", param="dynamic", fix=f"choose {' or '.join(bd.MODES)}"
        )
    if at is not None and dynamic is None:
        raise InputError(
            "{opt:fractions} is for the dynamic benchmark",
            param="fractions",
            fix="add {opt:dynamic} field-increase|vehicle-decrease",
        )
    names = list(solvers) if solvers is not None else list(bd.DEFAULT_SOLVERS if dynamic else bm.DEFAULT_SOLVERS)
    unknown = [n for n in names if n not in available()]
    if unknown or not names:
        raise InputError(
            f"unknown solver(s) {', '.join(unknown) or '(none)'}",
            param="solvers",
            fix=f"choose from {', '.join(sorted(available()))}",
        )
    unable = [n for n in names if dynamic and not supports_fixed_first(n)]
    if unable:
        raise InputError(
            f"solver(s) {', '.join(unable)} cannot replan (keep a vehicle's first task fixed)",
            param="solvers",
            fix=f"choose from {', '.join(able(FIXED_FIRST))}",
        )
    if not objectives or any(o not in OBJECTIVES for o in objectives):
        raise InputError(f"{','.join(objectives)!r}", param="objectives", fix=f"choose from {', '.join(OBJECTIVES)}")
    if size not in bm.SIZES:
        raise InputError(f"unknown size {size!r}", param="size", fix=f"choose {', '.join(bm.SIZES)}")
    fractions = () if not dynamic else (bd.DEFAULT_AT[dynamic] if at is None else parse_fractions(at))
    return BenchmarkSpec(
        set_,
        size,
        tuple(names),
        tuple(objectives),
        dynamic,
        tuple(fractions),
        seed,
        workers,
        check_scheduler(scheduler),
    )


def parse_fractions(text: str) -> tuple[float, ...]:
    """``"50%,25%"`` → (0.5, 0.25): shares of the planned makespan, each once."""
    fracs = []
    for part in (p.strip() for p in text.split(",") if p.strip()):
        try:
            value = float(part.rstrip("%")) / 100.0
        except ValueError:
            value = float("nan")
        if not part.endswith("%") or not 0.0 < value < 1.0:
            raise InputError(
                f"{part!r} is not a share of the makespan between 0% and 100%",
                param="fractions",
                fix="give percentages, e.g. 50% or 50%,25%",
            )
        fracs.append(value)
    if not fracs:
        raise InputError("no moment given", param="fractions", fix="give percentages, e.g. 50% or 50%,25%")
    return tuple(dict.fromkeys(fracs))


@dataclass
class BenchmarkReport:
    md: str
    doc: dict
    rows: list[dict]
    fields: list[str]
    chart: dict | None
    wall_s: float


def run(
    spec: BenchmarkSpec,
    out_dir: Path,
    progress: Callable[[int, int], None] | None = None,
    status: Callable[[str], contextlib.AbstractContextManager] | None = None,
) -> BenchmarkReport:
    """Every solver on every scenario for every objective; the report to write into ``out_dir``
    (named in the reproducing command). ``status(text)`` wraps the test set's generation."""
    from farmroute import benchmark as bm
    from farmroute import benchmark_dynamic as bd

    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="farmroute-bench-") as tmp:
        if spec.set_ == "test":
            with status(f"generating the {spec.size} test set…") if status else contextlib.nullcontext():
                root = bm.make_test_set(Path(tmp) / "test", spec.size, spec.workers, spec.scheduler)
            dirs = sorted(p for p in root.iterdir() if p.is_dir())
            set_name = f"test/{spec.size}"
        else:
            d = Path(spec.set_)
            if not (d / "dataset.npz").exists():
                raise InputError(
                    "not a scenario set (no dataset.npz)",
                    path=d,
                    fix="give 'test' or a folder made by 'farmroute generate'",
                )
            dirs, set_name = [d], str(d)
        names, objs = list(spec.solvers), list(spec.objectives)
        if spec.dynamic:
            rows = bd.run_dynamic(
                bd.scenario_dirs(dirs),
                names,
                objs,
                spec.dynamic,
                spec.fractions,
                seed=spec.seed,
                workers=spec.workers,
                progress=progress,
                scheduler=spec.scheduler,
            )
        else:
            rows = bm.run_benchmark(
                dirs, names, objs, seed=spec.seed, workers=spec.workers, progress=progress, scheduler=spec.scheduler
            )
    wall = time.perf_counter() - t0
    meta = bm.metadata(
        set_name, len({r["scenario"] for r in rows}), spec.seed, wall, names, objs, command=spec.command(out_dir)
    )
    return _report(spec, rows, meta, wall)


def _report(spec: BenchmarkSpec, rows: list[dict], meta: dict, wall: float) -> BenchmarkReport:
    from farmroute import benchmark as bm
    from farmroute import benchmark_dynamic as bd

    names, objs = list(spec.solvers), list(spec.objectives)
    if spec.dynamic:
        meta.update(mode=spec.dynamic, at=list(spec.fractions))
        summary = bd.summarise_dynamic(rows, names, objs, spec.fractions)
        doc = {"schema": "farmroute.benchmark.dynamic/1", "meta": meta, "summary": summary, "runs": rows}
        fields = [
            "scenario",
            "plots",
            "vehicles",
            "lines_phase1",
            "added_lines",
            "objective",
            "solver",
            "at",
            "distance_m",
            "time_s",
            "fuel_l",
            "runtime_s",
            *WHO,
            "error",
        ]
        for r in rows:
            for k in ("lines_phase1", "added_lines", *WHO):
                r.setdefault(k, "")
        return BenchmarkReport(
            bd.markdown_dynamic(summary, meta),
            doc,
            rows,
            fields,
            next((s for s in summary.values() if s["table"]), None),
            wall,
        )
    summary = bm.summarise(rows, names, objs)
    doc = {"schema": "farmroute.benchmark/1", "meta": meta, "summary": summary, "runs": rows}
    fields = [
        "scenario",
        "plots",
        "vehicles",
        "lines",
        "objective",
        "solver",
        "distance_m",
        "time_s",
        "fuel_l",
        "runtime_s",
        *WHO,
    ]
    return BenchmarkReport(bm.markdown(summary, meta), doc, rows, fields, summary, wall)


def write(report: BenchmarkReport, out_dir: Path, force: bool, objectives, inputs: tuple = ()) -> None:
    """benchmark.md/.json/.csv/.png through the atomic writer: a new folder replaces ``out_dir``
    only once complete; on any failure the old folder is left as it was and no temporary folder
    remains."""
    import csv
    import json

    from farmroute import benchmark as bm
    from farmroute.outputs.atomic import atomic_output_dir

    with atomic_output_dir(out_dir, force, inputs) as tmp_out:
        (tmp_out / "benchmark.md").write_text(report.md, encoding="utf-8")
        (tmp_out / "benchmark.json").write_text(json.dumps(report.doc, indent=1) + "\n")
        with open(tmp_out / "benchmark.csv", "w", newline="", encoding="utf-8") as f:
            w = csv.DictWriter(f, fieldnames=report.fields, extrasaction="ignore")
            w.writeheader()
            w.writerows(report.rows)
        if report.chart is not None:
            bm.bar_chart(tmp_out / "benchmark.png", report.chart, list(objectives))
