#!/usr/bin/env python3
"""Issue 38: the Markdown tables of docs/results/realism.md from the JSON reports in
docs/results/issue38/ (written by scripts/realism-experiments.sh and scripts/realism-sources.sh).

Seeded runs are averaged; `a ± b` is the mean and half the range over the seeds.

    scripts/realism-table.py [FOLDER=docs/results/issue38]
"""
import glob
import json
import os
import re
import sys
from statistics import mean

FOLDER = sys.argv[1] if len(sys.argv) > 1 else "docs/results/issue38"
COLUMNS = ["Foot skating", "FID", "R@3", "Matching", "Avg. Err. (cm)", "Traj. / Loc. Err.",
           "Bone range mean / worst (cm)", "Below floor (cm)", "Standing toes (cm)", "Jerk (m/s³)"]


def values(row):
    r = row.get("realism") or {}
    return [row["foot_skating_ratio"], row["fid"], row["r_precision_top3"], row["matching_score"],
            100 * row["avg_err_m"], (row["traj_err_50cm"], row["loc_err_50cm"]),
            (100 * r.get("bone_range_mean_m", float("nan")), 100 * r.get("bone_range_worst_m", float("nan"))),
            100 * r.get("penetration_worst_m", float("nan")), 100 * r.get("float_m", float("nan")), r.get("jerk", float("nan"))]


def cell(samples, digits):
    if isinstance(samples[0], tuple):
        return " / ".join(cell([s[i] for s in samples], digits) for i in range(len(samples[0])))
    m = mean(samples)
    spread = (max(samples) - min(samples)) / 2
    text = f"{m:.{digits}f}"
    shown = f"{spread:.{digits}f}"
    return text + (f" ± {shown}" if len(samples) > 1 and float(shown) > 0 else "")


DIGITS = [3, 3, 3, 3, 3, 3, 2, 2, 2, 0]


def table(title, groups):
    """groups: [(protocol, label, [row per seed])]"""
    print(f"\n{title}\n")
    print("| Protocol | Row | Seeds | " + " | ".join(COLUMNS) + " |")
    print("|---|---|---:|" + "---:|" * len(COLUMNS))
    for protocol, label, rows in groups:
        vals = [values(r) for r in rows]
        cells = [cell([v[i] for v in vals], DIGITS[i]) for i in range(len(COLUMNS))]
        print(f"| {protocol} | {label} | {len(rows)} | " + " | ".join(cells) + " |")


def load(path):
    return {r["name"]: r for r in json.load(open(path))["rows"]}


# The must-show runs: body stage vs `--body-iters 0`, seeded.
runs = {}
for path in sorted(glob.glob(f"{FOLDER}/test-*-seed*.json")):
    m = re.match(r"test-(\w+)-(body|off)-seed(\d+)\.json", os.path.basename(path))
    if m:
        runs.setdefault((m[1], m[2]), []).append(load(path))
groups = []
for protocol in ["pelvis", "cross"]:
    body, off = runs.get((protocol, "body"), []), runs.get((protocol, "off"), [])
    if not body:
        continue
    groups.append((protocol, "ground truth", [r["ground truth"] for r in body]))
    groups.append((protocol, "accurate + body stage (default)", [r["regularizer + accurate"] for r in body]))
    if off:
        groups.append((protocol, "accurate, `--body-iters 0`", [r["regularizer + accurate"] for r in off]))
table("Test split, 100 clips per protocol, `accurate` with the regularizer:", groups)

# Item 1: each preset, with and without the body stage, on the same clips.
groups = []
for path in sorted(glob.glob(f"{FOLDER}/sources-pelvis-*.json"), key=lambda p: ["off", "fast", "balanced", "accurate", "paper-accurate"].index(
        re.match(r"sources-pelvis-([\w-]+?)-\d+-seed", os.path.basename(p))[1])):
    rows = load(path)
    for name, row in rows.items():
        if name == "ground truth" and groups:
            continue
        groups.append(("pelvis", name, [row]))
if groups:
    table(f"Test split, pelvis protocol, {groups[0][2][0]['clips']} clips, seed 0, every preset:", groups)
