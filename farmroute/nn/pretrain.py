"""Node-clustering pre-training of the graph encoder (docs/JPDS-NN.md, Training): for every pair
of real nodes, "same cluster?" (same plot; starts together; ends together) from the scaled cosine
similarity of projected node embeddings, binary cross-entropy."""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch
from torch import nn

from farmroute.nn.config import ModelConfig
from farmroute.nn.encoder import Encoder, mlp, node_valid
from farmroute.nn.instance import InstanceBatch

if TYPE_CHECKING:
    from farmroute.nn.model import JPDSNet


def pretrain_head(cfg: ModelConfig) -> nn.Sequential:
    """The projection of the node embeddings that pre-training trains (kept by the trainer, saved
    with the training state, not part of the network)."""
    return mlp(cfg.d_model, cfg.d_model, cfg.d_model)


def pretrain_logits(encoder: Encoder, inst: InstanceBatch, proj: nn.Module, scale: float = 5.0) -> torch.Tensor:
    """Same-cluster logits for every node pair (B, N', N'): scaled cosine similarity."""
    x = torch.nn.functional.normalize(proj(encoder.encode_graph(inst)), dim=-1)
    return scale * (x @ x.transpose(-1, -2))


def clustering_loss(logits: torch.Tensor, inst: InstanceBatch) -> torch.Tensor:
    """Binary cross-entropy of the same-cluster logits over the pairs of real, clustered nodes."""
    c = inst.cluster
    valid = node_valid(inst) & (c >= 0)
    pair = valid[:, :, None] & valid[:, None, :]
    target = (c[:, :, None] == c[:, None, :]).to(logits.dtype)
    return nn.functional.binary_cross_entropy_with_logits(logits[pair], target[pair])


def pretrain_step(model: JPDSNet, proj: nn.Module, opt: torch.optim.Optimizer, inst: InstanceBatch) -> float:
    """One pre-training step on a batch; the loss."""
    loss = clustering_loss(model.pretrain_logits(inst, proj), inst)
    opt.zero_grad()
    loss.backward()
    nn.utils.clip_grad_norm_(model.parameters(), 1.0)
    opt.step()
    return loss.item()
