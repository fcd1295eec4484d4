"""PyTorch side of the side-by-side benchmark: our own small script (not the official code) with
the same layer shapes as `maskcontrol bench --sizes paper`, timed the same way (median of N runs
after one warm-up), printing JSON `{"parts": {name: {"ms", "min_ms", "max_ms"}}}` with the
part names of `maskcontrol bench`.

Shapes (reference §2-§6, MoMask's and MaskControl's published settings): the RVQ-VAE decoder
(code dim 512, width 512, depth 3, dilations 9-3-1, two x2 up-samplings, 263 features), the
masked and residual transformers (width 384, 8 post-LN layers, 6 heads, feed-forward 1024,
GELU, 512 codes; both classifier-free guidance passes), the all-joint Logits Regularizer (a copy
of the 8 layers, a control encoder of the tokenizer encoder's shape on 36 channels, zero
linears) with the decode of the previous logits that its control signal needs. The weights are
random: no cost depends on them. Frozen modules run with `requires_grad=False`, as the official
code's are.

Run through `benches/pytorch/compare.sh`, or alone:
    benches/pytorch/.venv/bin/python benches/pytorch/bench.py --batch 1 --runs 10
"""

import argparse
import json
import math
import time

import torch
import torch.nn as nn
import torch.nn.functional as F

FRAMES, TOKENS, CODES, CODE_DIM, WIDTH, FEATURES = 196, 49, 512, 512, 512, 263
D_MODEL, LAYERS, HEADS, FF = 384, 8, 6, 1024
TEXT_DIM = 384  # MiniLM's width, as in `maskcontrol bench` (the official CLIP gives 512)


class ResBlock(nn.Module):
    def __init__(self, width, dilation):
        super().__init__()
        self.conv1 = nn.Conv1d(width, width, 3, padding=dilation, dilation=dilation)
        self.conv2 = nn.Conv1d(width, width, 1)

    def forward(self, x):
        return x + self.conv2(F.relu(self.conv1(F.relu(x))))


def resnet(width):
    return nn.Sequential(*[ResBlock(width, d) for d in (9, 3, 1)])


class Decoder(nn.Module):
    def __init__(self):
        super().__init__()
        layers = [nn.Conv1d(CODE_DIM, WIDTH, 3, padding=1), nn.ReLU()]
        for _ in range(2):
            layers += [resnet(WIDTH), nn.Upsample(scale_factor=2, mode="nearest"), nn.Conv1d(WIDTH, WIDTH, 3, padding=1)]
        layers += [nn.Conv1d(WIDTH, WIDTH, 3, padding=1), nn.ReLU(), nn.Conv1d(WIDTH, FEATURES, 3, padding=1)]
        self.net = nn.Sequential(*layers)

    def forward(self, latent):  # [b, n, code_dim] -> [b, 4n, 263]
        return self.net(latent.permute(0, 2, 1)).permute(0, 2, 1)


class Encoder(nn.Module):
    """The tokenizer encoder's shape (the regularizer's control encoder): 196 frames -> 49 tokens."""

    def __init__(self, channels, out):
        super().__init__()
        layers = [nn.Conv1d(channels, WIDTH, 3, padding=1), nn.ReLU()]
        for _ in range(2):
            layers += [nn.Conv1d(WIDTH, WIDTH, 4, stride=2, padding=1), resnet(WIDTH)]
        layers += [nn.Conv1d(WIDTH, out, 3, padding=1)]
        self.net = nn.Sequential(*layers)

    def forward(self, x):  # [b, frames, c] -> [b, frames / 4, out]
        return self.net(x.permute(0, 2, 1)).permute(0, 2, 1)


def recover_from_ric(f):
    """HumanML3D features [b, t, 263] -> joints [b, t, 22, 3] (root turn in closed form)."""
    b, t, _ = f.shape
    shift = lambda x: torch.cat([torch.zeros_like(x[:, :1]), x[:, :-1]], 1)
    a = 2 * shift(f[..., 0:1]).cumsum(1)
    cos, sin = a.cos(), a.sin()
    v = shift(f[..., 1:3])
    vx, vz = v[..., 0:1] * cos - v[..., 1:2] * sin, v[..., 0:1] * sin + v[..., 1:2] * cos
    rx, rz = vx.cumsum(1), vz.cumsum(1)
    root = torch.cat([rx, f[..., 3:4], rz], -1).unsqueeze(2)
    ric = f[..., 4:67].reshape(b, t, 21, 3)
    x, z = ric[..., 0] * cos - ric[..., 2] * sin, ric[..., 0] * sin + ric[..., 2] * cos
    joints = torch.stack([x + rx, ric[..., 1], z + rz], -1)
    return torch.cat([root, joints], 2)


def control_loss(joints, targets, mask):
    m = mask.unsqueeze(-1).float()
    return (((joints - targets) ** 2) * m).sum((1, 2, 3)) / (3 * mask.sum((1, 2))).clamp(min=1)


def layer():
    return nn.TransformerEncoderLayer(D_MODEL, HEADS, FF, dropout=0.0, activation="gelu")


class Transformer(nn.Module):
    """The masked (prefix 1) or residual (prefix 2) transformer: embedding, projection, sinusoidal
    positions, 8 post-LN layers, output head; optionally a ControlNet branch."""

    def __init__(self, prefix, control=False):
        super().__init__()
        self.prefix = prefix
        self.embed = nn.Embedding(CODES + 2, CODE_DIM)
        self.input = nn.Linear(CODE_DIM, D_MODEL)
        self.cond = nn.Linear(TEXT_DIM, D_MODEL)
        self.quant = nn.Linear(6, D_MODEL)
        self.layers = nn.ModuleList([layer() for _ in range(LAYERS)])
        self.head = nn.Sequential(nn.Linear(D_MODEL, D_MODEL), nn.GELU(), nn.LayerNorm(D_MODEL), nn.Linear(D_MODEL, CODES))
        pos = torch.arange(TOKENS + prefix).unsqueeze(1) * torch.exp(torch.arange(0, D_MODEL, 2) * (-math.log(10000.0) / D_MODEL))
        self.register_buffer("pe", torch.stack([pos.sin(), pos.cos()], -1).reshape(TOKENS + prefix, 1, D_MODEL))
        self.control = control
        if control:
            self.encoder = Encoder(36, D_MODEL)
            self.copy = nn.ModuleList([layer() for _ in range(LAYERS)])
            self.zero_first = nn.Linear(D_MODEL, D_MODEL)
            self.zero_mid = nn.ModuleList([nn.Linear(D_MODEL, D_MODEL) for _ in range(LAYERS)])

    def one_pass(self, ids, text, signal):
        x = self.input(self.embed(ids)).permute(1, 0, 2)  # [n, b, d]
        prefix = [self.cond(text).unsqueeze(0)]
        if self.prefix == 2:
            prefix.append(self.quant(F.one_hot(torch.ones(ids.shape[0], dtype=torch.long), 6).float()).unsqueeze(0))
        h = torch.cat(prefix + [x], 0) + self.pe
        if not self.control:
            for l in self.layers:
                h = l(h)
        else:
            c = self.zero_first(self.encoder(signal)).permute(1, 0, 2)
            h = h + torch.cat([torch.zeros_like(h[:1]), c], 0)
            hc, zs = h, []
            for l, z in zip(self.copy, self.zero_mid):
                hc = l(hc)
                zs.append(z(hc))
            for l, z in zip(self.layers, zs):
                h = l(h) + z
        return self.head(h[self.prefix:]).permute(1, 0, 2)

    def guided(self, ids, text, signal=None, scale=4.0):
        cond = self.one_pass(ids, text, signal)
        uncond = self.one_pass(ids, torch.zeros_like(text), signal)
        return uncond + scale * (cond - uncond)


def timed(runs, f):
    f()
    times = []
    for _ in range(runs):
        start = time.perf_counter()
        f()
        times.append(time.perf_counter() - start)
    times.sort()
    n = len(times)
    return {"ms": 1e3 * (times[(n - 1) // 2] + times[n // 2]) / 2, "min_ms": 1e3 * times[0], "max_ms": 1e3 * times[-1], "runs": n}


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--batch", type=int, default=1)
    p.add_argument("--runs", type=int, default=5)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--iterations", type=int, default=10, help="logits-optimisation iterations per timing")
    a = p.parse_args()
    torch.set_num_threads(a.threads)
    torch.manual_seed(0)
    b = a.batch
    frozen = lambda m: m.eval().requires_grad_(False)
    decoder, codebook = frozen(Decoder()), torch.randn(CODES, CODE_DIM) * 0.1
    mmm, residual, regularized = frozen(Transformer(1)), frozen(Transformer(2)), frozen(Transformer(1, control=True))
    text = torch.randn(b, TEXT_DIM)
    ids = torch.full((b, TOKENS), CODES, dtype=torch.long)
    logits = torch.randn(b, TOKENS, CODES)
    mask = torch.zeros(b, FRAMES, 22, dtype=torch.bool)
    mask[:, :, 0] = mask[:, :, 20] = True
    targets = torch.randn(b, FRAMES, 22, 3)
    latent = torch.randn(b, TOKENS, CODE_DIM)
    parts = {}
    with torch.no_grad():
        parts["masked_transformer_pass"] = timed(a.runs, lambda: mmm.guided(ids, text))

        def regularized_pass():
            # The control signal: the joints decoded from the previous logits, then G - P and G.
            joints = recover_from_ric(decoder(F.softmax(logits, -1) @ codebook))
            sel = [0, 10, 11, 15, 20, 21]
            m = mask[:, :, sel].unsqueeze(-1).float()
            g = targets[:, :, sel]
            signal = torch.cat([((g - joints[:, :, sel]) * m).flatten(2), (g * m).flatten(2)], -1)
            return regularized.guided(ids, text, signal)

        parts["masked_transformer_pass_with_regularizer"] = timed(a.runs, regularized_pass)
        parts["residual_transformer_pass"] = timed(a.runs, lambda: residual.guided(ids, text, scale=5.0))
        parts["decoder_forward"] = timed(a.runs, lambda: recover_from_ric(decoder(latent)))

    def iterations():
        x = latent.clone().requires_grad_(True)
        opt = torch.optim.AdamW([x], lr=0.06, betas=(0.5, 0.9), eps=1e-8, weight_decay=1e-6)
        for _ in range(a.iterations):
            loss = control_loss(recover_from_ric(decoder(x)), targets, mask).sum()
            opt.zero_grad()
            loss.backward()
            opt.step()

    t = timed(a.runs, iterations)
    parts["logits_optimization_iteration"] = {k: (v / a.iterations if k != "runs" else v) for k, v in t.items()}
    print(json.dumps({"torch": torch.__version__, "threads": torch.get_num_threads(), "batch": b, "parts": parts}))


if __name__ == "__main__":
    main()
