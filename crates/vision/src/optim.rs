//! Adam and gradient-norm clipping, written out so that their state can be checkpointed.
//!
//! tch's `nn::Adam` wraps libtorch's C++ optimizer and exposes none of its state, so a model
//! trained with it cannot be resumed mid-run. This is PyTorch's `torch.optim.Adam` (the paper's
//! harness; the single-tensor algorithm it runs on CPU) with its defaults (β = (0.9, 0.999),
//! ε = 1e-8, no weight decay, no AMSGrad) — and, with a weight decay, `torch.optim.AdamW`'s
//! decoupled form (Experiment 8's transformer) — and `torch.nn.utils.clip_grad_norm_`. All are checked
//! against PyTorch itself in `tests/pytorch_parity.rs`, over several steps.
//!
//! The state is one step counter (every parameter steps together) and two moment tensors per
//! parameter, by the parameter's name in the [`nn::VarStore`], so that it can be saved and loaded
//! as safetensors beside the weights.

use std::collections::BTreeMap;

use tch::{Kind, Tensor, nn};

use crate::error::VisionError;

/// What a model's metadata records as its optimizer.
pub const NAME: &str = "ecnp adam (torch.optim.Adam's single-tensor algorithm)";
/// β₁ of PyTorch's Adam.
pub const BETA1: f64 = 0.9;
/// β₂ of PyTorch's Adam.
pub const BETA2: f64 = 0.999;
/// ε of PyTorch's Adam.
pub const EPS: f64 = 1e-8;
/// What ends a moment tensor's name in [`Adam::state`]: `<param>.exp_avg`, `<param>.exp_avg_sq`.
const MOMENTS: [&str; 2] = ["exp_avg", "exp_avg_sq"];
/// The name of the step counter in [`Adam::state`].
const STEP: &str = "adam.step";

/// Adam over the trainable variables of a [`nn::VarStore`].
pub struct Adam {
    lr: f64,
    /// Trainable parameters by name (BatchNorm's running statistics are not trainable).
    params: BTreeMap<String, Tensor>,
    exp_avg: BTreeMap<String, Tensor>,
    exp_avg_sq: BTreeMap<String, Tensor>,
    step: i64,
    /// The bench's lever: the denominator in one buffer, in place (same kernels, same order).
    in_place: bool,
    /// AdamW's decoupled weight decay (0: Adam).
    weight_decay: f64,
}

impl Adam {
    /// Adam at learning rate `lr` over every trainable variable of `vs`.
    pub fn new(vs: &nn::VarStore, lr: f64) -> Adam {
        let params: BTreeMap<String, Tensor> = vs
            .variables()
            .into_iter()
            .filter(|(_, t)| t.requires_grad())
            .collect();
        let zeros = |p: &Tensor| p.zeros_like().detach();
        let exp_avg = params.iter().map(|(n, p)| (n.clone(), zeros(p))).collect();
        let exp_avg_sq = params.iter().map(|(n, p)| (n.clone(), zeros(p))).collect();
        Adam {
            lr,
            params,
            exp_avg,
            exp_avg_sq,
            step: 0,
            in_place: false,
            weight_decay: 0.0,
        }
    }

    /// This optimizer as `torch.optim.AdamW` with `weight_decay` (0 leaves it Adam): every
    /// parameter with a gradient is multiplied by `1 − lr·weight_decay` before its Adam update,
    /// as PyTorch's single-tensor AdamW does (biases and LayerNorms included: PyTorch's default
    /// of one parameter group). The decay needs no state of its own.
    pub fn with_weight_decay(mut self, weight_decay: f64) -> Adam {
        self.weight_decay = weight_decay;
        self
    }

    /// Compute the step with `levers.adam_in_place` (the bench's lever; off unless set).
    pub fn set_levers(&mut self, levers: crate::levers::Levers) {
        self.in_place = levers.adam_in_place;
    }

    /// Set the learning rate of the next steps.
    pub fn set_lr(&mut self, lr: f64) {
        self.lr = lr;
    }

    /// Steps taken so far.
    pub fn steps(&self) -> i64 {
        self.step
    }

    /// Clear every parameter's gradient.
    pub fn zero_grad(&mut self) {
        for p in self.params.values_mut() {
            p.zero_grad();
        }
    }

    /// `torch.nn.utils.clip_grad_norm_(params, max_norm)`: scale every gradient by
    /// `min(1, max_norm / (‖g‖₂ + 1e-6))`, the norm taken over all gradients together. Returns ‖g‖₂.
    pub fn clip_grad_norm(&mut self, max_norm: f64) -> f64 {
        tch::no_grad(|| {
            let grads: Vec<Tensor> = self
                .params
                .values()
                .map(|p| p.grad())
                .filter(|g| g.defined())
                .collect();
            if grads.is_empty() {
                return 0.0;
            }
            let norms: Vec<Tensor> = grads.iter().map(|g| g.norm()).collect();
            let total = Tensor::stack(&norms, 0).norm();
            let coef = ((&total + 1e-6).reciprocal() * max_norm).clamp_max(1.0);
            for mut g in grads {
                let _ = g.f_mul_(&coef).expect("a gradient scales in place");
            }
            total.double_value(&[])
        })
    }

    /// One Adam step on the current gradients (a parameter without one is left alone).
    pub fn step(&mut self) {
        self.step += 1;
        let t = self.step as f64;
        let bias_correction1 = 1.0 - BETA1.powf(t);
        let bias_correction2_sqrt = (1.0 - BETA2.powf(t)).sqrt();
        let step_size = self.lr / bias_correction1;
        tch::no_grad(|| {
            for (name, p) in self.params.iter_mut() {
                let g = p.grad();
                if !g.defined() {
                    continue;
                }
                if self.weight_decay != 0.0 {
                    // PyTorch's AdamW: param.mul_(1 - lr * weight_decay), then Adam's update.
                    let _ = p.g_mul_scalar_(1.0 - self.lr * self.weight_decay);
                }
                let m = self.exp_avg.get_mut(name).expect("a moment per parameter");
                let v = self
                    .exp_avg_sq
                    .get_mut(name)
                    .expect("a moment per parameter");
                // PyTorch: m.lerp_(g, 1 − β₁); v.mul_(β₂).addcmul_(g, g, value = 1 − β₂);
                // p.addcdiv_(m, v.sqrt() / √(1 − β₂ᵗ) + ε, value = −lr / (1 − β₁ᵗ)).
                let _ = m.lerp_(&g, 1.0 - BETA1);
                let _ = v.g_mul_scalar_(BETA2);
                let _ = v.addcmul_(&g, &(&g * (1.0 - BETA2)));
                let denom = if self.in_place {
                    let mut d = v.sqrt();
                    let _ = d.g_div_scalar_(bias_correction2_sqrt);
                    let _ = d.g_add_scalar_(EPS);
                    d
                } else {
                    v.sqrt() / bias_correction2_sqrt + EPS
                };
                let _ = p.addcdiv_(&(&*m * -step_size), &denom);
            }
        });
    }

    /// The state to checkpoint: `<param>.exp_avg`, `<param>.exp_avg_sq` and the step counter.
    pub fn state(&self) -> Vec<(String, Tensor)> {
        let mut out = vec![(STEP.to_string(), Tensor::from_slice(&[self.step]))];
        for (name, m) in &self.exp_avg {
            out.push((format!("{name}.{}", MOMENTS[0]), m.shallow_clone()));
            out.push((
                format!("{name}.{}", MOMENTS[1]),
                self.exp_avg_sq[name].shallow_clone(),
            ));
        }
        out
    }

    /// Restore a state written by [`Adam::state`] for the same parameters; anything missing,
    /// extra or of another shape is an error naming it.
    pub fn load_state(&mut self, state: Vec<(String, Tensor)>) -> Result<(), VisionError> {
        let mut state: BTreeMap<String, Tensor> = state.into_iter().collect();
        let bad = |why: String| {
            Err(VisionError::Snapshot {
                part: "optimizer state",
                why,
            })
        };
        let Some(step) = state.remove(STEP) else {
            return bad(format!("no {STEP}"));
        };
        if step.size() != [1] || step.kind() != Kind::Int64 {
            return bad(format!("{STEP} is not one integer"));
        }
        let step = step.int64_value(&[0]);
        for (name, p) in &self.params {
            for (i, which) in MOMENTS.iter().enumerate() {
                let key = format!("{name}.{which}");
                let Some(t) = state.remove(&key) else {
                    return bad(format!("no {key}"));
                };
                if t.size() != p.size() || t.kind() != p.kind() {
                    return bad(format!(
                        "{key} has shape {:?} ({:?}), the parameter {:?} ({:?})",
                        t.size(),
                        t.kind(),
                        p.size(),
                        p.kind()
                    ));
                }
                // Into the parameter's layout (a channels-last weight's moments are channels-last,
                // as a fresh Adam's `zeros_like` makes them): the same values either way.
                let mut moment = p.zeros_like().detach();
                moment.copy_(&t);
                if i == 0 {
                    self.exp_avg.insert(name.clone(), moment);
                } else {
                    self.exp_avg_sq.insert(name.clone(), moment);
                }
            }
        }
        if let Some(extra) = state.keys().next() {
            return bad(format!("{extra} belongs to no parameter of this model"));
        }
        self.step = step;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::Device;

    fn store() -> nn::VarStore {
        let _rng = crate::model::init::seed_global_generator(4);
        let vs = nn::VarStore::new(Device::Cpu);
        let _ = vs.root().randn("w", &[3, 2], 0.0, 1.0);
        let _ = vs.root().zeros_no_train("running", &[2]);
        vs
    }

    fn loss(vs: &nn::VarStore) -> Tensor {
        let w = &vs.variables()["w"];
        (w * w).sum(Kind::Float) * 3.0
    }

    #[test]
    fn first_step_moves_each_weight_by_lr_against_its_gradient() {
        // At step 1, m̂ = g and v̂ = g², so the step is lr·g/(|g| + ε): lr in the sign of −g.
        let vs = store();
        let before = vs.variables()["w"].copy();
        let mut opt = Adam::new(&vs, 0.01);
        assert_eq!(
            opt.params.len(),
            1,
            "BatchNorm-like buffers are not optimised"
        );
        opt.zero_grad();
        loss(&vs).backward();
        opt.step();
        let moved = &vs.variables()["w"] - &before;
        let want = before.sign() * -0.01;
        assert!((moved - want).abs().max().double_value(&[]) < 1e-7);
        assert_eq!(opt.steps(), 1);
    }

    #[test]
    fn the_in_place_lever_is_bit_identical() {
        // The same kernels in the same order, one buffer instead of three: every bit equal, on
        // a tensor large enough for libtorch to split the work over its threads.
        let run = |in_place: bool| {
            let _rng = crate::model::init::seed_global_generator(5);
            let vs = nn::VarStore::new(Device::Cpu);
            let w = vs.root().randn("w", &[300, 257], 0.0, 1.0);
            let mut opt = Adam::new(&vs, 0.01);
            opt.set_levers(crate::levers::Levers {
                adam_in_place: in_place,
                ..crate::levers::Levers::NONE
            });
            for _ in 0..4 {
                opt.zero_grad();
                (&w * &w * &w).sum(Kind::Float).backward();
                opt.step();
            }
            w.copy()
        };
        assert!(run(true).equal(&run(false)));
    }

    #[test]
    fn clipping_scales_the_total_norm_to_the_limit() {
        let vs = store();
        let mut opt = Adam::new(&vs, 0.01);
        opt.zero_grad();
        loss(&vs).backward();
        let w = vs.variables()["w"].copy();
        let want = (&w * 6.0).norm().double_value(&[]);
        let total = opt.clip_grad_norm(0.5);
        assert!((total - want).abs() < 1e-4 * want);
        let after = vs.variables()["w"].grad().norm().double_value(&[]);
        assert!((after - 0.5).abs() < 1e-5, "clipped norm {after}");
        // Under the limit nothing changes.
        assert!((opt.clip_grad_norm(10.0) - after).abs() < 1e-6);
        assert!((vs.variables()["w"].grad().norm().double_value(&[]) - after).abs() < 1e-7);
    }

    #[test]
    fn state_round_trips_exactly_and_mismatches_are_named() {
        let run = |steps: usize, resume: Option<Vec<(String, Tensor)>>| {
            let vs = store();
            let mut opt = Adam::new(&vs, 0.01);
            if let Some(s) = resume {
                // The weights a resumed run starts from are those saved with the state.
                opt.load_state(s).unwrap();
            }
            for _ in 0..steps {
                opt.zero_grad();
                loss(&vs).backward();
                opt.step();
            }
            (vs, opt)
        };
        let (straight, _) = run(5, None);
        let (half, opt) = run(2, None);
        let saved = || -> Vec<(String, Tensor)> {
            opt.state()
                .into_iter()
                .map(|(n, t)| (n, t.copy()))
                .collect()
        };
        let vs = half;
        let mut resumed = Adam::new(&vs, 0.01);
        resumed.load_state(saved()).unwrap();
        for _ in 0..3 {
            resumed.zero_grad();
            loss(&vs).backward();
            resumed.step();
        }
        assert!(
            vs.variables()["w"].equal(&straight.variables()["w"]),
            "a resumed Adam is bit-identical"
        );
        assert_eq!(resumed.steps(), 5);

        let mut missing = saved();
        missing.retain(|(n, _)| n != "w.exp_avg_sq");
        let err = Adam::new(&store(), 0.01)
            .load_state(missing)
            .unwrap_err()
            .to_string();
        assert!(err.contains("no w.exp_avg_sq"), "{err}");
        let mut extra = saved();
        extra.push((
            "v.exp_avg".into(),
            Tensor::zeros([1], (Kind::Float, Device::Cpu)),
        ));
        let err = Adam::new(&store(), 0.01)
            .load_state(extra)
            .unwrap_err()
            .to_string();
        assert!(err.contains("v.exp_avg belongs to no parameter"), "{err}");
    }
}
