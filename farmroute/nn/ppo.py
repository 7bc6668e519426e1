"""One PPO step of JPDS-NN (docs/JPDS-NN.md, Training): rollouts in groups under ``no_grad``
(with the exploration of the split), the group baseline blended with the critic's GAE, inner
epochs of ONE teacher-forced re-scoring pass each, the KL after the update and the KL-adapted
learning rate.

The functions take the network, its optimiser, the :class:`farmroute.nn.train.TrainConfig` and
the sampling generator; the trainer (:class:`farmroute.nn.train.Trainer`) draws the batch and
keeps the counters.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch
from torch import nn

from farmroute.nn.config import OBJECTIVE_INDEX
from farmroute.nn.decode import SampleChoice, TeacherForced, rollout
from farmroute.nn.env import Record
from farmroute.nn.instance import InstanceBatch
from farmroute.nn.model import JPDSNet
from farmroute.plan.objective import Objective

if TYPE_CHECKING:
    from farmroute.nn.train import TrainConfig


def ppo_step(
    model: JPDSNet,
    opt: torch.optim.Optimizer,
    cfg: TrainConfig,
    inst: InstanceBatch,
    objective: str,
    temperature: float,
    distance_bonus: float,
    gen: torch.Generator,
    freeze_encoder: bool,
) -> dict:
    """Sample ``cfg.group`` rollouts per instance of ``inst``, update ``model`` over
    ``cfg.ppo_epochs`` inner epochs; the statistics (loss, entropy, value_loss, kl, train_cost).
    ``freeze_encoder``: the graph encoder takes no update in this step."""
    idx = torch.arange(inst.batch_size).repeat_interleave(cfg.group)
    rows = inst.index(idx)
    rec, logp_old = sample_rollouts(model, cfg, inst, rows, idx, objective, temperature, gen)
    tot_obj, adv_group, rewards, returns = group_costs(
        rec, cfg.group, OBJECTIVE_INDEX[objective], distance_bonus, cfg.gamma
    )
    tf = TeacherForced(temperature)
    if freeze_encoder:
        for p in model.encoder.graph_parameters():
            p.requires_grad_(False)
    stats: dict = {}
    adv = None
    for _ in range(cfg.ppo_epochs):
        logp, ent, val = tf.score(model, rows, model.encode(inst, objective).index(idx), rec)
        if adv is None:
            adv = advantages(cfg, adv_group, rewards, val, rec.alive)
        loss, ent_m, vloss = ppo_loss(cfg, rec, logp, logp_old, adv, ent, val, returns)
        opt.zero_grad()
        loss.backward()
        nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_norm)
        opt.step()
        stats = {"loss": loss.item(), "entropy": ent_m.item(), "value_loss": vloss.item()}
    for p in model.encoder.graph_parameters():
        p.requires_grad_(True)
    stats["kl"] = policy_kl(model, tf, inst, rows, idx, objective, rec, logp_old)
    stats["train_cost"] = float(tot_obj.mean())
    return stats


def sample_rollouts(
    model: JPDSNet,
    cfg: TrainConfig,
    inst: InstanceBatch,
    rows: InstanceBatch,
    idx: torch.Tensor,
    objective: str,
    temperature: float,
    gen: torch.Generator,
) -> tuple[Record, torch.Tensor]:
    """The rollouts of ``rows`` (the instances repeated in groups) sampled without gradients:
    in the last ``no_empty_share`` of each group no vehicle ends its route before its first line,
    for time in the last ``split_share`` the end node is forced after a random time."""
    g = cfg.group
    with torch.no_grad():
        cache = model.encode(inst, objective)
        pos = torch.arange(rows.batch_size) % g
        no_empty = pos >= g - round(cfg.no_empty_share * g)
        end_after = None
        if Objective.of(objective) is Objective.TIME:
            split = pos >= g - round(cfg.split_share * g)
            thr = cfg.split_low + (cfg.split_high - cfg.split_low) * torch.rand(rows.batch_size, generator=gen)
            end_after = torch.where(split, thr, torch.inf).to(torch.float32)
        return rollout(
            model,
            rows,
            cache.index(idx),
            objective,
            SampleChoice(gen),
            temperature=temperature,
            no_empty_routes=no_empty,
            end_after=end_after,
        )


def advantages(
    cfg: TrainConfig, adv_group: torch.Tensor, rewards: torch.Tensor, val: torch.Tensor, alive: torch.Tensor
) -> torch.Tensor:
    """The normalised advantages (R, T): the group baseline blended with the critic's GAE."""
    with torch.no_grad():
        gae_ = gae(rewards, val.detach(), alive, cfg.gamma, cfg.gae_lambda)
        adv = cfg.group_weight * adv_group[:, None] * alive + (1 - cfg.group_weight) * gae_
        a_alive = adv[alive]
        return (adv - a_alive.mean()) / (a_alive.std() + 1e-8) * alive


def ppo_loss(
    cfg: TrainConfig,
    rec: Record,
    logp: torch.Tensor,
    logp_old: torch.Tensor,
    adv: torch.Tensor,
    ent: torch.Tensor,
    val: torch.Tensor,
    returns: torch.Tensor,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(loss, mean entropy, value loss): the clipped surrogate, the value loss, the entropy bonus."""
    alive = rec.alive
    ratio = torch.exp((logp - logp_old) * alive)
    # forced actions (exploration of the split) carry no policy gradient: the policy did not
    # choose them; the rest of their episode does
    chosen = alive & ~rec.forced if rec.forced is not None else alive
    pg = -torch.minimum(ratio * adv, ratio.clamp(1 - cfg.clip, 1 + cfg.clip) * adv)[chosen].mean()
    vloss = ((val - returns) ** 2)[alive].mean()
    ent_m = ent[alive].mean()
    return pg + cfg.value_coef * vloss - cfg.entropy_coef * ent_m, ent_m, vloss


def policy_kl(
    model: JPDSNet,
    tf: TeacherForced,
    inst: InstanceBatch,
    rows: InstanceBatch,
    idx: torch.Tensor,
    objective: str,
    rec: Record,
    logp_old: torch.Tensor,
) -> float:
    """The KL of the policy after all inner epochs, over the steps with a real choice."""
    with torch.no_grad():
        logp_new, _, _ = tf.score(model, rows, model.encode(inst, objective).index(idx), rec)
        real = rec.alive & (rec.mask.flatten(-2).sum(-1) > 1)
        return float((logp_old - logp_new)[real].mean()) if bool(real.any()) else 0.0


def adapt_lr(opt: torch.optim.Optimizer, lr: float, kl: float, cfg: TrainConfig) -> float:
    """The KL-adapted learning rate, set on the optimiser."""
    if kl > 2 * cfg.kl_target:
        lr = max(cfg.lr_min, lr / 1.5)
    elif kl < cfg.kl_target / 2:
        lr = min(cfg.lr_max, lr * 1.5)
    for grp in opt.param_groups:
        grp["lr"] = lr
    return lr


def group_costs(
    rec: Record, g: int, oi: int, w: float, gamma: float
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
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
    returns = torch.flip(torch.cumsum(torch.flip(rewards, [1]), 1), [1]) if gamma == 1.0 else discounted(rewards, gamma)
    return tot_obj, adv_group, rewards, returns


def discounted(rewards: torch.Tensor, gamma: float) -> torch.Tensor:
    out = torch.zeros_like(rewards)
    run = torch.zeros(rewards.shape[0])
    for t in range(rewards.shape[1] - 1, -1, -1):
        run = rewards[:, t] + gamma * run
        out[:, t] = run
    return out


def gae(rewards: torch.Tensor, values: torch.Tensor, alive: torch.Tensor, gamma: float, lam: float) -> torch.Tensor:
    """Generalised advantage estimates (R, T); the value after the last alive step is 0."""
    nxt = torch.cat([values[:, 1:] * alive[:, 1:], torch.zeros_like(values[:, :1])], 1)
    delta = (rewards + gamma * nxt - values) * alive
    out = torch.zeros_like(delta)
    run = torch.zeros(delta.shape[0])
    for t in range(delta.shape[1] - 1, -1, -1):
        run = delta[:, t] + gamma * lam * run * alive[:, t]
        out[:, t] = run
    return out
