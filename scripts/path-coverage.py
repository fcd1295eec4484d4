#!/usr/bin/env python3
"""How far a requested pelvis path lies from the paths a split holds (analysis, not a test).

Issue 37's circle (examples/control/walk-circle.json: 14 pelvis targets on a 1.5 m circle over
196 frames, a full turn) is the README's example of the Logits Regularizer, and no branch brings
it within half the base's error. This prints, over every window of the request's length in the
split's clips (a stride of 20 frames; clips shorter than the window count once, whole), the
distribution of the heading's net turn and of the path length, and the share of windows that
turn at least as far as the request while covering at least its distance: how many clips the
branch could have learned such a path from.

Usage: python3 scripts/path-coverage.py --data data/bandai-namco-hml --split train \
           --request examples/control/walk-circle.json

Needs numpy. Feature 0 is the root's angular velocity about Y, the half angle per frame
(HumanML3D's root quaternion is (cos a, 0, sin a, 0)), so the heading turns by twice its sum;
features 1..3 are the root's velocity (x, z) in the facing frame.
"""
import argparse
import json
import math
import os

import numpy as np


def request_path(path):
    """Net turn (rad) and length (m) of the pelvis targets' polyline, and its frame span."""
    req = json.load(open(path))
    t = next(t for t in req["targets"] if t["joint"] == "pelvis")
    p = np.array(t["positions"])[:, [0, 2]]
    seg = np.diff(p, axis=0)
    heading = np.unwrap(np.arctan2(seg[:, 1], seg[:, 0]))
    return abs(heading[-1] - heading[0]), float(np.linalg.norm(seg, axis=1).sum()), req["length"]


def windows(features, length, stride=20):
    """(net turn, path length) of each window of `length` frames."""
    turn = 2 * features[:, 0]
    speed = np.linalg.norm(features[:, 1:3], axis=1)
    n = len(features)
    starts = range(0, max(n - length, 0) + 1, stride)
    return [(abs(turn[s:s + length].sum()), speed[s:s + length].sum()) for s in starts]


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", required=True)
    ap.add_argument("--split", default="train")
    ap.add_argument("--request", required=True)
    a = ap.parse_args()
    want_turn, want_len, length = request_path(a.request)
    ids = open(os.path.join(a.data, f"{a.split}.txt")).read().split()
    rows = []
    for i in ids:
        f = os.path.join(a.data, "new_joint_vecs", f"{i}.npy")
        if os.path.exists(f):
            rows += windows(np.load(f), length)
    turn, dist = np.array(rows).T
    print(f"request {a.request}: net turn {math.degrees(want_turn):.0f} deg, pelvis path {want_len:.2f} m over {length} frames")
    print(f"{a.split}: {len(ids)} clips, {len(rows)} windows of {length} frames (stride 20)")
    for name, v, unit in [("net turn", np.degrees(turn), "deg"), ("path length", dist, "m")]:
        q = np.percentile(v, [50, 90, 99, 100])
        print(f"  {name} ({unit}): median {q[0]:.1f}, 90th {q[1]:.1f}, 99th {q[2]:.1f}, max {q[3]:.1f}")
    for share in (1.0, 0.5):
        hit = (turn >= share * want_turn) & (dist >= share * want_len)
        print(f"  windows turning >= {share:.0%} of the request's turn and covering >= {share:.0%} of its length: "
              f"{hit.sum()} ({hit.mean():.2%})")
    print(f"  windows turning >= the request's turn, any length: {(turn >= want_turn).sum()} ({(turn >= want_turn).mean():.2%})")


if __name__ == "__main__":
    main()
