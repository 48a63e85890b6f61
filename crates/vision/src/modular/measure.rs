//! Measuring one seed of Experiment 6: the seam signal of U (and U′, and U on shifted images), each
//! change applied to it, every downstream D behind its seam guard, and the rows of the seed.

use super::*;
use crate::checkpoint;
use crate::data::prepared::Which;
use crate::data::shift::Shift;
use crate::error::VisionError;
use crate::experiment::ModelJob;
use crate::model::{BoundaryNet, Condition};
use crate::run::{self, Context, EvalCache, TrainingSet};
use crate::seam::{Calibration, SeamGuard};
use ecnp_core::results::{ResultRow, RowCondition, RowNoise};
use ecnp_core::rng::derive_seed;
use ecnp_core::{Noise, NoiseKind, SeamChange, SeamCondition};
use std::collections::BTreeMap;
use std::time::Instant;
use tch::Tensor;

/// U's output for `images` (evaluation mode, in batches): the activation at U's last boundary,
/// what U's own head reads. For the depth-1 pipeline that is module A's features `[N, d]`; for an
/// upstream transformer, the residual stream after its last block `[N, T, W]`.
///
/// # Shapes
/// `images`: `[N, 3, 32, 32]` → `[N, …]`
pub fn seam_signal(upstream: &dyn BoundaryNet, images: &Tensor, batch: i64) -> Tensor {
    let _g = tch::no_grad_guard();
    crate::eval::map_batches(images, batch, |x| {
        let out = upstream.forward(x, &Condition::Baseline, false)?;
        Ok(out
            .boundaries
            .last()
            .expect("every network has boundary 0")
            .shallow_clone())
    })
    .expect("a clean forward pass returns no error")
}

/// What one seed adds to the result.
pub(crate) struct SeedResult {
    /// Its rows: every seam condition × every change.
    pub(crate) rows: Vec<ResultRow>,
    /// U's key and the per-dimension RMS of its clean test outputs.
    pub(crate) upstream_rms: (String, f64),
    /// Each D's key and trainable parameters.
    pub(crate) parameters: Vec<(String, i64)>,
}

/// One seed: U and U′ trained (or reused), every D trained on U's outputs, every change measured.
pub(crate) fn seed_rows(
    ctx: &mut Context<'_>,
    r: &ModularResolved,
    s: &SeedModels,
    test: &TestImages,
    tag: &str,
) -> Result<SeedResult, VisionError> {
    let preset = r.head.preset.name();
    let batch = r.spec.changes.batch;
    let made = |ctx: &mut Context<'_>,
                job: &ModelJob,
                what: &str|
     -> Result<Box<dyn BoundaryNet>, VisionError> {
        let key = job.config.key();
        let _lock = run::lock_model(ctx, &key, tag)?;
        ctx.out.remove_temporaries_of(&key);
        ctx.say(&format!("{tag} {what}"));
        Ok(run::ensure_model(ctx, job, preset, (&test.images, &test.labels), tag)?.1)
    };
    let upstream = made(
        ctx,
        &s.upstream,
        "U: the upstream module, with its own head",
    )?;
    let finetuned = made(ctx, &s.finetuned, "U′: U fine-tuned on augmented data")?;
    let ukey = s.upstream.config.key();
    let clean = seam_signal(upstream.as_ref(), &test.images, batch);
    let rms = crate::ops::signal_rms(&clean);
    let mut out = SeedResult {
        rows: vec![],
        upstream_rms: (ukey, rms),
        parameters: vec![],
    };
    let (training, calibration) = seam_training(ctx, s, upstream.as_ref(), batch)?;
    ctx.say(&format!(
        "{tag} seam: U's clean outputs have mean energy {:.3} (sd {:.3}, {} training images), per-dimension RMS {rms:.4} on the test images",
        calibration.mean_energy, calibration.energy_std, calibration.samples
    ));
    let nets = downstream_nets(
        ctx,
        s,
        training.as_ref(),
        (&clean, &test.labels),
        preset,
        tag,
    )?;

    // The changed seam signals, made once per seed for every D, only if a cell is missing.
    let caches: Vec<EvalCache> = s
        .downstream
        .iter()
        .map(|(_, j)| EvalCache::read(&ctx.out, &j.config.key()))
        .collect();
    let missing = s.downstream.iter().zip(&caches).any(|((seam, _), c)| {
        cell_labels(r, *seam, &test.tag)
            .iter()
            .any(|l| !c.accuracy.contains_key(l))
    });
    let signals = if missing {
        changed_signals(
            ctx,
            r,
            s,
            &Upstream {
                net: upstream.as_ref(),
                finetuned: finetuned.as_ref(),
                clean: &clean,
                rms,
            },
            test,
            tag,
        )?
    } else {
        BTreeMap::new()
    };
    for ((seam, job), cache) in s.downstream.iter().zip(caches) {
        let key = job.config.key();
        let guard = if seam_setup(*seam, 0.0).2 {
            SeamGuard::calibrated(&calibration)
        } else {
            SeamGuard::Off
        };
        let measured = Measured {
            seam: *seam,
            job,
            guard,
            test,
            batch,
            tag,
        };
        let (cache, count) = measured.cells(ctx, r, nets[&key].as_ref(), &signals, cache)?;
        out.parameters.push((key, job.config.arch.parameters()));
        let clean_acc = cache.accuracy[&cell_label(*seam, "clean", &test.tag)];
        out.rows.extend(
            r.cells
                .iter()
                .map(|cell| measured.row(cell, &cache, s.seed, rms)),
        );
        ctx.say(&format!(
            "{tag} seam {:<22} clean D∘U {clean_acc:.2}%{}",
            seam.name(),
            if count > 0 {
                format!(" ({count} cells measured)")
            } else {
                String::new()
            }
        ));
    }
    Ok(out)
}

/// U's outputs on the training images (D's training data and the calibration's source), made only
/// when something still needs them, and the seam's calibration (read, or measured on them and
/// kept).
fn seam_training(
    ctx: &mut Context<'_>,
    s: &SeedModels,
    upstream: &dyn BoundaryNet,
    batch: i64,
) -> Result<(Option<TrainingSet>, Calibration), VisionError> {
    let cal_path = ctx.out.seam_calibration(&s.upstream.config.key());
    let untrained = s
        .downstream
        .iter()
        .any(|(_, j)| !checkpoint::exists(&ctx.out, &j.config.key()));
    let calibration_file = Calibration::load(&cal_path).ok();
    let training = if untrained || calibration_file.is_none() {
        let (xi, yi) = ctx.images(Which::Train, s.upstream.config.train_per_class);
        let (mx, my) = ctx.images(Which::Test, Some(100));
        Some(TrainingSet {
            images: seam_signal(upstream, &xi, batch),
            labels: yi,
            monitor_images: seam_signal(upstream, &mx, batch),
            monitor_labels: my,
        })
    } else {
        None
    };
    let calibration = match (calibration_file, &training) {
        (Some(c), _) => c,
        (None, Some(t)) => {
            let c = Calibration::measure(&t.images)?;
            c.save(&cal_path)?;
            c
        }
        (None, None) => {
            unreachable!("the training signals are made when the calibration is missing")
        }
    };
    Ok((training, calibration))
}

/// Every D of the seed by key, trained on U's clean outputs `training` (or reused; the
/// training-free seam reuses the `none` D), monitored on `test` (U's clean test outputs and
/// their labels).
fn downstream_nets(
    ctx: &mut Context<'_>,
    s: &SeedModels,
    training: Option<&TrainingSet>,
    test: (&Tensor, &Tensor),
    preset: &str,
    tag: &str,
) -> Result<BTreeMap<String, Box<dyn BoundaryNet>>, VisionError> {
    let mut nets: BTreeMap<String, Box<dyn BoundaryNet>> = BTreeMap::new();
    for (seam, job) in &s.downstream {
        let key = job.config.key();
        if nets.contains_key(&key) {
            continue;
        }
        let _lock = run::lock_model(ctx, &key, tag)?;
        ecnp_core::io::remove_temporaries_of(&ctx.out.models(), &key);
        let set = |_: &Context<'_>| {
            let t = training.expect("made when a D is untrained");
            Ok(TrainingSet {
                images: t.images.shallow_clone(),
                labels: t.labels.shallow_clone(),
                monitor_images: t.monitor_images.shallow_clone(),
                monitor_labels: t.monitor_labels.shallow_clone(),
            })
        };
        ctx.say(&format!("{tag} D behind seam {}", seam.name()));
        let (_, net) = run::ensure_model_on(ctx, job, preset, test, tag, &set)?;
        nets.insert(key, net);
    }
    Ok(nets)
}

/// One D behind its seam guard, as its cells are measured and its rows written.
struct Measured<'a> {
    seam: SeamCondition,
    job: &'a ModelJob,
    guard: SeamGuard,
    test: &'a TestImages,
    batch: i64,
    tag: &'a str,
}

impl Measured<'_> {
    /// `cache` with every cell of `r` measured on `net` (the changed `signals` behind the guard),
    /// written back under the model's lock if any was missing; and how many were.
    fn cells(
        &self,
        ctx: &mut Context<'_>,
        r: &ModularResolved,
        net: &dyn BoundaryNet,
        signals: &BTreeMap<String, Tensor>,
        mut cache: EvalCache,
    ) -> Result<(EvalCache, usize), VisionError> {
        let key = self.job.config.key();
        let mut measured = 0;
        for what in std::iter::once("clean".to_string()).chain(r.cells.iter().map(SeamCell::label))
        {
            let l = cell_label(self.seam, &what, &self.test.tag);
            if cache.accuracy.contains_key(&l) {
                continue;
            }
            let x = self.guard.apply(&signals[&what]);
            let acc = crate::train::accuracy(
                net,
                &self.job.config.condition,
                &x,
                &self.test.labels,
                self.batch,
            )?;
            cache.accuracy.insert(l, acc);
            measured += 1;
        }
        if measured > 0 {
            let _lock = run::lock_model(ctx, &key, self.tag)?;
            // Another process may have measured cells meanwhile: keep theirs too.
            let mut on_disk = EvalCache::read(&ctx.out, &key);
            on_disk.accuracy.extend(cache.accuracy);
            on_disk.write(&ctx.out, &key)?;
            cache = on_disk;
        }
        Ok((cache, measured))
    }

    /// The row of `cell` (U's clean per-dimension RMS `rms` scales an SNR-matched level).
    fn row(&self, cell: &SeamCell, cache: &EvalCache, seed: u64, rms: f64) -> ResultRow {
        let clean = cache.accuracy[&cell_label(self.seam, "clean", &self.test.tag)];
        let acc = cache.accuracy[&cell_label(self.seam, &cell.label(), &self.test.tag)];
        let e0 = match self.guard {
            SeamGuard::Conservation { e0 } => Some(e0),
            _ => self.job.config.condition.e0(),
        };
        ResultRow {
            model_key: self.job.config.key(),
            arch: Some(self.job.config.arch.kind()),
            depth: self.job.depth,
            norm: None,
            width: None,
            condition: RowCondition::Seam(self.seam),
            e0,
            seed,
            noise: RowNoise::Change(cell.change),
            level: cell.level,
            boundaries: None,
            snr_matched: cell.snr_matched,
            budget: Default::default(),
            snr_scale: cell.snr_matched.then(|| vec![rms]),
            accuracy: acc,
            clean_accuracy: clean,
            retained: ecnp_core::results::retained(acc, clean),
            draws: None,
            non_finite: None,
        }
    }
}

/// A seed's upstream module as the changes need it: U, U′, U's clean test outputs and their
/// per-dimension RMS (what an SNR-matched σ is scaled by).
#[derive(Clone, Copy)]
pub(crate) struct Upstream<'a> {
    /// U.
    pub(crate) net: &'a dyn BoundaryNet,
    /// U′, U fine-tuned.
    pub(crate) finetuned: &'a dyn BoundaryNet,
    /// U's outputs on the clean test images.
    pub(crate) clean: &'a Tensor,
    /// Their per-dimension RMS.
    pub(crate) rms: f64,
}

/// The seam signal after every change of `r` (by cell label, and the clean one as `clean`), for
/// every D of the seed: gains of U's clean test outputs, U′'s outputs, U's outputs on the shifted
/// images, and noise drawn from a seed of U's key and the cell.
pub(crate) fn changed_signals(
    ctx: &mut Context<'_>,
    r: &ModularResolved,
    s: &SeedModels,
    up: &Upstream<'_>,
    test: &TestImages,
    tag: &str,
) -> Result<BTreeMap<String, Tensor>, VisionError> {
    let Upstream {
        net: upstream,
        finetuned,
        clean,
        rms,
    } = *up;
    let batch = r.spec.changes.batch;
    let ukey = s.upstream.config.key();
    let t0 = Instant::now();
    let tuned = seam_signal(finetuned, &test.images, batch);
    let mut shifted: BTreeMap<String, Tensor> = BTreeMap::new();
    let mut signals: BTreeMap<String, Tensor> = BTreeMap::new();
    for cell in &r.cells {
        let x = match cell.change {
            SeamChange::Gain => crate::seam::drift(clean, cell.level),
            SeamChange::Finetune => tuned.shallow_clone(),
            SeamChange::Gaussian => {
                let sigma = if cell.snr_matched {
                    cell.level * rms
                } else {
                    cell.level
                };
                let noise = Noise::new(NoiseKind::Gaussian, sigma)?;
                let mut rng = ecnp_core::rng::seeded(derive_seed(
                    s.seed,
                    &format!("{}/{ukey}/{}", r.spec.name, cell.label()),
                ));
                crate::noise::apply(clean, &noise, None, &mut rng)?
            }
            kind => {
                let shift = Shift {
                    kind: change_shift(kind).expect("the other changes are shifts"),
                    severity: cell.level as u8,
                };
                let key = shift.label();
                if !shifted.contains_key(&key) {
                    let split = shift
                        .apply(&test.split)
                        .expect("severities are checked 1–5");
                    let (images, _) = ctx.tensors(&split);
                    shifted.insert(key.clone(), seam_signal(upstream, &images, batch));
                }
                shifted[&key].shallow_clone()
            }
        };
        signals.insert(cell.label(), x);
    }
    signals.insert("clean".into(), clean.shallow_clone());
    ctx.say(&format!(
        "{tag} made {} changed seam signals in {:.1} s",
        signals.len(),
        t0.elapsed().as_secs_f64()
    ));
    Ok(signals)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::vit::VitConfig;
    use crate::model::{Arch, InitScheme, Norm, PipelineConfig};
    use tch::{Device, Kind, nn};

    /// The seam is what U's own head reads: module A's features for the CNN's U (as they were
    /// taken before transformers were split, bit for bit), the residual stream after the last
    /// block for a transformer's.
    #[test]
    fn the_seam_is_the_last_boundary_of_u() {
        let _rng = crate::model::init::lock_global_generator();
        let x = Tensor::randn([5, 3, 32, 32], (Kind::Float, Device::Cpu));
        let vs = nn::VarStore::new(Device::Cpu);
        let cnn =
            Arch::Pipeline(PipelineConfig::plain(1, 16)).init(&vs.root(), InitScheme::Pytorch);
        let features = tch::no_grad(|| cnn.features(&x, &Condition::Baseline, false));
        // One batch of all five, as `features` took them (a convolution's kernel may depend on
        // the batch size, so other batches may differ in the last bits).
        assert!(seam_signal(cnn.as_ref(), &x, 5).equal(&features));
        let vs = nn::VarStore::new(Device::Cpu);
        let vit = VitConfig {
            width: 32,
            heads: 2,
            depth: 2,
            ..VitConfig::small(Norm::PreLn)
        };
        let u = Arch::Vit(vit).init(&vs.root(), InitScheme::Pytorch);
        let stream = tch::no_grad(|| u.forward(&x, &Condition::Baseline, false).unwrap());
        let signal = seam_signal(u.as_ref(), &x, 5);
        assert_eq!(signal.size(), [5, 65, 32]);
        assert!(signal.equal(&stream.boundaries[2]));
        assert!(!signal.equal(&stream.boundaries[0]));
    }
}
