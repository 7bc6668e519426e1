"""The policy's decoder (docs/JPDS-NN.md, Architecture): the sequence encoder (a GRU over the
decisions taken) and the actor (attention state encoder → joint pointer over (node, entrance)),
with the per-instance keys precomputed once into a :class:`Cache`.

Every function takes leading dims (B, T) so that the step-by-step rollout (T = 1) and the
teacher-forced re-scoring (T = whole episode, one pass) run the same code; :meth:`query_logits`
is the same arithmetic for one query of one instance (:mod:`farmroute.nn.fast`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import nn

from farmroute.nn.config import ModelConfig
from farmroute.nn.encoder import Embeddings, mlp


@dataclass
class Cache:
    """The encoder's output and the decoder's per-node keys, computed once per instance."""

    node: torch.Tensor  # (B, N', d) node embeddings, vehicle embedding added to its start/end
    veh: torch.Tensor  # (B, M, d)
    veh_table: torch.Tensor  # (B, M + 1, d): the vehicles, then the "no vehicle yet" embedding
    fixed: torch.Tensor  # (B, d) from [g_N, g_M, objective]
    glimpse_kt: torch.Tensor  # (B, H, dh, N') keys, transposed and scaled by 1/√dh
    glimpse_v: torch.Tensor  # (B, H, N', dh)
    pointer_kt: torch.Tensor  # (B, d, N') scaled by 1/√d
    entrance_kt: torch.Tensor  # (B, d, 2N') scaled by 1/√d
    h0: torch.Tensor  # (B, d) initial GRU state
    seq_node: torch.Tensor  # (B, N', d) the node's part of the GRU input projection
    seq_veh: torch.Tensor  # (B, M, d) the vehicle's part
    seq_ent: torch.Tensor  # (2, d) the entrance's part (+ bias)

    def index(self, idx: torch.Tensor) -> Cache:
        return Cache(**{k: (v if k == "seq_ent" else v.index_select(0, idx)) for k, v in self.__dict__.items()})

    def vehicle_of(self, veh: torch.Tensor) -> torch.Tensor:
        """(B, T, d): the acting vehicle's embedding, the 'select' embedding between routes."""
        return self.veh_table[torch.arange(veh.shape[0])[:, None], veh]  # −1 → the last row

    def query_keys(self, i: int = 0) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """Instance ``i``'s (glimpse_kt, glimpse_v, pointer_kt, entrance_kt), without the batch
        dimension: the ``keys`` of :meth:`Decoder.query_logits`."""
        return self.glimpse_kt[i], self.glimpse_v[i], self.pointer_kt[i], self.entrance_kt[i]


class Decoder(nn.Module):
    """Sequence encoder (GRU input projection, start input, GRU, initial state, the "no vehicle
    yet" embedding) and actor (query MLP, glimpse, pointer and entrance keys, the leg term). The
    attribute names are the checkpoints' state-dict keys (:class:`farmroute.nn.model.JPDSNet`
    registers these parameters and modules under the same names); the construction order is the
    parameters' initialisation order."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.cfg = cfg
        d = cfg.d_model
        # sequence encoder
        self.seq_in = nn.Linear(2 * d + 2, d)
        self.seq_start = nn.Parameter(torch.zeros(d))
        self.gru = nn.GRU(d, d, batch_first=True)
        self.h0 = nn.Linear(d, d)
        self.select_veh = nn.Parameter(torch.zeros(d))  # "no vehicle yet" in the query
        # actor
        self.query = mlp(3 * d + cfg.n_context, d, d)
        self.glimpse_q = nn.Linear(d, d, bias=False)
        self.glimpse_kv = nn.Linear(d, 2 * d, bias=False)
        self.glimpse_o = nn.Linear(d, d)
        self.pointer_k = nn.Linear(d, d, bias=False)
        self.entrance_emb = nn.Parameter(torch.randn(2, d) * 0.1)
        self.entrance_k = nn.Linear(2 * d, d, bias=False)
        self.local = mlp(1, cfg.local_hidden, 1)

    def precompute(self, emb: Embeddings) -> Cache:
        """The cache of the encoder's output: the glimpse, pointer and entrance keys, the GRU's
        input projections and initial state."""
        node, z = emb.node, emb.veh
        b = node.shape[0]
        d, nh = self.cfg.d_model, self.cfg.n_heads
        gk, gv = self.glimpse_kv(node).view(b, -1, 2, nh, d // nh).permute(2, 0, 3, 1, 4)
        ent = torch.cat(
            [node[:, :, None, :].expand(-1, -1, 2, -1), self.entrance_emb[None, None].expand(b, node.shape[1], 2, d)],
            -1,
        )
        rd = 1 / math.sqrt(d)
        w = self.seq_in.weight
        return Cache(
            seq_node=node @ w[:, :d].T,
            seq_veh=z @ w[:, d + 2 :].T,
            seq_ent=w[:, d : d + 2].T + self.seq_in.bias,
            node=node,
            veh=z,
            veh_table=torch.cat([z, self.select_veh.expand(b, 1, d)], 1),
            fixed=emb.fixed,
            glimpse_kt=gk.transpose(-1, -2) / math.sqrt(d // nh),
            glimpse_v=gv,
            pointer_kt=self.pointer_k(node).transpose(1, 2) * rd,
            entrance_kt=self.entrance_k(ent).flatten(1, 2).transpose(1, 2) * rd,
            h0=torch.tanh(self.h0(emb.graph)),
        )

    # ---- sequence encoder ----
    def first_input(self) -> torch.Tensor:
        """The GRU input (d,) before the first action."""
        return self.seq_start

    def action_input(
        self, cache: Cache, node: torch.Tensor, entrance: torch.Tensor, acting: torch.Tensor
    ) -> torch.Tensor:
        """GRU inputs (…, d) for actions (B, …): the linear map of [z_node, one-hot(entrance),
        z_vehicle], its three parts precomputed in the cache."""
        bi = torch.arange(node.shape[0]).view(-1, *([1] * (node.dim() - 1)))
        return cache.seq_node[bi, node] + cache.seq_ent[entrance] + cache.seq_veh[bi, acting.clamp(min=0)]

    def gru_step(self, x: torch.Tensor, h: torch.Tensor) -> torch.Tensor:
        """One GRU step (B, d) with the sequence GRU's weights (the teacher-forced pass uses the
        same module over whole sequences)."""
        g = self.gru
        return torch.gru_cell(x, h, g.weight_ih_l0, g.weight_hh_l0, g.bias_ih_l0, g.bias_hh_l0)

    def hidden_for(
        self, cache: Cache, node: torch.Tensor, entrance: torch.Tensor, veh_before: torch.Tensor
    ) -> torch.Tensor:
        """GRU states (B, T, d) the decoder had before each of the given actions (one pass)."""
        b = node.shape[0]
        acting = torch.where(node < cache.veh.shape[1], node, veh_before)
        x = self.action_input(cache, node[:, :-1], entrance[:, :-1], acting[:, :-1])
        x = torch.cat([self.seq_start.expand(b, 1, -1), x], 1)
        out, _ = self.gru(x, cache.h0[None].contiguous())
        return out

    # ---- actor ----
    def leg_term(self, legs: torch.Tensor) -> torch.Tensor:
        """The learned function of each option's scaled transfer leg, (…) for legs (…)."""
        w1, b1 = self.local[0].weight[:, 0], self.local[0].bias
        return torch.relu(legs[..., None] * w1 + b1) @ self.local[2].weight[0] + self.local[2].bias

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
        """The joint logits (B, T, N', 2), −inf where invalid (greedy decoding needs no softmax)."""
        b, t = hidden.shape[:2]
        d, nh = self.cfg.d_model, self.cfg.n_heads
        ctx = ctx[..., : self.cfg.n_context]
        q = self.query(torch.cat([cache.fixed[:, None].expand(b, t, d), hidden, cache.vehicle_of(veh), ctx], -1))
        gq = self.glimpse_q(q).view(b, t, nh, d // nh).transpose(1, 2)  # (B, H, T, dh)
        s = (gq @ cache.glimpse_kt).masked_fill(~mask.any(-1)[:, None], float("-inf"))
        g = torch.softmax(s, -1) @ cache.glimpse_v  # (B, H, T, dh)
        qh = self.glimpse_o(g.transpose(1, 2).reshape(b, t, d))
        u = self.cfg.clip_c * torch.tanh(qh @ cache.pointer_kt)  # (B, T, N')
        be = (qh @ cache.entrance_kt).view(b, t, -1, 2)
        logits = u[..., None] + be + self.leg_term(legs)
        if temperature != 1.0:
            logits = logits / temperature
        return logits.masked_fill(~mask, float("-inf"))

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
        """log p(node, entrance) (B, T, N', 2), −inf where invalid; sums to one over (N', 2)."""
        logits = self.actor_logits(cache, hidden, veh, ctx, legs, mask, temperature)
        return torch.log_softmax(logits.flatten(-2), -1).view_as(logits)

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
        """The joint logits (N', 2) for one query, −inf where invalid: the arithmetic of
        :meth:`actor_logits` at B = T = 1 in about a third of the operations. ``fixed`` (d,),
        ``hidden`` (d,), ``veh`` (d,) the acting vehicle's row of ``veh_table``, ``ctx``
        (the environment's context, read up to ``cfg.n_context``), ``legs`` (N', 2); ``keys``:
        the instance's (glimpse_kt, glimpse_v, pointer_kt, entrance_kt) from the cache, without the batch dimension
        (:meth:`Cache.query_keys`)."""
        d, nh = self.cfg.d_model, self.cfg.n_heads
        gkt, gv, pkt, ekt = keys
        q = self.query[2](torch.relu(self.query[0](torch.cat([fixed, hidden, veh, ctx[: self.cfg.n_context]]))))
        gq = self.glimpse_q(q).view(nh, 1, d // nh)
        s = (gq @ gkt).masked_fill(~mask.any(-1), float("-inf"))
        g = torch.softmax(s, -1) @ gv  # (H, 1, dh)
        qh = self.glimpse_o(g.reshape(d))
        u = self.cfg.clip_c * torch.tanh(qh @ pkt)
        be = (qh @ ekt).view(-1, 2)
        return (u[:, None] + be + self.leg_term(legs)).masked_fill(~mask, float("-inf"))
