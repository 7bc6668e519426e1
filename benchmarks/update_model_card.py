"""Add benchmark figures to a shipped checkpoint's model card (the card inside the file).

    python benchmarks/update_model_card.py models/jpds.pt NAME=RESULTS.json [NAME=RESULTS.json …]

For each benchmark.json it stores per objective the means of oga/ls/jpds/auto on that
objective, jpds/ls, auto/ls and the worst auto/ls, under card["benchmark"][NAME] — only for the
objectives this checkpoint plans: a fine-tuned ``jpds-<objective>.pt`` gets its own objective,
the objective-conditioned ``jpds.pt`` the objectives without a ``jpds-<objective>.pt`` beside it
(the other rows of the run are another checkpoint's plans). Nothing else in the card changes: a
fine-tuned model's parent figures stay under ``init_from``.
"""

from __future__ import annotations

import json
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

from farmroute.nn.checkpoint import load_model, read_checkpoint, save_checkpoint

KEY = {"distance": "distance_m", "time": "time_s", "fuel": "fuel_l"}


def planned_objectives(checkpoint: str, card: dict) -> list[str]:
    """The objectives ``jpds``/``auto`` plan with this checkpoint (see ``checkpoint_path``)."""
    if card.get("objective") in KEY:
        return [card["objective"]]
    folder = Path(checkpoint).parent
    return [o for o in KEY if not (folder / f"jpds-{o}.pt").is_file()]


def figures(path: str, objectives=tuple(KEY)) -> dict:
    with open(path, encoding="utf-8") as f:
        doc = json.load(f)
    cells = defaultdict(dict)
    for r in doc["runs"]:
        cells[(r["scenario"], r["objective"])][r["solver"]] = r
    out = {"set": doc["meta"]["set"], "scenarios": doc["meta"]["scenarios"], "commit": doc["meta"].get("git_commit")}
    for obj, key in KEY.items():
        if obj not in objectives:
            continue
        rows = [c for (_, o), c in cells.items() if o == obj]
        solvers = [s for s in ("oga", "ls", "jpds", "jpds-greedy", "auto") if rows and all(s in c for c in rows)]
        v = {s: np.array([c[s][key] for c in rows]) for s in solvers}
        f = {f"{s}_mean": float(v[s].mean()) for s in solvers}
        f.update({f"{s}_runtime_s": float(np.mean([c[s]["runtime_s"] for c in rows])) for s in solvers})
        if "jpds" in v and "ls" in v:
            f["jpds_over_ls"] = float(v["jpds"].mean() / v["ls"].mean())
        if "auto" in v and "ls" in v:
            f["auto_over_ls_mean"] = float(np.mean(v["auto"] / v["ls"]))
            f["auto_over_ls_worst"] = float(np.max(v["auto"] / v["ls"]))
        if "jpds" in v and "oga" in v:
            f["jpds_over_oga"] = float(v["jpds"].mean() / v["oga"].mean())
            f["jpds_wins_vs_oga"] = float(np.mean(v["jpds"] < v["oga"]))
        out[obj] = f
    return out


def main(argv):
    if len(argv) < 2:
        print(__doc__)
        return 2
    path = argv[0]
    doc = read_checkpoint(path)
    model, card = load_model(path)
    bench = dict(card.get("benchmark", {}))
    for arg in argv[1:]:
        name, res = arg.split("=", 1)
        bench[name] = figures(res, planned_objectives(path, card))
    card = {**card, "benchmark": bench}
    save_checkpoint(path, model, card, doc.get("training"))
    print(json.dumps(bench, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
