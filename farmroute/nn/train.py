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
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import platform
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from torch import nn

from farmroute.nn.checkpoint import read_checkpoint, save_checkpoint
from farmroute.nn.config import OBJECTIVE_INDEX, ModelConfig
from farmroute.nn.data import TrainData, sample_batch, vary_fleet  # noqa: F401 - TrainData, vary_fleet re-exported
from farmroute.nn.decode import Greedy, SampleChoice, TeacherForced, best_plans, rollout
from farmroute.nn.instance import from_graphs
from farmroute.nn.model import JPDSNet, mlp, node_valid
from farmroute.plan.evaluate import evaluate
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
ALL = "all"  # one network conditioned on the objective, batches cycling through the three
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
        self.proj = mlp(model_cfg.d_model, model_cfg.d_model, model_cfg.d_model)  # pre-training head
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
                o: np.array([evaluate(g, Plan.from_lists(baseline(g, o))).objective(o) for g in self.val_graphs])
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
        if objective == "time":
            before, after = self.cfg.distance_bonus_time
            return before if self.progress() < 7 / 40 else after
        if objective == "fuel":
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

    def pretrain_step(self) -> float:
        inst = from_graphs(self.batch(self.cfg.instances_per_batch))
        logits = self.model.pretrain_logits(inst, self.proj)
        c = inst.cluster
        valid = node_valid(inst) & (c >= 0)
        pair = valid[:, :, None] & valid[:, None, :]
        target = (c[:, :, None] == c[:, None, :]).to(logits.dtype)
        loss = nn.functional.binary_cross_entropy_with_logits(logits[pair], target[pair])
        self.pre_opt.zero_grad()
        loss.backward()
        nn.utils.clip_grad_norm_(self.model.parameters(), 1.0)
        self.pre_opt.step()
        self.state.pretrain_step += 1
        return loss.item()

    def _encoder_params(self):
        m = self.model
        return [p for mod in (m.node_in, m.node_type, m.edge_block, m.layers) for p in mod.parameters()]

    def ppo_step(self) -> dict:
        cfg, model = self.cfg, self.model
        obj = self.objective()
        oi = OBJECTIVE_INDEX[obj]
        graphs = self.batch(cfg.instances_per_batch)
        inst = from_graphs(graphs)
        g = cfg.group
        idx = torch.arange(inst.batch_size).repeat_interleave(g)
        rows = inst.index(idx)
        tau = self.temperature()
        with torch.no_grad():
            cache = model.encode(inst, obj)
            pos = torch.arange(rows.batch_size) % g
            no_empty = pos >= g - round(cfg.no_empty_share * g)
            end_after = None
            if obj == "time":
                split = pos >= g - round(cfg.split_share * g)
                thr = cfg.split_low + (cfg.split_high - cfg.split_low) * torch.rand(rows.batch_size, generator=self.gen)
                end_after = torch.where(split, thr, torch.inf).to(torch.float32)
            rec, logp_old = rollout(
                model,
                rows,
                cache.index(idx),
                obj,
                SampleChoice(self.gen),
                temperature=tau,
                no_empty_routes=no_empty,
                end_after=end_after,
            )
        alive = rec.alive
        tot_obj, adv_group, rewards, returns = _group_costs(rec, g, oi, self.distance_bonus(obj), cfg.gamma)
        tf = TeacherForced(tau)
        if self.state.step < cfg.freeze_encoder_steps:
            for p in self._encoder_params():
                p.requires_grad_(False)
        stats = {}
        for epoch in range(cfg.ppo_epochs):
            cache = model.encode(inst, obj)
            logp, ent, val = tf.score(model, rows, cache.index(idx), rec)
            if epoch == 0:
                with torch.no_grad():
                    gae = _gae(rewards, val.detach(), alive, cfg.gamma, cfg.gae_lambda)
                    adv = cfg.group_weight * adv_group[:, None] * alive + (1 - cfg.group_weight) * gae
                    a_alive = adv[alive]
                    adv = (adv - a_alive.mean()) / (a_alive.std() + 1e-8) * alive
            ratio = torch.exp((logp - logp_old) * alive)
            # forced actions (exploration of the split) carry no policy gradient: the policy did
            # not choose them; the rest of their episode does
            chosen = alive & ~rec.forced if rec.forced is not None else alive
            pg = -torch.minimum(ratio * adv, ratio.clamp(1 - cfg.clip, 1 + cfg.clip) * adv)[chosen].mean()
            vloss = ((val - returns) ** 2)[alive].mean()
            ent_m = ent[alive].mean()
            loss = pg + cfg.value_coef * vloss - cfg.entropy_coef * ent_m
            self.opt.zero_grad()
            loss.backward()
            nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_norm)
            self.opt.step()
            stats = {"loss": loss.item(), "entropy": ent_m.item(), "value_loss": vloss.item()}
        for p in self._encoder_params():
            p.requires_grad_(True)
        # the KL of the policy after all inner epochs, over the steps with a real choice
        with torch.no_grad():
            logp_new, _, _ = tf.score(model, rows, model.encode(inst, obj).index(idx), rec)
            real = alive & (rec.mask.flatten(-2).sum(-1) > 1)
            stats["kl"] = float((logp_old - logp_new)[real].mean()) if bool(real.any()) else 0.0
        lr = self._adapt_lr(stats["kl"])
        self.state.step += 1
        self.state.instances += inst.batch_size
        stats["train_cost"] = float(tot_obj.mean())
        stats["objective"] = obj
        stats["temperature"] = tau
        stats["lr"] = lr
        return stats

    def _adapt_lr(self, kl: float) -> float:
        """The KL-adapted learning rate, set on the optimiser."""
        cfg, lr = self.cfg, self.state.lr
        if kl > 2 * cfg.kl_target:
            lr = max(cfg.lr_min, lr / 1.5)
        elif kl < cfg.kl_target / 2:
            lr = min(cfg.lr_max, lr * 1.5)
        self.state.lr = lr
        for grp in self.opt.param_groups:
            grp["lr"] = lr
        return lr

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
                        ev = evaluate(gr, p)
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
        import farmroute

        return {
            "name": "jpds" if self.cfg.objective == ALL else f"jpds-{self.cfg.objective}",
            "objective": self.cfg.objective,
            "model_config": self.model_cfg.to_dict(),
            "training_config": self.cfg.to_dict(),
            "training_data": {
                "train": self.train_paths,
                "validation": self.val_paths,
                "train_scenarios": len(self.data),
                "validation_scenarios": len(self.val_graphs),
                "lines": [int(self.data.n_lines.min()), int(self.data.n_lines.max())],
            },
            "pretrain_steps": self.state.pretrain_step,
            "ppo_steps": self.state.step,
            "instances_seen": self.state.instances,
            "rollouts_seen": self.state.instances * self.cfg.group,
            "wall_s": round(self.state.wall_s, 1),
            "machine": {
                "platform": platform.platform(),
                "processor": platform.processor() or platform.machine(),
                "torch": str(torch.__version__),
                "threads": self.cfg.threads,
            },
            "farmroute": farmroute.__version__,
            "validation": self.state.last_val,
            "init_from": self.init_from,
        }

    def save(self) -> None:
        training = {
            "optimizer": self.opt.state_dict(),
            "pre_optimizer": self.pre_opt.state_dict(),
            "proj": self.proj.state_dict(),
            "torch_rng": torch.get_rng_state(),
            "generator": self.gen.get_state(),
            "numpy_rng": json.dumps(self.rng.bit_generator.state),
            "state": dataclasses.asdict(self.state),
            "budget_steps": self.budget_steps,
            "budget_s": self.budget_s,
        }
        card = self.card()
        save_checkpoint(self.out / "checkpoint.pt", self.model, card, training)
        save_checkpoint(self.out / "model.pt", self.model, card)

    def load(self, path: Path) -> None:
        doc = read_checkpoint(path)
        if "training" not in doc:
            raise ValueError(f"{path}: a shipped model without training state; resume from a training checkpoint")
        self.model.load_state_dict(doc["model"], strict=True)
        t = doc["training"]
        self.opt.load_state_dict(t["optimizer"])
        self.pre_opt.load_state_dict(t["pre_optimizer"])
        self.proj.load_state_dict(t["proj"])
        torch.set_rng_state(t["torch_rng"])
        self.gen.set_state(t["generator"])
        self.rng.bit_generator.state = json.loads(t["numpy_rng"])
        self.state = State(**t["state"])
        self.init_from = doc.get("card", {}).get("init_from")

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


def _group_costs(rec, g: int, oi: int, w: float, gamma: float):
    """(total objective (R,), group advantage (R,), rewards (R, T), returns (R, T)) of rollouts in
    groups of ``g``: costs relative to the group's mean (scale-free across instance sizes), the
    objective's plus ``w`` × the distance's."""
    alive = rec.alive
    step_obj = rec.costs[..., oi]
    step_dist = rec.costs[..., 0]
    tot_obj, tot_dist = step_obj.sum(1), step_dist.sum(1)
    gm_obj = tot_obj.view(-1, g).mean(1).repeat_interleave(g).clamp(min=1e-9)
    gm_dist = tot_dist.view(-1, g).mean(1).repeat_interleave(g).clamp(min=1e-9)
    step_cost = step_obj / gm_obj[:, None] + w * step_dist / gm_dist[:, None]  # (R, T)
    rel = step_cost.sum(1)
    adv_group = (rel.view(-1, g).mean(1).repeat_interleave(g) - rel).float()
    rewards = (-step_cost).float() * alive
    returns = (
        torch.flip(torch.cumsum(torch.flip(rewards, [1]), 1), [1]) if gamma == 1.0 else _discounted(rewards, gamma)
    )
    return tot_obj, adv_group, rewards, returns


def _discounted(rewards: torch.Tensor, gamma: float) -> torch.Tensor:
    out = torch.zeros_like(rewards)
    run = torch.zeros(rewards.shape[0])
    for t in range(rewards.shape[1] - 1, -1, -1):
        run = rewards[:, t] + gamma * run
        out[:, t] = run
    return out


def _gae(rewards: torch.Tensor, values: torch.Tensor, alive: torch.Tensor, gamma: float, lam: float) -> torch.Tensor:
    """Generalised advantage estimates (R, T); the value after the last alive step is 0."""
    nxt = torch.cat([values[:, 1:] * alive[:, 1:], torch.zeros_like(values[:, :1])], 1)
    delta = (rewards + gamma * nxt - values) * alive
    out = torch.zeros_like(delta)
    run = torch.zeros(delta.shape[0])
    for t in range(delta.shape[1] - 1, -1, -1):
        run = delta[:, t] + gamma * lam * run * alive[:, t]
        out[:, t] = run
    return out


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
        raise ValueError("give --resume or --init, not both")
    base = None
    if init is not None:
        base = read_checkpoint(init)
        mcfg = ModelConfig.from_dict(base["config"])
        tcfg = dataclasses.replace(tcfg, pretrain_steps=0)  # the encoder is trained already
    tr = Trainer(tcfg, mcfg, data, val, out, budget_steps=steps, budget_s=budget_s, baseline=baseline)
    if resume is not None:
        tr.load(resume)
    if base is not None:
        tr.model.load_state_dict(base["model"], strict=True)
        tr.init_from = lineage(init, base.get("card", {}))
    return tr


def lineage(path: Path, card: dict) -> dict:
    """What a fine-tuned model's card says of the model it started from (``init_from``)."""
    return {
        "path": Path(path).name,
        "name": card.get("name"),
        "objective": card.get("objective"),
        "ppo_steps": card.get("ppo_steps"),
        "instances_seen": card.get("instances_seen"),
        "wall_s": card.get("wall_s"),
        "init_from": card.get("init_from"),
    }


def eta_s(tr: Trainer, rate_steps_per_s: float) -> float:
    if tr.budget_s:
        return max(0.0, tr.budget_s - tr.state.wall_s)
    if tr.budget_steps and rate_steps_per_s > 0:
        left = tr.budget_steps - tr.state.step + max(0, tr.cfg.pretrain_steps - tr.state.pretrain_step)
        return left / rate_steps_per_s
    return math.nan
