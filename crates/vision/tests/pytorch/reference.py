"""The paper's models in PyTorch itself, as the reference for `tests/pytorch_parity.rs`.

For each case (architecture x condition) this writes `<out>/<case>.safetensors` holding:
  init.<name>    every parameter and BatchNorm buffer as PyTorch's reset_parameters made them,
                 under the parameter names of ecnp's VarStore;
  input.x/y      a fixed batch;
  expect.eval    logits in eval mode from the initial weights;
  expect.train   logits in train mode (batch statistics), same weights;
  expect.loss    the training loss of that forward (cross-entropy, plus the penalty);
  grad.<name>    every parameter's gradient of that loss;
  after.<name>   every parameter and buffer after one Adam step (lr 1e-3) on that loss;
and `<out>/schedule.safetensors`: CosineAnnealingLR's learning rate per epoch and per step, and
`<out>/steps-<case>.safetensors`: several training steps as ecnp's loop takes them (a new batch
each, a changing learning rate, clip_grad_norm_, Adam), with the batches, the losses, the total
gradient norms before clipping, and per step i the state before it (step<i>.state.<name>), the
gradients before and after clipping (step<i>.grad.<name>, step<i>.clipped.<name>), and every
tensor after the last step (after.<name>). Cases named `*-channels_last-*` are the same models
computed channels-last (`model.to(memory_format=torch.channels_last)`, channels-last images); their
files hold values in the usual row-major layout, as every other file does.
The Rust test starts ecnp's models from PyTorch's tensors and compares each stage from the same
state: the forward and the gradients at PyTorch's weights (a reduction's rounding apart), and
ecnp's clipping and Adam fed PyTorch's own gradients (element-wise arithmetic apart), so that no
comparison follows a trajectory that rounding can take apart. The operators below are written out from the paper's definitions, independently of ecnp.

Usage: python reference.py OUT_DIR
"""

import sys
from pathlib import Path

import torch
import torch.nn as nn
import torch.nn.functional as F
from safetensors.torch import save_file

FLOOR = 1e-8  # the paper's clamp on E(y)


def energy(x):
    return x.flatten(1).square().sum(1)


def per_sample(s, like):
    return s.view(-1, *([1] * (like.dim() - 1)))


def budget(x, e0):
    return x * per_sample(torch.sqrt(e0 / energy(x).clamp_min(FLOOR)), x)


def rescale_to(y, target):
    return y * per_sample(torch.sqrt(target / energy(y).clamp_min(FLOOR)), y)


def conserve(x_in, y):
    return rescale_to(y, energy(x_in))


def slots(x):
    return x[0].numel()


def budget_density(x, rho0):
    return budget(x, rho0 * slots(x))


def conserve_density(x_in, y):
    return rescale_to(y, energy(x_in) * (slots(y) / slots(x_in)))


class ModuleA(nn.Module):
    def __init__(self, d):
        super().__init__()
        self.conv1, self.bn1 = nn.Conv2d(3, 32, 3, padding=1), nn.BatchNorm2d(32)
        self.conv2, self.bn2 = nn.Conv2d(32, 64, 3, padding=1), nn.BatchNorm2d(64)
        self.conv3, self.bn3 = nn.Conv2d(64, d, 3, padding=1), nn.BatchNorm2d(d)

    def forward(self, x):
        x = F.max_pool2d(F.relu(self.bn1(self.conv1(x))), 2)
        x = F.max_pool2d(F.relu(self.bn2(self.conv2(x))), 2)
        return F.adaptive_avg_pool2d(F.relu(self.bn3(self.conv3(x))), 1).flatten(1)


class Block(nn.Module):
    def __init__(self, d):
        super().__init__()
        self.linear, self.bn = nn.Linear(d, d), nn.BatchNorm1d(d)

    def forward(self, x):
        return F.relu(self.bn(self.linear(x)))


# The controls as a PyTorch user writes them: a norm module at every boundary (after module A and
# after each block), PyTorch's own RMSNorm / LayerNorm over the d features, with or without
# their affine (RMSNorm's gain; LayerNorm's weight and bias), at PyTorch's default eps.
NORMS = {
    "rmsnorm": lambda d: nn.RMSNorm(d, elementwise_affine=False),
    "layernorm": lambda d: nn.LayerNorm(d, elementwise_affine=False),
    "rmsnorm_affine": lambda d: nn.RMSNorm(d),
    "layernorm_affine": lambda d: nn.LayerNorm(d),
}


class Pipeline(nn.Module):
    """Paper section 3.1 with Algorithm 1 (no noise), or a norm control at every boundary: returns
    logits and the boundary activations."""

    def __init__(self, depth, d, condition, e0):
        super().__init__()
        self.module_a = ModuleA(d)
        for k in range(1, depth):
            self.add_module(f"block{k}", Block(d))
        self.depth, self.head = depth, nn.Linear(d, 10)
        self.condition, self.e0 = condition, e0
        if condition in NORMS:
            for k in range(depth):
                self.add_module(f"norm{k}", NORMS[condition](d))
            # PyTorch starts an affine at weight 1 and bias 0, where the forward cannot tell
            # whether it is applied: move them off it (after every other draw), so it must be.
            with torch.no_grad():
                for name, p in self.named_parameters():
                    if name.startswith("norm"):
                        p.normal_(1.0 if name.endswith("weight") else 0.0, 0.3)

    def boundary(self, k, x_prev, y):
        if self.condition == "conservation":
            return budget(y, self.e0) if k == 0 else conserve(x_prev, y)
        if self.condition in NORMS:
            return getattr(self, f"norm{k}")(y)
        return y

    def forward(self, images):
        x = self.boundary(0, None, self.module_a(images))
        boundaries = [x]
        for k in range(1, self.depth):
            x = self.boundary(k, x, getattr(self, f"block{k}")(x))
            boundaries.append(x)
        return self.head(x), boundaries


class ConvNorm(nn.Module):
    def __init__(self, i, o, k, stride, bn):
        super().__init__()
        self.conv = nn.Conv2d(i, o, k, stride=stride, padding=k // 2, bias=not bn)
        self.bn = nn.BatchNorm2d(o) if bn else None

    def forward(self, x):
        y = self.conv(x)
        return self.bn(y) if self.bn is not None else y


class BasicBlock(nn.Module):
    def __init__(self, i, o, stride, bn):
        super().__init__()
        self.a, self.b = ConvNorm(i, o, 3, stride, bn), ConvNorm(o, o, 3, 1, bn)
        self.shortcut = ConvNorm(i, o, 1, stride, bn) if stride != 1 or i != o else None

    def forward(self, x):
        s = self.shortcut(x) if self.shortcut is not None else x
        return F.relu(self.b(F.relu(self.a(x))) + s)


class Stage(nn.Module):
    def __init__(self, i, o, stride, bn):
        super().__init__()
        self.block1, self.block2 = BasicBlock(i, o, stride, bn), BasicBlock(o, o, 1, bn)

    def forward(self, x):
        return self.block2(self.block1(x))


class Resnet18(nn.Module):
    """CIFAR-ResNet-18 from plain layers; density conservation at the three stage boundaries."""

    def __init__(self, bn, width, condition, rho0):
        super().__init__()
        w = [max(1, round(c * width)) for c in (64, 128, 256, 512)]
        self.stem = ConvNorm(3, w[0], 3, 1, bn)
        inp = w[0]
        for s, o in enumerate(w):
            self.add_module(f"stage{s + 1}", Stage(inp, o, 1 if s == 0 else 2, bn))
            inp = o
        self.head = nn.Linear(w[3], 10)
        self.condition, self.rho0 = condition, rho0

    def forward(self, images):
        cons = self.condition == "conservation"
        x = F.relu(self.stem(images))
        if cons:
            x = budget_density(x, self.rho0)
        y = self.stage1(x)
        x = conserve_density(x, y) if cons else y
        boundaries = []
        for s in (2, 3, 4):
            boundaries.append(x)
            y = getattr(self, f"stage{s}")(x)
            x = conserve_density(x, y) if cons and s < 4 else y
        return self.head(F.adaptive_avg_pool2d(x, 1).flatten(1)), boundaries


class VitBlock(nn.Module):
    """Pre-LN transformer block (or the same without its LayerNorms)."""

    def __init__(self, w, heads, ratio, ln):
        super().__init__()
        self.ln1 = nn.LayerNorm(w) if ln else None
        self.qkv, self.proj = nn.Linear(w, 3 * w), nn.Linear(w, w)
        self.ln2 = nn.LayerNorm(w) if ln else None
        self.fc1, self.fc2 = nn.Linear(w, ratio * w), nn.Linear(ratio * w, w)
        self.heads = heads

    def forward(self, x):
        n, t, w = x.shape
        h = self.ln1(x) if self.ln1 is not None else x
        q, k, v = self.qkv(h).view(n, t, 3, self.heads, w // self.heads).permute(2, 0, 3, 1, 4)
        x = x + self.proj(F.scaled_dot_product_attention(q, k, v).transpose(1, 2).reshape(n, t, w))
        h = self.ln2(x) if self.ln2 is not None else x
        return x + self.fc2(F.gelu(self.fc1(h)))


class Vit(nn.Module):
    """The issue's small vision transformer: 4x4 patches, a class token, learned positions, pre-LN
    blocks (or none), the head on the class token; returns logits and the residual stream after the
    embedding and after each block."""

    def __init__(self, ln, w=128, depth=6, heads=4, ratio=2, patch=4):
        super().__init__()
        self.embed = nn.Conv2d(3, w, patch, stride=patch)
        self.cls = nn.Parameter(torch.zeros(1, 1, w))
        self.pos = nn.Parameter(torch.zeros(1, (32 // patch) ** 2 + 1, w))
        nn.init.normal_(self.cls, std=0.02)
        nn.init.normal_(self.pos, std=0.02)
        for k in range(depth):
            self.add_module(f"block{k}", VitBlock(w, heads, ratio, ln))
        self.depth, self.ln, self.head = depth, (nn.LayerNorm(w) if ln else None), nn.Linear(w, 10)
        # LayerNorms start at (1, 0), where the forward cannot tell whether they are applied.
        with torch.no_grad():
            for name, p in self.named_parameters():
                if ".ln" in name or name.startswith("ln."):
                    p.normal_(1.0 if name.endswith("weight") else 0.0, 0.3)

    def forward(self, images):
        x = self.embed(images).flatten(2).transpose(1, 2)
        x = torch.cat([self.cls.expand(len(x), -1, -1), x], 1) + self.pos
        boundaries = [x]
        for k in range(self.depth):
            x = getattr(self, f"block{k}")(x)
            boundaries.append(x)
        h = self.ln(x) if self.ln is not None else x
        return self.head(h[:, 0]), boundaries


def state(model):
    return {k: v.detach().clone().contiguous() for k, v in model.state_dict().items() if not k.endswith("num_batches_tracked")}


def training_loss(model, x, y, lam, reduction):
    """Train-mode logits and the loss: cross-entropy, plus lam times every boundary's per-sample
    energies reduced over the batch (mean or sum)."""
    logits, boundaries = model(x)
    loss = F.cross_entropy(logits, y)
    for b in boundaries if lam else []:
        e = energy(b)
        loss = loss + lam * (e.mean() if reduction == "batch_mean" else e.sum())
    return logits, loss


def channels_last(model, x):
    """The model's 4-d weights and the images laid out channels-last, as a PyTorch user does:
    every activation after them keeps the layout."""
    return model.to(memory_format=torch.channels_last), x.contiguous(memory_format=torch.channels_last)


def grads(model):
    return {k: p.grad.detach().clone().contiguous() for k, p in model.named_parameters()}


def case(name, model, lam, reduction, out, batch, memory_format="contiguous"):
    torch.manual_seed(1234)
    x = torch.randn(batch, 3, 32, 32)
    y = torch.arange(batch) % 10
    xin = x
    if memory_format == "channels_last":
        model, xin = channels_last(model, x)
    tensors = {f"init.{k}": v for k, v in state(model).items()}
    model.eval()
    with torch.no_grad():
        eval_logits, _ = model(xin)
    model.train()
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    logits, loss = training_loss(model, xin, y, lam, reduction)
    opt.zero_grad()
    loss.backward()
    tensors.update({f"grad.{k}": g for k, g in grads(model).items()})
    opt.step()
    tensors.update({f"after.{k}": v for k, v in state(model).items()})
    tensors.update({"input.x": x, "input.y": y, "expect.eval": eval_logits.contiguous(), "expect.train": logits.detach().contiguous(), "expect.loss": loss.detach().reshape(1)})
    save_file(tensors, str(out / f"{name}.safetensors"))


def steps_case(name, model, lam, reduction, out, batch, lrs=(1e-3, 7.5e-4, 5e-4, 2.5e-4), max_norm=1.0, memory_format="contiguous", weight_decay=0.0):
    torch.manual_seed(99)
    if memory_format == "channels_last":
        model, _ = channels_last(model, torch.zeros(1, 3, 1, 1))
    tensors = {f"init.{k}": v for k, v in state(model).items()}
    model.train()
    # AdamW (decoupled weight decay) where a weight decay is given: Experiment 8's optimizer.
    if weight_decay:
        opt = torch.optim.AdamW(model.parameters(), lr=lrs[0], weight_decay=weight_decay)
    else:
        opt = torch.optim.Adam(model.parameters(), lr=lrs[0])
    losses, norms = [], []
    for i, lr in enumerate(lrs):
        x = torch.randn(batch, 3, 32, 32)
        y = torch.randint(0, 10, (batch,))
        tensors.update({f"input.x{i}": x, f"input.y{i}": y})
        for g in opt.param_groups:
            g["lr"] = lr
        tensors.update({f"step{i}.state.{k}": v for k, v in state(model).items()})
        xin = x.contiguous(memory_format=torch.channels_last) if memory_format == "channels_last" else x
        _, loss = training_loss(model, xin, y, lam, reduction)
        opt.zero_grad()
        loss.backward()
        tensors.update({f"step{i}.grad.{k}": g for k, g in grads(model).items()})
        norms.append(float(torch.nn.utils.clip_grad_norm_(model.parameters(), max_norm)))
        tensors.update({f"step{i}.clipped.{k}": g for k, g in grads(model).items()})
        opt.step()
        losses.append(float(loss))
    tensors.update({f"after.{k}": v for k, v in state(model).items()})
    tensors.update({"expect.losses": torch.tensor(losses, dtype=torch.float64), "expect.norms": torch.tensor(norms, dtype=torch.float64),
                    "lrs": torch.tensor(lrs, dtype=torch.float64), "max_norm": torch.tensor([max_norm], dtype=torch.float64),
                    "weight_decay": torch.tensor([weight_decay], dtype=torch.float64)})
    save_file(tensors, str(out / f"steps-{name}.safetensors"))


def schedules(out, epochs=30, steps=196, lr=1e-3):
    """The learning rate CosineAnnealingLR gives, stepped once per epoch (T_max = epochs) and once per
    step (T_max = epochs * steps): what each epoch / step trains with."""
    def run(t_max, n):
        p = torch.nn.Parameter(torch.zeros(1))
        opt = torch.optim.Adam([p], lr=lr)
        sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=t_max)
        lrs = []
        for _ in range(n):
            lrs.append(opt.param_groups[0]["lr"])
            opt.step()
            sched.step()
        return torch.tensor(lrs, dtype=torch.float64)

    save_file({"per_epoch": run(epochs, epochs), "per_step": run(epochs * steps, epochs * steps)}, str(out / "schedule.safetensors"))


def main():
    out = Path(sys.argv[1])
    out.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(1)
    schedules(out)
    for cond, lam, red in [("baseline", 0.0, ""), ("penalty", 1e-3, "batch_mean"), ("penalty", 1e-3, "batch_sum"), ("conservation", 0.0, "")] + [(n, 0.0, "") for n in NORMS]:
        torch.manual_seed(7)
        name = f"pipeline-{cond}{'-' + red if red else ''}"
        case(name, Pipeline(3, 64, cond, 64.0), lam, red, out, 16)
    for bn in (True, False):
        for cond, lam, red in [("baseline", 0.0, ""), ("penalty", 1e-5, "batch_mean"), ("conservation", 0.0, "")]:
            torch.manual_seed(8)
            name = f"resnet18-{'bn' if bn else 'none'}-{cond}{'-' + red if red else ''}"
            case(name, Resnet18(bn, 0.25, cond, 1.0), lam, red, out, 8)
    for cond, lam, red in [("baseline", 0.0, ""), ("penalty", 1e-3, "batch_sum"), ("conservation", 0.0, "")]:
        torch.manual_seed(9)
        steps_case(f"pipeline-{cond}", Pipeline(2, 64, cond, 64.0), lam, red, out, 32)
    torch.manual_seed(10)
    steps_case("resnet18-bn-baseline", Resnet18(True, 0.25, "baseline", 1.0), 0.0, "", out, 8)
    # The keyed memory format: the same models computed channels-last (PyTorch's
    # `torch.channels_last`), against which ecnp's `memory_format = "channels_last"` is checked.
    torch.manual_seed(7)
    case("pipeline-channels_last-conservation", Pipeline(3, 64, "conservation", 64.0), 0.0, "", out, 16, "channels_last")
    torch.manual_seed(9)
    steps_case("pipeline-channels_last-baseline", Pipeline(2, 64, "baseline", 64.0), 0.0, "", out, 32, memory_format="channels_last")
    for bn in (True, False):
        torch.manual_seed(8)
        case(f"resnet18-{'bn' if bn else 'none'}-channels_last-conservation", Resnet18(bn, 0.25, "conservation", 1.0), 0.0, "", out, 8, "channels_last")
    for ln in (True, False):
        torch.manual_seed(11)
        case(f"vit-{'preln' if ln else 'noln'}-baseline", Vit(ln), 0.0, "", out, 8)
    # Experiment 8's training step: AdamW on a narrow transformer, clipped as the others.
    torch.manual_seed(12)
    steps_case("vit-preln-adamw", Vit(True, w=32, depth=2, heads=2), 0.0, "", out, 8, weight_decay=0.05)
    print(f"wrote {len(list(out.glob('*.safetensors')))} cases to {out}")


if __name__ == "__main__":
    main()
