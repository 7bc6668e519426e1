"""The EDVRP as a batched environment in torch (docs/JPDS-NN.md, environment; no Python loop over the batch).

Actions are (node, entrance) with nodes ordered [M starts | M ends | N lines]. Between routes the
policy picks an unused vehicle's start node; inside a route a (line, entrance) or the vehicle's
own end node; the last vehicle cannot end while lines remain. When the last line is worked the
route closes by itself (its drive to the end point is part of that step's cost) and the instance
is finished; finished instances take a no-op (node 0, entrance 0) at zero cost.

Per-step costs (float64, SI): the leg's transfer metres (distance), the increase of the running
maximum of vehicle times (time; sums to the makespan), the leg's and the line's fuel (fuel).

Headland precedence (``InstanceBatch.waits_on``/``member``): a task that waits for a group (a
plot's rounds for its lines with ``headland: last``) is open only once no member of that group is
free, so the decoding order is an order in which the plan can be driven (no circular waits); the
vehicle that takes it stands until the group's last member has ended, and that wait counts in its
time — the same clock as ``farmroute.plan.precedence.schedule``.

Tanks and shifts (``InstanceBatch.capacity``/``shift_s``): each vehicle carries its tank (the
material since its last service) and its time into the working day. A line that does not fit
what is left of the tank is reached through the best service point (the stop's time and idling
counted); a line whose work and the drive home after it would not end within the day comes
after a day break (home, the rest of the day and the night, out again from the start; through
a service point if the tank needs it); a collecting vehicle unloads on its way to its end. These
greedy rules price the sequence the policy builds (the episode's costs); the plan's stops are
then placed optimally by ``farmroute.plan.stops.place_stops``. The policy sees the tank left and
the day left in its context (``RESOURCE_CONTEXT``); the options' legs stay the plain transfer
legs (legs through a service point or a day break made the shipped network's plans worse).
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import permutations

import torch

from farmroute.nn.config import N_CONTEXT, OBJECTIVE_INDEX, RESOURCE_CONTEXT
from farmroute.nn.instance import InstanceBatch
from farmroute.plan.plan import Plan
from farmroute.plan.stops import TANK_EPS


@dataclass
class Record:
    """What a rollout saw and did, per step (leading dims B, T): enough to re-score it in one pass."""

    node: torch.Tensor  # (B, T) long
    entrance: torch.Tensor  # (B, T) long
    veh_before: torch.Tensor  # (B, T) long, -1 between routes
    mask: torch.Tensor  # (B, T, N', 2) bool, valid options
    legs: torch.Tensor  # (B, T, N', 2) float32, scaled leg distance of each option
    context: torch.Tensor  # (B, T, N_CONTEXT + RESOURCE_CONTEXT)
    alive: torch.Tensor  # (B, T) bool, the instance was not finished before this step
    costs: torch.Tensor  # (B, T, 3) float64 [transfer m, makespan increase s, fuel L]
    forced: torch.Tensor | None = None  # (B, T) bool: the action was forced, not chosen by the policy

    @property
    def steps(self) -> int:
        return self.node.shape[1]


CONTEXT = N_CONTEXT + RESOURCE_CONTEXT  # the context: the tank left and the day left last (1 without)


class _Resources:
    """The environment's tanks and shifts: per vehicle the material since its last service and
    the time into its working day; the legs through a service point or a day break. A line
    larger than the tank is entered as it is and leaves what its last refill inside it left;
    the legs and time of those refills are the evaluator's, not counted here."""

    def __init__(self, inst: InstanceBatch, legs_table, legs_table_s=None, back_table=None):
        b, m = inst.batch_size, inst.n_vehicles
        self.inst = inst
        self.timed = legs_table_s is not None
        if self.timed:  # the same legs in seconds (InstanceBatch.via_s ...)
            assert back_table is not None
            self.via_s = legs_table_s(inst.via_s, inst.start_via_s)  # (B, P, N+M, 2, N, 2)
            self.home_after_s = inst.E_s.flip(-1)
            self.end_via_s = back_table(inst.end_via_s)
        self.used = inst.used0.clone()
        self.tau = inst.tau0.clone()
        self.tanks = torch.isfinite(inst.capacity)
        self.shifts = torch.isfinite(inst.shift_s)
        self.via64 = legs_table(inst.via_m, inst.start_via_m)  # (B, N+M, 2, N, 2)
        self.cap = torch.where(self.tanks, inst.capacity, 1.0)
        self.shift = torch.where(self.shifts, inst.shift_s, 1.0)
        self.home_after = inst.E_m.flip(-1)  # (B, M, N, 2): home from line j entered at e (left at 1 - e)
        self.ar_m = torch.arange(m)[None]
        self.end_via = torch.cat([inst.end_via_m, inst.end_via_m.new_zeros((b, m, m, 2))], 2)  # like ``back``
        self.active = self.tanks.any(1) | self.shifts.any(1)  # (B,) rows with tanks or shifts

    def options(self, ar, k, loc, exit_, direct, back, at_line, ivf, ivw, direct_s=None, back_s=None):
        """Each line option's leg (B, N, 2) in metres and what it needs: (leg, refill, break, the
        leg's seconds); ``ivf``, ``ivw`` the vehicle's seconds per metre driving and working; with
        travel-time tables ``direct_s`` and ``back_s`` are the direct legs' and the drive home's
        seconds (else the leg's seconds are None: metres × ``ivf``)."""
        inst = self.inst
        big = inst.demand > self.cap[ar, k, None] + TANK_EPS  # larger than the tank: its stops are inside it
        need = (
            self.tanks[ar, k, None] & ~big & (self.used[ar, k, None] + inst.demand > self.cap[ar, k, None] + TANK_EPS)
        )
        leg = torch.where(need[..., None], self.via64[ar, loc, exit_], direct)
        serve = need[..., None] * inst.service_s[:, None, None]
        leg_s = None
        if direct_s is None:
            t = self.tau[ar, k, None, None] + leg * ivf[:, None, None] + serve
            t = t + inst.length_m[..., None] * ivw[:, None, None] + self.home_after[ar, k] * ivf[:, None, None]
        else:
            leg_s = torch.where(need[..., None], self.via_s[ar, inst.profile[ar, k], loc, exit_], direct_s)
            t = self.tau[ar, k, None, None] + leg_s + serve
            t = t + inst.length_m[..., None] * ivw[:, None, None] + self.home_after_s[ar, k]
        brk = (self.shifts[ar, k] & at_line)[:, None, None] & (t > self.shift[ar, k, None, None] + 1e-6)
        out = torch.where(need[..., None], inst.out_via_m[ar, k], inst.out_m[ar, k])  # from the yard
        leg = torch.where(brk, back[:, None, None] + out, leg)
        if leg_s is not None:
            out_s = torch.where(need[..., None], inst.out_via_s[ar, k], inst.out_s[ar, k])
            leg_s = torch.where(brk, back_s[:, None, None] + out_s, leg_s)
        return leg, need[..., None].expand_as(brk), brk, leg_s

    def context(self, ar, k, route) -> torch.Tensor:
        level = torch.where(self.tanks[ar, k] & route, 1 - self.used[ar, k] / self.cap[ar, k], 1.0)
        day = torch.where(self.shifts[ar, k] & route, 1 - self.tau[ar, k] / self.shift[ar, k], 1.0)
        return torch.stack([level, day], 1)

    def inner(self, ar, k, j, used):
        """The stops inside line ``j`` for vehicle ``k`` entering it with ``used`` (none when it
        fits the tank; :func:`farmroute.problem.tanks.inner_cuts` in closed form): their number,
        the sum of their distances from the entrance, and the material since the last one."""
        inst = self.inst
        cap, d, length = self.cap[ar, k], inst.demand[ar, j], inst.length_m[ar, j]
        big = self.tanks[ar, k] & (d > cap + TANK_EPS) & (length > 0)
        per_m = torch.where(big, d / length.clamp(min=1e-9), 1.0)
        first, step = (cap - used).clamp(min=0) / per_m, cap / per_m
        more = (torch.ceil((length - first - TANK_EPS / per_m) / step) - 1).clamp(min=0)
        n = torch.where(big, 1 + more, 0.0)
        sum_x = n * first + step * n * (n - 1) / 2
        after = torch.where(big, (length - first - (n - 1) * step) * per_m, used + d)
        return n, sum_x, after

    def line_step(self, ar, k, loc, exit_, j, e, is_line, direct, back_now, vp, direct_s=None, back_now_s=None):
        """A line taken: (leg metres, time before reaching it, idle fuel, time of the stops inside
        it, seconds driving: None without travel-time tables); the tank and day updated. The leg
        includes the drives of the stops inside it."""
        inst = self.inst
        at_line = loc < inst.n_lines
        legs, need, brk, legs_s = self.options(
            ar, k, loc, exit_, direct, back_now, at_line, vp[:, 0], vp[:, 1], direct_s, back_now_s
        )
        leg = legs[ar, j, e]
        need, brk = need[ar, j, e] & is_line, brk[ar, j, e] & is_line
        serve = need * inst.service_s
        tau = self.tau[ar, k]
        n_in, sum_x, used = self.inner(ar, k, j, torch.where(need, 0.0, self.used[ar, k]))
        n_in = n_in * is_line
        inner_m = torch.where(n_in > 0, 2 * sum_x + n_in * inst.trip_m[ar, j, e], 0.0)
        drive_s = None
        if legs_s is None:
            home_t = back_now * vp[:, 0]
            night = torch.where(brk, (self.shift[ar, k] - tau - home_t).clamp(min=0), 0.0)
            pre = leg * vp[:, 0] + serve + night
            new_tau = torch.where(brk, (leg - back_now) * vp[:, 0] + serve, tau + leg * vp[:, 0] + serve)
            inner_t = inner_m * vp[:, 0] + n_in * inst.service_s
        else:
            leg_s = legs_s[ar, j, e]
            night = torch.where(brk, (self.shift[ar, k] - tau - back_now_s).clamp(min=0), 0.0)
            pre = leg_s + serve + night
            new_tau = torch.where(brk, (leg_s - back_now_s) + serve, tau + leg_s + serve)
            trip_s = inst.trip_s[ar, inst.profile[ar, k], j, e]
            inner_drive = torch.where(n_in > 0, 2 * sum_x / inst.field_mps[ar, k] + n_in * trip_s, 0.0)
            inner_t = inner_drive + n_in * inst.service_s
            drive_s = torch.where(is_line, leg_s + inner_drive, 0.0)
        new_tau = new_tau + inst.length_m[ar, j] * vp[:, 1] + inner_t
        sel = (self.ar_m == k[:, None]) & is_line[:, None]
        self.tau = torch.where(sel, new_tau[:, None], self.tau)
        self.used = torch.where(sel, used[:, None], self.used)
        idle = (serve + n_in * inst.service_s) * inst.idle_fuel_lps[ar, k]
        return torch.where(is_line, leg + inner_m, 0.0), pre, idle, inner_t, drive_s

    def wait(self, ar, k, is_line, wait):
        sel = (self.ar_m == k[:, None]) & is_line[:, None]
        self.tau = torch.where(sel, (self.tau[ar, k] + wait)[:, None], self.tau)

    def end_leg(self, ar, k, loc, exit_, back, back_s=None):
        """The drive to the end point (metres, the unloading time, seconds: None without
        travel-time tables): a collecting vehicle unloads on the way."""
        unload = self.inst.collect & (self.used[ar, k] > TANK_EPS)
        leg_s = None if back_s is None else torch.where(unload, self.end_via_s[ar, k, loc, exit_], back_s)
        return torch.where(unload, self.end_via[ar, k, loc, exit_], back), unload * self.inst.service_s, leg_s


class EDVRPEnv:
    """Batched state. A vehicle's location is an index into [N lines | M start points] plus the
    entrance it leaves by, so every leg (to all lines, or back to the end point) is one gather."""

    def __init__(self, inst: InstanceBatch, no_empty_routes: torch.Tensor | None = None):
        """``no_empty_routes`` (B,) bool: those rows may not end a route before its first line
        (an exploration aid in training: the mask is recorded, so re-scoring stays exact)."""
        self.inst = inst
        self.no_empty = no_empty_routes
        b, n, m = inst.batch_size, inst.n_lines, inst.n_vehicles
        self.b, self.n, self.m = b, n, m
        self.ar = torch.arange(b)
        self.ar_m = torch.arange(m)[None]
        self.ar_n = torch.arange(n)[None]
        self.first_col = self.ar_m == 0
        self.line_node = torch.cat([torch.zeros(2 * m, dtype=torch.bool), torch.ones(n, dtype=torch.bool)])[None]

        # legs from every location: lines (by exit) and start points (both "exits" equal)
        def table(D, O):
            return torch.cat([D.permute(0, 1, 3, 2, 4), O[:, :, None].expand(b, m, 2, n, 2)], 1)  # (B, N+M, 2, N, 2)

        def back(E):
            return torch.cat([E, E.new_zeros((b, m, m, 2))], 2)  # (B, M, N + M, 2)

        def table_s(D, O):  # per speed profile; a start point's row is its own vehicle's
            p = D.shape[1]
            return torch.cat([D.permute(0, 1, 2, 4, 3, 5), O[:, None, :, None].expand(b, p, m, 2, n, 2)], 2)

        self.legs32, self.legs64 = table(inst.D, inst.O), table(inst.D_m, inst.O_m)
        self.back32, self.back64 = back(inst.E), back(inst.E_m)
        self.timed = inst.timed  # legs timed on the travel-time tables (else metres / the transfer speed)
        if self.timed:
            self.legs_s, self.back_s = table_s(inst.D_s, inst.O_s), back(inst.E_s)
        self.res = (
            _Resources(inst, table, table_s if self.timed else None, back if self.timed else None)
            if inst.has_resources
            else None
        )
        vf, vw = inst.transfer_speed_mps, inst.work_speed_mps
        self.vp = torch.stack([1 / vf, 1 / vw, inst.transfer_fuel_lps / vf, inst.work_fuel_lps / vw], -1)
        self.free = inst.line_mask.clone()
        # forced first tasks (replanning): a reserved line waits for its vehicle
        self.has_fixed = bool((inst.fixed_line >= 0).any())
        if self.has_fixed:
            owner = torch.full((b, n), -1, dtype=torch.long)
            rows, ks = torch.nonzero(inst.fixed_line >= 0, as_tuple=True)
            owner[rows, inst.fixed_line[rows, ks]] = ks
            self.owner = owner
        # the headland precedence: a waiting task is open once its group has no free member left
        # (hence every plan decoded is one that can be driven), and a vehicle that takes it
        # stands until the group's last member has ended (the wait counts in its time)
        self.has_prec = bool((inst.waits_on >= 0).any())
        if self.has_prec:
            g = int(inst.member.max()) + 1
            onehot = (inst.member[:, :, None] == torch.arange(max(g, 1))[None, None]) & inst.line_mask[:, :, None]
            self.pending = onehot.sum(1)  # (B, G) free members per group
            self.group_end = torch.zeros(self.pending.shape, dtype=torch.float64)
            self.waiting = inst.waits_on >= 0
            self.wait_group = inst.waits_on.clamp(min=0)
        self.unused = inst.veh_mask.clone()
        self.cur_veh = torch.full((b,), -1, dtype=torch.long)
        self.loc = torch.full((b,), n, dtype=torch.long)
        self.exit = torch.zeros(b, dtype=torch.long)
        self.veh_time = torch.zeros((b, m), dtype=torch.float64)
        self.max_time = torch.zeros(b, dtype=torch.float64)
        self.done = torch.zeros(b, dtype=torch.bool)
        work = (inst.length_m * inst.line_mask).sum(1)
        self.inv_work = 1 / work.clamp(min=1e-9)
        self.remaining_work = work.clone()
        n_veh = inst.veh_mask.sum(1).to(torch.float64)
        mean_vw = (inst.work_speed_mps * inst.veh_mask).sum(1) / n_veh
        self.inv_nveh = 1 / n_veh
        self.inv_tref = 1 / (work / mean_vw / n_veh).clamp(min=1.0)

    # ---- observations ----
    def observe(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """What the policy sees now: the valid options (B, N', 2) bool, the scaled leg of each
        option (B, N', 2) and the context (B, N_CONTEXT): the vehicle's time and the makespan so
        far (/ a balanced-work reference), work left, vehicles left, in-route flag, scaled drive
        back to its end point."""
        ar, m = self.ar, self.m
        route = self.cur_veh >= 0
        select = ~self.done & ~route
        k = self.cur_veh.clamp(min=0)
        lines_leg = self.legs32[ar, self.loc, self.exit] * route[:, None, None]
        back = self.back32[ar, k, self.loc, self.exit] * route
        is_cur = self.ar_m == self.cur_veh[:, None]
        starts_ok = self.unused & select[:, None] | self.done[:, None] & self.first_col
        lines_ok = self.free & route[:, None]
        if self.has_prec:
            lines_ok = lines_ok & (~self.waiting | (self.pending.gather(1, self.wait_group) == 0))
        if self.has_fixed:
            lines_ok = lines_ok & ((self.owner < 0) | (self.owner == self.cur_veh[:, None]))
        can_end = route & self.unused.any(1)
        if self.no_empty is not None:  # not before the first line — unless no line is open to it
            can_end = can_end & ~(self.no_empty & (self.loc >= self.n) & lines_ok.any(1))
        ends_ok = is_cur & can_end[:, None]
        node_ok = torch.cat([starts_ok, ends_ok, lines_ok], 1)
        mask = torch.stack([node_ok, node_ok & self.line_node], -1)
        if self.has_fixed:  # a vehicle at its start with a forced first task: that option only
            fl = self.inst.fixed_line[ar, k]
            forced = route & (self.loc >= self.n) & (fl >= 0) & self.free[ar, fl.clamp(min=0)]
            if bool(forced.any()):
                only = torch.zeros_like(mask)
                only[ar, 2 * m + fl.clamp(min=0), self.inst.fixed_entrance[ar, k]] = True
                mask = torch.where(forced[:, None, None], only, mask)
        zero = lines_leg.new_zeros((self.b, m))
        end_leg = torch.stack([is_cur * back[:, None], zero], -1)
        legs = torch.cat([torch.stack([zero, zero], -1), end_leg, lines_leg], 1)
        ctx = torch.stack(
            [
                self.veh_time[ar, k] * route * self.inv_tref,
                self.max_time * self.inv_tref,
                self.remaining_work * self.inv_work,
                self.unused.sum(1) * self.inv_nveh,
                route.to(torch.float64),
                back.to(torch.float64),
            ],
            1,
        ).to(torch.float32)
        extra = self.res.context(ar, k, route) if self.res is not None else ctx.new_ones((self.b, RESOURCE_CONTEXT))
        return mask, legs, torch.cat([ctx, extra.to(torch.float32)], 1)

    # ---- transition ----
    def _approach(self, k, j, entrance, is_line, is_end, vp):
        """The drive to the action (a line, or the end point): (metres, time before the line's
        work, time of stops, idle fuel, seconds driving: None without travel-time tables)."""
        inst, ar = self.inst, self.ar
        back_now = self.back64[ar, k, self.loc, self.exit]
        extra_t, idle = back_now.new_zeros(self.b), back_now.new_zeros(self.b)
        row_s = back_now_s = drive_s = None
        if self.timed:
            row_s = self.legs_s[ar, inst.profile[ar, k], self.loc, self.exit]  # (B, N, 2) seconds
            back_now_s = self.back_s[ar, k, self.loc, self.exit]
        if self.res is None:
            leg = torch.where(is_line, self.legs64[ar, self.loc, self.exit, j, entrance], back_now * is_end)
            before = leg * vp[:, 0]
            if row_s is not None:
                drive_s = torch.where(is_line, row_s[ar, j, entrance], back_now_s * is_end)
                before = drive_s
        else:  # a refill or a day break on the way; unloading on the way to the end
            leg_l, pre, idle, inner_t, drive_l = self.res.line_step(
                ar,
                k,
                self.loc,
                self.exit,
                j,
                entrance,
                is_line,
                self.legs64[ar, self.loc, self.exit],
                back_now,
                vp,
                row_s,
                back_now_s,
            )
            leg_e, serve_e, leg_e_s = self.res.end_leg(ar, k, self.loc, self.exit, back_now, back_now_s)
            leg = torch.where(is_line, leg_l, leg_e * is_end)
            before = torch.where(is_line, pre, leg * vp[:, 0])
            if drive_l is not None:
                drive_s = torch.where(is_line, drive_l, leg_e_s * is_end)
                before = torch.where(is_line, pre, leg_e_s * is_end)
            extra_t = serve_e * is_end
            idle = idle + extra_t * inst.idle_fuel_lps[ar, k]
            extra_t = extra_t + inner_t
        return leg, before, extra_t, idle, drive_s

    def step(self, node: torch.Tensor, entrance: torch.Tensor) -> torch.Tensor:
        """Apply one action per instance; returns its costs (B, 3) float64."""
        inst, ar, m, n = self.inst, self.ar, self.m, self.n
        alive = ~self.done
        is_start = alive & (node < m)
        is_line = alive & (node >= 2 * m)
        is_end = alive & ~(is_start | is_line)
        # a start node: that vehicle begins its route from its start point
        self.cur_veh = torch.where(is_start, node, self.cur_veh)
        self.loc = torch.where(is_start, n + node, self.loc)
        self.unused = self.unused & ~((self.ar_m == node[:, None]) & is_start[:, None])
        k = self.cur_veh.clamp(min=0)
        j = (node - 2 * m).clamp(0, n - 1)
        vp = self.vp[ar, k]
        leg, before, extra_t, idle, drive_s = self._approach(k, j, entrance, is_line, is_end, vp)
        work = inst.length_m[ar, j] * is_line
        wait = leg.new_zeros(self.b)
        if self.has_prec:  # stand at the entrance until the task's group has ended
            arrive = self.veh_time[ar, k] + before
            waits = is_line & self.waiting[ar, j]
            wait = torch.where(waits, (self.group_end[ar, self.wait_group[ar, j]] - arrive).clamp(min=0), wait)
            g = inst.member[ar, j]
            ends = is_line & (g >= 0)
            gi = g.clamp(min=0)
            t_end = arrive + wait + work * vp[:, 1] + extra_t * is_line  # (stops inside the task)
            self.pending[ar, gi] -= ends.long()
            ended = self.group_end[ar, gi]
            self.group_end[ar, gi] = torch.where(ends, torch.maximum(ended, t_end), ended)
            if self.res is not None:
                self.res.wait(ar, k, is_line, wait)
        # a line: worked from entrance e, left at 1 - e; the last one closes the route
        self.free = self.free & ~((self.ar_n == j[:, None]) & is_line[:, None])
        self.loc = torch.where(is_line, j, self.loc)
        self.exit = torch.where(is_line, 1 - entrance, self.exit)
        closing = is_line & ~self.free.any(1)
        close_m = self.back64[ar, k, self.loc, self.exit]
        close_s = self.back_s[ar, k, self.loc, self.exit] if self.timed else None
        if self.res is None:  # (the same arithmetic as before tanks: the plans' figures bit for bit)
            leg = leg + close_m * closing
            if drive_s is None:
                dt = leg * vp[:, 0] + work * vp[:, 1] + wait
                fuel = leg * vp[:, 2] + work * vp[:, 3]
            else:  # timed: the legs' seconds, fuel at the transfer rate per second
                drive_s = drive_s + close_s * closing
                dt = drive_s + work * vp[:, 1] + wait
                fuel = drive_s * inst.transfer_fuel_lps[ar, k] + work * vp[:, 3]
        else:
            close_m, serve_c, close_s = self.res.end_leg(ar, k, self.loc, self.exit, close_m, close_s)
            extra_t = extra_t + serve_c * closing
            idle = idle + serve_c * closing * inst.idle_fuel_lps[ar, k]
            leg = leg + close_m * closing
            if drive_s is None:
                dt = before + close_m * closing * vp[:, 0] + work * vp[:, 1] + wait + extra_t
                fuel = leg * vp[:, 2] + work * vp[:, 3] + idle
                # rows without tanks or shifts in a mixed batch: the arithmetic as before, bit for bit
                plain = ~self.res.active
                dt = torch.where(plain, leg * vp[:, 0] + work * vp[:, 1] + wait, dt)
                fuel = torch.where(plain, leg * vp[:, 2] + work * vp[:, 3], fuel)
            else:
                drive_s = drive_s + close_s * closing
                dt = before + close_s * closing + work * vp[:, 1] + wait + extra_t
                fuel = drive_s * inst.transfer_fuel_lps[ar, k] + work * vp[:, 3] + idle
        self.veh_time = self.veh_time + (self.ar_m == k[:, None]) * dt[:, None]
        new_max = torch.maximum(self.max_time, self.veh_time[ar, k])
        dmax = new_max - self.max_time
        self.max_time = new_max
        self.remaining_work = self.remaining_work - work
        self.cur_veh = torch.where(is_end | closing, -1, self.cur_veh)
        self.done = self.done | closing
        return torch.stack([leg, dmax, fuel], 1)

    @property
    def all_done(self) -> bool:
        return bool(self.done.all())

    def max_steps(self) -> int:
        return self.n + 2 * self.m


def objective_costs(costs: torch.Tensor, objective: str) -> torch.Tensor:
    """Pick one objective's per-step cost from (…, 3) costs."""
    return costs[..., OBJECTIVE_INDEX[objective]]


def replay(inst: InstanceBatch, node: torch.Tensor, entrance: torch.Tensor) -> Record:
    """Run given actions (B, T) through the environment, recording what the policy would see."""
    env = EDVRPEnv(inst)
    rec = _Recorder()
    for t in range(node.shape[1]):
        rec.before(env)
        c = env.step(node[:, t], entrance[:, t])
        rec.after(node[:, t], entrance[:, t], c)
    if not env.all_done:
        raise ValueError("the actions do not finish every instance")
    return rec.record()


class _Recorder:
    def __init__(self):
        self.parts = {k: [] for k in ("node", "entrance", "veh_before", "mask", "legs", "context", "alive", "costs")}

    def before(self, env: EDVRPEnv, mask=None, legs=None, context=None):
        if mask is None:
            mask, legs, context = env.observe()
        self.parts["veh_before"].append(env.cur_veh)
        self.parts["mask"].append(mask)
        self.parts["legs"].append(legs)
        self.parts["context"].append(context)
        self.parts["alive"].append(~env.done)

    def after(self, node, entrance, costs):
        self.parts["node"].append(node)
        self.parts["entrance"].append(entrance)
        self.parts["costs"].append(costs)

    def record(self) -> Record:
        return Record(**{k: torch.stack(v, 1) for k, v in self.parts.items()})


def plan_actions(inst: InstanceBatch, plans: list[Plan]) -> tuple[torch.Tensor, torch.Tensor]:
    """The action sequences (nodes (B, T), entrances (B, T)) that make the environment work
    ``plans`` (one per instance): per non-empty route in :func:`decoding_order` its start node, its lines
    (entrances through any relabelling), its end node — except after the very last line, which
    closes its route by itself; finished rows are padded with the no-op (0, 0)."""
    m = inst.n_vehicles
    flipped = inst.flipped.tolist()
    seqs = []
    for b, plan in enumerate(plans):
        busy = decoding_order(plan, inst.member[b].tolist(), inst.waits_on[b].tolist())
        if busy is None:
            raise ValueError(f"plan {b}: no vehicle order in which the environment can decode it (headland precedence)")
        seq = []
        for k in busy:
            seq.append((k, 0))
            seq.extend((2 * m + j, int(e) ^ int(flipped[b][j])) for j, e in plan.routes[k])
            if k != busy[-1]:
                seq.append((m + k, 0))
        seqs.append(seq)
    t = max(len(s) for s in seqs)
    node = torch.zeros((len(seqs), t), dtype=torch.long)
    ent = torch.zeros((len(seqs), t), dtype=torch.long)
    for b, seq in enumerate(seqs):
        node[b, : len(seq)] = torch.tensor([a for a, _ in seq])
        ent[b, : len(seq)] = torch.tensor([e for _, e in seq])
    return node, ent


def decoding_order(plan: Plan, member: list[int], waits_on: list[int]) -> list[int] | None:
    """The non-empty routes in an order the environment can decode them: vehicle index order
    where the headland precedence allows it, else the first order (by index, greedily) in which
    every waiting task comes after all members of its group; ``None`` if there is none (the
    routes wait on each other across vehicles, as a driven plan may)."""
    busy = [k for k, r in enumerate(plan.routes) if r]
    if not any(w >= 0 for w in waits_on):
        return busy
    left: dict[int, int] = {}
    for g in member:
        if g >= 0:
            left[g] = left.get(g, 0) + 1

    def fits(route, left) -> dict | None:
        left = dict(left)
        for j, _ in route:
            if waits_on[j] >= 0 and left.get(waits_on[j], 0) > 0:
                return None
            if member[j] >= 0:
                left[member[j]] -= 1
        return left

    order = []
    while busy:
        for k in busy:
            after = fits(plan.routes[k], left)
            if after is not None:
                order.append(k)
                busy.remove(k)
                left = after
                break
        else:
            return None
    return order


def decodable(plan: Plan, member: list[int], waits_on: list[int]) -> Plan:
    """``plan`` made decodable (:func:`decoding_order` finds an order): for the vehicle order that
    needs fewest moves (every order tried up to 6 routes, else index order), each waiting task
    that would come before a member of its group is moved to just after the group's last member
    on the route decoded last among those holding its members — the projection of a teacher's
    plan onto what the network can build (at inference, ``Precedence.order`` may move rounds
    across routes again)."""
    if decoding_order(plan, member, waits_on) is not None:
        return plan
    busy = [k for k, r in enumerate(plan.routes) if r]
    orders = permutations(busy) if len(busy) <= 6 else [tuple(busy)]

    def late(order) -> list[tuple[int, int]]:
        """(vehicle, position) of the waiting tasks out of place in this vehicle order."""
        rank = {k: n for n, k in enumerate(order)}
        last = {}  # group -> (rank of vehicle, position) of its last member in decoding order
        for k in order:
            for p, (j, _) in enumerate(plan.routes[k]):
                if member[j] >= 0:
                    last[member[j]] = max(last.get(member[j], (-1, -1)), (rank[k], p))
        return [
            (k, p)
            for k in order
            for p, (j, _) in enumerate(plan.routes[k])
            if waits_on[j] >= 0 and last.get(waits_on[j], (-1, -1)) > (rank[k], p)
        ]

    best = min(orders, key=lambda o: len(late(o)))
    out = set(late(best))
    rank = {k: n for n, k in enumerate(best)}
    routes = [[t for p, t in enumerate(r) if (k, p) not in out] for k, r in enumerate(plan.routes)]
    for k, p in sorted(out):
        task = plan.routes[k][p]
        g = waits_on[task[0]]
        holders = [h for h in best if any(member[j] == g for j, _ in routes[h])]
        h = max(holders, key=rank.__getitem__)
        at = max(q for q, (j, _) in enumerate(routes[h]) if member[j] == g) + 1
        while at < len(routes[h]) and waits_on[routes[h][at][0]] == g:  # after rounds moved there before
            at += 1
        routes[h].insert(at, task)
    return Plan.from_lists(routes)


def plans_from_record(inst: InstanceBatch, rec: Record, vehicles_per_instance: list[int]) -> list[Plan]:
    """One Plan per instance (entrances mapped back through any relabelling)."""
    m = inst.n_vehicles
    node = rec.node.numpy()
    ent = rec.entrance.numpy()
    veh = rec.veh_before.numpy()
    alive = rec.alive.numpy()
    flipped = inst.flipped.numpy()
    plans = []
    for b, n_veh in enumerate(vehicles_per_instance):
        routes = [[] for _ in range(n_veh)]
        sel = alive[b] & (node[b] >= 2 * m)
        for j, e, k in zip(node[b][sel] - 2 * m, ent[b][sel], veh[b][sel]):
            routes[k].append((int(j), int(e) ^ int(flipped[b, j])))
        plans.append(Plan.from_lists(routes))
    return plans
