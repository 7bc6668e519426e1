"""``farmroute train-report``: training and validation curves from a training folder's log."""

from __future__ import annotations

import csv
from pathlib import Path


def read_log(path: Path) -> list[dict]:
    with open(path, newline="", encoding="utf-8") as f:
        rows = list(csv.DictReader(f))

    def num(v):
        try:
            return float(v)
        except (TypeError, ValueError):
            return float("nan")

    return [{k: (v if k == "phase" else num(v)) for k, v in r.items()} for r in rows]


def plot_report(log_path: Path, out_png: Path, title: str = "") -> None:
    """The papers' Fig. 5 shape: the three metrics (greedy, validation set) over instances seen,
    plus the training cost, KL and learning rate."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = read_log(log_path)
    x = [r["instances"] for r in rows]
    fig, axes = plt.subplots(2, 3, figsize=(13, 6.5), constrained_layout=True)
    panels = [
        ("val_distance_m", "validation transfer distance (m)"),
        ("val_time_s", "validation makespan (s)"),
        ("val_fuel_l", "validation fuel (L)"),
        ("train_cost", "last training batch, its objective (m, s or L)"),
        ("val_vs_greedy", "validation objective / greedy heuristic"),
        ("kl", "KL (old ‖ new) per step"),
    ]
    for ax, (key, label) in zip(axes.ravel(), panels):
        ax.plot(x, [r.get(key, float("nan")) for r in rows], marker="o", ms=3, lw=1.2)
        ax.set_title(label, fontsize=10)
        ax.set_xlabel("instances seen (PPO)")
        ax.grid(alpha=0.3)
        if key == "val_vs_greedy":
            ax.axhline(1.0, color="grey", lw=0.8, ls="--")
    fig.suptitle(title or f"JPDS-NN training — {log_path.parent.name}")
    fig.savefig(out_png, dpi=110)
    plt.close(fig)
