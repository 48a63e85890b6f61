"""Print ecnp's throughput beside PyTorch's and their ratio (reads the two JSON lines `make bench` saved)."""
import json
import sys

ours, ref = (json.load(open(p)) for p in sys.argv[1:3])
print(f"{'':24}{'train img/s':>14}{'eval img/s':>14}")
for r in (ours, ref):
    print(f"{r['impl']:24}{r['train_img_per_s']:>14.1f}{r['eval_img_per_s']:>14.1f}")
tr = ours["train_img_per_s"] / ref["train_img_per_s"]
ev = ours["eval_img_per_s"] / ref["eval_img_per_s"]
print(f"{'ratio ecnp / pytorch':24}{tr:>14.3f}{ev:>14.3f}   (target: train >= 0.95)")
