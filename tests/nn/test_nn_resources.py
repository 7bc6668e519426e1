"""The network with tanks and shifts: the environment's refills and day breaks, the tank-left and
day-left context, the one-instance decoder against the batched one step by step, the upgrade of a
checkpoint to the new context, and the environment's costs against the evaluator's."""

from __future__ import annotations

import dataclasses
import logging

import numpy as np
import pytest
import torch
import yaml

from farmroute.io.fields import read_field_file
from farmroute.io.fleet import load_fleet
from farmroute.nn.checkpoint import with_resource_context
from farmroute.nn.config import ModelConfig
from farmroute.nn.decode import Greedy, row_plans
from farmroute.nn.env import CONTEXT, replay
from farmroute.nn.fast import greedy_plan
from farmroute.nn.instance import from_graphs, relabel_entrances
from farmroute.nn.model import JPDSNet
from farmroute.plan.evaluate import evaluate
from farmroute.plan.plan import OBJECTIVES, validate
from farmroute.problem.build import problem_from
from tests.conftest import SAMPLES
from tests.nn.test_nn import SMALL

FIELD = SAMPLES / "dk_farm" / "fields.geojson"
SPRAYERS = SAMPLES / "dk_farm" / "sprayers.yaml"


def _graph(tmp_path_factory, material: str | None, capacity, shift_h, headland: str, speeds: bool = False):
    logging.getLogger("farmroute").setLevel(logging.ERROR)
    doc = yaml.safe_load(SPRAYERS.read_text())
    if material is None:
        for key in ("material", "rate_per_ha", "unit", "service_time_min", "service_points"):
            doc["operation"].pop(key)
    else:
        doc["operation"]["material"] = material
    for v in doc["vehicles"]:
        v.pop("capacity", None) if capacity is None else v.__setitem__("capacity", capacity)
        v["shift_h"] = shift_h
    if speeds:  # inside plots at 60 % of the transfer speed: every leg on the travel-time tables
        for v in doc["vehicles"]:
            v["field_speed_kmh"] = round(0.6 * v["transfer_speed_kmh"], 1)
    d = tmp_path_factory.mktemp("fleet")
    (d / "fleet.yaml").write_text(yaml.safe_dump(doc))
    fleet = dataclasses.replace(load_fleet(d / "fleet.yaml"), headland=headland)
    return problem_from(read_field_file(FIELD), fleet).graph


CASES = {
    "apply, rounds last": ("apply", 1200.0, 1.2, "last"),
    "collect": ("collect", 1500.0, 1.5, "skip"),
    "shifts only": (None, None, 0.8, "skip"),
    "tanks smaller than some tasks": ("apply", 400.0, 2.0, "skip"),
    "tanks and days with field speeds": ("apply", 1200.0, 1.2, "last", True),
    "collect with field speeds": ("collect", 400.0, 1.5, "skip", True),
}


@pytest.fixture(scope="module", params=list(CASES))
def graph(request, tmp_path_factory):
    return _graph(tmp_path_factory, *CASES[request.param])


@pytest.fixture(scope="module")
def net():
    torch.manual_seed(5)
    cfg = ModelConfig(**{**SMALL.to_dict(), "objective_conditioned": True, "resource_context": True})
    return JPDSNet(cfg).eval()


def test_the_one_instance_decoder_matches_the_batched_one_step_by_step(graph, net):
    for objective in OBJECTIVES:
        with torch.inference_mode():
            inst = from_graphs([graph])
            cache = net.encode(inst, objective)
            want = row_plans(Greedy(need_logp=False).run(net, inst, objective, cache), [graph])[0]
            trace: list = []
            got = greedy_plan(net, inst, cache, trace)
            node = torch.tensor([[t[5] for t in trace]])
            ent = torch.tensor([[t[6] for t in trace]])
            rec = replay(inst, node, ent)
            hidden = net.hidden_for(cache, rec.node, rec.entrance, rec.veh_before)
            logits = net.actor_logits(cache, hidden, rec.veh_before, rec.context, rec.legs, rec.mask)[0]
        validate(graph, got)
        assert [list(r) for r in got.routes] == [list(r) for r in want.routes]
        assert rec.context.shape[-1] == CONTEXT
        for t, (lg, _veh, ctx, legs, mask, _, _) in enumerate(trace):
            assert torch.equal(ctx, rec.context[0, t]), t
            assert torch.equal(mask, rec.mask[0, t])
            assert torch.allclose(legs[mask], rec.legs[0, t][mask])
            assert torch.allclose(lg[mask], logits[t][mask], atol=1e-5, rtol=1e-5)


def test_the_context_says_how_much_tank_and_day_are_left(graph, net):
    """Inside a route the tank left and the day left fall from 1 as the vehicle works, and
    come back to 1 after a refill or a day break; between routes they read 1."""
    with torch.inference_mode():
        inst = from_graphs([graph])
        trace: list = []
        greedy_plan(net, inst, net.encode(inst, "distance"), trace)
    tank = np.array([float(t[2][6]) for t in trace])
    day = np.array([float(t[2][7]) for t in trace])
    inside = np.array([t[1] >= 0 for t in trace])
    assert (tank[~inside] == 1).all() and (day[~inside] == 1).all()
    assert ((tank >= -1e-6) & (tank <= 1 + 1e-6)).all() and ((day >= -1e-6) & (day <= 1 + 1e-6)).all()
    r = graph.resources
    if r.has_tanks:
        assert tank[inside].min() < 0.5 and (np.diff(tank[inside]) > 0.2).any()  # emptied, refilled
    else:
        assert (tank == 1).all()
    assert day[inside].min() < 0.5 and (np.diff(day[inside]) > 0.2).any()  # a day ended, one began


def test_the_environment_prices_a_placement_the_split_can_only_improve(graph, net):
    """The environment's refills and breaks are one way to drive the sequence; the evaluator's
    stops, placed optimally for the objective, cost no more (distance, fuel; no headland waits,
    which the environment's day rule does not foresee)."""
    if graph.has_precedence:
        pytest.skip("the environment's day rule does not foresee the headland waits")
    for objective in ("distance", "fuel"):
        with torch.inference_mode():
            inst = from_graphs([graph])
            trace: list = []
            plan = greedy_plan(net, inst, net.encode(inst, objective), trace)
            rec = replay(inst, torch.tensor([[t[5] for t in trace]]), torch.tensor([[t[6] for t in trace]]))
        env_dist, _, env_fuel = rec.costs[0].sum(0).tolist()
        ev = evaluate(graph, plan, objective)
        value = float(ev.transfer_m.sum()) if objective == "distance" else float(ev.fuel_l.sum())
        assert value <= (env_dist if objective == "distance" else env_fuel) + 1e-6
        assert ev.use is not None and not ev.use.violations


def test_relabelled_entrances_keep_the_plan(graph, net):
    inst = from_graphs([graph])
    flip = torch.rand(inst.line_mask.shape, generator=torch.Generator().manual_seed(2)) < 0.5
    relabelled = relabel_entrances(inst, flip)
    with torch.inference_mode():
        a = row_plans(Greedy(need_logp=False).run(net, inst, "time"), [graph])[0]
        b = row_plans(Greedy(need_logp=False).run(net, relabelled, "time"), [graph])[0]
    ea = evaluate(graph, a, "time").objective("time")
    eb = evaluate(graph, b, "time").objective("time")
    assert np.isfinite(ea) and np.isfinite(eb)  # both drivable; the symmetry is exact for the env
    rec_a = replay(inst, *_actions(inst, a))
    rec_b = replay(relabelled, *_actions(relabelled, a))
    assert torch.allclose(rec_a.costs.sum(1), rec_b.costs.sum(1))


def _actions(inst, plan):
    from farmroute.nn.env import plan_actions

    return plan_actions(inst, [plan])


def test_upgrading_a_checkpoint_to_the_context_changes_nothing_until_it_is_trained(graph):
    torch.manual_seed(7)
    old = JPDSNet(ModelConfig(**{**SMALL.to_dict(), "objective_conditioned": True})).eval()
    new = with_resource_context(old)
    assert new.cfg.resource_context and new.cfg.n_context == old.cfg.n_context + 2
    assert new.query[0].weight.shape[1] == old.query[0].weight.shape[1] + 2
    with torch.inference_mode():
        inst = from_graphs([graph])
        for objective in OBJECTIVES:
            a = greedy_plan(old, inst, old.encode(inst, objective))
            b = greedy_plan(new, inst, new.encode(inst, objective))
            assert a.routes == b.routes


def test_jpds_uses_a_tank_checkpoint_for_graphs_with_tanks_and_decodes_in_their_environment(
    graph, net, tmp_path, monkeypatch
):
    """``jpds-tanks-<objective>.pt`` in the models folder plans the graphs with tanks or shifts
    (decoded in the tank environment: it reads the context), the other checkpoints the rest and,
    as shipped, a network without the context decodes the graph without tanks; the plans keep
    their stops and no solver falls back."""
    from farmroute.nn.checkpoint import save_checkpoint
    from farmroute.nn.pipeline import decoded_graph
    from farmroute.solvers import jpds, solve
    from farmroute.solvers.stop import MaxRuntime

    plain = JPDSNet(ModelConfig(**{**SMALL.to_dict(), "objective_conditioned": True})).eval()
    save_checkpoint(tmp_path / "jpds.pt", plain, {"name": "plain"})
    save_checkpoint(tmp_path / "jpds-tanks-distance.pt", net, {"name": "tanks"})
    monkeypatch.setenv("FARMROUTE_MODELS", str(tmp_path))
    jpds._load.cache_clear()
    try:
        assert jpds.checkpoint_path("distance", resources=True).name == "jpds-tanks-distance.pt"
        assert jpds.checkpoint_path("time", resources=True).name == "jpds.pt"
        assert jpds.checkpoint_path("distance").name == "jpds.pt"
        assert decoded_graph(graph, net) is graph and decoded_graph(graph, plain) is graph.base
        for objective, name in (("distance", "tanks"), ("time", "plain")):
            r = solve(graph, objective, MaxRuntime(1.0), seed=0, solver="jpds", allow_fallback=False)
            assert r.fallback is None and r.stats.checkpoint["name"] == name
            assert r.plan.stops is not None and not evaluate(graph, r.plan).use.violations
        base = solve(graph.base, "distance", MaxRuntime(1.0), seed=0, solver="jpds-greedy", allow_fallback=False)
        assert base.stats.checkpoint["name"] == "plain"
    finally:
        jpds._load.cache_clear()


def test_a_graph_without_tanks_costs_the_same_in_a_batch_with_tanks(graph, net):
    """The environment's arithmetic for a row without tanks or shifts is the old one, bit for
    bit, even beside rows with them; beside a graph with road and field speeds its legs take the
    derived travel-time tables (metres / transfer speed, equal to rounding)."""
    from tests.plan.test_plan import random_graph

    plain = random_graph(len(graph.line_ids) // 2, graph.n_vehicles, seed=3)
    with torch.inference_mode():
        alone = Greedy(need_logp=False).run(net, from_graphs([plain]), "time").record
        both = Greedy(need_logp=False).run(net, from_graphs([plain, graph]), "time").record
    t = alone.steps
    assert torch.equal(both.node[0, :t], alone.node[0]) and not both.alive[0, t:].any()
    if graph.times is None:
        assert torch.equal(both.costs[0, :t], alone.costs[0])
    else:
        torch.testing.assert_close(both.costs[0, :t], alone.costs[0], rtol=1e-12, atol=1e-9)
