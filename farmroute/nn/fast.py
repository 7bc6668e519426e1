"""Greedy decoding of one instance with the control state in Python scalars.

The batched environment (:mod:`farmroute.nn.env`) keeps every piece of state as a (B, …) tensor
and spends ~100 small tensor operations per step on it; for one instance most of them are
bookkeeping that Python does in nanoseconds. Here the state (vehicle, location, times, unused
vehicles) is plain Python, the mask is one (N', 2) tensor updated in place, the legs of the
current location are a view into the instance's table, and the actor is the network's own
weights applied to one query — the same arithmetic as :meth:`JPDSNet.actor_logits` (tested
step by step against it), about a third of the operations.

Same MDP as the environment: between routes an unused vehicle's start node; inside a route a
(line, entrance) or the vehicle's own end node, which the last vehicle may not take while lines
remain; the last line closes the route; a vehicle with a forced first task (replanning) takes it
first and nobody else may take that line.
"""

from __future__ import annotations

import torch

from farmroute.nn.instance import InstanceBatch
from farmroute.nn.model import Cache, JPDSNet
from farmroute.plan.plan import Plan


def greedy_plan(model: JPDSNet, inst: InstanceBatch, cache: Cache, trace: list | None = None) -> Plan:
    """The greedy plan of a batch of one instance. ``trace``: if a list, each step's
    (logits (N', 2), vehicle, context, legs, mask, node, entrance) is appended (for tests)."""
    if inst.batch_size != 1:
        raise ValueError("greedy_plan decodes one instance (use decode.Greedy for batches)")
    m, n = inst.n_vehicles, inst.n_lines
    nodes = 2 * m + n
    d, nh = model.cfg.d_model, model.cfg.n_heads
    vm = inst.veh_mask[0].tolist()
    m_real = sum(vm)
    lm = inst.line_mask[0]
    # tables: legs from every location [lines (by exit) | start points], in float32 for the
    # network and float64 for the clock, exactly as the environment forms them
    D32, O32 = inst.D[0], inst.O[0]
    E32 = inst.E[0].numpy()  # scalars: numpy indexing is ~20× cheaper than a tensor's
    D64, O64, E64 = inst.D_m[0].numpy(), inst.O_m[0].numpy(), inst.E_m[0].numpy()
    length = inst.length_m[0].tolist()
    vf, vw = inst.transfer_speed_mps[0], inst.work_speed_mps[0]
    inv_vf, inv_vw = (1 / vf).tolist(), (1 / vw).tolist()
    work_total = float((inst.length_m[0] * lm).sum())
    inv_work = 1 / max(work_total, 1e-9)
    mean_vw = float((vw * inst.veh_mask[0]).sum()) / m_real
    inv_tref = 1 / max(work_total / mean_vw / m_real, 1.0)
    inv_nveh = 1 / m_real
    fixed_line = inst.fixed_line[0].tolist()
    fixed_ent = inst.fixed_entrance[0].tolist()
    owner = [-1] * n
    for k, j in enumerate(fixed_line):
        if j >= 0:
            owner[j] = k
    flipped = inst.flipped[0].tolist()

    # the actor's weights, and per-instance keys from the cache
    q1, q2 = model.query[0], model.query[2]
    fixed = cache.fixed[0]
    gkt, gv = cache.glimpse_kt[0], cache.glimpse_v[0]  # (H, dh, N'), (H, N', dh)
    pkt, ekt = cache.pointer_kt[0], cache.entrance_kt[0]  # (d, N'), (d, 2N')
    veh_table = cache.veh_table[0]
    w1, b1 = model.local[0].weight[:, 0], model.local[0].bias
    w2, b2 = model.local[2].weight[0], model.local[2].bias
    clip_c = model.cfg.clip_c
    seq_node, seq_veh, seq_ent = cache.seq_node[0], cache.seq_veh[0], cache.seq_ent

    free = [bool(x) for x in lm.tolist()]
    n_free = sum(free)
    unused = list(vm)
    veh_time = [0.0] * m
    max_time = 0.0
    remaining = work_total
    # the mask between routes (unused start nodes) and inside a route (free lines both ways +
    # the own end node), kept up to date in place
    between = torch.zeros((nodes, 2), dtype=torch.bool)
    between[:m, 0] = inst.veh_mask[0]
    inside = torch.zeros((nodes, 2), dtype=torch.bool)
    inside[2 * m:] = lm[:, None]
    reserved = [j for j in range(n) if owner[j] >= 0]
    legs = torch.zeros((nodes, 2))
    routes: list[list[tuple[int, int]]] = [[] for _ in range(m_real)]
    h = cache.h0[0]
    x = model.seq_start
    cur, loc, ex = -1, -1, 0  # loc: a line, or n + k at vehicle k's start
    while n_free > 0:
        if cur < 0:
            mask = between
            legs.zero_()
            back = 0.0
            ctx = (0.0, max_time * inv_tref, remaining * inv_work, sum(unused) * inv_nveh, 0.0, 0.0)
        else:
            if loc >= n:
                lines_leg, back_t = O32[cur], 0.0
            else:
                lines_leg, back_t = D32[loc, :, ex], E32[cur, loc, ex]
            back = float(back_t)
            legs[2 * m:] = lines_leg
            legs[m + cur, 0] = back
            fl = fixed_line[cur]
            if loc >= n and fl >= 0 and free[fl]:  # the forced first task, only that
                mask = torch.zeros((nodes, 2), dtype=torch.bool)
                mask[2 * m + fl, fixed_ent[cur]] = True
            else:
                mask = inside
                if reserved:  # lines forced on other vehicles wait for them
                    mask = inside.clone()
                    for j in reserved:
                        if owner[j] != cur:
                            mask[2 * m + j] = False
            ctx = (veh_time[cur] * inv_tref, max_time * inv_tref, remaining * inv_work, sum(unused) * inv_nveh,
                   1.0, back)
        h = model.gru_step(x[None], h[None])[0]
        ctx_t = torch.tensor(ctx, dtype=torch.float32)  # the same rounding as float64 → float32
        q = q2(torch.relu(q1(torch.cat([fixed, h, veh_table[cur if cur >= 0 else m], ctx_t]))))
        gq = model.glimpse_q(q).view(nh, 1, d // nh)
        s = (gq @ gkt).masked_fill(~mask.any(-1), float("-inf"))
        g = torch.softmax(s, -1) @ gv  # (H, 1, dh)
        qh = model.glimpse_o(g.reshape(d))
        u = clip_c * torch.tanh(qh @ pkt)
        be = (qh @ ekt).view(nodes, 2)
        local = torch.relu(legs[..., None] * w1 + b1) @ w2 + b2
        logits = (u[:, None] + be + local).masked_fill(~mask, float("-inf"))
        a = int(logits.view(-1).argmax())
        node, ent = a // 2, a % 2
        if trace is not None:
            trace.append((logits.clone(), cur, ctx_t, legs.clone(), mask.clone(), node, ent))
        acting = node if node < m else cur
        if node < m:  # a vehicle sets off
            cur, loc, ex = node, n + node, 0
            unused[node] = False
            between[node, 0] = False
            inside[m + node, 0] = any(unused)
        elif node >= 2 * m:  # a line
            j = node - 2 * m
            leg = float(O64[cur, j, ent] if loc >= n else D64[loc, j, ex, ent])
            free[j] = False
            n_free -= 1
            inside[node] = False
            if owner[j] >= 0:
                reserved.remove(j)
            routes[cur].append((j, ent ^ int(flipped[j])))
            loc, ex = j, 1 - ent
            if n_free == 0:  # the last line closes the route
                leg = leg + float(E64[cur, j, ex])
            dt = leg * inv_vf[cur] + length[j] * inv_vw[cur]
            veh_time[cur] = veh_time[cur] + dt
            max_time = max(max_time, veh_time[cur])
            remaining = remaining - length[j]
        else:  # the vehicle's end node
            leg = float(E64[cur, loc, ex]) if loc < n else 0.0
            veh_time[cur] = veh_time[cur] + leg * inv_vf[cur]
            max_time = max(max_time, veh_time[cur])
            inside[node, 0] = False
            cur = -1
        x = seq_node[node] + seq_ent[ent] + seq_veh[max(acting, 0)]
    return Plan.from_lists(routes)
