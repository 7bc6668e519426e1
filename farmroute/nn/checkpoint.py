"""Checkpoints: tensors and plain types only, saved atomically, loaded with ``weights_only``.

Layout (a dict): ``format`` (FORMAT), ``config`` (ModelConfig as a dict), ``model`` (state dict),
``card`` (the model card: objective, sizes, training data, steps, wall time, validation figures —
plain types), and for training only ``training`` (optimiser, RNG, counters, curriculum).
docs/JPDS-NN.md, Training (checkpoint format, checkpoints and logs). Also the model card and a
fine-tuned model's lineage, and the training state a resumed run continues from.
"""

from __future__ import annotations

import json
import os
import platform
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from farmroute.errors import summarise_error
from farmroute.nn.config import ALL, ModelConfig
from farmroute.nn.encoder import NODE_TYPES
from farmroute.nn.model import JPDSNet

FORMAT = "farmroute.jpds/1"


class CheckpointError(ValueError):
    """A checkpoint that is missing, unreadable, of another format, or does not fit the network."""


def save_checkpoint(path: str | Path, model: JPDSNet, card: dict, training: dict | None = None) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    doc = {"format": FORMAT, "config": model.cfg.to_dict(), "model": model.state_dict(), "card": card}
    if training is not None:
        doc["training"] = training
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        torch.save(doc, tmp)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def read_checkpoint(path: str | Path) -> dict:
    """The raw checkpoint dict (format checked), CPU tensors, no code executed."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such checkpoint")
    import zipfile

    if not zipfile.is_zipfile(path):  # torch.save writes a zip archive; anything else is damaged
        raise CheckpointError(
            f"{path}: not a readable checkpoint (not a PyTorch zip archive: the file is damaged, "
            "cut short or not a checkpoint)"
        )
    try:
        doc = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many kinds on damaged files
        raise CheckpointError(f"{path}: not a readable checkpoint ({summarise_error(exc)})") from None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        got = doc.get("format") if isinstance(doc, dict) else type(doc).__name__
        raise CheckpointError(f"{path}: checkpoint format {got!r}, this farmroute reads {FORMAT!r}")
    for key in ("config", "model", "card"):
        if key not in doc:
            raise CheckpointError(f"{path}: checkpoint has no {key!r}")
    _add_round_type(doc["model"])
    return doc


def _fit_moments(opt: torch.optim.Optimizer) -> None:
    """Optimiser moments saved before a parameter gained rows (the round's node type, see
    :func:`_add_round_type`): the new rows start at zero, as a fresh parameter's would."""
    for p, st in opt.state.items():
        for key, v in list(st.items()):
            if isinstance(v, torch.Tensor) and v.dim() == p.dim() >= 1 and v.shape[1:] == p.shape[1:]:
                if v.shape[0] < p.shape[0]:
                    st[key] = torch.cat([v, v.new_zeros((p.shape[0] - v.shape[0], *v.shape[1:]))], 0)


def _add_round_type(state: dict) -> None:
    """Checkpoints made before the task kind was a node feature have 3 node types (start, end,
    line): the headland round's type is added as a copy of the line's, so such a network reads a
    round as a line (what it did before) and plans without rounds exactly as it did."""
    key = "node_type.weight"
    w = state.get(key)
    if isinstance(w, torch.Tensor) and w.dim() == 2 and w.shape[0] == NODE_TYPES - 1:
        state[key] = torch.cat([w, w[2:3]], 0)


def load_model(path: str | Path) -> tuple[JPDSNet, dict]:
    """The network in eval mode and its model card."""
    doc = read_checkpoint(path)
    try:
        cfg = ModelConfig.from_dict(doc["config"])
        model = JPDSNet(cfg)
        model.load_state_dict(doc["model"], strict=True)
    except (ValueError, TypeError, RuntimeError, KeyError) as exc:
        raise CheckpointError(f"{path}: checkpoint does not fit this network ({summarise_error(exc)})") from None
    model.eval()
    return model, doc["card"]


def with_resource_context(model: JPDSNet) -> JPDSNet:
    """``model`` with the tank-left and day-left context features (``resource_context``): the
    same weights, the decoder's and the critic's query layers given zero weights for the two new
    inputs, so that it decides exactly as before until it is trained on tanks and shifts."""
    from dataclasses import replace

    if model.cfg.resource_context:
        return model
    out = JPDSNet(replace(model.cfg, resource_context=True))
    state = model.state_dict()
    for key in ("query.0.weight", "critic_query.0.weight"):
        w = state[key]
        state[key] = torch.cat([w, w.new_zeros((w.shape[0], out.cfg.n_context - model.cfg.n_context))], 1)
    out.load_state_dict(state, strict=True)
    out.train(model.training)
    return out


# ---- training checkpoints ----


def training_state(
    opt: torch.optim.Optimizer,
    pre_opt: torch.optim.Optimizer,
    proj: nn.Module,
    gen: torch.Generator,
    rng: np.random.Generator,
    counters: dict,
    budget_steps: int | None,
    budget_s: float | None,
) -> dict:
    """The ``training`` entry of a checkpoint: optimisers, pre-training head, RNG states (torch's
    global one, the sampling generator, numpy's), counters and budget."""
    return {
        "optimizer": opt.state_dict(),
        "pre_optimizer": pre_opt.state_dict(),
        "proj": proj.state_dict(),
        "torch_rng": torch.get_rng_state(),
        "generator": gen.get_state(),
        "numpy_rng": json.dumps(rng.bit_generator.state),
        "state": counters,
        "budget_steps": budget_steps,
        "budget_s": budget_s,
    }


def resume_training(
    path: str | Path,
    model: JPDSNet,
    opt: torch.optim.Optimizer,
    pre_opt: torch.optim.Optimizer,
    proj: nn.Module,
    gen: torch.Generator,
    rng: np.random.Generator,
) -> tuple[dict, dict]:
    """Load a training checkpoint into the network, optimisers, head and RNGs (in place); its
    counters (the trainer's ``State`` as a dict) and card."""
    doc = read_checkpoint(path)
    if "training" not in doc:
        raise ValueError(f"{path}: a shipped model without training state; resume from a training checkpoint")
    model.load_state_dict(doc["model"], strict=True)
    t = doc["training"]
    opt.load_state_dict(t["optimizer"])
    pre_opt.load_state_dict(t["pre_optimizer"])
    for o in (opt, pre_opt):
        _fit_moments(o)
    proj.load_state_dict(t["proj"])
    torch.set_rng_state(t["torch_rng"])
    gen.set_state(t["generator"])
    rng.bit_generator.state = json.loads(t["numpy_rng"])
    return t["state"], doc.get("card", {})


def model_card(
    training_config: dict, model_cfg: ModelConfig, training_data: dict, state: Any, init_from: dict | None
) -> dict:
    """The model card (plain types): objective, sizes, training data, steps, wall time, machine,
    validation figures, the model it was fine-tuned from. ``training_config``: the
    ``TrainConfig`` as a dict; ``state``: the trainer's counters (``State``)."""
    import farmroute

    objective = training_config["objective"]
    tanks = "-tanks" if model_cfg.resource_context else ""  # the name jpds looks for with tanks and shifts
    return {
        "name": f"jpds{tanks}" if objective == ALL else f"jpds{tanks}-{objective}",
        "objective": objective,
        "model_config": model_cfg.to_dict(),
        "training_config": training_config,
        "training_data": training_data,
        "pretrain_steps": state.pretrain_step,
        "ppo_steps": state.step,
        "instances_seen": state.instances,
        "rollouts_seen": state.instances * training_config["group"],
        "wall_s": round(state.wall_s, 1),
        "machine": {
            "platform": platform.platform(),
            "processor": platform.processor() or platform.machine(),
            "torch": str(torch.__version__),
            "threads": training_config["threads"],
        },
        "farmroute": farmroute.__version__,
        "validation": state.last_val,
        "init_from": init_from,
    }


def lineage(path: str | Path, card: dict) -> dict:
    """What a fine-tuned model's card says of the model it started from (``init_from``)."""
    return {
        "path": Path(path).name,
        "name": card.get("name"),
        "objective": card.get("objective"),
        "ppo_steps": card.get("ppo_steps"),
        "instances_seen": card.get("instances_seen"),
        "wall_s": card.get("wall_s"),
        "init_from": card.get("init_from"),
    }
