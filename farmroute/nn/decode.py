"""Decoding strategies: greedy, sampling, multi-start, test-time augmentation, teacher forcing.

Every strategy turns an instance batch into *rows* (copies of instances: samples, starts,
augmentations), rolls them out in one batched loop over steps, and reports per row the record
and the summed costs; :func:`best_plans` picks each instance's best row with the evaluator.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch

from farmroute.nn.env import EDVRPEnv, Record, _Recorder, plans_from_record, replay
from farmroute.nn.instance import InstanceBatch, augmentations
from farmroute.nn.model import Cache, JPDSNet
from farmroute.plan.evaluate import evaluate
from farmroute.plan.plan import Plan
from farmroute.plan.precedence import Precedence
from farmroute.problem.task_graph import TaskGraph


@dataclass
class Rollout:
    inst: InstanceBatch  # the rows' instances
    record: Record
    logp: torch.Tensor  # (rows, T) log-probability of each action taken (0 after the end)
    costs: torch.Tensor  # (rows, 3) summed [transfer m, makespan s, fuel L]
    source: torch.Tensor  # (rows,) index of the instance each row decodes


def rollout(
    model: JPDSNet,
    inst: InstanceBatch,
    cache: Cache,
    objective: str,
    choose,
    forced: torch.Tensor | None = None,
    temperature: float = 1.0,
    no_empty_routes: torch.Tensor | None = None,
    end_after: torch.Tensor | None = None,
    need_logp: bool = True,
) -> tuple[Record, torch.Tensor]:
    """Step the environment to the end. ``choose(logp_flat, t)`` → option index per row;
    ``forced`` (rows, F) option indices override the first F choices (−1 = not forced);
    ``no_empty_routes`` (rows,) see :class:`EDVRPEnv`; ``end_after`` (rows,) hides a vehicle's
    end node until its time passes that many balanced-work references and then forces it
    (training's exploration of the split: POMO-style forced actions whose log-probabilities are
    the policy's; the restricted masks are recorded, so re-scoring stays exact)."""
    env = EDVRPEnv(inst, no_empty_routes)
    split_rows = torch.isfinite(end_after) if end_after is not None else None
    forced_steps = []
    rec = _Recorder()
    b = inst.batch_size
    h = cache.h0
    x = model.first_input().expand(b, -1)
    logps = []
    t = 0
    while not env.all_done:
        if t > env.max_steps():
            raise RuntimeError("rollout did not finish")  # pragma: no cover - guarded by the masks
        mask, legs, ctx = env.observe()
        veh = env.cur_veh
        if end_after is not None:  # the split rows: no end before the threshold, the end at it
            end_node = inst.n_vehicles + veh.clamp(min=0)
            end_ok = mask[torch.arange(b), end_node, 0]
            has_line = mask[:, 2 * inst.n_vehicles :].flatten(1).any(1)
            early = end_ok & (ctx[:, 0] < end_after) & has_line & split_rows
            mask = mask.clone()
            mask[torch.arange(b), end_node, 0] = end_ok & ~early
        h = model.gru_step(x, h)
        score = model.actor_logp if need_logp else model.actor_logits  # greedy: the argmax of the logits
        flat = score(cache, h[:, None], veh[:, None], ctx[:, None], legs[:, None], mask[:, None], temperature)[
            :, 0
        ].flatten(1)
        a = choose(flat, t)
        was_forced = torch.zeros(b, dtype=torch.bool)
        if forced is not None and t < forced.shape[1]:
            was_forced = forced[:, t] >= 0
            a = torch.where(was_forced, forced[:, t], a)
        if end_after is not None:
            end_opt = 2 * (inst.n_vehicles + veh.clamp(min=0))
            go = (ctx[:, 0] >= end_after) & mask.flatten(1).gather(1, end_opt[:, None])[:, 0]
            a = torch.where(go, end_opt, a)
            was_forced = was_forced | go
        forced_steps.append(was_forced)
        node, ent = a // 2, a % 2
        rec.before(env, mask, legs, ctx)
        if need_logp:
            logps.append(flat.gather(1, a[:, None])[:, 0].masked_fill(env.done, 0.0))
        c = env.step(node, ent)
        rec.after(node, ent, c)
        acting = torch.where(node < inst.n_vehicles, node, veh)
        x = model.action_input(cache, node, ent, acting)
        t += 1
    record = rec.record()
    record.forced = torch.stack(forced_steps, 1)
    return record, (torch.stack(logps, 1) if need_logp else torch.zeros(record.node.shape))


def greedy_choice(flat: torch.Tensor, t: int) -> torch.Tensor:
    return flat.argmax(1)


class SampleChoice:
    def __init__(self, generator: torch.Generator):
        self.generator = generator

    def __call__(self, flat: torch.Tensor, t: int) -> torch.Tensor:
        return torch.multinomial(flat.exp(), 1, generator=self.generator)[:, 0]


def _finish(inst, rec, logp, source) -> Rollout:
    return Rollout(inst=inst, record=rec, logp=logp, costs=rec.costs.sum(1), source=source)


class Greedy:
    """Greedy decoding; ``need_logp=False`` skips the log-probabilities (inference)."""

    name = "greedy"

    def __init__(self, need_logp: bool = True):
        self.need_logp = need_logp

    def run(self, model: JPDSNet, inst: InstanceBatch, objective: str, cache: Cache | None = None) -> Rollout:
        cache = cache if cache is not None else model.encode(inst, objective)
        rec, logp = rollout(model, inst, cache, objective, greedy_choice, need_logp=self.need_logp)
        return _finish(inst, rec, logp, torch.arange(inst.batch_size))


class Sampling:
    """``samples`` draws per instance at ``temperature`` from a dedicated seeded generator."""

    name = "sampling"

    def __init__(self, samples: int = 8, temperature: float = 1.0, seed: int = 0):
        self.samples, self.temperature = samples, temperature
        self.generator = torch.Generator().manual_seed(seed)

    def run(self, model, inst, objective, cache=None) -> Rollout:
        cache = cache if cache is not None else model.encode(inst, objective)
        idx = torch.arange(inst.batch_size).repeat_interleave(self.samples)
        rows, rcache = inst.index(idx), cache.index(idx)
        rec, logp = rollout(model, rows, rcache, objective, SampleChoice(self.generator), temperature=self.temperature)
        return _finish(rows, rec, logp, idx)


class MultiStart:
    """``starts`` greedy rollouts per instance with forced distinct first (line, entrance): the
    policy's vehicle choice, then its ``starts`` most likely first lines (POMO-style); the
    encoder runs once and its cache is shared."""

    name = "multistart"

    def __init__(self, starts: int = 8, need_logp: bool = True):
        self.starts, self.need_logp = starts, need_logp

    def run(self, model, inst, objective, cache=None) -> Rollout:
        cache = cache if cache is not None else model.encode(inst, objective)
        b, k = inst.batch_size, self.starts
        # the first two decisions of the greedy policy: the vehicle, then the top-k first options
        env = EDVRPEnv(inst)
        h = model.gru_step(model.first_input().expand(b, -1), cache.h0)
        mask, legs, ctx = env.observe()
        lp = model.actor_logp(cache, h[:, None], env.cur_veh[:, None], ctx[:, None], legs[:, None], mask[:, None])[
            :, 0
        ].flatten(1)
        first = lp.argmax(1)
        node = first // 2
        env.step(node, first % 2)
        h = model.gru_step(model.action_input(cache, node, first % 2, node), h)
        mask, legs, ctx = env.observe()
        lp2 = model.actor_logp(cache, h[:, None], env.cur_veh[:, None], ctx[:, None], legs[:, None], mask[:, None])[
            :, 0
        ].flatten(1)
        kk = min(k, lp2.shape[1])
        top_v, top_i = lp2.topk(kk, 1)
        top_i = torch.where(torch.isfinite(top_v), top_i, top_i[:, :1])  # fewer options than starts
        idx = torch.arange(b).repeat_interleave(kk)
        forced = torch.stack([first.repeat_interleave(kk), top_i.reshape(-1)], 1)
        rows, rcache = inst.index(idx), cache.index(idx)
        rec, logp = rollout(model, rows, rcache, objective, greedy_choice, forced=forced, need_logp=self.need_logp)
        return _finish(rows, rec, logp, idx)


class SplitSearch:
    """Greedy rollouts in which each vehicle's route ends once its time passes θ balanced-work
    references, one row per θ (the end node hidden before, forced at it): a decoding strategy
    for the makespan, where the network picks and orders the lines and the split is searched."""

    name = "split"

    def __init__(self, thresholds=(0.7, 0.8, 0.9, 1.0, 1.1, 1.2, 1.3), need_logp: bool = True):
        self.thresholds = torch.tensor(thresholds, dtype=torch.float32)
        self.need_logp = need_logp

    def run(self, model, inst, objective, cache=None) -> Rollout:
        cache = cache if cache is not None else model.encode(inst, objective)
        k = len(self.thresholds)
        idx = torch.arange(inst.batch_size).repeat_interleave(k)
        rows, rcache = inst.index(idx), cache.index(idx)
        thr = self.thresholds.repeat(inst.batch_size)
        rec, logp = rollout(
            model,
            rows,
            rcache,
            objective,
            greedy_choice,
            no_empty_routes=torch.ones(len(idx), dtype=torch.bool),
            end_after=thr,
            need_logp=self.need_logp,
        )
        return _finish(rows, rec, logp, idx)


class Augmented:
    """Test-time augmentation: ``count`` exact symmetric copies of each instance (heading
    rotations/reflections, entrance relabelling), each decoded by ``inner``."""

    name = "augmented"

    def __init__(self, inner=None, count: int = 8, seed: int = 0):
        self.inner = inner or Greedy()
        self.count = count
        self.generator = torch.Generator().manual_seed(seed)

    def run(self, model, inst, objective, cache=None) -> Rollout:
        aug = augmentations(inst, self.count, self.generator)
        r = self.inner.run(model, aug, objective)
        src = torch.arange(inst.batch_size).repeat_interleave(self.count)[r.source]
        return Rollout(inst=r.inst, record=r.record, logp=r.logp, costs=r.costs, source=src)


class TeacherForced:
    """Log-probabilities of given actions in one pass (the GRU over the whole sequence, masks
    from the replayed visit order): PPO's re-scoring."""

    name = "teacher-forced"

    def __init__(self, temperature: float = 1.0):
        self.temperature = temperature

    def score(self, model: JPDSNet, inst: InstanceBatch, cache: Cache, rec: Record):
        """(logp of the actions (B, T), entropy (B, T), value (B, T)), zero where finished."""
        hidden = model.hidden_for(cache, rec.node, rec.entrance, rec.veh_before)
        lp = model.actor_logp(cache, hidden, rec.veh_before, rec.context, rec.legs, rec.mask, self.temperature)
        flat = lp.flatten(-2)
        a = (rec.node * 2 + rec.entrance)[..., None]
        taken = flat.gather(-1, a)[..., 0]
        p = flat.exp()
        ent = -(p * flat.masked_fill(~torch.isfinite(flat), 0.0)).sum(-1)
        val = model.value(cache, hidden, rec.veh_before, rec.context, rec.mask.any(-1))
        alive = rec.alive
        return taken.masked_fill(~alive, 0.0), ent * alive, val * alive

    def __call__(self, model, inst, objective, node, entrance):
        rec = replay(inst, node, entrance)
        cache = model.encode(inst, objective)
        return self.score(model, inst, cache, rec)


def row_plans(r: Rollout, graphs: Sequence[TaskGraph]) -> list[Plan]:
    return plans_from_record(r.inst, r.record, [graphs[int(s)].n_vehicles for s in r.source])


def best_plans(r: Rollout, graphs: Sequence[TaskGraph], objective: str) -> tuple[list[Plan], np.ndarray]:
    """Each instance's best row by the evaluator (the plans, ordered for the headland
    precedence, and their objective values)."""
    plans = row_plans(r, graphs)
    best: list[Plan | None] = [None] * len(graphs)
    val = np.full(len(graphs), np.inf)
    order = [Precedence.of(g) for g in graphs]
    fixed, flipped = r.inst.fixed_line.tolist(), r.inst.flipped.tolist()
    for row, (p, s) in enumerate(zip(plans, r.source.tolist())):
        # forced first tasks (replanning) stay where they are; entrances as in the plan
        keep = frozenset(
            (j, int(e) ^ int(flipped[row][j]))
            for j, e in zip(fixed[row], r.inst.fixed_entrance[row].tolist())
            if j >= 0
        )
        p = order[s].repair(p, keep)  # the plan as it will be driven (headland rounds after their lines)
        v = evaluate(graphs[s], p, objective).objective(objective)
        if v < val[s] - 1e-9:
            best[s], val[s] = p, v
    return best, val
