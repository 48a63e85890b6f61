//! The boundary noise models of the paper's §3.3, applied to a row-major `[n, d]` batch.
//!
//! | kind | ε | energy |
//! |---|---|---|
//! | `gaussian` | independent `N(0, σ²)` per element and sample | additive |
//! | `systematic_bias` | one `b ~ N(0, σ²I)` drawn per call, added to every sample | additive |
//! | `adversarial` | `σ·‖x‖·x̂ = σ·x` (along the activation) | additive, deterministic |
//! | `dropout` | each element zeroed with probability σ, no rescaling | removing |
//! | `depth_drift` | one `N(0, σ²)` offset on the third (z) component of each 3-D sample | either |
//! | `gaussian_energy` | a Gaussian direction of norm `σ·‖x‖` per sample (the attacks' energy) | additive |
//! | `pgd`, `pgd_margin`, `pgd_direction` | attacks of norm ≤ `σ·‖x‖`, computed through the model (Experiment 7) | chosen |
//! | `pgd_transfer` | `pgd` crafted on the same weights run as the baseline (no guard), applied to the model as it is | chosen |
//!
//! The attacks are not draws: they need the model's gradient, so `ecnp-vision`'s `attack` computes
//! them and [`Noise::apply`] refuses them.
//!
//! "Per call" is the evaluation: the caller draws one bias per (model, noise, σ) by seeding the
//! generator from those and applying the noise once per batch with a generator it keeps for the whole
//! evaluation — see [`Noise::apply_with_bias`] to hold the bias fixed across batches.

use rand::Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

use crate::energy::{Scalar, batch_len};
use crate::error::CoreError;

crate::closed_set! {
    /// Which noise model.
    pub enum NoiseKind: "noise kind" {
        /// `ε ~ N(0, σ²I)` per sample.
        Gaussian => "gaussian",
        /// One `b ~ N(0, σ²I)` for all samples.
        SystematicBias => "systematic_bias",
        /// `ε = σ·x`.
        Adversarial => "adversarial",
        /// Zero each element with probability σ.
        Dropout => "dropout",
        /// One `N(0, σ²)` offset on z of each 3-D point.
        DepthDrift => "depth_drift",
        /// `ε = σ·‖x‖·g/‖g‖`, `g ~ N(0, I)`: random noise of exactly the attacks' energy.
        GaussianEnergy => "gaussian_energy",
        /// L2 PGD on the cross-entropy, `‖ε‖ ≤ σ‖x‖`, through the model and its guard.
        Pgd => "pgd",
        /// L2 PGD on Carlini–Wagner's margin, the same budget.
        PgdMargin => "pgd_margin",
        /// L2 PGD on the cross-entropy restricted to `‖x + ε‖ = ‖x‖`, the same chord budget.
        PgdDirection => "pgd_direction",
        /// `Pgd` crafted on a surrogate (the same weights without the condition's operators, the
        /// baseline's computation) and applied to the model with them: a check for masked gradients.
        PgdTransfer => "pgd_transfer",
    }
}

impl NoiseKind {
    /// Whether it is an attack, computed through the model rather than drawn.
    pub fn is_attack(self) -> bool {
        matches!(
            self,
            NoiseKind::Pgd
                | NoiseKind::PgdMargin
                | NoiseKind::PgdDirection
                | NoiseKind::PgdTransfer
        )
    }

    /// Whether its size is relative to each sample's norm (`σ·‖x‖`): the attacks, the adversarial
    /// noise and the random noise of the attacks' energy. Only such a perturbation, or an
    /// SNR-matched one, has a budget reference ([`BudgetRef`]) to choose.
    pub fn is_norm_relative(self) -> bool {
        self.is_attack() || matches!(self, NoiseKind::Adversarial | NoiseKind::GaussianEnergy)
    }

    /// The paper's label for tables.
    pub fn label(self) -> &'static str {
        match self {
            NoiseKind::Gaussian => "Gaussian",
            NoiseKind::SystematicBias => "Systematic Bias",
            NoiseKind::Adversarial => "Adversarial",
            NoiseKind::Dropout => "Dropout",
            NoiseKind::DepthDrift => "Depth drift",
            NoiseKind::GaussianEnergy => "Gaussian, the attacks' energy",
            NoiseKind::Pgd => "PGD (cross-entropy)",
            NoiseKind::PgdMargin => "PGD (margin)",
            NoiseKind::PgdDirection => "PGD, direction only",
            NoiseKind::PgdTransfer => "PGD, transferred from the unguarded computation",
        }
    }
}

/// A noise model at one level σ.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Noise {
    /// Which model.
    pub kind: NoiseKind,
    /// Its level: a standard deviation, a relative magnitude (adversarial) or a probability (dropout).
    pub sigma: f64,
}

/// The largest usable noise level. The noise and the energies computed from it are f32 tensors:
/// a Gaussian draw beyond 8 standard deviations has probability ~1e-15, so a noise element is at
/// most 8σ, and the energy of a sample of up to 2²⁰ slots (ResNet-18's first boundary at full
/// width has 65,536) at most 2²⁰·64·σ², finite in f32 (< 3.4e38) while σ < 2.2e15. A larger σ
/// would turn energies into inf and accuracies into an artefact of the overflow; 1e15 is the
/// round number below that bound.
pub const SIGMA_MAX: f64 = 1e15;

impl Noise {
    /// A checked noise model: σ finite, in [0, [`SIGMA_MAX`]], and ≤ 1 for dropout.
    pub fn new(kind: NoiseKind, sigma: f64) -> Result<Self, CoreError> {
        if !sigma.is_finite() || sigma < 0.0 {
            return Err(CoreError::BadSigma {
                kind: kind.name(),
                sigma,
                why: "must be finite and >= 0",
            });
        }
        if sigma > SIGMA_MAX {
            return Err(CoreError::BadSigma {
                kind: kind.name(),
                sigma,
                why: "exceeds 1e15, the largest usable level (beyond it the noise's energy overflows f32)",
            });
        }
        if kind == NoiseKind::Dropout && sigma > 1.0 {
            return Err(CoreError::BadSigma {
                kind: kind.name(),
                sigma,
                why: "is a probability in [0, 1]",
            });
        }
        Ok(Noise { kind, sigma })
    }

    /// Draw the systematic bias vector `b ~ N(0, σ²I)` of length `d` (used by
    /// [`Noise::apply_with_bias`]).
    pub fn draw_bias<R: Rng>(&self, d: usize, rng: &mut R) -> Vec<f64> {
        (0..d)
            .map(|_| self.sigma * rng.sample::<f64, _>(StandardNormal))
            .collect()
    }

    /// Apply the noise in place to the batch `x` of samples of length `d`. A systematic bias is drawn
    /// afresh on each call (one per call, shared by the call's samples).
    pub fn apply<T: Scalar, R: Rng>(
        &self,
        x: &mut [T],
        d: usize,
        rng: &mut R,
    ) -> Result<(), CoreError> {
        let bias = match self.kind {
            NoiseKind::SystematicBias => Some(self.draw_bias(d, rng)),
            _ => None,
        };
        self.apply_with_bias(x, d, bias.as_deref(), rng)
    }

    /// As [`Noise::apply`], but a systematic bias uses the given vector (drawn once per evaluation by
    /// [`Noise::draw_bias`]), so that every batch of an evaluation sees the same offset.
    pub fn apply_with_bias<T: Scalar, R: Rng>(
        &self,
        x: &mut [T],
        d: usize,
        bias: Option<&[f64]>,
        rng: &mut R,
    ) -> Result<(), CoreError> {
        batch_len(x.len(), d)?;
        let s = self.sigma;
        match self.kind {
            NoiseKind::Gaussian => {
                for v in x.iter_mut() {
                    let e: f64 = rng.sample(StandardNormal);
                    *v = T::from_f64(v.to_f64() + s * e);
                }
            }
            NoiseKind::SystematicBias => {
                let drawn;
                let b = match bias {
                    Some(b) => {
                        if b.len() != d {
                            return Err(CoreError::LengthMismatch {
                                left: b.len(),
                                right: d,
                            });
                        }
                        b
                    }
                    None => {
                        drawn = self.draw_bias(d, rng);
                        &drawn
                    }
                };
                for row in x.chunks_exact_mut(d) {
                    for (v, bi) in row.iter_mut().zip(b) {
                        *v = T::from_f64(v.to_f64() + bi);
                    }
                }
            }
            NoiseKind::Adversarial => {
                for v in x.iter_mut() {
                    *v = T::from_f64(v.to_f64() * (1.0 + s));
                }
            }
            NoiseKind::Dropout => {
                for v in x.iter_mut() {
                    if rng.random::<f64>() < s {
                        *v = T::from_f64(0.0);
                    }
                }
            }
            NoiseKind::DepthDrift => {
                if d != 3 {
                    return Err(CoreError::WrongSampleLen {
                        kind: self.kind.name(),
                        needed: 3,
                        got: d,
                    });
                }
                for row in x.chunks_exact_mut(3) {
                    let e: f64 = rng.sample(StandardNormal);
                    row[2] = T::from_f64(row[2].to_f64() + s * e);
                }
            }
            NoiseKind::GaussianEnergy => {
                for row in x.chunks_exact_mut(d) {
                    let g: Vec<f64> = (0..d).map(|_| rng.sample(StandardNormal)).collect();
                    let (gn, xn) = (
                        g.iter().map(|v| v * v).sum::<f64>().sqrt(),
                        row.iter().map(|v| v.to_f64().powi(2)).sum::<f64>().sqrt(),
                    );
                    let scale = if gn > 0.0 { s * xn / gn } else { 0.0 };
                    for (v, gi) in row.iter_mut().zip(&g) {
                        *v = T::from_f64(v.to_f64() + scale * gi);
                    }
                }
            }
            // At σ = 0 an attack has no budget: the identity, like every other kind.
            NoiseKind::Pgd
            | NoiseKind::PgdMargin
            | NoiseKind::PgdDirection
            | NoiseKind::PgdTransfer
                if s != 0.0 =>
            {
                return Err(CoreError::NeedsModel {
                    kind: self.kind.name(),
                });
            }
            NoiseKind::Pgd
            | NoiseKind::PgdMargin
            | NoiseKind::PgdDirection
            | NoiseKind::PgdTransfer => {}
        }
        Ok(())
    }
}

crate::closed_set! {
    /// Where noise is injected.
    pub enum Boundaries: "boundaries" {
        /// Boundary 0 only (after module A / the first stage boundary): Experiments 1 and 3.
        First => "first",
        /// Every boundary (Experiments 2 and 4).
        Every => "every",
    }
}

crate::closed_set! {
    /// What a perturbation's size is measured against at boundary 0 (its "budget reference"): the
    /// noise a guard faces is like for like only when every guard's is measured on the same
    /// tensor and the same part of the signal.
    #[derive(Default)]
    pub enum BudgetRef: "budget reference" {
        /// The seam's signal as it crosses the boundary, after the condition's entry operator (the
        /// paper's protocol, and the default): `ε = σ·‖x‖`, an SNR-matched σ × RMS(x).
        #[default]
        Signal => "signal",
        /// The upstream module's raw output before any entry operator, the same tensor for every
        /// guard: the perturbation lands on it, `ε = σ·‖f‖` (σ × RMS(f) when SNR-matched), and the
        /// condition's entry operator and guard act on what arrives.
        Upstream => "upstream",
        /// The signal with its per-sample mean removed, the part a LayerNorm keeps:
        /// `ε = σ·‖x − mean(x)‖`, σ × std(x).
        Centred => "centred",
    }
}

impl BudgetRef {
    /// Whether it is the default (the paper's, left out of files and labels).
    pub fn is_signal(&self) -> bool {
        *self == BudgetRef::Signal
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::seeded;

    fn ramp(n: usize) -> Vec<f64> {
        (0..n).map(|i| (i as f64 * 0.37).sin()).collect()
    }

    fn noise(kind: NoiseKind, sigma: f64) -> Noise {
        Noise::new(kind, sigma).unwrap()
    }

    #[test]
    fn sigma_beyond_what_f32_holds_is_refused_naming_the_limit() {
        assert!(Noise::new(NoiseKind::Gaussian, SIGMA_MAX).is_ok());
        let err = Noise::new(NoiseKind::Gaussian, 1e300)
            .unwrap_err()
            .to_string();
        assert_eq!(
            err,
            "noise level σ = 1e300 is invalid for gaussian: exceeds 1e15, the largest usable level (beyond it the noise's energy overflows f32)"
        );
        assert!(
            err.contains(&format!("{SIGMA_MAX:e}")),
            "the message names SIGMA_MAX itself"
        );
        // The bound's arithmetic: at SIGMA_MAX, 2^20 slots of 8σ each still have a finite energy.
        assert!(((1u64 << 20) as f64 * 64.0 * SIGMA_MAX * SIGMA_MAX) < f32::MAX as f64);
        assert!(Noise::new(NoiseKind::Adversarial, f64::INFINITY).is_err());
    }

    #[test]
    fn gaussian_has_the_right_variance() {
        let x = ramp(200 * 64);
        let mut y = x.clone();
        noise(NoiseKind::Gaussian, 0.5)
            .apply(&mut y, 64, &mut seeded(1))
            .unwrap();
        let diffs: Vec<f64> = y.iter().zip(&x).map(|(a, b)| a - b).collect();
        let mean = diffs.iter().sum::<f64>() / diffs.len() as f64;
        let var = diffs.iter().map(|d| (d - mean).powi(2)).sum::<f64>() / (diffs.len() - 1) as f64;
        // 12,800 draws: the sample variance is within ±4% of 0.25 with overwhelming probability.
        assert!((var - 0.25).abs() < 0.01, "variance {var}");
        assert!(mean.abs() < 0.02, "mean {mean}");
    }

    #[test]
    fn systematic_bias_is_identical_across_samples() {
        let x = ramp(50 * 16);
        let mut y = x.clone();
        noise(NoiseKind::SystematicBias, 0.3)
            .apply(&mut y, 16, &mut seeded(2))
            .unwrap();
        let offsets: Vec<Vec<f64>> = y
            .chunks(16)
            .zip(x.chunks(16))
            .map(|(a, b)| a.iter().zip(b).map(|(u, v)| u - v).collect())
            .collect();
        for o in &offsets[1..] {
            for (a, b) in o.iter().zip(&offsets[0]) {
                assert!((a - b).abs() < 1e-12);
            }
        }
        assert!(offsets[0].iter().any(|v| v.abs() > 1e-3));
        // A fixed bias passed in is used exactly.
        let mut z = vec![0.0f32; 6];
        noise(NoiseKind::SystematicBias, 1.0)
            .apply_with_bias(&mut z, 3, Some(&[1.0, 2.0, 3.0]), &mut seeded(0))
            .unwrap();
        assert_eq!(z, vec![1.0, 2.0, 3.0, 1.0, 2.0, 3.0]);
    }

    #[test]
    fn adversarial_scales_exactly() {
        let mut y = vec![1.0f32, -2.0, 0.5];
        noise(NoiseKind::Adversarial, 0.2)
            .apply(&mut y, 3, &mut seeded(0))
            .unwrap();
        assert_eq!(y, vec![1.2, -2.4, 0.6]);
    }

    #[test]
    fn dropout_zero_fraction_and_no_rescaling() {
        let x = vec![1.0f64; 20_000];
        let mut y = x.clone();
        noise(NoiseKind::Dropout, 0.3)
            .apply(&mut y, 100, &mut seeded(3))
            .unwrap();
        let zeros = y.iter().filter(|v| **v == 0.0).count() as f64 / y.len() as f64;
        assert!((zeros - 0.3).abs() < 0.015, "zero fraction {zeros}");
        assert!(y.iter().all(|v| *v == 0.0 || *v == 1.0));
    }

    #[test]
    fn depth_drift_moves_only_z() {
        let x = ramp(3 * 2000);
        let mut y = x.clone();
        noise(NoiseKind::DepthDrift, 0.04)
            .apply(&mut y, 3, &mut seeded(4))
            .unwrap();
        let mut dz = vec![];
        for (a, b) in y.chunks(3).zip(x.chunks(3)) {
            assert_eq!(a[0], b[0]);
            assert_eq!(a[1], b[1]);
            dz.push(a[2] - b[2]);
        }
        let var = dz.iter().map(|d| d * d).sum::<f64>() / dz.len() as f64;
        assert!((var.sqrt() - 0.04).abs() < 0.003, "std {}", var.sqrt());
        let err = noise(NoiseKind::DepthDrift, 0.1).apply(&mut [0.0f32; 8], 4, &mut seeded(0));
        assert_eq!(
            err,
            Err(CoreError::WrongSampleLen {
                kind: "depth_drift",
                needed: 3,
                got: 4
            })
        );
    }

    #[test]
    fn the_equal_energy_gaussian_has_norm_sigma_x_and_the_attacks_are_refused_as_draws() {
        let x = ramp(40);
        let mut y = x.clone();
        noise(NoiseKind::GaussianEnergy, 0.2)
            .apply(&mut y, 8, &mut seeded(3))
            .unwrap();
        for (a, b) in x.chunks(8).zip(y.chunks(8)) {
            let n = |v: &[f64]| v.iter().map(|t| t * t).sum::<f64>().sqrt();
            let e: Vec<f64> = a.iter().zip(b).map(|(p, q)| q - p).collect();
            // f64 arithmetic throughout: a few ulps.
            assert!(
                (n(&e) - 0.2 * n(a)).abs() < 1e-12,
                "{} vs {}",
                n(&e),
                0.2 * n(a)
            );
        }
        for kind in [
            NoiseKind::Pgd,
            NoiseKind::PgdMargin,
            NoiseKind::PgdDirection,
            NoiseKind::PgdTransfer,
        ] {
            assert!(kind.is_attack());
            assert_eq!(
                noise(kind, 0.2).apply(&mut ramp(8), 8, &mut seeded(0)),
                Err(CoreError::NeedsModel { kind: kind.name() })
            );
        }
        assert_eq!(
            "pgd_direction".parse::<NoiseKind>(),
            Ok(NoiseKind::PgdDirection)
        );
    }

    #[test]
    fn sigma_zero_is_the_identity() {
        for kind in NoiseKind::ALL {
            let x = ramp(12);
            let mut y = x.clone();
            noise(kind, 0.0).apply(&mut y, 3, &mut seeded(5)).unwrap();
            assert_eq!(x, y, "{kind}");
        }
    }

    #[test]
    fn same_seed_same_noise() {
        let mut a = ramp(64);
        let mut b = ramp(64);
        noise(NoiseKind::Gaussian, 0.1)
            .apply(&mut a, 8, &mut seeded(9))
            .unwrap();
        noise(NoiseKind::Gaussian, 0.1)
            .apply(&mut b, 8, &mut seeded(9))
            .unwrap();
        assert_eq!(a, b);
    }

    #[test]
    fn bad_levels_are_rejected() {
        assert!(Noise::new(NoiseKind::Dropout, 1.5).is_err());
        assert!(Noise::new(NoiseKind::Gaussian, -0.1).is_err());
        assert!(Noise::new(NoiseKind::Gaussian, f64::NAN).is_err());
        assert_eq!("dropout".parse::<NoiseKind>(), Ok(NoiseKind::Dropout));
        assert!(
            "salt"
                .parse::<NoiseKind>()
                .unwrap_err()
                .to_string()
                .contains("gaussian")
        );
    }
}
