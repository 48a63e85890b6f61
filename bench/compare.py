"""Print ecnp's throughput beside PyTorch's over the alternating pairs `make bench` saved.

Reads <dir>/ecnp-<i>.json and <dir>/pytorch-<i>.json (one JSON object each) and prints, per pair and
as median [min, max] over the pairs: the training step's ratio ecnp / PyTorch (target >= 1.05) and
evaluation's (target >= 1.0), and ecnp's epoch throughput (the training loop end to end) as a share of its step's (target >= 95%);
and each training step's achieved GFLOP/s as a fraction of the machine's dense-GEMM rate measured
in the same run (the depth-2 pipeline's and ResNet-18 x0.25's); and, per part of a step (forward and
loss, backward, Adam), ecnp's time over PyTorch's. The header names the memory format of each side.
"""
import json
import statistics
import sys
from pathlib import Path

d = Path(sys.argv[1])
pairs = []
for ours_path in sorted(d.glob("ecnp-*.json")):
    ref_path = d / ours_path.name.replace("ecnp-", "pytorch-")
    pairs.append((json.loads(ours_path.read_text()), json.loads(ref_path.read_text())))
if not pairs:
    sys.exit(f"{d}: no ecnp-<i>.json files; run `make bench`")
print(f"{'pair':>4} {'ecnp train':>11} {'torch train':>12} {'ratio':>7} {'ecnp epoch':>11} {'epoch/step':>11} {'ecnp eval':>10} {'torch eval':>11}")
train, epoch, evals, limit = [], [], [], {"pipeline": [], "resnet": []}
for i, (o, r) in enumerate(pairs, 1):
    # Throughputs under different allocator settings are not comparable (up to 1.6x on one VM).
    if o.get("huge_pages") != r.get("huge_pages"):
        sys.exit(f"pair {i}: ecnp ran with huge pages {o.get('huge_pages')}, PyTorch with {r.get('huge_pages')}; rerun `make bench`")
    t = o["train_img_per_s"] / r["train_img_per_s"]
    e = o["epoch_img_per_s"] / o["train_img_per_s"]
    v = o["eval_img_per_s"] / r["eval_img_per_s"]
    train.append(t), epoch.append(e), evals.append(v)
    if o.get("gemm_gflops"):
        limit["pipeline"].append(o["train_gflops"] / o["gemm_gflops"])
        if o.get("resnet_train_gflops") is not None:
            limit["resnet"].append(o["resnet_train_gflops"] / o["gemm_gflops"])
    print(f"{i:>4} {o['train_img_per_s']:>11.1f} {r['train_img_per_s']:>12.1f} {t:>7.3f} {o['epoch_img_per_s']:>11.1f} {100 * e:>10.1f}% {o['eval_img_per_s']:>10.1f} {r['eval_img_per_s']:>11.1f}")


def summary(xs, pct=False):
    f = (lambda x: f"{100 * x:.1f}%") if pct else (lambda x: f"{x:.3f}")
    return f"{f(statistics.median(xs))} [{f(min(xs))}, {f(max(xs))}]"


# Records before 2026-12-23 carry no memory format: they computed contiguous.
formats = {(o.get("memory_format", "contiguous"), r.get("memory_format", "contiguous")) for o, r in pairs}
if len(formats) != 1:
    sys.exit(f"{d}: the pairs mix memory formats {sorted(formats)}; rerun `make bench`")
ours_format, ref_format = formats.pop()
fmt = ours_format if ours_format == ref_format else f"ecnp {ours_format} against PyTorch {ref_format}"
print(f"{len(pairs)} pairs, {pairs[0][0]['threads']} threads, {pairs[0][0]['device']}, huge pages {pairs[0][0].get('huge_pages')}, memory format {fmt}")
print(f"train step ecnp / pytorch: median {summary(train)}   (target >= 1.05)")
print(f"epoch / step (ecnp):       median {summary(epoch, True)}   (target >= 95%)")
print(f"eval ecnp / pytorch:       median {summary(evals)}   (target >= 1.0)")
# Where the step's time goes on each side (present in records from 2026-12-22 on).
if all("step_ms" in o and "step_ms" in r for o, r in pairs):
    for part in ("forward", "backward", "optimiser"):
        xs = [o["step_ms"][part] / r["step_ms"][part] for o, r in pairs]
        ms = statistics.median(o["step_ms"][part] for o, _ in pairs), statistics.median(r["step_ms"][part] for _, r in pairs)
        print(f"{part:>9} time ecnp / pytorch: median {summary(xs)}   ({ms[0]:.2f} vs {ms[1]:.2f} ms)")
for name, xs in limit.items():
    if xs:
        print(f"{name} train step / dense GEMM: median {summary(xs, True)}")
