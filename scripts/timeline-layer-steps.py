#!/usr/bin/env python3
"""Issue 39: what moves at a layer's boundaries (an upper-body track starting or stopping over
the legs' track), from `generate --timeline` output folders.

At every layer boundary `c` the frame step `c - 1 -> c` (each joint's displacement in the
body's own frame, summed and divided by 22 as the transition distance is) split into the
layer's arm joints and all the others, for the final motion (`joints.npy`) and the stitched one
(`stitched.npy`); and the arm's parts of it: the cross-fade's share (the two sources' arm
offsets from the upper spine apart, over the 20-frame pad) and each source's own arm step
(from `prompt-K.npy`, placed by `prompts.json`).

    python3 scripts/timeline-layer-steps.py OUT_DIR [OUT_DIR ...] [--joined DIR [DIR ...]]

A boundary is counted once per layer track that changes there (two arms changing at one frame
count twice, where `eval timeline` lists the frame once); one where a legs track also starts or
ends is a legs handover and left out, as in timeline-boundaries.py.

`--joined` gives, in the same order, one folder per timeline holding the joined text's motion
(`generate --text "<the prompts joined with and>" --length L`, its `joints.npy`): its steps at
the same boundaries split the same way, and ours' paired against them.

The body frame is the harness's (the root's ground point, the hips' and shoulders' facing),
written again here. To measure the harness's own motions, generate benchmark timeline k with
`--seed 1000k` (its seed 0) and its settings: the 43 test timelines with a layer under `fast`
give 1.55 cm at their layer boundaries here against 1.54 in the harness's run.
"""
import argparse
import json

import numpy as np

ARMS = {"left_arm": [13, 16, 18, 20], "right_arm": [14, 17, 19, 21]}
PAD = 10


def body_frame(joints):
    """(T, 22, 3) joints, each frame root-relative and turned to face +Z."""
    x = joints - joints[:, :1, :] * np.array([1.0, 0.0, 1.0])
    x[:, :, 1] -= joints[:, :1, 1]
    across = (joints[:, 2] - joints[:, 1]) + (joints[:, 17] - joints[:, 16])
    across[:, 1] = 0.0
    across /= np.linalg.norm(across, axis=1, keepdims=True) + 1e-9
    forward = np.cross(across, np.array([0.0, 1.0, 0.0]))
    angle = np.arctan2(forward[:, 0], forward[:, 2])
    c, s = np.cos(-angle)[:, None], np.sin(-angle)[:, None]
    out = x.copy()
    out[:, :, 0] = c * x[:, :, 0] + s * x[:, :, 2]
    out[:, :, 2] = -s * x[:, :, 0] + c * x[:, :, 2]
    return out


def boundaries(folder, joined=None):
    t = json.load(open(f"{folder}/timeline.json"))
    placed = json.load(open(f"{folder}/prompts.json"))
    motions = {k: body_frame(np.load(f"{folder}/{k}.npy")) for k in ("joints", "stitched")}
    if joined:
        motions["joined"] = body_frame(np.load(f"{joined}/joints.npy"))
    prompts = [body_frame(np.load(f"{folder}/{p['file']}")) for p in placed]

    def own(k, frame):
        p = placed[k]
        return prompts[k][min(max(frame + p["shift"] - p["span"][0], 0), len(prompts[k]) - 1)]

    legs = [i for i, tr in enumerate(t["tracks"]) if "legs" in tr["body_parts"]]
    for i, track in enumerate(t["tracks"]):
        arm = [j for part, js in ARMS.items() if part in track["body_parts"] for j in js]
        if i in legs or not arm:
            continue
        for c in (track["start"], track["end"]):
            # A layer's boundary where no legs track starts or ends (timeline-boundaries.py's
            # "layer on / off"; one that is both is a legs handover there).
            if not 0 < c < t["length"] or any(c in (t["tracks"][b]["start"], t["tracks"][b]["end"]) for b in legs):
                continue
            base = next(b for b in legs if t["tracks"][b]["start"] < c < t["tracks"][b]["end"])
            row = {}
            for name, m in motions.items():
                step = np.linalg.norm(m[c] - m[c - 1], axis=1)
                row[name] = (step[arm].sum() / 22, np.delete(step, arm).sum() / 22)

            def offsets(k, frame):
                pose = own(k, frame)
                return pose[arm] - pose[9]

            a0, a1, b0, b1 = offsets(base, c - 1), offsets(base, c), offsets(i, c - 1), offsets(i, c)
            gap = np.linalg.norm((b0 + b1) / 2 - (a0 + a1) / 2, axis=1).sum()
            row["fade"] = gap / (2 * PAD) / 22
            row["base own"] = np.linalg.norm(a1 - a0, axis=1).sum() / 22
            row["layer own"] = np.linalg.norm(b1 - b0, axis=1).sum() / 22
            yield row


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folders", nargs="+")
    ap.add_argument("--joined", nargs="+", default=[])
    args = ap.parse_args()
    if args.joined and len(args.joined) != len(args.folders):
        raise SystemExit(f"--joined: {len(args.joined)} folders for {len(args.folders)} timelines")
    pairs = zip(args.folders, args.joined or [None] * len(args.folders))
    rows = [r for folder, joined in pairs for r in boundaries(folder, joined)]
    if not rows:
        raise SystemExit("no layer boundaries in these folders (give generate --timeline outputs)")
    print(f"{len(rows)} layer boundaries in {len(args.folders)} folders (cm, per frame, over 22 joints)")
    names = ("joints", "stitched", "joined") if args.joined else ("joints", "stitched")
    for name in names:
        arm, rest = (100 * np.mean([r[name][k] for r in rows]) for k in (0, 1))
        print(f"  {name}: the layer's arm joints {arm:.2f} + the other joints {rest:.2f} = {arm + rest:.2f}")
    if args.joined:
        for k, part in ((0, "the arm joints"), (1, "the other joints")):
            d = np.array([r["joints"][k] - r["joined"][k] for r in rows])
            print(f"  ours against the joined text, paired, {part}: {100 * d.mean():+.2f} ± {100 * d.std(ddof=1) / np.sqrt(len(d)):.2f}")
    share = {k: 100 * np.mean([r[k] for r in rows]) for k in ("fade", "base own", "layer own")}
    print(f"  the arm's: the cross-fade's share {share['fade']:.2f}; the base track's own arm step {share['base own']:.2f}, the layer's {share['layer own']:.2f}")


if __name__ == "__main__":
    main()
