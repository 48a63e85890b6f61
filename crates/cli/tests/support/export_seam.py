"""Export a trained ecnp depth-2 baseline pipeline as two TorchScript modules, for `ecnp seam eval`.

front.pt  module A: images [N, 3, 32, 32] -> features [N, d] (the seam signal)
tail.pt   block 1 and the head: features [N, d] -> logits [N, 10]
misfit.pt a downstream module that takes 7 features, for the shape error
wide.pt   the tail with its logits returned as [N, 1, 10], for the output-shape error (it once
          scored an accuracy of 853 %)

The layers are PyTorch's own (the reference of tests/pytorch_parity.rs), the weights ecnp's
model.safetensors, loaded by name; every tensor of the file must be used.

Usage: python export_seam.py MODEL_DIR OUT_DIR
"""

import sys
from pathlib import Path

import torch
import torch.nn as nn
from safetensors.torch import load_file

sys.path.insert(0, str(Path(__file__).resolve().parents[3] / "vision" / "tests" / "pytorch"))
from reference import Block, ModuleA  # noqa: E402


class Unflattened(nn.Module):
    """A module whose scores come as [N, 1, classes]: no accuracy can be read off them."""

    def __init__(self, tail):
        super().__init__()
        self.tail = tail

    def forward(self, x):
        return self.tail(x).unsqueeze(1)


class Tail(nn.Module):
    def __init__(self, d):
        super().__init__()
        self.block1, self.head = Block(d), nn.Linear(d, 10)

    def forward(self, x):
        return self.head(self.block1(x))


def load(module, weights, prefix):
    mine = {k[len(prefix):]: v for k, v in weights.items() if k.startswith(prefix)}
    missing, unexpected = module.load_state_dict(mine, strict=False)
    # ecnp keeps no batch counter (its BatchNorm momentum is fixed): nothing else may be missing.
    assert all(k.endswith("num_batches_tracked") for k in missing), missing
    assert not unexpected, unexpected
    return set(prefix + k for k in mine)


def main():
    model, out = Path(sys.argv[1]), Path(sys.argv[2])
    out.mkdir(parents=True, exist_ok=True)
    weights = load_file(str(model / "model.safetensors"))
    d = weights["head.weight"].shape[1]
    front, tail = ModuleA(d).eval(), Tail(d).eval()
    used = load(front, weights, "module_a.") | load(tail, {k: v for k, v in weights.items() if not k.startswith("module_a.")}, "")
    assert used == set(weights), set(weights) - used
    torch.jit.script(front).save(str(out / "front.pt"))
    torch.jit.script(tail).save(str(out / "tail.pt"))
    torch.jit.script(nn.Linear(7, 10)).save(str(out / "misfit.pt"))
    torch.jit.script(Unflattened(tail)).save(str(out / "wide.pt"))


if __name__ == "__main__":
    main()
