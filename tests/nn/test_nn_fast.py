"""The one-instance greedy decoder (farmroute.nn.fast) against the batched environment + actor."""

from __future__ import annotations

import pytest
import torch

from farmroute.nn.config import ModelConfig
from farmroute.nn.decode import Greedy, row_plans
from farmroute.nn.env import replay
from farmroute.nn.fast import greedy_plan
from farmroute.nn.instance import from_graphs, relabel_entrances
from farmroute.nn.model import JPDSNet
from farmroute.plan.plan import OBJECTIVES, validate
from tests.nn.test_nn import GRAPHS, SMALL
from tests.plan.test_plan import random_graph


@pytest.fixture(scope="module", params=[False, True], ids=["plain", "conditioned"])
def net(request):
    torch.manual_seed(3)
    return JPDSNet(ModelConfig(**{**SMALL.to_dict(), "objective_conditioned": request.param})).eval()


def _routes(plan):
    return [list(r) for r in plan.routes]


CASES = [(g, None) for g in GRAPHS] + [
    (random_graph(15, 3, seed=12), {0: (7, 1), 2: (3, 0)}),
    (random_graph(9, 4, seed=2), {3: (8, 0)}),
    (random_graph(30, 2, seed=7), {0: (0, 1), 1: (29, 0)}),
]


def both_greedy(net, g, fixed, obj):
    """(the one-instance decoder's plan, the batched greedy's plan) of one instance."""
    with torch.inference_mode():
        inst = from_graphs([g], [fixed])
        cache = net.encode(inst, obj)
        want = row_plans(Greedy(need_logp=False).run(net, inst, obj, cache), [g])[0]
        return greedy_plan(net, inst, cache), want


@pytest.mark.parametrize("case", range(len(CASES)))
def test_same_plan_as_the_batched_greedy(net, case):
    g, fixed = CASES[case]
    for obj in OBJECTIVES:
        got, want = both_greedy(net, g, fixed, obj)
        validate(g, got)
        assert _routes(got) == _routes(want)
        for k, task in (fixed or {}).items():
            assert got.routes[k][0] == task


def test_same_plan_as_the_batched_greedy_with_road_and_field_speeds(net, timed_problem):
    """The synthetic farm with three speed profiles: both decoders time the legs on the tables."""
    g = timed_problem.graph
    assert g.times is not None
    for obj in OBJECTIVES:
        got, want = both_greedy(net, g, None, obj)
        validate(g, got)
        assert _routes(got) == _routes(want)


def test_relabelled_entrances_map_back(net):
    g = random_graph(20, 3, seed=8)
    base = from_graphs([g])
    inst = relabel_entrances(base, torch.rand(base.line_mask.shape, generator=torch.Generator().manual_seed(1)) < 0.5)
    assert bool(inst.flipped.any())
    with torch.inference_mode():
        cache = net.encode(inst, "fuel")
        want = row_plans(Greedy(need_logp=False).run(net, inst, "fuel", cache), [g])[0]
        assert _routes(greedy_plan(net, inst, cache)) == _routes(want)


@pytest.mark.parametrize("n,m", [(1, 1), (12, 3), (60, 5)])
def test_every_step_matches_the_batched_actor(net, n, m):
    """Logits, masks, legs and context at every step equal the batched environment's and
    actor's on the same trajectory (not just the argmax)."""
    g = random_graph(n, m, seed=n + m)
    with torch.inference_mode():
        inst = from_graphs([g])
        cache = net.encode(inst, "time")
        trace = []
        greedy_plan(net, inst, cache, trace)
        node = torch.tensor([[t[5] for t in trace]])
        ent = torch.tensor([[t[6] for t in trace]])
        rec = replay(inst, node, ent)
        hidden = net.hidden_for(cache, rec.node, rec.entrance, rec.veh_before)
        logits = net.actor_logits(cache, hidden, rec.veh_before, rec.context, rec.legs, rec.mask)[0]
    assert len(trace) == rec.steps
    for t, (lg, veh, ctx, legs, mask, _, _) in enumerate(trace):
        assert veh == int(rec.veh_before[0, t])
        assert torch.equal(mask, rec.mask[0, t])
        assert torch.equal(ctx, rec.context[0, t])
        assert torch.allclose(legs[mask], rec.legs[0, t][mask])
        assert torch.equal(torch.isfinite(lg), torch.isfinite(logits[t]))
        assert torch.allclose(lg[mask], logits[t][mask], atol=1e-5, rtol=1e-5)


def test_batch_of_two_is_refused(net):
    inst = from_graphs([GRAPHS[1], GRAPHS[2]])
    with pytest.raises(ValueError, match="one instance"):
        greedy_plan(net, inst, net.encode(inst))
