"""PyTorch eager reference for photopose's network benches (see scripts/bench-vs-pytorch).

Builds the same network as photopose_net's default ModelConfig at 256x256 RGB (six simple
blocks of widths 16..128, one dense layer, six outputs) and measures, with the same protocol
as crates/net/examples/bench_net.rs:
  - batch-1 latency in eval mode under torch.inference_mode (median of timed calls),
  - training throughput at batch 64 (Adam, LogCosh), images per second,
  - and, channels-last, the batch-1 latency of the network cast to bfloat16.
Prints one JSON object per variant on stdout.
"""
import argparse
import copy
import json
import math
import time

import torch
import torch.nn as nn


class Block(nn.Module):
    def __init__(self, cin, cout):
        super().__init__()
        self.conv = nn.Conv2d(cin, cout, 3, padding=1, bias=False)
        self.bn = nn.BatchNorm2d(cout)

    def forward(self, x):
        return torch.relu(torch.max_pool2d(self.bn(self.conv(x)), 2))


class PoseNet(nn.Module):
    def __init__(self, size=256, channels=3, widths=(16, 32, 48, 64, 96, 128), outputs=6):
        super().__init__()
        blocks, cin = [], channels
        for w in widths:
            blocks.append(Block(cin, w))
            cin = w
        self.blocks = nn.Sequential(*blocks)
        self.dense = nn.Linear(cin * (size >> 6) ** 2, outputs)

    def forward(self, x):
        return self.dense(torch.flatten(self.blocks(x), 1))


def log_cosh(pred, target):
    a = (pred - target).abs()
    return (a + torch.log1p(torch.exp(-2 * a)) - math.log(2)).mean()


def median(xs):
    xs = sorted(xs)
    return xs[len(xs) // 2]


def latency_ms(net, x, args):
    """Median milliseconds of a batch-1 eval call (outputs as float32) after a warm-up."""
    net.eval()
    with torch.inference_mode():
        for _ in range(args.warmup):
            net(x).float()
        times = []
        for _ in range(args.iters):
            t = time.perf_counter()
            net(x).float()
            times.append(time.perf_counter() - t)
    return 1e3 * median(times)


def run(channels_last, args):
    torch.manual_seed(0)
    fmt = torch.channels_last if channels_last else torch.contiguous_format
    net = PoseNet(args.size).to(memory_format=fmt)
    x1 = torch.rand(1, 3, args.size, args.size).contiguous(memory_format=fmt)
    f32_ms = latency_ms(net, x1, args)
    # The same eval network in bfloat16 (latency only), channels-last.
    bf16_ms = latency_ms(copy.deepcopy(net).to(torch.bfloat16), x1.to(torch.bfloat16), args) if channels_last else None
    net.train()
    opt = torch.optim.Adam(net.parameters(), lr=1e-4)
    xb = torch.rand(args.batch, 3, args.size, args.size).contiguous(memory_format=fmt)
    yb = torch.rand(args.batch, 6)

    def step():
        opt.zero_grad(set_to_none=True)
        loss = log_cosh(net(xb), yb)
        loss.backward()
        opt.step()
        return loss.item()

    for _ in range(2):
        step()
    t = time.perf_counter()
    for _ in range(args.train_steps):
        step()
    train_ips = args.batch * args.train_steps / (time.perf_counter() - t)
    rows = []
    if bf16_ms is not None:
        rows.append({"impl": "pytorch", "torch": torch.__version__, "threads": torch.get_num_threads(),
                     "memory_format": "channels_last+bf16", "latency_ms": bf16_ms, "train_images_per_s": None})
    return rows + [{
        "impl": "pytorch",
        "torch": torch.__version__,
        "threads": torch.get_num_threads(),
        "memory_format": "channels_last" if channels_last else "contiguous",
        "latency_ms": f32_ms,
        "train_images_per_s": train_ips,
    }]


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--size", type=int, default=256)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--warmup", type=int, default=10)
    p.add_argument("--iters", type=int, default=50)
    p.add_argument("--batch", type=int, default=64)
    p.add_argument("--train-steps", type=int, default=6)
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    for cl in (False, True):
        for row in run(cl, args):
            print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
