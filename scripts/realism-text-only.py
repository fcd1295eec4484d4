#!/usr/bin/env python3
"""Issue 38: realism of text-only generation on test captions, beside the ground truth and the
tokenizer's reconstruction of it.

Picks N test clips (seeded, 40+ frames), writes `caption#frames` prompts (each clip's first
caption at its own length, capped at 196), runs `maskcontrol generate --prompts` without the
body stage (the default sampler and MoMask's, which decodes sampled codes instead of the
expectation) and with it, and reads each motion's realism line from its output; the ground
truth's figures come from the same clips' joints, computed here with the same definitions as
eval/metrics/src/{control,realism}.rs.

    scripts/realism-text-only.py [N=200] [OUT_JSON]
"""
import json, os, random, re, subprocess, sys, tempfile
import numpy as np

N = int(sys.argv[1]) if len(sys.argv) > 1 else 200
OUT = sys.argv[2] if len(sys.argv) > 2 else None
BIN = os.environ.get("MASKCONTROL_BIN", "target/debug/maskcontrol")
DATA = "data/bandai-namco-hml"
PARENTS = [-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19]
FPS = 20.0


def skating(j):
    n = len(j) - 1
    sk = np.zeros(n, bool)
    for f in (10, 11):
        v = np.linalg.norm(j[1:, f][:, [0, 2]] - j[:-1, f][:, [0, 2]], axis=1) * FPS
        sm = np.array([v[max(0, t - 2):min(n, t + 3)].sum() / 5 for t in range(n)])
        c = (j[:-1, f, 1] < 0.05) & (j[1:, f, 1] < 0.05)
        sk |= c & (v > 0.5) & (sm > 0.5)
    return sk.mean()


def bones(j):
    l = np.stack([np.linalg.norm(j[:, c] - j[:, PARENTS[c]], axis=1) for c in range(1, 22)], 1)
    r = l.max(0) - l.min(0)
    return r.mean(), r.max()


ids = [l.strip() for l in open(f"{DATA}/test.txt") if l.strip()]
random.Random(38).shuffle(ids)
prompts, truth, clips = [], [], []
for i in ids:
    j = np.load(f"{DATA}/new_joints/{i}.npy")
    if len(j) < 40:
        continue
    frames = min(len(j), 196) // 4 * 4
    cap = open(f"{DATA}/texts/{i}.txt").readline().split("#")[0].strip()
    prompts.append(f"{cap}#{frames}")
    truth.append(j[:frames])
    clips.append(i)
    if len(prompts) == N:
        break

rows = {"ground truth": [(skating(j), *bones(j)) for j in truth]}
line = re.compile(r"foot skating ([\d.]+), bone-length range ([\d.]+) cm mean / ([\d.]+) cm worst")
with tempfile.TemporaryDirectory() as work:
    recon = []
    for i, j in zip(clips, truth):
        out = os.path.join(work, "rec.npy")
        subprocess.run([BIN, "vq", "reconstruct", "--features", f"{DATA}/new_joint_vecs/{i}.npy", "--out", out],
                       capture_output=True, text=True, check=True)
        r = np.load(out)[:len(j)]
        recon.append((skating(r), *bones(r)))
    rows["tokenizer reconstruction"] = recon
    path = os.path.join(work, "prompts.txt")
    open(path, "w").write("\n".join(prompts) + "\n")
    runs = [("decoded (--body-iters 0)", ["--body-iters", "0"]),
            ("decoded, codes sampled (--sampling ids --body-iters 0)", ["--sampling", "ids", "--body-iters", "0"]),
            ("body stage (default)", [])]
    for k, (name, flags) in enumerate(runs):
        out = subprocess.run([BIN, "generate", "--prompts", path, "--out", os.path.join(work, str(k))] + flags,
                             capture_output=True, text=True, check=True).stderr
        rows[name] = [(float(a), float(b) / 100, float(c) / 100) for a, b, c in line.findall(out)]

print(f"| {N} test captions | foot skating | bone range mean (cm) | bone range worst (cm) |")
print("|---|---:|---:|---:|")
summary = {}
for name, v in rows.items():
    a = np.array(v)
    summary[name] = {"motions": len(a), "foot_skating_ratio": a[:, 0].mean(), "bone_range_mean_m": a[:, 1].mean(), "bone_range_worst_m": a[:, 2].mean(),
                     "bone_range_worst_max_m": a[:, 2].max()}
    print(f"| {name} | {a[:, 0].mean():.3f} | {a[:, 1].mean() * 100:.2f} | {a[:, 2].mean() * 100:.2f} |")
if OUT:
    json.dump({"captions": N, "rows": summary}, open(OUT, "w"), indent=2)
