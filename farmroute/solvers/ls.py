"""``ls``: greedy construction + local search inside an iterated local search (ILS).

Neighbourhoods (every candidate of a neighbourhood is scored at once in numpy):

- **2-opt with entrance flips** inside a route: reversing a stretch flips its entrances, so only
  the two boundary legs change (D is symmetric: ``D[i,j,a,b] = D[j,i,b,a]``); a stretch of one
  line is an entrance flip;
- **or-opt / relocate**: a stretch of 1–3 lines moves to any position of any route (its own or
  another vehicle's), forwards or reversed;
- **exchange**: two lines of different vehicles swap places, each with its best entrance.

The objective is the plan's (distance, time or fuel); for time the makespan with ties broken by
the total transfer time, so moves that shorten the longest route win and the others tidy up.
Each vehicle's legs are costed in the objective's unit on its own tables: metres (D/O/E) for
distance, seconds of its speed profile (``graph.travel``) for time and fuel, so that a stretch
moved to another vehicle is re-priced on that vehicle's tables.
The ILS perturbs by ruin and recreate (a random stretch or plot of lines is taken out and put
back by cheapest insertion) and keeps the best plan until the stop criterion says stop.
"""

from __future__ import annotations

import time
from dataclasses import replace
from typing import Any

import numpy as np

from farmroute.plan.costs import between_legs, end_legs
from farmroute.plan.objective import Objective
from farmroute.plan.plan import Plan
from farmroute.plan.result import SolveResult, SolveStats
from farmroute.problem.task_graph import TaskGraph
from farmroute.solvers.base import ordered, register
from farmroute.solvers.greedy import GRANULAR_MIN_LINES, greedy_routes, plot_greedy_routes
from farmroute.solvers.ls_granular import exchange_moves, flat_routes, near_table, relocation_moves, two_opt_moves
from farmroute.solvers.stop import deadline_of

EPS = 1e-9
METRES_MIN_LINES = GRANULAR_MIN_LINES  # from here a graph without travel-time tables is searched in metres
TWO_OPT_GRANULAR_MIN_LINES = 2000  # below, the full scan finds better local optima (888 lines: 24,843 m, 25,707 m)
RUIN_MAX_LINES = 40  # lines ruined at most in one ILS step on a large farm (GRANULAR_MIN_LINES)
BATCH_MIN_LINES = 400  # from here a descent step also applies the best moves on untouched routes


class RouteSearch:
    """Mutable routes of one plan with their per-vehicle transfer (s) and work (W) lengths."""

    def __init__(self, graph: TaskGraph, objective: str, routes, fixed_first: dict | None = None):
        self.g, self.objective = graph, Objective.of(objective)
        self.m = graph.n_vehicles
        self.length = graph.length_m
        # seconds per unit of s, per vehicle: 1 where s is in seconds (or metres for distance)
        self.unit = np.ones(self.m)
        # Dk[k] = Dp[prof[k]]: the transfer table of vehicle k (one per speed profile)
        self.Dp, self.prof = graph.D[None], np.zeros(self.m, dtype=np.int64)
        if self.objective is Objective.DISTANCE:  # transfer s in metres
            self.O, self.E = graph.O, graph.E
        elif graph.times is None and graph.n_lines >= METRES_MIN_LINES:
            # a large farm without travel-time tables: s in metres, each vehicle's seconds at its
            # transfer speed (no table per speed: gigabytes at 4,000 lines)
            self.O, self.E = graph.O, graph.E
            self.unit = 1.0 / graph.transfer_speed_mps
        else:  # transfer s in seconds, each vehicle on its speed profile's tables
            tt = graph.travel
            self.Dp, self.prof = tt.D_s, np.asarray(tt.profile, dtype=np.int64)
            self.O, self.E = tt.O_s, tt.E_s
        views = [self.Dp[q] for q in range(len(self.Dp))]  # one object per profile: ``is`` tells them apart
        self.Dk = [views[int(p)] for p in self.prof]
        vw = graph.work_speed_mps
        self.inv_vw = 1.0 / vw
        self.a = graph.transfer_fuel_lps * self.unit  # L per unit of s (per transfer second: ×1)
        self.b = graph.work_fuel_lps / vw  # L per work metre
        self.tie = 1e-4  # time: ties broken by total transfer time
        self.batch = graph.n_lines >= BATCH_MIN_LINES  # several moves per scan (large farms)
        # relocations beside each line's nearest (large farms): ls_granular
        self.near = near_table(graph.D) if graph.n_lines >= GRANULAR_MIN_LINES else None
        self.plot_index = (
            np.unique(np.asarray(graph.line_plot), return_inverse=True)[1] if self.near is not None else None
        )
        # vehicle -> (line, entrance) that must stay its first task, in that direction
        self.fixed_first = {k: int(v[0]) for k, v in (fixed_first or {}).items()}
        self.lines = [np.array([i for i, _ in r], dtype=np.int64) for r in routes]
        self.ents = [np.array([e for _, e in r], dtype=np.int64) for r in routes]
        self.s = np.array([self.route_transfer(k, self.lines[k], self.ents[k]) for k in range(self.m)])
        self.W = np.array([self.length[li].sum() for li in self.lines])

    # ---- costs ----
    def route_transfer(self, k, li, en) -> float:
        """Transfer of vehicle k working lines ``li`` entered at ``en`` (docs/PROBLEM.md, objectives)."""
        if len(li) == 0:
            return 0.0
        s = self.O[k, li[0], en[0]] + end_legs(self.E, k, li[-1], en[-1])
        if len(li) > 1:
            s += between_legs(self.Dk[k], li, en).sum()
        return float(s)

    def cost(self, s=None, W=None) -> float:
        s = self.s if s is None else s
        W = self.W if W is None else W
        if self.objective is Objective.DISTANCE:
            return float(s.sum())
        if self.objective is Objective.FUEL:
            return float((self.a * s + self.b * W).sum())
        su = s * self.unit
        return float((su + W * self.inv_vw).max() + self.tie * su.sum())

    def cost_two(self, k1, ds1, dw1, k2, ds2, dw2) -> np.ndarray:
        """Objective after changing vehicle k1 by (ds1, dw1) and k2 by (ds2, dw2) (arrays);
        k1 == k2 adds both changes to the one vehicle."""
        if self.objective is Objective.DISTANCE:
            return self.s.sum() + ds1 + ds2 + 0.0 * (dw1 + dw2)
        if self.objective is Objective.FUEL:
            base = (self.a * self.s + self.b * self.W).sum()
            return base + self.a[k1] * ds1 + self.b[k1] * dw1 + self.a[k2] * ds2 + self.b[k2] * dw2
        u = self.unit
        su = self.s * u
        t = su + self.W * self.inv_vw
        ds1, ds2 = ds1 * u[k1], ds2 * u[k2]  # in seconds (×1 where s is)
        if k1 == k2:  # one vehicle changes: add the two changes up
            others = np.delete(t, [k1])
            rest = others.max() if len(others) else 0.0
            t1 = t[k1] + (ds1 + ds2) + (dw1 + dw2) * self.inv_vw[k1]
            return np.maximum(t1, rest) + self.tie * (su.sum() + ds1 + ds2)
        others = np.delete(t, [k1, k2])
        rest = others.max() if len(others) else 0.0
        t1 = t[k1] + ds1 + dw1 * self.inv_vw[k1]
        t2 = t[k2] + ds2 + dw2 * self.inv_vw[k2]
        return np.maximum(np.maximum(t1, t2), rest) + self.tie * (su.sum() + ds1 + ds2)

    # ---- leg helpers on one route ----
    def _in_old(self, k):
        """Cost of the leg into each position of route k (from the start or the previous line)."""
        li, en = self.lines[k], self.ents[k]
        out = np.empty(len(li))
        out[0] = self.O[k, li[0], en[0]]
        out[1:] = between_legs(self.Dk[k], li, en)
        return out

    def _out_old(self, k):
        li, en = self.lines[k], self.ents[k]
        out = np.empty(len(li))
        out[-1] = end_legs(self.E, k, li[-1], en[-1])
        out[:-1] = between_legs(self.Dk[k], li, en)
        return out

    def insertion_deltas(self, k, li, en, entry_line, entry_ent, exit_line, exit_ent) -> np.ndarray:
        """Transfer change of inserting a stretch (entered at entry, left at exit) at each
        position 0..n of route (li, en) of vehicle k."""
        n = len(li)
        if n == 0:
            return np.array([self.O[k, entry_line, entry_ent] + self.E[k, exit_line, exit_ent]])
        D = self.Dk[k]
        into = np.empty(n + 1)
        into[0] = self.O[k, entry_line, entry_ent]
        into[1:] = D[li, entry_line, 1 - en, entry_ent]
        outof = np.empty(n + 1)
        outof[:n] = D[exit_line, li, exit_ent, en]
        outof[n] = self.E[k, exit_line, exit_ent]
        old = np.empty(n + 1)
        old[0] = self.O[k, li[0], en[0]]
        old[n] = end_legs(self.E, k, li[-1], en[-1])
        old[1:n] = between_legs(D, li, en)
        return into + outof - old

    def _lock(self, k) -> int:
        """Positions before this index of route k may not change (a forced first task)."""
        return 1 if k in self.fixed_first and len(self.lines[k]) and self.lines[k][0] == self.fixed_first[k] else 0

    # ---- neighbourhoods: each returns True if it applied an improving move ----
    def two_opt_deltas(self, k) -> np.ndarray | None:
        """Transfer change (n, n) of reversing the stretch p..q of route k (its entrances flipped):
        only the two boundary legs change, exact for a symmetric D. inf where q < p or the
        stretch holds a forced first task; None when nothing of route k may move."""
        li, en = self.lines[k], self.ents[k]
        n = len(li)
        lock = self._lock(k)
        if n - lock < 1:
            return None
        inn, out = self._in_old(k), self._out_old(k)
        p = np.arange(n)[:, None]
        q = np.arange(n)[None, :]
        # new leg into position p: from the exit before p to line q entered at 1 - e_q
        prev_l = np.concatenate([[0], li[:-1]])
        prev_x = np.concatenate([[0], 1 - en[:-1]])
        D = self.Dk[k]
        into = D[prev_l[:, None], li[None, :], prev_x[:, None], (1 - en)[None, :]]
        into[0, :] = self.O[k, li, 1 - en]
        # new leg out of position q: from line p (now left at e_p) to the line after q
        nxt_l = np.concatenate([li[1:], [0]])
        nxt_e = np.concatenate([en[1:], [0]])
        outof = D[li[:, None], nxt_l[None, :], en[:, None], nxt_e[None, :]]
        outof[:, -1] = self.E[k, li, en]
        delta = into + outof - inn[:, None] - out[None, :]
        return np.where((q >= p) & (p >= lock), delta, np.inf)

    def two_opt(self) -> bool:
        """The best reversal of a stretch of one route; from ``TWO_OPT_GRANULAR_MIN_LINES`` lines
        first the best that joins near lines (a full scan reads O(N²) table entries; 3,997 lines,
        distance, 20 s: 153,797 m against 171,215 m), then all."""
        if self.near is not None and self.g.n_lines >= TWO_OPT_GRANULAR_MIN_LINES:
            if self._apply_moves(two_opt_moves(self, flat_routes(self), self.cost()), self._reverse_lines):
                return True
        base = self.cost()
        best: tuple[float, Any, Any] = (base - EPS, None, None)
        extra = []
        for k in range(self.m):
            delta = self.two_opt_deltas(k)
            if delta is None:
                continue
            cand = self.cost_two(k, delta, 0.0, k, 0.0, 0.0)
            idx = np.unravel_index(int(np.argmin(cand)), cand.shape)
            found = (float(cand[idx]), (k, int(idx[0]), int(idx[1])), (k, float(delta[idx]), 0.0, k, 0.0, 0.0))
            best = self._offer(found, best, extra, base)
        return self._commit(best, extra, self._apply_two_opt)

    def _reverse_lines(self, action) -> bool:
        """Reverse route k from line ``first`` to line ``last`` (entrances flipped)."""
        k, first, last = action
        p, q = int(np.flatnonzero(self.lines[k] == first)[0]), int(np.flatnonzero(self.lines[k] == last)[0])
        if p > q:
            return False
        self._apply_two_opt((k, p, q))
        return True

    def _apply_two_opt(self, action) -> None:
        k, p, q = action
        self.lines[k][p : q + 1] = self.lines[k][p : q + 1][::-1].copy()
        self.ents[k][p : q + 1] = 1 - self.ents[k][p : q + 1][::-1]
        self._refresh(k)  # recomputed, not s += d: the delta assumes a symmetric D

    def _offer(self, found, best, extra: list, base: float):
        """A move scanned (value, action, deltas): the better of it and ``best``; on large graphs
        also kept in ``extra`` if it improves on ``base``."""
        if self.batch and found[0] < base - EPS:
            extra.append(found)
        return found if found[0] < best[0] else best

    def _commit(self, best, extra: list, apply) -> bool:
        """Apply ``best`` (value, action, deltas as :meth:`cost_two`'s arguments); from
        ``BATCH_MIN_LINES`` lines on, then each move of ``extra`` (best first) on routes no
        applied move has touched, while it still improves the objective (checked after it)."""
        if best[1] is None:
            return False
        apply(best[1])
        if not self.batch:
            return True
        used = {best[2][0], best[2][3]}
        for _, action, deltas in sorted(extra, key=lambda c: c[0]):
            ks = {deltas[0], deltas[3]}
            now = self.cost()
            if ks & used or not self.cost_two(*deltas) < now - EPS:
                continue
            snap = self.snapshot()
            apply(action)
            if self.cost() < now - EPS:
                used |= ks
            else:
                self.restore(snap)
        return True

    def relocate(self, max_len: int = 3) -> bool:
        """Move a stretch of 1..max_len lines to the best position of any route: every start p
        of every stretch length at once per target route (the first best in (p, route, position)
        order wins, as one move at a time would pick it). From ``GRANULAR_MIN_LINES`` lines on,
        only beside each stretch's nearest lines (:mod:`farmroute.solvers.ls_granular`)."""
        if self.near is not None:
            return self._granular_relocate(max_len)
        base = self.cost()
        best: tuple[float, Any, Any] = (base - EPS, None, None)
        per_pair: dict = {}  # (from, to) -> its best move (batched descents)
        # the makespan's cost_two is the dear part: for time every other route at once
        flat = self.objective is Objective.TIME and not self.batch and self.m > 1
        slots = self._slots() if flat else None
        for ka in range(self.m):
            na = len(self.lines[ka])
            lock = self._lock(ka)
            for L in range(1, min(max_len, na - lock) + 1):
                st = self._stretches(ka, L, lock)
                others = self._other_routes_costs(ka, L, st, slots[ka]) if slots is not None else None
                mins, args, revs = [], [], []
                for kb in range(self.m):
                    if others is not None and kb != ka:
                        fw, bw, cand = others[kb]
                    else:
                        fw, bw, cand = self._relocation_costs(ka, kb, L, st)
                    u = np.argmin(cand, axis=1)
                    rows = np.arange(len(u))
                    mins.append(cand[rows, u])
                    args.append(u)
                    revs.append(bw[rows, u] < fw[rows, u])
                    if self.batch:
                        self._pair_move(per_pair, ka, kb, L, st, np.minimum(fw, bw)[rows, u], mins[-1], u, revs[-1])
                flat = np.stack(mins, axis=1)  # (starts, routes): (p, kb) in the order of a loop
                i = int(np.argmin(flat))
                pi, kb = divmod(i, self.m)
                if flat[pi, kb] < best[0]:
                    action = (ka, int(st["p"][pi]), L, kb, int(args[kb][pi]), bool(revs[kb][pi]))
                    best = (float(flat[pi, kb]), action, (ka, 0.0, 0.0, kb, 0.0, 0.0))
        extra = [c for c in per_pair.values() if c[0] < base - EPS]
        return self._commit(best, extra, self._apply_relocate)

    def _granular_relocate(self, max_len: int) -> bool:
        """Relocations beside the nearest lines; for time, first out of the longest route only
        (the makespan falls only by moves that touch it), then, if none helps, out of all."""
        if self.objective is Objective.TIME and self.m > 1:
            t = self.s * self.unit + self.W * self.inv_vw
            if self._granular_relocate_from([int(np.argmax(t))], max_len):
                return True
        return self._granular_relocate_from(range(self.m), max_len)

    def _granular_relocate_from(self, sources, max_len: int) -> bool:
        base = self.cost()
        flat = flat_routes(self)
        moves = []
        for ka in sources:
            na = len(self.lines[ka])
            lock = self._lock(ka)
            for L in range(1, min(max_len, na - lock) + 1):
                moves += relocation_moves(self, ka, L, self._stretches(ka, L, lock), flat, base)
        return self._apply_moves(moves, self._relocate_lines)

    def _apply_moves(self, moves: list, apply) -> bool:
        """Apply the moves best first, each only while none of the lines it touches has moved
        (its change is then still exact) and it still improves the objective (checked again
        after it); one move only below ``BATCH_MIN_LINES`` lines."""
        touched = np.zeros(self.g.n_lines + 2 * self.m, dtype=bool)
        applied = 0
        for _, action, deltas, lines in sorted(moves, key=lambda mv: mv[0]):
            now = self.cost()
            if touched[lines].any() or not self.cost_two(*deltas) < now - EPS:
                continue
            snap = self.snapshot()
            if apply(action) and self.cost() < now - EPS:
                touched[lines] = True
                applied += 1
                if not self.batch:
                    break
            else:
                self.restore(snap)
        return applied > 0

    def _relocate_lines(self, action) -> bool:
        """Move the stretch ``seg`` (line ids) of route ka before line ``before`` of route kb
        (at its end where ``before`` is kb's end), reversed if ``rev``; False if it is not there."""
        ka, seg, kb, before, rev = action
        p = int(np.flatnonzero(self.lines[ka] == seg[0])[0])
        L = len(seg)
        if tuple(self.lines[ka][p : p + L].tolist()) != seg:
            return False
        seg_l, seg_e = self.lines[ka][p : p + L].copy(), self.ents[ka][p : p + L].copy()
        if rev:
            seg_l, seg_e = seg_l[::-1].copy(), 1 - seg_e[::-1]
        self.lines[ka] = np.concatenate([self.lines[ka][:p], self.lines[ka][p + L :]])
        self.ents[ka] = np.concatenate([self.ents[ka][:p], self.ents[ka][p + L :]])
        at = np.flatnonzero(self.lines[kb] == before)
        u = int(at[0]) if len(at) else len(self.lines[kb])
        self.lines[kb] = np.concatenate([self.lines[kb][:u], seg_l, self.lines[kb][u:]])
        self.ents[kb] = np.concatenate([self.ents[kb][:u], seg_e, self.ents[kb][u:]])
        self._refresh(ka, kb)
        return True

    def _pair_move(self, per_pair: dict, ka, kb, L, st, ins, mins, u, revs) -> None:
        """Keep in ``per_pair[(ka, kb)]`` the best relocation from ka to kb (value, action, deltas)."""
        pi = int(np.argmin(mins))
        value = float(mins[pi])
        if (ka, kb) in per_pair and per_pair[(ka, kb)][0] <= value:
            return
        rem, w = float(st["rem"][pi]), float(st["w_seg"][pi])
        if kb == ka:
            deltas = (ka, rem + float(ins[pi]), 0.0, ka, 0.0, 0.0)
        else:
            deltas = (ka, rem, -w, kb, float(ins[pi]), w)
        per_pair[(ka, kb)] = (value, (ka, int(st["p"][pi]), L, kb, int(u[pi]), bool(revs[pi])), deltas)

    def _apply_relocate(self, action) -> None:
        ka, p, L, kb, u, rev = action
        seg_l, seg_e = self.lines[ka][p : p + L].copy(), self.ents[ka][p : p + L].copy()
        if rev:
            seg_l, seg_e = seg_l[::-1].copy(), 1 - seg_e[::-1]
        self.lines[ka] = np.concatenate([self.lines[ka][:p], self.lines[ka][p + L :]])
        self.ents[ka] = np.concatenate([self.ents[ka][:p], self.ents[ka][p + L :]])
        self.lines[kb] = np.concatenate([self.lines[kb][:u], seg_l, self.lines[kb][u:]])
        self.ents[kb] = np.concatenate([self.ents[kb][:u], seg_e, self.ents[kb][u:]])
        self._refresh(ka, kb)

    def _stretches(self, ka: int, L: int, lock: int) -> dict:
        """Every stretch of L lines of route ka that may move (starts p = lock..n-L): its first
        line and entrance, last line and exit, own legs on ka's tables, work length, and the
        transfer change of taking it out (the route bridged over it)."""
        la, ea = self.lines[ka], self.ents[ka]
        na = len(la)
        p = np.arange(lock, na - L + 1)
        legs = between_legs(self.Dk[ka], la, ea)  # leg j: line j to line j + 1
        internal = np.zeros(len(p))
        w_seg = self.length[la[p]]
        for i in range(L - 1):
            internal = internal + legs[p + i]
            w_seg = w_seg + self.length[la[p + i + 1]]
        inn, out = self._in_old(ka), self._out_old(ka)
        if na == L:
            rem = np.array([-self.s[ka]])
        else:
            q = np.minimum(p + L, na - 1)  # the line after the stretch (where there is one)
            prev = np.maximum(p - 1, 0)
            bridge = np.where(
                p == 0,
                self.O[ka, la[q], ea[q]],
                np.where(
                    p < na - L,
                    self.Dk[ka][la[prev], la[q], 1 - ea[prev], ea[q]],
                    end_legs(self.E, ka, la[prev], ea[prev]),
                ),
            )
            rem = bridge - inn[p] - out[p + L - 1] - internal
        return {
            "p": p,
            "first": (la[p], ea[p]),
            "last": (la[p + L - 1], 1 - ea[p + L - 1]),
            "internal": internal,
            "w_seg": w_seg,
            "rem": rem,
        }

    def _relocation_costs(self, ka: int, kb: int, L: int, st: dict):
        """(forwards, reversed, objective) of putting each stretch of ``st`` at each position of
        route kb (of ka's rest where kb is ka): (starts, positions) arrays, inf before a lock."""
        la, ea = self.lines[ka], self.ents[ka]
        p = st["p"]
        own = st["internal"]  # the stretch's own legs on kb's tables
        if L > 1 and self.Dk[kb] is not self.Dk[ka]:
            legs = between_legs(self.Dk[kb], la, ea)
            own = np.zeros(len(p))
            for i in range(L - 1):
                own = own + legs[p + i]
        if kb == ka:  # into the rest of its own route: one target per start
            j = np.arange(len(la) - L)[None, :]
            idx = np.where(j < p[:, None], j, j + L)
            tgt_l, tgt_e, lock_b = la[idx], ea[idx], self._lock(ka)
        else:
            tgt_l, tgt_e, lock_b = self.lines[kb][None, :], self.ents[kb][None, :], self._lock(kb)
        (f_l, f_e), (t_l, t_x) = st["first"], st["last"]
        fw = self._insertions(kb, tgt_l, tgt_e, f_l, f_e, t_l, t_x) + own[:, None]
        bw = self._insertions(kb, tgt_l, tgt_e, t_l, t_x, f_l, f_e) + own[:, None]  # reversed, flipped
        fw[:, :lock_b] = np.inf
        bw[:, :lock_b] = np.inf
        rem, w_seg = st["rem"][:, None], st["w_seg"][:, None]
        if kb == ka:
            return fw, bw, self.cost_two(ka, rem + np.minimum(fw, bw), 0.0, ka, 0.0, 0.0)
        return fw, bw, self.cost_two(ka, rem, -w_seg, kb, np.minimum(fw, bw), w_seg)

    def _other_routes_costs(self, ka: int, L: int, st: dict, slots) -> dict:
        """For the makespan, :meth:`_relocation_costs` into every other route at once: {kb: (forwards, reversed,
        objective)}, each a view of one (starts, slots) array whose slots are every route's
        positions in route order — the same values, bitwise, as route by route (the same sums
        in the same order), in a few array operations instead of a few per route."""
        k, pl, px, nl, ne, old, bounds = slots
        (f_l, f_e), (t_l, t_x) = st["first"], st["last"]
        own = self._own_legs(ka, L, st, k)
        fw = self._slot_insertions(slots, f_l, f_e, t_l, t_x) + own
        bw = self._slot_insertions(slots, t_l, t_x, f_l, f_e) + own
        locked = np.zeros(len(k), dtype=bool)
        for kb, (a, _) in bounds.items():
            locked[a] = self._lock(kb) == 1
        fw[:, locked] = np.inf
        bw[:, locked] = np.inf
        cand = self._cost_two_others(
            ka, st["rem"][:, None], -st["w_seg"][:, None], k, np.minimum(fw, bw), st["w_seg"][:, None]
        )
        return {kb: (fw[:, a:b], bw[:, a:b], cand[:, a:b]) for kb, (a, b) in bounds.items()}

    def _slots(self) -> list:
        """For each route ka: every insertion position of every other route, in route order —
        vehicle, the line before (-1: the start) and its exit end, the line after (-1: the end)
        and its entrance, the leg there now (an empty route: none, 0) — and each route's slot
        range."""
        parts = []
        for kb in range(self.m):
            li, en = self.lines[kb], self.ents[kb]
            n = len(li)
            o = np.zeros(n + 1)
            if n:
                o[0] = self.O[kb, li[0], en[0]]
                o[n] = end_legs(self.E, kb, li[-1], en[-1])
                o[1:n] = between_legs(self.Dk[kb], li, en)
            cols = (np.full(n + 1, kb), np.r_[-1, li], np.r_[0, 1 - en], np.r_[li, -1], np.r_[en, 0], o)
            parts.append(cols)
        out = []
        for ka in range(self.m):
            keep = [kb for kb in range(self.m) if kb != ka]
            bounds, a = {}, 0
            for kb in keep:
                n = len(parts[kb][0])
                bounds[kb] = (a, a + n)
                a += n
            cat = [np.concatenate([parts[kb][c] for kb in keep]) for c in range(6)]
            out.append((*cat, bounds))
        return out

    def _slot_insertions(self, slots, entry_line, entry_ent, exit_line, exit_ent) -> np.ndarray:
        """:meth:`_insertions` at every slot at once: (stretches, slots)."""
        k, pl, px, nl, ne, old, _ = slots
        prof = self.prof[k]
        el, ee, xl, xe = entry_line[:, None], entry_ent[:, None], exit_line[:, None], exit_ent[:, None]
        start, end = pl < 0, nl < 0
        into = np.where(start, self.O[k, el, ee], self.Dp[prof, np.maximum(pl, 0), el, px, ee])
        outof = np.where(end, self.E[k, xl, xe], self.Dp[prof, xl, np.maximum(nl, 0), xe, ne])
        return into + outof - old

    def _own_legs(self, ka: int, L: int, st: dict, k: np.ndarray) -> np.ndarray:
        """The stretch's own legs on each slot's vehicle's tables: (stretches, slots)."""
        own_a = st["internal"]
        if L == 1 or len(self.Dp) == 1:  # the same legs on every table
            return own_a[:, None]
        la, ea, p = self.lines[ka], self.ents[ka], st["p"]
        by_prof = []
        for q in range(len(self.Dp)):
            if self.Dp[q] is self.Dk[ka]:
                by_prof.append(own_a)
                continue
            legs = between_legs(self.Dp[q], la, ea)
            own = np.zeros(len(p))
            for i in range(L - 1):
                own = own + legs[p + i]
            by_prof.append(own)
        return np.stack(by_prof)[self.prof[k]].T

    def _cost_two_others(self, k1: int, ds1, dw1, k2: np.ndarray, ds2, dw2) -> np.ndarray:
        """The makespan branch of :meth:`cost_two` with k2 an array (one vehicle per slot, none of
        them k1): the same sums in the same order (only the makespan scan uses it)."""
        u = self.unit
        su = self.s * u
        t = su + self.W * self.inv_vw
        ds1, ds2 = ds1 * u[k1], ds2 * u[k2]
        order = np.argsort(-t, kind="stable").tolist()[:3]  # the largest apart from k1 and kb
        rest_of = np.zeros(self.m)
        for kb in range(self.m):
            rest_of[kb] = next((t[j] for j in order if j != k1 and j != kb), 0.0)
        t1 = t[k1] + ds1 + dw1 * self.inv_vw[k1]
        t2 = t[k2] + ds2 + dw2 * self.inv_vw[k2]
        return np.maximum(np.maximum(t1, t2), rest_of[k2]) + self.tie * (su.sum() + ds1 + ds2)

    def _insertions(self, k, tgt_l, tgt_e, entry_line, entry_ent, exit_line, exit_ent) -> np.ndarray:
        """:meth:`insertion_deltas` for many stretches (entry and exit arrays, one per row) into
        targets ``tgt_l``/``tgt_e`` (one row per stretch, or one row for all): (rows, n + 1)."""
        rows, n = len(entry_line), tgt_l.shape[1]
        if n == 0:
            return (self.O[k, entry_line, entry_ent] + self.E[k, exit_line, exit_ent])[:, None]
        D = self.Dk[k]
        el, ee = entry_line[:, None], entry_ent[:, None]
        xl, xe = exit_line[:, None], exit_ent[:, None]
        into = np.empty((rows, n + 1))
        into[:, 0] = self.O[k, entry_line, entry_ent]
        into[:, 1:] = D[tgt_l, el, 1 - tgt_e, ee]
        outof = np.empty((rows, n + 1))
        outof[:, :n] = D[xl, tgt_l, xe, tgt_e]
        outof[:, n] = self.E[k, exit_line, exit_ent]
        old = np.empty((tgt_l.shape[0], n + 1))
        old[:, 0] = self.O[k, tgt_l[:, 0], tgt_e[:, 0]]
        old[:, n] = end_legs(self.E, k, tgt_l[:, -1], tgt_e[:, -1])
        old[:, 1:n] = between_legs(D, tgt_l, tgt_e)
        return into + outof - old

    def exchange(self) -> bool:
        """Swap one line of vehicle A with one of vehicle B, each with its best entrance (from
        ``GRANULAR_MIN_LINES`` lines on, B's line among the nearest to A's)."""
        if self.near is not None:
            return self._granular_exchange()
        base = self.cost()
        best: tuple[float, Any, Any] = (base - EPS, None, None)
        extra = []
        for ka in range(self.m):
            for kb in range(ka + 1, self.m):
                la, lb = self.lines[ka], self.lines[kb]
                if len(la) == 0 or len(lb) == 0:
                    continue
                dA, eA = self._replace_deltas(ka, lb)  # (na, nb): line q of B at position p of A
                dB, eB = self._replace_deltas(kb, la)  # (nb, na)
                dw = self.length[lb][None, :] - self.length[la][:, None]
                cand = self.cost_two(ka, dA, dw, kb, dB.T, -dw)
                p, q = np.unravel_index(int(np.argmin(cand)), cand.shape)
                action = (ka, kb, int(p), int(q), int(eA[p, q]), int(eB[q, p]))
                found = (
                    float(cand[p, q]),
                    action,
                    (ka, float(dA[p, q]), float(dw[p, q]), kb, float(dB[q, p]), -float(dw[p, q])),
                )
                best = self._offer(found, best, extra, base)
        return self._commit(best, extra, self._apply_exchange)

    def _granular_exchange(self) -> bool:
        return self._apply_moves(exchange_moves(self, flat_routes(self), self.cost()), self._exchange_lines)

    def _exchange_lines(self, action) -> bool:
        ka, kb, x, y, ex, ey = action
        p, q = int(np.flatnonzero(self.lines[ka] == x)[0]), int(np.flatnonzero(self.lines[kb] == y)[0])
        self.lines[ka][p], self.ents[ka][p] = y, ex
        self.lines[kb][q], self.ents[kb][q] = x, ey
        self._refresh(ka, kb)
        return True

    def _apply_exchange(self, action) -> None:
        ka, kb, p, q, ea, eb = action
        xa, xb = self.lines[ka][p], self.lines[kb][q]
        self.lines[ka][p], self.ents[ka][p] = xb, ea
        self.lines[kb][q], self.ents[kb][q] = xa, eb
        self._refresh(ka, kb)

    def cross(self) -> bool:
        """2-opt* between two vehicles: A keeps a[:p] and takes b[q:], B keeps b[:q] and takes a[p:]
        (p = 0 and q = 0 swap whole routes)."""
        base = self.cost()
        best: tuple[float, Any, Any] = (base - EPS, None, None)
        extra = []
        for ka in range(self.m):
            for kb in range(ka + 1, self.m):
                da, dwa, db, dwb = self._cross_deltas(ka, kb)
                if da is None:
                    continue
                cand = self.cost_two(ka, da, dwa, kb, db, dwb)
                p, q = np.unravel_index(int(np.argmin(cand)), cand.shape)
                deltas = (ka, float(da[p, q]), float(dwa[p, q]), kb, float(db[p, q]), float(dwb[p, q]))
                found = (float(cand[p, q]), (ka, kb, int(p), int(q)), deltas)
                best = self._offer(found, best, extra, base)
        return self._commit(best, extra, self._apply_cross)

    def _apply_cross(self, action) -> None:
        ka, kb, p, q = action
        la, ea, lb, eb = self.lines[ka], self.ents[ka], self.lines[kb], self.ents[kb]
        self.lines[ka], self.lines[kb] = np.concatenate([la[:p], lb[q:]]), np.concatenate([lb[:q], la[p:]])
        self.ents[ka], self.ents[kb] = np.concatenate([ea[:p], eb[q:]]), np.concatenate([eb[:q], ea[p:]])
        self._refresh(ka, kb)

    def _head_tail(self, k, other):
        """Per cut point c (0..n): transfer of the head r[:c] up to its last line (no return),
        internal transfer of the tail r[c:] (on the tables of vehicle ``other``, which takes it),
        work lengths of both."""
        li, en = self.lines[k], self.ents[k]
        n = len(li)
        legs = between_legs(self.Dk[k], li, en) if n > 1 else np.zeros(0)
        head = np.zeros(n + 1)
        if n:
            head[1:] = self.O[k, li[0], en[0]] + np.concatenate([[0.0], np.cumsum(legs)])
        if self.Dk[other] is not self.Dk[k] and n > 1:
            legs = between_legs(self.Dk[other], li, en)
        tail = np.zeros(n + 1)
        if n > 1:
            tail[: n - 1] = np.cumsum(legs[::-1])[::-1]
        work = np.concatenate([[0.0], np.cumsum(self.length[li])])
        return head, tail, work

    def _cross_deltas(self, ka, kb):
        la, ea, lb, eb = self.lines[ka], self.ents[ka], self.lines[kb], self.ents[kb]
        na, nb = len(la), len(lb)
        if na + nb == 0:
            return None, None, None, None
        lock_a, lock_b = self._lock(ka), self._lock(kb)
        ha, ta, wa = self._head_tail(ka, kb)
        hb, tb, wb = self._head_tail(kb, ka)

        def new_cost(k, h, l_h, e_h, t, l_t, e_t, n_h, n_t):
            """Transfer of vehicle k doing head (cut p of its own route) then tail (from q of the other)."""
            p = np.arange(n_h + 1)[:, None]
            q = np.arange(n_t + 1)[None, :]
            total = np.broadcast_to(h[:, None], (n_h + 1, n_t + 1)).copy()
            has_head, has_tail = p > 0, q < n_t
            lh = np.concatenate([[0], l_h])[:, None]  # last head line l_h[p-1] (row p)
            xh = np.concatenate([[0], 1 - e_h])[:, None]
            lt = np.concatenate([l_t, [0]])[None, :]
            et = np.concatenate([e_t, [0]])[None, :]
            join = np.where(has_head, self.Dk[k][lh, lt, xh, et], self.O[k, lt, et])
            total += np.where(has_tail, join + t[None, :], 0.0)
            last_l = np.where(has_tail, l_t[-1] if n_t else 0, lh)  # the tail ends where its route ended
            last_x = np.where(has_tail, (1 - e_t[-1]) if n_t else 0, xh)
            back = self.E[k, last_l, last_x]
            total += np.where(has_head | has_tail, back, 0.0)
            return total

        new_a = new_cost(ka, ha, la, ea, tb, lb, eb, na, nb)  # (na+1, nb+1)
        new_b = new_cost(kb, hb, lb, eb, ta, la, ea, nb, na).T  # (na+1, nb+1)
        da = new_a - self.s[ka]
        db = new_b - self.s[kb]
        dwa = (wa[:, None] + (wb[-1] - wb)[None, :]) - self.W[ka]
        dwb = (wb[None, :] + (wa[-1] - wa)[:, None]) - self.W[kb]
        if lock_a:
            da[:lock_a, :] = np.inf
        if lock_b:
            da[:, :lock_b] = np.inf
        return da, dwa, db, dwb

    def _replace_deltas(self, k, new_lines):
        """Transfer change of putting each of ``new_lines`` in place of each line of route k,
        with the better entrance: (delta (n, c), entrance (n, c))."""
        li, en = self.lines[k], self.ents[k]
        inn, out = self._in_old(k), self._out_old(k)
        y = new_lines[None, :, None]
        b = np.arange(2)[None, None, :]
        prev_l = np.concatenate([[0], li[:-1]])[:, None, None]
        prev_x = np.concatenate([[0], 1 - en[:-1]])[:, None, None]
        D = self.Dk[k]
        into = D[prev_l, y, prev_x, b]
        into[0] = self.O[k, new_lines[:, None], np.arange(2)[None, :]]
        nxt_l = np.concatenate([li[1:], [0]])[:, None, None]
        nxt_e = np.concatenate([en[1:], [0]])[:, None, None]
        outof = D[y, nxt_l, 1 - b, nxt_e]
        outof[-1] = self.E[k, new_lines[:, None], 1 - np.arange(2)[None, :]]
        total = into + outof - (inn + out)[:, None, None]
        e_best = np.argmin(total, axis=2)
        d = np.take_along_axis(total, e_best[..., None], axis=2)[..., 0]
        d[: self._lock(k)] = np.inf
        return d, e_best

    def _refresh(self, *ks):
        for k in set(ks):
            self.s[k] = self.route_transfer(k, self.lines[k], self.ents[k])
            self.W[k] = float(self.length[self.lines[k]].sum())

    def descend(self, stop=None) -> bool:
        """Local search to a local optimum (True), or until ``stop`` (False: it may go on from here)."""
        moves = (
            (self.two_opt, self.relocate, self.exchange, self.cross) if self.m > 1 else (self.two_opt, self.relocate)
        )
        while True:
            if stop is not None and stop():
                return False
            before = self.cost()
            for move in moves:
                snap = self.snapshot()
                if move():
                    if self.cost() < before - EPS:
                        break
                    self.restore(snap)  # a move must really improve (guards against cycling)
            else:
                return True

    # ---- perturbation ----
    def ruin_recreate(self, rng: np.random.Generator, fraction: float) -> None:
        n = self.g.n_lines
        most = n if n <= 8 else max(2, int(round(fraction * n)))  # small instances: ruin up to all
        if self.near is not None:  # large farms: a local ruin, repaired by a short descent
            most = min(most, RUIN_MAX_LINES)
        count = int(rng.integers(1, most + 1))
        removed: list[int] = []
        if rng.random() < 0.5:  # a random stretch of one route
            ks = [k for k in range(self.m) if len(self.lines[k]) > self._lock(k)]
            if ks:
                k = ks[int(rng.integers(len(ks)))]
                lo = self._lock(k)
                n_k = len(self.lines[k])
                L = min(count, n_k - lo)
                p = int(rng.integers(lo, n_k - L + 1))
                removed = self.lines[k][p : p + L].tolist()
        if not removed:  # random lines anywhere
            movable = [int(x) for k in range(self.m) for x in self.lines[k][self._lock(k) :]]
            if not movable:
                return
            removed = rng.choice(movable, size=min(count, len(movable)), replace=False).tolist()
        if self.m > 1 and rng.random() < 0.15:  # hand a whole route to another vehicle
            self.swap_routes(rng)
        gone = set(removed)
        for k in range(self.m):
            keep = np.array([x not in gone for x in self.lines[k]], dtype=bool)
            self.lines[k], self.ents[k] = self.lines[k][keep], self.ents[k][keep]
        self._refresh(*range(self.m))
        for x in rng.permutation(removed):
            self.insert_best(int(x))

    def swap_routes(self, rng: np.random.Generator) -> None:
        ka, kb = rng.choice(self.m, size=2, replace=False)
        if self._lock(ka) or self._lock(kb):
            return
        self.lines[ka], self.lines[kb] = self.lines[kb], self.lines[ka]
        self.ents[ka], self.ents[kb] = self.ents[kb], self.ents[ka]
        for k in (ka, kb):
            if rng.random() < 0.5:
                self.lines[k], self.ents[k] = self.lines[k][::-1].copy(), 1 - self.ents[k][::-1]
        self._refresh(ka, kb)

    def insert_best(self, x: int) -> None:
        best: tuple[float, Any] = (np.inf, None)
        w = float(self.length[x])
        for k in range(self.m):
            d0 = self.insertion_deltas(k, self.lines[k], self.ents[k], x, 0, x, 1)
            d1 = self.insertion_deltas(k, self.lines[k], self.ents[k], x, 1, x, 0)
            lock = self._lock(k)
            d0[:lock] = np.inf
            d1[:lock] = np.inf
            d = np.minimum(d0, d1)
            cand = self.cost_two(k, d, w, k, 0.0, 0.0)
            u = int(np.argmin(cand))
            if cand[u] < best[0]:
                best = (float(cand[u]), (k, u, 0 if d0[u] <= d1[u] else 1))
        k, u, e = best[1]
        self.lines[k] = np.concatenate([self.lines[k][:u], [x], self.lines[k][u:]]).astype(np.int64)
        self.ents[k] = np.concatenate([self.ents[k][:u], [e], self.ents[k][u:]]).astype(np.int64)
        self._refresh(k)

    def snapshot(self):
        return [li.copy() for li in self.lines], [en.copy() for en in self.ents], self.s.copy(), self.W.copy()

    def restore(self, snap) -> None:
        lines, ents, s, W = snap
        self.lines, self.ents = [li.copy() for li in lines], [en.copy() for en in ents]
        self.s, self.W = s.copy(), W.copy()

    def routes(self):
        return [list(zip(li.tolist(), en.tolist())) for li, en in zip(self.lines, self.ents)]


class ILSChain:
    """One iterated-local-search chain: :meth:`begin` descends from the start; each
    :meth:`step` then ruins and recreates the best plan, descends, and keeps the result if it is
    no worse. ``time_s`` is the time the chain has used."""

    def __init__(
        self, graph: TaskGraph, objective: str, routes, seed: int, fixed_first: dict | None = None, out_of_time=None
    ):
        self.rng = np.random.default_rng(seed)
        self.rs = RouteSearch(graph, objective, routes, fixed_first)
        self.out_of_time = out_of_time
        self.best_cost, self.best = self.rs.cost(), self.rs.snapshot()
        self.curve: list[float] = []
        self.iterations = 0
        self.time_s = 0.0
        self.begun = False

    def begin(self) -> float:
        """The descent from the start."""
        t0 = time.perf_counter()
        self.rs.descend(self.out_of_time)
        self.best_cost, self.best = self.rs.cost(), self.rs.snapshot()
        self.curve = [self.best_cost]
        self.begun = True
        self.time_s += time.perf_counter() - t0
        return self.best_cost

    def step(self) -> float:
        if not self.begun:
            return self.begin()
        t0 = time.perf_counter()
        rs, rng = self.rs, self.rng
        self.iterations += 1
        rs.restore(self.best)
        rs.ruin_recreate(rng, fraction=float(rng.uniform(0.05, 0.3)))
        rs.descend(self.out_of_time)
        c = rs.cost()
        if c <= self.best_cost + EPS:  # equal cost accepted: walk across plateaus
            self.best_cost, self.best = c, rs.snapshot()
        self.curve.append(self.best_cost)
        self.time_s += time.perf_counter() - t0
        return self.best_cost

    def routes(self):
        self.rs.restore(self.best)
        return self.rs.routes()


def _out_of_time(stop):
    deadline = deadline_of(stop)
    return (lambda: time.perf_counter() > deadline) if deadline is not None else None


def iterated_local_search(
    graph: TaskGraph, objective: str, routes, stop, seed: int, progress=None, fixed_first: dict | None = None
):
    chain = ILSChain(graph, objective, routes, seed, fixed_first, _out_of_time(stop))
    chain.begin()
    while not stop(chain.best_cost):
        chain.step()
        if progress is not None:
            progress(chain.iterations, 0, chain.best_cost)
    return chain.routes(), {"iterations": chain.iterations, "convergence": chain.curve}


def portfolio_search(
    graph: TaskGraph,
    objective: str,
    starts: list,
    seeds: list[int],
    stop,
    progress=None,
    fixed_first: dict | None = None,
):
    """ILS chains from several starts sharing the time: the chain that has used the least time
    goes next (ties: the earlier start), its first turn being its descent from the start; the
    best plan of all wins. A chain with ls's start and seed follows ls's trajectory exactly."""
    out_of_time = _out_of_time(stop)
    chains = [ILSChain(graph, objective, r, sd, fixed_first, out_of_time) for r, sd in zip(starts, seeds)]
    it = 0
    while not stop(min(c.best_cost for c in chains)):
        chain = min(chains, key=lambda c: c.time_s)
        chain.step()
        it += 1
        if progress is not None:
            progress(it, 0, min(c.best_cost for c in chains))
    win = min(range(len(chains)), key=lambda i: (chains[i].best_cost, i))
    return chains[win].routes(), {
        "chains": [
            {"iterations": c.iterations, "time_s": round(c.time_s, 3), "objective": c.best_cost} for c in chains
        ],
        "winner": win,
        "iterations": it,
        "convergence": chains[win].curve,
    }


@register(
    "ls",
    "greedy construction + local search (2-opt, or-opt, relocate, exchange) in an ILS",
    capabilities=("fixed_first", "progress", "precedence", "resources", "speeds"),
)
def solve_ls(
    graph: TaskGraph,
    objective: str,
    stop,
    seed: int,
    progress=None,
    fixed_first: dict | None = None,
    precedence=None,
) -> SolveResult:
    if graph.has_resources:
        return _solve_ls_resources(graph, objective, stop, seed, progress, fixed_first)
    start = large_farm_start(graph, objective, fixed_first)
    routes, stats = iterated_local_search(
        graph, objective, [list(r) for r in start], stop, seed, progress, fixed_first=fixed_first
    )
    result = SolveResult(Plan.from_lists(routes), stats=search_stats(stats))
    return ordered(result, precedence, objective, fixed_first, alternatives=(Plan.from_lists(start),))


def large_farm_start(graph: TaskGraph, objective: str, fixed_first: dict | None = None) -> list:
    """ls's start: the greedy construction, and on a large farm (GRANULAR_MIN_LINES lines or more)
    the best of it, the greedy by whole plots, which keeps each vehicle in one region of the farm
    (on 4,000 lines less than half the transfer of line by line), and for time the plots' tour
    for distance split into balanced stretches (:mod:`farmroute.solvers.split`)."""
    start = greedy_routes(graph, objective, fixed_first)
    if graph.n_lines < GRANULAR_MIN_LINES:
        return start
    from farmroute.plan.evaluate import evaluate

    starts = [start, plot_greedy_routes(graph, objective, fixed_first)]
    if not fixed_first:
        starts += tour_starts(graph, objective)
    value = [evaluate(graph, Plan.from_lists(r), objective).objective(objective) for r in starts]
    return starts[int(np.argmin(value))]


def tour_starts(graph: TaskGraph, objective: str) -> list:
    """Starts from the plots' tour (:mod:`farmroute.solvers.plot_tour`), one per group of
    vehicles that share a start and an end: for distance and fuel the whole tour for each
    vehicle; for time (several vehicles) also the tour, and the greedy by whole plots for
    distance, split into balanced stretches (:mod:`farmroute.solvers.split`)."""
    from farmroute.solvers.plot_tour import plot_tour

    m = graph.n_vehicles
    ends = [(graph.O[k].tobytes(), graph.E[k].tobytes()) for k in range(m)]
    starts, tours = [], []
    for pair in dict.fromkeys(ends):
        group = [k for k in range(m) if ends[k] == pair]
        tour = plot_tour(graph, group[0])
        tours.append(tour)
        for k in group:
            starts.append([tour if q == k else [] for q in range(m)])
    if objective == "time" and m > 1:
        from farmroute.solvers.split import balanced_starts

        tours.append([t for r in plot_greedy_routes(graph, "distance") for t in r])
        for tour in tours:
            starts += balanced_starts(graph, tour)
    return starts


RESOURCE_SHARE = 0.5  # of the time limit for the moves scored with stops (tanks and shifts)


def _solve_ls_resources(graph: TaskGraph, objective: str, stop, seed: int, progress, fixed_first) -> SolveResult:
    """Tanks and shifts: the sequence search on the graph without them, then the moves scored
    with the stops (:func:`with_resources`)."""
    from farmroute.plan.precedence import Precedence

    def sequences(base, first):
        return solve_ls(base, objective, first, seed, progress, fixed_first, Precedence.of(base))

    return with_resources(graph, objective, stop, seed, fixed_first, sequences)


def with_resources(graph: TaskGraph, objective: str, stop, seed: int, fixed_first, sequences) -> SolveResult:
    """A sequence solver made to plan tanks and shifts: ``sequences(graph.base, stop)`` for
    ``1 - RESOURCE_SHARE`` of the time limit (ordered for the headland precedence), then the
    moves scored with the stops placed (:mod:`farmroute.solvers.ls_resources`) for the rest;
    ``solve`` places the final stops. The sequence solver's record is kept."""
    from farmroute.solvers.ls_resources import ResourceSearch
    from farmroute.solvers.stop import MaxRuntime, MultipleCriteria

    deadline = deadline_of(stop)
    first = stop
    if deadline is not None:
        first = MultipleCriteria([stop, MaxRuntime(max(0.0, deadline - time.perf_counter()) * (1 - RESOURCE_SHARE))])
        first.start()
    seq = sequences(graph.base, first)
    search = ResourceSearch(graph, objective, seq.plan.routes, seed, fixed_first)
    routes, more = search.run(deadline)
    details = {**dict(seq.stats.details or {}), **more}
    # the search scores without the headland waits: the evaluator, stops placed, has the last word
    plan = _better(graph, objective, Plan.from_lists(routes), Plan.from_lists(seq.plan.routes))
    return seq.replace(plan=plan, stats=replace(seq.stats, details=details))


def _better(graph: TaskGraph, objective: str, *plans: Plan) -> Plan:
    """The best of ``plans`` by the evaluator with their stops placed; plans whose drive breaks a
    tank or a day lose (the first plan if every one does: solve reports it)."""
    from farmroute.plan.evaluate import evaluate
    from farmroute.plan.stops import Infeasible, place_stops

    best, best_val = plans[0], np.inf
    for p in plans:
        try:
            placed = place_stops(graph, p.without_stops(), objective) if p.stops is None else p
        except Infeasible:
            continue
        ev = evaluate(graph, placed)
        if ev.use is not None and ev.use.violations:
            continue
        if ev.objective(objective) < best_val - 1e-9:
            best, best_val = placed, ev.objective(objective)
    return best


def search_stats(stats: dict) -> SolveStats:
    """SolveStats of a local search's record (iterations, convergence; the rest as details)."""
    details = {k: v for k, v in stats.items() if k not in ("iterations", "convergence")}
    return SolveStats(
        convergence=tuple(stats.get("convergence", ())), iterations=int(stats.get("iterations", 0)), details=details
    )


def polish(graph: TaskGraph, objective: str, plan: Plan, stop, seed: int = 0) -> tuple[Plan, dict]:
    """Improve any plan with the same iterated local search (``--polish``): the plan and the
    search's record (iterations, convergence)."""
    from farmroute.plan.precedence import Precedence

    if graph.has_resources:  # the sequences polished, then the moves scored with the stops
        return _polish_resources(graph, objective, plan, stop, seed)
    routes, stats = iterated_local_search(graph, objective, [list(r) for r in plan.routes], stop, seed)
    # searched without the headland waits: ordered for them, and the plan it started from competes
    return Precedence.of(graph).order(Plan.from_lists(routes), objective, alternatives=(plan,)), stats


def _polish_resources(graph: TaskGraph, objective: str, plan: Plan, stop, seed: int) -> tuple[Plan, dict]:
    """``--polish`` with tanks and shifts: :func:`with_resources` from the plan; the plan it
    started from competes (stops placed on both)."""

    def sequences(base, first):
        p, st = polish(base, objective, plan.without_stops(), first, seed)
        return SolveResult(p, stats=search_stats(st))

    res = with_resources(graph, objective, stop, seed, None, sequences)
    best = _better(graph, objective, res.plan, plan)
    return best, {
        **dict(res.stats.details),
        "iterations": res.stats.iterations,
        "convergence": list(res.stats.convergence),
    }
