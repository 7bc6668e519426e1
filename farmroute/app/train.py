"""``farmroute train``: the training run's settings checked, its Trainer made (a new run, one
resumed, or one fine-tuned from a model); docs/JPDS-NN.md describes the training."""

from __future__ import annotations

from pathlib import Path

from farmroute.errors import InputError
from farmroute.plan.plan import OBJECTIVES


def check_train_options(
    objective: str,
    data: list[Path],
    val: list[Path],
    hours: float | None,
    steps: int | None,
    resume: Path | None,
    init: Path | None,
) -> None:
    """One budget (hours or steps, unless resuming), resume or init, scenario sets that exist."""
    if objective not in (*OBJECTIVES, "all"):
        raise InputError(
            f"unknown objective {objective!r}", param="objective", fix=f"choose one of {', '.join(OBJECTIVES)} or all"
        )
    if hours is not None and steps is not None:
        raise InputError(
            "both {opt:hours} and {opt:steps} given", item="{opt:hours}/{opt:steps}", fix="give one budget"
        )
    if hours is not None and not (hours > 0):
        raise InputError(
            f"{{opt:hours}} {hours:g} is not positive", param="hours", fix="give a positive number of hours"
        )
    if resume is not None and init is not None:
        raise InputError(
            "both {opt:resume} and {opt:init} given",
            item="{opt:resume}/{opt:init}",
            fix="{opt:resume} continues a run, {opt:init} starts a new one from a model: give one",
        )
    if init is not None and not init.is_file():
        raise InputError("no such model file", path=str(init), fix="give a model.pt or checkpoint.pt")
    if hours is None and steps is None and resume is None:
        raise InputError(
            "no training budget", item="{opt:hours}/{opt:steps}", fix="give {opt:hours} H or {opt:steps} N"
        )
    for p in [*data, *val]:
        if not (p / "dataset.npz").is_file() and not (p.is_file() and p.suffix == ".npz"):
            raise InputError(
                "not a scenario set (no dataset.npz)", path=str(p), fix="create one with 'farmroute generate --out DIR'"
            )


def read_config(config: Path | None) -> dict | None:
    import yaml

    if config is None:
        return None
    try:
        return yaml.safe_load(config.read_text(encoding="utf-8")) or {}
    except (OSError, yaml.YAMLError) as exc:
        raise InputError(
            f"cannot read the training config: {exc}", path=str(config), fix="give a YAML/JSON file"
        ) from None


def make_trainer(
    objective: str,
    data: list[Path],
    val: list[Path],
    out_dir: Path,
    seed: int,
    config: Path | None,
    steps: int | None,
    hours: float | None,
    resume: Path | None,
    init: Path | None,
):
    """The run's Trainer (the config file read, an existing run refused); the validation's
    baseline is the greedy heuristic."""
    from farmroute.nn.checkpoint import CheckpointError
    from farmroute.nn.train import trainer_from
    from farmroute.solvers.greedy import greedy_routes

    cfg_doc = read_config(config)
    if resume is None and (out_dir / "checkpoint.pt").exists():
        raise InputError(
            "already holds a training run",
            path=str(out_dir),
            fix=f"continue it with {{opt:resume}} {out_dir / 'checkpoint.pt'}, or choose another {{opt:out}}",
        )
    try:
        return trainer_from(
            objective,
            data,
            val,
            out_dir,
            seed=seed,
            config=cfg_doc,
            steps=steps,
            hours=hours,
            resume=resume,
            init=init,
            baseline=greedy_routes,
        )
    except CheckpointError as exc:
        raise InputError(
            str(exc), path=str(resume or init), fix="give a checkpoint.pt written by 'farmroute train'"
        ) from None
    except ValueError as exc:
        raise InputError(str(exc), item="{opt:config}/{opt:resume}", fix="check the file") from None
