"""Training JPDS-NN on a CPU: node-clustering pre-training of the graph encoder, then PPO.

PPO as the paper describes (clip 0.2, lr 1e-4 adapted by KL towards 0.01, batch 64 rollouts,
value loss, grad-norm 0.5, sampling temperature annealed, the distance bonus for time and fuel,
the encoder frozen at first), with the CPU measures of docs/JPDS-NN.md: rollouts under ``no_grad`` and
ONE teacher-forced re-scoring pass per inner epoch; a group baseline (several samples of the same
instance, POMO-style) blended with the critic's GAE advantage; a size curriculum; bucketed
batches (instances of similar line counts together). γ = 1 by default: the objectives are
episode totals.

Every ``checkpoint_every_s`` an atomic checkpoint (model, optimiser, RNG states, counters) and a
validation line (greedy decoding on a fixed validation set, all three metrics) go to the output
folder; ``resume`` continues exactly where the checkpoint left off.

The algorithms live apart: the PPO update in :mod:`farmroute.nn.ppo`, pre-training in
:mod:`farmroute.nn.pretrain`, checkpoints, the model card and lineage in
:mod:`farmroute.nn.checkpoint`, data sampling and fleet variation in :mod:`farmroute.nn.data`;
the :class:`Trainer` holds the state, the schedules and the loop.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from farmroute.nn import ppo
from farmroute.nn.checkpoint import (  # noqa: F401 - lineage re-exported
    lineage,
    model_card,
    read_checkpoint,
    resume_training,
    save_checkpoint,
    training_state,
)
from farmroute.nn.config import ALL, OBJECTIVE_INDEX, ModelConfig
from farmroute.nn.data import TrainData, sample_batch, vary_fleet  # noqa: F401 - TrainData, vary_fleet re-exported
from farmroute.nn.decode import Greedy, best_plans
from farmroute.nn.instance import from_graphs
from farmroute.nn.model import JPDSNet
from farmroute.nn.pretrain import pretrain_head, pretrain_step
from farmroute.plan.evaluate import evaluate
from farmroute.plan.objective import Objective
from farmroute.plan.plan import Plan
from farmroute.problem.task_graph import TaskGraph

LOG_FIELDS = [
    "step",
    "phase",
    "instances",
    "wall_s",
    "loss",
    "train_cost",
    "kl",
    "lr",
    "temperature",
    "val_distance_m",
    "val_time_s",
    "val_fuel_l",
    "val_objective",
    "val_vs_greedy",
]
# (graph, objective) → routes [[(line, entrance), …] per vehicle] of the validation's reference heuristic
Baseline = Callable[[TaskGraph, str], Sequence[Sequence[tuple[int, int]]]]


@dataclass(frozen=True)
class TrainConfig:
    objective: str = "distance"
    seed: int = 0
    instances_per_batch: int = 16
    group: int = 4  # samples per instance: 16 × 4 = 64 rollouts per batch (the paper's 64)
    lr: float = 1e-4
    lr_min: float = 1e-5
    lr_max: float = 1e-3
    kl_target: float = 0.01
    ppo_epochs: int = 2
    clip: float = 0.2
    grad_norm: float = 0.5
    gamma: float = 1.0  # total-cost objectives: no discount (docs/JPDS-NN.md, training)
    gae_lambda: float = 0.95
    group_weight: float = 0.8  # advantage = w · group baseline + (1 − w) · critic GAE
    value_coef: float = 0.5
    entropy_coef: float = 0.005
    temperature_start: float = 1.0
    temperature_end: float = 0.3
    distance_bonus_time: tuple[float, float] = (1.0, 0.5)  # before / after 7/40 of training
    distance_bonus_fuel: float = 0.5
    pretrain_steps: int = 200
    pretrain_lr: float = 1e-3
    freeze_encoder_steps: int = 100
    curriculum: tuple[tuple[float, int], ...] = ((0.0, 50), (0.2, 80), (0.45, 100000))
    bucket_width: int = 8  # lines: instances of a batch differ by at most this
    resample_vehicles: float = 0.5  # probability of fresh vehicle parameters (docs/PROBLEM.md ranges)
    subset_vehicles: float = 0.3  # probability of dropping some vehicles
    # exploration of the split: in this share of each group's samples a vehicle may not end its
    # route before its first line; the group baseline then compares splitting with skipping
    # vehicles (without it the policy learns early to leave vehicles empty, right for distance,
    # wrong for time, and never samples a split again)
    no_empty_share: float = 0.5
    # for time: in this share of each group's samples the vehicle's end node is forced once its
    # time passes U(split_low, split_high) balanced-work references (the policy never samples a
    # mid-route end among ~2N line options on its own)
    split_share: float = 0.5
    split_low: float = 0.6
    split_high: float = 1.4
    checkpoint_every_s: float = 300.0
    threads: int = 1  # 2 threads gain little at these sizes and collapse when the cores are shared

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["curriculum"] = [list(x) for x in self.curriculum]
        d["distance_bonus_time"] = list(self.distance_bonus_time)
        return d

    @classmethod
    def from_dict(cls, doc: dict) -> TrainConfig:
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(doc) - known)
        if unknown:
            raise ValueError(f"training config: unknown key(s) {', '.join(unknown)}")
        doc = dict(doc)
        if "curriculum" in doc:
            doc["curriculum"] = tuple((float(a), int(b)) for a, b in doc["curriculum"])
        if "distance_bonus_time" in doc:
            doc["distance_bonus_time"] = tuple(float(x) for x in doc["distance_bonus_time"])
        for f in dataclasses.fields(cls):  # YAML reads 1e9 as a string: coerce numbers, say which key
            if f.name in doc and isinstance(f.default, (int, float)) and not isinstance(f.default, bool):
                kind = type(f.default)
                try:
                    doc[f.name] = kind(float(doc[f.name])) if kind is int else float(doc[f.name])
                except (TypeError, ValueError):
                    raise ValueError(f"training config: {f.name} = {doc[f.name]!r} is not a number") from None
        cfg = cls(**doc)
        if cfg.objective not in (*OBJECTIVE_INDEX, ALL):
            raise ValueError(f"training config: unknown objective {cfg.objective!r}")
        return cfg


# ---- the trainer ----


@dataclass
class State:
    step: int = 0  # PPO steps done
    pretrain_step: int = 0
    instances: int = 0  # instances seen by PPO (rollouts / group)
    wall_s: float = 0.0
    lr: float = 1e-4
    last_val: dict = field(default_factory=dict)


class Trainer:
    def __init__(
        self,
        cfg: TrainConfig,
        model_cfg: ModelConfig,
        train_paths: list[Path],
        val_paths: list[Path],
        out: Path,
        budget_steps: int | None = None,
        budget_s: float | None = None,
        baseline: Baseline | None = None,
    ):
        """``baseline(graph, objective)``: the routes of the heuristic the validation compares
        with (``val_vs_greedy``; the CLI passes the greedy heuristic's ``greedy_routes``);
        without one the ratio is left out."""
        self.cfg, self.model_cfg = cfg, model_cfg
        self.objectives = tuple(OBJECTIVE_INDEX) if cfg.objective == ALL else (cfg.objective,)
        if len(self.objectives) > 1 and not model_cfg.objective_conditioned:
            model_cfg = self.model_cfg = dataclasses.replace(model_cfg, objective_conditioned=True)
        self.out = Path(out)
        self.train_paths = [str(p) for p in train_paths]
        self.val_paths = [str(p) for p in val_paths]
        self.budget_steps, self.budget_s = budget_steps, budget_s
        torch.set_num_threads(cfg.threads)
        torch.manual_seed(cfg.seed)
        self.model = JPDSNet(model_cfg)
        self.proj = pretrain_head(model_cfg)
        self.opt = torch.optim.Adam(self.model.parameters(), lr=cfg.lr)
        self.pre_opt = torch.optim.Adam(
            list(self.model.parameters()) + list(self.proj.parameters()), lr=cfg.pretrain_lr
        )
        self.rng = np.random.default_rng(cfg.seed)
        self.gen = torch.Generator().manual_seed(cfg.seed)
        self.state = State(lr=cfg.lr)
        self.init_from: dict | None = None  # the model fine-tuned from (trainer_from's init)
        self.data = TrainData([Path(p) for p in train_paths])
        val = TrainData([Path(p) for p in val_paths]) if val_paths else None
        self.val_graphs = [val.graph(i) for i in range(len(val))] if val else []
        self.val_greedy = (
            {}
            if baseline is None
            else {
                o: np.array(
                    [evaluate(g.base, Plan.from_lists(baseline(g.base, o))).objective(o) for g in self.val_graphs]
                )
                for o in self.objectives
            }
        )

    # ---- schedules ----
    def progress(self) -> float:
        fr = []
        if self.budget_steps:
            fr.append(self.state.step / self.budget_steps)
        if self.budget_s:
            fr.append(self.state.wall_s / self.budget_s)
        return min(1.0, max(fr)) if fr else 0.0

    def max_lines(self) -> int:
        p = self.progress()
        return [n for start, n in self.cfg.curriculum if p >= start][-1]

    def temperature(self) -> float:
        p = self.progress()
        a, b = self.cfg.temperature_start, self.cfg.temperature_end
        return a * (b / a) ** p

    def objective(self) -> str:
        """This step's objective (the conditioned network cycles through the three)."""
        return self.objectives[self.state.step % len(self.objectives)]

    def distance_bonus(self, objective: str) -> float:
        obj = Objective.of(objective)
        if obj is Objective.TIME:
            before, after = self.cfg.distance_bonus_time
            return before if self.progress() < 7 / 40 else after
        if obj is Objective.FUEL:
            return self.cfg.distance_bonus_fuel
        return 0.0

    def done(self) -> bool:
        if self.budget_steps is not None and self.state.step >= self.budget_steps:
            return True
        return self.budget_s is not None and self.state.wall_s >= self.budget_s

    # ---- batches ----
    def batch(self, count: int) -> list[TaskGraph]:
        return sample_batch(
            self.data,
            self.rng,
            count,
            self.max_lines(),
            self.cfg.bucket_width,
            self.cfg.resample_vehicles,
            self.cfg.subset_vehicles,
        )

    # ---- the algorithms ----
    def pretrain_step(self) -> float:
        """One node-clustering pre-training step (:mod:`farmroute.nn.pretrain`); the loss."""
        inst = from_graphs(self.batch(self.cfg.instances_per_batch))
        loss = pretrain_step(self.model, self.proj, self.pre_opt, inst)
        self.state.pretrain_step += 1
        return loss

    def ppo_step(self) -> dict:
        """One PPO step (:mod:`farmroute.nn.ppo`) on a fresh batch; its statistics."""
        obj = self.objective()
        inst = from_graphs(self.batch(self.cfg.instances_per_batch))
        tau = self.temperature()
        frozen = self.state.step < self.cfg.freeze_encoder_steps
        stats = ppo.ppo_step(self.model, self.opt, self.cfg, inst, obj, tau, self.distance_bonus(obj), self.gen, frozen)
        self.state.lr = ppo.adapt_lr(self.opt, self.state.lr, stats["kl"], self.cfg)
        self.state.step += 1
        self.state.instances += inst.batch_size
        stats["objective"] = obj
        stats["temperature"] = tau
        stats["lr"] = self.state.lr
        return stats

    # ---- validation, checkpoints ----
    def validate(self) -> dict:
        """Greedy decoding on the validation set: the mean of each metric under the trained
        objective (under its own objective each, for the conditioned network), and the mean
        ratio to the greedy heuristic on that objective."""
        if not self.val_graphs:
            return {}
        model = self.model
        metric = {"distance": "val_distance_m", "time": "val_time_s", "fuel": "val_fuel_l"}
        res, ratios, objs = {}, [], []
        with torch.no_grad():
            for o in self.objectives:
                vals = {"distance": [], "time": [], "fuel": []}
                ov = []
                for lo in range(0, len(self.val_graphs), 32):
                    gs = self.val_graphs[lo : lo + 32]
                    plans, v = best_plans(Greedy().run(model, from_graphs(gs), o), gs, o)
                    ov.extend(v.tolist())
                    for gr, p in zip(gs, plans):
                        ev = evaluate(gr.base, p)  # the network's problem (tanks are placed after it)
                        vals["distance"].append(ev.distance_m)
                        vals["time"].append(ev.makespan_s)
                        vals["fuel"].append(ev.total_fuel_l)
                if o in self.val_greedy:
                    ratios.append(float(np.mean(np.array(ov) / self.val_greedy[o])))
                objs.append(float(np.mean(ov)))
                if len(self.objectives) == 1:
                    res = {metric[k]: float(np.mean(x)) for k, x in vals.items()}
                else:
                    res[metric[o]] = float(np.mean(vals[o]))
                    if o in self.val_greedy:
                        res[f"val_vs_greedy_{o}"] = ratios[-1]
        res["val_objective"] = objs[0] if len(objs) == 1 else float("nan")
        if ratios:
            res["val_vs_greedy"] = float(np.mean(ratios))
        self.state.last_val = res
        return res

    def card(self) -> dict:
        data = {
            "train": self.train_paths,
            "validation": self.val_paths,
            "train_scenarios": len(self.data),
            "validation_scenarios": len(self.val_graphs),
            "lines": [int(self.data.n_lines.min()), int(self.data.n_lines.max())],
        }
        return model_card(self.cfg.to_dict(), self.model_cfg, data, self.state, self.init_from)

    def save(self) -> None:
        training = training_state(
            self.opt,
            self.pre_opt,
            self.proj,
            self.gen,
            self.rng,
            dataclasses.asdict(self.state),
            self.budget_steps,
            self.budget_s,
        )
        card = self.card()
        save_checkpoint(self.out / "checkpoint.pt", self.model, card, training)
        save_checkpoint(self.out / "model.pt", self.model, card)

    def load(self, path: Path) -> None:
        state, card = resume_training(path, self.model, self.opt, self.pre_opt, self.proj, self.gen, self.rng)
        self.state = State(**state)
        self.init_from = card.get("init_from")

    def log(self, row: dict) -> None:
        path = self.out / "train_log.csv"
        new = not path.exists()
        with path.open("a", newline="") as f:
            w = csv.DictWriter(f, fieldnames=LOG_FIELDS, extrasaction="ignore")
            if new:
                w.writeheader()
            w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in row.items()})

    def run(self, progress=None, stop_at_step: int | None = None) -> State:
        """Train until the budget is spent (or PPO step ``stop_at_step``, as if interrupted there);
        checkpoint + validate every few minutes and at the end."""
        self.out.mkdir(parents=True, exist_ok=True)
        (self.out / "config.json").write_text(
            json.dumps(
                {
                    "train": self.cfg.to_dict(),
                    "model": self.model_cfg.to_dict(),
                    "data": self.train_paths,
                    "validation": self.val_paths,
                },
                indent=2,
            )
        )
        last_ckpt = time.perf_counter()
        if self.state.step == 0 and not (self.out / "train_log.csv").exists():
            self.log({"step": 0, "phase": "init", "instances": 0, "wall_s": 0.0, **self.validate()})

        def finished():
            return self.done() or (stop_at_step is not None and self.state.step >= stop_at_step)

        while not finished():
            t0 = time.perf_counter()
            if self.state.pretrain_step < self.cfg.pretrain_steps:
                loss = self.pretrain_step()
                stats, phase = {"loss": loss}, "pretrain"
            else:
                stats, phase = self.ppo_step(), "ppo"
            self.state.wall_s += time.perf_counter() - t0
            if progress:
                progress(self, phase, stats)
            if time.perf_counter() - last_ckpt >= self.cfg.checkpoint_every_s or finished():
                t1 = time.perf_counter()
                val = self.validate()
                self.state.wall_s += time.perf_counter() - t1
                self.log(
                    {
                        "step": self.state.step,
                        "phase": phase,
                        "instances": self.state.instances,
                        "wall_s": self.state.wall_s,
                        **stats,
                        **val,
                    }
                )
                self.save()
                last_ckpt = time.perf_counter()
        return self.state


def trainer_from(
    objective: str,
    data: list[Path],
    val: list[Path],
    out: Path,
    seed: int = 0,
    config: dict | None = None,
    steps: int | None = None,
    hours: float | None = None,
    resume: Path | None = None,
    init: Path | None = None,
    baseline: Baseline | None = None,
) -> Trainer:
    """A trainer from CLI-level inputs (``config`` = {"train": {...}, "model": {...}}).

    ``init``: fine-tune — start PPO from the weights of a model (``model.pt`` or a checkpoint,
    e.g. the objective-conditioned network specialised to one objective) with fresh optimiser
    state; its pre-training is not repeated and its history goes into the card. ``baseline``: as
    for :class:`Trainer`."""
    config = config or {}
    unknown = sorted(set(config) - {"train", "model"})
    if unknown:
        raise ValueError(f"training config file: unknown section(s) {', '.join(unknown)} (use 'train' and 'model')")
    tcfg = TrainConfig.from_dict({**config.get("train", {}), "objective": objective, "seed": seed})
    mcfg = ModelConfig.from_dict(config.get("model", {}))
    budget_s = hours * 3600 if hours is not None else None
    if resume is not None:
        doc = read_checkpoint(resume)
        mcfg = ModelConfig.from_dict(doc["config"])
        saved = doc["card"].get("training_config")
        if saved and not config.get("train"):
            tcfg = TrainConfig.from_dict({**saved, "objective": objective, "seed": saved.get("seed", seed)})
        if steps is None and hours is None:
            t = doc.get("training", {})
            steps, budget_s = t.get("budget_steps"), t.get("budget_s")
    if resume is not None and init is not None:
        raise ValueError("give a run to resume or a model to start from (init), not both")
    base = None
    if init is not None:
        base = read_checkpoint(init)
        mcfg = ModelConfig.from_dict(base["config"])
        if config.get("model", {}).get("resource_context") and not mcfg.resource_context:
            base = _with_context(base)  # tanks and shifts: the two context inputs, zero-weighted at first
            mcfg = ModelConfig.from_dict(base["config"])
        tcfg = dataclasses.replace(tcfg, pretrain_steps=0)  # the encoder is trained already
    tr = Trainer(tcfg, mcfg, data, val, out, budget_steps=steps, budget_s=budget_s, baseline=baseline)
    if resume is not None:
        tr.load(resume)
    if base is not None:
        tr.model.load_state_dict(base["model"], strict=True)
        tr.init_from = lineage(init, base.get("card", {}))
    return tr


def _with_context(doc: dict) -> dict:
    """A checkpoint's document with the network given the tank-left and day-left inputs."""
    from farmroute.nn.checkpoint import with_resource_context

    net = JPDSNet(ModelConfig.from_dict(doc["config"]))
    net.load_state_dict(doc["model"], strict=True)
    net = with_resource_context(net)
    return {**doc, "config": net.cfg.to_dict(), "model": net.state_dict()}


def eta_s(tr: Trainer, rate_steps_per_s: float) -> float:
    if tr.budget_s:
        return max(0.0, tr.budget_s - tr.state.wall_s)
    if tr.budget_steps and rate_steps_per_s > 0:
        left = tr.budget_steps - tr.state.step + max(0, tr.cfg.pretrain_steps - tr.state.pretrain_step)
        return left / rate_steps_per_s
    return math.nan
