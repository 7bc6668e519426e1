"""What each decoding stage of ``jpds`` adds, on a benchmark's own scenarios, against its ls.

    python benchmarks/jpds_decodings.py RUN/benchmark.json [--size standard | --set DIR]

Regenerates the benchmark's scenarios (the fixed test set of ``--size``, or ``--set``), decodes
each with the shipped checkpoints on one thread through ``jpds``'s own decoding (no time limit)
and reads the best objective after each stage — greedy; greedy + multi-start ×8 (+ the split
search ×7 for time): the training issue's "multi-start ×8"; + augmentation ×8: what ``jpds``
runs — and prints the mean objective and the ratio to the run's ``ls`` on the same scenarios.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

import numpy as np
import torch

from farmroute import benchmark as bm
from farmroute.nn.pipeline import decode
from farmroute.scenarios.dataset import Dataset
from farmroute.solvers.jpds import load_for

KEY = {"distance": "distance_m", "time": "time_s", "fuel": "fuel_l"}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run")
    ap.add_argument("--size", default="standard")
    ap.add_argument("--set", type=Path)
    args = ap.parse_args()
    torch.set_num_threads(1)
    with open(args.run, encoding="utf-8") as f:
        doc = json.load(f)
    ls = {(r["scenario"], r["objective"]): r[KEY[r["objective"]]] for r in doc["runs"] if r["solver"] == "ls"}
    with tempfile.TemporaryDirectory() as tmp:
        if args.set:
            parts = [(args.set, args.set.name)]
        else:
            root = bm.make_test_set(Path(tmp) / "test", args.size, 2)
            parts = [(d, d.name) for d in sorted(p for p in root.iterdir() if p.is_dir())]
        print(
            "| objective | scenarios | ls | greedy | multi-start x8 (+split) | + augmentation x8 (jpds) "
            "| greedy/ls | multi-start/ls | jpds/ls |"
        )
        print("|---|---|---|---|---|---|---|---|---|")
        for obj in KEY:
            model, _ = load_for(obj)
            rows = []
            for d, label in parts:
                ds = Dataset(d / "dataset.npz")
                for i in range(len(ds)):
                    key = (f"{label}/{i:04d}", obj)
                    if key not in ls:
                        continue
                    _, stats = decode(ds.graph(i), obj, model)  # every stage: no deadline
                    after = list(stats["after"].values())  # greedy, multi-start (, split), augmented
                    gv, ms, au = after[0], after[-2], after[-1]
                    rows.append((ls[key], gv, ms, au))
            a = np.array(rows)
            m = a.mean(0)
            print(
                f"| {obj} | {len(a)} | {m[0]:,.2f} | {m[1]:,.2f} | {m[2]:,.2f} | {m[3]:,.2f} | {m[1] / m[0]:.3f} "
                f"| {m[2] / m[0]:.3f} | {m[3] / m[0]:.3f} |",
                flush=True,
            )


if __name__ == "__main__":
    main()
