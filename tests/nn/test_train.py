"""Training: a few tiny steps lower the loss, checkpoint, resume to the same state, log, report."""

from __future__ import annotations

import csv
import dataclasses
from functools import partial

import pytest
import torch
from typer.testing import CliRunner

from farmroute.cli import app
from farmroute.nn.checkpoint import load_model
from farmroute.nn.config import ModelConfig
from farmroute.nn.train import TrainConfig
from farmroute.nn.train import Trainer as _Trainer
from farmroute.scenarios.dataset import generate_set
from farmroute.scenarios.generator import ScenarioSpec
from farmroute.solvers.greedy import greedy_routes
from tests.conftest import assert_refused, tree

Trainer = partial(_Trainer, baseline=greedy_routes)  # the CLI's baseline (nn imports no solver)

TINY = ModelConfig(d_model=16, n_heads=2, n_layers=1, ffn_dim=32, vehicle_layers=1)


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    root = tmp_path_factory.mktemp("sets")
    generate_set(root / "train", 6, 11, ScenarioSpec(plots=(1, 2), vehicles=(1, 3)), workers=1)
    generate_set(root / "val", 3, 12, ScenarioSpec(plots=(1, 2), vehicles=(1, 3)), workers=1)
    return root


def cfg(**kw):
    base = dict(
        objective="distance",
        instances_per_batch=3,
        group=2,
        pretrain_steps=2,
        freeze_encoder_steps=1,
        checkpoint_every_s=1e9,
        seed=3,
    )
    return TrainConfig(**{**base, **kw})


def test_pretraining_lowers_the_clustering_loss(data, tmp_path):
    tr = Trainer(cfg(pretrain_steps=40, pretrain_lr=3e-3), TINY, [data / "train"], [], tmp_path)
    losses = [tr.pretrain_step() for _ in range(40)]
    assert sum(losses[-5:]) / 5 < 0.8 * sum(losses[:5]) / 5


def test_ppo_lowers_the_policy_loss_on_a_fixed_batch(data, tmp_path, monkeypatch):
    """PPO's surrogate on one stored batch goes down over its inner epochs (the update works).

    One PPO step = one batch of rollouts, re-scored in each of its inner epochs: the loss each
    epoch back-propagates (with no value or entropy term: the clipped surrogate alone) is read
    where it is back-propagated, one value per epoch, all on the same batch."""
    epochs = 6
    tr = Trainer(
        cfg(
            ppo_epochs=epochs,
            lr=3e-3,
            lr_max=3e-3,
            freeze_encoder_steps=0,
            entropy_coef=0.0,
            value_coef=0.0,
            group_weight=1.0,
        ),
        TINY,
        [data / "train"],
        [],
        tmp_path,
        budget_steps=10,
    )
    tr.state.pretrain_step = tr.cfg.pretrain_steps
    torch.manual_seed(0)
    losses, steps = [], []
    backward = torch.Tensor.backward

    def spy_backward(self, *a, **kw):
        losses.append(self.item())
        return backward(self, *a, **kw)

    monkeypatch.setattr(torch.Tensor, "backward", spy_backward)
    step = tr.opt.step

    def spy_step(*a, **kw):
        steps.append(None)
        return step(*a, **kw)

    tr.opt.step = spy_step
    stats = tr.ppo_step()
    assert len(losses) == len(steps) == epochs and stats["loss"] == pytest.approx(losses[-1])
    # epoch 0: ratio 1 and advantages of mean 0, so the surrogate starts at 0
    assert losses[0] == pytest.approx(0.0, abs=1e-5)
    # it goes down: epoch after epoch, the last epochs clearly below the first ones
    # (seen: 0, -0.005, -0.008, -0.010, -0.012, -0.013; with lr = 0 all stay at 0)
    assert all(b < a + 1e-4 for a, b in zip(losses, losses[1:])), losses
    assert sum(losses[-3:]) / 3 < sum(losses[:3]) / 3 - 0.003, losses
    assert losses[-1] < losses[0] - 0.005, losses
    assert stats["kl"] != 0.0  # the policy moved
    assert tr.state.step == 1 and tr.state.instances == 3


def test_checkpoint_and_resume_continue_exactly(data, tmp_path):
    a = Trainer(cfg(), TINY, [data / "train"], [data / "val"], tmp_path / "a", budget_steps=4)
    a.run()
    b = Trainer(cfg(), TINY, [data / "train"], [data / "val"], tmp_path / "b", budget_steps=4)
    b.run(stop_at_step=2)  # as if the process had been stopped there
    c = Trainer(cfg(), TINY, [data / "train"], [data / "val"], tmp_path / "b", budget_steps=4)
    c.load(tmp_path / "b" / "checkpoint.pt")
    assert c.state.step == 2
    c.run()
    for (name, pa), (_, pc) in zip(a.model.state_dict().items(), c.model.state_dict().items()):
        assert torch.allclose(pa, pc, atol=1e-6), name
    assert dataclasses.asdict(a.state)["instances"] == dataclasses.asdict(c.state)["instances"] == 12
    model, card = load_model(tmp_path / "a" / "model.pt")
    assert card["ppo_steps"] == 4 and card["objective"] == "distance" and card["validation"]["val_distance_m"] > 0
    rows = list(csv.DictReader(open(tmp_path / "a" / "train_log.csv")))
    assert [r["phase"] for r in rows] == ["init", "ppo"] and float(rows[-1]["val_vs_greedy"]) > 0


def test_conditioned_network_cycles_objectives(data, tmp_path):
    tr = Trainer(
        cfg(objective="all", pretrain_steps=0), TINY, [data / "train"], [data / "val"], tmp_path, budget_steps=3
    )
    seen = []
    tr.run(lambda t, phase, stats: seen.append(stats["objective"]))
    assert seen == ["distance", "time", "fuel"] and tr.model.cfg.objective_conditioned
    assert {"val_distance_m", "val_time_s", "val_fuel_l"} <= set(tr.state.last_val)


def test_train_cli_and_report(data, tmp_path):
    conf = tmp_path / "c.yaml"
    conf.write_text(
        "train:\n  pretrain_steps: 1\n  instances_per_batch: 2\n  group: 2\nmodel:\n  d_model: 16\n"
        "  n_heads: 2\n  n_layers: 1\n  ffn_dim: 32\n  vehicle_layers: 1\n"
    )
    out = tmp_path / "run"
    args = [
        "train",
        "--objective",
        "time",
        "--data",
        str(data / "train"),
        "--val",
        str(data / "val"),
        "--steps",
        "2",
        "--out",
        str(out),
        "--config",
        str(conf),
    ]
    r = CliRunner().invoke(app, args)
    assert r.exit_code == 0, r.stderr
    assert {p.name for p in out.iterdir()} >= {"checkpoint.pt", "model.pt", "train_log.csv", "config.json"}
    snap = tree(out)
    r = CliRunner().invoke(app, args)
    assert_refused(r, out, str(out), "already holds a training run", "--resume", before=snap)  # never overwrites a run
    r = CliRunner().invoke(
        app,
        [
            "train",
            "--objective",
            "time",
            "--data",
            str(data / "train"),
            "--resume",
            str(out / "checkpoint.pt"),
            "--steps",
            "3",
            "--out",
            str(out),
        ],
    )
    assert r.exit_code == 0, r.stderr
    assert load_model(out / "model.pt")[1]["ppo_steps"] == 3
    r = CliRunner().invoke(app, ["train-report", str(out)])
    assert r.exit_code == 0 and (out / "training.png").stat().st_size > 10_000


@pytest.mark.parametrize(
    "args, needles",
    [
        (["--objective", "speed", "--steps", "1"], ["--objective", "'speed' is not one of", "'fuel', 'all'"]),
        (["--objective", "time"], ["no training budget", "--steps", "--hours"]),
        (["--objective", "time", "--steps", "1", "--hours", "1"], ["both --hours and --steps given", "one budget"]),
    ],
)
def test_train_cli_bad_input(data, tmp_path, args, needles):
    r = CliRunner().invoke(app, ["train", "--data", str(data / "train"), "--out", str(tmp_path / "x"), *args])
    assert_refused(r, tmp_path / "x", *needles)
    r = CliRunner().invoke(
        app, ["train", "--objective", "time", "--steps", "1", "--data", str(tmp_path), "--out", str(tmp_path / "y")]
    )
    assert_refused(r, tmp_path / "y", str(tmp_path), "not a scenario set", "dataset.npz")


def test_fine_tune_from_a_model(data, tmp_path):
    """--init: PPO starts from the given model's weights (no pre-training), its history is in
    the card, the step-0 validation is the given model's, and a fine-tune resumes like any run."""
    base = Trainer(cfg(objective="all"), TINY, [data / "train"], [data / "val"], tmp_path / "base", budget_steps=3)
    base.run()
    conf = tmp_path / "ft.yaml"
    conf.write_text("train:\n  instances_per_batch: 2\n  group: 2\n  checkpoint_every_s: 1.0e9\n")
    out = tmp_path / "ft"
    args = [
        "train",
        "--objective",
        "distance",
        "--data",
        str(data / "train"),
        "--val",
        str(data / "val"),
        "--steps",
        "2",
        "--init",
        str(tmp_path / "base" / "model.pt"),
        "--out",
        str(out),
        "--config",
        str(conf),
    ]
    r = CliRunner().invoke(app, args)
    assert r.exit_code == 0, r.stderr
    model, card = load_model(out / "model.pt")
    assert card["objective"] == "distance" and card["ppo_steps"] == 2 and card["pretrain_steps"] == 0
    assert card["init_from"]["objective"] == "all" and card["init_from"]["ppo_steps"] == 3
    assert model.cfg == base.model_cfg  # the architecture comes from the model, not the config
    rows = list(csv.DictReader(open(out / "train_log.csv")))
    assert rows[0]["phase"] == "init"
    base_val = base.state.last_val["val_distance_m"]
    assert float(rows[0]["val_distance_m"]) == pytest.approx(base_val, rel=1e-5)
    r = CliRunner().invoke(
        app,
        [
            "train",
            "--objective",
            "distance",
            "--data",
            str(data / "train"),
            "--resume",
            str(out / "checkpoint.pt"),
            "--steps",
            "3",
            "--out",
            str(out),
        ],
    )
    assert r.exit_code == 0, r.stderr
    assert load_model(out / "model.pt")[1]["init_from"]["objective"] == "all"
    r = CliRunner().invoke(app, [*args[:-4], "--resume", str(out / "checkpoint.pt"), "--out", str(tmp_path / "z")])
    assert_refused(r, tmp_path / "z", "both --resume and --init given")


def test_a_fine_tune_on_tanks_adds_the_tank_context_to_a_model_without_it(data, tmp_path):
    """``model: {resource_context: true}`` with --init: the network gets the two inputs (zero
    weights), so its step-0 validation is the given model's, and it trains from there."""
    from farmroute.nn.train import trainer_from

    base = Trainer(cfg(objective="distance"), TINY, [data / "train"], [data / "val"], tmp_path / "b", budget_steps=2)
    base.run()
    assert not base.model_cfg.resource_context
    config = {"model": {"resource_context": True}, "train": {"instances_per_batch": 2, "group": 2}}
    tr = trainer_from(
        "distance",
        [data / "train"],
        [data / "val"],
        tmp_path / "ft",
        config=config,
        steps=1,
        init=tmp_path / "b" / "model.pt",
    )
    assert tr.model.cfg.resource_context and tr.model.cfg.n_context == base.model.cfg.n_context + 2
    assert tr.validate()["val_distance_m"] == pytest.approx(base.state.last_val["val_distance_m"], rel=1e-6)
    tr.run()
    assert load_model(tmp_path / "ft" / "model.pt")[0].cfg.resource_context


def test_imitation_lowers_the_loss_and_writes_its_card(data, tmp_path):
    """A few imitation steps on greedy-heuristic plans of a tiny set: the teacher-forced loss goes
    down, the best model on validation is written, its card holds its own figures at the top
    level and the parent's under init_from."""
    from farmroute.nn import imitation
    from farmroute.nn.checkpoint import save_checkpoint
    from farmroute.nn.data import TrainData
    from farmroute.nn.model import JPDSNet
    from farmroute.plan.plan import Plan

    torch.manual_seed(0)
    init = tmp_path / "parent.pt"
    save_checkpoint(
        init,
        JPDSNet(TINY).eval(),
        {
            "name": "jpds",
            "objective": "all",
            "ppo_steps": 7,
            "model_config": TINY.to_dict(),
            "validation": {"val_objective": 1.0},
        },
    )
    train = TrainData([data / "train"])
    names = [str(data / "train")]
    plans = tmp_path / "plans.jsonl"

    def teacher(g, o):
        return Plan.from_lists(greedy_routes(g, o))

    assert imitation.make_plans(train, names, "distance", teacher, plans, limit=4) == 4
    assert imitation.make_plans(train, names, "distance", teacher, plans) == 2  # resumes: the rest only
    items = imitation.read_plans([plans], train, names, "distance")
    assert len(items) == 6
    model, card = load_model(init)
    val = TrainData([data / "val"])
    cfg = imitation.ImitationConfig(objective="distance", steps=20, lr=3e-3, batch=3, every_s=1e9, teacher="greedy")
    res = imitation.imitate(
        model,
        card,
        init,
        train,
        items,
        [val.graph(i) for i in range(len(val))],
        cfg,
        tmp_path / "out",
        names,
        [str(data / "val")],
    )
    losses = res["losses"]
    assert res["steps"] == len(losses) == 20 and res["examples"] == 60
    assert sum(losses[-5:]) / 5 < 0.8 * sum(losses[:5]) / 5, losses
    rows = list(csv.DictReader(open(tmp_path / "out" / "imitate_log.csv")))
    assert len(rows) == 2 and float(rows[0]["val_greedy"]) == pytest.approx(res["val_start"], rel=1e-5)
    if res["val_best"] < res["val_start"]:
        _, c = load_model(tmp_path / "out" / "model.pt")
        assert c["name"] == "jpds-distance" and c["objective"] == "distance"
        assert c["validation"]["val_objective"] == pytest.approx(res["val_best"])
        assert c["imitation"]["plans"] == 6 and c["imitation"]["teacher"] == "greedy"
        assert "ppo_steps" not in c  # the parent's figures only under init_from
        assert c["init_from"]["name"] == "jpds" and c["init_from"]["ppo_steps"] == 7
        assert c["init_from"]["validation"] == {"val_objective": 1.0} and c["init_from"]["path"] == "parent.pt"
    else:
        assert not (tmp_path / "out" / "model.pt").exists()  # nothing better than the start
    c = imitation.imitation_card(card, init, cfg, 0.9, 1.0, 20, 60, 3.0, 6, names, [str(data / "val")])
    assert c["validation"]["val_objective"] == 0.9 and c["imitation"]["validation_greedy_start"] == 1.0
    assert c["imitation"]["steps"] == 20 and "ppo_steps" not in c and c["init_from"]["ppo_steps"] == 7
    assert c["init_from"]["validation"] == {"val_objective": 1.0} and c["model_config"] == TINY.to_dict()


def test_imitation_on_several_objectives_with_headland_rounds(tmp_path):
    """The objective-conditioned network imitates plans for time and fuel on farms with headland
    rounds: teacher plans that wait across routes are projected onto decodable ones, the batches
    take the objectives in turn, validation is the mean of the objectives' ratios to the start
    and the card says so."""
    from farmroute.nn import imitation
    from farmroute.nn.checkpoint import save_checkpoint
    from farmroute.nn.data import TrainData
    from farmroute.nn.env import decoding_order, plan_actions
    from farmroute.nn.instance import from_graphs
    from farmroute.nn.model import JPDSNet
    from farmroute.plan.plan import Plan
    from farmroute.plan.precedence import Precedence

    spec = ScenarioSpec(plots=(2, 3), vehicles=(2, 3), headland="last")
    generate_set(tmp_path / "train", 4, 21, spec, workers=1)
    generate_set(tmp_path / "val", 2, 22, spec, workers=1)
    train = TrainData([tmp_path / "train"])
    names = [str(tmp_path / "train")]
    assert all(train.graph(k).has_precedence for k in range(len(train)))

    def teacher(g, o):  # the greedy heuristic's routes, ordered for the precedence
        return Precedence.of(g).order(Plan.from_lists(greedy_routes(g, o)), o)

    plans = tmp_path / "plans.jsonl"
    for o in ("time", "fuel"):
        assert imitation.make_plans(train, names, o, teacher, plans) == 4
    items = {o: imitation.read_plans([plans], train, names, o) for o in ("time", "fuel")}
    for its in items.values():
        assert len(its) == 4
        for k, routes in its:
            pr = Precedence.of(train.graph(k))
            assert decoding_order(Plan.from_lists(routes), pr.member.tolist(), pr.waits_on.tolist()) is not None
            plan_actions(from_graphs([train.graph(k)]), [Plan.from_lists(routes)])
    conditioned = dataclasses.replace(TINY, objective_conditioned=True)
    torch.manual_seed(0)
    init = tmp_path / "parent.pt"
    save_checkpoint(init, JPDSNet(conditioned).eval(), {"name": "jpds", "objective": "all", "ppo_steps": 3})
    model, card = load_model(init)
    val = TrainData([tmp_path / "val"])
    cfg = imitation.ImitationConfig(objective="time,fuel", steps=12, lr=3e-3, batch=2, every_s=1e9, teacher="greedy")
    res = imitation.imitate(
        model, card, init, train, items, [val.graph(i) for i in range(len(val))], cfg, tmp_path / "out", names, ["v"]
    )
    assert res["steps"] == 12 and res["val_start"] == 1.0
    losses = res["losses"]
    assert sum(losses[-4:]) < sum(losses[:4]), losses
    c = imitation.imitation_card(
        card, init, cfg, 0.95, 1.0, 12, 24, 1.0, 8, names, ["v"], per_objective={"time": {"greedy": 1.0}}
    )
    assert c["name"] == "jpds" and c["objective"] == "time,fuel"
    assert "mean over the objectives" in c["validation"]["measure"] and c["validation"]["per_objective"]
    with pytest.raises(ValueError, match="objective-conditioned"):
        imitation.imitate(JPDSNet(TINY), card, init, train, items, [], cfg, tmp_path / "no", names, ["v"])


def test_imitation_with_tanks_trains_only_what_it_is_told_and_validates_every_objective(tmp_path):
    """Farms with tanks and shifts: a checkpoint given the tank/day context
    (``with_resource_context``) imitates distance plans with only the decoder's query and leg
    term trained (the rest stays bit for bit), and validation covers the objectives asked for,
    each plan evaluated with its stops placed."""
    from farmroute.nn import imitation
    from farmroute.nn.checkpoint import save_checkpoint, with_resource_context
    from farmroute.nn.data import TrainData
    from farmroute.nn.model import JPDSNet
    from farmroute.plan.plan import Plan

    spec = ScenarioSpec(plots=(1, 2), vehicles=(1, 2), capacity="apply")
    generate_set(tmp_path / "train", 3, 31, spec, workers=1)
    generate_set(tmp_path / "val", 2, 32, spec, workers=1)
    train = TrainData([tmp_path / "train"])
    names = [str(tmp_path / "train")]
    assert all(train.graph(k).has_resources for k in range(len(train)))
    plans = tmp_path / "plans.jsonl"
    imitation.make_plans(train, names, "distance", lambda g, o: Plan.from_lists(greedy_routes(g, o)), plans)
    items = {"distance": imitation.read_plans([plans], train, names, "distance")}
    torch.manual_seed(0)
    init = tmp_path / "parent.pt"
    save_checkpoint(
        init,
        JPDSNet(dataclasses.replace(TINY, objective_conditioned=True)).eval(),
        {"name": "jpds", "objective": "all"},
    )
    model, card = load_model(init)
    model = with_resource_context(model)
    before = {n: p.detach().clone() for n, p in model.named_parameters()}
    val = TrainData([tmp_path / "val"])
    cfg = imitation.ImitationConfig(
        objective="distance",
        steps=6,
        lr=3e-3,
        batch=2,
        every_s=1e9,
        teacher="greedy",
        trainable=("query.", "local."),
        validate_on="distance,fuel",
        model_name="jpds-tanks",
    )
    res = imitation.imitate(
        model, card, init, train, items, [val.graph(i) for i in range(len(val))], cfg, tmp_path / "out", names, ["v"]
    )
    assert res["steps"] == 6 and res["val_start"] == 1.0  # several objectives validated: ratios to the start
    one = dataclasses.replace(cfg, validate_on="fuel", steps=1)
    res = imitation.imitate(model, card, init, train, items, [val.graph(0)], one, tmp_path / "o1", names, ["v"])
    assert res["val_start"] > 1.0  # one objective: its mean value (litres)
    per_farm = dataclasses.replace(one, per_farm=True)
    res = imitation.imitate(model, card, init, train, items, [val.graph(0)], per_farm, tmp_path / "o2", names, ["v"])
    assert res["val_start"] == 1.0  # per farm: each farm's value over its value at the start
    for n, p in model.named_parameters():
        if not n.startswith(("query.", "local.")):
            assert torch.equal(p.detach(), before[n]), n  # frozen
    assert any(not torch.equal(p.detach(), before[n]) for n, p in model.named_parameters() if n.startswith("query."))
    rows = list(csv.DictReader(open(tmp_path / "out" / "imitate_log.csv")))
    assert len(rows) == 2 and float(rows[1]["val_greedy"]) > 0
