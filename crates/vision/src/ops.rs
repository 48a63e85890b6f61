//! The energy operators of [`ecnp_core::energy`] on batched tensors.
//!
//! Every operator acts per sample over all non-batch dimensions — `[N, D]` feature vectors and
//! `[N, C, H, W]` feature maps alike — with one scale factor per sample, and is differentiable
//! (plain tensor arithmetic, so autograd sees it). The clamp `1e-8` matches the core.
//!
//! # Shapes
//! Inputs are `[N, …]`; outputs have the input's (or `y`'s) shape; [`energy`] returns `[N]`.

use ecnp_core::ENERGY_FLOOR;
use tch::{Kind, Tensor};

/// Per-sample energy `E(x) = Σ x²` over all non-batch dimensions.
///
/// # Shapes
/// `x`: `[N, …]` → `[N]`.
pub fn energy(x: &Tensor) -> Tensor {
    x.flatten(1, -1)
        .square()
        .sum_dim_intlist([1i64].as_slice(), false, x.kind())
}

/// Number of slots per sample (`D`, or `C·H·W`).
pub fn slots(x: &Tensor) -> i64 {
    x.size()[1..].iter().product()
}

/// Broadcast a `[N]` factor against `like`'s shape `[N, …]`.
fn per_sample(factor: Tensor, like: &Tensor) -> Tensor {
    let mut shape = vec![-1i64];
    shape.extend(std::iter::repeat_n(1, like.dim() - 1));
    factor.view(shape.as_slice())
}

/// `y · sqrt(target / max(E(y), 1e-8))`, with `target` of shape `[N]`.
fn rescale_to(y: &Tensor, target: &Tensor) -> Tensor {
    let s = (target / energy(y).clamp_min(ENERGY_FLOOR)).sqrt();
    y * per_sample(s, y)
}

/// Budget `B(x, E0)`: every sample rescaled to energy `E0`.
pub fn budget(x: &Tensor, e0: f64) -> Tensor {
    let s = (energy(x).clamp_min(ENERGY_FLOOR).reciprocal() * e0).sqrt();
    x * per_sample(s, x)
}

/// Density budget `B_ρ(x, ρ0)`: every sample rescaled to per-slot density `E(x)/d = ρ0`.
pub fn budget_density(x: &Tensor, rho0: f64) -> Tensor {
    budget(x, rho0 * slots(x) as f64)
}

/// The eps of the LayerNorm control (PyTorch's LayerNorm default).
pub const NORM_EPS: f64 = 1e-5;

/// The RMSNorm control without a gain: each sample divided by its RMS over all its slots, i.e.
/// rescaled to energy d (the number of slots), clamped like [`budget`].
pub fn rms_normalise(x: &Tensor) -> Tensor {
    budget(x, slots(x) as f64)
}

/// The LayerNorm control without an affine: each sample centred and divided by its standard
/// deviation over all its slots (biased variance, eps [`NORM_EPS`], as PyTorch's `layer_norm`).
pub fn layer_normalise(x: &Tensor) -> Tensor {
    let flat = x.flatten(1, -1);
    let mean = flat.mean_dim([1i64].as_slice(), true, flat.kind());
    let var = flat.var_dim([1i64].as_slice(), false, true);
    ((flat - mean) / (var + NORM_EPS).sqrt()).view(x.size().as_slice())
}

/// Conservation `C(x_in, y)`: each sample of `y` rescaled to the energy of the same sample of `x_in`.
pub fn conserve(x_in: &Tensor, y: &Tensor) -> Tensor {
    rescale_to(y, &energy(x_in))
}

/// Density conservation `C_ρ(x_in, y)`: each sample of `y` rescaled to the per-slot density of the
/// same sample of `x_in` (`d1`, `d2` = slots per sample on each side).
pub fn conserve_density(x_in: &Tensor, y: &Tensor) -> Tensor {
    let ratio = slots(y) as f64 / slots(x_in) as f64;
    rescale_to(y, &(energy(x_in) * ratio))
}

/// A tensor's values as `f32`, on the CPU, flattened.
pub fn to_vec_f32(x: &Tensor) -> Vec<f32> {
    let flat = x
        .detach()
        .to_device(tch::Device::Cpu)
        .to_kind(Kind::Float)
        .flatten(0, -1);
    Vec::<f32>::try_from(&flat).expect("a float tensor converts to Vec<f32>")
}

/// The per-dimension RMS of seam signals, averaged over the samples (what an SNR-matched σ is
/// scaled by).
pub fn signal_rms(x: &Tensor) -> f64 {
    (energy(x) / slots(x) as f64)
        .sqrt()
        .mean(Kind::Double)
        .double_value(&[])
}

/// Each token's energy: the sum of squares over the last dimension (a transformer's token is a
/// vector of its width; a flat `[N, d]` batch is one token per sample).
///
/// # Shapes
/// `x`: `[N, …, W]` → `[N, …, 1]`
pub fn token_energy(x: &Tensor) -> Tensor {
    x.square()
        .sum_dim_intlist([-1i64].as_slice(), true, x.kind())
}

/// `B` per token: every token rescaled to energy `rho0·W` (RMS `√ρ0`, an RMSNorm without a gain
/// at ρ0 = 1), the per-token form of the density budget.
///
/// # Shapes
/// `x`: `[N, …, W]` → same
pub fn budget_token(x: &Tensor, rho0: f64) -> Tensor {
    let width = *x.size().last().expect("a token has a width") as f64;
    x * (token_energy(x).clamp_min(ENERGY_FLOOR).reciprocal() * (rho0 * width)).sqrt()
}

/// `C` per token: every token of `y` rescaled to the energy of the same token of `x_in`.
///
/// # Shapes
/// `x_in`, `y`: `[N, …, W]` → same as `y`
pub fn conserve_token(x_in: &Tensor, y: &Tensor) -> Tensor {
    y * (token_energy(x_in) / token_energy(y).clamp_min(ENERGY_FLOOR)).sqrt()
}

/// What stands at a boundary, as one tensor operator: every trained condition's hooks
/// (`model::Condition`), Exp 6's seam conditions (through them) and `ecnp seam eval`'s guards
/// (`seam::SeamGuard`) say which one they are and call [`Guard::apply`], so each normaliser is
/// dispatched in this one place.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Guard {
    /// Nothing: the activation passes as it is.
    Identity,
    /// `B(y, E0)`: each sample rescaled to energy `E0`.
    Budget(f64),
    /// `B_ρ(y, ρ0)`: each sample rescaled to energy `ρ0` per slot.
    BudgetDensity(f64),
    /// `C(reference, y)`: each sample of `y` rescaled to the energy of its `reference`.
    Conserve,
    /// `C_ρ(reference, y)`: to the reference's energy per slot.
    ConserveDensity,
    /// `y / rms(y)` per sample.
    Rmsnorm,
    /// `(y − mean(y)) / std(y)` per sample.
    Layernorm,
    /// `B` per token ([`budget_token`]) at density `ρ0`.
    BudgetToken(f64),
    /// `C` per token ([`conserve_token`]).
    ConserveToken,
}

impl Guard {
    /// `y` through the guard; `reference` is what the conserving forms take the energy from (the
    /// boundary's clean or incoming activation), unused by the others.
    pub fn apply(self, reference: &Tensor, y: &Tensor) -> Tensor {
        match self {
            Guard::Identity => y.shallow_clone(),
            Guard::Budget(e0) => budget(y, e0),
            Guard::BudgetDensity(rho0) => budget_density(y, rho0),
            Guard::Conserve => conserve(reference, y),
            Guard::ConserveDensity => conserve_density(reference, y),
            Guard::Rmsnorm => rms_normalise(y),
            Guard::Layernorm => layer_normalise(y),
            Guard::BudgetToken(rho0) => budget_token(y, rho0),
            Guard::ConserveToken => conserve_token(reference, y),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ecnp_core::energy as core;
    use tch::Device;

    fn sample_tensor(shape: &[i64], seed: i64, kind: Kind) -> Tensor {
        let _rng = crate::model::init::seed_global_generator(seed);
        Tensor::randn(shape, (kind, Device::Cpu))
    }

    #[test]
    fn energy_per_sample_on_both_layouts() {
        let x = Tensor::from_slice(&[1.0f32, 2.0, 2.0, 0.0, 3.0, 4.0]).view([2, 3]);
        assert_eq!(to_vec_f32(&energy(&x)), vec![9.0, 25.0]);
        let m = Tensor::ones([2, 2, 3, 3], (Kind::Float, Device::Cpu));
        assert_eq!(to_vec_f32(&energy(&m)), vec![18.0, 18.0]);
    }

    #[test]
    fn proposition_2_1_on_tensors() {
        for shape in [[8i64, 64].as_slice(), [4, 3, 8, 8].as_slice()] {
            let x = sample_tensor(shape, 1, Kind::Float) * 100.0;
            let y = sample_tensor(shape, 2, Kind::Float) * 1e-3;
            let c = conserve(&x, &y);
            let (ex, ec) = (to_vec_f32(&energy(&x)), to_vec_f32(&energy(&c)));
            for (a, b) in ex.iter().zip(&ec) {
                assert!(((a - b) / a).abs() < 1e-5, "{a} vs {b}");
            }
            for e in to_vec_f32(&energy(&budget(&x, 64.0))) {
                assert!((e - 64.0).abs() / 64.0 < 1e-5);
            }
        }
    }

    #[test]
    fn zero_samples_stay_finite() {
        let x = Tensor::zeros([3, 5], (Kind::Float, Device::Cpu));
        let y = sample_tensor(&[3, 5], 3, Kind::Float);
        assert!(to_vec_f32(&conserve(&x, &y)).iter().all(|v| *v == 0.0));
        assert!(to_vec_f32(&conserve(&y, &x)).iter().all(|v| *v == 0.0));
        assert!(to_vec_f32(&budget(&x, 64.0)).iter().all(|v| v.is_finite()));
    }

    #[test]
    fn slice_and_tensor_versions_agree() {
        let x = sample_tensor(&[6, 2, 4, 4], 4, Kind::Float);
        let y = sample_tensor(&[6, 8, 2, 2], 5, Kind::Float); // same d, different shape
        let z = sample_tensor(&[6, 3, 2, 2], 6, Kind::Float); // d2 = 12 ≠ d1 = 32
        let (xs, ys, zs) = (to_vec_f32(&x), to_vec_f32(&y), to_vec_f32(&z));

        let mut want = ys.clone();
        core::conserve_batch_in_place(&xs, 32, &mut want, 32).unwrap();
        assert_close(&to_vec_f32(&conserve(&x, &y)), &want);

        let mut want = zs.clone();
        core::conserve_density_batch_in_place(&xs, 32, &mut want, 12).unwrap();
        assert_close(&to_vec_f32(&conserve_density(&x, &z)), &want);

        let mut want = xs.clone();
        core::budget_batch_in_place(&mut want, 32, 64.0).unwrap();
        assert_close(&to_vec_f32(&budget(&x, 64.0)), &want);

        let mut want = xs.clone();
        core::budget_density_batch_in_place(&mut want, 32, 1.0).unwrap();
        assert_close(&to_vec_f32(&budget_density(&x, 1.0)), &want);
    }

    #[test]
    fn density_conservation_equals_conservation_for_equal_dims() {
        let x = sample_tensor(&[5, 16], 7, Kind::Float);
        let y = sample_tensor(&[5, 4, 2, 2], 8, Kind::Float);
        assert_close(
            &to_vec_f32(&conserve(&x, &y)),
            &to_vec_f32(&conserve_density(&x, &y)),
        );
    }

    #[test]
    fn gradients_match_finite_differences() {
        // L = Σ w ⊙ C(x, y) in f64; compare autograd's dL/dx and dL/dy with central differences.
        let x = sample_tensor(&[2, 5], 9, Kind::Double).set_requires_grad(true);
        let y = sample_tensor(&[2, 5], 10, Kind::Double).set_requires_grad(true);
        let w = sample_tensor(&[2, 5], 11, Kind::Double);
        let loss = |x: &Tensor, y: &Tensor| (conserve(x, y) * &w).sum(Kind::Double);
        loss(&x, &y).backward();
        let (gx, gy) = (x.grad(), y.grad());
        let h = 1e-6;
        for (t, g) in [(&x, &gx), (&y, &gy)] {
            let base = t.detach();
            for i in 0..10 {
                let e = Tensor::zeros([10], (Kind::Double, Device::Cpu));
                let _ = e.get(i).fill_(h);
                let e = e.view([2, 5]);
                let (tp, tm) = (&base + &e, &base - &e);
                let (lp, lm) = if std::ptr::eq(t, &x) {
                    (loss(&tp, &y.detach()), loss(&tm, &y.detach()))
                } else {
                    (loss(&x.detach(), &tp), loss(&x.detach(), &tm))
                };
                let numeric = (lp.double_value(&[]) - lm.double_value(&[])) / (2.0 * h);
                let analytic = g.flatten(0, -1).double_value(&[i]);
                assert!((numeric - analytic).abs() < 1e-6, "{numeric} vs {analytic}");
            }
        }
    }

    fn assert_close(a: &[f32], b: &[f32]) {
        assert_eq!(a.len(), b.len());
        for (u, v) in a.iter().zip(b) {
            assert!((u - v).abs() <= 1e-5 * (1.0 + v.abs()), "{u} vs {v}");
        }
    }

    #[test]
    fn per_token_conservation_sets_and_restores_each_tokens_energy() {
        // Two samples of three tokens of width 2.
        let x = Tensor::from_slice(&[
            3.0f32, 4.0, 0.0, 1.0, 1.0, 1.0, 0.0, 0.0, 2.0, 0.0, 6.0, 8.0,
        ])
        .reshape([2, 3, 2]);
        let e = |t: &Tensor| Vec::<f32>::try_from(&token_energy(t).flatten(0, -1)).unwrap();
        assert_eq!(e(&x), [25.0, 1.0, 2.0, 0.0, 4.0, 100.0]);
        // B per token at ρ0 = 0.5: every token at energy 0.5·2 = 1, but the zero token, which
        // stays zero (the energy floor keeps it finite).
        assert_close(&e(&budget_token(&x, 0.5)), &[1.0, 1.0, 1.0, 0.0, 1.0, 1.0]);
        assert_eq!(Guard::BudgetToken(0.5).apply(&x, &x).size(), vec![2, 3, 2]);
        // C per token gives each token of y the energy of the same token of the reference.
        let y = &x * 3.0 + 1.0;
        assert_close(&e(&conserve_token(&x, &y)), &e(&x));
        assert!(
            Guard::ConserveToken
                .apply(&x, &y)
                .equal(&conserve_token(&x, &y))
        );
        // On a flat batch a token is the sample: per-token conservation is conservation.
        let flat = x.reshape([2, 6]);
        assert_close(
            &to_vec_f32(&conserve_token(&flat, &(&flat * 2.0))),
            &to_vec_f32(&conserve(&flat, &(&flat * 2.0))),
        );
    }

    #[test]
    fn each_guard_is_the_operator_it_names() {
        let y = Tensor::from_slice(&[3.0f32, 4.0, 0.0, 1.0, -2.0, 2.0]).reshape([2, 3]);
        let reference = Tensor::from_slice(&[1.0f32, 0.0, 0.0, 0.0, 2.0, 0.0]).reshape([2, 3]);
        let same = |a: &Tensor, b: &Tensor| a.equal(b);
        assert!(same(&Guard::Identity.apply(&reference, &y), &y));
        assert!(same(
            &Guard::Budget(9.0).apply(&reference, &y),
            &budget(&y, 9.0)
        ));
        assert!(same(
            &Guard::BudgetDensity(2.0).apply(&reference, &y),
            &budget_density(&y, 2.0)
        ));
        assert!(same(
            &Guard::Conserve.apply(&reference, &y),
            &conserve(&reference, &y)
        ));
        assert!(same(
            &Guard::ConserveDensity.apply(&reference, &y),
            &conserve_density(&reference, &y)
        ));
        assert!(same(
            &Guard::Rmsnorm.apply(&reference, &y),
            &rms_normalise(&y)
        ));
        assert!(same(
            &Guard::Layernorm.apply(&reference, &y),
            &layer_normalise(&y)
        ));
        // Conservation takes the reference's energy: 1 and 4 here.
        let e = energy(&Guard::Conserve.apply(&reference, &y));
        assert!(
            (e.double_value(&[0]) - 1.0).abs() < 1e-6 && (e.double_value(&[1]) - 4.0).abs() < 1e-5
        );
    }
}
