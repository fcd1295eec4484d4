#!/usr/bin/env python3
"""Pair two `maskcontrol eval timeline --json` reports of the same benchmark boundary by
boundary: for every row both have, the mean difference of the transition distance (second
minus first, cm) with its standard error, and of the mean step (each row's own pace).

    python3 scripts/pair-timeline-runs.py FIRST.json SECOND.json
"""
import json
import math
import sys


def main():
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    reports = []
    for path in sys.argv[1:]:
        try:
            with open(path) as f:
                reports.append({r["name"]: r for r in json.load(f)["rows"]})
        except (OSError, ValueError, KeyError) as e:
            sys.exit(f"{path}: not an eval-timeline report ({e})")
    first, second = reports
    print("| Row | boundaries | transition, first (cm) | second (cm) | second - first (cm) | mean step, first / second (cm) |")
    print("|---|---|---|---|---|---|")
    for name, a in first.items():
        b = second.get(name)
        if b is None or "transitions_m" not in a or "transitions_m" not in b:
            continue
        x, y = a["transitions_m"], b["transitions_m"]
        if len(x) != len(y) or not x:
            sys.exit(f"{name}: {len(x)} boundaries in the first report, {len(y)} in the second")
        d = [100 * (q - p) for p, q in zip(x, y)]
        mean = sum(d) / len(d)
        se = math.sqrt(sum((v - mean) ** 2 for v in d) / (len(d) - 1) / len(d)) if len(d) > 1 else 0.0
        print(f"| {name} | {len(d)} | {100 * sum(x) / len(x):.2f} | {100 * sum(y) / len(y):.2f} | "
              f"{mean:+.2f} ± {se:.2f} | {100 * a['mean_step_m']:.2f} / {100 * b['mean_step_m']:.2f} |")


if __name__ == "__main__":
    main()
