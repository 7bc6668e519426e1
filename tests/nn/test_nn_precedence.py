"""The network with headland rounds: the task kind as a node feature, decoding that respects the
precedence (every decoded plan can be driven as decoded), the environment's clock with waits
against the evaluator, expert plans turned into actions, and old checkpoints read."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from farmroute.nn.checkpoint import FORMAT, load_model, save_checkpoint
from farmroute.nn.config import ModelConfig
from farmroute.nn.decode import Greedy, MultiStart, Sampling, SplitSearch, TeacherForced, row_plans
from farmroute.nn.env import decodable, decoding_order, plan_actions, replay
from farmroute.nn.instance import augmentations, from_graphs
from farmroute.nn.model import JPDSNet
from farmroute.plan.evaluate import evaluate
from farmroute.plan.plan import OBJECTIVES, Plan, validate
from farmroute.plan.precedence import Precedence, schedule
from farmroute.solvers import solve
from farmroute.solvers.stop import MaxRuntime
from tests.nn.test_nn import SMALL
from tests.nn.test_nn_fast import both_greedy
from tests.plan.test_plan import random_graph


def headland_graph(n: int, m: int, seed: int, mode: str = "last"):
    """A random instance in the plane whose tasks belong to 3 plots, each plot's last one or two
    tasks being headland rounds."""
    rng = np.random.default_rng(seed)
    g = random_graph(n, m, seed)
    plot = np.sort(rng.integers(0, 3, n))
    kind = ["line"] * n
    for p in set(plot.tolist()):
        idx = np.flatnonzero(plot == p)
        for j in idx[len(idx) - min(len(idx) - 1, int(rng.integers(1, 3))) :]:
            kind[j] = "headland"
    return dataclasses.replace(
        g,
        line_plot=tuple(f"P{p}" for p in plot),
        task_kind=tuple(kind),
        work_path_lonlat=(None,) * n,
        headland=mode,
    )


GRAPHS = [
    headland_graph(12, 3, 1),
    headland_graph(20, 4, 2),
    headland_graph(9, 2, 3, "first"),
    headland_graph(16, 1, 4),
]


@pytest.fixture(scope="module")
def net():
    torch.manual_seed(5)
    return JPDSNet(ModelConfig(**{**SMALL.to_dict(), "objective_conditioned": True})).eval()


def test_the_graphs_have_precedence():
    for g in GRAPHS:
        assert g.has_precedence and Precedence.of(g).any


def test_the_task_kind_is_a_node_feature(net):
    g = GRAPHS[0]
    inst = from_graphs([g])
    assert inst.task_kind[0].tolist() == [int(k == "headland") for k in g.task_kind]
    as_lines = dataclasses.replace(inst, task_kind=torch.zeros_like(inst.task_kind))
    with torch.inference_mode():
        x, y = net.encoder.encode_graph(inst), net.encoder.encode_graph(as_lines)
    assert not torch.allclose(x, y)  # the network tells rounds from lines


@pytest.mark.parametrize(
    "strategy", [Greedy(), Sampling(8, seed=3), MultiStart(4), SplitSearch()], ids=lambda s: s.name
)
def test_decoded_plans_can_be_driven_as_decoded_and_cost_what_the_evaluator_says(net, strategy):
    """No repair needed (the precedence is in the masks), and the environment's clock — waits
    included — is the evaluator's: distance, makespan and fuel per decoded row."""
    with torch.inference_mode():
        for obj in OBJECTIVES:
            inst = from_graphs(GRAPHS)
            r = strategy.run(net, inst, obj)
            for plan, s, cost in zip(row_plans(r, GRAPHS), r.source.tolist(), r.costs.tolist()):
                g = GRAPHS[s]
                validate(g, plan)
                schedule(g, plan)  # raises Deadlock if the routes wait in a circle
                assert Precedence.of(g).repair(plan).routes == plan.routes
                ev = evaluate(g, plan)
                assert cost[0] == pytest.approx(ev.distance_m, rel=1e-9)
                assert cost[1] == pytest.approx(ev.makespan_s, rel=1e-9)
                assert cost[2] == pytest.approx(ev.total_fuel_l, rel=1e-9)


def test_waits_happen_in_these_instances(net):
    """The clock test above means something only if decoded plans wait at all."""
    waited = 0.0
    with torch.inference_mode():
        inst = from_graphs(GRAPHS)
        r = Sampling(16, seed=1).run(net, inst, "time")
        for plan, s in zip(row_plans(r, GRAPHS), r.source.tolist()):
            waited += float(np.sum(evaluate(GRAPHS[s], plan).wait_s))
    assert waited > 0


@pytest.mark.parametrize("case", range(len(GRAPHS)))
def test_the_one_instance_decoder_matches_the_batched_one(net, case):
    g = GRAPHS[case]
    fixed = {0: (0, 1)} if case == 1 else None
    for obj in OBJECTIVES:
        got, want = both_greedy(net, g, fixed, obj)
        assert [list(r) for r in got.routes] == [list(r) for r in want.routes]


def test_expert_plans_become_actions_in_a_decodable_vehicle_order(net):
    """A plan whose vehicle 0 works a round after vehicle 1's line of that plot is decoded with
    vehicle 1 first; its teacher-forced log-likelihood is finite; ls plans replay."""
    g = GRAPHS[1]
    pr = Precedence.of(g)
    rounds = [j for j in range(g.n_lines) if pr.waits_on[j] >= 0]
    j = rounds[0]
    lines = [i for i in range(g.n_lines) if pr.member[i] == pr.waits_on[j]]
    rest = [i for i in range(g.n_lines) if i != j and i not in lines]
    plan = Plan.from_lists([[(j, 0)], [(i, 0) for i in lines], [(i, 1) for i in rest], []])
    assert decoding_order(plan, pr.member.tolist(), pr.waits_on.tolist()) == [1, 0, 2]
    assert decodable(plan, pr.member.tolist(), pr.waits_on.tolist()) is plan
    circular = Plan.from_lists([[(lines[0], 0), (j, 0)], [(i, 0) for i in lines[1:]] + [(rest[0], 0)]])
    circular_rounds = Plan.from_lists(
        [list(circular.routes[0]), list(circular.routes[1]), [(i, 0) for i in rest[1:]], []]
    )
    # vehicle 0 waits for vehicle 1's lines; if vehicle 1 then also works a round waiting for
    # vehicle 0's plot, no order decodes it
    other = [i for i in rest if pr.waits_on[i] >= 0 and pr.waits_on[i] != pr.waits_on[j]]
    if other:
        mine = [i for i in range(g.n_lines) if pr.member[i] == pr.waits_on[other[0]]]
        left = [i for i in range(g.n_lines) if i not in (*lines, j, other[0], *mine)]
        cross = Plan.from_lists(
            [
                [(mine[0], 0), (j, 0)],
                [*((i, 0) for i in lines), (other[0], 0)],
                [(i, 0) for i in (*mine[1:], *left)],
                [],
            ]
        )
        assert decoding_order(cross, pr.member.tolist(), pr.waits_on.tolist()) is None
        with pytest.raises(ValueError, match="headland precedence"):
            plan_actions(from_graphs([g]), [cross])
        # its projection: the same tasks, decodable, one round moved behind the other plot's lines
        fixed = decodable(cross, pr.member.tolist(), pr.waits_on.tolist())
        validate(g, fixed)
        assert decoding_order(fixed, pr.member.tolist(), pr.waits_on.tolist()) is not None
        moved = sum(a != b for a, b in zip(fixed.routes, cross.routes))
        assert moved == 2
        node, ent = plan_actions(from_graphs([g]), [fixed])
        assert row_plans_from(from_graphs([g]), replay(from_graphs([g]), node, ent), g).routes == fixed.routes
    assert decoding_order(circular_rounds, pr.member.tolist(), pr.waits_on.tolist()) is not None
    inst = from_graphs([g])
    ls = solve(g, "time", MaxRuntime(0.5), seed=0, solver="ls").plan
    for p in (plan, decodable(ls, pr.member.tolist(), pr.waits_on.tolist())):
        node, ent = plan_actions(inst, [p])
        rec = replay(inst, node, ent)
        with torch.inference_mode():
            logp, _, _ = TeacherForced().score(net, inst, net.encode(inst, "time"), rec)
        assert torch.isfinite(logp).all()
        assert row_plans_from(inst, rec, g).routes == p.routes


def row_plans_from(inst, rec, g):
    from farmroute.nn.env import plans_from_record

    return plans_from_record(inst, rec, [g.n_vehicles])[0]


def test_augmented_copies_keep_the_kinds_and_groups():
    inst = from_graphs(GRAPHS[:2])
    aug = augmentations(inst, 4, torch.Generator().manual_seed(0))
    for field in ("task_kind", "member", "waits_on"):
        assert torch.equal(getattr(aug, field), getattr(inst, field).repeat_interleave(4, 0))


def test_a_checkpoint_without_the_round_type_reads_rounds_as_lines(tmp_path, net):
    """Checkpoints made before the task kind have 3 node types: the round's is the line's."""
    save_checkpoint(tmp_path / "new.pt", net, {"name": "t"})
    doc = torch.load(tmp_path / "new.pt", weights_only=True)
    assert doc["format"] == FORMAT
    doc["model"]["node_type.weight"] = doc["model"]["node_type.weight"][:3].clone()
    torch.save(doc, tmp_path / "old.pt")
    old, _ = load_model(tmp_path / "old.pt")
    w = old.encoder.node_type.weight
    assert w.shape[0] == 4 and torch.equal(w[3], w[2]) and torch.equal(w[:3], net.encoder.node_type.weight[:3])
    g = GRAPHS[0]
    inst = from_graphs([g])
    as_lines = dataclasses.replace(inst, task_kind=torch.zeros_like(inst.task_kind))
    with torch.inference_mode():
        assert torch.equal(old.encoder.encode_graph(inst), old.encoder.encode_graph(as_lines))


def test_training_state_saved_before_the_round_type_resumes():
    """Adam's moments of the node-type weight saved with 3 rows get a zero row for the round, so
    a step runs (a run started before the task kind resumes)."""
    from farmroute.nn.checkpoint import _fit_moments

    w = torch.nn.Parameter(torch.randn(3, 4))
    opt = torch.optim.Adam([w], lr=1e-2)
    w.grad = torch.ones_like(w)
    opt.step()
    state = opt.state_dict()
    w4 = torch.nn.Parameter(torch.cat([w.detach(), w.detach()[2:3]], 0))
    opt4 = torch.optim.Adam([w4], lr=1e-2)
    opt4.load_state_dict(state)
    _fit_moments(opt4)
    st = opt4.state[w4]
    assert st["exp_avg"].shape == (4, 4) and torch.equal(st["exp_avg"][3], torch.zeros(4))
    assert torch.equal(st["exp_avg"][:3], opt.state[w]["exp_avg"])
    w4.grad = torch.ones_like(w4)
    opt4.step()
