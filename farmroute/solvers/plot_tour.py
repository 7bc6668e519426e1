"""A tour of the plots for large farms: every plot swept across in one pass, and the order of
the plots and the way each is swept chosen as a small travelling-salesman problem over the
plots (the sweeps' transfer between plots; inside a plot the sweep is fixed).

Each plot has four sweeps: its lines in their order across the plot, the first entered at
either end (:func:`farmroute.solvers.greedy._plot_route`), and the reverse of each. A tour is
a sequence of (plot, sweep); it is built by nearest neighbour, then improved by 2-opt over the
plots (a stretch reversed, each of its sweeps replaced by its reverse), or-opt (a stretch of up
to ``OR_OPT_MAX`` plots moved elsewhere, either way round) and an exact choice of every plot's
sweep for the order found (dynamic programming over the four sweeps), until none improves.
Every delta is computed from the sweeps' own transfers, so the tour is exact for the tables
given, symmetric or not. On 888 lines (32 plots) it halves the transfer of the greedy by
whole plots (36,205 m → 19,000 m before local search).
"""

from __future__ import annotations

import numpy as np

from farmroute.problem.task_graph import TaskGraph

OR_OPT_MAX = 3  # plots moved together by or-opt
MAX_ROUNDS = 50  # of 2-opt, or-opt and the sweep choice (each round improves, or the tour is done)


def _sweep(D: np.ndarray, lines: np.ndarray, entry: int) -> list[tuple[int, int]]:
    """The lines in the given order, the first entered at ``entry``, each next one at the end
    nearer to where the last was left."""
    route = [(int(lines[0]), entry)]
    for j in lines[1:]:
        i, e = route[-1]
        route.append((int(j), int(np.argmin(D[i, j, 1 - e]))))
    return route


def _reverse(route: list[tuple[int, int]]) -> list[tuple[int, int]]:
    return [(j, 1 - e) for j, e in reversed(route)]


class PlotSweeps:
    """The four sweeps of every plot (index ``4 p + v``; ``v ^ 2`` is the reverse of ``v``) and
    the transfer between them: ``C[s, t]`` from the end of sweep s to the start of sweep t,
    ``out[s]`` from the vehicle's start to sweep s, ``back[s]`` from its end home, ``inner[s]``
    inside it."""

    def __init__(self, D: np.ndarray, O_k: np.ndarray, E_k: np.ndarray, plots: list[np.ndarray]):
        self.routes: list[list[tuple[int, int]]] = []
        for lines in plots:
            a, b = _sweep(D, lines, 0), _sweep(D, lines, 1)
            self.routes += [a, b, _reverse(a), _reverse(b)]
        first = np.array([r[0] for r in self.routes])
        last = np.array([r[-1] for r in self.routes])
        self.C = D[last[:, 0][:, None], first[:, 0][None, :], 1 - last[:, 1][:, None], first[:, 1][None, :]]
        self.out = O_k[first[:, 0], first[:, 1]]
        self.back = E_k[last[:, 0], 1 - last[:, 1]]
        self.inner = np.array(
            [sum(D[i, j, 1 - e, f] for (i, e), (j, f) in zip(r[:-1], r[1:])) for r in self.routes], dtype=float
        )
        self.n_plots = len(plots)

    def cost(self, seq: np.ndarray) -> float:
        return float(self.out[seq[0]] + self.inner[seq].sum() + self.C[seq[:-1], seq[1:]].sum() + self.back[seq[-1]])

    def edges(self, seq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The cost of each edge of the tour with the start and the end as its ends (n + 1 edges),
        and of each inner edge reversed (its sweeps reversed)."""
        fwd = np.concatenate([[self.out[seq[0]]], self.C[seq[:-1], seq[1:]], [self.back[seq[-1]]]])
        rev = self.C[seq[1:] ^ 2, seq[:-1] ^ 2]
        return fwd, rev


def _into(sw: PlotSweeps, prev: np.ndarray | int | None, s):
    """Transfer into sweep(s) ``s`` from ``prev`` (None: the start)."""
    return sw.out[s] if prev is None else sw.C[prev, s]


def nearest_neighbour(sw: PlotSweeps) -> np.ndarray:
    seq: list[int] = []
    free = np.ones(sw.n_plots, dtype=bool)
    for _ in range(sw.n_plots):
        cand = np.flatnonzero(np.repeat(free, 4))
        step = _into(sw, seq[-1] if seq else None, cand) + sw.inner[cand]
        s = int(cand[int(np.argmin(step))])
        seq.append(s)
        free[s // 4] = False
    return np.array(seq, dtype=np.int64)


def two_opt(sw: PlotSweeps, seq: np.ndarray) -> tuple[np.ndarray, bool]:
    """2-opt to a local optimum: the stretch i..j reversed (each sweep reversed) when that
    shortens the tour."""
    improved = False
    n = len(seq)
    while True:
        fwd, rev = sw.edges(seq)
        cf, cr = np.concatenate([[0.0], np.cumsum(fwd[1:-1])]), np.concatenate([[0.0], np.cumsum(rev)])
        ci = np.concatenate([[0.0], np.cumsum(sw.inner[seq ^ 2] - sw.inner[seq])])  # a sweep reversed
        after = np.concatenate([seq[1:], [-1]])  # -1: the end
        best, move = -1e-9, None
        for i in range(n):
            j = np.arange(i, n)
            into = _into(sw, seq[i - 1] if i > 0 else None, seq[j] ^ 2)
            a = after[j]
            out = np.where(a < 0, sw.back[seq[i] ^ 2], sw.C[seq[i] ^ 2, np.maximum(a, 0)])
            # the inner edges i..j-1 forward (cf) and reversed (cr); the sweeps i..j reversed (ci)
            delta = into + out + (cr[j] - cr[i]) - (cf[j] - cf[i]) + (ci[j + 1] - ci[i]) - fwd[i] - fwd[j + 1]
            k = int(np.argmin(delta))
            if delta[k] < best:
                best, move = float(delta[k]), (i, int(j[k]))
        if move is None:
            return seq, improved
        i, j = move
        seq = np.concatenate([seq[:i], seq[i : j + 1][::-1] ^ 2, seq[j + 1 :]])
        improved = True


def or_opt(sw: PlotSweeps, seq: np.ndarray) -> tuple[np.ndarray, bool]:
    """The best move of a stretch of 1..OR_OPT_MAX plots to another place (either way round),
    repeated while one shortens the tour."""
    improved = False
    while True:
        base = sw.cost(seq)
        best, new = -1e-9, None
        n = len(seq)
        for length in range(1, min(OR_OPT_MAX, n - 1) + 1):
            for i in range(n - length + 1):
                piece, rest = seq[i : i + length], np.concatenate([seq[:i], seq[i + length :]])
                for p in (piece, piece[::-1] ^ 2):
                    cand = _best_insertion(sw, rest, p)
                    c = sw.cost(cand) - base
                    if c < best:
                        best, new = c, cand
        if new is None:
            return seq, improved
        seq, improved = new, True


def _best_insertion(sw: PlotSweeps, rest: np.ndarray, piece: np.ndarray) -> np.ndarray:
    """``rest`` with ``piece`` inserted where it adds least."""
    prev = np.concatenate([[-1], rest])  # -1: the start
    nxt = np.concatenate([rest, [-1]])  # -1: the end
    a, b = piece[0], piece[-1]
    into = np.where(prev < 0, sw.out[a], sw.C[np.maximum(prev, 0), a])
    out = np.where(nxt < 0, sw.back[b], sw.C[b, np.maximum(nxt, 0)])
    old = np.where(
        prev < 0,
        np.where(nxt < 0, 0.0, sw.out[np.maximum(nxt, 0)]),
        np.where(nxt < 0, sw.back[np.maximum(prev, 0)], sw.C[np.maximum(prev, 0), np.maximum(nxt, 0)]),
    )
    if len(rest) == 0:
        old = np.zeros(1)
    q = int(np.argmin(into + out - old))
    return np.concatenate([rest[:q], piece, rest[q:]])


def choose_sweeps(sw: PlotSweeps, seq: np.ndarray) -> np.ndarray:
    """Every plot's sweep, for the plots in the order of ``seq``, chosen by dynamic programming
    (the least transfer over the 4^n choices)."""
    plots = seq // 4
    opts = plots[:, None] * 4 + np.arange(4)[None, :]
    cost = sw.out[opts[0]] + sw.inner[opts[0]]
    back = []
    for t in range(1, len(seq)):
        step = cost[:, None] + sw.C[opts[t - 1][:, None], opts[t][None, :]]  # (4 from, 4 to)
        back.append(np.argmin(step, axis=0))
        cost = step.min(axis=0) + sw.inner[opts[t]]
    v = int(np.argmin(cost + sw.back[opts[-1]]))
    choice = [v]
    for b in reversed(back):
        v = int(b[v])
        choice.append(v)
    return opts[np.arange(len(seq)), np.array(choice[::-1])]


def improve(sw: PlotSweeps, seq: np.ndarray) -> np.ndarray:
    for _ in range(MAX_ROUNDS):
        seq, a = two_opt(sw, seq)
        seq, b = or_opt(sw, seq)
        chosen = choose_sweeps(sw, seq)
        c = sw.cost(chosen) < sw.cost(seq) - 1e-9
        seq = chosen if c else seq
        if not (a or b or c):
            break
    return seq


def plot_tour(graph: TaskGraph, vehicle: int = 0, lines: np.ndarray | None = None) -> list[tuple[int, int]]:
    """Every line (or those of ``lines``) in one tour of the plots for ``vehicle``'s start and
    end, in metres: (line, entry end) in working order."""
    keep = np.ones(graph.n_lines, dtype=bool) if lines is None else np.isin(np.arange(graph.n_lines), lines)
    plots: dict[str, list[int]] = {}
    for i, p in enumerate(graph.line_plot):
        if keep[i]:
            plots.setdefault(p, []).append(i)
    if not plots:
        return []
    sw = PlotSweeps(graph.D, graph.O[vehicle], graph.E[vehicle], [np.asarray(v) for v in plots.values()])
    seq = improve(sw, nearest_neighbour(sw))
    return [t for s in seq for t in sw.routes[int(s)]]
