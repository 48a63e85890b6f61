//! ecnp's models against PyTorch itself (the paper's harness).
//!
//! `tests/pytorch/reference.py` builds the same architectures in PyTorch (from the paper's text,
//! not from ecnp), runs fixed batches through them with Adam steps, and writes every tensor as
//! safetensors. Here ecnp's models take PyTorch's tensors and each stage is compared **from the
//! same state**, so that every comparison is either the rounding of a reduction or element-wise
//! arithmetic, never a trajectory that rounding can take apart:
//!
//! - the forward (eval and train-mode logits, the loss, BatchNorm's running statistics) and the
//!   gradients at PyTorch's weights: architecture, BN semantics, pooling, the operators, the
//!   penalty's reduction and their gradients agree (tolerances [`FORWARD`], [`GRADIENT`]);
//! - ecnp's gradient clipping and Adam fed PyTorch's own gradients, step after step, against
//!   PyTorch's weights after each step (tolerance [`optimizer_tolerance`]), and libtorch's own C++
//!   Adam fed the same gradients (the trainer's optimizer before its state was ecnp's).
//!
//! Why from the same state: at batch 8 through ResNet-18's 20 BatchNorms some gradient elements
//! are of the order of their own rounding, and Adam's first steps are nearly `lr·sign(g)`; a
//! trajectory of steps computed from one's own gradients moves such weights by ±lr by chance, and
//! which way depends on the reduction order of the backward pass, i.e. on the thread count. The
//! comparisons here hold at any thread count (the reference runs at 1 thread; `make test-threads`
//! runs this file at 1, 2 and 4).
//!
//! A further test checks that ecnp's own PyTorch-scheme initialisation follows PyTorch's formulas
//! layer by layer. The reference needs the project's venv (`make test` sets `VIRTUAL_ENV`; else
//! `./.venv`).

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::Command;

use ecnp_vision::model::{
    Arch, BoundaryNet, Condition, InitScheme, MemoryFormat, Norm, PenaltyReduction, PipelineConfig,
    ResnetConfig,
};
use ecnp_vision::optim::Adam;
use ecnp_vision::train::{self, Schedule};
use tch::nn;
use tch::{Device, Kind, Tensor};

type Tensors = HashMap<String, Tensor>;

/// f32's unit roundoff, 2⁻²⁴.
const U: f64 = f32::EPSILON as f64 / 2.0;

/// Forward values (logits, losses, BatchNorm statistics), element by element:
/// `|a − b| ≤ FORWARD·(1 + |b|)`. Each value ends a chain of ~20 layers of f32 dot products of up
/// to 4,608 terms (ResNet's 3×3×512 kernels) and batch reductions; summed in another order (another
/// thread count, another vector width) each reduction's result moves by ~√n·u ≈ 4e-6 relative,
/// normally less. Measured worst here (2-core AMD EPYC, 1, 2 and 4 threads, against the 1-thread
/// reference): 8e-7. 1e-5 leaves a factor 10 for other CPUs; an error in the model (a missing
/// operator, a wrong BN mode, the wrong pooling) moves these values by 1e-2 or more.
const FORWARD: f64 = 1e-5;

/// Gradients, tensor by tensor, in norm: `‖g − g_ref‖ ≤ GRADIENT·‖g_ref‖`. A weight's gradient is
/// a reduction over the batch and every spatial position (8·32·32 = 8,192 terms in ResNet's first
/// stage) at the end of the backward chain, through BatchNorm's backward, which subtracts means and
/// so cancels digits: 1.2e-5 at worst on a Zen 3 EPYC (1, 2 and 4 threads; ResNet-18 with BN,
/// batch 8). A second effect dominates elsewhere: a ReLU whose pre-activation lies within rounding of
/// 0 can fall on the other side when the reduction before it is summed in another order, and with
/// ~2 million pre-activations in a batch a few do. One such switch moves one position's term of a
/// weight gradient's sum: in the pipeline's first stage (a switch touches 27 of 1,728 kernel entries,
/// one term of 32,768 each) about 5e-4 of the gradient's norm, measured so on a Zen 5 EPYC at 2 and 4
/// threads (pipeline channels-last, step 3: 5.3e-4; 1 thread: below 2e-5). 5e-3 admits about ten
/// switches; a wrong gradient (a detached operator, the penalty's other reduction) differs by O(1). A bias that feeds a train-mode BatchNorm has an exact
/// gradient of 0 (BN subtracts the batch mean): both libraries compute rounding noise there, which
/// is compared on the scale of its layer's weight gradient instead of its own.
const GRADIENT: f64 = 5e-3;

/// ecnp's clipping and Adam against PyTorch's on identical inputs, element by element, after `k`
/// steps with learning rates up to `lr`: `|a − b| ≤ k·(4u·|b| + 1e-5·lr)`. Both compute the same
/// formulas (`m.lerp_`, `v·β₂ + (1 − β₂)g²`, `m / (√v / √(1 − β₂ᵗ) + ε)`) with the operations
/// grouped a little differently (one rounding more in `addcmul`, the step size folded in before
/// or after), so each step's update carries a few u of relative error (|update| ≲ lr early in
/// Adam) and the add to the weight one rounding of |w| (4u covers both roundings of the two
/// sides). Errors add up step by step. A wrong bias correction or ε moves an update by O(lr).
fn optimizer_tolerance(k: usize, lr: f64, b: &Tensor) -> Tensor {
    (b.abs() * (4.0 * U) + 1e-5 * lr) * k as f64
}

/// `|a − b| ≤ tol·(1 + |b|)` everywhere; returns the worst relative excess for the message.
fn assert_close(what: &str, a: &Tensor, b: &Tensor, tol: f64) {
    assert_eq!(a.size(), b.size(), "{what}: shapes");
    let (a, b) = (a.to_kind(Kind::Double), b.to_kind(Kind::Double));
    let ratio = ((&a - &b).abs() / (b.abs() + 1.0)).max().double_value(&[]);
    assert!(
        ratio <= tol,
        "{what}: differs from PyTorch by {ratio:e}·(1 + |x|) (tolerance {tol:e})"
    );
}

/// `|a − b| ≤ tol` element by element, `tol` a tensor of `b`'s shape.
fn assert_within(what: &str, a: &Tensor, b: &Tensor, tol: &Tensor) {
    assert_eq!(a.size(), b.size(), "{what}: shapes");
    let (a, b, tol) = (
        a.to_kind(Kind::Double),
        b.to_kind(Kind::Double),
        tol.to_kind(Kind::Double),
    );
    let excess = ((&a - &b).abs() - &tol).max().double_value(&[]);
    let worst = (&a - &b).abs().max().double_value(&[]);
    assert!(
        excess <= 0.0,
        "{what}: differs by up to {worst:e}, beyond its tolerance by {excess:e}"
    );
}

fn python() -> PathBuf {
    let venv = std::env::var_os("VIRTUAL_ENV")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../../.venv"));
    let py = venv.join("bin/python");
    assert!(
        py.is_file(),
        "{} not found: run `make setup` (it creates the torch venv) or set VIRTUAL_ENV",
        py.display()
    );
    py
}

/// Run the reference once per test binary; returns the folder of its files.
fn reference() -> &'static Path {
    static DIR: std::sync::OnceLock<tempfile::TempDir> = std::sync::OnceLock::new();
    DIR.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/pytorch/reference.py");
        let out = Command::new(python())
            .arg(&script)
            .arg(dir.path())
            .output()
            .expect("python runs");
        assert!(
            out.status.success(),
            "{} failed:\n{}",
            script.display(),
            String::from_utf8_lossy(&out.stderr)
        );
        dir
    })
    .path()
}

fn read(case: &str) -> Tensors {
    let path = reference().join(format!("{case}.safetensors"));
    Tensor::read_safetensors(&path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .into_iter()
        .collect()
}

/// The tensors of `t` under `prefix`, by the rest of their names.
fn under(t: &Tensors, prefix: &str) -> Tensors {
    t.iter()
        .filter_map(|(k, v)| {
            k.strip_prefix(prefix)
                .map(|n| (n.to_string(), v.shallow_clone()))
        })
        .collect()
}

/// A bias that feeds a train-mode BatchNorm (its exact gradient is 0, see [`GRADIENT`]): the
/// convolutions' and blocks' biases, and a boundary LayerNorm's bias that a block reads (a
/// constant added before the block's linear map is a constant BN subtracts); `grads` says which
/// blocks there are.
fn feeds_bn(name: &str, grads: &Tensors) -> bool {
    let next_block = || {
        let k: usize = name
            .strip_prefix("norm")?
            .strip_suffix(".bias")?
            .parse()
            .ok()?;
        Some(grads.contains_key(&format!("block{}.linear.weight", k + 1)))
    };
    name.ends_with(".bias")
        && (name.starts_with("module_a.conv")
            || name.contains(".linear.")
            || next_block() == Some(true))
}

/// A fresh `arch` whose every variable holds `state`'s value (PyTorch has nothing ecnp lacks).
fn model(case: &str, state: &Tensors, arch: Arch) -> (nn::VarStore, Box<dyn BoundaryNet>) {
    built(case, state, |vs| arch.init(vs, InitScheme::Pytorch))
}

/// A fresh network from `build` whose every variable holds `state`'s value.
fn built(
    case: &str,
    state: &Tensors,
    build: impl Fn(&nn::Path) -> Box<dyn BoundaryNet>,
) -> (nn::VarStore, Box<dyn BoundaryNet>) {
    let vs = nn::VarStore::new(Device::Cpu);
    let net = build(&vs.root());
    assert_eq!(
        state.len(),
        vs.variables().len(),
        "{case}: PyTorch has {} tensors, ecnp {}",
        state.len(),
        vs.variables().len()
    );
    load(case, &vs, state);
    (vs, net)
}

/// Overwrite every variable of `vs` with `state`'s tensor of its name.
fn load(case: &str, vs: &nn::VarStore, state: &Tensors) {
    tch::no_grad(|| {
        for (name, v) in vs.variables() {
            let src = state
                .get(&name)
                .unwrap_or_else(|| panic!("{case}: PyTorch has no {name}"));
            v.shallow_clone().copy_(src);
        }
    });
}

/// The trainable variables' gradients (after a backward pass), by name.
fn grads(vs: &nn::VarStore) -> Tensors {
    vs.variables()
        .into_iter()
        .filter(|(_, v)| v.requires_grad())
        .map(|(n, v)| (n, v.grad().copy()))
        .collect()
}

/// Set every trainable variable's gradient to `g`'s (defining the gradients first, by a backward
/// pass of zero, where no backward pass has run yet).
fn set_grads(vs: &nn::VarStore, g: &Tensors) {
    let vars: Vec<(String, Tensor)> = vs
        .variables()
        .into_iter()
        .filter(|(_, v)| v.requires_grad())
        .collect();
    if !vars[0].1.grad().defined() {
        let zero = vars
            .iter()
            .map(|(_, v)| (v * 0.0).sum(Kind::Float))
            .reduce(|a, b| a + b)
            .unwrap();
        zero.backward();
    }
    tch::no_grad(|| {
        for (name, v) in &vars {
            v.grad().copy_(&g[name]);
        }
    });
}

/// What PyTorch computed for one batch from one state.
struct Expected<'a> {
    /// Train-mode logits, where the reference kept them.
    logits: Option<&'a Tensor>,
    /// The training loss.
    loss: f64,
    /// Every parameter's gradient.
    grads: &'a Tensors,
    /// The tensors after PyTorch's step: BatchNorm's running statistics after the forward.
    after: &'a Tensors,
}

/// The forward and the gradients of `net` (at PyTorch's weights) on `(x, y)` against `want`:
/// train-mode logits when given, the loss, every gradient, and BatchNorm's running statistics
/// after the forward. Returns ecnp's gradients.
fn check_forward_and_gradients(
    what: &str,
    (vs, net): (&nn::VarStore, &dyn BoundaryNet),
    condition: &Condition,
    (x, y): (&Tensor, &Tensor),
    want: Expected<'_>,
) -> Tensors {
    let (loss, logits) = train::loss(net, condition, x, y).unwrap();
    if let Some(l) = want.logits {
        assert_close(&format!("{what}: train logits"), &logits, l, FORWARD);
    }
    let l = loss.double_value(&[]);
    assert!(
        (l - want.loss).abs() <= FORWARD * (1.0 + want.loss.abs()),
        "{what}: loss {l} vs PyTorch's {}",
        want.loss
    );
    loss.backward();
    let ours = grads(vs);
    let (want_grads, after) = (want.grads, want.after);
    assert_eq!(ours.len(), want_grads.len(), "{what}: gradient counts");
    let norm = |t: &Tensor| t.to_kind(Kind::Double).norm().double_value(&[]);
    for (name, g) in &ours {
        let w = &want_grads[name];
        // A BN-fed bias: its rounding noise on the scale of its layer's weight gradient.
        let scale = if feeds_bn(name, want_grads) {
            norm(&want_grads[&name.replace(".bias", ".weight")])
        } else {
            norm(w)
        };
        let err = norm(&(g.to_kind(Kind::Double) - w.to_kind(Kind::Double)));
        assert!(
            err <= GRADIENT * scale,
            "{what}: {name}'s gradient differs from PyTorch's by {:.2e} of its scale {scale:e}",
            err / scale
        );
    }
    for (name, v) in vs
        .variables()
        .iter()
        .filter(|(n, _)| n.contains("running_"))
    {
        assert_close(
            &format!("{what}: {name} after the forward"),
            v,
            &after[name],
            FORWARD,
        );
    }
    ours
}

/// One forward, backward and Adam step from PyTorch's initial weights: eval logits, the train-mode
/// forward and every gradient, then ecnp's Adam fed PyTorch's gradients against PyTorch's weights
/// after its step.
fn check_case(case: &str, arch: Arch, condition: Condition) {
    check_net(case, |vs| arch.init(vs, InitScheme::Pytorch), condition);
}

/// [`check_case`] for a network `build` makes under a path (one [`Arch`] does not name yet).
fn check_net(case: &str, build: impl Fn(&nn::Path) -> Box<dyn BoundaryNet>, condition: Condition) {
    let t = read(case);
    let (vs, net) = built(case, &under(&t, "init."), build);
    let (x, y) = (&t["input.x"], &t["input.y"].to_kind(Kind::Int64));
    let eval = tch::no_grad(|| net.forward(x, &condition, false).unwrap().logits);
    assert_close(
        &format!("{case}: eval logits"),
        &eval,
        &t["expect.eval"],
        FORWARD,
    );
    let after = under(&t, "after.");
    let loss = t["expect.loss"].double_value(&[0]);
    let grads = under(&t, "grad.");
    let want = Expected {
        logits: Some(&t["expect.train"]),
        loss,
        grads: &grads,
        after: &after,
    };
    check_forward_and_gradients(case, (&vs, net.as_ref()), &condition, (x, y), want);

    let lr = 1e-3;
    let mut opt = Adam::new(&vs, lr);
    set_grads(&vs, &under(&t, "grad."));
    opt.step();
    for (name, v) in vs.variables().iter().filter(|(_, v)| v.requires_grad()) {
        assert_within(
            &format!("{case}: {name} after one Adam step on PyTorch's gradient"),
            v,
            &after[name],
            &optimizer_tolerance(1, lr, &after[name]),
        );
    }
}

/// Several training steps as `train::train` takes them (loss, backward, clip, Adam at the step's
/// learning rate), each stage from PyTorch's state: the forward and gradients at PyTorch's weights
/// before each step; then ecnp's clipping and Adam (and libtorch's Adam) fed PyTorch's gradients
/// over all the steps, against PyTorch's weights after each.
fn check_steps(case: &str, arch: Arch, condition: Condition) {
    let t = read(&format!("steps-{case}"));
    let lrs = Vec::<f64>::try_from(&t["lrs"]).unwrap();
    let losses = Vec::<f64>::try_from(&t["expect.losses"]).unwrap();
    let norms = Vec::<f64>::try_from(&t["expect.norms"]).unwrap();
    let max_norm = t["max_norm"].double_value(&[0]);
    // AdamW's decoupled weight decay where the reference used it (files without it: Adam).
    let weight_decay = t.get("weight_decay").map_or(0.0, |w| w.double_value(&[0]));
    assert!(
        norms.iter().any(|n| *n > max_norm),
        "{case}: the reference should clip at least once"
    );
    let state = |i: usize| {
        if i < lrs.len() {
            under(&t, &format!("step{i}.state."))
        } else {
            under(&t, "after.")
        }
    };
    assert!(
        state(0)
            .iter()
            .all(|(k, v)| v.equal(&t[&format!("init.{k}")])),
        "{case}: step 0 starts from the initial weights"
    );

    // 1. The model at PyTorch's weights before each step: loss, gradients, the norm before clipping.
    for (i, &loss) in losses.iter().enumerate() {
        let (vs, net) = model(case, &state(i), arch);
        let (x, y) = (
            &t[&format!("input.x{i}")],
            &t[&format!("input.y{i}")].to_kind(Kind::Int64),
        );
        let what = format!("{case} step {i}");
        let (grads, after) = (under(&t, &format!("step{i}.grad.")), state(i + 1));
        let want = Expected {
            logits: None,
            loss,
            grads: &grads,
            after: &after,
        };
        let ours =
            check_forward_and_gradients(&what, (&vs, net.as_ref()), &condition, (x, y), want);
        let total = ours
            .values()
            .map(|g| {
                g.to_kind(Kind::Double)
                    .square()
                    .sum(Kind::Double)
                    .double_value(&[])
            })
            .sum::<f64>()
            .sqrt();
        assert!(
            (total - norms[i]).abs() <= GRADIENT * norms[i],
            "{what}: gradient norm {total} vs PyTorch's {}",
            norms[i]
        );
    }

    // 2. Clipping and Adam on PyTorch's gradients, ecnp's and libtorch's side by side.
    let (ecnp_vs, _ecnp_net) = model(case, &state(0), arch);
    let (lt_vs, _lt_net) = model(case, &state(0), arch);
    let mut ecnp = Adam::new(&ecnp_vs, lrs[0]).with_weight_decay(weight_decay);
    let mut libtorch = if weight_decay > 0.0 {
        let adamw = nn::AdamW {
            wd: weight_decay,
            ..Default::default()
        };
        nn::OptimizerConfig::build(adamw, &lt_vs, lrs[0]).unwrap()
    } else {
        nn::OptimizerConfig::build(nn::Adam::default(), &lt_vs, lrs[0]).unwrap()
    };
    let lr_max = lrs.iter().copied().fold(0.0, f64::max);
    for (i, lr) in lrs.iter().enumerate() {
        let k = i + 1;
        set_grads(&ecnp_vs, &under(&t, &format!("step{i}.grad.")));
        let norm = ecnp.clip_grad_norm(max_norm);
        // The norm of identical gradients: a sum of squares over every element, in another order.
        assert!(
            (norm - norms[i]).abs() <= 1e-5 * norms[i],
            "{case} step {i}: clip_grad_norm's norm {norm} vs PyTorch's {}",
            norms[i]
        );
        // The clipped gradients: one scale factor from that norm, so the same relative error.
        let clipped = under(&t, &format!("step{i}.clipped."));
        for (name, g) in grads(&ecnp_vs) {
            assert_within(
                &format!("{case} step {i}: {name} clipped"),
                &g,
                &clipped[&name],
                &(clipped[&name].abs() * 1e-5),
            );
        }
        set_grads(&lt_vs, &grads(&ecnp_vs));
        ecnp.set_lr(*lr);
        libtorch.set_lr(*lr);
        ecnp.step();
        libtorch.step();
        let (want, ours, theirs) = (state(k), ecnp_vs.variables(), lt_vs.variables());
        for (name, v) in ours.iter().filter(|(_, v)| v.requires_grad()) {
            let tol = optimizer_tolerance(k, lr_max, &want[name]);
            assert_within(
                &format!("{case} after step {i}: {name}, ecnp's Adam vs PyTorch's"),
                v,
                &want[name],
                &tol,
            );
            assert_within(
                &format!("{case} after step {i}: {name}, ecnp's Adam vs libtorch's"),
                v,
                &theirs[name],
                &tol,
            );
        }
    }
}

#[test]
fn training_steps_with_clipping_match_pytorchs_adam() {
    let arch = Arch::Pipeline(PipelineConfig::plain(2, 64));
    check_steps("pipeline-baseline", arch, Condition::Baseline);
    check_steps(
        "pipeline-conservation",
        arch,
        Condition::Conservation { e0: 64.0 },
    );
    check_steps(
        "pipeline-penalty",
        arch,
        Condition::Penalty {
            lambda: 1e-3,
            reduction: PenaltyReduction::BatchSum,
        },
    );
    check_steps(
        "resnet18-bn-baseline",
        Arch::Resnet18(ResnetConfig::new(Norm::Bn, 0.25)),
        Condition::Baseline,
    );
    // Experiment 8's step: AdamW (weight decay 0.05) on a narrow pre-LN transformer.
    let vit = ecnp_vision::model::vit::VitShape {
        patch: 4,
        width: 32,
        depth: 2,
        heads: 2,
        mlp_ratio: 2,
    };
    check_steps(
        "vit-preln-adamw",
        Arch::Vit(vit.with_norm(Norm::PreLn)),
        Condition::Baseline,
    );
}

#[test]
fn pipeline_matches_pytorch_in_every_condition() {
    let arch = Arch::Pipeline(PipelineConfig::plain(3, 64));
    let penalty = |reduction| Condition::Penalty {
        lambda: 1e-3,
        reduction,
    };
    for (case, cond) in [
        ("pipeline-baseline", Condition::Baseline),
        (
            "pipeline-penalty-batch_mean",
            penalty(PenaltyReduction::BatchMean),
        ),
        (
            "pipeline-penalty-batch_sum",
            penalty(PenaltyReduction::BatchSum),
        ),
        (
            "pipeline-conservation",
            Condition::Conservation { e0: 64.0 },
        ),
        ("pipeline-rmsnorm", Condition::Rmsnorm),
        ("pipeline-layernorm", Condition::Layernorm),
    ] {
        check_case(case, arch, cond);
    }
}

#[test]
fn the_norm_controls_are_pytorchs_rmsnorm_and_layernorm_with_their_affines() {
    // PyTorch's nn.RMSNorm adds its eps (f32's 1.2e-7) to the mean square where ecnp clamps the
    // energy at 1e-8: a relative difference of ~eps / (2·mean square) ≈ 4e-7 at these boundaries'
    // mean squares (~0.15 and up), inside FORWARD. The affines start off PyTorch's (1, 0) in the
    // reference, so the forward checks that they are applied where the next layer reads.
    for (case, cond) in [
        ("pipeline-rmsnorm_affine", Condition::RmsnormAffine),
        ("pipeline-layernorm_affine", Condition::LayernormAffine),
    ] {
        let arch = Arch::Pipeline(PipelineConfig::plain(3, 64).under(&cond, None));
        check_case(case, arch, cond);
    }
}

#[test]
fn the_vision_transformer_matches_pytorch_with_and_without_layernorm() {
    use ecnp_vision::model::vit::VitConfig;
    // Attention: PyTorch's fused scaled_dot_product_attention against ecnp's softmax(QKᵀ/√d)V,
    // the same function summed in another order (within FORWARD and GRADIENT); the LayerNorms
    // start off (1, 0) in the reference, so the forward sees each of them.
    for (case, norm) in [
        ("vit-preln-baseline", Norm::PreLn),
        ("vit-noln-baseline", Norm::None),
    ] {
        check_net(
            case,
            |vs| {
                Box::new(
                    VitConfig::small(norm)
                        .init(vs, InitScheme::Pytorch)
                        .unwrap(),
                )
            },
            Condition::Baseline,
        );
    }
}

#[test]
fn resnet18_matches_pytorch_with_and_without_bn() {
    for (norm, tag) in [(Norm::Bn, "bn"), (Norm::None, "none")] {
        let arch = Arch::Resnet18(ResnetConfig::new(norm, 0.25));
        for (cond, c) in [
            ("baseline", Condition::Baseline),
            (
                "penalty-batch_mean",
                Condition::Penalty {
                    lambda: 1e-5,
                    reduction: PenaltyReduction::BatchMean,
                },
            ),
            ("conservation", Condition::Conservation { e0: 1.0 }),
        ] {
            check_case(&format!("resnet18-{tag}-{cond}"), arch, c);
        }
    }
}

#[test]
fn channels_last_models_match_pytorch_computing_channels_last() {
    // The keyed `memory_format = "channels_last"` against PyTorch's `torch.channels_last`, at the
    // same tolerances: other kernels sum in another order, which is the rounding they allow for.
    let cl = MemoryFormat::ChannelsLast;
    let pipeline = |depth| {
        Arch::Pipeline(PipelineConfig {
            memory_format: cl,
            ..PipelineConfig::plain(depth, 64)
        })
    };
    // ecnp does compute channels-last (a model that ignored the setting would pass the rest too).
    for (arch, conv) in [
        (pipeline(3), "module_a.conv1.weight"),
        (
            Arch::Resnet18(ResnetConfig {
                memory_format: cl,
                ..ResnetConfig::new(Norm::Bn, 0.25)
            }),
            "stem.conv.weight",
        ),
    ] {
        let vs = nn::VarStore::new(Device::Cpu);
        let _net = arch.init(&vs.root(), InitScheme::Pytorch);
        assert_eq!(
            vs.variables()[conv].stride(),
            [27, 1, 9, 3],
            "{conv} of {}",
            arch.describe()
        );
    }
    check_case(
        "pipeline-channels_last-conservation",
        pipeline(3),
        Condition::Conservation { e0: 64.0 },
    );
    check_steps(
        "pipeline-channels_last-baseline",
        pipeline(2),
        Condition::Baseline,
    );
    for (norm, tag) in [(Norm::Bn, "bn"), (Norm::None, "none")] {
        let arch = Arch::Resnet18(ResnetConfig {
            memory_format: cl,
            ..ResnetConfig::new(norm, 0.25)
        });
        check_case(
            &format!("resnet18-{tag}-channels_last-conservation"),
            arch,
            Condition::Conservation { e0: 1.0 },
        );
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
    // Both sides evaluate the same closed form in f64: 1e-9 of the base rate is ~10⁴ f64 ulps.
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-9 * base;
    for (e, want) in per_epoch.iter().enumerate() {
        for s in [0, steps - 1] {
            let got = Schedule::CosinePerEpoch.lr(base, e, epochs, s, steps);
            assert!(
                close(got, *want),
                "epoch {e} step {s}: {got} vs PyTorch's {want}"
            );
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

/// How the initialisation test classed a model's variables.
#[derive(Debug, Default, PartialEq, Eq)]
struct Classed {
    /// BatchNorm shifts and running means: exactly 0.
    zeros: usize,
    /// BatchNorm scales and running variances: exactly 1.
    ones: usize,
    /// Conv/linear weights and biases: within the bound `1/√fan_in`.
    bounded: usize,
    /// Of those, the ones large enough (≥ 1,000 values) that their SD is checked too.
    sd_checked: usize,
}

#[test]
fn pytorch_scheme_follows_pytorch_formulas_layer_by_layer() {
    // What each architecture holds, counted from its definition:
    // - the depth-5 pipeline with V2's gates: module A's 3 convs (weight, bias) and 3 BNs, 4 blocks
    //   (linear weight, bias, BN) each with a gate of 2 linears (192 hidden), the head: BN 7 × 2
    //   zeros and 7 × 2 ones; 3·2 + 4·2 + 4·4 + 2 = 32 bounded, of which ≥ 1,000 values: the conv
    //   weights 18,432 and 36,864 (not the first, 864), the block weights' 4,096 (4), the gates'
    //   12,288 (8), not the head's 640: 14;
    // - ResNet-18 (stem, 8 BasicBlocks, 3 projection shortcuts): 20 convs and 20 BNs, the head;
    //   with BN (full width), convs without bias: 20 + 2 bounded, of which ≥ 1,000 values every
    //   conv weight (the stem's 3·64·9 = 1,728 the smallest) and the head's 5,120: 21; without BN
    //   (half width), every conv has a bias: 20 · 2 + 2 bounded, the stem's 864 below 1,000: 20.
    let archs = [
        (
            Arch::Pipeline(PipelineConfig {
                gate_hidden: Some(192),
                ..PipelineConfig::plain(5, 64)
            }),
            Classed {
                zeros: 14,
                ones: 14,
                bounded: 32,
                sd_checked: 14,
            },
        ),
        (
            Arch::Resnet18(ResnetConfig::new(Norm::Bn, 1.0)),
            Classed {
                zeros: 40,
                ones: 40,
                bounded: 22,
                sd_checked: 21,
            },
        ),
        (
            Arch::Resnet18(ResnetConfig::new(Norm::None, 0.5)),
            Classed {
                zeros: 0,
                ones: 0,
                bounded: 42,
                sd_checked: 20,
            },
        ),
    ];
    for (arch, want) in archs {
        let _rng = ecnp_vision::model::init::seed_global_generator(11);
        let vs = nn::VarStore::new(Device::Cpu);
        let _net = arch.init(&vs.root(), InitScheme::Pytorch);
        let vars = vs.variables();
        let mut got = Classed::default();
        for (name, v) in &vars {
            let v = v.to_kind(Kind::Double);
            let is_bn = name.split('.').any(|part| part.starts_with("bn"));
            let what = format!("{} {name}", arch.describe());
            if name.ends_with("running_mean") || (is_bn && name.ends_with("bias")) {
                assert_eq!(v.abs().max().double_value(&[]), 0.0, "{what}: 0");
                got.zeros += 1;
            } else if name.ends_with("running_var") || (is_bn && name.ends_with("weight")) {
                assert!(v.eq(1.0).all().int64_value(&[]) == 1, "{what}: exactly 1");
                got.ones += 1;
            } else {
                // A conv/linear weight, or its bias (bound from the weight's fan_in).
                let w = if name.ends_with("bias") {
                    &vars[&name.replace("bias", "weight")]
                } else {
                    &vars[name]
                };
                let bound = 1.0 / (fan_in(&w.size()) as f64).sqrt();
                let max = v.abs().max().double_value(&[]);
                assert!(
                    max <= bound,
                    "{what}: max |w| {max} exceeds the bound {bound}"
                );
                got.bounded += 1;
                if v.numel() >= 1000 {
                    // U(−b, b) has SD b/√3; over n ≥ 1,000 values the sample SD's own SD is
                    // ≈ 0.9/√n of it ≤ 2.8 %: 5 % is ≈ 1.8 of those at the smallest tensor.
                    let std = v.std(true).double_value(&[]);
                    let want = bound / 3f64.sqrt();
                    assert!(
                        (std / want - 1.0).abs() < 0.05,
                        "{what}: std {std}, PyTorch's {want}"
                    );
                    got.sd_checked += 1;
                }
            }
        }
        assert_eq!(got, want, "{}: the variables classed", arch.describe());
    }
}
