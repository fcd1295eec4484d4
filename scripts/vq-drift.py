#!/usr/bin/env python3
"""Where a tokenizer's global trajectory error comes from (analysis, not a test).

Reads the input features of some motions and the features the tokenizer decoded for them
(`maskcontrol vq reconstruct ... --features-out DIR/<id>.npy`), and prints the global MPJPE
  * as evaluated (HumanML3D's root integration, whole motion);
  * within windows of W frames, both motions restarted at the window's first frame: how the
    error grows with the integration horizon;
  * with the root displacement taken from the other channels that also carry it (the root's
    and every joint's local velocity minus the change of its root-relative position): exact on
    the input, so a gain would mean the decoder's channels disagree;
  * with oracle corrections of the root channels 0..3 (the input's mean offset per motion, or
    per chunk of K frames): how much of the drift is a slowly varying bias.

Usage:
  ids=$(shuf -n 80 --random-source=<(yes) data/bandai-namco-hml/test.txt)
  for i in $ids; do maskcontrol vq reconstruct --model runs/vq-cpu-decoder \\
      --features data/bandai-namco-hml/new_joint_vecs/$i.npy --out /tmp/d/$i.j.npy \\
      --features-out /tmp/d/$i.npy; done
  python3 scripts/vq-drift.py --data data/bandai-namco-hml --decoded /tmp/d $ids

Needs numpy. Feature layout (HumanML3D, 22 joints): 0 root angular velocity (half angle per
frame), 1..3 root velocity (x, z) in the next frame's facing frame, 3 root height, 4..67 ric,
193..259 local joint velocities in the frame's facing frame.
"""
import argparse
import os

import numpy as np

RIC, LOCAL_VEL = slice(4, 67), slice(193, 259)


def unrotate(half_angle, v):
    """Rotate (x, z) of v [T, ..., 3] from the facing frame of each frame back to the world."""
    c, s = np.cos(2 * half_angle), np.sin(2 * half_angle)
    while c.ndim < v.ndim - 1:
        c, s = c[..., None], s[..., None]
    out = v.copy()
    out[..., 0] = v[..., 0] * c - v[..., 2] * s
    out[..., 2] = v[..., 0] * s + v[..., 2] * c
    return out


def root_steps(f, source):
    """Ground-plane root displacement from frame t-1 to t, [T-1, 3], from one set of channels."""
    T = len(f)
    heading = np.concatenate([[0.0], np.cumsum(f[:-1, 0])])
    if source == "root":  # the channels recover_from_ric uses
        v = np.zeros((T - 1, 3))
        v[:, 0], v[:, 2] = f[:-1, 1], f[:-1, 2]
        return unrotate(heading[1:], v)
    world_ric = unrotate(heading, f[:, RIC].reshape(T, 21, 3))
    world_vel = unrotate(heading, f[:, LOCAL_VEL].reshape(T, 22, 3))
    per_joint = world_vel[:-1, 1:] - (world_ric[1:] - world_ric[:-1])  # p_j(t) - p_j(t-1) - pose change
    if source == "pelvis velocity":
        return world_vel[:-1, 0]
    if source == "joint velocities":
        return per_joint.mean(1)
    if source == "median of all":
        every = np.concatenate([root_steps(f, "root")[:, None], world_vel[:-1, :1], per_joint], 1)
        return np.median(every, 1)
    raise ValueError(source)


def joints(f, source="root"):
    T = len(f)
    heading = np.concatenate([[0.0], np.cumsum(f[:-1, 0])])
    root = np.zeros((T, 3))
    root[1:] = np.cumsum(root_steps(f, source), 0)
    root[:, 1] = f[:, 3]
    out = np.zeros((T, 22, 3))
    out[:, 0] = root
    out[:, 1:] = unrotate(heading, f[:, RIC].reshape(T, 21, 3))
    out[:, 1:, 0] += root[:, None, 0]
    out[:, 1:, 2] += root[:, None, 2]
    return out


def mpjpe_mm(a, b):
    return np.linalg.norm(a - b, axis=-1).mean() * 1000


def with_oracle_offset(pred, target, chunk):
    """pred with channels 0..3 shifted by the input's mean offset over each chunk of frames."""
    out = pred.copy()
    for s in range(0, len(pred), chunk):
        out[s : s + chunk, :3] += (target[s : s + chunk, :3] - pred[s : s + chunk, :3]).mean(0)
    return out


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", required=True, help="dataset folder (new_joint_vecs/)")
    p.add_argument("--decoded", required=True, help="folder of decoded features, <id>.npy")
    p.add_argument("ids", nargs="+")
    a = p.parse_args()

    rows = {}

    def add(name, error, frames):
        total, n = rows.get(name, (0.0, 0))
        rows[name] = (total + error * frames, n + frames)

    for i in a.ids:
        target = np.load(os.path.join(a.data, "new_joint_vecs", f"{i}.npy")).astype(np.float64)
        pred = np.load(os.path.join(a.decoded, f"{i}.npy")).astype(np.float64)
        T = len(pred)
        target = target[:T]
        truth = joints(target)
        add("global (as evaluated)", mpjpe_mm(joints(pred), truth), T)
        for w in (16, 32, 64, 128):
            for s in range(0, T - 3, w):
                e = min(T, s + w)
                add(f"global within {w}-frame windows", mpjpe_mm(joints(pred[s:e]), joints(target[s:e])), e - s)
        for source in ("pelvis velocity", "joint velocities", "median of all"):
            exact = np.abs(joints(target, source) - truth).max()
            assert exact < 1e-4, f"{i}: root from {source} is not exact on the input ({exact} m)"
            add(f"root from {source}", mpjpe_mm(joints(pred, source), truth), T)
        for chunk, label in ((T, "per motion"), (48, "per 48 frames"), (16, "per 16 frames")):
            add(f"oracle root offset {label}", mpjpe_mm(joints(with_oracle_offset(pred, target, chunk)), truth), T)
        fixed = pred.copy()
        fixed[:, 1:3] = target[:, 1:3]
        add("input's root linear velocity", mpjpe_mm(joints(fixed), truth), T)

    print(f"{len(a.ids)} motions, MPJPE in mm (frame-weighted):")
    for name, (total, n) in rows.items():
        print(f"  {name:42s} {total / n:6.1f}")


if __name__ == "__main__":
    main()
