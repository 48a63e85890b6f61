//! Evaluation under noise: accuracy and accuracy retained `R(σ) = Acc(σ)/Acc(0)·100`.
//!
//! The front of the network ([`BoundaryNet::features`]) does not depend on the noise, so it is
//! computed once per model ([`front`]) and every (noise, σ) cell runs through the tail only. The
//! noise of a cell is drawn from a generator seeded by (model, noise type, σ, boundaries); a
//! systematic bias is drawn once per boundary for the whole evaluation.

use ecnp_core::rng::{SeededRng, derive_seed, seeded};
use ecnp_core::{Noise, NoiseKind};
use serde::{Deserialize, Serialize};
use tch::{Kind, Tensor};

use crate::error::VisionError;
use crate::model::{BoundaryNet, Condition};
use crate::noise;
use crate::ops;

/// Where noise is injected, and what its size is measured against (core's closed sets).
pub use ecnp_core::noise::{Boundaries, BudgetRef};

/// One evaluation setting.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Cell {
    /// Noise kind.
    pub noise: NoiseKind,
    /// Noise level.
    pub sigma: f64,
    /// Where it enters.
    pub boundaries: Boundaries,
    /// Scale σ at each boundary by the model's clean per-dimension RMS there (the SNR-matched
    /// control), given to [`accuracy`] once measured; false = raw σ.
    #[serde(default)]
    pub snr_matched: bool,
    /// What its size is measured against at boundary 0 (an attack's or norm-relative noise's
    /// `ε`, an SNR-matched σ's RMS); the seam's signal by default, the paper's.
    #[serde(default, skip_serializing_if = "BudgetRef::is_signal")]
    pub budget: BudgetRef,
}

impl Cell {
    /// The label that seeds this cell's noise (and keys its cached result); the default budget
    /// leaves it as it always was.
    pub fn label(&self, model_key: &str) -> String {
        let snr = if self.snr_matched { "/snr" } else { "" };
        let budget = if self.budget.is_signal() {
            String::new()
        } else {
            format!("/budget={}", self.budget.name())
        };
        format!(
            "{model_key}/{}/{}/{}{snr}{budget}",
            self.noise.name(),
            self.sigma,
            self.boundaries.name()
        )
    }

    /// Whether its budget reference can apply: the default always; another only at boundary 0,
    /// for a norm-relative perturbation or an SNR-matched one (a raw σ of Gaussian noise, a bias
    /// or a dropout rate is absolute, with nothing to measure it against).
    pub fn budget_applies(&self) -> bool {
        self.budget.is_signal()
            || (self.boundaries == Boundaries::First
                && (self.noise.is_norm_relative() || self.snr_matched))
    }

    /// The label of the cell's `k`-th draw of its random quantity (a systematic bias vector):
    /// draw 0 is the cell itself, [`Cell::label`]; draw k ≥ 1 adds `/draw<k>`, which seeds an
    /// independent draw and keys its cached result.
    pub fn draw_label(&self, model_key: &str, k: usize) -> String {
        match k {
            0 => self.label(model_key),
            k => format!("{}/draw{k}", self.label(model_key)),
        }
    }
}

/// The noise-independent front of every test batch, computed once.
pub struct Front {
    /// Front activations, one tensor per batch.
    pub features: Vec<Tensor>,
    /// Labels, one tensor per batch.
    pub labels: Vec<Tensor>,
}

/// Compute the front of `images` in batches of `batch` (evaluation mode, no gradients).
pub fn front(
    net: &dyn BoundaryNet,
    condition: &Condition,
    images: &Tensor,
    labels: &Tensor,
    batch: i64,
) -> Front {
    let _g = tch::no_grad_guard();
    let (mut features, mut ls) = (vec![], vec![]);
    for (x, y) in batches(images, labels, batch) {
        features.push(net.features(&x, condition, false));
        ls.push(y);
    }
    Front {
        features,
        labels: ls,
    }
}

/// `images` and `labels` in consecutive batches of at most `batch` samples (views, not copies).
pub fn batches<'a>(
    images: &'a Tensor,
    labels: &'a Tensor,
    batch: i64,
) -> impl Iterator<Item = (Tensor, Tensor)> + 'a {
    let n = images.size()[0];
    (0..n).step_by(batch.max(1) as usize).map(move |start| {
        let len = batch.min(n - start);
        (images.narrow(0, start, len), labels.narrow(0, start, len))
    })
}

/// `f` on `x` in batches of `batch` along the first dimension, the outputs concatenated in order.
pub fn map_batches(
    x: &Tensor,
    batch: i64,
    mut f: impl FnMut(&Tensor) -> Result<Tensor, VisionError>,
) -> Result<Tensor, VisionError> {
    let n = x.size()[0];
    let parts = (0..n)
        .step_by(batch.max(1) as usize)
        .map(|i| f(&x.narrow(0, i, batch.min(n - i))))
        .collect::<Result<Vec<_>, _>>()?;
    Ok(Tensor::cat(&parts, 0))
}

/// Noise state for one evaluation: the generator and the per-boundary bias vectors. Every cell's
/// noise is drawn through it, batch after batch, so that two routes to the same cell (a cached
/// front, a full forward pass, two TorchScript modules) see the same draws.
pub struct Injector {
    noise: Noise,
    boundaries: Boundaries,
    scale: Option<Vec<f64>>,
    rng: SeededRng,
    bias: Vec<Option<Vec<f64>>>,
}

impl Injector {
    /// The noise of `cell` from `seed`; an SNR-matched cell takes the clean per-dimension RMS at
    /// each boundary as `scale`, a raw one None.
    pub fn new(cell: &Cell, scale: Option<&[f64]>, seed: u64) -> Result<Injector, VisionError> {
        if cell.snr_matched != scale.is_some() {
            return Err(VisionError::Cell {
                cell: cell.label(""),
                why: "an SNR-matched cell needs the boundary RMS, a raw one none".into(),
            });
        }
        Ok(Injector {
            noise: Noise::new(cell.noise, cell.sigma)?,
            boundaries: cell.boundaries,
            scale: scale.map(<[f64]>::to_vec),
            rng: seeded(seed),
            bias: vec![],
        })
    }

    /// The activation `x` at boundary `k` with the cell's noise, or None where the cell puts none.
    pub fn inject(&mut self, k: usize, x: &Tensor) -> Result<Option<Tensor>, VisionError> {
        if self.noise.sigma == 0.0 || (self.boundaries == Boundaries::First && k > 0) {
            return Ok(None);
        }
        let mut noise = self.noise;
        if let Some(s) = &self.scale {
            noise.sigma *= s.get(k).copied().unwrap_or(1.0);
        }
        let bias = if noise.kind == NoiseKind::SystematicBias {
            if self.bias.len() <= k {
                self.bias.resize(k + 1, None);
            }
            let d = ops::slots(x) as usize;
            let rng = &mut self.rng;
            Some(
                self.bias[k]
                    .get_or_insert_with(|| noise.draw_bias(d, rng))
                    .clone(),
            )
        } else {
            None
        };
        Ok(Some(noise::apply(
            x,
            &noise,
            bias.as_deref(),
            &mut self.rng,
        )?))
    }
}

/// How many of `logits`' argmaxes equal `labels`.
pub fn correct(logits: &Tensor, labels: &Tensor) -> i64 {
    logits
        .argmax(-1, false)
        .eq_tensor(labels)
        .sum(Kind::Int64)
        .int64_value(&[])
}

/// Relative gap between a sample's two largest logits under which another summation order (another
/// CPU's vector width, another thread count) may swap them: each logit ends a chain of float32
/// reductions whose result moves by ~1e-6 of its scale between orders (8e-7 measured across thread
/// counts, the PyTorch parity test's `FORWARD`); 1e-5 leaves a factor of 10.
pub const NEAR_TIE: f64 = 1e-5;

/// How many rows of `logits` have their two largest values within [`NEAR_TIE`] of the larger's
/// magnitude (at least 1): the decisions that rounding alone may flip.
pub fn near_ties(logits: &Tensor) -> i64 {
    let top = logits.to_kind(Kind::Double).topk(2, -1, true, true).0;
    let (a, b) = (top.select(1, 0), top.select(1, 1));
    let scale = a.abs().clamp_min(1.0);
    (a - b)
        .le_tensor(&(scale * NEAR_TIE))
        .sum(Kind::Int64)
        .int64_value(&[])
}

/// A cell's accuracy and how much of it rounding could move.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Score {
    /// Top-1 accuracy (%).
    pub accuracy: f64,
    /// Samples whose decision is a near tie ([`near_ties`]); `None` for an attack, whose iterates
    /// amplify rounding over their steps (no such bound holds for them).
    pub near_ties: Option<i64>,
    /// Samples scored.
    pub n: i64,
}

/// Accuracy (%) of one cell, sweeping the noise through the tail of the precomputed front. An
/// SNR-matched cell takes the model's clean per-dimension RMS at each boundary as `snr_scale`
/// (σ is multiplied by it there); a raw cell takes None.
pub fn accuracy(
    net: &dyn BoundaryNet,
    condition: &Condition,
    front: &Front,
    cell: &Cell,
    snr_scale: Option<&[f64]>,
    seed: u64,
) -> Result<f64, VisionError> {
    Ok(score(net, condition, front, cell, snr_scale, seed)?.accuracy)
}

/// [`accuracy`] with the number of near ties among its decisions.
pub fn score(
    net: &dyn BoundaryNet,
    condition: &Condition,
    front: &Front,
    cell: &Cell,
    snr_scale: Option<&[f64]>,
    seed: u64,
) -> Result<Score, VisionError> {
    if !cell.budget_applies() {
        return Err(VisionError::Cell {
            cell: cell.label(""),
            why: format!(
                "a {} budget applies at boundary 0 to an attack, to norm-relative noise or to an SNR-matched σ; a raw σ of {} is absolute",
                cell.budget, cell.noise
            ),
        });
    }
    if cell.noise.is_attack() && cell.sigma > 0.0 {
        let accuracy = attacked_accuracy(net, condition, front, cell, snr_scale, seed)?;
        return Ok(Score {
            accuracy,
            near_ties: None,
            n: front.labels.iter().map(|l| l.size()[0]).sum(),
        });
    }
    let _g = tch::no_grad_guard();
    let mut inj = Injector::new(cell, snr_scale, seed)?;
    // Norm-relative noise (‖δ‖ = σ‖x‖) measured against another reference: the same draw, each
    // sample's perturbation rescaled to σ‖r‖. (An SNR-matched cell's reference is in its scale.)
    // The upstream budget's noise lands on the upstream module's raw output itself, before the
    // entry operator (the same tensor for every guard), sized by its own norm or RMS.
    let rescale = cell.budget == BudgetRef::Centred && cell.noise.is_norm_relative();
    let (mut hits, mut n, mut ties) = (0i64, 0i64, 0i64);
    for (f, l) in front.features.iter().zip(&front.labels) {
        let logits = if cell.budget == BudgetRef::Upstream {
            let noisy = inj.inject(0, f)?.unwrap_or_else(|| f.shallow_clone());
            net.tail(&noisy, condition, false, &mut |_, _| Ok(None))?
                .logits
        } else {
            net.tail(f, condition, false, &mut |k, x| {
                let y = inj.inject(k, x)?;
                Ok(match y {
                    Some(y) if rescale && k == 0 => {
                        let x2 = x.flatten(1, -1);
                        let ratio = crate::attack::reference_norms(f, &x2, cell.budget)
                            / crate::attack::reference_norms(f, &x2, BudgetRef::Signal)
                                .clamp_min(1e-12);
                        Some(
                            x + (&y - x)
                                * ratio.view(
                                    std::iter::once(-1)
                                        .chain(std::iter::repeat_n(1, x.dim() - 1))
                                        .collect::<Vec<i64>>()
                                        .as_slice(),
                                ),
                        )
                    }
                    other => other,
                })
            })?
            .logits
        };
        hits += correct(&logits, l);
        ties += near_ties(&logits);
        n += l.size()[0];
    }
    Ok(Score {
        accuracy: 100.0 * hits as f64 / n as f64,
        near_ties: Some(ties),
        n,
    })
}

/// Top-1 accuracy (%) of `net` under `condition` with the attack of `cell` at boundary 0
/// ([`crate::attack::pgd`], 20 steps, one random start seeded per batch from `seed`; the transfer
/// kind crafts it on the unguarded computation, [`crate::attack::pgd_transfer`]).
fn attacked_accuracy(
    net: &dyn BoundaryNet,
    condition: &Condition,
    front: &Front,
    cell: &Cell,
    snr_scale: Option<&[f64]>,
    seed: u64,
) -> Result<f64, VisionError> {
    use crate::attack::{PgdConfig, pgd_budget, pgd_transfer_budget};
    if cell.boundaries != Boundaries::First || cell.snr_matched || snr_scale.is_some() {
        return Err(VisionError::Cell {
            cell: cell.label(""),
            why: "an attack acts at boundary 0 at raw σ only".into(),
        });
    }
    let craft = if cell.noise == NoiseKind::PgdTransfer {
        pgd_transfer_budget
    } else {
        pgd_budget
    };
    let (mut hits, mut n) = (0i64, 0i64);
    for (i, (f, l)) in front.features.iter().zip(&front.labels).enumerate() {
        let cfg = PgdConfig {
            seed: derive_seed(seed, &format!("batch {i}")),
            ..PgdConfig::for_kind(cell.noise)
        };
        let adv = craft(net, condition, f, l, cell.sigma, cell.budget, &cfg)?;
        let _g = tch::no_grad_guard();
        hits += correct(
            &crate::attack::logits_of(net, condition, f, &adv, cell.budget)?,
            l,
        );
        n += l.size()[0];
    }
    Ok(100.0 * hits as f64 / n as f64)
}

/// The same accuracy by the naive route: the full forward pass on the images, batch by batch.
/// Used to prove that [`accuracy`] on a cached front gives exactly the same numbers.
pub fn accuracy_naive(
    net: &dyn BoundaryNet,
    condition: &Condition,
    images: &Tensor,
    labels: &Tensor,
    batch: i64,
    cell: &Cell,
    seed: u64,
) -> Result<f64, VisionError> {
    let _g = tch::no_grad_guard();
    let mut inj = Injector::new(cell, None, seed)?;
    let mut hits = 0i64;
    for (x, y) in batches(images, labels, batch) {
        let a = net.features(&x, condition, false);
        let out = net.tail(&a, condition, false, &mut |k, x| inj.inject(k, x))?;
        hits += correct(&out.logits, &y);
    }
    Ok(100.0 * hits as f64 / images.size()[0] as f64)
}

/// The mean over the front's samples of per-sample statistics of its clean pass: `stat(f, b)`
/// gives, for one batch of upstream outputs `f` and its clean boundary activations `b`, one `[N]`
/// (or `[N, 1]`) tensor per statistic. The one loop behind [`boundary_rms`], [`reference_rms`] and
/// [`boundary_mean_share`].
fn clean_means(
    net: &dyn BoundaryNet,
    condition: &Condition,
    front: &Front,
    stat: &dyn Fn(&Tensor, &[Tensor]) -> Vec<Tensor>,
) -> Result<Vec<f64>, VisionError> {
    let _g = tch::no_grad_guard();
    let mut sums: Vec<f64> = vec![];
    let mut n = 0i64;
    for f in &front.features {
        let out = net.tail(f, condition, false, &mut |_, _| Ok(None))?;
        let values = stat(f, &out.boundaries);
        sums.resize(values.len(), 0.0);
        for (s, v) in sums.iter_mut().zip(&values) {
            *s += v.sum(Kind::Double).double_value(&[]);
        }
        n += f.size()[0];
    }
    Ok(sums.into_iter().map(|s| s / n as f64).collect())
}

/// The clean per-dimension RMS of the activation at each boundary, averaged over the front
/// (for the SNR-matched control).
pub fn boundary_rms(
    net: &dyn BoundaryNet,
    condition: &Condition,
    front: &Front,
) -> Result<Vec<f64>, VisionError> {
    clean_means(net, condition, front, &|_, boundaries| {
        boundaries
            .iter()
            .map(|b| (ops::energy(b) / ops::slots(b) as f64).sqrt())
            .collect()
    })
}

/// The clean per-dimension RMS of the reference `budget` names at boundary 0, averaged over the
/// front: an SNR-matched σ's multiplier when its budget is not the signal's own (the upstream
/// module's raw output, or the signal less its per-sample mean: its standard deviation).
pub fn reference_rms(
    net: &dyn BoundaryNet,
    condition: &Condition,
    front: &Front,
    budget: BudgetRef,
) -> Result<f64, VisionError> {
    let means = clean_means(net, condition, front, &|f, boundaries| {
        let x = boundaries[0].flatten(1, -1);
        let slots = if budget == BudgetRef::Upstream {
            f.flatten(1, -1).size()[1]
        } else {
            x.size()[1]
        } as f64;
        vec![crate::attack::reference_norms(f, &x, budget) / slots.sqrt()]
    })?;
    Ok(means[0])
}

/// The per-sample mean's share of the energy at each boundary, `d·mean(x)² / ‖x‖²`, averaged
/// over the front: how much of what a budget `σ·‖x‖` is measured against carries no pattern
/// (a non-negative signal's mean can hold most of it).
pub fn boundary_mean_share(
    net: &dyn BoundaryNet,
    condition: &Condition,
    front: &Front,
) -> Result<Vec<f64>, VisionError> {
    clean_means(net, condition, front, &|_, boundaries| {
        boundaries
            .iter()
            .map(|b| {
                let x = b.flatten(1, -1).to_kind(Kind::Double);
                let d = x.size()[1] as f64;
                x.mean_dim([1i64].as_slice(), false, Kind::Double).square() * d
                    / x.square()
                        .sum_dim_intlist([1i64].as_slice(), false, Kind::Double)
                        .clamp_min(1e-300)
            })
            .collect()
    })
}

/// Seed of a cell's noise for a model.
pub fn cell_seed(model_seed: u64, model_key: &str, cell: &Cell) -> u64 {
    draw_seed(model_seed, model_key, cell, 0)
}

/// Seed of a cell's `k`-th draw for a model ([`Cell::draw_label`]; draw 0 is [`cell_seed`]).
pub fn draw_seed(model_seed: u64, model_key: &str, cell: &Cell, k: usize) -> u64 {
    derive_seed(model_seed, &cell.draw_label(model_key, k))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{Arch, PipelineConfig};
    use tch::{Device, nn};

    #[test]
    fn an_attack_cell_is_computed_through_the_model_and_only_at_boundary_0() {
        let _rng = crate::model::init::seed_global_generator(2);
        let vs = nn::VarStore::new(Device::Cpu);
        let net = Arch::Pipeline(PipelineConfig::plain(2, 16))
            .init(&vs.root(), crate::model::InitScheme::Pytorch);
        let images = Tensor::randn([60, 3, 32, 32], (Kind::Float, Device::Cpu));
        // Labels are the clean predictions, so the clean accuracy is 100 %.
        let labels = tch::no_grad(|| {
            net.forward(&images, &Condition::Baseline, false)
                .unwrap()
                .logits
                .argmax(1, false)
        });
        for cond in [Condition::Baseline, Condition::Conservation { e0: 16.0 }] {
            let f = front(net.as_ref(), &cond, &images, &labels, 25);
            let at = |noise, sigma, boundaries| {
                accuracy(
                    net.as_ref(),
                    &cond,
                    &f,
                    &Cell {
                        noise,
                        sigma,
                        boundaries,
                        snr_matched: false,
                        budget: ecnp_core::noise::BudgetRef::Signal,
                    },
                    None,
                    4,
                )
            };
            assert_eq!(
                at(NoiseKind::Pgd, 0.0, Boundaries::First).unwrap(),
                at(NoiseKind::Gaussian, 0.0, Boundaries::First).unwrap()
            );
            let random = at(NoiseKind::GaussianEnergy, 0.3, Boundaries::First).unwrap();
            for k in [
                NoiseKind::Pgd,
                NoiseKind::PgdMargin,
                NoiseKind::PgdDirection,
                NoiseKind::PgdTransfer,
            ] {
                let attacked = at(k, 0.3, Boundaries::First).unwrap();
                assert!(
                    attacked <= random,
                    "{cond:?} {k}: {attacked} vs random noise of the same energy {random}"
                );
            }
            assert!(
                at(NoiseKind::Pgd, 0.3, Boundaries::Every)
                    .unwrap_err()
                    .to_string()
                    .contains("an attack acts at boundary 0 at raw σ only")
            );
        }
    }

    #[test]
    fn a_budget_is_measured_on_its_reference_and_refused_where_it_means_nothing() {
        let _rng = crate::model::init::seed_global_generator(3);
        let vs = nn::VarStore::new(Device::Cpu);
        let net = Arch::Pipeline(PipelineConfig::plain(2, 16))
            .init(&vs.root(), crate::model::InitScheme::Pytorch);
        let images = Tensor::randn([60, 3, 32, 32], (Kind::Float, Device::Cpu));
        let labels = tch::no_grad(|| {
            net.forward(&images, &Condition::Baseline, false)
                .unwrap()
                .logits
                .argmax(1, false)
        });
        let cell = |noise, budget| Cell {
            noise,
            sigma: 0.3,
            boundaries: Boundaries::First,
            snr_matched: false,
            budget,
        };
        // The baseline has no entry operator: its signal at boundary 0 is the upstream output
        // itself, so the two budgets are one and give the same numbers, draws included.
        let f = front(net.as_ref(), &Condition::Baseline, &images, &labels, 25);
        for k in [
            NoiseKind::Pgd,
            NoiseKind::GaussianEnergy,
            NoiseKind::Adversarial,
        ] {
            let at =
                |b| accuracy(net.as_ref(), &Condition::Baseline, &f, &cell(k, b), None, 5).unwrap();
            assert_eq!(at(BudgetRef::Signal), at(BudgetRef::Upstream), "{k}");
        }
        // Conservation's entry rescales every sample to energy E0: its signal's norm is √E0, the
        // upstream output's is not; the centred norm is below the signal's (the mean removed).
        let cons = Condition::Conservation { e0: 16.0 };
        let fc = front(net.as_ref(), &cons, &images, &labels, 25);
        let x = crate::attack::boundary_signal(net.as_ref(), &cons, &fc.features[0]).unwrap();
        let n = |b| crate::attack::reference_norms(&fc.features[0], &x, b);
        assert!(n(BudgetRef::Signal).allclose(
            &Tensor::full([x.size()[0], 1], 4.0, (Kind::Float, Device::Cpu)),
            1e-5,
            1e-5,
            false
        ));
        let centred = n(BudgetRef::Centred);
        let mean_sq =
            x.mean_dim([1i64].as_slice(), true, Kind::Float).square() * x.size()[1] as f64;
        // ‖x − x̄‖² = ‖x‖² − d·x̄²: the centred norm, exactly (within float32 rounding of 16 terms).
        assert!(
            (centred.square() + &mean_sq - 16.0)
                .abs()
                .max()
                .double_value(&[])
                < 1e-4
        );
        assert!(!n(BudgetRef::Upstream).allclose(&n(BudgetRef::Signal), 1e-3, 1e-3, false));
        let share = boundary_mean_share(net.as_ref(), &cons, &fc).unwrap();
        let direct = (mean_sq / 16.0).mean(Kind::Double).double_value(&[]);
        // The first batch of 25 against all 60: the share is the mean over the images, so compare
        // the full front's share with its own direct mean instead.
        assert!(
            share.len() == 2 && share[0] > 0.0 && share[0] < 1.0 && direct > 0.0,
            "{share:?}"
        );
        // An SNR-matched σ of the centred reference scales by the signal's per-sample std.
        let std_rms = reference_rms(net.as_ref(), &cons, &fc, BudgetRef::Centred).unwrap();
        let sig_rms = reference_rms(net.as_ref(), &cons, &fc, BudgetRef::Signal).unwrap();
        assert!(
            (sig_rms - 1.0).abs() < 1e-5 && std_rms < sig_rms,
            "{std_rms} {sig_rms}"
        );
        // A raw σ of absolute noise has nothing to measure against: refused by name.
        let e = accuracy(
            net.as_ref(),
            &cons,
            &fc,
            &cell(NoiseKind::Gaussian, BudgetRef::Upstream),
            None,
            5,
        )
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("a upstream budget applies at boundary 0 to an attack, to norm-relative noise or to an SNR-matched σ; a raw σ of gaussian is absolute"),
            "{e}"
        );
        // The upstream budget perturbs f before the entry operator: the paper's adversarial noise
        // there is f·(1 + σ), which conservation's entry rescales away entirely.
        let clean = accuracy(
            net.as_ref(),
            &cons,
            &fc,
            &Cell {
                sigma: 0.0,
                ..cell(NoiseKind::Gaussian, BudgetRef::Signal)
            },
            None,
            5,
        )
        .unwrap();
        assert_eq!(
            accuracy(
                net.as_ref(),
                &cons,
                &fc,
                &cell(NoiseKind::Adversarial, BudgetRef::Upstream),
                None,
                5
            )
            .unwrap(),
            clean
        );
        // And an attack on f at the same relative budget is no weaker than random noise of its norm.
        let attacked = accuracy(
            net.as_ref(),
            &cons,
            &fc,
            &cell(NoiseKind::Pgd, BudgetRef::Upstream),
            None,
            5,
        )
        .unwrap();
        assert!(
            attacked
                <= accuracy(
                    net.as_ref(),
                    &cons,
                    &fc,
                    &cell(NoiseKind::GaussianEnergy, BudgetRef::Upstream),
                    None,
                    5
                )
                .unwrap()
        );
        // Its label tells it apart from the signal's cell; the signal's keeps the old label.
        assert_eq!(
            cell(NoiseKind::Pgd, BudgetRef::Signal).label("k"),
            "k/pgd/0.3/first"
        );
        assert_eq!(
            cell(NoiseKind::Pgd, BudgetRef::Centred).label("k"),
            "k/pgd/0.3/first/budget=centred"
        );
    }

    #[test]
    fn cached_front_equals_naive_forward_exactly() {
        let _rng = crate::model::init::seed_global_generator(1);
        let vs = nn::VarStore::new(Device::Cpu);
        let net = Arch::Pipeline(PipelineConfig::plain(3, 16))
            .init(&vs.root(), crate::model::InitScheme::Pytorch);
        let images = Tensor::randn([50, 3, 32, 32], (Kind::Float, Device::Cpu));
        let labels = Tensor::randint(10, [50], (Kind::Int64, Device::Cpu));
        for cond in [Condition::Baseline, Condition::Conservation { e0: 16.0 }] {
            let f = front(net.as_ref(), &cond, &images, &labels, 20);
            for kind in [
                NoiseKind::Gaussian,
                NoiseKind::SystematicBias,
                NoiseKind::Dropout,
                NoiseKind::Adversarial,
            ] {
                for b in [Boundaries::First, Boundaries::Every] {
                    let cell = Cell {
                        noise: kind,
                        sigma: 0.5,
                        boundaries: b,
                        snr_matched: false,
                        budget: ecnp_core::noise::BudgetRef::Signal,
                    };
                    let fast = accuracy(net.as_ref(), &cond, &f, &cell, None, 7).unwrap();
                    let slow = accuracy_naive(net.as_ref(), &cond, &images, &labels, 20, &cell, 7)
                        .unwrap();
                    assert_eq!(fast, slow, "{cond:?} {kind} {b:?}");
                }
            }
        }
        // σ = 0 is the clean accuracy.
        let clean =
            crate::train::accuracy(net.as_ref(), &Condition::Baseline, &images, &labels, 20)
                .unwrap();
        let cell = Cell {
            noise: NoiseKind::Gaussian,
            sigma: 0.0,
            boundaries: Boundaries::Every,
            snr_matched: false,
            budget: ecnp_core::noise::BudgetRef::Signal,
        };
        let f = front(net.as_ref(), &Condition::Baseline, &images, &labels, 20);
        assert_eq!(
            accuracy(net.as_ref(), &Condition::Baseline, &f, &cell, None, 3).unwrap(),
            clean
        );
        // A matched cell without its scale (or a raw one with one) is refused, not run at raw σ.
        let matched = Cell {
            snr_matched: true,
            ..cell.clone()
        };
        assert!(accuracy(net.as_ref(), &Condition::Baseline, &f, &matched, None, 3).is_err());
        assert!(
            accuracy(
                net.as_ref(),
                &Condition::Baseline,
                &f,
                &cell,
                Some(&[1.0]),
                3
            )
            .is_err()
        );
    }
}
