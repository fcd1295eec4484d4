#!/usr/bin/env python3
"""Issue 39: an `eval timeline` report's transition distance split by the kind of boundary.

A boundary is a *legs handover* where a track that moves the legs starts or ends (walk -> run),
and a *layer on / off* where only a track on the upper body does (a wave starts or stops over a
walk that goes on). Each row's mean at each kind, and its paired difference from the joined
text's boundary by boundary (mean ± standard error), from the per-boundary `transitions_m`
that every report since 9416250 carries.

    python3 scripts/timeline-boundaries.py REPORT.json [REPORT.json ...] \
        [--benchmark eval/harness/benchmarks/timelines-bandai-namco-test.json]

The benchmark must be the one the report ran on (its first `timelines` entries are used, as
`--limit` does).
"""
import argparse
import json
import math
import statistics

JOINED = "one text joining the prompts"
KINDS = ("legs handover", "layer on / off")


def boundary_kinds(timelines):
    """The kind of each boundary, in the order `eval timeline` lists them."""
    kinds = []
    for t in timelines:
        points = sorted({x for tr in t["tracks"] for x in (tr["start"], tr["end"]) if 0 < x < t["length"]})
        for p in points:
            legs = any(p in (tr["start"], tr["end"]) and "legs" in tr["body_parts"] for tr in t["tracks"])
            kinds.append(KINDS[0] if legs else KINDS[1])
    return kinds


def standard_error(v):
    return statistics.stdev(v) / math.sqrt(len(v)) if len(v) > 1 else float("nan")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("reports", nargs="+")
    ap.add_argument("--benchmark", default="eval/harness/benchmarks/timelines-bandai-namco-test.json")
    args = ap.parse_args()
    timelines = json.load(open(args.benchmark))["timelines"]
    for path in args.reports:
        report = json.load(open(path))
        kinds = boundary_kinds(timelines[: report["timelines"]])
        rows = {r["name"]: r for r in report["rows"]}
        joined = rows[JOINED].get("transitions_m")
        if joined is None or len(joined) != len(kinds):
            raise SystemExit(f"{path}: no per-boundary transitions for {len(kinds)} boundaries (a report before 9416250?)")
        print(f"\n{path}\n")
        head = " | ".join(f"{k} (cm) | against the joined text" for k in KINDS)
        print(f"| Row | {head} |\n|---|" + "---|---|" * len(KINDS))
        for name, r in rows.items():
            own = r.get("transitions_m")
            if own is None or len(own) != len(kinds):
                continue  # crops measured on their own (the ground truth, step 1's prompts)
            cells = []
            for k in KINDS:
                pick = [i for i, x in enumerate(kinds) if x == k]
                diff = [own[i] - joined[i] for i in pick]
                mean = 100 * statistics.mean(own[i] for i in pick)
                cells.append(f"{mean:.2f} ({len(pick)}) | {100 * statistics.mean(diff):+.2f} ± {100 * standard_error(diff):.2f}")
            print(f"| {name} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
