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
COLUMNS = ["Foot skating", "FID", "R@1", "R@3", "Matching", "Avg. Err. (cm)", "Traj. / Loc. Err.",
           "Bone range mean / worst (cm)", "Below floor (cm)", "Standing toes (cm)", "Jerk (m/s³)"]


def values(row):
    r = row.get("realism") or {}
    return [row["foot_skating_ratio"], row["fid"], row["r_precision_top1"], row["r_precision_top3"], row["matching_score"],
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


DIGITS = [3, 3, 3, 3, 3, 3, 3, 2, 2, 2, 0]


def table(title, groups):
    """groups: [(protocol, label, [row per seed])]"""
    print(f"\n{title}\n")
    print("| Protocol | Row | Clips | Seeds | " + " | ".join(COLUMNS) + " |")
    print("|---|---|---:|---:|" + "---:|" * len(COLUMNS))
    for protocol, label, rows in groups:
        vals = [values(r) for r in rows]
        cells = [cell([v[i] for v in vals], DIGITS[i]) for i in range(len(COLUMNS))]
        print(f"| {protocol} | {label} | {rows[0]['clips']} | {len(rows)} | " + " | ".join(cells) + " |")


def load(path):
    return {r["name"]: r for r in json.load(open(path))["rows"]}


# The must-show runs: body stage vs `--body-iters 0`, seeded.
runs = {}
for path in sorted(glob.glob(f"{FOLDER}/test-*-seed*.json")):
    m = re.match(r"test-(\w+)-(body|off|smooth0\.03)-seed(\d+)\.json", os.path.basename(path))
    if m:
        runs.setdefault((m[1], m[2]), []).append(load(path))
groups = []
for protocol in ["pelvis", "cross"]:
    body, off = runs.get((protocol, "body"), []), runs.get((protocol, "off"), [])
    if not body:
        continue
    groups.append((protocol, "ground truth", [r["ground truth"] for r in body]))
    smooth = runs.get((protocol, "smooth0.03"), [])
    if smooth:
        groups.append((protocol, "accurate + body stage (default, smoothness 0.03)", [r["regularizer + accurate"] for r in smooth]))
    groups.append((protocol, "accurate + body stage, `--body-smoothness 0`", [r["regularizer + accurate"] for r in body]))
    if off:
        groups.append((protocol, "accurate, `--body-iters 0`", [r["regularizer + accurate"] for r in off]))
table("Test split, 100 clips per protocol, `accurate` with the regularizer:", groups)

# Item 1: each preset, with and without the body stage, on the same clips (seeds averaged).
ORDER = ["off", "fast", "balanced", "accurate", "paper-accurate"]
by_preset = {}
for path in glob.glob(f"{FOLDER}/sources-pelvis-*.json"):
    m = re.match(r"sources-pelvis-([\w-]+?)-(\d+)-seed(\d+)\.json", os.path.basename(path))
    by_preset.setdefault(m[1], []).append(load(path))
groups, truths = [], set()
for preset in sorted(by_preset, key=ORDER.index):
    runs = by_preset[preset]
    for name in runs[0]:
        clips = runs[0][name]["clips"]
        if name == "ground truth" and clips in truths:
            continue
        truths.add(clips) if name == "ground truth" else None
        groups.append(("pelvis", name, [r[name] for r in runs if name in r]))
if groups:
    table("Test split, pelvis protocol (the first N clips of one fixed shuffle), every preset:", groups)

# Text only (scripts/realism-text-only.py).
for path in sorted(glob.glob(f"{FOLDER}/text-only-*.json")):
    report = json.load(open(path))
    print(f"\nText only, {report['captions']} test captions ({os.path.basename(path)}):\n")
    print("| Row | Foot skating | Bone range mean / worst (cm) | Worst bone range of any motion (cm) |")
    print("|---|---:|---:|---:|")
    for name, r in report["rows"].items():
        worst = r.get("bone_range_worst_max_m")
        worst = f"{100 * worst:.2f}" if worst is not None else ""
        print(f"| {name} | {r['foot_skating_ratio']:.3f} | {100 * r['bone_range_mean_m']:.2f} / {100 * r['bone_range_worst_m']:.2f} | {worst} |")

# Which part of the stage moves the text-motion metrics: the regularizer alone (`--preset off`)
# with one part of the stage switched off (both off is no stage), beside the rows above.
groups = []
for part, flags in [("rigid", "--no-foot-lock"), ("feet", "--no-rigid")]:
    for path in sorted(glob.glob(f"{FOLDER}/ablation-{part}-pelvis-off-*-seed*.json")):
        for name, row in load(path).items():
            if name != "ground truth" and "no body stage" not in name:
                groups.append(("pelvis", f"{name} (`{flags}`)", [row]))
if groups:
    table("The stage's parts, the regularizer alone, 200 pelvis test clips, seed 0:", groups)
