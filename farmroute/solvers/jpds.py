"""``jpds``: the bundled JPDS-NN network (greedy + multi-start decoding), and ``auto``.

``jpds`` loads ``jpds-<objective>.pt`` (else the objective-conditioned ``jpds.pt``; with tanks or
shifts ``jpds-tanks-<objective>.pt`` or ``jpds-tanks.pt``, fine-tuned on them, where there) from the
checkpoints installed with farmroute (the repository's ``models/``, shipped in the package as
``farmroute/models``) or from the folder named by ``FARMROUTE_MODELS``, decodes greedily and
then, while the time limit allows, with 8 forced starts, (for time) 7 split thresholds and 8
symmetric copies of the instance, and returns the evaluator's best. A checkpoint that is missing,
damaged or of another format falls back to OGA, an instance larger than the model supports
(more than ``MAX_LINES`` lines or ``MAX_VEHICLES`` vehicles) to ls, the strongest solver at that
scale, through :func:`farmroute.solvers.base.fall_back` (a warning, ``fallback`` in the plan,
refused with ``allow_fallback=False``).

``auto`` (the default of ``farmroute plan``) is jpds + two local-search chains sharing the time,
one from the network's plan and one from ls's greedy start; without a usable network it falls
back to ``ls`` alone (recorded the same way).
"""

from __future__ import annotations

import hashlib
import logging
import os
from functools import lru_cache
from pathlib import Path

from farmroute.plan.evaluate import evaluate
from farmroute.plan.plan import Plan
from farmroute.plan.precedence import Precedence
from farmroute.plan.result import SolveResult, SolveStats
from farmroute.problem.task_graph import TaskGraph
from farmroute.solvers.base import fall_back, ordered, register, summarise_error
from farmroute.solvers.greedy import GRANULAR_MIN_LINES
from farmroute.solvers.stop import deadline_of

log = logging.getLogger("farmroute")

MAX_LINES = 1000  # the environment keeps O(N²) tables; beyond this jpds falls back to ls (JpdsTooLarge)
MAX_VEHICLES = 32
MULTI_STARTS = 8


class JpdsUnavailable(RuntimeError):
    """No usable network for this objective or instance (the reason is the message)."""

    fallback = "oga"  # the papers' fallback when there is no network to run


class JpdsTooLarge(JpdsUnavailable):
    """More lines or vehicles than the network takes: a large farm, planned by the strongest
    solver that takes it (ls), not by oga (issue 19: oga is far behind ls at scale)."""

    fallback = "ls"


_PACKAGE = Path(__file__).resolve().parents[1]  # the farmroute package folder
MODELS_ENV = "FARMROUTE_MODELS"


def models_dir() -> Path:
    """Where the checkpoints are: ``$FARMROUTE_MODELS`` if set; else ``farmroute/models`` inside
    the installed package (``pip install .``, a wheel); else the source tree's top-level
    ``models/`` (an editable install, or running from a checkout)."""
    env = os.environ.get(MODELS_ENV)
    if env:
        return Path(env)
    installed = _PACKAGE / "models"
    return installed if installed.is_dir() else _PACKAGE.parent / "models"


def checkpoint_path(objective: str, resources: bool = False) -> Path:
    """With tanks or shifts ``jpds-tanks-<objective>.pt``, else ``jpds-tanks.pt`` (networks
    fine-tuned with them), if there; else ``jpds-<objective>.pt``, else the objective-conditioned
    ``jpds.pt``."""
    if resources:
        for name in (f"jpds-tanks-{objective}.pt", "jpds-tanks.pt"):
            if (models_dir() / name).is_file():
                return models_dir() / name
    own = models_dir() / f"jpds-{objective}.pt"
    shared = models_dir() / "jpds.pt"
    return own if own.is_file() or not shared.is_file() else shared


@lru_cache(maxsize=8)
def _load(path: str, mtime_ns: int, size: int):
    from farmroute.nn.checkpoint import load_model

    model, card = load_model(path)
    return model, card, hashlib.sha256(Path(path).read_bytes()).hexdigest()


def load_for(objective: str, resources: bool = False):
    """(model, card) for ``objective`` (``resources``: a graph with tanks or shifts), or
    JpdsUnavailable with the reason."""
    model, card, _ = _load_checked(objective, resources)
    return model, card


def _load_checked(objective: str, resources: bool = False):
    """(model, card, record) for ``objective``; the record names the file that was loaded and its
    SHA-256 (``{"file", "sha256", "name"}``, for run records)."""
    try:
        import torch  # noqa: F401
    except ImportError:  # pragma: no cover - torch is a dependency
        raise JpdsUnavailable("torch is not installed") from None
    from farmroute.nn.checkpoint import CheckpointError

    path = checkpoint_path(objective, resources)
    if not path.is_file():
        folder = models_dir()
        where = (
            f"the folder {folder} named by {MODELS_ENV}"
            if os.environ.get(MODELS_ENV)
            else f"the installed models folder {folder}"
        )
        fix = (
            f"point {MODELS_ENV} at a folder holding jpds.pt, or unset it"
            if os.environ.get(MODELS_ENV)
            else "reinstall farmroute (its package carries the checkpoints), or set "
            f"{MODELS_ENV} to a folder holding jpds.pt"
        )
        raise JpdsUnavailable(
            f"no JPDS-NN checkpoint for objective {objective}: neither jpds-{objective}.pt "
            f"nor jpds.pt in {where}; {fix}"
        )
    try:
        st = path.stat()
        model, card, sha = _load(str(path), st.st_mtime_ns, st.st_size)
    except CheckpointError as exc:
        raise JpdsUnavailable(str(exc)) from None
    except Exception as exc:  # noqa: BLE001 - a damaged file can fail anywhere in torch
        raise JpdsUnavailable(f"{path}: cannot load the checkpoint ({summarise_error(exc)})") from None
    trained_for = card.get("objective")
    if not model.cfg.objective_conditioned and trained_for not in (None, objective, "all"):
        raise JpdsUnavailable(f"{path} was trained for objective {trained_for}, not {objective}")
    return model, card, {"file": path.name, "sha256": sha, "name": card.get("name", path.name)}


def check_supported(graph: TaskGraph) -> None:
    if graph.n_lines > MAX_LINES:
        raise JpdsTooLarge(f"{graph.n_lines} lines is more than the network supports ({MAX_LINES})")
    if graph.n_vehicles > MAX_VEHICLES:
        raise JpdsTooLarge(f"{graph.n_vehicles} vehicles is more than the network supports ({MAX_VEHICLES})")


def _decode(
    graph: TaskGraph,
    objective: str,
    model,
    deadline: float | None = None,
    starts: int = MULTI_STARTS,
    fixed_first: dict | None = None,
) -> tuple[Plan, dict]:
    """The staged decoding on one thread (:func:`farmroute.nn.pipeline.decode`)."""
    from farmroute.nn import pipeline

    with pipeline.single_thread():
        return pipeline.decode(graph, objective, model, deadline, starts=starts, fixed_first=fixed_first)


def _fallback(
    asked: str, graph, objective, stop, seed, exc: JpdsUnavailable, progress=None, fixed_first=None
) -> SolveResult:
    """oga without a usable network; ls on a farm too large for it (``exc.fallback``)."""
    record = fall_back(asked, exc.fallback, str(exc))
    if exc.fallback == "ls":
        from farmroute.solvers.ls import solve_ls

        res = solve_ls(graph, objective, stop, seed, progress, fixed_first=fixed_first)
        return res.replace(fallback=record)
    from farmroute.solvers.oga import run_oga

    return run_oga(graph, objective, stop, seed, progress=progress, fixed_first=fixed_first).replace(fallback=record)


def _prepare(graph: TaskGraph, objective: str) -> None:
    """Import torch and load the checkpoint before the clock starts (failures are handled,
    and reported, by the solver itself); not for a farm the network does not take."""
    try:
        check_supported(graph)
        load_for(objective)
        load_for(objective, resources=True)
    except JpdsUnavailable:
        pass


def network_for(graph: TaskGraph, objective: str):
    """(model, card, checkpoint record) if the network can take this instance and objective,
    else JpdsUnavailable."""
    check_supported(graph)
    return _load_checked(objective, graph.has_resources)


def _solve_network(
    name: str, graph: TaskGraph, objective: str, stop, seed: int, progress, fixed_first, starts: int
) -> SolveResult:
    try:
        model, card, ckpt = network_for(graph, objective)
    except JpdsUnavailable as exc:
        return _fallback(name, graph, objective, stop, seed, exc, progress, fixed_first)
    plan, stats = _decode(graph, objective, model, deadline_of(stop), starts=starts, fixed_first=fixed_first)
    return SolveResult(plan, stats=SolveStats(checkpoint=ckpt, details={"jpds": {**stats, "model": ckpt["name"]}}))


@register(
    "jpds",
    "JPDS-NN network (greedy, multi-start, augmentation); falls back to oga without a checkpoint, "
    "to ls beyond 1,000 lines",
    _prepare,
    capabilities=("fixed_first", "progress", "precedence", "resources", "speeds"),
)
def solve_jpds(
    graph: TaskGraph, objective: str, stop, seed: int, progress=None, fixed_first=None, precedence=None
) -> SolveResult:
    graph, precedence = _with_resources(graph, objective, precedence)
    res = _solve_network("jpds", graph, objective, stop, seed, progress, fixed_first, MULTI_STARTS)
    return ordered(res, precedence, objective, fixed_first)


def _with_resources(graph: TaskGraph, objective: str, precedence):
    """Tanks and shifts: the network decodes the sequences (:func:`farmroute.nn.pipeline.decode`:
    in the tank environment if its checkpoint was fine-tuned with tanks, else as it was trained)
    and its candidates compete with their stops placed; a fallback plans on the base graph (its
    stops placed by the solver's caller). The precedence is the base graph's."""
    if not graph.has_resources:
        return graph, precedence
    try:
        network_for(graph, objective)
    except JpdsUnavailable:
        graph = graph.base
    return graph, (Precedence.of(graph.base) if precedence is not None else None)


@register(
    "jpds-greedy",
    "JPDS-NN greedy decoding only: the fastest plan (no multi-start); falls back as jpds",
    _prepare,
    capabilities=("fixed_first", "progress", "precedence", "resources", "speeds"),
)
def solve_jpds_greedy(
    graph: TaskGraph, objective: str, stop, seed: int, progress=None, fixed_first=None, precedence=None
) -> SolveResult:
    graph, precedence = _with_resources(graph, objective, precedence)
    return ordered(
        _solve_network("jpds-greedy", graph, objective, stop, seed, progress, fixed_first, 1),
        precedence,
        objective,
        fixed_first,
    )


# From this many lines auto plans with ls alone: ls's start from the plots' tour
# (farmroute.solvers.plot_tour) is far ahead of the network's decoding (888 lines, distance:
# 23,296 m before any search, the network's 27,699 m) and the network's chain would only take
# half of ls's time (888 lines, 4.9 s: makespan 16,017 s with it, 15,809 s without).
AUTO_LS_FROM_LINES = GRANULAR_MIN_LINES
LARGE_FARM_CHOICE = (
    f"ls (from {AUTO_LS_FROM_LINES} lines ls, started from the plots' tour, plans better than the network)"
)


def _prepare_auto(graph: TaskGraph, objective: str) -> None:
    if graph.n_lines < AUTO_LS_FROM_LINES:
        _prepare(graph, objective)


@register(
    "auto",
    f"jpds + local search from both jpds's plan and the greedy start; ls from {AUTO_LS_FROM_LINES} lines",
    _prepare_auto,
    capabilities=("fixed_first", "progress", "precedence", "resources", "speeds"),
)
def solve_auto(
    graph: TaskGraph, objective: str, stop, seed: int, progress=None, fixed_first=None, precedence=None
) -> SolveResult:
    if graph.has_resources:  # tanks and shifts: auto's sequences, then ls's moves scored with the stops
        from farmroute.solvers.ls import with_resources

        def sequences(base, first):
            prec = Precedence.of(base) if precedence is not None else None
            return _auto(base, objective, first, seed, progress, fixed_first, prec, decode_on=graph)

        return with_resources(graph, objective, stop, seed, fixed_first, sequences)
    return _auto(graph, objective, stop, seed, progress, fixed_first, precedence)


def _auto(
    graph: TaskGraph, objective: str, stop, seed: int, progress, fixed_first, precedence, decode_on=None
) -> SolveResult:
    """The network's plan and ls's greedy start each seed an ILS chain; the chains share the
    time (the one that has used less goes next) and the best plan wins. The greedy chain is
    ls's own (same seed), so auto loses to ls only by what ls gains in the other half of the time.
    From ``AUTO_LS_FROM_LINES`` lines: ls's plan (``details["auto"]`` says so).
    ``decode_on``: the graph the network decodes (with tanks and shifts: the graph with them, so
    that a network fine-tuned on them sees them; its sequences then seed the chains on ``graph``)."""
    from dataclasses import replace

    from farmroute.solvers.ls import large_farm_start, portfolio_search, search_stats, solve_ls

    if graph.n_lines >= AUTO_LS_FROM_LINES:  # a large farm: ls's (its plan, recorded as auto's choice)
        res = solve_ls(graph, objective, stop, seed, progress, fixed_first=fixed_first, precedence=precedence)
        return res.replace(stats=replace(res.stats, details={**res.stats.details, "auto": LARGE_FARM_CHOICE}))
    net_graph = graph if decode_on is None else decode_on
    try:
        model, _, ckpt = network_for(net_graph, objective)
    except JpdsUnavailable as exc:
        record = fall_back("auto", "ls", str(exc))
        res = solve_ls(graph, objective, stop, seed, progress, fixed_first=fixed_first, precedence=precedence)
        stats = replace(res.stats, details={**res.stats.details, "auto": "ls"})
        return res.replace(stats=stats, fallback=record)
    first, stats = _decode(net_graph, objective, model, deadline_of(stop), fixed_first=fixed_first)
    if net_graph is not graph:  # decoded with tanks: its sequences, on the graph the chains search
        first = Plan.from_lists([list(r) for r in first.routes])
    jpds_val = stats["objective"]
    greedy = [list(r) for r in large_farm_start(graph, objective, fixed_first)]  # ls's own start
    greedy_val = evaluate(graph, Precedence.of(graph).repair(Plan.from_lists(greedy)), objective).objective(objective)
    mine = [list(r) for r in first.routes]
    # the network's chain first (its descent is short), then ls's own chain (greedy start, ls's seed)
    starts, seeds = ([mine, greedy], [seed + 1, seed]) if mine != greedy else ([greedy], [seed])
    routes, ls_stats = portfolio_search(graph, objective, starts, seeds, stop, progress, fixed_first=fixed_first)
    won = "jpds+ls" if starts[ls_stats["winner"]] is mine else "ls (the greedy start's chain won)"
    search = search_stats(ls_stats)
    details = {
        "auto": won,
        "jpds": stats,
        "polish": dict(search.details),
        "jpds_objective": jpds_val,
        "greedy_objective": greedy_val,
    }
    result = SolveResult(
        Plan.from_lists(routes),
        stats=SolveStats(
            convergence=search.convergence, iterations=search.iterations, checkpoint=ckpt, details=details
        ),
    )
    # ordered for the headland precedence: the network's and the greedy start's plans compete too
    return ordered(result, precedence, objective, fixed_first, alternatives=(first, Plan.from_lists(greedy)))
