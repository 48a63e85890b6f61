//! ecnp's models against PyTorch itself (the paper's harness).
//!
//! `tests/pytorch/reference.py` builds the same architectures in PyTorch (from the paper's text,
//! not from ecnp), runs a fixed batch through them and one Adam step, and writes everything as
//! safetensors. Here ecnp's models take PyTorch's initial weights and must give the same logits in
//! eval and train mode, the same loss and, after tch's Adam step, the same weights and BatchNorm
//! statistics: architecture, BN semantics, pooling, the operators, the penalty's reduction and
//! their gradients all agree. A second test checks that ecnp's own PyTorch-scheme initialisation
//! follows PyTorch's formulas layer by layer.
//!
//! The reference needs the project's venv (`make test` sets `VIRTUAL_ENV`; else `./.venv`).

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::Command;

use ecnp_vision::model::{Arch, Condition, InitScheme, Norm, PenaltyReduction, PipelineConfig, ResnetConfig};
use ecnp_vision::train::{self, Schedule};
use tch::nn::{self, OptimizerConfig};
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

fn check_case(case: &str, arch: Arch, condition: Condition) {
    let t = read(case);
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
    let (x, y) = (&t["input.x"], &t["input.y"].to_kind(Kind::Int64));
    let eval = tch::no_grad(|| net.forward(x, &condition, false).unwrap().logits);
    assert_close(&format!("{case}: eval logits"), &eval, &t["expect.eval"], 1e-5);

    let mut opt = nn::Adam::default().build(&vs, 1e-3).unwrap();
    let (loss, logits) = train::loss(net.as_ref(), &condition, x, y).unwrap();
    assert_close(&format!("{case}: train logits"), &logits, &t["expect.train"], 1e-5);
    assert_close(&format!("{case}: loss"), &loss.reshape([1]), &t["expect.loss"], 1e-5);
    opt.zero_grad();
    loss.backward();
    // A bias that feeds a train-mode BatchNorm has an exact gradient of zero (BN subtracts the
    // batch mean), so both libraries compute rounding noise there, and Adam's normalised step turns
    // noise into a move of up to lr in either direction. Those biases are checked for that: a
    // vanishing gradient here, and a move of at most lr on both sides.
    let feeds_bn = |name: &str| name.ends_with(".bias") && (name.starts_with("module_a.conv") || name.contains(".linear."));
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
