"""JPDS-NN: environment, masks, distributions, teacher forcing, augmentation, checkpoints, jpds solver."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from farmroute.nn.checkpoint import FORMAT, CheckpointError, load_model, save_checkpoint
from farmroute.nn.config import ModelConfig
from farmroute.nn.decode import (
    Augmented,
    Greedy,
    MultiStart,
    SampleChoice,
    Sampling,
    SplitSearch,
    TeacherForced,
    best_plans,
    rollout,
    row_plans,
)
from farmroute.nn.env import EDVRPEnv, plans_from_record, replay
from farmroute.nn.instance import from_graphs, relabel_entrances, rotate_headings
from farmroute.nn.model import JPDSNet
from farmroute.plan.evaluate import evaluate
from farmroute.plan.plan import OBJECTIVES, Plan, validate
from farmroute.problem.task_graph import TaskGraph
from tests.plan.test_plan import by_hand, random_graph

SMALL = ModelConfig(d_model=32, n_heads=4, n_layers=2, ffn_dim=64, vehicle_layers=1)


def shared_depot(g: TaskGraph) -> TaskGraph:
    """Every vehicle starts and ends at vehicle 0's points."""
    O = np.broadcast_to(g.O[:1], g.O.shape)
    E = np.broadcast_to(g.E[:1], g.E.shape)
    return dataclasses.replace(g, O=O, E=E)


@pytest.fixture(scope="module")
def net():
    torch.manual_seed(0)
    return JPDSNet(SMALL).eval()


GRAPHS = [
    random_graph(1, 1, 1),
    random_graph(2, 3, 2),
    random_graph(7, 6, 3),
    shared_depot(random_graph(40, 4, 4)),
    random_graph(25, 1, 5),
    shared_depot(random_graph(13, 2, 6)),
]


def figures(g, plan):
    s, _, t, c = by_hand(g, plan.routes)
    return {"distance": sum(s), "time": max(t), "fuel": sum(c)}


@pytest.mark.parametrize(
    "strategy",
    [Greedy(), Sampling(3, seed=2), MultiStart(4), Augmented(Greedy(), 3), SplitSearch((0.5, 1.0))],
    ids=lambda s: s.name,
)
def test_plans_valid_and_costs_equal_the_formulas(net, strategy):
    """Mixed sizes in one padded batch; the per-step costs summed equal docs/PROBLEM.md's figures."""
    with torch.no_grad():
        r = strategy.run(net, from_graphs(GRAPHS), "time")
    plans = row_plans(r, GRAPHS)
    assert len(plans) == r.costs.shape[0] >= len(GRAPHS)
    for p, s, c in zip(plans, r.source.tolist(), r.costs.numpy()):
        g = GRAPHS[s]
        validate(g, p)
        f = figures(g, p)
        assert c == pytest.approx([f["distance"], f["time"], f["fuel"]], rel=1e-9, abs=1e-6)
    best, vals = best_plans(r, GRAPHS, "time")
    for g, p, v in zip(GRAPHS, best, vals):
        assert evaluate(g, p).makespan_s == pytest.approx(v)


@pytest.mark.parametrize("n,m", [(1, 1), (300, 6), (60, 3)])
def test_masks_along_a_sampled_episode(net, n, m):
    g = random_graph(n, m, seed=n + m)
    inst = from_graphs([g])
    with torch.no_grad():
        r = Sampling(1, seed=1).run(net, inst, "distance")
    rec = r.record
    mask = rec.mask[0]  # (T, N', 2)
    node, veh, alive = rec.node[0], rec.veh_before[0], rec.alive[0]
    worked = set()
    for t in range(rec.steps):
        if not alive[t]:
            continue
        opts = mask[t]
        assert opts[node[t], rec.entrance[0, t]], "the action taken was valid"
        assert not opts[: 2 * m, 1].any(), "start/end nodes have one option"
        if veh[t] < 0:  # between routes: only start nodes
            assert not opts[m:].any() and opts[:m, 0].any()
        else:
            assert not opts[:m].any(), "no start node inside a route"
            ends = torch.nonzero(opts[m : 2 * m, 0]).flatten().tolist()
            assert ends in ([], [int(veh[t])]), "only the vehicle's own end node"
            used_after = set(veh[: t + 1][veh[: t + 1] >= 0].tolist())
            if len(used_after) == m:
                assert ends == [], "the last vehicle cannot end while lines remain"
        if node[t] >= 2 * m:
            j = int(node[t]) - 2 * m
            assert j not in worked
            worked.add(j)
            assert not mask[t + 1 :, node[t]].any() if t + 1 < rec.steps else True
    assert worked == set(range(n))


def test_joint_distribution_sums_to_one(net):
    inst = from_graphs(GRAPHS)
    with torch.no_grad():
        r = Sampling(2, seed=0).run(net, inst, "fuel")
        cache = net.encode(r.inst, "fuel")
        hidden = net.hidden_for(cache, r.record.node, r.record.entrance, r.record.veh_before)
        lp = net.actor_logp(cache, hidden, r.record.veh_before, r.record.context, r.record.legs, r.record.mask)
    total = lp.exp().flatten(-2).sum(-1)
    assert torch.allclose(total, torch.ones_like(total), atol=1e-5)
    assert (lp.exp().flatten(-2)[~r.record.mask.flatten(-2)] == 0).all()


@pytest.mark.parametrize("temperature", [1.0, 0.5])
def test_teacher_forced_logp_equal_step_by_step(net, temperature):
    inst = from_graphs(GRAPHS)
    with torch.no_grad():
        r = Sampling(2, temperature=temperature, seed=5).run(net, inst, "distance")
        lp, ent, val = TeacherForced(temperature).score(net, r.inst, net.encode(r.inst, "distance"), r.record)
    assert (lp - r.logp).abs().max() <= 1e-5
    assert (ent >= -1e-6).all() and val.shape == lp.shape
    # the same through replaying the actions from scratch
    with torch.no_grad():
        lp2, _, _ = TeacherForced(temperature)(net, r.inst, "distance", r.record.node, r.record.entrance)
    assert (lp2 - r.logp).abs().max() <= 1e-5


def test_teacher_forced_gradients_flow(net):
    model = JPDSNet(SMALL)
    inst = from_graphs(GRAPHS[:3])
    with torch.no_grad():
        r = Sampling(1, seed=1).run(model, inst, "time")
    lp, _, val = TeacherForced().score(model, r.inst, model.encode(r.inst, "time"), r.record)
    (lp.sum() + val.sum()).backward()
    assert model.layers[0].qkv.weight.grad.abs().sum() > 0
    assert model.critic_head[0].weight.grad.abs().sum() > 0


def test_augmented_instance_same_objectives_for_the_same_plan():
    g = random_graph(12, 3, seed=9)
    inst = from_graphs([g])
    plan = Plan.from_lists(
        [[(0, 1), (5, 0), (3, 1)], [(1, 0), (2, 0), (4, 1), (6, 0)], [(7, 1), (8, 0), (9, 1), (10, 0), (11, 1)]]
    )
    flip = torch.zeros((1, 12), dtype=torch.bool)
    flip[0, [0, 2, 3, 9]] = True
    aug = relabel_entrances(rotate_headings(inst, 1.1, reflect=True), flip)
    # the plan in the augmented labelling: flipped lines enter by the other entrance
    acts_node, acts_ent = [], []
    for k, route in enumerate(plan.routes):
        acts_node.append(k)
        acts_ent.append(0)
        for j, e in route:
            acts_node.append(2 * 3 + j)
            acts_ent.append(e ^ int(flip[0, j]))
        if k < 2:
            acts_node.append(3 + k)
            acts_ent.append(0)
    node, ent = torch.tensor([acts_node]), torch.tensor([acts_ent])
    base = replay(
        inst, node, torch.tensor([[e ^ int(flip[0, n - 6]) if n >= 6 else 0 for n, e in zip(acts_node, acts_ent)]])
    )
    other = replay(aug, node, ent)
    f = figures(g, plan)
    assert base.costs.sum(1)[0].tolist() == pytest.approx([f["distance"], f["time"], f["fuel"]])
    assert other.costs.sum(1)[0].tolist() == pytest.approx([f["distance"], f["time"], f["fuel"]])
    # headings: rotation keeps unit vectors; relabelling turns a line round
    assert torch.allclose(aug.line_feat[..., :2].norm(dim=-1), torch.ones(1, 12))


def test_checkpoint_round_trip(tmp_path, net):
    path = tmp_path / "m.pt"
    save_checkpoint(path, net, {"objective": "distance", "steps": 3})
    model, card = load_model(path)
    assert card == {"objective": "distance", "steps": 3} and model.cfg == SMALL
    inst = from_graphs(GRAPHS[:3])
    with torch.no_grad():
        a, b = Greedy().run(net, inst, "distance"), Greedy().run(model, inst, "distance")
    assert torch.equal(a.record.node, b.record.node) and torch.allclose(a.costs, b.costs)
    assert not list(tmp_path.glob("*.tmp"))


def test_checkpoint_errors(tmp_path, net):
    with pytest.raises(CheckpointError, match="no such"):
        load_model(tmp_path / "missing.pt")
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="not a readable"):
        load_model(bad)
    other = tmp_path / "other.pt"
    torch.save({"format": "farmroute.jpds/0", "config": {}, "model": {}, "card": {}}, other)
    with pytest.raises(CheckpointError, match="format"):
        load_model(other)
    wrong = tmp_path / "wrong.pt"
    doc = {"format": FORMAT, "config": ModelConfig().to_dict(), "model": net.state_dict(), "card": {}}
    torch.save(doc, wrong)  # SMALL weights with the default config
    with pytest.raises(CheckpointError, match="does not fit"):
        load_model(wrong)


# ---- the jpds solver ----


@pytest.fixture
def models(tmp_path, monkeypatch):
    monkeypatch.setenv("FARMROUTE_MODELS", str(tmp_path))
    return tmp_path


def _solve(name, g, objective="distance", seconds=5.0):
    from farmroute.solvers import solve
    from farmroute.solvers.stop import MaxRuntime

    return solve(g, objective, MaxRuntime(seconds), seed=0, solver=name)


def test_jpds_with_a_checkpoint(models, net):
    for obj in OBJECTIVES:
        save_checkpoint(models / f"jpds-{obj}.pt", net, {"objective": obj, "name": f"test-{obj}"})
    g = random_graph(30, 3, seed=4)
    for obj in OBJECTIVES:
        plan = _solve("jpds", g, obj)
        assert plan.fallback is None and plan.solver == "jpds"
        assert plan.stats.details["jpds"]["decoding"] == ["greedy", "multistart x8"] + (
            ["split x7", "augmented split x8"] if obj == "time" else []
        ) + ["augmented x8"]
        greedy_only = _solve("jpds-greedy", g, obj)
        assert greedy_only.stats.details["jpds"]["decoding"] == ["greedy"]
        assert plan.stats.details["jpds"]["objective"] <= greedy_only.stats.details["jpds"]["objective"] + 1e-9
        assert evaluate(g, plan.plan).objective(obj) == pytest.approx(plan.stats.details["jpds"]["objective"])
    auto = _solve("auto", g, "distance", 0.5)
    assert auto.stats.details["auto"] in ("jpds+ls", "ls (the greedy start's chain won)")
    best_start = min(auto.stats.details["jpds_objective"], auto.stats.details["greedy_objective"])
    assert evaluate(g, auto.plan).distance_m <= best_start + 1e-6


@pytest.mark.parametrize("case", ["missing", "corrupt", "version", "objective", "too-big"])
def test_jpds_falls_back_to_oga_or_ls_on_a_farm_too_large(models, net, case, monkeypatch, caplog):
    path = models / "jpds-distance.pt"
    if case == "corrupt":
        path.write_bytes(b"\x00" * 100)
    elif case == "version":
        torch.save({"format": "farmroute.jpds/99", "config": {}, "model": {}, "card": {}}, path)
    elif case == "objective":
        save_checkpoint(path, net, {"objective": "time"})
    elif case == "too-big":
        save_checkpoint(path, net, {"objective": "distance"})
        monkeypatch.setattr("farmroute.solvers.jpds.MAX_LINES", 5)
    g = random_graph(8, 2, seed=1)
    with caplog.at_level("WARNING", logger="farmroute"):
        plan = _solve("jpds", g, "distance", 0.3)
    validate(g, plan.plan)
    to = "ls" if case == "too-big" else "oga"  # a farm too large for the network: the strongest solver
    assert plan.fallback.asked == "jpds" and plan.fallback.to == to and plan.planned_by == to
    assert plan.fallback.reason in caplog.text and "solver jpds did not plan" in caplog.text
    assert plan.stats.checkpoint is None  # no network planned
    caplog.clear()
    with caplog.at_level("WARNING", logger="farmroute"):
        auto = _solve("auto", g, "distance", 0.2)
    assert auto.stats.details["auto"] == "ls" and auto.planned_by == "ls"
    assert auto.fallback.as_dict() == {"from": "auto", "to": "ls", "reason": plan.fallback.reason}
    assert "solver auto did not plan" in caplog.text
    from farmroute.solvers import FallbackRefused, solve
    from farmroute.solvers.stop import MaxRuntime

    for name in ("jpds", "jpds-greedy", "auto"):  # refused: the reason, and no other solver runs
        with pytest.raises(FallbackRefused, match="did not plan") as exc:
            solve(g, "distance", MaxRuntime(0.2), solver=name, allow_fallback=False)
        assert exc.value.reason == plan.fallback.reason and exc.value.asked == name


def test_plan_cli_reports_the_fallback(models, tmp_path):
    import json

    from typer.testing import CliRunner

    from farmroute.cli import app
    from tests.conftest import SAMPLES

    out = tmp_path / "p"
    r = CliRunner().invoke(
        app,
        [
            "plan",
            str(SAMPLES / "synthetic" / "fields.geojson"),
            str(SAMPLES / "synthetic" / "fleet.yaml"),
            "--solver",
            "jpds",
            "--time-limit",
            "0.5",
            "--out",
            str(out),
        ],
    )
    assert r.exit_code == 0, r.stderr
    assert "solver jpds did not plan: no JPDS-NN checkpoint" in r.stderr and "FARMROUTE_MODELS" in r.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["solver"] == "jpds" and summary["planned_by"] == "oga" and summary["checkpoint"] is None
    assert summary["fallback"]["from"] == "jpds" and summary["fallback"]["to"] == "oga"
    assert summary["fallback"]["reason"].startswith("no JPDS-NN checkpoint for objective time")
    assert "FALLBACK: jpds did not plan" in r.stdout  # the table's title


def test_env_rejects_unfinished_actions():
    inst = from_graphs([random_graph(3, 1, 0)])
    with pytest.raises(ValueError, match="do not finish"):
        replay(inst, torch.tensor([[0, 2]]), torch.tensor([[0, 0]]))
    assert EDVRPEnv(inst).max_steps() == 5


def test_no_empty_routes_rows_give_every_started_vehicle_a_line(net):
    g = random_graph(20, 4, seed=3)
    inst = from_graphs([g, g])
    with torch.no_grad():
        rec, _ = rollout(
            net,
            inst,
            net.encode(inst, "time"),
            "time",
            SampleChoice(torch.Generator().manual_seed(1)),
            no_empty_routes=torch.tensor([True, False]),
        )
    plans = plans_from_record(inst, rec, [4, 4])
    for p in plans:
        validate(g, p)
    started = [int(v) for v in rec.node[0][rec.alive[0] & (rec.node[0] < 4)]]
    assert started and all(len(plans[0].routes[k]) >= 1 for k in started)
    # re-scoring uses the recorded (restricted) mask: log-probs still match step by step
    with torch.no_grad():
        lp, _, _ = TeacherForced().score(net, inst, net.encode(inst, "time"), rec)
        r2 = Sampling(1, seed=4).run(net, inst, "time")
    assert torch.isfinite(lp).all() and r2.costs.shape == (2, 3)


def test_forced_split_ends_routes_at_the_threshold(net):
    g = random_graph(30, 3, seed=8)
    inst = from_graphs([g, g])
    with torch.no_grad():
        rec, logp = rollout(
            net,
            inst,
            net.encode(inst, "time"),
            "time",
            greedy_choice_for_test,
            no_empty_routes=torch.tensor([True, True]),
            end_after=torch.tensor([0.5, float("inf")]),
        )
    plans = plans_from_record(inst, rec, [3, 3])
    for p in plans:
        validate(g, p)
    assert sum(1 for r in plans[0].routes if r) >= 2  # the forced row split the work
    ends = (rec.node[0] >= 3) & (rec.node[0] < 6) & rec.alive[0]
    assert torch.isfinite(logp[0][ends]).all()  # forced actions carry the policy's log-probability


def greedy_choice_for_test(flat, t):
    return flat.argmax(1)


def test_forced_split_threshold_hides_early_ends(net):
    g = random_graph(40, 2, seed=2)
    inst = from_graphs([g])
    with torch.no_grad():
        rec, logp = rollout(
            net,
            inst,
            net.encode(inst, "time"),
            "time",
            greedy_choice_for_test,
            no_empty_routes=torch.tensor([True]),
            end_after=torch.tensor([0.8]),
        )
        lp, _, _ = TeacherForced().score(net, inst, net.encode(inst, "time"), rec)
    assert (lp - logp).abs().max() <= 1e-5
    ends = [t for t in range(rec.steps) if rec.alive[0, t] and 2 <= int(rec.node[0, t]) < 4]
    assert ends and all(float(rec.context[0, t, 0]) >= 0.8 for t in ends)
    assert torch.isfinite(lp[rec.alive]).all()


@pytest.mark.parametrize(
    "strategy", [Greedy(), MultiStart(4), SplitSearch((0.8,)), Augmented(Greedy(), 3)], ids=lambda s: s.name
)
def test_forced_first_tasks_are_kept_and_reserved(net, strategy):
    g = random_graph(15, 3, seed=12)
    fixed = {0: (7, 1), 2: (3, 0)}
    inst = from_graphs([g], [fixed])
    with torch.no_grad():
        r = strategy.run(net, inst, "time")
    for p in row_plans(r, [g]):
        validate(g, p)
        assert p.routes[0][0] == (7, 1) and p.routes[2][0] == (3, 0)


def test_jpds_and_auto_keep_forced_first_tasks(models, net):
    save_checkpoint(models / "jpds.pt", net, {"objective": "all"})
    from farmroute.solvers import solve
    from farmroute.solvers.stop import MaxRuntime

    g = random_graph(20, 3, seed=5)
    fixed = {1: (4, 0)}
    for name in ("jpds", "jpds-greedy", "auto"):
        plan = solve(g, "distance", MaxRuntime(0.5), seed=0, solver=name, fixed_first=fixed)
        assert plan.plan.routes[1][0] == (4, 0) and plan.fallback is None


@pytest.fixture(scope="module")
def shipped():
    """The objective-conditioned network shipped in the repository's models/."""
    from tests.conftest import ROOT

    return load_model(ROOT / "models" / "jpds.pt")[0]


STAGES = ["greedy", "multistart x8", "split x7", "augmented split x8", "augmented x8"]  # decode's stages for time


@pytest.mark.parametrize("failing", ["multistart x8", "split x7", "augmented x8"])
def test_a_failing_decoding_stage_keeps_the_best_plan_so_far(shipped, failing, monkeypatch, caplog):
    """A later decoding stage that raises RuntimeError (a strategy's run) or PlanError (its plan
    does not fit the task graph) is skipped with a warning; the other stages still run and the
    best plan so far comes back, valid."""
    from farmroute.nn import pipeline as jpds
    from farmroute.plan.plan import PlanError

    g = random_graph(10, 2, seed=4)
    calls = []
    if failing == "split x7":  # the stage's plan is rejected: validate runs once per later stage
        real_validate = jpds.validate

        def validate_(graph, plan):
            calls.append(None)
            if len(calls) == STAGES.index(failing):
                raise PlanError("line 3 appears twice")
            return real_validate(graph, plan)

        monkeypatch.setattr(jpds, "validate", validate_)
        reason = "PlanError: line 3 appears twice"
    else:
        cls = MultiStart if failing.startswith("multistart") else Augmented

        def broken(self, *a, **kw):
            calls.append(None)
            raise RuntimeError("not enough memory")

        monkeypatch.setattr(cls, "run", broken)
        reason = "RuntimeError: not enough memory"
    with caplog.at_level("WARNING", logger="farmroute"):
        plan, stats = jpds.decode(g, "time", shipped)  # no deadline: every stage is tried
    assert calls, "the failure was never triggered"
    validate(g, plan)
    assert evaluate(g, plan).makespan_s == pytest.approx(stats["objective"])
    assert stats["objective"] <= stats["greedy_objective"] + 1e-9
    # Augmented.run broken: both augmented stages fail
    failed = [s for s in STAGES if s == failing or (failing.startswith("augmented") and s.startswith("augmented"))]
    assert stats["decoding"] == [s for s in STAGES if s not in failed]  # the others still ran
    assert failing not in stats["after"] and list(stats["after"]) == stats["decoding"]
    warned = [r for r in caplog.records if r.name == "farmroute" and r.levelname == "WARNING"]
    assert [r.getMessage() for r in warned] == [
        f"jpds: {s} decoding failed ({reason}); kept the best plan so far" for s in failed
    ]


def test_split_search_with_forced_tasks_never_dead_ends(net):
    """A fast vehicle, a slow one, and the vehicle with the forced task last: the open lines run
    out while a route is below its threshold; the vehicle must still be able to end."""
    g = random_graph(12, 3, seed=21)
    vs = list(g.vehicles)
    vs[0] = dataclasses.replace(vs[0], work_speed_mps=6.0, transfer_speed_mps=6.9)
    vs[1] = dataclasses.replace(vs[1], work_speed_mps=0.5, transfer_speed_mps=2.0)
    g = dataclasses.replace(g, vehicles=tuple(vs))
    inst = from_graphs([g], [{2: (5, 0)}])
    forced = torch.tensor([[0, -1]])  # vehicle 0 first
    with torch.no_grad():
        for thr in (1.3, 0.7, 3.0):
            rec, _ = rollout(
                net,
                inst,
                net.encode(inst, "time"),
                "time",
                greedy_choice_for_test,
                forced=forced,
                no_empty_routes=torch.tensor([True]),
                end_after=torch.tensor([thr]),
            )
            (p,) = plans_from_record(inst, rec, [3])
            validate(g, p)
            assert p.routes[2][0] == (5, 0)


def test_unsplit_rows_may_end_routes_themselves(net):
    g = random_graph(20, 3, seed=4)
    inst = from_graphs([g])
    env_mask_rows = []
    with torch.no_grad():
        rec, _ = rollout(
            net, inst, net.encode(inst, "time"), "time", greedy_choice_for_test, end_after=torch.tensor([float("inf")])
        )
    in_route = rec.alive[0] & (rec.veh_before[0] >= 0)
    ends_open = rec.mask[0, :, 3:6, 0].any(-1)
    env_mask_rows.append(bool((ends_open & in_route).any()))
    assert env_mask_rows == [True]  # the end node is offered (not hidden forever) on rows without a split
    assert not rec.forced.any()


def test_plan_actions_replay_any_plan_exactly(net):
    """A plan from another solver → the environment's actions: replayed (also on a relabelled,
    rotated copy) they cost exactly the evaluator's figures and map back to the same plan."""
    from farmroute.nn.env import plan_actions
    from farmroute.solvers import solve
    from farmroute.solvers.stop import MaxIterations

    graphs = [random_graph(12, 3, seed=31), shared_depot(random_graph(20, 4, seed=32)), random_graph(5, 2, seed=33)]
    plans = [solve(g, "time", MaxIterations(5), seed=0, solver="ls").plan for g in graphs]
    inst = from_graphs(graphs)
    flip = torch.rand(inst.line_mask.shape, generator=torch.Generator().manual_seed(4)) < 0.5
    for x in (inst, relabel_entrances(rotate_headings(inst, 0.7, reflect=True), flip)):
        node, ent = plan_actions(x, plans)
        rec = replay(x, node, ent)
        back = plans_from_record(x, rec, [g.n_vehicles for g in graphs])
        for g, p, q, c in zip(graphs, plans, back, rec.costs.sum(1)):
            assert [list(r) for r in q.routes] == [list(r) for r in p.routes]
            want = figures(g, p)
            assert float(c[0]) == pytest.approx(want["distance"], abs=1e-6)
            assert float(c[1]) == pytest.approx(want["time"], abs=1e-6)
            assert float(c[2]) == pytest.approx(want["fuel"], abs=1e-9)
