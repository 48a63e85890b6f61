"""The depth-2 pipeline and its training step in PyTorch, timed like `ecnp bench`.

Same model (module A, one block, head; d = 64), same step (cross-entropy, Adam lr 1e-3, batch 256),
same evaluation (batch 1000, no grad), same thread settings (intra-op = all cores unless --threads,
inter-op 1), the same huge-page setting, random CIFAR-shaped data, in the memory format `--memory-format`
names (`channels_last`: the model and the images as `torch.channels_last`). Prints one JSON object.
"""
import argparse
import json
import os
import statistics
import time

# The same allocator setting as `ecnp`, which asks for transparent huge pages unless the
# environment says otherwise (crates/vision/src/compute.rs); libtorch reads it at its first
# allocation, so it is set before torch is imported.
os.environ.setdefault("THP_MEM_ALLOC_ENABLE", "1")

import torch  # noqa: E402
from torch import nn


class Pipeline(nn.Module):
    def __init__(self, d=64, depth=2):
        super().__init__()
        self.module_a = nn.Sequential(
            nn.Conv2d(3, 32, 3, padding=1), nn.BatchNorm2d(32), nn.ReLU(), nn.MaxPool2d(2),
            nn.Conv2d(32, 64, 3, padding=1), nn.BatchNorm2d(64), nn.ReLU(), nn.MaxPool2d(2),
            nn.Conv2d(64, d, 3, padding=1), nn.BatchNorm2d(d), nn.ReLU(),
            nn.AdaptiveAvgPool2d(1), nn.Flatten(),
        )
        self.blocks = nn.ModuleList(
            nn.Sequential(nn.Linear(d, d), nn.BatchNorm1d(d), nn.ReLU()) for _ in range(depth - 1)
        )
        self.head = nn.Linear(d, 10)

    def forward(self, x):
        x = self.module_a(x)
        for b in self.blocks:
            x = b(x)
        return self.head(x)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", type=int, default=os.cpu_count())
    ap.add_argument("--train-steps", type=int, default=30)
    ap.add_argument("--eval-batches", type=int, default=10)
    ap.add_argument("--memory-format", choices=("contiguous", "channels_last"), default="contiguous")
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    torch.set_num_interop_threads(1)
    torch.manual_seed(0)
    net = Pipeline()
    assert sum(p.numel() for p in net.parameters()) == 61_578
    x = torch.randn(256, 3, 32, 32)
    y = torch.randint(0, 10, (256,))
    xe = torch.randn(1000, 3, 32, 32)
    if a.memory_format == "channels_last":
        net = net.to(memory_format=torch.channels_last)
        x, xe = (t.contiguous(memory_format=torch.channels_last) for t in (x, xe))
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)

    def step():
        loss = nn.functional.cross_entropy(net(x), y)
        opt.zero_grad()
        loss.backward()
        opt.step()

    net.train()
    for _ in range(5):
        step()
    t0 = time.perf_counter()
    for _ in range(a.train_steps):
        step()
    train_ips = a.train_steps * 256 / (time.perf_counter() - t0)

    # Where a step's time goes, as `ecnp bench --levers` splits it: the median of each part.
    parts = [[], [], []]
    for _ in range(a.train_steps):
        t0 = time.perf_counter()
        loss = nn.functional.cross_entropy(net(x), y)
        loss.item()
        t1 = time.perf_counter()
        opt.zero_grad()
        loss.backward()
        t2 = time.perf_counter()
        opt.step()
        t3 = time.perf_counter()
        for p, t in zip(parts, (t1 - t0, t2 - t1, t3 - t2)):
            p.append(1e3 * t)
    step_ms = {k: round(statistics.median(p), 2) for k, p in zip(("forward", "backward", "optimiser"), parts)}

    net.eval()
    with torch.no_grad():
        net(xe).sum().item()
        t0 = time.perf_counter()
        for _ in range(a.eval_batches):
            net(xe).sum().item()
        eval_ips = a.eval_batches * 1000 / (time.perf_counter() - t0)
    print(json.dumps({"impl": f"pytorch {torch.__version__}", "threads": a.threads,
                      "huge_pages": os.environ["THP_MEM_ALLOC_ENABLE"], "memory_format": a.memory_format,
                      "train_img_per_s": round(train_ips, 1), "eval_img_per_s": round(eval_ips, 1),
                      "step_ms": step_ms}))


if __name__ == "__main__":
    main()
