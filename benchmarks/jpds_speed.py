"""JPDS-NN speed on one thread: greedy and multi-start decoding, and one training-shaped step.

Greedy is timed two ways, each including the encoder: the one-instance decoder that ``jpds``
uses (farmroute.nn.fast) and the batched environment (decode.Greedy, batch of one); multi-start
×8 runs batched (8 rows), its ratio is to the batched greedy.

    python benchmarks/jpds_speed.py [--model models/jpds.pt] [--repeats 7]

Reports the best of ``repeats`` runs after a warm-up (the machine's load average is printed too:
these are wall-clock figures on shared cores). Untrained weights unless --model is given; the
speed does not depend on the weights.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
import torch

from farmroute.nn.checkpoint import load_model
from farmroute.nn.config import ModelConfig
from farmroute.nn.decode import Greedy, MultiStart, SampleChoice, TeacherForced, rollout
from farmroute.nn.fast import greedy_plan
from farmroute.nn.instance import from_graphs
from farmroute.nn.model import JPDSNet
from farmroute.problem.plane import plane_graph
from farmroute.problem.task_graph import TaskGraph, Vehicle


def random_graph(n: int, m: int, seed: int) -> TaskGraph:
    rng = np.random.default_rng(seed)
    ends = rng.uniform(0, 1000, size=(n, 2, 2))
    depot = np.broadcast_to(rng.uniform(0, 1000, size=2), (m, 2))
    vehicles = tuple(Vehicle(f"V{k}", 2.0, 5.0, 0.009, 0.006, (0.0, 0.0), (0.0, 0.0)) for k in range(m))
    return plane_graph(ends, depot, depot, vehicles)


def best_of(fn, repeats: int) -> float:
    fn()
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", help="a checkpoint (default: untrained weights, default sizes)")
    ap.add_argument("--repeats", type=int, default=7)
    args = ap.parse_args()
    torch.set_num_threads(1)
    model = load_model(args.model)[0] if args.model else JPDSNet(ModelConfig()).eval()
    print(f"config {model.cfg.to_dict()}")
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores; torch {torch.__version__}, 1 thread")
    print(
        "| lines | vehicles | encoder ms | greedy ms (one-instance) | greedy ms (batched) | multi-start x8 ms "
        "| multi-start / batched greedy |"
    )
    print("|---|---|---|---|---|---|---|")
    for n, m in [(50, 4), (100, 4), (200, 6), (300, 6)]:
        inst = from_graphs([random_graph(n, m, n)])
        with torch.inference_mode():
            enc = best_of(lambda: model.encode(inst, "distance"), args.repeats)
            fast = best_of(lambda: greedy_plan(model, inst, model.encode(inst, "distance")), args.repeats)
            g = best_of(lambda: Greedy(need_logp=False).run(model, inst, "distance"), args.repeats)
            ms = best_of(lambda: MultiStart(8, need_logp=False).run(model, inst, "distance"), args.repeats)
        print(f"| {n} | {m} | {enc * 1e3:.1f} | {fast * 1e3:.1f} | {g * 1e3:.1f} | {ms * 1e3:.1f} | {ms / g:.2f} |")
    # one training-shaped step: 16 instances × 4 samples = 64 rollouts of 50 lines
    model.train()
    opt = torch.optim.Adam(model.parameters(), lr=1e-4)
    graphs = [random_graph(50, 4, s) for s in range(16)]
    inst = from_graphs(graphs)
    idx = torch.arange(16).repeat_interleave(4)
    rows = inst.index(idx)
    gen = torch.Generator().manual_seed(0)
    parts = {}

    def step():
        t0 = time.perf_counter()
        with torch.no_grad():
            cache = model.encode(inst, "distance")
            rec, old = rollout(model, rows, cache.index(idx), "distance", SampleChoice(gen))
        t1 = time.perf_counter()
        cache = model.encode(inst, "distance")
        lp, _, val = TeacherForced().score(model, rows, cache.index(idx), rec)
        loss = -(lp.sum(1) * (rec.costs[..., 0].sum(1).float() - 1000)).mean() * 1e-6 + val.pow(2).mean()
        t2 = time.perf_counter()
        opt.zero_grad()
        loss.backward()
        opt.step()
        t3 = time.perf_counter()
        parts.update(rollout=t1 - t0, rescore=t2 - t1, backward=t3 - t2)

    total = best_of(step, 3)
    print(
        f"\ntraining-shaped step (64 rollouts of 50 lines / 4 vehicles, no-grad rollout + one teacher-forced "
        f"re-score with backward): {total:.3f} s (rollout {parts['rollout']:.3f}, re-score {parts['rescore']:.3f}, "
        f"backward + Adam {parts['backward']:.3f}); PPO with 2 inner epochs ≈ rollout + 2 × the rest"
    )


if __name__ == "__main__":
    main()
