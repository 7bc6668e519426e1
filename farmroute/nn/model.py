"""The JPDS-NN network: graph encoder with edge features, vehicle encoder with masked
vehicle–field cross-attention, GRU sequence encoder, actor (attention state encoder → joint
pointer over (node, entrance)) and a separate critic.

Node order [M starts | M ends | N lines]. Every decoder function takes leading dims (B, T) so that
the step-by-step rollout (T = 1) and the teacher-forced re-scoring (T = whole episode, one pass)
run the same code.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import nn

from farmroute.nn.config import N_CONTEXT, OBJECTIVE_INDEX, ModelConfig
from farmroute.nn.instance import InstanceBatch


def mlp(d_in: int, d_hidden: int, d_out: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(d_in, d_hidden), nn.ReLU(), nn.Linear(d_hidden, d_out))


def node_valid(inst: InstanceBatch) -> torch.Tensor:
    return torch.cat([inst.veh_mask, inst.veh_mask, inst.line_mask], 1)


EDGE_FEATURES = 11


def edge_tokens(inst: InstanceBatch) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Per ordered node pair (i, j): the 4 entrance-pair tokens f_ij[a, b] and f_ji[b, a] (the 2×2
    distance block flattened; a start or end is a point, its two rows/columns are equal), the
    flags has_ij, has_ji and min f_ij — (B, N', N', 11); the edge existence ``has`` (B, N', N');
    the attention adjacency (an edge either way, or self)."""
    b, m, n = inst.batch_size, inst.n_vehicles, inst.n_lines
    nn_ = 2 * m + n
    F = inst.D.new_zeros((b, nn_, nn_, 2, 2))
    has = torch.zeros((b, nn_, nn_), dtype=torch.bool)
    lm, vm = inst.line_mask, inst.veh_mask
    F[:, 2 * m :, 2 * m :] = inst.D
    has[:, 2 * m :, 2 * m :] = lm[:, :, None] & lm[:, None, :]
    F[:, :m, 2 * m :] = inst.O[:, :, :, None, :].expand(b, m, n, 2, 2)  # start k → line j
    has[:, :m, 2 * m :] = vm[:, :, None] & lm[:, None, :]
    F[:, 2 * m :, m : 2 * m] = inst.E.transpose(1, 2)[..., None].expand(b, n, m, 2, 2)  # line i → end k
    has[:, 2 * m :, m : 2 * m] = lm[:, :, None] & vm[:, None, :]
    f = F.reshape(b, nn_, nn_, 4)
    ft = F.transpose(1, 2).transpose(-1, -2).reshape(b, nn_, nn_, 4)  # f_ji[b, a] at [i, j, a, b]
    hf = has.to(F.dtype)
    tok = torch.cat([f, ft, hf[..., None], hf.transpose(1, 2)[..., None], f.amin(-1, keepdim=True)], -1)
    valid = node_valid(inst)
    eye = torch.eye(nn_, dtype=torch.bool)[None]
    adj = (has | has.transpose(1, 2)) & valid[:, None, :] | eye
    return tok, has, adj


class EdgeBlock(nn.Module):
    """The edge-correlation block: the 4 entrance-pair tokens of an edge (its 2×2 distance block
    both ways, existence flags, the block's minimum) mixed jointly by an MLP with a LayerNorm, to
    ``edge_dim``. The paper attends over the set of edges (O(N⁴)); attention over each edge's 4
    tokens cost ~150 ms at N = 300 on one core (measured) against ~5 ms for this token-mixing MLP,
    which correlates the same four values."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.mix = mlp(EDGE_FEATURES, 4 * cfg.edge_dim, cfg.edge_dim)
        self.ln = nn.LayerNorm(cfg.edge_dim)

    def forward(self, tok: torch.Tensor) -> torch.Tensor:
        return self.ln(self.mix(tok))


class GraphLayer(nn.Module):
    """A dense TransformerConv layer (edge embeddings added to keys and values) with the edge
    term factorised: q·(k + W_k f) = q·k + (W_kᵀ q)·f, Σα(v + W_v f) = Σαv + W_v Σαf."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        d, h, de = cfg.d_model, cfg.n_heads, cfg.edge_dim
        self.h, self.dh = h, d // h
        self.qkv = nn.Linear(d, 3 * d)
        self.edge_k = nn.Parameter(torch.randn(h, self.dh, de) / math.sqrt(self.dh))
        self.edge_v = nn.Parameter(torch.randn(h, de, self.dh) / math.sqrt(de))
        self.out = nn.Linear(d, d)
        self.ln1, self.ln2 = nn.LayerNorm(d), nn.LayerNorm(d)
        self.ffn = mlp(d, cfg.ffn_dim, d)
        self.drop = nn.Dropout(cfg.dropout)

    def forward(self, x: torch.Tensor, f: torch.Tensor, adj: torch.Tensor) -> torch.Tensor:
        b, n, d = x.shape
        q, k, v = self.qkv(x).view(b, n, 3, self.h, self.dh).permute(2, 0, 3, 1, 4)  # (B, H, N, dh)
        s = q @ k.transpose(-1, -2)
        qe = torch.einsum("bhid,hde->bihe", q, self.edge_k)  # (B, N, H, de)
        s = s + (qe @ f.transpose(-1, -2)).transpose(1, 2)  # (B, N, H, N) → (B, H, N, N)
        s = (s / math.sqrt(self.dh)).masked_fill(~adj[:, None], float("-inf"))
        a = self.drop(torch.softmax(s, -1))
        af = a.transpose(1, 2) @ f  # (B, N, H, de)
        o = a @ v + torch.einsum("bihe,hed->bhid", af, self.edge_v)
        x = self.ln1(x + self.drop(self.out(o.transpose(1, 2).reshape(b, n, d))))
        return self.ln2(x + self.drop(self.ffn(x)))


def masked_mean_max(x: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    w = valid.to(x.dtype)[..., None]
    mean = (x * w).sum(1) / w.sum(1).clamp(min=1)
    mx = x.masked_fill(~valid[..., None], float("-inf")).amax(1)
    return torch.cat([mean, mx], -1)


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


class JPDSNet(nn.Module):
    def __init__(self, cfg: ModelConfig | None = None):
        super().__init__()
        cfg = cfg or ModelConfig()
        self.cfg = cfg
        d, h = cfg.d_model, cfg.n_heads
        # graph encoder
        self.node_in = mlp(3, d, d)
        self.node_type = nn.Embedding(3, d)  # start, end, line
        self.edge_block = EdgeBlock(cfg)
        self.layers = nn.ModuleList(GraphLayer(cfg) for _ in range(cfg.n_layers))
        self.readout_n = mlp(2 * d, d, d)
        # vehicle encoder
        self.veh_in = mlp(4, d, d)
        self.veh_layers = nn.ModuleList(
            nn.TransformerEncoderLayer(d, h, cfg.ffn_dim, cfg.dropout, batch_first=True)
            for _ in range(cfg.vehicle_layers)
        )
        self.cross = nn.MultiheadAttention(d, h, dropout=cfg.dropout, batch_first=True)
        self.cross_ln = nn.LayerNorm(d)
        self.readout_m = mlp(2 * d, d, d)
        self.objective = nn.Embedding(len(OBJECTIVE_INDEX), d)
        self.fixed = nn.Linear(3 * d, d)
        # sequence encoder
        self.seq_in = nn.Linear(2 * d + 2, d)
        self.seq_start = nn.Parameter(torch.zeros(d))
        self.gru = nn.GRU(d, d, batch_first=True)
        self.h0 = nn.Linear(d, d)
        self.select_veh = nn.Parameter(torch.zeros(d))  # "no vehicle yet" in the query
        # actor
        self.query = mlp(3 * d + N_CONTEXT, d, d)
        self.glimpse_q = nn.Linear(d, d, bias=False)
        self.glimpse_kv = nn.Linear(d, 2 * d, bias=False)
        self.glimpse_o = nn.Linear(d, d)
        self.pointer_k = nn.Linear(d, d, bias=False)
        self.entrance_emb = nn.Parameter(torch.randn(2, d) * 0.1)
        self.entrance_k = nn.Linear(2 * d, d, bias=False)
        self.local = mlp(1, cfg.local_hidden, 1)
        # critic (own parameters, reads detached embeddings)
        self.critic_query = mlp(3 * d + N_CONTEXT, d, d)
        self.critic_kv = nn.Linear(d, 2 * d, bias=False)
        self.critic_head = mlp(2 * d, d, 1)

    # ---- encoder ----
    def encode_graph(self, inst: InstanceBatch) -> torch.Tensor:
        b, m, n = inst.batch_size, inst.n_vehicles, inst.n_lines
        feat = torch.cat([inst.line_feat.new_zeros((b, 2 * m, 3)), inst.line_feat], 1)
        types = torch.cat(
            [torch.zeros(m, dtype=torch.long), torch.ones(m, dtype=torch.long), torch.full((n,), 2, dtype=torch.long)]
        )
        x = self.node_in(feat) + self.node_type(types)[None]
        tok, _, adj = edge_tokens(inst)
        f = self.edge_block(tok)
        for layer in self.layers:
            x = layer(x, f, adj)
        return x

    def encode(self, inst: InstanceBatch, objective: str = "distance") -> Cache:
        b, m, n = inst.batch_size, inst.n_vehicles, inst.n_lines
        d, nh = self.cfg.d_model, self.cfg.n_heads
        x = self.encode_graph(inst)
        valid = node_valid(inst)
        g_n = self.readout_n(masked_mean_max(x, valid))
        z = self.veh_in(inst.veh_feat)
        for layer in self.veh_layers:
            z = layer(z, src_key_padding_mask=~inst.veh_mask)
        # vehicle k sees the line nodes and only its own start and end node
        allowed = torch.zeros((b, m, 2 * m + n), dtype=torch.bool)
        allowed[:, :, 2 * m :] = inst.line_mask[:, None, :]
        eye = torch.eye(m, dtype=torch.bool)[None]
        allowed[:, :, :m] = eye
        allowed[:, :, m : 2 * m] = eye
        attn_mask = (~allowed).repeat_interleave(nh, 0)
        c, _ = self.cross(z, x, x, attn_mask=attn_mask, need_weights=False)
        z = self.cross_ln(z + c)
        g_m = self.readout_m(masked_mean_max(z, inst.veh_mask))
        obj = self.objective.weight[OBJECTIVE_INDEX[objective]] if self.cfg.objective_conditioned else torch.zeros(d)
        fixed = self.fixed(torch.cat([g_n, g_m, obj.expand(b, d)], -1))
        node = x + torch.cat([z, z, x.new_zeros((b, n, d))], 1)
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
            fixed=fixed,
            glimpse_kt=gk.transpose(-1, -2) / math.sqrt(d // nh),
            glimpse_v=gv,
            pointer_kt=self.pointer_k(node).transpose(1, 2) * rd,
            entrance_kt=self.entrance_k(ent).flatten(1, 2).transpose(1, 2) * rd,
            h0=torch.tanh(self.h0(g_n)),
        )

    # ---- sequence encoder ----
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

    def vehicle_of(self, cache: Cache, veh: torch.Tensor) -> torch.Tensor:
        """(B, T, d): the acting vehicle's embedding, the 'select' embedding between routes."""
        return cache.veh_table[torch.arange(veh.shape[0])[:, None], veh]  # −1 → the last row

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
        """log p(node, entrance) (B, T, N', 2), −inf where invalid; sums to one over (N', 2)."""
        logits = self.actor_logits(cache, hidden, veh, ctx, legs, mask, temperature)
        return torch.log_softmax(logits.flatten(-2), -1).view_as(logits)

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
        q = self.query(torch.cat([cache.fixed[:, None].expand(b, t, d), hidden, self.vehicle_of(cache, veh), ctx], -1))
        gq = self.glimpse_q(q).view(b, t, nh, d // nh).transpose(1, 2)  # (B, H, T, dh)
        s = (gq @ cache.glimpse_kt).masked_fill(~mask.any(-1)[:, None], float("-inf"))
        g = torch.softmax(s, -1) @ cache.glimpse_v  # (B, H, T, dh)
        qh = self.glimpse_o(g.transpose(1, 2).reshape(b, t, d))
        u = self.cfg.clip_c * torch.tanh(qh @ cache.pointer_kt)  # (B, T, N')
        be = (qh @ cache.entrance_kt).view(b, t, -1, 2)
        w1, b1 = self.local[0].weight[:, 0], self.local[0].bias
        loc = torch.relu(legs[..., None] * w1 + b1) @ self.local[2].weight[0] + self.local[2].bias
        logits = u[..., None] + be + loc
        if temperature != 1.0:
            logits = logits / temperature
        return logits.masked_fill(~mask, float("-inf"))

    def value(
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
                    self.vehicle_of(cache, veh).detach(),
                    ctx,
                ],
                -1,
            )
        )
        k, v = self.critic_kv(node).chunk(2, -1)
        s = (q @ k.transpose(-1, -2)) / math.sqrt(d)
        a = torch.softmax(s.masked_fill(~node_ok, float("-inf")), -1)
        return self.critic_head(torch.cat([a @ v, q], -1)).squeeze(-1)

    # ---- one query of one instance (the one-instance greedy decoder, farmroute.nn.fast) ----
    def first_input(self) -> torch.Tensor:
        """The GRU input (d,) before the first action."""
        return self.seq_start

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
        (N_CONTEXT,), ``legs`` (N', 2); ``keys``: the instance's (glimpse_kt, glimpse_v,
        pointer_kt, entrance_kt) from the cache, without the batch dimension."""
        d, nh = self.cfg.d_model, self.cfg.n_heads
        gkt, gv, pkt, ekt = keys
        q = self.query[2](torch.relu(self.query[0](torch.cat([fixed, hidden, veh, ctx]))))
        gq = self.glimpse_q(q).view(nh, 1, d // nh)
        s = (gq @ gkt).masked_fill(~mask.any(-1), float("-inf"))
        g = torch.softmax(s, -1) @ gv  # (H, 1, dh)
        qh = self.glimpse_o(g.reshape(d))
        u = self.cfg.clip_c * torch.tanh(qh @ pkt)
        be = (qh @ ekt).view(-1, 2)
        w1, b1 = self.local[0].weight[:, 0], self.local[0].bias
        local = torch.relu(legs[..., None] * w1 + b1) @ self.local[2].weight[0] + self.local[2].bias
        return (u[:, None] + be + local).masked_fill(~mask, float("-inf"))

    # ---- teacher forcing ----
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

    def pretrain_logits(self, inst: InstanceBatch, proj: nn.Module, scale: float = 5.0) -> torch.Tensor:
        """Same-cluster logits for every node pair (B, N', N'): scaled cosine similarity."""
        x = torch.nn.functional.normalize(proj(self.encode_graph(inst)), dim=-1)
        return scale * (x @ x.transpose(-1, -2))
