"""``farmroute generate``: a scenario set with the papers' distribution (docs/PROBLEM.md) or cut
from real field maps, written atomically."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

from farmroute.errors import InputError
from farmroute.io.fleet import HEADLAND_MODES
from farmroute.scenarios.generator import DEPOT_MODES, ScenarioSpec, parse_range

SOURCES = ("synthetic", "real")


def scenario_spec(
    plots: str, vehicles: str, widths: str, depot: str, source: str, headland: str = "skip"
) -> ScenarioSpec:
    """The set's distribution from its textual settings (``"2-6"``, ``"12,24"``), checked."""
    if depot not in DEPOT_MODES:
        raise InputError(
            f"unknown depot setting {depot!r}", param="depot", fix=f"choose one of {', '.join(DEPOT_MODES)}"
        )
    if headland not in HEADLAND_MODES:
        raise InputError(
            f"unknown headland setting {headland!r}", param="headland", fix=f"choose one of {', '.join(HEADLAND_MODES)}"
        )
    if source not in SOURCES:
        raise InputError(f"unknown source {source!r}", param="source", fix="choose synthetic or real")
    try:
        ws = tuple(float(x) for x in widths.split(","))
    except ValueError:
        raise InputError(f"cannot read {widths!r}", param="widths", fix="give metres, e.g. 12,24") from None
    if not ws or any(not (0 < w < 100) for w in ws):
        raise InputError(f"{widths} is not a list of working widths", param="widths", fix="give metres, e.g. 12,24")
    return ScenarioSpec(
        parse_range(plots, "plots", 1, 6), parse_range(vehicles, "vehicles", 1, 10), ws, depot, source, headland
    )


@dataclass
class GenerateResult:
    manifest: dict
    wall_s: float

    @property
    def lines(self) -> list[int]:
        return [s["lines"] for s in self.manifest["scenarios"]]


def generate(
    out: str | Path, count: int, seed: int, spec: ScenarioSpec, workers: int, force: bool, scheduler: str | None = None
) -> GenerateResult:
    """``count`` scenarios into ``out`` (checked first; an old folder survives a failure), made in
    ``workers`` processes here or on a Dask cluster (``scheduler``: farmroute.parallel.task_pool)."""
    from farmroute.outputs.atomic import atomic_output_dir
    from farmroute.parallel import check_scheduler
    from farmroute.scenarios.dataset import generate_set

    scheduler = check_scheduler(scheduler)
    t0 = time.perf_counter()
    with atomic_output_dir(out, force) as tmp:
        manifest = generate_set(tmp, count, seed, spec, workers=workers, scheduler=scheduler)
    return GenerateResult(manifest, time.perf_counter() - t0)
