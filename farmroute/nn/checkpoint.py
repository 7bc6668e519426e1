"""Checkpoints: tensors and plain types only, saved atomically, loaded with ``weights_only``.

Layout (a dict): ``format`` (FORMAT), ``config`` (ModelConfig as a dict), ``model`` (state dict),
``card`` (the model card: objective, sizes, training data, steps, wall time, validation figures —
plain types), and for training only ``training`` (optimiser, RNG, counters, curriculum).
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import torch

from farmroute.errors import summarise_error
from farmroute.nn.config import ModelConfig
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
    return doc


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
