"""Imitation fine-tuning of JPDS-NN on local-search plans (an experiment beside PPO).

    python benchmarks/imitate.py plans --data SET [--data SET …] --objective distance --seconds 1 --out PLANS.jsonl \
        [--workers 16] [--scheduler tcp://HOST:8786]
    python benchmarks/imitate.py train --plans PLANS.jsonl [--plans …] --data SET [--data SET …] --objective distance \
        --init models/jpds.pt --val SET [--val SET …] --minutes 30 --out DIR

``--objective`` may name several objectives (``time,fuel``) for the objective-conditioned
network: the batches take them in turn and validation is the mean of each objective's greedy
value over its value at the start.

The work is done by :mod:`farmroute.nn.imitation`; this is its command line. ``plans`` solves
training scenarios with ``ls`` (one thread, ``--seconds`` each) in a seeded random order and
appends one JSON line per scenario (resumable: scenarios already in the file are skipped).
``train`` starts from ``--init`` and maximises the teacher-forced log-likelihood of
those plans' action sequences (vehicles in index order, or the first order the headland
precedence allows; a plan no order allows is replaced by its projection
``farmroute.nn.env.decodable``: start node, lines with their
entrances, end node; the last line closes its route) under random exact symmetries of the
instance (heading rotation/reflection, entrance relabelling), validates greedy decoding every
few minutes and writes ``DIR/model.pt`` (atomic) with the card of ``--init`` plus an
``imitation`` section. Follow it with ``farmroute train --init DIR/model.pt`` for PPO.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch

from farmroute.nn import imitation
from farmroute.nn.checkpoint import load_model
from farmroute.nn.data import TrainData


def make_plans(args) -> None:
    if "," in args.objective:
        raise SystemExit("plans: one objective per run (-o time), the same file may collect several")
    from farmroute.solvers import solve
    from farmroute.solvers.stop import MaxRuntime

    def teacher(graph, objective):
        return solve(graph, objective, MaxRuntime(args.seconds), seed=0, solver="ls").plan

    torch.set_num_threads(1)
    imitation.make_plans(
        TrainData(args.data),
        [str(p) for p in args.data],
        args.objective,
        teacher,
        Path(args.out),
        seed=args.seed,
        limit=args.limit,
        report=lambda made, rate: print(f"{made} plans, {rate:.2f}/s", flush=True),
        workers=args.workers,
        scheduler=args.scheduler,
    )


def train(args) -> None:
    torch.set_num_threads(1)
    data = TrainData(args.data)
    names = [str(p) for p in args.data]
    objectives = [o.strip() for o in args.objective.split(",") if o.strip()]
    items = {o: imitation.read_plans(args.plans, data, names, o) for o in objectives}
    if not any(items.values()):
        raise SystemExit("no plans for these sets and objectives")
    print("plans: " + ", ".join(f"{o} {len(v)}" for o, v in items.items()), flush=True)
    model, card = load_model(args.init)
    if args.resource_context:  # tanks and shifts: the two new context inputs, zero-weighted at first
        from farmroute.nn.checkpoint import with_resource_context

        model = with_resource_context(model)
        card = {**card, "model_config": model.cfg.to_dict()}
    val = TrainData(args.val)
    cfg = imitation.ImitationConfig(
        objective=args.objective,
        minutes=args.minutes,
        lr=args.lr,
        batch=args.batch,
        every_s=args.every_s,
        teacher=f"ls {args.teacher_seconds:g} s",
        seed=args.seed,
        model_name=args.name,
        trainable=tuple(x for x in args.trainable.split(",") if x),
        validate_on=args.validate_on,
        per_farm=args.per_farm,
    )
    imitation.imitate(
        model,
        card,
        args.init,
        data,
        items,
        [val.graph(i) for i in range(len(val))],
        cfg,
        Path(args.out),
        [str(d) for d in args.data],
        [str(d) for d in args.val],
        report=lambda msg: print(msg, flush=True),
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("plans")
    p.add_argument("--data", action="append", required=True, type=Path)
    p.add_argument("-o", "--objective", required=True)
    p.add_argument("--seconds", type=float, default=1.0)
    p.add_argument("--limit", type=int, default=0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=1, help="processes (or, with --scheduler local, cluster workers)")
    p.add_argument("--scheduler", default=None, help="a Dask scheduler (tcp://HOST:8786) or local (a LocalCluster)")
    p.add_argument("--out", required=True)
    t = sub.add_parser("train")
    t.add_argument("--plans", action="append", required=True)
    t.add_argument("--data", action="append", required=True, type=Path)
    t.add_argument("--val", action="append", required=True, type=Path)
    t.add_argument("-o", "--objective", required=True)
    t.add_argument("--init", required=True)
    t.add_argument("--minutes", type=float, default=30)
    t.add_argument("--lr", type=float, default=3e-4)
    t.add_argument("--batch", type=int, default=16)
    t.add_argument("--every-s", type=float, default=240)
    t.add_argument("--teacher-seconds", type=float, default=1.0)
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--resource-context", action="store_true", help="add the tank-left and day-left context inputs")
    t.add_argument("--name", default="", help="the checkpoint's name (default: from the objectives)")
    t.add_argument("--validate-on", default="", help="objectives validated (default: the trained ones)")
    t.add_argument("--per-farm", action="store_true", help="validate by the mean of per-farm ratios to the start")
    t.add_argument("--trainable", default="", help="parameter-name prefixes to train, comma-separated (default: all)")
    t.add_argument("--out", required=True)
    args = ap.parse_args()
    make_plans(args) if args.cmd == "plans" else train(args)


if __name__ == "__main__":
    main()
