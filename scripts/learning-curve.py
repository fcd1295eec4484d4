#!/usr/bin/env python3
"""Issue 37's learning curve: the regularizer's test gain against the share of training clips.

    scripts/learning-curve.py --base-from BASE.json SHARE=REPORT.json ... [--svg OUT.svg]

Each REPORT is an `eval control --json` run of a branch trained on SHARE of the train split
(`--repeats` seeds, the base left out); BASE holds the base's cases (the same clips, targets
and seeds). Prints a Markdown table (pooled over the seeds: the branch's and the base's mean
error, the paired difference with its standard error, the ratio, and the ratio per density)
and draws the ratio against the share, with 95 % intervals, as SVG (0 %: the base, ratio 1).
"""
import importlib.util
import json
import os
import sys

here = os.path.dirname(os.path.abspath(__file__))
spec = importlib.util.spec_from_file_location("paired_errors", os.path.join(here, "paired-errors.py"))
pe = importlib.util.module_from_spec(spec)
spec.loader.exec_module(pe)


def pooled(report, base_report, path):
    """(controlled, base, densities) over every seed's cases."""
    ctrl, base, dens = [], [], []
    for r, b in zip(report["reports"], base_report["reports"]):
        if [c["clip"] for c in r["cases"]] != [c["clip"] for c in b["cases"]] or r["seed"] != b["seed"]:
            sys.exit(f"{path}: its cases differ from the base report's")
        ctrl += [c["mean"] for c in r["controlled"]]
        base += [c["mean"] for c in b["base"]]
        dens += [pe.label(c["density"]) for c in r["cases"]]
    return ctrl, base, dens


def svg(points, path):
    """Ratio (branch / base) against the share, 95 % intervals, a dashed line at 1."""
    w, h, left, bottom, top = 420, 280, 60, 40, 20
    lo, hi = 0.6, 1.1
    x = lambda s: left + s * (w - left - 20)
    y = lambda r: top + (hi - r) / (hi - lo) * (h - top - bottom)
    out = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" font-family="sans-serif" font-size="11">',
           f'<rect width="{w}" height="{h}" fill="white"/>',
           f'<line x1="{x(0)}" y1="{y(1)}" x2="{x(1)}" y2="{y(1)}" stroke="#999" stroke-dasharray="4 3"/>',
           f'<line x1="{x(0)}" y1="{y(lo)}" x2="{x(1)}" y2="{y(lo)}" stroke="black"/>',
           f'<line x1="{x(0)}" y1="{y(lo)}" x2="{x(0)}" y2="{y(hi)}" stroke="black"/>']
    for t in [0, 0.25, 0.5, 0.75, 1]:
        out.append(f'<text x="{x(t)}" y="{y(lo) + 15}" text-anchor="middle">{t:.0%}</text>')
    for r in [0.6, 0.7, 0.8, 0.9, 1.0, 1.1]:
        out.append(f'<text x="{x(0) - 6}" y="{y(r) + 4}" text-anchor="end">{r:.1f}</text>')
    out.append(f'<text x="{x(0.5)}" y="{h - 5}" text-anchor="middle">share of the train clips</text>')
    out.append(f'<text x="14" y="{y((lo + hi) / 2)}" text-anchor="middle" transform="rotate(-90 14 {y((lo + hi) / 2)})">'
               'pelvis error, branch / base</text>')
    pts = " ".join(f"{x(s)},{y(r)}" for s, r, _ in points)
    out.append(f'<polyline points="{pts}" fill="none" stroke="#1f77b4" stroke-width="2"/>')
    for s, r, half in points:
        out.append(f'<line x1="{x(s)}" y1="{y(r - half)}" x2="{x(s)}" y2="{y(r + half)}" stroke="#1f77b4"/>')
        out.append(f'<circle cx="{x(s)}" cy="{y(r)}" r="3.5" fill="#1f77b4"/>')
    out.append("</svg>")
    tmp = path + ".tmp"
    with open(tmp, "w") as f:
        f.write("\n".join(out) + "\n")
    os.replace(tmp, path)


def main(argv):
    if "--base-from" not in argv:
        sys.exit(__doc__)
    i = argv.index("--base-from")
    base_report = json.load(open(argv[i + 1]))
    argv = argv[:i] + argv[i + 2:]
    out_svg = None
    if "--svg" in argv:
        i = argv.index("--svg")
        out_svg = argv[i + 1]
        argv = argv[:i] + argv[i + 2:]
    rows, points = [], []
    for arg in argv:
        share, path = arg.split("=", 1)
        ctrl, base, dens = pooled(json.load(open(path)), base_report, path)
        m, se = pe.paired(ctrl, base)
        ratio = pe.mean(ctrl) / pe.mean(base)
        per = []
        for d in dict.fromkeys(dens):
            idx = [k for k, x in enumerate(dens) if x == d]
            per.append(f"{d} {pe.mean([ctrl[k] for k in idx]) / pe.mean([base[k] for k in idx]):.2f}")
        rows.append(f"| {float(share):.0%} | {len(ctrl)} | {pe.mean(ctrl):.3f} / {pe.mean(base):.3f} | "
                    f"{m:+.3f} ± {se:.3f} | {ratio:.2f} | {', '.join(per)} |")
        points.append((float(share), ratio, 1.96 * se / pe.mean(base)))
    print("| Share of the train clips | cases | branch / base (m) | paired difference (m) | ratio | ratio by density |")
    print("|---:|---:|---|---|---:|---|")
    print("\n".join(rows))
    if out_svg:
        svg(sorted(points + [(0.0, 1.0, 0.0)]), out_svg)  # 0 %: no branch, the base itself


if __name__ == "__main__":
    main(sys.argv[1:])
