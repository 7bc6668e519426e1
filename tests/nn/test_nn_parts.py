"""The network's parts (encoder, decoder, critic) inside JPDSNet: the shipped checkpoints load
strictly with the flat state-dict keys, the parts share the network's parameters, and the module
boundaries of farmroute/nn hold (no solver import, fast.py uses public APIs only)."""

from __future__ import annotations

import ast
import copy
from pathlib import Path

import pytest
import torch

from farmroute.nn.checkpoint import load_model, read_checkpoint
from farmroute.nn.config import ModelConfig
from farmroute.nn.critic import Critic
from farmroute.nn.decoder import Decoder
from farmroute.nn.encoder import Encoder
from farmroute.nn.instance import from_graphs
from farmroute.nn.model import JPDSNet
from tests.nn.test_nn import SMALL
from tests.plan.test_plan import random_graph

ROOT = Path(__file__).resolve().parents[2]
SHIPPED = sorted((ROOT / "models").glob("*.pt"))
NN = ROOT / "farmroute" / "nn"


def test_there_are_shipped_checkpoints():
    assert {p.name for p in SHIPPED} >= {"jpds.pt", "jpds-distance.pt"}


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.name)
def test_every_shipped_checkpoint_loads_strictly(path):
    doc = read_checkpoint(path)
    fresh = JPDSNet(ModelConfig.from_dict(doc["config"]))
    assert set(fresh.state_dict()) == set(doc["model"])
    fresh.load_state_dict(doc["model"], strict=True)
    model, _ = load_model(path)  # the loader the jpds solvers use
    for k, v in doc["model"].items():
        assert torch.equal(model.state_dict()[k], v), k
        assert torch.equal(fresh.state_dict()[k], v), k
    # each key belongs to exactly one part, under the same name
    parts = [set(p.state_dict()) for p in (model.encoder, model.decoder, model.critic)]
    assert sum(len(p) for p in parts) == len(doc["model"]) and set().union(*parts) == set(doc["model"])


def test_the_parts_share_the_networks_parameters():
    net = JPDSNet(SMALL)
    own = {id(p) for p in net.parameters()}
    parts = [{id(p) for p in part.parameters()} for part in (net.encoder, net.decoder, net.critic)]
    assert set().union(*parts) == own and sum(map(len, parts)) == len(own)
    assert isinstance(net.encoder, Encoder) and isinstance(net.decoder, Decoder) and isinstance(net.critic, Critic)
    assert net.layers is net.encoder.layers and net.seq_start is net.decoder.seq_start
    assert net.critic_head is net.critic.critic_head
    net.eval()
    assert not any(p.training for p in (net.encoder, net.decoder, net.critic))
    twin = copy.deepcopy(net)
    assert twin.seq_start is twin.decoder.seq_start and twin.layers is twin.encoder.layers
    doc = {k: v + 1 for k, v in net.state_dict().items()}
    net.load_state_dict(doc, assign=True)
    assert net.seq_start is net.decoder.seq_start and torch.equal(net.decoder.seq_start, doc["seq_start"])


def test_the_composed_network_is_its_parts():
    torch.manual_seed(1)
    net = JPDSNet(SMALL).eval()
    inst = from_graphs([random_graph(9, 3, seed=4)])
    with torch.no_grad():
        cache = net.encode(inst, "time")
        direct = net.decoder.precompute(net.encoder(inst, "time"))
        for k, v in cache.__dict__.items():
            assert torch.equal(v, getattr(direct, k)), k
        t = 2
        hidden = torch.randn(1, t, SMALL.d_model)
        veh = torch.tensor([[-1, 0]])
        ctx = torch.rand(1, t, 6)
        ok = torch.ones(1, t, cache.node.shape[1], dtype=torch.bool)
        assert torch.equal(net.value(cache, hidden, veh, ctx, ok), net.critic(cache, hidden, veh, ctx, ok))
        assert torch.equal(net.vehicle_of(cache, veh), cache.vehicle_of(veh))


def _imports(path: Path) -> set[str]:
    mods = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module:
            mods.add(node.module)
        elif isinstance(node, ast.Import):
            mods.update(a.name for a in node.names)
    return mods


def test_nn_imports_no_solver():
    for path in NN.glob("*.py"):
        assert not any(m.startswith("farmroute.solvers") for m in _imports(path)), path.name


def test_fast_uses_only_public_apis_of_the_network():
    tree = ast.parse((NN / "fast.py").read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute):
            assert not (node.attr.startswith("_") and not node.attr.startswith("__")), node.attr
        if isinstance(node, ast.Subscript) and isinstance(node.value, ast.Attribute):
            inner = node.value.value
            assert not (isinstance(inner, ast.Name) and inner.id == "model"), ast.unparse(node)
