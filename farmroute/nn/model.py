"""The JPDS-NN network (docs/JPDS-NN.md, Architecture), composed of its policy parts: the
encoder (:mod:`farmroute.nn.encoder`: graph encoder with edge features, vehicle encoder with
masked vehicle–field cross-attention), the decoder (:mod:`farmroute.nn.decoder`: GRU sequence
encoder, actor = attention state encoder → joint pointer over (node, entrance)) and a separate
critic (:mod:`farmroute.nn.critic`); the pre-training head is :mod:`farmroute.nn.pretrain`'s.

``JPDSNet`` registers the parts' parameters and modules as its own, under the parts' attribute
names, so the state-dict keys (and the parameters' order) are the flat ones the shipped
checkpoints have: ``node_in.0.weight``, ``seq_start``, ``critic_head.2.bias``, … The parts share
those very parameters and are reached as ``encoder``, ``decoder`` and ``critic``.

Node order [M starts | M ends | N lines].
"""

from __future__ import annotations

from typing import Any

import torch
from torch import nn

from farmroute.nn.config import ModelConfig
from farmroute.nn.critic import Critic
from farmroute.nn.decoder import Cache, Decoder
from farmroute.nn.encoder import (  # noqa: F401 - re-exported: the network's building blocks
    EDGE_FEATURES,
    EdgeBlock,
    Encoder,
    GraphLayer,
    edge_tokens,
    masked_mean_max,
    mlp,
    node_valid,
)
from farmroute.nn.instance import InstanceBatch
from farmroute.nn.pretrain import pretrain_logits

__all__ = ["Cache", "JPDSNet", "edge_tokens", "mlp", "node_valid"]


class JPDSNet(nn.Module):
    """The policy (encoder + decoder) and the critic, one module with one flat state dict."""

    def __init__(self, cfg: ModelConfig | None = None):
        super().__init__()
        cfg = cfg or ModelConfig()
        self.cfg = cfg
        # built in this order: the parameters' random initialisation follows it
        self._parts = (Encoder(cfg), Decoder(cfg), Critic(cfg))
        for part in self._parts:
            for name, p in part.named_parameters(recurse=False):
                self.register_parameter(name, p)
            for name, mod in part.named_children():
                self.add_module(name, mod)
        self.register_load_state_dict_post_hook(_share_with_parts)

    @property
    def encoder(self) -> Encoder:
        return self._parts[0]

    @property
    def decoder(self) -> Decoder:
        return self._parts[1]

    @property
    def critic(self) -> Critic:
        return self._parts[2]

    def train(self, mode: bool = True) -> JPDSNet:
        super().train(mode)
        for part in self._parts:
            part.training = mode
        return self

    # ---- encoder ----
    def encode_graph(self, inst: InstanceBatch) -> torch.Tensor:
        return self.encoder.encode_graph(inst)

    def encode(self, inst: InstanceBatch, objective: str = "distance") -> Cache:
        """Both encoders once per instance, and the decoder's keys: the cache every step reads."""
        return self.decoder.precompute(self.encoder(inst, objective))

    # ---- sequence encoder ----
    def action_input(
        self, cache: Cache, node: torch.Tensor, entrance: torch.Tensor, acting: torch.Tensor
    ) -> torch.Tensor:
        return self.decoder.action_input(cache, node, entrance, acting)

    def gru_step(self, x: torch.Tensor, h: torch.Tensor) -> torch.Tensor:
        return self.decoder.gru_step(x, h)

    def vehicle_of(self, cache: Cache, veh: torch.Tensor) -> torch.Tensor:
        return cache.vehicle_of(veh)

    def first_input(self) -> torch.Tensor:
        return self.decoder.first_input()

    def hidden_for(
        self, cache: Cache, node: torch.Tensor, entrance: torch.Tensor, veh_before: torch.Tensor
    ) -> torch.Tensor:
        return self.decoder.hidden_for(cache, node, entrance, veh_before)

    # ---- actor / critic on (B, T) ----
    def actor_logp(
        self,
        cache: Cache,
        hidden: torch.Tensor,
        veh: torch.Tensor,
        ctx: torch.Tensor,
        legs: torch.Tensor,
        mask: torch.Tensor,
        temperature: float = 1.0,
    ) -> torch.Tensor:
        """log p(node, entrance) (B, T, N', 2), −inf where invalid: :meth:`Decoder.actor_logp`."""
        return self.decoder.actor_logp(cache, hidden, veh, ctx, legs, mask, temperature)

    def actor_logits(
        self,
        cache: Cache,
        hidden: torch.Tensor,
        veh: torch.Tensor,
        ctx: torch.Tensor,
        legs: torch.Tensor,
        mask: torch.Tensor,
        temperature: float = 1.0,
    ) -> torch.Tensor:
        """The joint logits (B, T, N', 2), −inf where invalid: :meth:`Decoder.actor_logits`."""
        return self.decoder.actor_logits(cache, hidden, veh, ctx, legs, mask, temperature)

    def query_logits(
        self,
        fixed: torch.Tensor,
        hidden: torch.Tensor,
        veh: torch.Tensor,
        ctx: torch.Tensor,
        legs: torch.Tensor,
        mask: torch.Tensor,
        keys: tuple[torch.Tensor, ...],
    ) -> torch.Tensor:
        """The joint logits (N', 2) of one query of one instance: :meth:`Decoder.query_logits`."""
        return self.decoder.query_logits(fixed, hidden, veh, ctx, legs, mask, keys)

    def value(
        self, cache: Cache, hidden: torch.Tensor, veh: torch.Tensor, ctx: torch.Tensor, node_ok: torch.Tensor
    ) -> torch.Tensor:
        return self.critic(cache, hidden, veh, ctx, node_ok)

    # ---- pre-training ----
    def pretrain_logits(self, inst: InstanceBatch, proj: nn.Module, scale: float = 5.0) -> torch.Tensor:
        return pretrain_logits(self.encoder, inst, proj, scale)


def _share_with_parts(net: JPDSNet, _incompatible: Any) -> None:
    """After ``load_state_dict(assign=True)`` the network's own parameters may be new objects:
    give them to the part that holds them (the modules are shared objects already)."""
    for part in (net.encoder, net.decoder, net.critic):
        for name, _ in list(part.named_parameters(recurse=False)):
            setattr(part, name, getattr(net, name))
