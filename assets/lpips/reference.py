#!/usr/bin/env python3
"""LPIPS (AlexNet) in PyTorch from the converted weights: the reference the Rust port is tested
against. It rebuilds the test images of `src/metrics/lpips.rs` (a 64×64 checkerboard and its box
blurs) and prints their distances.

Usage: python3 assets/lpips/reference.py   (needs torch and numpy, and fetch.py run first)
"""
import json
import os
import struct

import numpy as np
import torch
import torch.nn.functional as F

HERE = os.path.dirname(os.path.abspath(__file__))
SHIFT = torch.tensor([-0.030, -0.088, -0.188]).view(1, 3, 1, 1)
SCALE = torch.tensor([0.458, 0.448, 0.450]).view(1, 3, 1, 1)
LAYERS = [(11, 4, 2, 3, 64), (5, 1, 2, 64, 192), (3, 1, 1, 192, 384), (3, 1, 1, 384, 256), (3, 1, 1, 256, 256)]


def load(path):
    with open(path, "rb") as f:
        n = struct.unpack("<Q", f.read(8))[0]
        header = json.loads(f.read(n))
        data = f.read()
    header.pop("__metadata__")
    return {k: np.frombuffer(data[v["data_offsets"][0]:v["data_offsets"][1]], "<f4").reshape(v["shape"]) for k, v in header.items()}


def features(w, x):
    x = ((2 * x - 1) - SHIFT) / SCALE
    out = []
    for i, (k, stride, pad, cin, cout) in enumerate(LAYERS):
        if i in (1, 2):
            x = F.max_pool2d(x, 3, 2)
        kernel = torch.from_numpy(w[f"conv{i}.weight"].reshape(k, k, cin, cout).copy()).permute(3, 2, 0, 1)
        x = F.relu(F.conv2d(x, kernel, torch.from_numpy(w[f"conv{i}.bias"].copy()), stride=stride, padding=pad))
        out.append(x)
    return out


def lpips(w, a, b):
    total = 0.0
    for i, (fa, fb) in enumerate(zip(features(w, a), features(w, b))):
        na = fa / (fa.pow(2).sum(1, keepdim=True).sqrt() + 1e-10)
        nb = fb / (fb.pow(2).sum(1, keepdim=True).sqrt() + 1e-10)
        lin = torch.from_numpy(w[f"lin{i}.weight"].copy()).view(1, -1, 1, 1)
        total += ((na - nb).pow(2) * lin).sum(1).mean().item()
    return total


def image(pixels):
    return torch.from_numpy(np.ascontiguousarray(pixels.transpose(2, 0, 1)[None]).astype(np.float32))


def main():
    w = load(os.path.join(HERE, "alexnet.safetensors"))
    n = 64
    y, x = np.mgrid[0:n, 0:n]
    v = (((x // 6) + (y // 6)) % 2).astype(np.float32)
    sharp = np.stack([v, 0.3 + 0.4 * v, 1.0 - v], -1)

    def blur(img, r):
        padded = np.pad(img, ((r, r), (r, r), (0, 0)), mode="edge")
        acc = sum(padded[r + dy:r + dy + n, r + dx:r + dx + n] for dy in range(-r, r + 1) for dx in range(-r, r + 1))
        return acc / (2 * r + 1) ** 2

    for r in (1, 3):
        print(f"blur {r}: {lpips(w, image(sharp), image(blur(sharp, r))):.6f}")


if __name__ == "__main__":
    with torch.no_grad():
        main()
