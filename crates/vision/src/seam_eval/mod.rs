//! `ecnp seam eval`: how fragile the seam between anyone's two modules is, and what a seam guard
//! does for it, on TorchScript modules (`.pt`, e.g. `torch.jit.script(m).save(path)`).
//!
//! The upstream module's outputs on the data are computed once ([`ScriptedPair::seam_signals`]);
//! every cell of the sweep (noise kind × σ × guard × raw or SNR-matched σ) then adds its noise to
//! those outputs (the channel between the modules), puts the guard in front of the downstream
//! module, and runs the downstream module only. The noise of a cell is drawn exactly as
//! [`crate::eval`] draws it for boundary 0 of a trained model (same generator, same seed from a
//! name and a seed, same batches), so a model split into two modules gives the numbers `ecnp eval`
//! gives for it.
//!
//! Guards ([`SeamGuard`]): `off`, `conservation` (training-free: `B(x, E0)` with E0 the mean energy
//! of the clean upstream outputs, [`Calibration`]), `rmsnorm`, `layernorm`.
//!
//! Metrics: `accuracy` (labels are class indices into the downstream module's outputs; retained =
//! accuracy / clean accuracy × 100) or `mse` (labels are targets of the outputs' shape; retained =
//! clean MSE / MSE × 100, so 100 is undisturbed and lower is worse, as for accuracy).

mod pair;
mod spec;

pub use pair::{ScriptedPair, SeamData};
use pair::{check_downstream, non_finite_count, non_finite_rows};
pub use spec::{DataChoice, GuardKind, NonFinite, SeamEval, SweepSpec};

use crate::error::VisionError;
use crate::eval::{Boundaries, Cell, Injector};
use crate::seam::{Calibration, SeamGuard, SeamIdentity};
/// How the downstream module's outputs are scored (the result records it).
pub use ecnp_core::results::Metric;
use ecnp_core::results::{ExperimentResult, ResultRow, RowCondition, RowNoise, TableKind};
use ecnp_core::rng::derive_seed;
use std::time::Instant;
use tch::{Device, Kind, Tensor};

/// What a sweep measured.
pub struct SweepOutcome {
    /// The result, in the experiments' layout.
    pub result: ExperimentResult,
    /// The calibration used by the conservation guard.
    pub calibration: Calibration,
    /// Samples per second through the sweep (each cell's noise, guard and downstream pass).
    pub sweep_samples_per_second: f64,
    /// Samples per second of one plain forward pass of both modules.
    pub plain_samples_per_second: f64,
}

/// The attack of `cell` on one batch of seam signals `x` with labels `y`: L2 PGD
/// ([`crate::attack::pgd_on`], the budget `σ·‖x‖` per sample over the flattened signal) through
/// `guard` and the downstream module, or for `pgd_transfer` through the downstream module alone
/// (crafted without the guard, then scored with it).
///
/// # Shapes
/// `x`: `[N, …]`, `y`: `[N]` → `[N, …]`
fn attack(
    pair: &ScriptedPair,
    guard: SeamGuard,
    cell: &Cell,
    x: &Tensor,
    y: &Tensor,
    seed: u64,
) -> Result<Tensor, VisionError> {
    let shape = x.size();
    let surrogate = if cell.noise == ecnp_core::NoiseKind::PgdTransfer {
        SeamGuard::Off
    } else {
        guard
    };
    let cfg = crate::attack::PgdConfig {
        seed,
        ..crate::attack::PgdConfig::for_kind(cell.noise)
    };
    let flat = x.flatten(1, -1);
    let adv = tch::with_grad(|| {
        crate::attack::pgd_on(&flat, y, cell.sigma, &cfg, &mut |s| {
            pair.downstream(&surrogate.apply(&s.view(shape.as_slice())))
        })
    })?;
    Ok(adv.view(shape.as_slice()))
}

/// Sweep `spec` over the seam of `pair` on `data`. The conservation guard's budget comes from
/// `calibration` (with the file it came from) when given, refused unless it was measured at this
/// seam; else it is measured on the clean upstream outputs of `data`, and names this seam.
pub fn sweep(
    pair: &ScriptedPair,
    data: &SeamData,
    calibration: Option<(Calibration, &std::path::Path)>,
    spec: &SweepSpec,
    device: Device,
    threads: i32,
) -> Result<SweepOutcome, VisionError> {
    spec.check()?;
    let (inputs, labels) = data.checked(spec.metric)?;
    let (inputs, labels) = (inputs.to_device(device), labels.to_device(device));
    probe(pair, data, spec, &inputs, &labels)?;
    let t0 = Instant::now();
    let signals = pair.seam_signals(&inputs, spec.batch)?;
    let n = data.len();
    // An upstream output with NaN or ±inf has no signal to guard: an error, or (asked for) a
    // sample counted wrong in every cell, its signal zeroed so that nothing else is touched by it.
    let upstream_bad = non_finite_rows(&signals);
    let signals = match non_finite_count(&upstream_bad) {
        None => signals,
        Some((count, first)) if spec.non_finite == NonFinite::Error => {
            return Err(VisionError::NonFinite {
                module: pair.names.0.clone(),
                count,
                samples: n,
                first,
                during: "on the clean inputs".into(),
            });
        }
        Some(_) => {
            let column: Vec<i64> = std::iter::once(n)
                .chain(std::iter::repeat_n(1, signals.dim() - 1))
                .collect();
            signals.where_self(
                &upstream_bad.logical_not().view(column.as_slice()),
                &signals.zeros_like(),
            )
        }
    };
    let finite = signals.index_select(0, &upstream_bad.logical_not().nonzero().squeeze_dim(1));
    if finite.size()[0] == 0 {
        return Err(VisionError::SeamInput {
            file: pair.names.0.clone(),
            why: format!(
                "the upstream module returned NaN or ±inf for all {n} samples: nothing to evaluate"
            ),
        });
    }
    let plain =
        tch::no_grad(|| crate::eval::map_batches(&signals, spec.batch, |x| pair.downstream(x)))?;
    let plain_seconds = t0.elapsed().as_secs_f64();
    let seam = SeamIdentity {
        shape: signals.size()[1..].to_vec(),
        upstream_sha256: pair.upstream_sha256.clone(),
    };
    let calibration = match calibration {
        Some((c, file)) => {
            c.check_seam(&seam, file)?;
            c
        }
        None => Calibration {
            seam: Some(seam),
            ..Calibration::measure(&finite)?
        },
    };
    let bad_batches: Vec<Tensor> = (0..n)
        .step_by(spec.batch as usize)
        .map(|i| upstream_bad.narrow(0, i, spec.batch.min(n - i)))
        .collect();
    let mut run = GuardSweep {
        pair,
        spec,
        batches: crate::eval::batches(&signals, &labels, spec.batch)
            .zip(bad_batches)
            .map(|((x, y), b)| (x, y, b))
            .collect(),
        rms: crate::ops::signal_rms(&finite),
        calibration: &calibration,
        n,
        outputs: plain.numel() as f64,
        passes: 0,
    };
    let t1 = Instant::now();
    let mut rows = vec![];
    for &guard in &spec.guards {
        rows.extend(run.rows(guard)?);
    }
    let sweep_seconds = t1.elapsed().as_secs_f64();
    let (rms, passes) = (run.rms, run.passes);
    let spec_key = ecnp_core::rng::key_of(
        format!(
            "{spec:?}/{:?}/{}/{}",
            pair.names, calibration.mean_energy, data.origin
        )
        .as_bytes(),
    );
    let title = format!(
        "Seam between {} and {} on {} ({})",
        pair.names.0,
        pair.names.1,
        data.origin,
        spec.metric.name()
    );
    // Someone's own modules: no paper protocol to differ from (the table notes say what ran), no
    // training and no normalisation of ours.
    let result = ExperimentResult {
        init: "torchscript".into(),
        preset: "seam".into(),
        seeds: vec![spec.seed],
        test_images: n as usize,
        device: format!("{device:?}"),
        threads,
        rows,
        boundary_rms: [(spec.name.clone(), vec![rms])].into(),
        spec_key: Some(spec_key),
        metric: spec.metric,
        ..ExperimentResult::new(&spec.name, &title, TableKind::SeamEval)
    };
    Ok(SweepOutcome {
        result,
        calibration,
        sweep_samples_per_second: passes as f64 / sweep_seconds.max(1e-9),
        plain_samples_per_second: n as f64 / plain_seconds.max(1e-9),
    })
}

/// Two samples through both modules first (two, so that a batch dimension cannot hide): a misfit
/// is named before anything long runs.
fn probe(
    pair: &ScriptedPair,
    data: &SeamData,
    spec: &SweepSpec,
    inputs: &Tensor,
    labels: &Tensor,
) -> Result<(), VisionError> {
    let n_probe = data.len().min(2);
    let seam = tch::no_grad(|| pair.upstream(&inputs.narrow(0, 0, n_probe)))?;
    if seam.dim() < 2 || seam.size()[0] != n_probe {
        return Err(VisionError::SeamInput {
            file: pair.names.0.clone(),
            why: format!(
                "the upstream module returned shape {:?} for {n_probe} samples; the seam needs [{n_probe}, …] (one signal per sample)",
                seam.size()
            ),
        });
    }
    let probe = tch::no_grad(|| pair.downstream(&seam))?;
    check_downstream(
        spec.metric,
        &probe,
        n_probe,
        labels,
        &pair.names.1,
        &data.origin,
    )
}

/// The sweep of one pair's seam signals, guard by guard.
struct GuardSweep<'a> {
    pair: &'a ScriptedPair,
    spec: &'a SweepSpec,
    /// The clean seam signals, their labels and which of them the upstream module left
    /// non-finite (zeroed, counted wrong), in batches.
    batches: Vec<(Tensor, Tensor, Tensor)>,
    /// The signals' per-dimension RMS (what an SNR-matched σ is scaled by).
    rms: f64,
    calibration: &'a Calibration,
    /// Samples.
    n: i64,
    /// Output values of the downstream module on all samples (an MSE's denominator).
    outputs: f64,
    /// Samples passed through the downstream module so far.
    passes: i64,
}

/// A cell's score over every sample, and the samples counted wrong for a non-finite output.
#[derive(Clone, Copy)]
struct Measured {
    score: f64,
    non_finite: u64,
}

impl GuardSweep<'_> {
    /// The downstream module behind `guard` on one batch `x`: per sample whether it is right
    /// (accuracy) or its squared error (MSE), with the samples whose output holds NaN or ±inf
    /// (beside those the upstream module left so, `upstream_bad`) an error or counted wrong.
    fn judge(
        &self,
        guard: SeamGuard,
        x: &Tensor,
        y: &Tensor,
        upstream_bad: &Tensor,
        cell: &Cell,
    ) -> Result<(Tensor, Tensor), VisionError> {
        let out = self.pair.downstream(&guard.apply(x))?;
        let bad = non_finite_rows(&out);
        if let (NonFinite::Error, Some((count, first))) = (
            self.spec.non_finite,
            non_finite_count(&bad.logical_and(&upstream_bad.logical_not())),
        ) {
            let during = format!(
                "behind the {} guard under {}",
                guard.name(),
                cell.label(&self.spec.name)
            );
            return Err(VisionError::NonFinite {
                module: self.pair.names.1.clone(),
                count,
                samples: x.size()[0],
                first,
                during,
            });
        }
        let bad = bad.logical_or(upstream_bad);
        let per_sample = match self.spec.metric {
            Metric::Accuracy => out
                .argmax(1, false)
                .eq_tensor(y)
                .logical_and(&bad.logical_not())
                .to_kind(Kind::Double),
            Metric::Mse => (&out - y)
                .square()
                .reshape([x.size()[0], -1])
                .sum_dim_intlist([1i64].as_slice(), false, Kind::Double),
        };
        Ok((per_sample, bad))
    }

    /// The score of `cell` behind `guard`, over every sample. An attack's sample counts as fooled
    /// when the attack or random noise of its budget (the cell `gaussian_energy` at the same σ,
    /// the same draws) fools it: the attack is never weaker than random noise of its energy, per
    /// sample, as AutoAttack keeps the worst of its attacks.
    fn measure(&mut self, guard: SeamGuard, cell: &Cell) -> Result<Measured, VisionError> {
        let (pair, spec) = (self.pair, self.spec);
        let scale = [self.rms];
        let cell_seed = derive_seed(spec.seed, &cell.label(&spec.name));
        let (mut sum, mut non_finite) = (0.0, 0i64);
        if cell.noise.is_attack() && cell.sigma > 0.0 {
            let random = Cell {
                noise: ecnp_core::NoiseKind::GaussianEnergy,
                ..cell.clone()
            };
            let mut floor = Injector::new(
                &random,
                None,
                derive_seed(spec.seed, &random.label(&spec.name)),
            )?;
            for (i, (x, y, up)) in self.batches.iter().enumerate() {
                let adv = attack(
                    pair,
                    guard,
                    cell,
                    x,
                    y,
                    derive_seed(cell_seed, &format!("batch {i}")),
                )
                .map_err(|e| match e {
                    VisionError::NoGradient { why } => VisionError::SeamInput {
                        file: pair.names.1.clone(),
                        why: format!("{} cannot attack it: {why}", cell.noise),
                    },
                    other => other,
                })?;
                let noisy = floor.inject(0, x)?.unwrap_or_else(|| x.shallow_clone());
                let (hit, bad) = self.judge(guard, &adv, y, up, cell)?;
                let (hit_random, bad_random) = self.judge(guard, &noisy, y, up, cell)?;
                sum += hit.minimum(&hit_random).sum(Kind::Double).double_value(&[]);
                non_finite += bad
                    .logical_or(&bad_random)
                    .sum(Kind::Int64)
                    .int64_value(&[]);
            }
        } else {
            let mut inj = Injector::new(
                cell,
                cell.snr_matched.then_some(scale.as_slice()),
                cell_seed,
            )?;
            for (x, y, up) in &self.batches {
                let x = inj.inject(0, x)?.unwrap_or_else(|| x.shallow_clone());
                let (per_sample, bad) = self.judge(guard, &x, y, up, cell)?;
                sum += per_sample.sum(Kind::Double).double_value(&[]);
                non_finite += bad.sum(Kind::Int64).int64_value(&[]);
            }
        }
        self.passes += self.n;
        let score = match spec.metric {
            Metric::Accuracy => 100.0 * sum / self.n as f64,
            Metric::Mse => sum / self.outputs,
        };
        Ok(Measured {
            score,
            non_finite: non_finite as u64,
        })
    }

    /// Every row of guard `kind`: each scale, noise kind and σ (σ = 0 first, measured once).
    fn rows(&mut self, kind: GuardKind) -> Result<Vec<ResultRow>, VisionError> {
        let spec = self.spec;
        let guard = spec::guard(kind, self.calibration);
        let _g = tch::no_grad_guard();
        let mut sigmas = vec![0.0];
        sigmas.extend(spec.sigmas.iter().copied().filter(|s| *s != 0.0));
        // σ = 0 draws no noise: one clean pass per guard serves every kind and scale.
        let clean = self.measure(
            guard,
            &Cell {
                noise: spec.noise[0],
                sigma: 0.0,
                boundaries: Boundaries::First,
                snr_matched: false,
                budget: ecnp_core::noise::BudgetRef::Signal,
            },
        )?;
        let c = clean.score;
        let mut rows = vec![];
        for &snr in &spec.snr_matched {
            for &noise in &spec.noise {
                for &sigma in &sigmas {
                    let cell = Cell {
                        noise,
                        sigma,
                        boundaries: Boundaries::First,
                        snr_matched: snr,
                        budget: ecnp_core::noise::BudgetRef::Signal,
                    };
                    let m = if sigma == 0.0 {
                        clean
                    } else {
                        self.measure(guard, &cell)?
                    };
                    let v = m.score;
                    let retained = match spec.metric {
                        Metric::Accuracy if c > 0.0 => 100.0 * v / c,
                        Metric::Mse if v > 0.0 => 100.0 * c / v,
                        _ => 0.0,
                    };
                    rows.push(ResultRow {
                        model_key: spec.name.clone(),
                        arch: None,
                        depth: None,
                        norm: None,
                        width: None,
                        condition: RowCondition::Guard(kind),
                        e0: matches!(guard, SeamGuard::Conservation { .. })
                            .then_some(self.calibration.mean_energy),
                        seed: spec.seed,
                        noise: RowNoise::Noise(noise),
                        level: sigma,
                        boundaries: None,
                        snr_matched: snr,
                        budget: Default::default(),
                        snr_scale: snr.then(|| vec![self.rms]),
                        accuracy: v,
                        clean_accuracy: c,
                        retained,
                        draws: None,
                        non_finite: (spec.non_finite == NonFinite::Wrong).then_some(m.non_finite),
                    });
                }
            }
        }
        Ok(rows)
    }
}

/// Run `req` on `device`: load the modules and the data, calibrate (or load the calibration), sweep,
/// and write the result files where `ecnp tables` and `ecnp report` read them. Returns the outcome.
pub fn evaluate(req: &SeamEval, device: Device, threads: i32) -> Result<SweepOutcome, VisionError> {
    req.spec.check()?;
    let pair = ScriptedPair::load(&req.upstream, &req.downstream, device)?;
    let data = match &req.data {
        DataChoice::Safetensors(p) => SeamData::from_safetensors(p)?,
        DataChoice::Cifar {
            dir,
            test_per_class,
        } => {
            let (source, cifar) = crate::data::load(dir.as_deref())?;
            let norm = cifar.train.channel_stats();
            let test = cifar.test.subset(*test_per_class);
            let (inputs, labels) = test.to_tensors(&norm, Device::Cpu);
            SeamData {
                inputs,
                labels,
                origin: format!(
                    "CIFAR-10 test ({} images, {})",
                    test.len(),
                    source.path().display()
                ),
            }
        }
    };
    let calibration = match req.calibration.as_deref() {
        Some(p) => Some((Calibration::load(p)?, p)),
        None => None,
    };
    let outcome = sweep(&pair, &data, calibration, &req.spec, device, threads)?;
    let run = ecnp_core::RunDir::new(&req.out);
    run.remove_stale_temporaries();
    let slot = run.result_slot(
        &req.spec.name,
        outcome.result.spec_key.as_deref().unwrap_or_default(),
    )?;
    if req.calibration.is_none() {
        outcome.calibration.save(&run.calibration(&req.spec.name))?;
    }
    slot.write(&outcome.result)?;
    Ok(outcome)
}

#[cfg(test)]
mod hostile;

#[cfg(test)]
mod tests {
    use super::*;
    use ecnp_core::NoiseKind;
    use tch::CModule;

    #[test]
    fn names_parse_and_bad_names_are_named() {
        for g in GuardKind::ALL {
            assert_eq!(g.name().parse::<GuardKind>().unwrap(), g);
        }
        assert!(
            "batchnorm"
                .parse::<GuardKind>()
                .unwrap_err()
                .to_string()
                .contains("expected one of: off, conservation")
        );
        assert_eq!("mse".parse::<Metric>().unwrap(), Metric::Mse);
        assert!("auc".parse::<Metric>().is_err());
        let c = Calibration {
            mean_energy: 5.0,
            energy_std: 1.0,
            samples: 3,
            slots: 16,
            seam: None,
        };
        let spec = SweepSpec {
            name: "seam".into(),
            noise: vec![NoiseKind::Gaussian, NoiseKind::Dropout],
            sigmas: vec![0.1, 2.0],
            guards: vec![GuardKind::Off],
            snr_matched: vec![false],
            metric: Metric::Accuracy,
            batch: 10,
            seed: 1,
            non_finite: NonFinite::Error,
        };
        // Checked before anything loads: σ = 2 is no dropout probability; a bad name; no guard.
        assert!(
            spec.check()
                .unwrap_err()
                .to_string()
                .starts_with("--sigmas: noise level σ = 2 is invalid for dropout")
        );
        assert!(
            SweepSpec {
                sigmas: vec![0.1, 0.5],
                ..spec.clone()
            }
            .check()
            .is_ok()
        );
        assert!(
            SweepSpec {
                sigmas: vec![0.1],
                name: "Bad Name".into(),
                ..spec.clone()
            }
            .check()
            .is_err()
        );
        assert!(
            SweepSpec {
                sigmas: vec![0.1],
                guards: vec![],
                ..spec.clone()
            }
            .check()
            .is_err()
        );
        // Attacks run at raw σ on a classifier; the other two asks are refused by flag.
        let attack = SweepSpec {
            sigmas: vec![0.1],
            noise: vec![NoiseKind::Gaussian, NoiseKind::Pgd],
            ..spec.clone()
        };
        assert!(attack.check().is_ok());
        let snr = SweepSpec {
            snr_matched: vec![false, true],
            ..attack.clone()
        }
        .check()
        .unwrap_err()
        .to_string();
        assert!(
            snr.starts_with("--scales: pgd is an attack of budget σ·‖x‖ per sample"),
            "{snr}"
        );
        let mse = SweepSpec {
            metric: Metric::Mse,
            ..attack
        }
        .check()
        .unwrap_err()
        .to_string();
        assert!(
            mse.starts_with(
                "--noise: pgd is an attack on a classifier's loss: it needs --metric accuracy"
            ),
            "{mse}"
        );
        assert_eq!(
            spec::guard(GuardKind::Conservation, &c),
            SeamGuard::Conservation { e0: 5.0 }
        );
    }

    #[test]
    fn labels_are_checked_against_the_outputs() {
        let zeros = |shape: &[i64]| Tensor::zeros(shape, (Kind::Float, Device::Cpu));
        let check = |metric, out: &Tensor, labels: &Tensor| {
            check_downstream(metric, out, 2, labels, "down.pt", "d.safetensors")
                .map_err(|e| e.to_string())
        };
        let out = zeros(&[2, 10]);
        let ok = Tensor::from_slice(&[0i64, 9, 3]);
        assert!(check(Metric::Accuracy, &out, &ok).is_ok());
        let err = check(Metric::Accuracy, &out, &Tensor::from_slice(&[0i64, 10])).unwrap_err();
        assert!(
            err.starts_with("d.safetensors: labels range over 0..=10")
                && err.contains("10 outputs"),
            "{err}"
        );
        let float = zeros(&[2, 10]);
        assert!(
            check(Metric::Accuracy, &out, &float)
                .unwrap_err()
                .contains("--metric mse")
        );
        assert!(check(Metric::Mse, &out, &float).is_ok());
        assert!(check(Metric::Mse, &out, &zeros(&[2, 3])).is_err());
        // Outputs of another shape than [n, classes] are refused by the module's name, whatever
        // the labels: [n, 1, 8] (which once scored 853 %), a batch dimension lost, one class.
        for bad in [vec![2, 1, 8], vec![10], vec![1, 10], vec![2, 1]] {
            let err = check(Metric::Accuracy, &zeros(&bad), &ok).unwrap_err();
            assert_eq!(
                err,
                format!(
                    "down.pt: the downstream module returned shape {bad:?} for 2 samples; --metric accuracy needs [2, classes] (one score per class, at least 2 classes)"
                )
            );
        }
        let err = check(Metric::Mse, &zeros(&[2, 4]), &zeros(&[5, 3])).unwrap_err();
        assert_eq!(
            err,
            "down.pt: the downstream module returned shape [2, 4] for 2 samples; --metric mse needs the targets' shape [2, 3] (the targets of d.safetensors are [5, 3])"
        );
    }

    #[test]
    fn mse_sweeps_a_regression_seam() {
        // Two traced identity modules: the seam signal is the input itself, the target the input
        // + 0.5, so the clean MSE is 0.25 and Gaussian noise of σ adds σ² to it.
        let _rng = crate::model::init::seed_global_generator(4);
        let dir = tempfile::tempdir().unwrap();
        let x = Tensor::randn([4, 8], (Kind::Float, Device::Cpu));
        let save = |name: &str| {
            let m = CModule::create_by_tracing(
                name,
                "forward",
                &[x.shallow_clone()],
                &mut |t: &[Tensor]| vec![&t[0] * 1.0],
            )
            .unwrap();
            let path = dir.path().join(format!("{name}.pt"));
            m.save(&path).unwrap();
            path
        };
        let pair = ScriptedPair::load(&save("up"), &save("down"), Device::Cpu).unwrap();
        let inputs = Tensor::randn([2000, 8], (Kind::Float, Device::Cpu));
        let data = SeamData {
            labels: &inputs + 0.5,
            inputs,
            origin: "regression".into(),
        };
        let spec = SweepSpec {
            name: "reg".into(),
            noise: vec![NoiseKind::Gaussian],
            sigmas: vec![0.5],
            guards: vec![GuardKind::Off],
            snr_matched: vec![false],
            metric: Metric::Mse,
            batch: 500,
            seed: 3,
            non_finite: NonFinite::Error,
        };
        let out = sweep(&pair, &data, None, &spec, Device::Cpu, 1).unwrap();
        let (clean, noisy) = (&out.result.rows[0], &out.result.rows[1]);
        assert!(
            (clean.accuracy - 0.25).abs() < 1e-6 && clean.retained == 100.0,
            "{clean:?}"
        );
        // 16,000 squared errors: the mean's sd is ≈ 0.005, so 0.03 is six of them.
        assert!((noisy.accuracy - 0.5).abs() < 0.03, "{noisy:?}");
        assert!((noisy.retained - 50.0).abs() < 3.0, "{noisy:?}");
        // Targets of another shape than the outputs are refused before anything runs.
        let wrong = SeamData {
            labels: Tensor::zeros([2000, 3], (Kind::Float, Device::Cpu)),
            inputs: data.inputs.shallow_clone(),
            origin: "wrong".into(),
        };
        assert!(
            sweep(&pair, &wrong, None, &spec, Device::Cpu, 1)
                .err()
                .unwrap()
                .to_string()
                .contains("--metric mse needs the targets' shape [2, 3]")
        );
    }

    /// A traced identity upstream and a traced linear downstream `x·Wᵀ + b`, in a folder.
    fn linear_pair(w: &Tensor, b: &Tensor) -> (tempfile::TempDir, ScriptedPair) {
        let dir = tempfile::tempdir().unwrap();
        let probe = Tensor::zeros([2, w.size()[1]], (Kind::Float, Device::Cpu));
        let up = CModule::create_by_tracing(
            "up",
            "forward",
            &[probe.shallow_clone()],
            &mut |t: &[Tensor]| vec![&t[0] * 1.0],
        )
        .unwrap();
        let (w, b) = (w.shallow_clone(), b.shallow_clone());
        let down =
            CModule::create_by_tracing("down", "forward", &[probe], &mut |t: &[Tensor]| {
                vec![t[0].matmul(&w.tr()) + &b]
            })
            .unwrap();
        let (pu, pd) = (dir.path().join("up.pt"), dir.path().join("down.pt"));
        up.save(&pu).unwrap();
        down.save(&pd).unwrap();
        let pair = ScriptedPair::load(&pu, &pd, Device::Cpu).unwrap();
        (dir, pair)
    }

    fn attack_spec(noise: Vec<NoiseKind>, sigmas: Vec<f64>, guards: Vec<GuardKind>) -> SweepSpec {
        SweepSpec {
            name: "attack".into(),
            noise,
            sigmas,
            guards,
            snr_matched: vec![false],
            metric: Metric::Accuracy,
            batch: 250,
            seed: 5,
            non_finite: NonFinite::Error,
        }
    }

    #[test]
    fn pgd_through_a_linear_downstream_finds_the_analytic_optimum() {
        // Two classes and a linear downstream: the smallest perturbation that flips sample i is
        // |z_y − z_o| / ‖w_y − w_o‖ along w_o − w_y, so a budget σ‖x_i‖ fools exactly the samples
        // closer than that. The labels are the clean predictions (clean accuracy 100 %).
        let _rng = crate::model::init::seed_global_generator(21);
        let (w, b) = (
            Tensor::randn([2, 8], (Kind::Float, Device::Cpu)),
            Tensor::randn([2], (Kind::Float, Device::Cpu)),
        );
        let (_dir, pair) = linear_pair(&w, &b);
        let inputs = Tensor::randn([1000, 8], (Kind::Float, Device::Cpu));
        let z = inputs.matmul(&w.tr()) + &b;
        let labels = z.argmax(1, false);
        let distance: Vec<f64> =
            Vec::try_from((z.select(1, 0) - z.select(1, 1)).abs() / (w.get(0) - w.get(1)).norm())
                .unwrap();
        let norm: Vec<f64> = Vec::try_from(
            inputs
                .square()
                .sum_dim_intlist([1i64].as_slice(), false, Kind::Float)
                .sqrt(),
        )
        .unwrap();
        let data = SeamData {
            inputs,
            labels,
            origin: "linear".into(),
        };
        let sigmas = vec![0.05, 0.2, 0.5];
        let spec = attack_spec(
            vec![NoiseKind::Pgd, NoiseKind::PgdMargin, NoiseKind::PgdTransfer],
            sigmas.clone(),
            vec![GuardKind::Off],
        );
        let out = sweep(&pair, &data, None, &spec, Device::Cpu, 1).unwrap();
        // Correct samples if the attack reached a fraction `reach` of every optimal perturbation.
        let correct_at = |sigma: f64, reach: f64| {
            distance
                .iter()
                .zip(&norm)
                .filter(|(d, n)| **d > reach * sigma * **n)
                .count() as f64
        };
        for &sigma in &sigmas {
            // No perturbation within the budget can flip a sample farther away than it, so the
            // optimum is a hard floor. Madry's step (2.5·ε/steps along the normalised gradient)
            // turns the iterate towards the optimal direction by a fixed total angle once it is on
            // the sphere (tan(θ/2) shrinks by e^(−2.5) over the run: from 90°, cos θ = 0.987), so
            // 20 steps reach at least 95 % of the optimum on every sample.
            for row in out.result.rows.iter().filter(|r| r.level == sigma) {
                let hits = row.accuracy * 10.0;
                let (floor, ceiling) = (correct_at(sigma, 1.0), correct_at(sigma, 0.95));
                assert!(
                    hits >= floor && hits <= ceiling,
                    "σ {sigma} {}: {hits} correct; the optimum leaves {floor}, 95 % of it {ceiling}",
                    row.noise
                );
            }
        }
        assert!(
            out.result
                .rows
                .iter()
                .any(|r| r.level == 0.5 && r.accuracy < 60.0),
            "a budget of half the norm flips many samples"
        );
    }

    #[test]
    fn pgd_through_the_guard_is_no_weaker_than_random_noise_of_its_energy_and_stays_in_budget() {
        // Three classes, so the optimum is no longer one direction; whatever the guard, no attack
        // can fool a sample farther than its budget from every other class (a lower bound on the
        // accuracy), and the attack must do at least as well as a random draw of the same norm.
        let _rng = crate::model::init::seed_global_generator(22);
        let (w, b) = (
            Tensor::randn([3, 8], (Kind::Float, Device::Cpu)),
            Tensor::randn([3], (Kind::Float, Device::Cpu)) * 0.1,
        );
        let (_dir, pair) = linear_pair(&w, &b);
        let inputs = Tensor::randn([1000, 8], (Kind::Float, Device::Cpu));
        let z = inputs.matmul(&w.tr()) + &b;
        let labels = z.argmax(1, false);
        // Per sample, the distance to the nearest other class's half-space, against its budget.
        let zy = z.gather(1, &labels.unsqueeze(1), false);
        let gaps = (&zy - &z)
            / (w.unsqueeze(0) - w.index_select(0, &labels).unsqueeze(1))
                .norm_scalaropt_dim(2, [2i64].as_slice(), false)
                .clamp_min(1e-12);
        let nearest = gaps
            .scatter_value(1, &labels.unsqueeze(1), f64::INFINITY)
            .amin([1i64].as_slice(), false);
        let budget = inputs
            .square()
            .sum_dim_intlist([1i64].as_slice(), false, Kind::Float)
            .sqrt()
            * 0.3;
        let out_of_reach = |reach: f64| {
            100.0
                * nearest
                    .gt_tensor(&(&budget * reach))
                    .to_kind(Kind::Double)
                    .mean(Kind::Double)
                    .double_value(&[])
        };
        let data = SeamData {
            inputs,
            labels,
            origin: "linear".into(),
        };
        let kinds = vec![
            NoiseKind::GaussianEnergy,
            NoiseKind::Pgd,
            NoiseKind::PgdDirection,
            NoiseKind::PgdTransfer,
        ];
        let spec = attack_spec(
            kinds,
            vec![0.3],
            vec![
                GuardKind::Off,
                GuardKind::Conservation,
                GuardKind::Layernorm,
            ],
        );
        let out = sweep(&pair, &data, None, &spec, Device::Cpu, 1).unwrap();
        let at = |guard: &str, noise: &str| {
            out.result
                .rows
                .iter()
                .find(|r| r.condition.name() == guard && r.noise.name() == noise && r.level == 0.3)
                .unwrap()
                .accuracy
        };
        for guard in ["off", "conservation", "layernorm"] {
            let random = at(guard, "gaussian_energy");
            for noise in ["pgd", "pgd_direction"] {
                assert!(
                    at(guard, noise) <= random,
                    "{guard} {noise}: {} vs random {random}",
                    at(guard, noise)
                );
            }
        }
        // The optimum is a floor; with several classes PGD may also settle towards a farther one,
        // so the ceiling is looser than with two (90 % of the optimal reach).
        let (pgd, floor, ceiling) = (at("off", "pgd"), out_of_reach(1.0), out_of_reach(0.9));
        assert!(
            pgd >= floor && pgd <= ceiling,
            "off: {pgd} correct; the optimum leaves {floor}, 90 % of it {ceiling}"
        );
        // Without a guard the transfer attack is the white-box one but for its random starts (each
        // cell seeds its own): they differ only on samples near the edge of their reach.
        assert!(
            (at("off", "pgd_transfer") - pgd).abs() <= 1.0,
            "off: transfer {} vs white-box {pgd}",
            at("off", "pgd_transfer")
        );
    }

    #[test]
    fn safetensors_inputs_name_what_is_missing() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("d.safetensors");
        let x = Tensor::zeros([4, 3], (Kind::Float, Device::Cpu));
        Tensor::write_safetensors(&[("inputs", &x)], &path).unwrap();
        let err = SeamData::from_safetensors(&path).err().unwrap().to_string();
        assert!(
            err.contains("no tensor named \"labels\"") && err.contains("[\"inputs\"]"),
            "{err}"
        );
        let y = Tensor::from_slice(&[0i64, 1, 2]);
        Tensor::write_safetensors(&[("inputs", &x), ("labels", &y)], &path).unwrap();
        assert!(
            SeamData::from_safetensors(&path)
                .err()
                .unwrap()
                .to_string()
                .contains("4 inputs but 3 labels")
        );
        std::fs::write(&path, b"not a tensor file").unwrap();
        assert!(
            SeamData::from_safetensors(&path)
                .err()
                .unwrap()
                .to_string()
                .contains("not a readable safetensors file")
        );
    }
}
