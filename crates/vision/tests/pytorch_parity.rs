//! ecnp's models against PyTorch itself (the paper's harness).
//!
//! `tests/pytorch/reference.py` builds the same architectures in PyTorch (from the paper's text,
//! not from ecnp), runs a fixed batch through them and one Adam step, and writes everything as
//! safetensors. Here ecnp's models take PyTorch's initial weights and must give the same logits in
//! eval and train mode, the same loss and, after ecnp's Adam step, the same weights and BatchNorm
//! statistics: architecture, BN semantics, pooling, the operators, the penalty's reduction and
//! their gradients all agree. Several steps of ecnp's training step (new batches, a changing
//! learning rate, gradient clipping, Adam's moments) follow PyTorch's too. A further test checks that ecnp's own PyTorch-scheme initialisation
//! follows PyTorch's formulas layer by layer.
//!
//! The reference needs the project's venv (`make test` sets `VIRTUAL_ENV`; else `./.venv`).

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::Command;

use ecnp_vision::model::{Arch, Condition, InitScheme, Norm, PenaltyReduction, PipelineConfig, ResnetConfig};
use ecnp_vision::optim::Adam;
use ecnp_vision::train::{self, Schedule};
use tch::nn;
use tch::{Device, Kind, Tensor};

fn python() -> PathBuf {
    let venv = std::env::var_os("VIRTUAL_ENV").map(PathBuf::from).unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../../.venv"));
    let py = venv.join("bin/python");
    assert!(py.is_file(), "{} not found: run `make setup` (it creates the torch venv) or set VIRTUAL_ENV", py.display());
    py
}

/// Run the reference once per test binary; returns the folder of its files.
fn reference() -> &'static Path {
    static DIR: std::sync::OnceLock<tempfile::TempDir> = std::sync::OnceLock::new();
    DIR.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/pytorch/reference.py");
        let out = Command::new(python()).arg(&script).arg(dir.path()).output().expect("python runs");
        assert!(out.status.success(), "{} failed:\n{}", script.display(), String::from_utf8_lossy(&out.stderr));
        dir
    })
    .path()
}

fn read(case: &str) -> HashMap<String, Tensor> {
    let path = reference().join(format!("{case}.safetensors"));
    Tensor::read_safetensors(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display())).into_iter().collect()
}

/// `|a − b| ≤ tol·(1 + |b|)` everywhere; returns the worst excess for the message.
fn assert_close(what: &str, a: &Tensor, b: &Tensor, tol: f64) {
    assert_eq!(a.size(), b.size(), "{what}: shapes");
    let (a, b) = (a.to_kind(Kind::Double), b.to_kind(Kind::Double));
    let err = ((&a - &b).abs() - (b.abs() + 1.0) * tol).max().double_value(&[]);
    let worst = (&a - &b).abs().max().double_value(&[]);
    assert!(err <= 0.0, "{what}: differs from PyTorch by up to {worst:e} (tolerance {tol:e}·(1 + |x|))");
}

/// A fresh `arch` holding PyTorch's initial weights from `t`.
fn from_pytorch(case: &str, t: &HashMap<String, Tensor>, arch: Arch) -> (nn::VarStore, Box<dyn ecnp_vision::model::BoundaryNet>) {
    let vs = nn::VarStore::new(Device::Cpu);
    let net = arch.init(&vs.root(), InitScheme::Pytorch);
    let vars = vs.variables();
    // Every variable of ours has PyTorch's value, and PyTorch has nothing we lack.
    let init: Vec<&String> = t.keys().filter(|k| k.starts_with("init.")).collect();
    assert_eq!(init.len(), vars.len(), "{case}: PyTorch has {} tensors, ecnp {}", init.len(), vars.len());
    tch::no_grad(|| {
        for (name, v) in &vars {
            let src = t.get(&format!("init.{name}")).unwrap_or_else(|| panic!("{case}: PyTorch has no {name}"));
            let mut v = v.shallow_clone();
            v.copy_(src);
        }
    });
    (vs, net)
}

/// A bias that feeds a train-mode BatchNorm has an exact gradient of zero (BN subtracts the batch
/// mean), so both libraries compute rounding noise there, and Adam's normalised step turns noise
/// into a move of up to lr in either direction. Those biases are checked for a bounded move only.
fn feeds_bn(name: &str) -> bool {
    name.ends_with(".bias") && (name.starts_with("module_a.conv") || name.contains(".linear."))
}

fn check_case(case: &str, arch: Arch, condition: Condition) {
    let t = read(case);
    let (vs, net) = from_pytorch(case, &t, arch);
    let vars = vs.variables();
    let (x, y) = (&t["input.x"], &t["input.y"].to_kind(Kind::Int64));
    let eval = tch::no_grad(|| net.forward(x, &condition, false).unwrap().logits);
    assert_close(&format!("{case}: eval logits"), &eval, &t["expect.eval"], 1e-5);

    let mut opt = Adam::new(&vs, 1e-3);
    let (loss, logits) = train::loss(net.as_ref(), &condition, x, y).unwrap();
    assert_close(&format!("{case}: train logits"), &logits, &t["expect.train"], 1e-5);
    assert_close(&format!("{case}: loss"), &loss.reshape([1]), &t["expect.loss"], 1e-5);
    opt.zero_grad();
    loss.backward();
    // The biases that feed BatchNorm: a vanishing gradient here, and a move of at most lr on both sides.
    for (name, v) in vars.iter().filter(|(n, _)| feeds_bn(n)) {
        // Compared with the gradient of the layer's own weight, which is of order 1e-2 here.
        let g = v.grad().abs().max().double_value(&[]);
        let w = vars[&name.replace(".bias", ".weight")].grad().abs().max().double_value(&[]);
        assert!(g < 1e-4 * w, "{case}: {name} feeds BatchNorm, its gradient should vanish, got {g:e} (weight's {w:e})");
    }
    opt.step();
    let lr = 1e-3;
    for (name, v) in vs.variables() {
        let want = &t[&format!("after.{name}")];
        if feeds_bn(&name) {
            let init = &t[&format!("init.{name}")];
            for (side, moved) in [("ecnp", &v), ("PyTorch", want)] {
                let step = (moved - init).abs().max().double_value(&[]);
                assert!(step <= lr * 1.001, "{case}: {name} moved {step:e} in {side}'s Adam step, more than lr");
            }
        } else {
            assert_close(&format!("{case}: {name} after one Adam step"), &v, want, 1e-4);
        }
    }
}

/// Which optimizer takes the steps in [`run_steps`].
#[derive(Clone, Copy)]
enum Stepper {
    /// ecnp's own (`ecnp_vision::optim::Adam`, the trainer's).
    Ecnp,
    /// libtorch's C++ `torch::optim::Adam` through tch (the trainer's before its state was ours).
    Libtorch,
}

/// Several training steps as `train::train` takes them (loss, backward, clip, Adam at the step's
/// learning rate) on the reference's batches, from PyTorch's initial weights. Returns the
/// variables after the last step, and each step's loss and gradient norm before clipping.
fn run_steps(case: &str, t: &HashMap<String, Tensor>, arch: Arch, condition: Condition, stepper: Stepper) -> (HashMap<String, Tensor>, Vec<(f64, f64)>) {
    let (vs, net) = from_pytorch(case, t, arch);
    let lrs = Vec::<f64>::try_from(&t["lrs"]).unwrap();
    let max_norm = t["max_norm"].double_value(&[0]);
    let mut opt = Adam::new(&vs, lrs[0]);
    let mut libtorch = nn::OptimizerConfig::build(nn::Adam::default(), &vs, lrs[0]).unwrap();
    let mut seen = vec![];
    for (i, lr) in lrs.iter().enumerate() {
        opt.set_lr(*lr);
        libtorch.set_lr(*lr);
        let (x, y) = (&t[&format!("input.x{i}")], &t[&format!("input.y{i}")].to_kind(Kind::Int64));
        let (loss, _) = train::loss(net.as_ref(), &condition, x, y).unwrap();
        opt.zero_grad();
        loss.backward();
        // ecnp's clipping for both: the optimizers differ only in their step.
        let norm = opt.clip_grad_norm(max_norm);
        match stepper {
            Stepper::Ecnp => opt.step(),
            Stepper::Libtorch => libtorch.step(),
        }
        seen.push((loss.double_value(&[]), norm));
    }
    (vs.variables(), seen)
}

/// The running mean of a BatchNorm behind a noisy bias ([`feeds_bn`]) averages that bias too.
fn behind_noisy_bias(name: &str) -> bool {
    name.ends_with(".running_mean") && feeds_bn(&name.replace(".bn", ".conv").replace(".running_mean", ".bias"))
        || name.ends_with(".bn.running_mean") && feeds_bn(&name.replace(".bn.running_mean", ".linear.bias"))
}

/// Compare the variables `got` after the steps with `want` (from the same initial weights `init`):
/// to `tol` where the gradients are well defined (`tol = 0`: each tensor's update within 1% of the
/// reference's, in norm); the noisy biases by a move of at most Σ lr on
/// both sides; the running means behind them within 2·Σ lr (the two biases part by at most that,
/// and a running mean takes a share of it).
fn compare_after(what: &str, got: &HashMap<String, Tensor>, want: &HashMap<String, Tensor>, init: &HashMap<String, Tensor>, lr_sum: f64, tol: f64) {
    assert_eq!(got.len(), want.len(), "{what}: variable counts");
    for (name, v) in got {
        let w = &want[name];
        if behind_noisy_bias(name) {
            let worst = (v - w).abs().max().double_value(&[]);
            assert!(worst <= 2.0 * lr_sum, "{what}: {name} differs by {worst:e}, more than the noisy bias before it explains");
        } else if feeds_bn(name) {
            for moved in [v, w] {
                let step = (moved - &init[name]).abs().max().double_value(&[]);
                assert!(step <= lr_sum * 1.001, "{what}: {name} moved {step:e}, more than the sum of the learning rates");
            }
        } else if tol > 0.0 {
            assert_close(&format!("{what}: {name}"), v, w, tol);
        } else {
            // The update as a whole: ‖Δ − Δ_ref‖ ≤ 1% of ‖Δ_ref‖, tensor by tensor.
            let (d, dw) = (v - &init[name], w - &init[name]);
            let (err, size) = ((&d - &dw).norm().double_value(&[]), dw.norm().double_value(&[]));
            assert!(err <= 0.01 * size + 1e-12, "{what}: {name}'s update differs by {err:e}, {:.2}% of its norm {size:e}", 100.0 * err / size);
        }
    }
}

/// ecnp's training steps against PyTorch's `clip_grad_norm_` and `torch.optim.Adam` over the
/// reference's steps, and against libtorch's own Adam.
fn check_steps(case: &str, arch: Arch, condition: Condition, against_pytorch: Option<f64>) {
    let t = read(&format!("steps-{case}"));
    let lrs = Vec::<f64>::try_from(&t["lrs"]).unwrap();
    let lr_sum: f64 = lrs.iter().sum();
    let init: HashMap<String, Tensor> = t.iter().filter_map(|(k, v)| k.strip_prefix("init.").map(|n| (n.to_string(), v.shallow_clone()))).collect();
    let (ours, seen) = run_steps(case, &t, arch, condition, Stepper::Ecnp);
    // The same gradients through libtorch's Adam: the two optimizers agree to rounding.
    let (theirs, seen_libtorch) = run_steps(case, &t, arch, condition, Stepper::Libtorch);
    for (i, ((l, n), (lt, nt))) in seen.iter().zip(&seen_libtorch).enumerate() {
        assert!((l - lt).abs() <= 1e-6 * (1.0 + lt.abs()) && (n - nt).abs() <= 1e-5 * nt, "{case}: step {i}: ecnp's Adam {l}, {n} vs libtorch's {lt}, {nt}");
    }
    compare_after(&format!("{case} (ecnp's Adam vs libtorch's)"), &ours, &theirs, &init, lr_sum, 1e-5);
    let Some(tol) = against_pytorch else { return };
    let losses = Vec::<f64>::try_from(&t["expect.losses"]).unwrap();
    let norms = Vec::<f64>::try_from(&t["expect.norms"]).unwrap();
    let max_norm = t["max_norm"].double_value(&[0]);
    assert!(norms.iter().any(|n| *n > max_norm), "{case}: the reference should clip at least once");
    for (i, (l, n)) in seen.iter().enumerate() {
        assert!((l - losses[i]).abs() <= 1e-4 * (1.0 + losses[i].abs()), "{case}: step {i} loss {l} vs PyTorch's {}", losses[i]);
        assert!((n - norms[i]).abs() <= 1e-3 * norms[i], "{case}: step {i} gradient norm {n} vs PyTorch's {}", norms[i]);
    }
    let want: HashMap<String, Tensor> = t.iter().filter_map(|(k, v)| k.strip_prefix("after.").map(|n| (n.to_string(), v.shallow_clone()))).collect();
    compare_after(&format!("{case} (ecnp vs PyTorch after {} steps)", lrs.len()), &ours, &want, &init, lr_sum, tol);
}

#[test]
fn training_steps_with_clipping_match_pytorchs_adam() {
    let arch = Arch::Pipeline(PipelineConfig { depth: 2, d: 64, gate_hidden: None });
    check_steps("pipeline-baseline", arch, Condition::Baseline, Some(1e-4));
    check_steps("pipeline-conservation", arch, Condition::Conservation { e0: 64.0 }, Some(1e-4));
    // A batch of 8 through ResNet-18's 20 BatchNorms leaves a few weights with gradients near their
    // rounding, which Adam's sign-like early steps move ±lr by chance (worst element 3.4e-4 after
    // 4 steps, of moves up to 2.5e-3): here each tensor's update is compared as a whole.
    let resnet = Arch::Resnet18(ResnetConfig { norm: Norm::Bn, width: 0.25 });
    check_steps("resnet18-bn-baseline", resnet, Condition::Baseline, Some(0.0));
    // The batch-summed penalty makes a few weights' gradients so small against their rounding that
    // Adam's first, sign-like step moves them ±lr by chance; from step 2 on, ecnp and PyTorch part
    // by ~6e-5 in the loss, and libtorch's own Adam parts from PyTorch identically. Its first step is
    // checked against PyTorch in `pipeline_matches_pytorch_in_every_condition`; here, against
    // libtorch's Adam.
    check_steps("pipeline-penalty", arch, Condition::Penalty { lambda: 1e-3, reduction: PenaltyReduction::BatchSum }, None);
}

#[test]
fn pipeline_matches_pytorch_in_every_condition() {
    let arch = Arch::Pipeline(PipelineConfig { depth: 3, d: 64, gate_hidden: None });
    let penalty = |reduction| Condition::Penalty { lambda: 1e-3, reduction };
    for (case, cond) in [
        ("pipeline-baseline", Condition::Baseline),
        ("pipeline-penalty-batch_mean", penalty(PenaltyReduction::BatchMean)),
        ("pipeline-penalty-batch_sum", penalty(PenaltyReduction::BatchSum)),
        ("pipeline-conservation", Condition::Conservation { e0: 64.0 }),
    ] {
        check_case(case, arch, cond);
    }
}

#[test]
fn resnet18_matches_pytorch_with_and_without_bn() {
    for (norm, tag) in [(Norm::Bn, "bn"), (Norm::None, "none")] {
        let arch = Arch::Resnet18(ResnetConfig { norm, width: 0.25 });
        for (cond, c) in [
            ("baseline", Condition::Baseline),
            ("penalty-batch_mean", Condition::Penalty { lambda: 1e-5, reduction: PenaltyReduction::BatchMean }),
            ("conservation", Condition::Conservation { e0: 1.0 }),
        ] {
            check_case(&format!("resnet18-{tag}-{cond}"), arch, c);
        }
    }
}

#[test]
fn cosine_schedules_match_pytorchs_cosine_annealing_lr() {
    // 30 epochs of 196 steps (50,000 images at batch 256), lr 1e-3, as Experiment 1.
    let t = read("schedule");
    let (epochs, steps, base) = (30, 196, 1e-3);
    let per_epoch = Vec::<f64>::try_from(&t["per_epoch"]).unwrap();
    let per_step = Vec::<f64>::try_from(&t["per_step"]).unwrap();
    assert_eq!((per_epoch.len(), per_step.len()), (epochs, epochs * steps));
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-9 * base;
    for (e, want) in per_epoch.iter().enumerate() {
        for s in [0, steps - 1] {
            let got = Schedule::CosinePerEpoch.lr(base, e, epochs, s, steps);
            assert!(close(got, *want), "epoch {e} step {s}: {got} vs PyTorch's {want}");
        }
    }
    for (i, want) in per_step.iter().enumerate() {
        let got = Schedule::CosinePerStep.lr(base, i / steps, epochs, i % steps, steps);
        assert!(close(got, *want), "step {i}: {got} vs PyTorch's {want}");
    }
}

/// fan_in of a conv or linear weight `[out, in, k…]`.
fn fan_in(shape: &[i64]) -> i64 {
    shape[1..].iter().product()
}

#[test]
fn pytorch_scheme_follows_pytorch_formulas_layer_by_layer() {
    let archs = [
        Arch::Pipeline(PipelineConfig { depth: 5, d: 64, gate_hidden: Some(192) }),
        Arch::Resnet18(ResnetConfig { norm: Norm::Bn, width: 1.0 }),
        Arch::Resnet18(ResnetConfig { norm: Norm::None, width: 0.5 }),
    ];
    for arch in archs {
        tch::manual_seed(11);
        let vs = nn::VarStore::new(Device::Cpu);
        let _net = arch.init(&vs.root(), InitScheme::Pytorch);
        let vars = vs.variables();
        let mut checked = 0;
        for (name, v) in &vars {
            let v = v.to_kind(Kind::Double);
            let is_bn = name.split('.').any(|part| part.starts_with("bn"));
            let what = format!("{} {name}", arch.describe());
            if name.ends_with("running_mean") || (is_bn && name.ends_with("bias")) {
                assert_eq!(v.abs().max().double_value(&[]), 0.0, "{what}: 0");
            } else if name.ends_with("running_var") || (is_bn && name.ends_with("weight")) {
                assert!(v.eq(1.0).all().int64_value(&[]) == 1, "{what}: exactly 1");
            } else {
                // A conv/linear weight, or its bias (bound from the weight's fan_in).
                let w = if name.ends_with("bias") { &vars[&name.replace("bias", "weight")] } else { &vars[name] };
                let bound = 1.0 / (fan_in(&w.size()) as f64).sqrt();
                let max = v.abs().max().double_value(&[]);
                assert!(max <= bound, "{what}: max |w| {max} exceeds the bound {bound}");
                if v.numel() >= 1000 {
                    let std = v.std(true).double_value(&[]);
                    let want = bound / 3f64.sqrt();
                    assert!((std / want - 1.0).abs() < 0.05, "{what}: std {std}, PyTorch's {want}");
                }
            }
            checked += 1;
        }
        assert_eq!(checked, vars.len());
    }
}
