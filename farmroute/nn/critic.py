"""The critic (docs/JPDS-NN.md, Architecture): its own query MLP, attention over the node
embeddings and value head, a value per step. It reads the encoder's and decoder's outputs
detached, so the value loss trains neither."""

from __future__ import annotations

import math

import torch
from torch import nn

from farmroute.nn.config import ModelConfig
from farmroute.nn.decoder import Cache
from farmroute.nn.encoder import mlp


class Critic(nn.Module):
    """V(s). The attribute names are the checkpoints' state-dict keys
    (:class:`farmroute.nn.model.JPDSNet` registers these modules under the same names)."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.cfg = cfg
        d = cfg.d_model
        self.critic_query = mlp(3 * d + cfg.n_context, d, d)
        self.critic_kv = nn.Linear(d, 2 * d, bias=False)
        self.critic_head = mlp(2 * d, d, 1)

    def forward(
        self, cache: Cache, hidden: torch.Tensor, veh: torch.Tensor, ctx: torch.Tensor, node_ok: torch.Tensor
    ) -> torch.Tensor:
        """V(s) (B, T) from the critic's own attention over the (detached) node embeddings."""
        b, t = hidden.shape[:2]
        d = self.cfg.d_model
        node = cache.node.detach()
        q = self.critic_query(
            torch.cat(
                [
                    cache.fixed.detach()[:, None].expand(b, t, d),
                    hidden.detach(),
                    cache.vehicle_of(veh).detach(),
                    ctx[..., : self.cfg.n_context],
                ],
                -1,
            )
        )
        k, v = self.critic_kv(node).chunk(2, -1)
        s = (q @ k.transpose(-1, -2)) / math.sqrt(d)
        a = torch.softmax(s.masked_fill(~node_ok, float("-inf")), -1)
        return self.critic_head(torch.cat([a @ v, q], -1)).squeeze(-1)
