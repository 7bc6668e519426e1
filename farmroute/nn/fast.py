"""Greedy decoding of one instance with the control state in Python scalars.

The batched environment (:mod:`farmroute.nn.env`) keeps every piece of state as a (B, …) tensor
and spends ~100 small tensor operations per step on it; for one instance most of them are
bookkeeping that Python does in nanoseconds. Here the state (vehicle, location, times, unused
vehicles) is plain Python, the mask is one (N', 2) tensor updated in place, the legs of the
current location are a view into the instance's table, and the actor is the network's own
weights applied to one query (:meth:`JPDSNet.query_logits`) — the same arithmetic as
:meth:`JPDSNet.actor_logits` (tested step by step against it), about a third of the operations.

Same MDP as the environment: between routes an unused vehicle's start node; inside a route a
(line, entrance) or the vehicle's own end node, which the last vehicle may not take while lines
remain; the last line closes the route; a vehicle with a forced first task (replanning) takes it
first and nobody else may take that line; a task waiting for its plot's group (headland
precedence) opens once the group has no free member, and the vehicle waits for the group's end.
"""

from __future__ import annotations

import numpy as np
import torch

from farmroute.nn.instance import InstanceBatch
from farmroute.nn.model import Cache, JPDSNet
from farmroute.plan.plan import Plan
from farmroute.plan.stops import TANK_EPS
from farmroute.problem.tanks import inner_sums


class _Tables:
    """The instance's tables for the one-instance decoder: legs from every location [lines (by
    exit) | start points] in float32 for the network and float64 for the clock, exactly as the
    environment forms them, and the scalars of the context."""

    def __init__(self, inst: InstanceBatch):
        self.m, self.n = inst.n_vehicles, inst.n_lines
        self.nodes = 2 * self.m + self.n
        self.vm = inst.veh_mask[0].tolist()
        m_real = sum(self.vm)
        self.m_real = m_real
        self.lm = lm = inst.line_mask[0]
        self.D32, self.O32 = inst.D[0], inst.O[0]
        self.E32 = inst.E[0].numpy()  # scalars: numpy indexing is ~20× cheaper than a tensor's
        self.D64, self.O64, self.E64 = inst.D_m[0].numpy(), inst.O_m[0].numpy(), inst.E_m[0].numpy()
        self.length = inst.length_m[0].tolist()
        vf, vw = inst.transfer_speed_mps[0], inst.work_speed_mps[0]
        self.inv_vf, self.inv_vw = (1 / vf).tolist(), (1 / vw).tolist()
        self.timed = inst.timed  # legs timed on the travel-time tables (else metres / the transfer speed)
        if self.timed:
            self.D_s, self.O_s, self.E_s = inst.D_s[0].numpy(), inst.O_s[0].numpy(), inst.E_s[0].numpy()
            self.prof = inst.profile[0].tolist()
            self.cf = inst.transfer_fuel_lps[0].tolist()
        self.work_total = work_total = float((inst.length_m[0] * lm).sum())
        self.inv_work = 1 / max(work_total, 1e-9)
        mean_vw = float((vw * inst.veh_mask[0]).sum()) / m_real
        self.inv_tref = 1 / max(work_total / mean_vw / m_real, 1.0)
        self.inv_nveh = 1 / m_real
        self.fixed_line = inst.fixed_line[0].tolist()
        self.fixed_ent = inst.fixed_entrance[0].tolist()
        self.owner = [-1] * self.n
        for k, j in enumerate(self.fixed_line):
            if j >= 0:
                self.owner[j] = k
        self.flipped = inst.flipped[0].tolist()
        self.veh_mask = inst.veh_mask[0]
        self.member = inst.member[0].tolist()
        self.waits_on = inst.waits_on[0].tolist()
        self.has_prec = any(w >= 0 for w in self.waits_on)
        self.res = _ResTables(inst) if inst.has_resources else None


class _ResTables:
    """Tanks and shifts as the environment prices them (:class:`farmroute.nn.env._Resources`):
    numpy float64 tables and per-vehicle scalars."""

    def __init__(self, inst: InstanceBatch):
        cap, shift = inst.capacity[0].numpy(), inst.shift_s[0].numpy()
        self.tanks, self.shifts = np.isfinite(cap).tolist(), np.isfinite(shift).tolist()
        self.cap = np.where(np.isfinite(cap), cap, 1.0).tolist()
        self.shift = np.where(np.isfinite(shift), shift, 1.0).tolist()
        self.demand = inst.demand[0].numpy()
        self.demand_l = self.demand.tolist()
        self.length = inst.length_m[0].numpy()
        self.service_s = float(inst.service_s[0])
        self.idle = inst.idle_fuel_lps[0].tolist()
        self.collect = bool(inst.collect[0])
        self.via = inst.via_m[0].numpy()  # (N, N, 2, 2)
        self.start_via = inst.start_via_m[0].numpy()  # (M, N, 2)
        self.end_via = inst.end_via_m[0].numpy()
        self.home_after = inst.E_m[0].numpy()[..., ::-1]  # home after line j entered at e
        self.out, self.out_via = inst.out_m[0].numpy(), inst.out_via_m[0].numpy()
        self.used0, self.tau0 = inst.used0[0].tolist(), inst.tau0[0].tolist()
        self.trip = inst.trip_m[0].numpy()  # (N, 2)
        if inst.timed:  # the same legs in seconds
            self.via_s, self.start_via_s = inst.via_s[0].numpy(), inst.start_via_s[0].numpy()
            self.end_via_s = inst.end_via_s[0].numpy()
            self.home_after_s = inst.E_s[0].numpy()[..., ::-1]
            self.out_s, self.out_via_s = inst.out_s[0].numpy(), inst.out_via_s[0].numpy()
            self.trip_s = inst.trip_s[0].numpy()  # (P, N, 2)
            self.field = inst.field_mps[0].tolist()


class _State:
    """The decoder's control state in Python scalars, and the masks between routes (unused start
    nodes) and inside a route (free lines both ways + the own end node), kept up to date in place."""

    def __init__(self, t: _Tables):
        m, n = t.m, t.n
        self.t = t
        self.free = [bool(x) for x in t.lm.tolist()]
        self.n_free = sum(self.free)
        self.unused = list(t.vm)
        self.veh_time = [0.0] * m
        self.max_time = 0.0
        self.remaining = t.work_total
        self.between = torch.zeros((t.nodes, 2), dtype=torch.bool)
        self.between[:m, 0] = t.veh_mask
        self.inside = torch.zeros((t.nodes, 2), dtype=torch.bool)
        self.inside[2 * m :] = t.lm[:, None]
        self.reserved = [j for j in range(n) if t.owner[j] >= 0]
        # the headland precedence, as in the environment: waiting tasks closed until their
        # group has no free member; the group's end time makes the wait
        groups = max(t.member, default=-1) + 1
        self.pending = [0] * groups
        self.group_end = [0.0] * groups
        self.waiters: list[list[int]] = [[] for _ in range(groups)]
        if t.has_prec:
            for j in range(n):
                if t.member[j] >= 0 and self.free[j]:
                    self.pending[t.member[j]] += 1
            for j in range(n):
                g = t.waits_on[j]
                if g >= 0 and self.free[j]:
                    self.waiters[g].append(j)
                    if self.pending[g]:
                        self.inside[2 * m + j] = False
        self.legs = torch.zeros((t.nodes, 2))
        self.routes: list[list[tuple[int, int]]] = [[] for _ in range(t.m_real)]
        self.cur, self.loc, self.ex = -1, -1, 0  # loc: a line, or n + k at vehicle k's start
        if t.res is not None:
            self.used, self.tau = list(t.res.used0), list(t.res.tau0)

    def observe(self) -> tuple[torch.Tensor, tuple]:
        """This step's mask (N', 2) and context; ``self.legs`` set to this step's legs."""
        t, cur, loc, ex = self.t, self.cur, self.loc, self.ex
        m, n = t.m, t.n
        if cur < 0:
            self.legs.zero_()
            return self.between, (
                0.0,
                self.max_time * t.inv_tref,
                self.remaining * t.inv_work,
                sum(self.unused) * t.inv_nveh,
                0.0,
                0.0,
                1.0,
                1.0,
            )
        if loc >= n:
            lines_leg, back_t = t.O32[cur], 0.0
        else:
            lines_leg, back_t = t.D32[loc, :, ex], t.E32[cur, loc, ex]
        back = float(back_t)
        self.legs[2 * m :] = lines_leg
        self.legs[m + cur, 0] = back
        fl = t.fixed_line[cur]
        if loc >= n and fl >= 0 and self.free[fl]:  # the forced first task, only that
            mask = torch.zeros((t.nodes, 2), dtype=torch.bool)
            mask[2 * m + fl, t.fixed_ent[cur]] = True
        else:
            mask = self.inside
            if self.reserved:  # lines forced on other vehicles wait for them
                mask = self.inside.clone()
                for j in self.reserved:
                    if t.owner[j] != cur:
                        mask[2 * m + j] = False
        return mask, (
            self.veh_time[cur] * t.inv_tref,
            self.max_time * t.inv_tref,
            self.remaining * t.inv_work,
            sum(self.unused) * t.inv_nveh,
            1.0,
            back,
            *self.resource_context(),
        )

    # ---- tanks and shifts: the environment's rules (farmroute.nn.env._Resources), op for op ----
    def resource_context(self) -> tuple[float, float]:
        r, k = self.t.res, self.cur
        if r is None:
            return 1.0, 1.0
        level = 1 - self.used[k] / r.cap[k] if r.tanks[k] else 1.0
        day = 1 - self.tau[k] / r.shift[k] if r.shifts[k] else 1.0
        return level, day

    def back_m(self) -> float:
        t, k, loc, ex = self.t, self.cur, self.loc, self.ex
        return float(t.E64[k, loc, ex]) if loc < t.n else 0.0

    def back_s(self) -> float:
        t, k, loc, ex = self.t, self.cur, self.loc, self.ex
        return float(t.E_s[k, loc, ex]) if loc < t.n else 0.0

    def options(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
        """Every line option's leg (N, 2) in metres, whether it refills, whether it breaks the
        day, and its seconds (None without travel-time tables)."""
        t, k, loc, ex = self.t, self.cur, self.loc, self.ex
        r = t.res
        assert r is not None
        at_line = loc < t.n
        direct = t.D64[loc, :, ex] if at_line else t.O64[k]
        via = r.via[loc, :, ex] if at_line else r.start_via[k]
        big = r.demand > r.cap[k] + TANK_EPS  # larger than the tank: entered as it is, its stops inside
        need = (~big & (self.used[k] + r.demand > r.cap[k] + TANK_EPS)) if r.tanks[k] else np.zeros(t.n, bool)
        leg = np.where(need[:, None], via, direct)
        serve = need[:, None] * r.service_s
        ivf, ivw = t.inv_vf[k], t.inv_vw[k]
        leg_s = None
        if not t.timed:
            tt = self.tau[k] + leg * ivf + serve
            tt = tt + r.length[:, None] * ivw + r.home_after[k] * ivf
        else:
            p = t.prof[k]
            direct_s = t.D_s[p, loc, :, ex] if at_line else t.O_s[k]
            via_s = r.via_s[p, loc, :, ex] if at_line else r.start_via_s[k]
            leg_s = np.where(need[:, None], via_s, direct_s)
            tt = self.tau[k] + leg_s + serve
            tt = tt + r.length[:, None] * ivw + r.home_after_s[k]
        brk = (tt > r.shift[k] + 1e-6) & (r.shifts[k] and at_line)
        out = np.where(need[:, None], r.out_via[k], r.out[k])  # from the yard
        leg = np.where(brk, self.back_m() + out, leg)
        if leg_s is not None:
            out_s = np.where(need[:, None], r.out_via_s[k], r.out_s[k])
            leg_s = np.where(brk, self.back_s() + out_s, leg_s)
        return leg, np.broadcast_to(need[:, None], brk.shape), brk, leg_s

    def end_m(self) -> tuple[float, float, float]:
        """The drive to the end point, the unloading time on the way (collect) and the drive's
        seconds (0 without travel-time tables)."""
        t, k, loc, ex = self.t, self.cur, self.loc, self.ex
        r = t.res
        assert r is not None
        if r.collect and self.used[k] > TANK_EPS:
            secs = (float(r.end_via_s[k, loc, ex]) if loc < t.n else 0.0) if t.timed else 0.0
            return (float(r.end_via[k, loc, ex]) if loc < t.n else 0.0), r.service_s, secs
        return self.back_m(), 0.0, self.back_s() if t.timed else 0.0

    def inner(self, j: int, used: float) -> tuple[float, float, float]:
        """The stops inside line ``j`` for the current vehicle entering it with ``used``
        (:func:`farmroute.problem.tanks.inner_sums`)."""
        r, k = self.t.res, self.cur
        assert r is not None
        if not r.tanks[k]:
            return 0.0, 0.0, used + r.demand_l[j]
        n, sum_x, after = inner_sums(float(r.cap[k]), r.demand_l[j], float(r.length[j]), used)
        return float(n), sum_x, after

    def line_step(self, j: int, ent: int) -> tuple[float, float, float, float]:
        """A line taken with tanks and shifts: (leg metres, time before reaching it, time of the
        stops inside it, seconds driving: 0 without travel-time tables); the tank and the day
        updated."""
        t, k = self.t, self.cur
        r = t.res
        assert r is not None
        legs, need_a, brk_a, legs_s = self.options()
        leg, need, brk = float(legs[j, ent]), bool(need_a[j, ent]), bool(brk_a[j, ent])
        serve = r.service_s if need else 0.0
        tau, ivf = self.tau[k], t.inv_vf[k]
        back_now = self.back_m()
        n_in, sum_x, self.used[k] = self.inner(j, 0.0 if need else self.used[k])
        drive = 0.0
        if legs_s is None:
            night = max(r.shift[k] - tau - back_now * ivf, 0.0) if brk else 0.0
            pre = leg * ivf + serve + night
            new_tau = (leg - back_now) * ivf + serve if brk else tau + leg * ivf + serve
            inner_t = (2 * sum_x + n_in * float(r.trip[j, ent])) * ivf + n_in * r.service_s if n_in else 0.0
        else:
            leg_s, back_s = float(legs_s[j, ent]), self.back_s()
            night = max(r.shift[k] - tau - back_s, 0.0) if brk else 0.0
            pre = leg_s + serve + night
            new_tau = (leg_s - back_s) + serve if brk else tau + leg_s + serve
            inner_drive = 2 * sum_x / r.field[k] + n_in * float(r.trip_s[t.prof[k], j, ent]) if n_in else 0.0
            inner_t = inner_drive + n_in * r.service_s if n_in else 0.0
            drive = leg_s + inner_drive
        self.tau[k] = new_tau + r.length[j] * t.inv_vw[k] + inner_t
        return leg, pre, inner_t, drive

    def act(self, node: int, ent: int) -> None:
        """Apply the action (node, entrance)."""
        t, cur, loc, ex = self.t, self.cur, self.loc, self.ex
        m, n = t.m, t.n
        if node < m:  # a vehicle sets off
            self.cur, self.loc, self.ex = node, n + node, 0
            self.unused[node] = False
            self.between[node, 0] = False
            self.inside[m + node, 0] = any(self.unused)
        elif node >= 2 * m:  # a line
            j = node - 2 * m
            if t.res is not None:
                self.act_line_resources(j, ent)
                return
            if t.timed:
                self.act_line_timed(j, ent)
                return
            leg = float(t.O64[cur, j, ent] if loc >= n else t.D64[loc, j, ex, ent])
            self.take(j, ent)
            wait = self.precedence(j, cur, leg * t.inv_vf[cur]) if t.has_prec else 0.0
            if self.n_free == 0:  # the last line closes the route
                leg = leg + float(t.E64[cur, j, self.ex])
            dt = leg * t.inv_vf[cur] + t.length[j] * t.inv_vw[cur] + wait
            self.veh_time[cur] = self.veh_time[cur] + dt
            self.max_time = max(self.max_time, self.veh_time[cur])
            self.remaining = self.remaining - t.length[j]
        else:  # the vehicle's end node
            leg = float(t.E64[cur, loc, ex]) if loc < n else 0.0
            if t.res is not None:
                leg, serve, secs = self.end_m()
                self.veh_time[cur] = self.veh_time[cur] + (secs if t.timed else leg * t.inv_vf[cur]) + serve
            elif t.timed:
                self.veh_time[cur] = self.veh_time[cur] + self.back_s()
            else:
                self.veh_time[cur] = self.veh_time[cur] + leg * t.inv_vf[cur]
            self.max_time = max(self.max_time, self.veh_time[cur])
            self.inside[node, 0] = False
            self.cur = -1

    def act_line_timed(self, j: int, ent: int) -> None:
        """:meth:`act` for a line without tanks, its legs on the travel-time tables."""
        t, cur, loc, ex = self.t, self.cur, self.loc, self.ex
        leg_s = float(t.O_s[cur, j, ent] if loc >= t.n else t.D_s[t.prof[cur], loc, j, ex, ent])
        self.take(j, ent)
        wait = self.precedence(j, cur, leg_s) if t.has_prec else 0.0
        if self.n_free == 0:  # the last line closes the route
            leg_s = leg_s + float(t.E_s[cur, j, self.ex])
        self.veh_time[cur] = self.veh_time[cur] + (leg_s + t.length[j] * t.inv_vw[cur] + wait)
        self.max_time = max(self.max_time, self.veh_time[cur])
        self.remaining = self.remaining - t.length[j]

    def act_line_resources(self, j: int, ent: int) -> None:
        """:meth:`act` for a line with tanks and shifts, in the environment's arithmetic."""
        t, cur = self.t, self.cur
        leg, pre, inner_t, _ = self.line_step(j, ent)
        self.take(j, ent)
        wait = self.precedence(j, cur, pre, inner_t) if t.has_prec else 0.0
        self.tau[cur] = self.tau[cur] + wait if t.has_prec else self.tau[cur]
        dt = pre
        if self.n_free == 0:  # the last line closes the route
            close, serve, close_s = self.end_m()
            dt = dt + (close_s if t.timed else close * t.inv_vf[cur])
        else:
            serve = 0.0
        dt = dt + t.length[j] * t.inv_vw[cur] + wait + serve + inner_t
        self.veh_time[cur] = self.veh_time[cur] + dt
        self.max_time = max(self.max_time, self.veh_time[cur])
        self.remaining = self.remaining - t.length[j]

    def take(self, j: int, ent: int) -> None:
        """Line ``j`` taken at ``ent`` by the current vehicle: the masks and the route."""
        t = self.t
        self.free[j] = False
        self.n_free -= 1
        self.inside[2 * t.m + j] = False
        if t.owner[j] >= 0:
            self.reserved.remove(j)
        self.routes[self.cur].append((j, ent ^ int(t.flipped[j])))
        self.loc, self.ex = j, 1 - ent

    def precedence(self, j: int, cur: int, before: float, inner_t: float = 0.0) -> float:
        """The wait for line ``j``'s group and the groups' bookkeeping (as in :meth:`act`)."""
        t, m = self.t, self.t.m
        arrive = self.veh_time[cur] + before
        wait = 0.0
        if t.waits_on[j] >= 0:
            wait = max(0.0, self.group_end[t.waits_on[j]] - arrive)
        g = t.member[j]
        if g >= 0:
            self.group_end[g] = max(self.group_end[g], arrive + wait + t.length[j] * t.inv_vw[cur] + inner_t)
            self.pending[g] -= 1
            if self.pending[g] == 0:  # its waiting tasks open
                for w in self.waiters[g]:
                    if self.free[w]:
                        self.inside[2 * m + w] = True
        return wait


def greedy_plan(model: JPDSNet, inst: InstanceBatch, cache: Cache, trace: list | None = None) -> Plan:
    """The greedy plan of a batch of one instance. ``trace``: if a list, each step's
    (logits (N', 2), vehicle, context, legs, mask, node, entrance) is appended (for tests)."""
    if inst.batch_size != 1:
        raise ValueError("greedy_plan decodes one instance (use decode.Greedy for batches)")
    tables = _Tables(inst)
    st = _State(tables)
    m = tables.m
    # per-instance keys from the cache
    fixed, veh_table = cache.fixed[0], cache.veh_table[0]
    keys = cache.query_keys(0)
    seq_node, seq_veh, seq_ent = cache.seq_node[0], cache.seq_veh[0], cache.seq_ent
    h = cache.h0[0]
    x = model.first_input()
    while st.n_free > 0:
        mask, ctx = st.observe()
        cur = st.cur
        h = model.gru_step(x[None], h[None])[0]
        ctx_t = torch.tensor(ctx, dtype=torch.float32)  # the same rounding as float64 → float32
        logits = model.query_logits(fixed, h, veh_table[cur if cur >= 0 else m], ctx_t, st.legs, mask, keys)
        a = int(logits.view(-1).argmax())
        node, ent = a // 2, a % 2
        if trace is not None:
            trace.append((logits.clone(), cur, ctx_t, st.legs.clone(), mask.clone(), node, ent))
        acting = node if node < m else cur
        st.act(node, ent)
        x = seq_node[node] + seq_ent[ent] + seq_veh[max(acting, 0)]
    return Plan.from_lists(st.routes)
