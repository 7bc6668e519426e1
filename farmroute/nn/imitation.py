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

import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from farmroute.nn.checkpoint import lineage, save_checkpoint
from farmroute.nn.data import TrainData
from farmroute.nn.decode import TeacherForced
from farmroute.nn.env import plan_actions, replay
from farmroute.nn.fast import greedy_plan
from farmroute.nn.instance import from_graphs, relabel_entrances, rotate_headings
from farmroute.plan.evaluate import evaluate
from farmroute.plan.plan import Plan
from farmroute.problem.task_graph import TaskGraph

Teacher = Callable[[TaskGraph, str], Plan]  # (graph, objective) → the teacher's plan
LOG_HEADER = "step,wall_s,examples,loss,val_greedy\n"


@dataclass(frozen=True)
class ImitationConfig:
    objective: str = "distance"
    minutes: float = 30.0
    steps: int | None = None  # a step budget besides the time (tests, short runs)
    lr: float = 3e-4
    batch: int = 16
    every_s: float = 240.0  # validation (and the best model's checkpoint) this often
    bucket: int = 4  # lines: the examples of a batch differ by at most this from a drawn anchor
    teacher: str = "ls 1 s"  # what made the plans, for the card
    seed: int = 0


def make_plans(
    data: TrainData,
    names: list[str],
    objective: str,
    teacher: Teacher,
    out: Path,
    seed: int = 0,
    limit: int = 0,
    report: Callable[[int, float], None] | None = None,
) -> int:
    """The teacher's plan of each scenario in a seeded random order, one JSON line each appended
    to ``out`` (resumable: scenarios already there are skipped); the number made."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    done = set()
    if out.exists():
        for line in out.read_text().splitlines():
            d = json.loads(line)
            done.add((d["set"], d["index"]))
    order = np.random.default_rng(seed).permutation(len(data))
    t0, made = time.perf_counter(), 0
    with out.open("a") as f:
        for k in order:
            s, i = data.items[int(k)]
            if (names[s], i) in done:
                continue
            g = data.graph(int(k))
            plan = teacher(g, objective)
            v = evaluate(g, plan).objective(objective)
            f.write(
                json.dumps(
                    {
                        "set": names[s],
                        "index": i,
                        "objective": objective,
                        "value": v,
                        "routes": [[list(t) for t in r] for r in plan.routes],
                    }
                )
                + "\n"
            )
            f.flush()
            made += 1
            if limit and made >= limit:
                break
            if report and made % 50 == 0:
                report(made, made / (time.perf_counter() - t0))
    return made


def read_plans(paths: list[Path], data: TrainData, names: list[str], objective: str) -> list[tuple[int, list]]:
    """(index into ``data``, routes) of the plans for ``objective`` of scenarios in ``data``
    (the first plan of a scenario counts)."""
    index = {(names[s], i): k for k, (s, i) in enumerate(data.items)}
    items, taken = [], set()
    for path in paths:
        for line in Path(path).read_text().splitlines():
            d = json.loads(line)
            key = (d["set"], d["index"])
            if d["objective"] == objective and key in index and key not in taken:
                taken.add(key)
                items.append((index[key], d["routes"]))
    return items


def greedy_value(model, graphs: list[TaskGraph], objective: str) -> float:
    """The mean objective of the one-instance greedy decoding (the model left in train mode)."""
    model.eval()
    vals = []
    with torch.inference_mode():
        for g in graphs:
            inst = from_graphs([g])
            vals.append(evaluate(g, greedy_plan(model, inst, model.encode(inst, objective))).objective(objective))
    model.train()
    return float(np.mean(vals))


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
) -> dict:
    """The fine-tuned model's card: its own figures at the top level; the parent's (its
    training, validation, benchmark) only under ``init_from``."""
    from farmroute import __version__

    parent = {k: v for k, v in card.items() if k not in ("name", "objective", "model_config", "init_from")}
    return {
        "name": f"jpds-{cfg.objective}",
        "objective": cfg.objective,
        "model_config": card.get("model_config"),
        "farmroute": __version__,
        "method": f"imitation of ls plans, fine-tuned from {Path(init).name} (no pre-training, no PPO)",
        "training_data": {"train": train, "train_scenarios_with_plans": n_plans},
        "validation": {"val_objective": val_objective, "decoding": "greedy", "at_imitation_step": step, "sets": val},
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


def imitate(
    model,
    card: dict,
    init: Path,
    data: TrainData,
    items: list[tuple[int, list]],
    val_graphs: list[TaskGraph],
    cfg: ImitationConfig,
    out: Path,
    train_names: list[str],
    val_names: list[str],
    report: Callable[[str], None] | None = None,
) -> dict:
    """Fine-tune ``model`` (loaded from ``init``, whose card is ``card``) on the teacher's plans
    ``items`` (:func:`read_plans`) until ``cfg.minutes`` (or ``cfg.steps``) are spent; every
    ``cfg.every_s`` validate greedy decoding, log a line to ``out/imitate_log.csv`` and, if it is
    the best so far (better than the start too), write ``out/model.pt``. Returns the steps,
    examples seen, every step's loss, the start and the best validation objective."""
    report = report or (lambda msg: None)
    model.train()
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    rng = np.random.default_rng(cfg.seed)
    gen = torch.Generator().manual_seed(cfg.seed)
    n_lines = np.array([data.graph(k).n_lines for k, _ in items])
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    with (out / "imitate_log.csv").open("a") as log:
        if log.tell() == 0:
            log.write(LOG_HEADER)
        v0 = greedy_value(model, val_graphs, cfg.objective)
        report(f"{len(items)} plans; validation greedy {v0:.2f} at the start")
        log.write(f"0,0,0,,{v0:.6g}\n")
        log.flush()
        t_start = time.perf_counter()
        last, step, seen, losses, window, best = t_start, 0, 0, [], [], v0

        def spent() -> bool:
            over = time.perf_counter() - t_start >= cfg.minutes * 60
            return over or (cfg.steps is not None and step >= cfg.steps)

        while not spent():
            pick = _pick(items, n_lines, cfg, rng)
            loss = imitation_loss(
                model,
                [data.graph(items[p][0]) for p in pick],
                [Plan.from_lists(items[p][1]) for p in pick],
                cfg.objective,
                rng,
                gen,
            )
            opt.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
            opt.step()
            step, seen = step + 1, seen + len(pick)
            losses.append(loss.item())
            window.append(losses[-1])
            now = time.perf_counter()
            if now - last < cfg.every_s and not spent():
                continue
            v, wall = greedy_value(model, val_graphs, cfg.objective), now - t_start
            report(
                f"step {step} ({seen} examples, {wall / 60:.1f} min): loss {np.mean(window):.4f}, "
                f"validation greedy {v:.2f}"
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
                    imitation_card(card, init, cfg, v, v0, step, seen, wall, len(items), train_names, val_names),
                )
                model.train()
            last = time.perf_counter()
    return {"steps": step, "examples": seen, "losses": losses, "val_start": v0, "val_best": best}
