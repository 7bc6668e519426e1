"""One cost model (issue 15): every incremental cost computation equals the one evaluator.

greedy (its step costs and running vehicle times), ls (route costs, the objective, and the change
every move predicts), the RL environment (per-step costs over whole episodes) and the fast
decoder (its clock) each compute route costs their own way; here each is checked against
``farmroute.plan.evaluate.evaluate`` (docs/PROBLEM.md, objectives) on random task graphs and
random plans, per vehicle and in total, to 1e-9 relative (a change: relative to the figures it is
the difference of).

Graphs: entrances in the plane with straight-line distances, and random sub-instances of the
synthetic sample (network distances with the turning correction). Both have a symmetric D, which
ls's 2-opt and reversed insertions assume (farmroute/solvers/ls.py says so).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from farmroute.nn.env import EDVRPEnv, plan_actions, plans_from_record, replay
from farmroute.nn.fast import _State, _Tables
from farmroute.nn.instance import from_graphs
from farmroute.plan.evaluate import Evaluation, evaluate
from farmroute.plan.plan import OBJECTIVES, Plan
from farmroute.problem.task_graph import TaskGraph, Vehicle
from farmroute.scenarios.generator import sample_vehicle
from farmroute.solvers.greedy import GreedyBuild
from farmroute.solvers.ls import RouteSearch
from tests.conftest import plane_graph, timed_problem_once

REL = 1e-9
SEEDS = st.integers(0, 2**32 - 1)
FEW = settings(max_examples=25, deadline=None)


# ------------------------------------------------------------------ random instances and plans


def random_plane_graph(rng: np.random.Generator, n: int, m: int) -> TaskGraph:
    """Entrances in a 1 km square, straight-line distances, vehicles drawn as the scenario
    generator draws them."""
    ends = rng.uniform(0, 1000, size=(n, 2, 2))
    starts, stops = rng.uniform(0, 1000, size=(2, m, 2))
    fleet = [sample_vehicle(rng) for _ in range(m)]
    return plane_graph(
        ends, starts, stops, tuple(Vehicle(f"V{k}", *fleet[k], (0.0, 0.0), (0.0, 0.0)) for k in range(m))
    )


def instance(sample: TaskGraph, seed: int, n: int, m: int, real: bool):
    """A random graph of ``n`` lines and ``m`` vehicles (from the sample if ``real``; for odd
    seeds from the sample with road and field speeds, conftest.timed_problem_once), a random
    plan on it (each line to a random vehicle, random order and entrances) and the generator."""
    rng = np.random.default_rng(seed)
    if real and seed % 2:  # every other one with road and field speeds: legs on the travel-time tables
        sample = timed_problem_once().graph
    if real:
        m = min(m, sample.n_vehicles)
        g = sample.subset(rng.choice(sample.n_lines, n, replace=False), rng.choice(sample.n_vehicles, m, replace=False))
        # the solvers' incremental costs are those without the headland precedence's waits
        g = dataclasses.replace(g, headland="any")
    else:
        g = random_plane_graph(rng, n, m)
    veh = rng.integers(m, size=n)
    order = rng.permutation(n)
    routes = [[(int(i), int(rng.integers(2))) for i in order if veh[i] == k] for k in range(m)]
    return g, routes, rng


def ev(g: TaskGraph, routes) -> Evaluation:
    return evaluate(g, Plan.from_lists(routes))


def close(got, want, scale=0.0) -> None:
    """|got − want| ≤ 1e-9 × the largest of |got|, |want|, |scale| (+ 1e-12 for exact zeros)."""
    got, want = np.asarray(got, dtype=float), np.asarray(want, dtype=float)
    size = np.maximum(np.maximum(np.abs(got), np.abs(want)), np.abs(np.asarray(scale, dtype=float)))
    assert np.all(np.abs(got - want) <= REL * size + 1e-12), (got, want)


def change(predicted, before, after) -> None:
    """A predicted change equals the evaluator's ``after − before``, relative to those figures."""
    close(predicted, after - before, scale=max(abs(before), abs(after)))


def ls_objective(rs: RouteSearch, e: Evaluation) -> float:
    """What ls minimises, from the evaluator's figures: the objective; for time the makespan with
    ties broken by the total transfer time (its ``tie`` weight)."""
    if rs.objective == "time":
        return e.makespan_s + rs.tie * float(e.transfer_s.sum())
    return e.objective(rs.objective)


def ls_transfer(o: str, e: Evaluation) -> np.ndarray:
    """ls's per-vehicle transfer ``s`` from the evaluator: metres for distance, seconds (each
    vehicle's speed profile) for time and fuel."""
    return e.transfer_m if o == "distance" else e.transfer_s


def searches(g: TaskGraph, routes) -> dict[str, RouteSearch]:
    return {o: RouteSearch(g, o, routes) for o in OBJECTIVES}


def edit(routes, k: int, stretch: slice, new) -> list:
    r = [list(x) for x in routes]
    r[k][stretch] = new
    return r


def flipped(stretch) -> list:
    return [(i, 1 - e) for i, e in reversed(stretch)]


# ------------------------------------------------------------------ ls


@FEW
@given(seed=SEEDS, n=st.integers(1, 10), m=st.integers(1, 4), real=st.booleans())
def test_ls_route_costs_equal_the_evaluator(synthetic_problem, seed, n, m, real):
    g, routes, _ = instance(synthetic_problem.graph, seed, n, m, real)
    e = ev(g, routes)
    for o, rs in searches(g, routes).items():
        close(rs.s, ls_transfer(o, e))
        close(rs.W, e.work_m)
        close(rs.cost(), ls_objective(rs, e))
        for k in range(g.n_vehicles):  # one vehicle at a time: its own figure
            one = np.arange(g.n_vehicles) == k
            got = rs.cost(s=rs.s * one, W=rs.W * one)
            want = {"distance": e.transfer_m[k], "fuel": e.fuel_l[k], "time": e.time_s[k] + rs.tie * e.transfer_s[k]}
            close(got, want[o])


@FEW
@given(seed=SEEDS, n=st.integers(1, 8), m=st.integers(1, 3), real=st.booleans())
def test_ls_two_opt_deltas_equal_the_evaluator(synthetic_problem, seed, n, m, real):
    g, routes, _ = instance(synthetic_problem.graph, seed, n, m, real)
    before, rss = ev(g, routes), searches(g, routes)
    for o, rs in rss.items():
        for k in range(g.n_vehicles):
            delta = rs.two_opt_deltas(k)
            if delta is None:
                continue
            pred = rs.cost_two(k, delta, 0.0, k, 0.0, 0.0)
            for p, q in zip(*np.nonzero(np.isfinite(delta))):
                after = ev(g, edit(routes, k, slice(p, q + 1), flipped(routes[k][p : q + 1])))
                change(delta[p, q], ls_transfer(o, before)[k], ls_transfer(o, after)[k])
                close(pred[p, q], ls_objective(rs, after))


def _check_insertions(o, rs, g, mid, ka, kb, seg, fw, bw, rem, w_seg):
    """Each insertion of ``seg`` into ``mid`` (route ka without it) at position u of route kb,
    forwards (``fw``) and reversed (``bw``), and the objective ls predicts for the better one."""
    e_mid = ev(g, mid)
    best = {}
    for u in range(len(mid[kb]) + 1):
        for d, s in ((fw[u], seg), (bw[u], flipped(seg))):
            after = ev(g, edit(mid, kb, slice(u, u), s))
            change(d, ls_transfer(o, e_mid)[kb], ls_transfer(o, after)[kb])
            if d == min(fw[u], bw[u]):
                best[u] = after
    if kb == ka:
        cand = rs.cost_two(ka, rem + np.minimum(fw, bw), 0.0, ka, 0.0, 0.0)
    else:
        cand = rs.cost_two(ka, rem, -w_seg, kb, np.minimum(fw, bw), w_seg)
    for u, after in best.items():
        close(cand[u], ls_objective(rs, after))


@FEW
@given(seed=SEEDS, n=st.integers(1, 6), m=st.integers(1, 3), real=st.booleans())
def test_ls_relocate_deltas_equal_the_evaluator(synthetic_problem, seed, n, m, real):
    """A stretch taken out of one route and put into another is priced on each vehicle's own
    tables (its own legs too: seconds differ between speed profiles)."""
    g, routes, _ = instance(synthetic_problem.graph, seed, n, m, real)
    before, rss = ev(g, routes), searches(g, routes)
    for o, rs in rss.items():
        for ka in range(g.n_vehicles):
            na = len(routes[ka])
            inn, out = (rs._in_old(ka), rs._out_old(ka)) if na else (None, None)
            for L in range(1, min(3, na) + 1):
                st_ = rs._stretches(ka, L, 0)  # every start p at once, as relocate scores them
                costs = [rs._relocation_costs(ka, kb, L, st_) for kb in range(g.n_vehicles)]
                for row, p in enumerate(st_["p"].tolist()):
                    rem = float(st_["rem"][row])
                    seg = routes[ka][p : p + L]
                    mid = edit(routes, ka, slice(p, p + L), [])
                    change(rem, ls_transfer(o, before)[ka], ls_transfer(o, ev(g, mid))[ka])
                    w_seg = float(g.length_m[[i for i, _ in seg]].sum())
                    assert abs(float(st_["w_seg"][row]) - w_seg) <= 1e-9 * max(1.0, w_seg)
                    for kb in range(g.n_vehicles):
                        fw, bw, _ = costs[kb]
                        _check_insertions(o, rs, g, mid, ka, kb, seg, fw[row], bw[row], rem, w_seg)


@FEW
@given(seed=SEEDS, n=st.integers(2, 8), m=st.integers(2, 3), real=st.booleans())
def test_ls_exchange_deltas_equal_the_evaluator(synthetic_problem, seed, n, m, real):
    g, routes, _ = instance(synthetic_problem.graph, seed, n, m, real)
    before, rss = ev(g, routes), searches(g, routes)
    for o, rs in rss.items():
        for ka in range(g.n_vehicles):
            for kb in range(ka + 1, g.n_vehicles):
                la, lb = rs.lines[ka], rs.lines[kb]
                if len(la) == 0 or len(lb) == 0:
                    continue
                dA, eA = rs._replace_deltas(ka, lb)
                dB, eB = rs._replace_deltas(kb, la)
                dw = g.length_m[lb][None, :] - g.length_m[la][:, None]
                pred = rs.cost_two(ka, dA, dw, kb, dB.T, -dw)
                for p in range(len(la)):
                    for q in range(len(lb)):
                        r = edit(routes, ka, slice(p, p + 1), [(int(lb[q]), int(eA[p, q]))])
                        r = edit(r, kb, slice(q, q + 1), [(int(la[p]), int(eB[q, p]))])
                        after = ev(g, r)
                        change(dA[p, q], ls_transfer(o, before)[ka], ls_transfer(o, after)[ka])
                        change(dB[q, p], ls_transfer(o, before)[kb], ls_transfer(o, after)[kb])
                        change(dw[p, q], before.work_m[ka], after.work_m[ka])
                        close(pred[p, q], ls_objective(rs, after))


@FEW
@given(seed=SEEDS, n=st.integers(1, 8), m=st.integers(2, 3), real=st.booleans())
def test_ls_cross_deltas_equal_the_evaluator(synthetic_problem, seed, n, m, real):
    g, routes, _ = instance(synthetic_problem.graph, seed, n, m, real)
    before, rss = ev(g, routes), searches(g, routes)
    for o, rs in rss.items():
        for ka in range(g.n_vehicles):
            for kb in range(ka + 1, g.n_vehicles):
                da, dwa, db, dwb = rs._cross_deltas(ka, kb)
                if da is None:
                    continue
                pred = rs.cost_two(ka, da, dwa, kb, db, dwb)
                ra, rb = routes[ka], routes[kb]
                for p, q in zip(*np.nonzero(np.isfinite(da))):
                    r = edit(routes, ka, slice(None), ra[:p] + rb[q:])
                    r = edit(r, kb, slice(None), rb[:q] + ra[p:])
                    after = ev(g, r)
                    for k, ds, dw in ((ka, da, dwa), (kb, db, dwb)):
                        change(ds[p, q], ls_transfer(o, before)[k], ls_transfer(o, after)[k])
                        change(dw[p, q], before.work_m[k], after.work_m[k])
                    close(pred[p, q], ls_objective(rs, after))


@FEW
@given(seed=SEEDS, n=st.integers(1, 8), m=st.integers(1, 3), real=st.booleans())
def test_ls_insertion_deltas_equal_the_evaluator(synthetic_problem, seed, n, m, real):
    """ruin-and-recreate's cheapest insertion of one line, each entrance, each position."""
    g, routes, rng = instance(synthetic_problem.graph, seed, n, m, real)
    x = int(rng.integers(n))
    without = [[t for t in r if t[0] != x] for r in routes]
    before, rss = ev(g, without), searches(g, without)
    w = float(g.length_m[x])
    for o, rs in rss.items():
        for k in range(g.n_vehicles):
            d0 = rs.insertion_deltas(k, rs.lines[k], rs.ents[k], x, 0, x, 1)
            d1 = rs.insertion_deltas(k, rs.lines[k], rs.ents[k], x, 1, x, 0)
            pred = rs.cost_two(k, np.minimum(d0, d1), w, k, 0.0, 0.0)
            for u in range(len(without[k]) + 1):
                afters = [ev(g, edit(without, k, slice(u, u), [(x, e)])) for e in (0, 1)]
                for d, after in zip((d0[u], d1[u]), afters):
                    change(d, ls_transfer(o, before)[k], ls_transfer(o, after)[k])
                chosen = afters[0 if d0[u] <= d1[u] else 1]
                close(pred[u], ls_objective(rs, chosen))


# ------------------------------------------------------------------ greedy


def _check_greedy_step(g: TaskGraph, build: GreedyBuild) -> None:
    """Every candidate step's costs against the evaluator before and after it."""
    before = ev(g, build.routes)
    close(build.time_k, before.time_s)  # its running times: the drive back to the end included
    cand = np.flatnonzero(build.free)
    ds = build.step_transfer(cand)
    scores = {o: build.step_scores(o, cand) for o in OBJECTIVES}
    for k in range(g.n_vehicles):
        for c, j in enumerate(cand.tolist()):
            for b in (0, 1):
                after = ev(g, edit(build.routes, k, slice(len(build.routes[k]), None), [(j, b)]))
                d_s = (before.transfer_m[k], after.transfer_m[k])
                d_t = (before.time_s[k], after.time_s[k])
                change(ds[k, c, b], *d_s)
                change(build.append_transfer(k, j, b), *d_s)
                change(scores["distance"][0][k, c, b], *d_s)
                change(scores["distance"][1][k, c, b], *d_t)
                change(scores["fuel"][0][k, c, b], before.fuel_l[k], after.fuel_l[k])
                change(scores["fuel"][1][k, c, b], *d_s)
                close(scores["time"][0][k, c, b], after.makespan_s)  # the makespan after the step
                change(scores["time"][1][k, c, b], *d_t)


@FEW
@given(seed=SEEDS, n=st.integers(1, 8), m=st.integers(1, 4), real=st.booleans(), fixed=st.booleans())
def test_greedy_step_costs_equal_the_evaluator(synthetic_problem, seed, n, m, real, fixed):
    """Routes built by random appends (a forced first task or not); at every state each
    candidate append's transfer, time, fuel and makespan change against the evaluator."""
    g, _, rng = instance(synthetic_problem.graph, seed, n, m, real)
    build = GreedyBuild(g)
    if fixed:
        build.append(int(rng.integers(g.n_vehicles)), int(rng.integers(n)), int(rng.integers(2)))
    while build.free.any():
        _check_greedy_step(g, build)
        j = int(rng.choice(np.flatnonzero(build.free)))
        build.append(int(rng.integers(g.n_vehicles)), j, int(rng.integers(2)))
    close(build.time_k, ev(g, build.routes).time_s)


# ------------------------------------------------------------------ the RL environment and the fast decoder


def _episode(inst, choose):
    """Step a fresh environment to the end with ``choose(env) -> (node, entrance)``; the actions
    (1, T) each, and per step the vehicle acting (−1 between routes) and the costs (T, 3)."""
    env = EDVRPEnv(inst)
    nodes, ents, acting, costs = [], [], [], []
    while not env.all_done:
        node, ent = choose(env)
        acting.append(int(env.cur_veh[0]) if node >= inst.n_vehicles else node)
        costs.append(env.step(torch.tensor([node]), torch.tensor([ent]))[0])
        nodes.append(node)
        ents.append(ent)
    return env, torch.tensor([nodes]), torch.tensor([ents]), np.array(acting), torch.stack(costs).numpy()


def _random_option(rng, mask) -> tuple[int, int]:
    a = int(rng.choice(np.flatnonzero(mask.reshape(-1).numpy())))
    return a // 2, a % 2


def _check_env_episode(g: TaskGraph, inst, episode, plan: Plan | None) -> None:
    env, node, ent, acting, costs = episode
    rec = replay(inst, node, ent)  # the recorded re-run gives the same costs
    np.testing.assert_array_equal(rec.costs[0].numpy(), costs)
    got = plans_from_record(inst, rec, [g.n_vehicles])[0]
    if plan is not None:
        assert got.routes == plan.routes
    e = evaluate(g, got)
    close(costs[:, 0].sum(), e.distance_m)
    close(costs[:, 1].sum(), e.makespan_s)  # the increases of the running maximum
    close(costs[:, 2].sum(), e.total_fuel_l)
    close(env.veh_time[0].numpy(), e.time_s)
    for k in range(g.n_vehicles):
        close(costs[acting == k, 0].sum(), e.transfer_m[k])
        close(costs[acting == k, 2].sum(), e.fuel_l[k])


@FEW
@given(seed=SEEDS, n=st.integers(1, 10), m=st.integers(1, 4), real=st.booleans())
def test_env_step_costs_sum_to_the_evaluator_on_random_plans(synthetic_problem, seed, n, m, real):
    g, routes, _ = instance(synthetic_problem.graph, seed, n, m, real)
    plan = Plan.from_lists(routes)
    inst = from_graphs([g])
    node, ent = plan_actions(inst, [plan])
    steps = iter(zip(node[0].tolist(), ent[0].tolist()))
    _check_env_episode(g, inst, _episode(inst, lambda env: next(steps)), plan)


@FEW
@given(seed=SEEDS, n=st.integers(1, 10), m=st.integers(1, 4), real=st.booleans())
def test_env_step_costs_over_an_episode_of_random_actions(synthetic_problem, seed, n, m, real):
    """Random valid actions (empty routes included) to the end of the episode."""
    g, _, rng = instance(synthetic_problem.graph, seed, n, m, real)
    inst = from_graphs([g])
    episode = _episode(inst, lambda env: _random_option(rng, env.observe()[0][0]))
    _check_env_episode(g, inst, episode, None)


@FEW
@given(seed=SEEDS, n=st.integers(1, 10), m=st.integers(1, 4), real=st.booleans(), plan_given=st.booleans())
def test_fast_decoder_clock_equals_the_evaluator(synthetic_problem, seed, n, m, real, plan_given):
    """The fast decoder keeps only times (its context): per vehicle and the makespan, after a
    random plan's actions or random valid actions."""
    g, routes, rng = instance(synthetic_problem.graph, seed, n, m, real)
    inst = from_graphs([g])
    state = _State(_Tables(inst))
    node, ent = plan_actions(inst, [Plan.from_lists(routes)])
    steps = iter(zip(node[0].tolist(), ent[0].tolist()))
    while state.n_free > 0:
        mask, _ = state.observe()
        a = next(steps) if plan_given else _random_option(rng, mask)
        assert mask[a], a
        state.act(*a)
    plan = Plan.from_lists(state.routes)
    if plan_given:
        assert plan.routes == Plan.from_lists(routes).routes
    e = evaluate(g, plan)
    close(state.veh_time, e.time_s)
    close(state.max_time, e.makespan_s)
    close(state.remaining, 0.0, scale=e.work_distance_m)
