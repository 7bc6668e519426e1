"""Check JPDS-NN against the targets of the training issue from benchmark.json files.

    python benchmarks/jpds_targets.py RUN.json [BASELINE.json …]

Runs are joined per (scenario, objective, solver); later files win on duplicates. For each
objective x: jpds-x vs oga-x (mean, win rate, runtime ratio), jpds-x / ls-x (ratio of means and
mean of per-scenario ratios), auto-x vs ls-x (mean ratio, worst scenario, scenarios worse by
more than 1%); and, where the run has it, ``jpds-greedy`` (greedy decoding only) against oga
(mean, win rate, runtime ratio). Prints markdown.
"""

from __future__ import annotations

import json
import sys
from collections import defaultdict

import numpy as np

KEY = {"distance": "distance_m", "time": "time_s", "fuel": "fuel_l"}


def load(paths):
    cells = defaultdict(dict)
    sets = set()
    for p in paths:
        doc = json.load(open(p, encoding="utf-8"))
        sets.add(doc["meta"]["set"])
        for r in doc["runs"]:
            cells[(r["scenario"], r["objective"])][r["solver"]] = r
    return cells, sets


def main(argv):
    if not argv:
        print(__doc__)
        return 2
    cells, sets = load(argv)
    print(f"sets: {', '.join(sorted(sets))}\n")
    print(
        "| objective | scenarios | oga | ls | jpds | auto | jpds/oga | jpds wins vs oga | runtime oga/jpds "
        "| jpds/ls (ratio of means) | jpds/ls (mean ratio) | auto/ls (mean ratio) | auto worst vs ls |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for obj, key in KEY.items():
        rows = [c for (sc, o), c in cells.items() if o == obj]
        have = [s for s in ("oga", "ls", "jpds", "auto") if rows and all(s in c for c in rows)]
        if "jpds" not in have:
            continue
        v = {s: np.array([c[s][key] for c in rows]) for s in have}
        rt = {s: np.array([c[s]["runtime_s"] for c in rows]) for s in have}

        def f(x):
            return f"{x:,.1f}" if obj != "fuel" else f"{x:,.2f}"

        cols = [obj, str(len(rows))] + [f(v[s].mean()) if s in v else "–" for s in ("oga", "ls", "jpds", "auto")]
        if "oga" in v:
            cols += [
                f"{v['jpds'].mean() / v['oga'].mean():.3f}",
                f"{100 * np.mean(v['jpds'] < v['oga']):.0f}%",
                f"{rt['oga'].mean() / rt['jpds'].mean():.0f}×",
            ]
        else:
            cols += ["–"] * 3
        if "ls" in v:
            cols += [f"{v['jpds'].mean() / v['ls'].mean():.3f}", f"{np.mean(v['jpds'] / v['ls']):.3f}"]
            if "auto" in v:
                r = v["auto"] / v["ls"]
                cols += [f"{r.mean():.4f}", f"{100 * (r.max() - 1):+.2f}% ({int((r > 1.01).sum())} > 1%)"]
            else:
                cols += ["–", "–"]
        else:
            cols += ["–"] * 4
        print("| " + " | ".join(cols) + " |")
    greedy = []
    for obj, key in KEY.items():
        rows = [c for (sc, o), c in cells.items() if o == obj]
        if rows and all("jpds-greedy" in c and "oga" in c for c in rows):
            g = np.array([c["jpds-greedy"][key] for c in rows])
            o = np.array([c["oga"][key] for c in rows])
            tg = np.array([c["jpds-greedy"]["runtime_s"] for c in rows])
            to = np.array([c["oga"]["runtime_s"] for c in rows])
            ls = np.array([c["ls"][key] for c in rows]) if all("ls" in c for c in rows) else None
            greedy.append(
                f"| {obj} | {len(rows)} | {o.mean():,.2f} | {g.mean():,.2f} | {g.mean() / o.mean():.3f} | "
                f"{100 * np.mean(g < o):.0f}% | {1000 * tg.mean():.1f} ms | {to.mean() / tg.mean():.0f}× | "
                f"{np.median(to / tg):.0f}× | " + (f"{g.mean() / ls.mean():.3f}" if ls is not None else "–") + " |"
            )
    if greedy:
        print("\njpds-greedy (greedy decoding only) against oga:\n")
        print(
            "| objective | scenarios | oga | jpds-greedy | greedy/oga | greedy wins vs oga | greedy runtime "
            "| runtime oga/greedy (ratio of means) | (median of ratios) | greedy/ls |"
        )
        print("|---|---|---|---|---|---|---|---|---|---|")
        print("\n".join(greedy))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
