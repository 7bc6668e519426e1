"""The policy's encoder (docs/JPDS-NN.md, Architecture): the graph encoder with edge features
(``EdgeBlock``, ``GraphLayer``), the vehicle encoder with masked vehicle–field cross-attention and
the instance context, run once per instance into :class:`Embeddings`.

Node order [M starts | M ends | N lines].
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import nn

from farmroute.nn.config import OBJECTIVE_INDEX, ModelConfig
from farmroute.nn.instance import InstanceBatch


def mlp(d_in: int, d_hidden: int, d_out: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(d_in, d_hidden), nn.ReLU(), nn.Linear(d_hidden, d_out))


def node_valid(inst: InstanceBatch) -> torch.Tensor:
    return torch.cat([inst.veh_mask, inst.veh_mask, inst.line_mask], 1)


EDGE_FEATURES = 11
NODE_TYPES = 4  # start, end, line, headland round (checkpoints with 3 read the round as a line)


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
class Embeddings:
    """The encoder's output for a batch of instances."""

    node: torch.Tensor  # (B, N', d) node embeddings, the vehicle's embedding added to its start/end
    veh: torch.Tensor  # (B, M, d) vehicle embeddings
    fixed: torch.Tensor  # (B, d) the instance context from [g_N, g_M, objective]
    graph: torch.Tensor  # (B, d) the graph summary g_N


class Encoder(nn.Module):
    """Graph encoder (node input, edge block, graph layers, readout g_N), vehicle encoder
    (vehicle layers, cross-attention, readout g_M) and the instance context. The attribute names
    are the checkpoints' state-dict keys (:class:`farmroute.nn.model.JPDSNet` registers these
    modules under the same names); the construction order is the parameters' initialisation order."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.cfg = cfg
        d, h = cfg.d_model, cfg.n_heads
        # graph encoder
        self.node_in = mlp(3, d, d)
        self.node_type = nn.Embedding(NODE_TYPES, d)  # start, end, line, headland round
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

    def graph_parameters(self) -> list[nn.Parameter]:
        """The graph encoder's parameters (node input, edge block, graph layers): what PPO keeps
        frozen at first and node-clustering pre-training trains."""
        return [p for mod in (self.node_in, self.node_type, self.edge_block, self.layers) for p in mod.parameters()]

    def encode_graph(self, inst: InstanceBatch) -> torch.Tensor:
        """The node embeddings (B, N', d) of the graph layers."""
        b, m = inst.batch_size, inst.n_vehicles
        feat = torch.cat([inst.line_feat.new_zeros((b, 2 * m, 3)), inst.line_feat], 1)
        ends = torch.cat([torch.zeros(m, dtype=torch.long), torch.ones(m, dtype=torch.long)])
        types = torch.cat([ends.expand(b, 2 * m), 2 + inst.task_kind], 1)  # the task kind: a node feature
        x = self.node_in(feat) + self.node_type(types)
        tok, _, adj = edge_tokens(inst)
        f = self.edge_block(tok)
        for layer in self.layers:
            x = layer(x, f, adj)
        return x

    def encode_vehicles(self, inst: InstanceBatch, x: torch.Tensor) -> torch.Tensor:
        """The vehicle embeddings (B, M, d): vehicle k sees the line nodes and only its own start
        and end node."""
        b, m, n = inst.batch_size, inst.n_vehicles, inst.n_lines
        z = self.veh_in(inst.veh_feat)
        for layer in self.veh_layers:
            z = layer(z, src_key_padding_mask=~inst.veh_mask)
        allowed = torch.zeros((b, m, 2 * m + n), dtype=torch.bool)
        allowed[:, :, 2 * m :] = inst.line_mask[:, None, :]
        eye = torch.eye(m, dtype=torch.bool)[None]
        allowed[:, :, :m] = eye
        allowed[:, :, m : 2 * m] = eye
        attn_mask = (~allowed).repeat_interleave(self.cfg.n_heads, 0)
        c, _ = self.cross(z, x, x, attn_mask=attn_mask, need_weights=False)
        return self.cross_ln(z + c)

    def forward(self, inst: InstanceBatch, objective: str = "distance") -> Embeddings:
        b, n, d = inst.batch_size, inst.n_lines, self.cfg.d_model
        x = self.encode_graph(inst)
        g_n = self.readout_n(masked_mean_max(x, node_valid(inst)))
        z = self.encode_vehicles(inst, x)
        g_m = self.readout_m(masked_mean_max(z, inst.veh_mask))
        obj = self.objective.weight[OBJECTIVE_INDEX[objective]] if self.cfg.objective_conditioned else torch.zeros(d)
        fixed = self.fixed(torch.cat([g_n, g_m, obj.expand(b, d)], -1))
        node = x + torch.cat([z, z, x.new_zeros((b, n, d))], 1)
        return Embeddings(node=node, veh=z, fixed=fixed, graph=g_n)
