"""Granular moves for ls on large farms: a stretch of lines is tried only next to the lines
nearest to its ends (and at the start and end of every route), a line is exchanged only with a
near line, a stretch reversed only where the reversal joins near lines — the granular
neighbourhoods of vehicle-routing local search (Toth & Vigo's granular tabu search). From
``GRANULAR_MIN_LINES`` lines on a full scan costs O(N²) table reads per move; these O(N · k).

Every candidate's transfer change is computed exactly as :meth:`RouteSearch.insertion_deltas`
and its siblings do (the same legs, the same tables), and its objective as
:meth:`RouteSearch.cost_two`, for many candidates at once. Each move comes with the lines (and
route ends) whose legs it changes: while none of them has moved, its change is still exact, so
one scan can apply many moves (:meth:`RouteSearch._apply_moves`).
"""

from __future__ import annotations

import numpy as np

from farmroute.plan.costs import between_legs

NEAR_K = 8  # neighbours per line end (by its nearer entrance): a stretch is tried beside them


def near_table(D: np.ndarray) -> np.ndarray:
    """(N, 2k): per line the ``NEAR_K`` lines nearest to each of its two ends (metres)."""
    from farmroute.solvers.greedy import _near_lines

    near = _near_lines(D, NEAR_K)
    return near.reshape(len(D), -1)


def pair_costs(rs, k1: int, ds1, dw1, k2: np.ndarray, ds2, dw2) -> np.ndarray:
    """:meth:`RouteSearch.cost_two` for arrays of vehicle pairs (``k1`` one vehicle or an array,
    ``k2`` an array; each element its own pair; k2 == k1 adds both changes to the one vehicle)."""
    from farmroute.plan.objective import Objective

    if rs.objective is not Objective.TIME:  # sums over the vehicles: cost_two takes index arrays
        return rs.cost_two(k1, ds1, dw1, k2, ds2, dw2)
    u = rs.unit
    su = rs.s * u
    t = su + rs.W * rs.inv_vw
    ds1, ds2 = ds1 * u[k1], ds2 * u[k2]
    top = np.argsort(-t, kind="stable")[:3]
    rest = np.zeros(np.shape(k2))
    filled = np.zeros(np.shape(k2), dtype=bool)
    for c in top:  # the largest time of a vehicle that is neither k1 nor k2
        take = ~filled & (c != k1) & (c != k2)
        rest = np.where(take, t[c], rest)
        filled |= take
    same = k2 == k1
    t1 = t[k1] + ds1 + dw1 * rs.inv_vw[k1] + np.where(same, ds2 + dw2 * rs.inv_vw[k1], 0.0)
    t2 = np.where(same, -np.inf, t[k2] + ds2 + dw2 * rs.inv_vw[k2])
    return np.maximum(np.maximum(t1, t2), rest) + rs.tie * (su.sum() + ds1 + ds2)


def flat_routes(rs):
    """All routes end to end: lines, entrances, each route's offset and length, and per line
    its route and its index there."""
    lens = np.array([len(li) for li in rs.lines], dtype=np.int64)
    off = np.concatenate([[0], np.cumsum(lens)[:-1]]).astype(np.int64)
    fl = np.concatenate(rs.lines) if lens.sum() else np.zeros(0, np.int64)
    fe = np.concatenate(rs.ents) if lens.sum() else np.zeros(0, np.int64)
    route_of = np.zeros(rs.g.n_lines, dtype=np.int64)
    index_of = np.zeros(rs.g.n_lines, dtype=np.int64)
    for k, li in enumerate(rs.lines):
        route_of[li] = k
        index_of[li] = np.arange(len(li))
    return fl, fe, off, lens, route_of, index_of


def candidates(rs, ka: int, L: int, st: dict, flat) -> tuple[np.ndarray, ...]:
    """(stretch row, target route, position) triples for the stretches ``st`` of route ka: beside
    every neighbour of either end of the stretch (before and after it), and at both ends of every
    route; positions in the target's coordinates (ka's rest without the stretch for ka)."""
    fl, fe, off, lens, route_of, index_of = flat
    p = st["p"]
    P = len(p)
    la = rs.lines[ka]
    ends = [la[p]] if L == 1 else [la[p], la[p + L - 1]]
    nb = np.concatenate([rs.near[e] for e in ends], axis=1)  # (P, C)
    r, i = route_of[nb], index_of[nb]
    row = np.broadcast_to(np.arange(P)[:, None], nb.shape)
    inside = (r == ka) & (i >= p[:, None]) & (i < p[:, None] + L)
    i = np.where((r == ka) & (i >= p[:, None] + L), i - L, i)  # ka's rest coordinates
    keep = ~inside
    rows = [row[keep], row[keep]]
    routes = [r[keep], r[keep]]
    pos = [i[keep], i[keep] + 1]
    m = rs.m
    n_t = np.where(np.arange(m) == ka, lens[ka] - L, lens)  # each target's length
    for k in range(m):  # both ends of every route
        rows += [np.arange(P), np.arange(P)]
        routes += [np.full(P, k), np.full(P, k)]
        pos += [np.zeros(P, np.int64), np.full(P, n_t[k])]
    return np.concatenate(rows), np.concatenate(routes), np.concatenate(pos), n_t


def _target_line(rs, ka, L, p_row, kb, idx, flat):
    """Line and entrance at index ``idx`` of target route kb (ka's rest for kb == ka)."""
    fl, fe, off, lens, _, _ = flat
    orig = np.where((kb == ka) & (idx >= p_row), idx + L, idx)  # rest index -> route index
    j = off[kb] + np.clip(orig, 0, np.maximum(lens[kb] - 1, 0))
    j = np.clip(j, 0, max(len(fl) - 1, 0))
    return fl[j], fe[j]


def insertion(rs, kb, n_t, prev, nxt, entry, exit_) -> np.ndarray:
    """Transfer change of a stretch entered at ``entry`` and left at ``exit_`` (line, entrance
    arrays) put between ``prev`` and ``nxt`` (line, exit side / line, entrance) at positions
    given by the masks in ``prev``/``nxt``: as :meth:`RouteSearch.insertion_deltas`."""
    (pl, pe, has_prev), (nl, ne, has_next) = prev, nxt
    (el, ee), (xl, xe) = entry, exit_
    prof = rs.prof[kb]
    Dp = rs.Dp
    into = np.where(has_prev, Dp[prof, pl, el, 1 - pe, ee], rs.O[kb, el, ee])
    outof = np.where(has_next, Dp[prof, xl, nl, xe, ne], rs.E[kb, xl, xe])
    old = np.where(
        has_prev & has_next,
        Dp[prof, pl, nl, 1 - pe, ne],
        np.where(has_next, rs.O[kb, nl, ne], np.where(has_prev, rs.E[kb, pl, 1 - pe], 0.0)),
    )
    empty = n_t[kb] == 0
    return np.where(empty, into + outof, into + outof - old)


def best_relocations(rs, ka: int, L: int, st: dict, flat):
    """Every candidate relocation of the stretches ``st`` of route ka: (objective, rows, target
    routes, positions, reversed, transfer change of ka, of the target) arrays."""
    rows, kb, u, n_t = candidates(rs, ka, L, st, flat)
    p_row = st["p"][rows]
    has_prev, has_next = u > 0, u < n_t[kb]
    pl, pe = _target_line(rs, ka, L, p_row, kb, u - 1, flat)
    nl, ne = _target_line(rs, ka, L, p_row, kb, u, flat)
    (f_l, f_e), (t_l, t_x) = st["first"], st["last"]
    f_l, f_e, t_l, t_x = f_l[rows], f_e[rows], t_l[rows], t_x[rows]
    own = st["internal"][rows]
    if L > 1 and rs.Dp.shape[0] > 1:  # the stretch's own legs on each target's tables
        la, ea = rs.lines[ka], rs.ents[ka]
        legs = np.stack([between_legs(rs.Dp[q], la, ea) for q in range(rs.Dp.shape[0])])
        own = np.zeros(len(rows))
        for i in range(L - 1):
            own = own + legs[rs.prof[kb], p_row + i]
    prev, nxt = (pl, pe, has_prev), (nl, ne, has_next)
    fw = insertion(rs, kb, n_t, prev, nxt, (f_l, f_e), (t_l, t_x)) + own
    bw = insertion(rs, kb, n_t, prev, nxt, (t_l, t_x), (f_l, f_e)) + own
    lock_b = np.array([rs._lock(k) for k in range(rs.m)])[kb]
    ins = np.where(u < lock_b, np.inf, np.minimum(fw, bw))
    rem, w = st["rem"][rows], st["w_seg"][rows]
    same = kb == ka
    ds_a = np.where(same, rem + ins, rem)
    dw_a = np.where(same, 0.0, -w)
    ds_b = np.where(same, 0.0, ins)
    dw_b = np.where(same, 0.0, w)
    value = pair_costs(rs, ka, ds_a, dw_a, kb, ds_b, dw_b)
    return value, rows, kb, u, bw < fw, ds_a, dw_a, ds_b, dw_b


def _replace(rs, k, pos, new_l, flat, inn, out):
    """Transfer change of putting line ``new_l`` (with the better entrance) in place of the
    line at ``pos`` of route ``k`` (arrays): (change, entrance)."""
    fl, fe, off, lens, _, _ = flat
    j = off[k] + pos
    has_prev, has_next = pos > 0, pos < lens[k] - 1
    jp, jn = np.maximum(j - 1, 0), np.minimum(j + 1, len(fl) - 1)
    pl, pe, nl, ne = fl[jp], fe[jp], fl[jn], fe[jn]
    prof = rs.prof[k]
    best = None
    for b in (0, 1):
        into = np.where(has_prev, rs.Dp[prof, pl, new_l, 1 - pe, b], rs.O[k, new_l, b])
        outof = np.where(has_next, rs.Dp[prof, new_l, nl, 1 - b, ne], rs.E[k, new_l, 1 - b])
        total = into + outof - (inn[j] + out[j])
        best = (
            (total, np.zeros(len(j), np.int64))
            if best is None
            else (
                np.minimum(best[0], total),
                np.where(total < best[0], 1, best[1]),
            )
        )
    return best


def exchanges(rs, flat):
    """Every swap of a line x with a line y near it on another route, each with its better
    entrance: (objective, route of x, route of y, index of x, index of y, entrance of y at x's
    place, entrance of x at y's place, transfer change of x's route, work change, of y's route)."""
    fl, fe, off, lens, route_of, index_of = flat
    inn = np.concatenate([rs._in_old(k) if lens[k] else np.zeros(0) for k in range(rs.m)])
    out = np.concatenate([rs._out_old(k) if lens[k] else np.zeros(0) for k in range(rs.m)])
    x = np.repeat(fl, rs.near.shape[1])
    y = rs.near[fl].reshape(-1)
    ka, kb = route_of[x], route_of[y]
    p, q = index_of[x], index_of[y]
    locks = np.array([rs._lock(k) for k in range(rs.m)])
    keep = (ka != kb) & (p >= locks[ka]) & (q >= locks[kb])
    x, y, ka, kb, p, q = x[keep], y[keep], ka[keep], kb[keep], p[keep], q[keep]
    dA, eA = _replace(rs, ka, p, y, flat, inn, out)
    dB, eB = _replace(rs, kb, q, x, flat, inn, out)
    dw = rs.length[y] - rs.length[x]
    value = pair_costs(rs, ka, dA, dw, kb, dB, -dw)
    return value, ka, kb, p, q, eA, eB, dA, dw, dB


# --- many moves per scan: a move stays exact while none of the lines it touches has moved -------


def _ends(rs, k, kind: str):
    """The pseudo-line ids of route k's start (before its first line) or end (after its last)."""
    n, m = rs.g.n_lines, rs.m
    return n + k if kind == "start" else n + m + k


def relocation_moves(rs, ka: int, L: int, st: dict, flat, base: float) -> list:
    """The improving relocations of route ka's stretches of L lines, the best per stretch:
    (objective, action, deltas, touched) each; ``touched`` the lines (and route ends) whose legs
    the move changes — while none of them has moved, the move's change is still exact."""
    value, rows, kb, u, rev, dsa, dwa, dsb, dwb = best_relocations(rs, ka, L, st, flat)
    order = np.lexsort((value, rows))
    firsts = order[np.concatenate([[True], rows[order][1:] != rows[order][:-1]])]
    firsts = firsts[value[firsts] < base - 1e-9]
    if not len(firsts):
        return []
    la = rs.lines[ka]
    na = len(la)
    p = st["p"][rows[firsts]]
    k2, u2 = kb[firsts], u[firsts]
    n_t = np.where(np.arange(rs.m) == ka, na - L, np.array([len(li) for li in rs.lines]))
    tp, _ = _target_line(rs, ka, L, p, k2, u2 - 1, flat)
    tn, _ = _target_line(rs, ka, L, p, k2, u2, flat)
    tp = np.where(u2 > 0, tp, rs.g.n_lines + k2)
    tn = np.where(u2 < n_t[k2], tn, rs.g.n_lines + rs.m + k2)
    pa = np.where(p > 0, la[np.maximum(p - 1, 0)], _ends(rs, ka, "start"))
    nx = np.where(p + L < na, la[np.minimum(p + L, na - 1)], _ends(rs, ka, "end"))
    out = []
    for i, j in enumerate(firsts):
        seg = la[p[i] : p[i] + L]
        touched = np.concatenate([seg, [pa[i], nx[i], tp[i], tn[i]]])
        action = (ka, tuple(int(x) for x in seg), int(k2[i]), int(tn[i]), bool(rev[j]))
        deltas = (ka, float(dsa[j]), float(dwa[j]), int(k2[i]), float(dsb[j]), float(dwb[j]))
        out.append((float(value[j]), action, deltas, touched))
    return out


def exchange_moves(rs, flat, base: float) -> list:
    """The improving exchanges (each with its touched lines, as :func:`relocation_moves`)."""
    value, ka, kb, p, q, eA, eB, dA, dw, dB = exchanges(rs, flat)
    keep = np.flatnonzero(value < base - 1e-9)
    fl, _, off, lens, _, _ = flat
    out = []
    for j in keep[np.argsort(value[keep], kind="stable")]:
        a, b, pj, qj = int(ka[j]), int(kb[j]), int(p[j]), int(q[j])
        x, y = int(fl[off[a] + pj]), int(fl[off[b] + qj])
        near_x = [fl[off[a] + pj - 1] if pj > 0 else _ends(rs, a, "start")]
        near_x.append(fl[off[a] + pj + 1] if pj < lens[a] - 1 else _ends(rs, a, "end"))
        near_y = [fl[off[b] + qj - 1] if qj > 0 else _ends(rs, b, "start")]
        near_y.append(fl[off[b] + qj + 1] if qj < lens[b] - 1 else _ends(rs, b, "end"))
        touched = np.array([x, y, *near_x, *near_y], dtype=np.int64)
        action = (a, b, x, y, int(eA[j]), int(eB[j]))
        out.append((float(value[j]), action, (a, float(dA[j]), float(dw[j]), b, float(dB[j]), -float(dw[j])), touched))
    return out


def two_opt_moves(rs, flat, base: float, kept: int = 1) -> list:
    """The best improving reversals p..q of a stretch of one route (its entrances flipped) whose
    new leg into p or out of q joins a line to one of its nearest, at most ``kept``: (objective,
    action, deltas, touched) as :func:`relocation_moves`; exact for a symmetric D, like
    :meth:`RouteSearch.two_opt_deltas`."""
    fl, fe, off, lens, route_of, index_of = flat
    if not len(fl):
        return []
    locks = np.array([rs._lock(k) for k in range(rs.m)])
    k_of, pos = route_of[fl], index_of[fl]
    inn = np.concatenate([rs._in_old(k) if lens[k] else np.zeros(0) for k in range(rs.m)])
    out = np.concatenate([rs._out_old(k) if lens[k] else np.zeros(0) for k in range(rs.m)])
    near = rs.near[fl]  # (N, C): per flat position its line's nearest
    same = route_of[near] == k_of[:, None]
    # the line at flat j before p, joined to a near line at q >= p; or after q, joined from one at p <= q
    j1, c1 = np.nonzero(same & (index_of[near] >= pos[:, None] + 1))
    j2, c2 = np.nonzero(same & (index_of[near] <= pos[:, None] - 1))
    k = np.concatenate([k_of[j1], k_of[j2]])
    p = np.concatenate([pos[j1] + 1, index_of[near[j2, c2]]])
    q = np.concatenate([index_of[near[j1, c1]], pos[j2] - 1])
    keep = (p <= q) & (p >= locks[k])
    k, p, q = k[keep], p[keep], q[keep]
    if not len(k):
        return []
    a, b = off[k] + p, off[k] + q  # flat positions of the stretch's ends
    prof = rs.prof[k]
    has_prev, has_next = p > 0, q < lens[k] - 1
    jp, jn = np.maximum(a - 1, 0), np.minimum(b + 1, len(fl) - 1)
    into = np.where(has_prev, rs.Dp[prof, fl[jp], fl[b], 1 - fe[jp], 1 - fe[b]], rs.O[k, fl[b], 1 - fe[b]])
    outof = np.where(has_next, rs.Dp[prof, fl[a], fl[jn], fe[a], fe[jn]], rs.E[k, fl[a], fe[a]])
    delta = into + outof - inn[a] - out[b]
    value = pair_costs(rs, k, delta, 0.0, k, 0.0, 0.0)
    best = np.flatnonzero(value < base - 1e-9)
    best = best[np.argsort(value[best], kind="stable")][:kept]
    n, m = rs.g.n_lines, rs.m
    moves = []
    for i in best:
        ki, ai, bi = int(k[i]), int(a[i]), int(b[i])
        before = int(fl[ai - 1]) if p[i] > 0 else n + ki
        after = int(fl[bi + 1]) if has_next[i] else n + m + ki
        touched = np.concatenate([fl[ai : bi + 1], [before, after]]).astype(np.int64)
        moves.append(
            (float(value[i]), (ki, int(fl[ai]), int(fl[bi])), (ki, float(delta[i]), 0.0, ki, 0.0, 0.0), touched)
        )
    return moves
