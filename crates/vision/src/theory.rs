//! The paper's theory, measured on trained models.
//!
//! * **Theorem 2.1** (§2.4): after the budget `B(x + ε, E0)` on a clean `x` of energy `E0`, the
//!   noise left is `s·ε` with `s² = E0/E(x + ε)`, and the theorem says `E(s·ε) = E0·E(ε)/(E0 +
//!   E(ε)) < E(ε)` when `⟨x, ε⟩ = 0`. On a trained conservation pipeline we inject Gaussian noise at
//!   boundary 0 and measure, per sample, `E(ε)`, `E(s·ε)`, the theorem's value, their ratio, the
//!   share of samples at or below it, the share strictly attenuated (`E(s·ε) < E(ε)`), and the
//!   energy of the actual error `E(B(x + ε) − x)` (what reaches the next block).
//! * **Eq. 1** (§1): noise energy after K blocks is at most `Π_k σ_max(W_k)² · E(ε_0)`. On a trained
//!   baseline we inject at boundary 0 only and measure the noise energy `E(x̃_k − x_k)` at every later
//!   boundary k, against the product of the blocks' squared spectral norms with BatchNorm folded in
//!   (evaluation mode; ReLU is 1-Lipschitz, so the bound must hold for every sample).

use ecnp_core::results::{AttenuationRow, CompoundingRow};
use ecnp_core::rng::{derive_seed, seeded};
use ecnp_core::{Noise, NoiseKind};
use tch::{Kind, Tensor};

use crate::error::VisionError;
use crate::eval::Front;
use crate::model::{BoundaryNet, Condition};
use crate::noise;
use crate::ops;

/// What [`with_noise_at_first`] hands each front batch: the clean boundary-0 activation, the noise,
/// and the clean and noisy tail outputs' boundaries.
type Visit<'a> = &'a mut dyn FnMut(&Tensor, &Tensor, &[Tensor], &[Tensor]);

/// Gaussian noise of level `sigma` at boundary 0 of every front batch, each batch handed to `each`.
fn with_noise_at_first(
    net: &dyn BoundaryNet,
    condition: &Condition,
    front: &Front,
    sigma: f64,
    seed: u64,
    each: Visit<'_>,
) -> Result<(), VisionError> {
    let _g = tch::no_grad_guard();
    let noise = Noise::new(NoiseKind::Gaussian, sigma)?;
    let mut rng = seeded(seed);
    for f in &front.features {
        let clean = net.tail(f, condition, false, &mut |_, _| Ok(None))?;
        let mut captured: Option<(Tensor, Tensor)> = None;
        let noisy = net.tail(f, condition, false, &mut |k, x| {
            if k > 0 {
                return Ok(None);
            }
            let y = noise::apply(x, &noise, None, &mut rng)?;
            captured = Some((x.shallow_clone(), &y - x));
            Ok(Some(y))
        })?;
        let (x, eps) = captured.expect("boundary 0 is always crossed");
        each(&x, &eps, &clean.boundaries, &noisy.boundaries);
    }
    Ok(())
}

fn values(t: &Tensor) -> Vec<f64> {
    let t = t.to_kind(Kind::Double).flatten(0, -1);
    Vec::<f64>::try_from(&t).expect("a double tensor converts")
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len().max(1) as f64
}

/// Theorem 2.1 on a conservation (or l2fixed) pipeline at `sigma`: one row (model fields filled by
/// the caller's `row`).
pub fn attenuation(
    net: &dyn BoundaryNet,
    condition: &Condition,
    front: &Front,
    sigma: f64,
    seed: u64,
    row: AttenuationRow,
) -> Result<AttenuationRow, VisionError> {
    let (mut n_in, mut n_cons, mut bound, mut ratio, mut dev) =
        (vec![], vec![], vec![], vec![], vec![]);
    with_noise_at_first(
        net,
        condition,
        front,
        sigma,
        seed,
        &mut |x, eps, _clean, noisy| {
            let e0 = ops::energy(x);
            let e_eps = ops::energy(eps);
            let b0 = &noisy[0];
            // s² = E(B(x + ε)) / E(x + ε): the budget's own scale factor, read off its output.
            let s2 = ops::energy(b0) / ops::energy(&(x + eps)).clamp_min(ecnp_core::ENERGY_FLOOR);
            let cons = &s2 * &e_eps;
            let theorem = &e0 * &e_eps / (&e0 + &e_eps);
            n_in.extend(values(&e_eps));
            n_cons.extend(values(&cons));
            bound.extend(values(&theorem));
            ratio.extend(values(&(&cons / theorem.clamp_min(1e-30))));
            dev.extend(values(&ops::energy(&(b0 - x))));
        },
    )?;
    let n = n_in.len() as f64;
    let within = n_cons
        .iter()
        .zip(&bound)
        .filter(|(c, b)| **c <= **b * (1.0 + 1e-6))
        .count() as f64
        / n;
    let attenuated = n_cons.iter().zip(&n_in).filter(|(c, e)| c < e).count() as f64 / n;
    Ok(AttenuationRow {
        sigma,
        noise_energy: mean(&n_in),
        conserved_energy: mean(&n_cons),
        theorem_energy: mean(&bound),
        mean_ratio: mean(&ratio),
        share_within: within,
        share_attenuated: attenuated,
        error_energy: mean(&dev),
        samples: n_in.len(),
        ..row
    })
}

/// Eq. 1 on a pipeline: noise at boundary 0, its energy measured at every boundary, against the
/// product of the blocks' squared spectral norms `gains` (one per block). One row per boundary.
pub fn compounding(
    net: &dyn BoundaryNet,
    condition: &Condition,
    front: &Front,
    sigma: f64,
    seed: u64,
    gains: &[f64],
    row: &CompoundingRow,
) -> Result<Vec<CompoundingRow>, VisionError> {
    let k_max = net.boundaries();
    let mut energy = vec![vec![]; k_max];
    let mut within = vec![0usize; k_max];
    let mut n0 = vec![];
    let bounds: Vec<f64> = (0..k_max).map(|k| gains[..k].iter().product()).collect();
    with_noise_at_first(
        net,
        condition,
        front,
        sigma,
        seed,
        &mut |_x, eps, clean, noisy| {
            let e0 = values(&ops::energy(eps));
            for k in 0..k_max {
                let ek = values(&ops::energy(&(&noisy[k] - &clean[k])));
                within[k] += ek
                    .iter()
                    .zip(&e0)
                    .filter(|(a, b)| **a <= bounds[k] * **b * (1.0 + 1e-4) + 1e-9)
                    .count();
                energy[k].extend(ek);
            }
            n0.extend(e0);
        },
    )?;
    let base = mean(&n0);
    Ok((0..k_max)
        .map(|k| CompoundingRow {
            sigma,
            boundary: k,
            noise_energy: mean(&energy[k]),
            measured_gain: mean(&energy[k]) / base,
            bound_gain: bounds[k],
            share_within: within[k] as f64 / n0.len() as f64,
            ..row.clone()
        })
        .collect())
}

/// The seed of a theory measurement's noise for a model.
pub fn seed(model_seed: u64, model_key: &str, what: &str, sigma: f64) -> u64 {
    derive_seed(model_seed, &format!("theory/{model_key}/{what}/{sigma}"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval;
    use crate::model::{Arch, InitScheme, PipelineConfig};
    use tch::{Device, nn};

    fn model(depth: usize) -> (nn::VarStore, Box<dyn BoundaryNet>, Tensor, Tensor) {
        let _rng = crate::model::init::seed_global_generator(5);
        let vs = nn::VarStore::new(Device::Cpu);
        let net =
            Arch::Pipeline(PipelineConfig::plain(depth, 64)).init(&vs.root(), InitScheme::Pytorch);
        let x = Tensor::randn([200, 3, 32, 32], (Kind::Float, Device::Cpu));
        let y = Tensor::zeros([200], (Kind::Int64, Device::Cpu));
        (vs, net, x, y)
    }

    #[test]
    fn the_budget_keeps_what_theorem_2_1_says_when_noise_dominates() {
        // At σ = 1 on d = 64, E(ε) ≈ 64 = E0 and ⟨x, ε⟩ is small beside it: the measured noise left
        // is the theorem's to a few percent, and every sample is attenuated.
        let (_vs, net, x, y) = model(2);
        let c = Condition::Conservation { e0: 64.0 };
        let front = eval::front(net.as_ref(), &c, &x, &y, 100);
        let r = attenuation(net.as_ref(), &c, &front, 1.0, 9, AttenuationRow::default()).unwrap();
        assert_eq!(r.samples, 200);
        assert!(
            (r.noise_energy / 64.0 - 1.0).abs() < 0.05,
            "E(ε) {}",
            r.noise_energy
        );
        assert!((r.mean_ratio - 1.0).abs() < 0.1, "ratio {}", r.mean_ratio);
        assert!((r.conserved_energy / r.theorem_energy - 1.0).abs() < 0.1);
        assert_eq!(r.share_attenuated, 1.0);
        assert!(
            r.share_within > 0.2 && r.share_within < 0.8,
            "about half align with x: {}",
            r.share_within
        );
        // The budget's output has energy E0, so the error is at most (2·√E0)² = 4·E0.
        assert!(r.error_energy > 0.0 && r.error_energy < 4.0 * 64.0);
    }

    #[test]
    fn eq_1_bounds_every_sample_of_a_baseline() {
        let (_vs, net, x, y) = model(4);
        let front = eval::front(net.as_ref(), &Condition::Baseline, &x, &y, 100);
        let gains = net.block_gains().unwrap();
        let rows = compounding(
            net.as_ref(),
            &Condition::Baseline,
            &front,
            0.5,
            3,
            &gains,
            &CompoundingRow::default(),
        )
        .unwrap();
        assert_eq!(rows.len(), 4);
        assert_eq!(rows[0].measured_gain, 1.0);
        assert_eq!(rows[0].bound_gain, 1.0);
        for r in &rows {
            assert_eq!(
                r.share_within, 1.0,
                "boundary {}: {} vs bound {}",
                r.boundary, r.measured_gain, r.bound_gain
            );
            assert!(r.measured_gain <= r.bound_gain * (1.0 + 1e-4));
        }
        // The bound is the product of the gains: boundary 3 has passed all three blocks.
        assert!(
            (rows[3].bound_gain - gains.iter().product::<f64>()).abs() < 1e-12 * rows[3].bound_gain
        );
    }
}
