"""``farmroute train`` and ``farmroute train-report``."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Annotated, Optional

import typer

from farmroute.cli.main import INTERRUPTED, Interrupted, app, err, log, out
from farmroute.cli.options import TrainObjective, handles_input_errors, out_option
from farmroute.errors import InputError


@app.command()
@handles_input_errors
def train(
    objective: Annotated[
        TrainObjective,
        typer.Option("--objective", help="distance, time, fuel, or all (one network conditioned on the objective)."),
    ],
    data: Annotated[list[Path], typer.Option("--data", help="A scenario set from 'farmroute generate' (repeatable).")],
    val: Annotated[Optional[list[Path]], typer.Option("--val", help="Validation scenario set(s) (repeatable).")] = None,
    hours: Annotated[Optional[float], typer.Option("--hours", help="Training budget in hours of wall time.")] = None,
    steps: Annotated[Optional[int], typer.Option("--steps", min=1, help="Training budget in PPO steps.")] = None,
    resume: Annotated[Optional[Path], typer.Option("--resume", help="Continue from a training checkpoint.pt.")] = None,
    init: Annotated[
        Optional[Path],
        typer.Option(
            "--init", help="Fine-tune: start PPO from this model's weights (e.g. models/jpds.pt for one objective)."
        ),
    ] = None,
    out_dir: Annotated[Path, out_option("Training folder (checkpoint.pt, model.pt, train_log.csv).")] = Path(
        "runs/train"
    ),
    seed: Annotated[int, typer.Option("--seed", min=0, help="Random seed.")] = 0,
    config: Annotated[
        Optional[Path], typer.Option("--config", help="YAML/JSON with 'train' and 'model' sections.")
    ] = None,
):
    """Train JPDS-NN: node-clustering pre-training, then PPO (resumable, checkpoints every few minutes).

    Ctrl-C stops it and keeps the last checkpoint (continue with --resume).

    \b
    Example:
      farmroute generate --plots 1-6 --vehicles 1-6 --count 2000 --seed 9001 --out runs/train-data/a
      farmroute generate --plots 1-6 --vehicles 1-6 --count 64 --seed 9101 --out runs/train-data/val
      farmroute train --objective distance --data runs/train-data/a --val runs/train-data/val --hours 2 --out runs/train-distance
      farmroute train --objective distance --data runs/train-data/a --val runs/train-data/val --resume runs/train-distance/checkpoint.pt --out runs/train-distance
      farmroute train --objective distance --data runs/train-data/a --val runs/train-data/val --init models/jpds.pt --hours 1 --out runs/ft-distance
    """
    from farmroute.app.train import check_train_options, make_trainer

    check_train_options(objective.value, data, val or [], hours, steps, resume, init)
    tr = make_trainer(objective.value, data, val or [], out_dir, seed, config, steps, hours, resume, init)
    try:
        state = tr.run(_progress_printer(tr))
    except KeyboardInterrupt:  # checkpoints are written atomically: the last complete one survives
        raise _interrupted(out_dir) from None
    out.print(
        f"trained {state.step} PPO steps ({state.instances} instances, {state.pretrain_step} pre-training steps) "
        f"in {state.wall_s / 60:.1f} min; validation {tr.state.last_val}"
    )
    log.info("wrote %s: checkpoint.pt, model.pt, train_log.csv, config.json", out_dir)


def _progress_printer(tr):
    """The training's progress line: every half second on a terminal, every minute in a log."""
    from farmroute.nn.train import eta_s

    t_start, s_start = time.perf_counter(), tr.state.step + tr.state.pretrain_step
    last = [0.0]

    def progress(trainer, phase, stats):
        now = time.perf_counter()
        if now - last[0] < (0.5 if err.is_terminal else 60):
            return
        last[0] = now
        done = trainer.state.step + trainer.state.pretrain_step - s_start
        rate = done / max(now - t_start, 1e-9)
        v = trainer.state.last_val.get("val_vs_greedy")
        msg = (
            f"{phase} step {trainer.state.step} (pre {trainer.state.pretrain_step}) | "
            f"{trainer.cfg.instances_per_batch * rate:.1f} inst/s | loss {stats.get('loss', float('nan')):.4g} | "
            f"validation / greedy heuristic {'-' if v is None else f'{v:.3f}'} | ETA {eta_s(trainer, rate) / 60:.0f} min"
        )
        if err.is_terminal:
            err.print(msg, end="\r")
        else:
            log.info(msg)

    return progress


def _interrupted(out_dir: Path) -> Interrupted:
    ckpt = out_dir / "checkpoint.pt"
    if ckpt.is_file():
        return Interrupted(f"interrupted; the last checkpoint is kept in {ckpt} (continue with --resume {ckpt})")
    kept = [n for n in ("config.json", "train_log.csv") if (out_dir / n).is_file()]
    return Interrupted(
        f"interrupted before the first checkpoint; {out_dir} holds only {' and '.join(kept)}" if kept else INTERRUPTED
    )


@app.command("train-report")
@handles_input_errors
def train_report(
    run_dir: Annotated[Path, typer.Argument(help="A folder written by 'farmroute train'.")],
):
    """Plot the training and validation curves of a training run (training.png in the folder).

    \b
    Example:
      farmroute train-report runs/train-distance
    """
    from farmroute.nn.report import plot_report

    log_path = run_dir / "train_log.csv"
    if not log_path.is_file():
        raise InputError(
            f"{run_dir}: no train_log.csv", path=str(run_dir), fix="give a folder written by 'farmroute train'"
        )
    plot_report(log_path, run_dir / "training.png")
    out.print(f"wrote {run_dir / 'training.png'}")
