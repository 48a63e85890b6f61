//! Running a resolved experiment: train what is missing, evaluate what is missing, write the result.
//!
//! Everything finished is on disk before the next step starts, and every write is atomic:
//! * a trained model is `models/<key>/` (see [`crate::checkpoint`]), reused by any experiment whose
//!   grid contains the same resolved training config;
//! * evaluated cells are `evals/<key>.json` ([`EvalCache`]: a map from cell label to accuracy, plus
//!   `boundary_rms/<i>/<test set>` → the clean per-dimension RMS at boundary i), rewritten after each
//!   model's cells are done;
//! * the experiment's rows are `results/<exp>.json` and `results/<exp>.csv`.
//!
//! So a run killed at any moment and started again retrains no finished model and re-evaluates no
//! finished cell.
//!
//! One file per part: [`context`] (what a run shares), [`store`] (evaluations, result slots,
//! locks, writers), [`plan`] (the plan and its wall time), [`theory_runner`] (the theory); this
//! module trains and evaluates.

mod context;
mod plan;
mod store;
mod theory_runner;

pub use crate::experiment::spec_key;
pub(crate) use context::ResultHead;
pub use context::{Context, TrainingSet, fingerprint};
pub use plan::{Plan, ToTrain, plan};
pub use store::{EvalCache, lock_model};
pub use theory_runner::run_theory;

use std::collections::BTreeMap;
use std::time::Instant;

use ecnp_core::results::{ExperimentResult, ResultRow, RowNoise};
use ecnp_core::{Progress, RunDir};
use tch::Tensor;

use crate::checkpoint::{self, ModelMeta};
use crate::data::prepared::Which;
use crate::error::VisionError;
use crate::eval::{self, Cell};
use crate::experiment::{ModelJob, Resolved};
use crate::model::{Arch, BoundaryNet};
use crate::train::{self, EPOCH_HEADER, TrainData};

/// The trained model `job` under `ctx.out`, training it on CIFAR-10 first if it is not there.
pub fn ensure_model(
    ctx: &mut Context<'_>,
    job: &ModelJob,
    preset: &str,
    test: (&Tensor, &Tensor),
    tag: &str,
) -> Result<(ModelMeta, Box<dyn BoundaryNet>), VisionError> {
    let images = |ctx: &Context<'_>| {
        let (images, labels) = ctx.images(Which::Train, job.config.train_per_class);
        let (monitor_images, monitor_labels) = ctx.images(Which::Test, Some(100));
        Ok(TrainingSet {
            images,
            labels,
            monitor_images,
            monitor_labels,
        })
    };
    ensure_model_on(ctx, job, preset, test, tag, &images)
}

/// The trained model `job` under `ctx.out`, training it first if it is not there on what
/// `training_set` makes (called only then). A config that starts from another model's weights
/// ([`train::TrainConfig::start_from`]) needs that model trained under `ctx.out`.
pub fn ensure_model_on(
    ctx: &mut Context<'_>,
    job: &ModelJob,
    preset: &str,
    test: (&Tensor, &Tensor),
    tag: &str,
    training_set: &dyn Fn(&Context<'_>) -> Result<TrainingSet, VisionError>,
) -> Result<(ModelMeta, Box<dyn BoundaryNet>), VisionError> {
    let key = job.config.key();
    if checkpoint::exists(&ctx.out, &key) {
        // The net's layers hold their own references to the loaded variables.
        let (meta, _vs, net) = checkpoint::load(&ctx.out, &key, ctx.device)?;
        ctx.say(&format!(
            "{tag} reuse {} · {} · seed {} (model {key})",
            job.config.arch.describe(),
            job.config.condition.name(),
            job.config.seed
        ));
        return Ok((meta, net));
    }
    let start = start_of(ctx, job, tag)?;
    let from = job
        .config
        .start_from
        .as_ref()
        .map(|p| format!(", from model {p}"))
        .unwrap_or_default();
    ctx.say(&format!(
        "{tag} train {} · {} · seed {} (model {key}, {} epochs{from})",
        job.config.arch.describe(),
        job.config.condition.name(),
        job.config.seed,
        job.config.epochs
    ));
    let set = training_set(ctx)?;
    let t0 = Instant::now();
    ctx.say(&format!("    {EPOCH_HEADER}"));
    let seconds_before = match &start {
        train::Start::Resume(s) => {
            for rec in &s.epochs {
                ctx.say(&format!("    {} (before the resume)", rec.line()));
            }
            s.seconds
        }
        _ => 0.0,
    };
    let mut hooks = Hooks {
        progress: &mut *ctx.progress,
        out: &ctx.out,
        config: &job.config,
        threads: ctx.threads,
    };
    let trained = train::train(
        &job.config,
        &TrainData {
            images: &set.images,
            labels: &set.labels,
        },
        &TrainData {
            images: &set.monitor_images,
            labels: &set.monitor_labels,
        },
        ctx.device,
        start,
        &mut hooks,
    )?;
    let train_seconds = seconds_before + t0.elapsed().as_secs_f64();
    let clean = train::accuracy(
        trained.net.as_ref(),
        &job.config.condition,
        test.0,
        test.1,
        1000,
    )?;
    let meta = ModelMeta {
        key: key.clone(),
        config: job.config.clone(),
        normalization: ctx.norm,
        epochs: trained.epochs,
        clean_test_acc: clean,
        test_images: test.0.size()[0] as usize,
        threads: ctx.threads,
        device: format!("{:?}", ctx.device),
        train_seconds,
        preset: preset.to_string(),
        weights_sha256: None,
        optimizer: Some(crate::optim::NAME.into()),
    };
    checkpoint::save(&ctx.out, &trained.vs, &meta)?;
    checkpoint::remove_snapshots(&ctx.out, &key)?;
    ctx.say(&format!(
        "    clean test accuracy {clean:.2}% on {} images, {train_seconds:.0} s",
        meta.test_images
    ));
    Ok((meta, trained.net))
}

/// Where the training of `job` starts: its own snapshot if there is a usable one (an unusable
/// one is removed), else the weights of the model it starts from, else a fresh initialisation.
fn start_of(ctx: &mut Context<'_>, job: &ModelJob, tag: &str) -> Result<train::Start, VisionError> {
    let key = job.config.key();
    let resume = match checkpoint::load_snapshot(&ctx.out, &job.config) {
        checkpoint::Resumable::Nothing => None,
        checkpoint::Resumable::From(s, threads) => {
            let also = if threads != ctx.threads {
                format!(
                    "; it trained with {threads} threads, this run has {}, so it goes on with other rounding",
                    ctx.threads
                )
            } else {
                String::new()
            };
            ctx.say(&format!(
                "{tag} resume model {key} after epoch {} of {}{also}",
                s.epochs.len(),
                job.config.epochs
            ));
            Some(s)
        }
        checkpoint::Resumable::Unusable(why) => {
            ctx.say(&format!(
                "{tag} snapshot of model {key} not used ({why}): training from the start"
            ));
            checkpoint::remove_snapshots(&ctx.out, &key)?;
            None
        }
    };
    Ok(match (resume, &job.config.start_from) {
        (Some(s), _) => train::Start::Resume(s),
        (None, None) => train::Start::Init,
        (None, Some(parent)) => {
            if !checkpoint::exists(&ctx.out, parent) {
                return Err(VisionError::ParentMissing {
                    key: key.to_string(),
                    parent: parent.clone(),
                    out: ctx.out.root().to_path_buf(),
                });
            }
            let (_meta, vs, _net) = checkpoint::load(&ctx.out, parent, ctx.device)?;
            train::Start::Weights(
                vs.variables()
                    .into_iter()
                    .map(|(k, v)| (k, v.detach().copy()))
                    .collect(),
            )
        }
    })
}

/// Training's reports: steps and epochs to the run's progress, snapshots to the model's folder.
struct Hooks<'a, 'b> {
    progress: &'a mut dyn Progress,
    out: &'b RunDir,
    config: &'b train::TrainConfig,
    threads: i32,
}

impl train::TrainHooks for Hooks<'_, '_> {
    fn step(&mut self, step: usize, steps: usize) {
        self.progress.step(step, steps);
    }

    fn epoch(&mut self, record: &train::EpochRecord) {
        self.progress.line(&format!("    {}", record.line()));
    }

    fn checkpoint(&mut self, snapshot: &train::Snapshot) -> Result<(), VisionError> {
        checkpoint::save_snapshot(self.out, self.config, snapshot, self.threads)
    }
}

/// The test images an experiment evaluates on, and their tag in cell labels.
struct TestSet {
    images: Tensor,
    labels: Tensor,
    /// `testall`, or `test<n>pc` for the first n images of each class.
    tag: String,
}

impl TestSet {
    fn new(ctx: &Context<'_>, r: &Resolved) -> TestSet {
        let (images, labels) = ctx.images(Which::Test, r.test_per_class);
        let tag = match r.test_per_class {
            Some(n) => format!("test{n}pc"),
            None => "testall".into(),
        };
        TestSet {
            images,
            labels,
            tag,
        }
    }
}

/// One model of an experiment, made whole: trained (or reused) and every cell of the experiment
/// evaluated on it, with its clean boundary RMS, in `evals/<key>.json`. The caller holds the
/// model's lock.
fn model_and_cells(
    ctx: &mut Context<'_>,
    r: &Resolved,
    job: &ModelJob,
    test: &TestSet,
    tag: &str,
) -> Result<(ModelMeta, EvalCache), VisionError> {
    // Under the model's lock, what a killed writer of this model left is ours to remove, wherever
    // it ran (a process id means nothing across the machines of a cluster).
    let key = job.config.key();
    ctx.out.remove_temporaries_of(&key);
    let (meta, net) = ensure_model(ctx, job, r.preset.name(), (&test.images, &test.labels), tag)?;
    let mut done = EvalCache::read(&ctx.out, &meta.key);
    // Every draw of every cell (one per cell, several for a systematic bias with bias_draws).
    let label = |c: &Cell, k: usize| format!("{}/{}", c.draw_label(&meta.key, k), test.tag);
    let missing: Vec<(&Cell, usize)> = r
        .cells
        .iter()
        .flat_map(|c| (0..r.spec.eval.draws_of(c)).map(move |k| (c, k)))
        .filter(|(c, k)| !done.accuracy.contains_key(&label(c, *k)))
        .collect();
    // Every model's clean boundary RMS is measured once and kept beside its accuracies: the
    // result records it, and SNR-matched cells scale σ at each boundary by it.
    let need_rms = !done.boundary_rms.contains_key(&test.tag)
        || budgets_of(r).any(|b| {
            !done
                .reference_rms
                .contains_key(&format!("{}/{}", b.name(), test.tag))
                || !done.mean_share.contains_key(&test.tag)
        });
    if !missing.is_empty() || need_rms {
        let t0 = Instant::now();
        let front = eval::front(
            net.as_ref(),
            &job.config.condition,
            &test.images,
            &test.labels,
            r.spec.eval.batch,
        );
        if !done.boundary_rms.contains_key(&test.tag) {
            let rms = eval::boundary_rms(net.as_ref(), &job.config.condition, &front)?;
            done.boundary_rms.insert(test.tag.clone(), rms);
        }
        // An experiment that measures budgets beyond the signal's own also records each model's
        // mean share of the energy and the other references' RMS (for its SNR-matched cells).
        for budget in budgets_of(r) {
            let k = format!("{}/{}", budget.name(), test.tag);
            if let std::collections::btree_map::Entry::Vacant(slot) = done.reference_rms.entry(k) {
                slot.insert(eval::reference_rms(
                    net.as_ref(),
                    &job.config.condition,
                    &front,
                    budget,
                )?);
            }
            if !done.mean_share.contains_key(&test.tag) {
                done.mean_share.insert(
                    test.tag.clone(),
                    eval::boundary_mean_share(net.as_ref(), &job.config.condition, &front)?,
                );
            }
        }
        let mut measured = vec![];
        for (c, k) in &missing {
            let seed = eval::draw_seed(job.config.seed, &meta.key, c, *k);
            let scale = snr_scale_of(c, &done, &test.tag);
            measured.push((
                label(c, *k),
                eval::accuracy(
                    net.as_ref(),
                    &job.config.condition,
                    &front,
                    c,
                    scale.as_deref(),
                    seed,
                )?,
            ));
        }
        done.accuracy.extend(measured);
        done.write(&ctx.out, &meta.key)?;
        let extra = if need_rms {
            " (and the clean boundary RMS)"
        } else {
            ""
        };
        ctx.say(&format!(
            "    evaluated {} cells{extra} in {:.1} s",
            missing.len(),
            t0.elapsed().as_secs_f64()
        ));
    }
    Ok((meta, done))
}

/// The budget references beyond the signal's own that `r`'s cells measure.
fn budgets_of(r: &Resolved) -> impl Iterator<Item = eval::BudgetRef> + '_ {
    r.spec
        .eval
        .budgets
        .iter()
        .copied()
        .filter(|b| !b.is_signal())
}

/// What an SNR-matched cell's σ is multiplied by at each boundary: the model's clean RMS of the
/// cell's budget reference (the signal's at every boundary; another reference's at boundary 0).
fn snr_scale_of(c: &Cell, done: &EvalCache, tag: &str) -> Option<Vec<f64>> {
    if !c.snr_matched {
        return None;
    }
    if c.budget.is_signal() {
        return done.boundary_rms.get(tag).cloned();
    }
    done.reference_rms
        .get(&format!("{}/{tag}", c.budget.name()))
        .map(|v| vec![*v])
}

/// What a worker pass did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct WorkDone {
    /// Models this pass trained or evaluated.
    pub made: usize,
    /// Models already whole (trained, every cell evaluated).
    pub whole: usize,
    /// Models another process held (it is making them).
    pub busy: usize,
}

/// A worker's pass over experiment `r`: every model not yet whole and not held by another process
/// is claimed (its lock taken without waiting), trained and evaluated; a model held elsewhere is
/// left to its holder. A lock dies with its process, so a dead worker's models are claimed by the
/// next pass. No result file is written: the run that started the workers assembles them.
///
/// With `only`, the pass is limited to that model (a Slurm array task's one model).
pub fn work(
    ctx: &mut Context<'_>,
    r: &Resolved,
    only: Option<&str>,
) -> Result<WorkDone, VisionError> {
    // No folder-wide clean-up here: workers may run on several machines at once, where another's
    // process ids mean nothing; each model's temporaries go under its lock (`model_and_cells`).
    let test = TestSet::new(ctx, r);
    let mut done = WorkDone::default();
    for (i, job) in r.models.iter().enumerate() {
        let key = job.config.key();
        if only.is_some_and(|k| k != key) {
            continue;
        }
        let tag = format!("[{} {}/{}]", r.spec.name, i + 1, r.models.len());
        done.take(ctx, &key, is_whole(ctx, r, job, &test), |ctx| {
            model_and_cells(ctx, r, job, &test, &tag).map(drop)
        })?;
    }
    Ok(done)
}

impl WorkDone {
    /// Count one unit of a worker's pass: whole already, or held by another process (its lock
    /// `claim` taken elsewhere), or claimed here and made by `make` while this process holds the
    /// lock.
    pub(crate) fn take(
        &mut self,
        ctx: &mut Context<'_>,
        claim: &str,
        whole: bool,
        make: impl FnOnce(&mut Context<'_>) -> Result<(), VisionError>,
    ) -> Result<(), VisionError> {
        if whole {
            self.whole += 1;
            return Ok(());
        }
        let Some(_lock) = ctx
            .out
            .try_lock_model(claim)
            .map_err(VisionError::io(ctx.out.locks()))?
        else {
            self.busy += 1;
            return Ok(());
        };
        make(ctx)?;
        self.made += 1;
        Ok(())
    }
}

/// Whether `job`'s model exists with every cell of `r` and its boundary RMS evaluated.
fn is_whole(ctx: &Context<'_>, r: &Resolved, job: &ModelJob, test: &TestSet) -> bool {
    let key = job.config.key();
    if !checkpoint::exists(&ctx.out, &key) {
        return false;
    }
    let done = EvalCache::read(&ctx.out, &key);
    done.boundary_rms.contains_key(&test.tag)
        && r.cells.iter().all(|c| {
            (0..r.spec.eval.draws_of(c)).all(|k| {
                done.accuracy
                    .contains_key(&format!("{}/{}", c.draw_label(&key, k), test.tag))
            })
        })
}

/// Run a resolved experiment and write its result files; returns the result.
pub fn run(ctx: &mut Context<'_>, r: &Resolved) -> Result<ExperimentResult, VisionError> {
    let key = r.result_key.clone();
    let slot = ctx.out.result_slot(&r.spec.name, &key)?;
    ctx.out.remove_stale_temporaries();
    let test = TestSet::new(ctx, r);
    let (mut rows, mut like_for_like) = (vec![], vec![]);
    let mut boundary_rms = BTreeMap::new();
    let mut boundary_mean_share = BTreeMap::new();
    let mut parameters = BTreeMap::new();
    let total = r.models.len();
    for (i, job) in r.models.iter().enumerate() {
        let tag = format!("[{} {}/{}]", r.spec.name, i + 1, total);
        // One writer per model among every run on this folder: a second run waits here, then
        // reuses what the first trained and evaluated.
        let _lock = lock_model(ctx, &job.config.key(), &tag)?;
        let (meta, done) = model_and_cells(ctx, r, job, &test, &tag)?;
        parameters.insert(meta.key.clone(), job.config.arch.parameters());
        let label = |c: &Cell, k: usize| format!("{}/{}", c.draw_label(&meta.key, k), test.tag);
        let rms = done.boundary_rms[&test.tag].clone();
        boundary_rms.insert(meta.key.clone(), rms.clone());
        if let Some(share) = done
            .mean_share
            .get(&test.tag)
            .filter(|_| budgets_of(r).next().is_some())
        {
            boundary_mean_share.insert(meta.key.clone(), share.clone());
        }
        for c in &r.cells {
            // Every budget's clean cell is the signal's (σ = 0 perturbs nothing, whatever it is
            // measured against).
            let clean_cell = Cell {
                sigma: 0.0,
                budget: eval::BudgetRef::Signal,
                ..(*c).clone()
            };
            let clean = done.accuracy[&label(&clean_cell, 0)];
            let acc = done.accuracy[&label(c, 0)];
            let scale = snr_scale_of(c, &done, &test.tag);
            let mut row = row(job, &meta, c, acc, clean, scale);
            // A width study's rows say their width (its grid has several).
            if let (false, Arch::Resnet18(resnet)) =
                (r.spec.model.widths.is_empty(), job.config.arch)
            {
                row.width = Some(resnet.width);
            }
            let k = r.spec.eval.draws_of(c);
            if k > 1 {
                let retained: Vec<f64> = (0..k)
                    .map(|i| {
                        if clean > 0.0 {
                            100.0 * done.accuracy[&label(c, i)] / clean
                        } else {
                            0.0
                        }
                    })
                    .collect();
                row.draws = Some(ecnp_core::results::Draws {
                    count: k,
                    mean: ecnp_core::stats::mean(&retained)?,
                    sd: ecnp_core::stats::sample_std(&retained)?,
                });
            }
            if c.budget.is_signal() {
                rows.push(row)
            } else {
                like_for_like.push(row)
            }
        }
    }
    let first = r.models.first().map(|m| &m.config);
    let head = ResultHead {
        experiment: &r.spec.name,
        title: &r.spec.title,
        table: r.spec.table,
        init: r.spec.train.init,
        preset: r.preset,
        changes: &r.changes,
        seeds: &r.spec.train.seeds,
        epochs: first.map(|c| c.epochs).unwrap_or(0),
        train_images: first
            .map(|c| {
                c.train_per_class
                    .map(|n| n * 10)
                    .unwrap_or(ctx.data.train.len())
            })
            .unwrap_or(0),
        test_images: test.images.size()[0] as usize,
        spec_key: key,
    };
    let result = ExperimentResult {
        epochs_by_norm: crate::experiment::epochs_by_norm(&r.models),
        rows,
        like_for_like,
        paper: r.spec.paper.clone(),
        boundary_rms,
        boundary_mean_share,
        parameters,
        ..ctx.result(head)
    };
    slot.write(&result)?;
    Ok(result)
}

fn row(
    job: &ModelJob,
    meta: &ModelMeta,
    c: &Cell,
    acc: f64,
    clean: f64,
    snr_scale: Option<Vec<f64>>,
) -> ResultRow {
    let norm = match job.config.arch {
        Arch::Resnet18(r) => Some(r.norm),
        Arch::Pipeline(_) | Arch::Downstream(_) => None,
    };
    ResultRow {
        model_key: meta.key.clone(),
        arch: Some(job.config.arch.kind()),
        depth: job.depth,
        norm,
        width: None,
        condition: job.config.condition.row_condition(),
        e0: job.config.condition.e0(),
        seed: job.config.seed,
        noise: RowNoise::Noise(c.noise),
        level: c.sigma,
        boundaries: Some(c.boundaries),
        snr_matched: c.snr_matched,
        budget: c.budget,
        snr_scale,
        accuracy: acc,
        clean_accuracy: clean,
        retained: ecnp_core::results::retained(acc, clean),
        draws: None,
        non_finite: None,
    }
}
