"""Imitation fine-tuning of JPDS-NN on local-search plans (an experiment beside PPO).

    python benchmarks/imitate.py plans --data SET [--data SET …] -o distance --seconds 1 --out PLANS.jsonl
    python benchmarks/imitate.py train --plans PLANS.jsonl [--plans …] --data SET [--data SET …] -o distance \
        --init models/jpds.pt --val SET [--val SET …] --minutes 30 --out DIR

``plans`` solves training scenarios with ``ls`` (one thread, ``--seconds`` each) in a seeded
random order and appends one JSON line per scenario (resumable: scenarios already in the file are
skipped). ``train`` starts from ``--init`` and maximises the teacher-forced log-likelihood of
those plans' action sequences (vehicles in index order: start node, lines with their
entrances, end node; the last line closes its route) under random exact symmetries of the
instance (heading rotation/reflection, entrance relabelling), validates greedy decoding every
few minutes and writes ``DIR/model.pt`` (atomic) with the card of ``--init`` plus an
``imitation`` section. Follow it with ``farmroute train --init DIR/model.pt`` for PPO.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np
import torch

from farmroute import __version__
from farmroute.nn.checkpoint import load_model, save_checkpoint
from farmroute.nn.decode import TeacherForced
from farmroute.nn.env import plan_actions, replay
from farmroute.nn.fast import greedy_plan
from farmroute.nn.instance import from_graphs, relabel_entrances, rotate_headings
from farmroute.nn.train import TrainData, lineage
from farmroute.plan.evaluate import evaluate
from farmroute.plan.plan import Plan


def make_plans(args) -> None:
    from farmroute.solvers import solve
    from farmroute.solvers.stop import MaxRuntime

    torch.set_num_threads(1)
    data = TrainData(args.data)
    names = [str(p) for p in args.data]
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    done = set()
    if out.exists():
        for line in out.read_text().splitlines():
            d = json.loads(line)
            done.add((d["set"], d["index"]))
    order = np.random.default_rng(args.seed).permutation(len(data))
    t0 = time.perf_counter()
    made = 0
    with out.open("a") as f:
        for k in order:
            s, i = data.items[int(k)]
            if (names[s], i) in done:
                continue
            g = data.graph(int(k))
            plan = solve(g, args.objective, MaxRuntime(args.seconds), seed=0, solver="ls")
            v = evaluate(g, plan).objective(args.objective)
            f.write(json.dumps({"set": names[s], "index": i, "objective": args.objective, "value": v,
                                "routes": [[list(t) for t in r] for r in plan.routes]}) + "\n")
            f.flush()
            made += 1
            if args.limit and made >= args.limit:
                break
            if made % 50 == 0:
                print(f"{made} plans, {made / (time.perf_counter() - t0):.2f}/s", flush=True)


def train(args) -> None:
    torch.set_num_threads(1)
    data = TrainData(args.data)
    index = {(str(args.data[s]), i): k for k, (s, i) in enumerate(data.items)}
    items, taken = [], set()
    for path in args.plans:
        for line in Path(path).read_text().splitlines():
            d = json.loads(line)
            key = (d["set"], d["index"])
            if d["objective"] == args.objective and key in index and key not in taken:
                taken.add(key)
                items.append((index[key], d["routes"]))
    if not items:
        raise SystemExit("no plans for these sets and objective")
    n_lines = np.array([data.graph(k).n_lines for k, _ in items])
    model, card = load_model(args.init)
    model.train()
    opt = torch.optim.Adam(model.parameters(), lr=args.lr)
    rng = np.random.default_rng(args.seed)
    gen = torch.Generator().manual_seed(args.seed)
    val = TrainData(args.val)
    val_graphs = [val.graph(i) for i in range(len(val))]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    log = (out / "imitate_log.csv").open("a")
    if log.tell() == 0:
        log.write("step,wall_s,examples,loss,val_greedy\n")

    def validate() -> float:
        model.eval()
        vals = []
        with torch.inference_mode():
            for g in val_graphs:
                inst = from_graphs([g])
                vals.append(evaluate(g, greedy_plan(model, inst, model.encode(inst, args.objective))).objective(args.objective))
        model.train()
        return float(np.mean(vals))

    v0 = validate()
    print(f"{len(items)} plans; validation greedy {v0:.2f} at the start", flush=True)
    log.write(f"0,0,0,,{v0:.6g}\n")
    log.flush()
    t_start = time.perf_counter()
    last, step, seen, losses = t_start, 0, 0, []
    best = v0
    while time.perf_counter() - t_start < args.minutes * 60:
        anchor = n_lines[rng.integers(len(items))]
        near = np.flatnonzero(np.abs(n_lines - anchor) <= 4)
        pick = rng.choice(near, size=args.batch, replace=len(near) < args.batch)
        graphs = [data.graph(items[p][0]) for p in pick]
        inst = from_graphs(graphs)
        angle = float(rng.uniform(0, 2 * math.pi))
        inst = rotate_headings(inst, angle, reflect=bool(rng.integers(2)))
        inst = relabel_entrances(inst, torch.rand(inst.line_mask.shape, generator=gen) < 0.5)
        node, ent = plan_actions(inst, [Plan.from_lists(items[p][1]) for p in pick])
        rec = replay(inst, node, ent)
        cache = model.encode(inst, args.objective)
        logp, _, _ = TeacherForced(1.0).score(model, inst, cache, rec)
        loss = -logp.sum() / rec.alive.sum()
        opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        opt.step()
        step += 1
        seen += len(pick)
        losses.append(loss.item())
        now = time.perf_counter()
        if now - last >= args.every_s or now - t_start >= args.minutes * 60:
            v = validate()
            wall = now - t_start
            print(f"step {step} ({seen} examples, {wall / 60:.1f} min): loss {np.mean(losses):.4f}, "
                  f"validation greedy {v:.2f}", flush=True)
            log.write(f"{step},{wall:.1f},{seen},{np.mean(losses):.6g},{v:.6g}\n")
            log.flush()
            losses = []
            if v < best:
                best = v
                model.eval()
                # this model's own figures at the top level; the parent's (its training,
                # validation, benchmark) only under init_from
                parent = {k: v for k, v in card.items() if k not in ("name", "objective", "model_config", "init_from")}
                c = {"name": f"jpds-{args.objective}", "objective": args.objective,
                     "model_config": card.get("model_config"), "farmroute": __version__,
                     "method": f"imitation of ls plans, fine-tuned from {Path(args.init).name} (no pre-training, no PPO)",
                     "training_data": {"train": [str(d) for d in args.data], "train_scenarios_with_plans": len(items)},
                     "validation": {"val_objective": v, "decoding": "greedy", "at_imitation_step": step,
                                    "sets": [str(d) for d in args.val]},
                     "init_from": {**lineage(args.init, card), **parent},
                     "imitation": {"plans": len(items), "teacher": f"ls {args.teacher_seconds:g} s",
                                   "steps": step, "examples_seen": seen, "wall_s": round(wall, 1), "lr": args.lr,
                                   "batch": args.batch, "validation_greedy": v, "validation_greedy_start": v0}}
                save_checkpoint(out / "model.pt", model, c)
                model.train()
            last = time.perf_counter()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("plans")
    p.add_argument("--data", action="append", required=True, type=Path)
    p.add_argument("-o", "--objective", required=True)
    p.add_argument("--seconds", type=float, default=1.0)
    p.add_argument("--limit", type=int, default=0)
    p.add_argument("--seed", type=int, default=0)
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
    t.add_argument("--out", required=True)
    args = ap.parse_args()
    make_plans(args) if args.cmd == "plans" else train(args)


if __name__ == "__main__":
    main()
