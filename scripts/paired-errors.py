#!/usr/bin/env python3
"""Paired comparison of `eval control --json` reports, case by case.

    scripts/paired-errors.py REPORT.json [REPORT.json ...] [--base-from REPORT.json [--controlled]]

For every protocol report: the controlled row's and the base's mean error, their paired
difference with its standard error (the same clips, targets and seeds in both rows), the ratio,
and the same per density. `--base-from` takes the base row from another report of the same
cases (a run with --no-base against the default run's base); the cases must match. With
`--controlled` that report's controlled row stands in for the base (one setting of the branch
against another).
"""
import json
import math
import signal
import sys

# Quiet under `| head`.
signal.signal(signal.SIGPIPE, signal.SIG_DFL)


def mean(xs):
    return sum(xs) / len(xs)


def paired(a, b):
    """Mean of a - b and its standard error."""
    d = [x - y for x, y in zip(a, b)]
    m = mean(d)
    if len(d) < 2:
        return m, float("nan")
    var = sum((x - m) ** 2 for x in d) / (len(d) - 1)
    return m, math.sqrt(var / len(d))


def line(label, ctrl, base):
    m, se = paired(ctrl, base)
    ratio = mean(ctrl) / mean(base)
    return (f"  {label:<8} n={len(ctrl):>3}  controlled {mean(ctrl):.3f} m  base {mean(base):.3f} m"
            f"  diff {m:+.3f} +- {se:.3f} m  ratio {ratio:.2f}")


def label(density):
    """`{"Frames": 5}` -> "5", `{"Share": 0.25}` -> "25%"."""
    if isinstance(density, dict) and "Frames" in density:
        return str(density["Frames"])
    if isinstance(density, dict) and "Share" in density:
        return f"{100 * density['Share']:.0f}%"
    return str(density)


def main(argv):
    base_from, base_row = None, "base"
    if "--controlled" in argv:
        argv.remove("--controlled")
        base_row = "controlled"
    if "--base-from" in argv:
        i = argv.index("--base-from")
        base_from = json.load(open(argv[i + 1]))
        argv = argv[:i] + argv[i + 2:]
    if not argv:
        sys.exit(__doc__)
    for path in argv:
        report = json.load(open(path))
        for k, r in enumerate(report["reports"]):
            base_report = base_from["reports"][k] if base_from else r
            if base_from and [c["clip"] for c in base_report["cases"]] != [c["clip"] for c in r["cases"]]:
                sys.exit(f"{path}: its cases differ from the --base-from report's")
            if not base_report.get(base_row):
                print(f"{path} [{r['protocol']}]: no base row (use --base-from)")
                continue
            ctrl = [c["mean"] for c in r["controlled"]]
            base = [c["mean"] for c in base_report[base_row]]
            print(f"{path} [{r['protocol']}]")
            print(line("all", ctrl, base))
            densities = [c["density"] for c in r["cases"]]
            for d in dict.fromkeys(map(json.dumps, densities)):
                idx = [i for i, x in enumerate(densities) if json.dumps(x) == d]
                print(line(label(json.loads(d)), [ctrl[i] for i in idx], [base[i] for i in idx]))


if __name__ == "__main__":
    main(sys.argv[1:])
