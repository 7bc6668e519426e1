"""Compare JPDS-NN checkpoints on validation sets with jpds's own decoding (no test set).

    python benchmarks/select_model.py --objective distance --val runs/train-data/val --val runs/train-data/val-real \
        models/jpds.pt runs/ft-distance/model.pt …

For each checkpoint: the mean objective of greedy and of jpds's decoding (greedy + multi-start
×8, + the split search for time) over the validation scenarios, one thread, and the ratio to
the first checkpoint. Picks by validation only, so the benchmark's test set stays unseen.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from farmroute.nn.checkpoint import load_model
from farmroute.nn.data import TrainData
from farmroute.nn.pipeline import decode


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-o", "--objective", required=True, choices=["distance", "time", "fuel"])
    ap.add_argument("--val", action="append", required=True, type=Path)
    ap.add_argument("models", nargs="+")
    args = ap.parse_args()
    torch.set_num_threads(1)
    data = TrainData(args.val)
    graphs = [data.graph(i) for i in range(len(data))]
    print(f"{len(graphs)} validation scenarios, objective {args.objective}\n")
    print("| checkpoint | greedy | jpds (multi-start) | vs first |")
    print("|---|---|---|---|")
    first = None
    for path in args.models:
        model, _ = load_model(path)
        g, j = [], []
        for graph in graphs:
            _, stats = decode(graph, args.objective, model)
            g.append(stats["greedy_objective"])
            j.append(stats["objective"])
        mean = float(np.mean(j))
        first = first or mean
        print(f"| {path} | {np.mean(g):,.2f} | {mean:,.2f} | {mean / first:.4f} |", flush=True)


if __name__ == "__main__":
    main()
