"""Imitation fine-tuning of JPDS-NN on a teacher's plans (how ``jpds-distance.pt`` was made).

A teacher (the CLI script passes ``ls`` with a time limit; nn imports no solver) plans training
scenarios; its plans become action sequences (vehicles in index order: start node, lines with
their entrances, end node; the last line closes its route) whose teacher-forced log-likelihood
the network maximises, under random exact symmetries of the instance (heading
rotation/reflection, entrance relabelling). Greedy decoding is validated every few minutes and
the best model on the validation set is written (atomically) with a card whose top level holds
this model's own figures and whose ``init_from`` holds the parent's.
"""

from __future__ import annotations

import contextlib
import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch

from farmroute.nn.checkpoint import lineage, save_checkpoint
from farmroute.nn.config import OBJECTIVE_INDEX
from farmroute.nn.data import TrainData
from farmroute.nn.decode import TeacherForced
from farmroute.nn.env import decodable, plan_actions, replay
from farmroute.nn.fast import greedy_plan
from farmroute.nn.instance import from_graphs, relabel_entrances, rotate_headings
from farmroute.plan.evaluate import evaluate
from farmroute.plan.plan import Plan
from farmroute.plan.precedence import Precedence
from farmroute.problem.task_graph import TaskGraph

Teacher = Callable[[TaskGraph, str], Plan]  # (graph, objective) → the teacher's plan
LOG_HEADER = "step,wall_s,examples,loss,val_greedy\n"


@dataclass(frozen=True)
class ImitationConfig:
    objective: str = "distance"  # one objective, or several comma-separated (an objective-conditioned network)
    minutes: float = 30.0
    steps: int | None = None  # a step budget besides the time (tests, short runs)
    lr: float = 3e-4
    batch: int = 16
    every_s: float = 240.0  # validation (and the best model's checkpoint) this often
    bucket: int = 4  # lines: the examples of a batch differ by at most this from a drawn anchor
    teacher: str = "ls 1 s"  # what made the plans, for the card
    seed: int = 0
    model_name: str = ""  # the checkpoint's name (default: from the objectives)
    trainable: tuple[str, ...] = ()  # parameter-name prefixes trained (empty: all); the rest frozen
    validate_on: str = ""  # objectives validated (comma-separated; empty: the trained ones)
    per_farm: bool = False  # validation: the mean of each farm's value over its value at the start

    @property
    def objectives(self) -> tuple[str, ...]:
        return tuple(o.strip() for o in self.objective.split(",") if o.strip())

    @property
    def name(self) -> str:
        """The checkpoint's name: ``model_name``, else ``jpds-<objective>``, or ``jpds`` for
        several objectives."""
        if self.model_name:
            return self.model_name
        return f"jpds-{self.objective}" if len(self.objectives) == 1 else "jpds"

    @property
    def card_objective(self) -> str:
        """The card's ``objective``: the one objective, ``all`` for the three, else the list."""
        objs = self.objectives
        return objs[0] if len(objs) == 1 else "all" if set(objs) == set(OBJECTIVE_INDEX) else ",".join(objs)


def _teacher_plan(k: int, shared) -> tuple[int, float, list]:
    """One teacher plan (in a pool worker): scenario ``k`` of the data, its value and routes."""
    data, teacher, objective = shared
    g = data.graph(int(k))
    plan = teacher(g, objective)
    return int(k), evaluate(g, plan, objective).objective(objective), [[list(t) for t in r] for r in plan.routes]


def make_plans(
    data: TrainData,
    names: list[str],
    objective: str,
    teacher: Teacher,
    out: Path,
    seed: int = 0,
    limit: int = 0,
    report: Callable[[int, float], None] | None = None,
    workers: int = 1,
    scheduler: str | None = None,
) -> int:
    """The teacher's plan of each scenario in a seeded random order, one JSON line each appended
    to ``out`` in that order (resumable: scenarios already there for this objective are skipped);
    the number made. ``workers`` > 1 or ``scheduler`` (farmroute.parallel.task_pool): the plans
    are made in a pool (a Dask cluster), the same lines in the same order as one by one for a
    deterministic teacher."""
    from farmroute.parallel import task_pool

    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    done = set()
    if out.exists():
        for line in out.read_text().splitlines():
            d = json.loads(line)
            done.add((d["set"], d["index"], d["objective"]))
    order = np.random.default_rng(seed).permutation(len(data))
    todo = [int(k) for k in order if (names[data.items[int(k)][0]], data.items[int(k)][1], objective) not in done]
    todo = todo[:limit] if limit else todo
    shared = (data, teacher, objective)
    t0, made = time.perf_counter(), 0
    with contextlib.ExitStack() as stack, out.open("a") as f:
        if workers > 1 or scheduler:
            results = stack.enter_context(task_pool(workers, scheduler, shared)).map(_teacher_plan, todo)
        else:
            results = (_teacher_plan(k, shared) for k in todo)
        for k, v, routes in results:
            s, i = data.items[k]
            f.write(json.dumps({"set": names[s], "index": i, "objective": objective, "value": v, "routes": routes}))
            f.write("\n")
            f.flush()
            made += 1
            if report and made % 50 == 0:
                report(made, made / (time.perf_counter() - t0))
    return made


def read_plans(paths: list[Path], data: TrainData, names: list[str], objective: str) -> list[tuple[int, list]]:
    """(index into ``data``, routes) of the plans for ``objective`` of scenarios in ``data``
    (the first plan of a scenario counts). A plan the environment cannot decode in any vehicle
    order (routes waiting on each other's plots; the network builds its routes one after
    another) is replaced by its projection :func:`farmroute.nn.env.decodable`."""
    index = {(names[s], i): k for k, (s, i) in enumerate(data.items)}
    items, taken = [], set()
    for path in paths:
        for line in Path(path).read_text().splitlines():
            d = json.loads(line)
            key = (d["set"], d["index"])
            if d["objective"] == objective and key in index and key not in taken:
                taken.add(key)
                routes = d["routes"]
                pr = Precedence.of(data.graph(index[key]))
                if pr.any:
                    plan = decodable(Plan.from_lists(routes), pr.member.tolist(), pr.waits_on.tolist())
                    routes = [[list(t) for t in r] for r in plan.routes]
                items.append((index[key], routes))
    return items


def greedy_value(model, graphs: list[TaskGraph], objective: str) -> float:
    """The mean objective of the one-instance greedy decoding (the model left in train mode;
    with tanks or shifts the plan with its stops placed)."""
    return float(np.mean(greedy_values(model, graphs, objective)))


def greedy_values(model, graphs: list[TaskGraph], objective: str) -> np.ndarray:
    """Each graph's objective under the one-instance greedy decoding (see :func:`greedy_value`)."""
    model.eval()
    vals = []
    with torch.inference_mode():
        for g in graphs:
            inst = from_graphs([g])
            plan = greedy_plan(model, inst, model.encode(inst, objective))
            # with tanks and shifts: the plan with its stops placed for the objective
            vals.append(evaluate(g, Precedence.of(g).repair(plan), objective).objective(objective))
    model.train()
    return np.array(vals)


def imitation_loss(
    model, graphs: list[TaskGraph], plans: list[Plan], objective: str, rng: np.random.Generator, gen: torch.Generator
) -> torch.Tensor:
    """The mean negative teacher-forced log-likelihood per action of ``plans`` on a random exact
    symmetry of the instances."""
    inst = from_graphs(graphs)
    angle = float(rng.uniform(0, 2 * math.pi))
    inst = rotate_headings(inst, angle, reflect=bool(rng.integers(2)))
    inst = relabel_entrances(inst, torch.rand(inst.line_mask.shape, generator=gen) < 0.5)
    node, ent = plan_actions(inst, plans)
    rec = replay(inst, node, ent)
    logp, _, _ = TeacherForced(1.0).score(model, inst, model.encode(inst, objective), rec)
    return -logp.sum() / rec.alive.sum()


def imitation_card(
    card: dict,
    init: Path,
    cfg: ImitationConfig,
    val_objective: float,
    v0: float,
    step: int,
    seen: int,
    wall_s: float,
    n_plans: int,
    train: list[str],
    val: list[str],
    per_objective: dict | None = None,
    scenarios: int | None = None,
) -> dict:
    """The fine-tuned model's card: its own figures at the top level; the parent's (its
    training, validation, benchmark) only under ``init_from``."""
    from farmroute import __version__

    parent = {k: v for k, v in card.items() if k not in ("name", "objective", "model_config", "init_from")}
    several = len(cfg.objectives) > 1
    return {
        "name": cfg.name,
        "objective": cfg.card_objective,
        "model_config": card.get("model_config"),
        "farmroute": __version__,
        "method": f"imitation of ls plans, fine-tuned from {Path(init).name} (no pre-training, no PPO)",
        "training_data": {
            "train": train,
            "train_scenarios_with_plans": scenarios if scenarios is not None else n_plans,
        },
        "validation": {
            "val_objective": val_objective,
            "decoding": "greedy",
            "at_imitation_step": step,
            "sets": val,
            **(
                {"measure": "mean over the farms and objectives of greedy / greedy at the start"}
                if cfg.per_farm
                else {"measure": "mean over the objectives of greedy / greedy at the start"}
                if several
                else {}
            ),
            **({"per_objective": per_objective} if per_objective else {}),
        },
        "init_from": {**lineage(init, card), **parent},
        "imitation": {
            "plans": n_plans,
            "teacher": cfg.teacher,
            "steps": step,
            "examples_seen": seen,
            "wall_s": round(wall_s, 1),
            "lr": cfg.lr,
            "batch": cfg.batch,
            "validation_greedy": val_objective,
            "validation_greedy_start": v0,
        },
    }


def _pick(items: list, n_lines: np.ndarray, cfg: ImitationConfig, rng: np.random.Generator) -> np.ndarray:
    """A batch of examples of similar line counts (around a randomly drawn example's)."""
    anchor = n_lines[rng.integers(len(items))]
    near = np.flatnonzero(np.abs(n_lines - anchor) <= cfg.bucket)
    return rng.choice(near, size=cfg.batch, replace=len(near) < cfg.batch)


def _by_objective(model, items, cfg: ImitationConfig) -> tuple[dict, ImitationConfig]:
    """The plans per objective (a list: for ``cfg.objective``) and the config naming only the
    objectives that have plans (for the card)."""
    by_objective = items if isinstance(items, dict) else {cfg.objective: items}
    objectives = [o for o in cfg.objectives if by_objective.get(o)]
    if not objectives:
        raise ValueError("no plans for the objectives " + cfg.objective)
    if len(objectives) > 1 and not model.cfg.objective_conditioned:
        raise ValueError("imitation on several objectives needs an objective-conditioned network")
    return by_objective, replace(cfg, objective=",".join(objectives))


def _step(model, opt, graphs, plans, objective: str, rng, gen) -> float:
    """One gradient step on a batch of the teacher's plans; its loss."""
    loss = imitation_loss(model, graphs, plans, objective, rng, gen)
    opt.zero_grad()
    loss.backward()
    torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
    opt.step()
    return loss.item()


def imitate(
    model,
    card: dict,
    init: Path,
    data: TrainData,
    items: list[tuple[int, list]] | dict[str, list[tuple[int, list]]],
    val_graphs: list[TaskGraph],
    cfg: ImitationConfig,
    out: Path,
    train_names: list[str],
    val_names: list[str],
    report: Callable[[str], None] | None = None,
) -> dict:
    """Fine-tune ``model`` (loaded from ``init``, whose card is ``card``) on the teacher's plans
    ``items`` (:func:`read_plans`; for several objectives a dict objective → plans, the batches
    taking the objectives in turn) until ``cfg.minutes`` (or ``cfg.steps``) are spent; every
    ``cfg.every_s`` validate greedy decoding (several objectives: the mean of each objective's
    value over its value at the start), log a line to ``out/imitate_log.csv`` and, if it is the
    best so far (better than the start too), write ``out/model.pt``. Returns the steps, examples
    seen, every step's loss, the start and the best validation figure."""
    report = report or (lambda msg: None)
    by_objective, cfg = _by_objective(model, items, cfg)
    objectives = list(cfg.objectives)
    n_plans = sum(len(by_objective[o]) for o in objectives)
    n_scenarios = len({k for o in objectives for k, _ in by_objective[o]})
    model.train()
    opt = torch.optim.Adam(_trainable(model, cfg.trainable), lr=cfg.lr)
    rng = np.random.default_rng(cfg.seed)
    gen = torch.Generator().manual_seed(cfg.seed)
    n_lines = {o: np.array([data.graph(k).n_lines for k, _ in by_objective[o]]) for o in objectives}
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    checked = [o.strip() for o in cfg.validate_on.split(",") if o.strip()] or objectives
    start, validation = _validator(model, val_graphs, checked, cfg.per_farm)

    with (out / "imitate_log.csv").open("a") as log:
        if log.tell() == 0:
            log.write(LOG_HEADER)
        v0 = start[checked[0]] if len(checked) == 1 and not cfg.per_farm else 1.0
        report(f"{n_plans} plans; validation greedy {v0:.4g} at the start {_fmt(start)}")
        log.write(f"0,0,0,,{v0:.6g}\n")
        log.flush()
        t_start = time.perf_counter()
        last, step, seen, losses, window, best = t_start, 0, 0, [], [], v0

        def spent() -> bool:
            over = time.perf_counter() - t_start >= cfg.minutes * 60
            return over or (cfg.steps is not None and step >= cfg.steps)

        while not spent():
            objective = objectives[step % len(objectives)]
            its = by_objective[objective]
            pick = _pick(its, n_lines[objective], cfg, rng)
            graphs = [data.graph(its[p][0]) for p in pick]
            loss = _step(model, opt, graphs, [Plan.from_lists(its[p][1]) for p in pick], objective, rng, gen)
            step, seen = step + 1, seen + len(pick)
            losses.append(loss)
            window.append(losses[-1])
            now = time.perf_counter()
            if now - last < cfg.every_s and not spent():
                continue
            (v, per), wall = validation(), now - t_start
            report(
                f"step {step} ({seen} examples, {wall / 60:.1f} min): loss {np.mean(window):.4f}, "
                f"validation greedy {v:.4g} {_fmt(per)}"
            )
            log.write(f"{step},{wall:.1f},{seen},{np.mean(window):.6g},{v:.6g}\n")
            log.flush()
            window = []
            if v < best:
                best = v
                model.eval()
                save_checkpoint(
                    out / "model.pt",
                    model,
                    imitation_card(
                        card,
                        init,
                        cfg,
                        v,
                        v0,
                        step,
                        seen,
                        wall,
                        n_plans,
                        train_names,
                        val_names,
                        per_objective=(
                            {o: {"greedy": per[o], "greedy_start": start[o]} for o in checked}
                            if len(checked) > 1
                            else None
                        ),
                        scenarios=n_scenarios,
                    ),
                )
                model.train()
            last = time.perf_counter()
    return {"steps": step, "examples": seen, "losses": losses, "val_start": v0, "val_best": best}


def _validator(model, val_graphs: list[TaskGraph], checked: list[str], per_farm: bool):
    """The greedy values at the start (objective -> mean) and the validation: () -> (the figure,
    objective -> mean now). The figure: one objective's mean value; several, the mean of their
    ratios to the start; ``per_farm``, the mean of every farm's ratio to its start."""
    start_each = {o: greedy_values(model, val_graphs, o) for o in checked}
    start = {o: float(v.mean()) for o, v in start_each.items()}

    def validation() -> tuple[float, dict]:
        each = {o: greedy_values(model, val_graphs, o) for o in checked}
        now = {o: float(v.mean()) for o, v in each.items()}
        if per_farm:  # every farm weighs the same, whatever its size
            return float(np.mean([np.mean(each[o] / start_each[o]) for o in checked])), now
        if len(checked) == 1:
            return now[checked[0]], now
        return float(np.mean([now[o] / start[o] for o in checked])), now

    return start, validation


def _trainable(model, prefixes: tuple[str, ...]) -> list:
    """The parameters to train: those whose names start with one of ``prefixes`` (all if none);
    the others are frozen (``requires_grad`` off)."""
    out = []
    for name, p in model.named_parameters():
        keep = not prefixes or name.startswith(tuple(prefixes))
        p.requires_grad_(keep)
        if keep:
            out.append(p)
    if not out:
        raise ValueError(f"no parameter starts with {', '.join(prefixes)}")
    return out


def _fmt(values: dict) -> str:
    return "(" + ", ".join(f"{o} {v:.4g}" for o, v in values.items()) + ")" if len(values) > 1 else ""
