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

use std::collections::BTreeMap;
use std::time::Instant;

use ecnp_core::results::{AttenuationRow, CompoundingRow, ExperimentResult, ResultRow, TheoryResult};
use ecnp_core::{Progress, RunDir};
use tch::{Device, Tensor};

use crate::checkpoint::{self, ModelMeta, write_atomic};
use crate::data::{Cifar10, Normalization, Split};
use crate::error::VisionError;
use crate::eval::{self, Cell};
use crate::experiment::{ModelJob, Resolved};
use crate::model::{Arch, BoundaryNet, Condition};
use crate::theory;
use crate::train::{self, EPOCH_HEADER, TrainData};

/// What every experiment of a run shares.
pub struct Context<'a> {
    /// The run folder (`models/`, `evals/`, `results/` live under it).
    pub out: RunDir,
    /// CIFAR-10, loaded once.
    pub data: &'a Cifar10,
    /// Its normalisation (from the full training split).
    pub norm: Normalization,
    /// Its fingerprint (part of every model key).
    pub fingerprint: String,
    /// Where tensors live.
    pub device: Device,
    /// Intra-op threads.
    pub threads: i32,
    /// Where progress lines (and training steps) go.
    pub progress: &'a mut dyn Progress,
}

/// A short fingerprint of a data set: a stable hash of all labels and a sample of the pixels.
pub fn fingerprint(data: &Cifar10) -> String {
    let mut bytes = Vec::with_capacity(200_000);
    for s in [&data.train, &data.test] {
        bytes.extend_from_slice(&s.labels);
        bytes.extend(s.pixels.iter().step_by(997));
    }
    format!("{:016x}", ecnp_core::rng::stable_hash(&bytes))
}

pub(crate) fn subset(split: &Split, per_class: Option<usize>) -> Split {
    match per_class {
        Some(n) => split.first_per_class(n),
        None => split.clone(),
    }
}

impl Context<'_> {
    pub(crate) fn say(&mut self, line: &str) {
        self.progress.line(line);
    }

    pub(crate) fn tensors(&self, split: &Split) -> (Tensor, Tensor) {
        split.to_tensors(&self.norm, self.device)
    }
}

/// The tensors a model trains on: its training set and the monitoring subset of each epoch's row.
pub struct TrainingSet {
    /// Training inputs (normalised images, or a downstream module's seam signals).
    pub images: Tensor,
    /// Their labels.
    pub labels: Tensor,
    /// The monitoring inputs (the first 100 test images of each class, or their seam signals).
    pub monitor_images: Tensor,
    /// Their labels.
    pub monitor_labels: Tensor,
}

/// The trained model `job` under `ctx.out`, training it on CIFAR-10 first if it is not there.
pub fn ensure_model(
    ctx: &mut Context<'_>,
    job: &ModelJob,
    preset: &str,
    test: (&Tensor, &Tensor),
    tag: &str,
) -> Result<(ModelMeta, Box<dyn BoundaryNet>), VisionError> {
    let images = |ctx: &Context<'_>| {
        let (images, labels) = ctx.tensors(&subset(&ctx.data.train, job.config.train_per_class));
        let (monitor_images, monitor_labels) = ctx.tensors(&ctx.data.test.first_per_class(100));
        Ok(TrainingSet { images, labels, monitor_images, monitor_labels })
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
        ctx.say(&format!("{tag} reuse {} · {} · seed {} (model {key})", job.config.arch.describe(), job.config.condition.name(), job.config.seed));
        return Ok((meta, net));
    }
    let resume = match checkpoint::load_snapshot(&ctx.out, &job.config) {
        checkpoint::Resumable::Nothing => None,
        checkpoint::Resumable::From(s, threads) => {
            let also = if threads != ctx.threads {
                format!("; it trained with {threads} threads, this run has {}, so it goes on with other rounding", ctx.threads)
            } else {
                String::new()
            };
            ctx.say(&format!("{tag} resume model {key} after epoch {} of {}{also}", s.epochs.len(), job.config.epochs));
            Some(s)
        }
        checkpoint::Resumable::Unusable(why) => {
            ctx.say(&format!("{tag} snapshot of model {key} not used ({why}): training from the start"));
            checkpoint::remove_snapshots(&ctx.out, &key)?;
            None
        }
    };
    let start = match (resume, &job.config.start_from) {
        (Some(s), _) => train::Start::Resume(s),
        (None, None) => train::Start::Init,
        (None, Some(parent)) => {
            if !checkpoint::exists(&ctx.out, parent) {
                return Err(VisionError::Config(format!(
                    "model {key} starts from model {parent}, which is not trained under {}: train it first",
                    ctx.out.root().display()
                )));
            }
            let (_meta, vs, _net) = checkpoint::load(&ctx.out, parent, ctx.device)?;
            train::Start::Weights(vs.variables().into_iter().map(|(k, v)| (k, v.detach().copy())).collect())
        }
    };
    let from = job.config.start_from.as_ref().map(|p| format!(", from model {p}")).unwrap_or_default();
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
    let mut hooks = Hooks { progress: &mut *ctx.progress, out: &ctx.out, config: &job.config, threads: ctx.threads };
    let trained = train::train(
        &job.config,
        &TrainData { images: &set.images, labels: &set.labels },
        &TrainData { images: &set.monitor_images, labels: &set.monitor_labels },
        ctx.device,
        start,
        &mut hooks,
    )?;
    let train_seconds = seconds_before + t0.elapsed().as_secs_f64();
    let clean = train::accuracy(trained.net.as_ref(), &job.config.condition, test.0, test.1, 1000)?;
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
    ctx.say(&format!("    clean test accuracy {clean:.2}% on {} images, {train_seconds:.0} s", meta.test_images));
    Ok((meta, trained.net))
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

/// What is measured of one model so far: `evals/<key>.json`. On disk it is one flat JSON map (cell
/// labels → accuracy, `boundary_rms/<i>/<test set>` → the RMS at boundary i), read and written
/// here only, so every file ever written reads back bit for bit.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct EvalCache {
    /// Accuracy (%) by cell label (`<key>/<noise>/<σ>/<boundaries>[/snr]/<test set>`).
    pub accuracy: BTreeMap<String, f64>,
    /// The clean per-dimension RMS at each boundary, by test set (`testall`, `test100pc`, …).
    pub boundary_rms: BTreeMap<String, Vec<f64>>,
}

const RMS_PREFIX: &str = "boundary_rms/";

impl EvalCache {
    /// The cache of model `key` under `out`; empty when there is none yet (or it is unreadable:
    /// then everything is measured again).
    pub fn read(out: &RunDir, key: &str) -> EvalCache {
        let flat: BTreeMap<String, f64> = std::fs::read(out.evals(key)).ok().and_then(|b| serde_json::from_slice(&b).ok()).unwrap_or_default();
        let mut cache = EvalCache::default();
        let mut rms: BTreeMap<String, BTreeMap<usize, f64>> = BTreeMap::new();
        for (k, v) in flat {
            let boundary = k.strip_prefix(RMS_PREFIX).and_then(|rest| rest.split_once('/')).and_then(|(i, tag)| Some((i.parse::<usize>().ok()?, tag)));
            match boundary {
                Some((i, tag)) => {
                    rms.entry(tag.to_string()).or_default().insert(i, v);
                }
                None => {
                    cache.accuracy.insert(k, v);
                }
            }
        }
        for (tag, by_boundary) in rms {
            // Boundaries 0, 1, … without a gap; a partial list is measured again.
            let v: Vec<f64> = (0..).map_while(|i| by_boundary.get(&i).copied()).collect();
            if v.len() == by_boundary.len() {
                cache.boundary_rms.insert(tag, v);
            }
        }
        cache
    }

    /// Write it atomically.
    pub fn write(&self, out: &RunDir, key: &str) -> Result<(), VisionError> {
        let mut flat = self.accuracy.clone();
        for (tag, v) in &self.boundary_rms {
            for (i, x) in v.iter().enumerate() {
                flat.insert(format!("{RMS_PREFIX}{i}/{tag}"), *x);
            }
        }
        let json = serde_json::to_vec_pretty(&flat).expect("evals serialise");
        write_atomic(&out.evals(key), &json)
    }
}

/// A stable hash of an experiment spec (everything its file says).
pub fn spec_key(spec: &crate::experiment::ExperimentSpec) -> String {
    format!("{:016x}", ecnp_core::rng::stable_hash(serde_json::to_string(spec).expect("spec serialises").as_bytes()))
}

/// Check that `results/<name>.json` under `out` may take the result of the spec keyed `key`: it is
/// absent, predates spec keys, or was made by the same spec. Anything else is an error that names
/// the file, so that one experiment's results never silently replace another's.
pub fn check_result_slot(out: &RunDir, name: &str, key: &str) -> Result<(), VisionError> {
    let path = out.result_json(name);
    let bytes = match std::fs::read(&path) {
        Ok(b) => b,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(e) => return Err(VisionError::io(&path)(e)),
    };
    let old: ExperimentResult = serde_json::from_slice(&bytes)
        .map_err(|e| VisionError::Config(format!("{}: not a readable result file ({e}); move it away and run again", path.display())))?;
    match old.spec_key {
        Some(k) if k != key => Err(VisionError::Config(format!(
            "{}: made by a different {name} spec (key {k}, this one {key}); move it away or use another --out",
            path.display()
        ))),
        _ => Ok(()),
    }
}

/// Model `key`'s lock: the one writer of that model among every process sharing `ctx.out`. Waits
/// while another holds it, saying so once.
pub fn lock_model(ctx: &mut Context<'_>, key: &str, tag: &str) -> Result<ecnp_core::io::WorkLock, VisionError> {
    let out = ctx.out.clone();
    out.lock_model(key, &mut || ctx.progress.line(&format!("{tag} waiting for another run on {} to finish model {key}", out.root().display())))
        .map_err(VisionError::io(out.locks()))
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
        let (images, labels) = ctx.tensors(&subset(&ctx.data.test, r.test_per_class));
        let tag = match r.test_per_class {
            Some(n) => format!("test{n}pc"),
            None => "testall".into(),
        };
        TestSet { images, labels, tag }
    }
}

/// One model of an experiment, made whole: trained (or reused) and every cell of the experiment
/// evaluated on it, with its clean boundary RMS, in `evals/<key>.json`. The caller holds the
/// model's lock.
fn model_and_cells(ctx: &mut Context<'_>, r: &Resolved, job: &ModelJob, test: &TestSet, tag: &str) -> Result<(ModelMeta, EvalCache), VisionError> {
    // Under the model's lock, what a killed writer of this model left is ours to remove, wherever
    // it ran (a process id means nothing across the machines of a cluster).
    let key = job.config.key();
    ctx.out.remove_temporaries_of(&key);
    let (meta, net) = ensure_model(ctx, job, r.preset.name(), (&test.images, &test.labels), tag)?;
    let mut done = EvalCache::read(&ctx.out, &meta.key);
    // Every draw of every cell (one per cell, several for a systematic bias with bias_draws).
    let label = |c: &Cell, k: usize| format!("{}/{}", c.draw_label(&meta.key, k), test.tag);
    let missing: Vec<(&Cell, usize)> =
        r.cells.iter().flat_map(|c| (0..r.spec.eval.draws_of(c)).map(move |k| (c, k))).filter(|(c, k)| !done.accuracy.contains_key(&label(c, *k))).collect();
    // Every model's clean boundary RMS is measured once and kept beside its accuracies: the
    // result records it, and SNR-matched cells scale σ at each boundary by it.
    let need_rms = !done.boundary_rms.contains_key(&test.tag);
    if !missing.is_empty() || need_rms {
        let t0 = Instant::now();
        let front = eval::front(net.as_ref(), &job.config.condition, &test.images, &test.labels, r.spec.eval.batch);
        if need_rms {
            let rms = eval::boundary_rms(net.as_ref(), &job.config.condition, &front)?;
            done.boundary_rms.insert(test.tag.clone(), rms);
        }
        let rms = &done.boundary_rms[&test.tag];
        let mut measured = vec![];
        for (c, k) in &missing {
            let seed = eval::draw_seed(job.config.seed, &meta.key, c, *k);
            let scale = c.snr_matched.then_some(rms.as_slice());
            measured.push((label(c, *k), eval::accuracy(net.as_ref(), &job.config.condition, &front, c, scale, seed)?));
        }
        done.accuracy.extend(measured);
        done.write(&ctx.out, &meta.key)?;
        let extra = if need_rms { " (and the clean boundary RMS)" } else { "" };
        ctx.say(&format!("    evaluated {} cells{extra} in {:.1} s", missing.len(), t0.elapsed().as_secs_f64()));
    }
    Ok((meta, done))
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
pub fn work(ctx: &mut Context<'_>, r: &Resolved, only: Option<&str>) -> Result<WorkDone, VisionError> {
    // No folder-wide clean-up here: workers may run on several machines at once, where another's
    // process ids mean nothing; each model's temporaries go under its lock (`model_and_cells`).
    let test = TestSet::new(ctx, r);
    let mut done = WorkDone::default();
    for (i, job) in r.models.iter().enumerate() {
        let key = job.config.key();
        if only.is_some_and(|k| k != key) {
            continue;
        }
        if is_whole(ctx, r, job, &test) {
            done.whole += 1;
            continue;
        }
        let Some(_lock) = ctx.out.try_lock_model(&key).map_err(VisionError::io(ctx.out.locks()))? else {
            done.busy += 1;
            continue;
        };
        let tag = format!("[{} {}/{}]", r.spec.name, i + 1, r.models.len());
        model_and_cells(ctx, r, job, &test, &tag)?;
        done.made += 1;
    }
    Ok(done)
}

/// Whether `job`'s model exists with every cell of `r` and its boundary RMS evaluated.
fn is_whole(ctx: &Context<'_>, r: &Resolved, job: &ModelJob, test: &TestSet) -> bool {
    let key = job.config.key();
    if !checkpoint::exists(&ctx.out, &key) {
        return false;
    }
    let done = EvalCache::read(&ctx.out, &key);
    done.boundary_rms.contains_key(&test.tag)
        && r.cells.iter().all(|c| (0..r.spec.eval.draws_of(c)).all(|k| done.accuracy.contains_key(&format!("{}/{}", c.draw_label(&key, k), test.tag))))
}

/// Run a resolved experiment and write its result files; returns the result.
pub fn run(ctx: &mut Context<'_>, r: &Resolved) -> Result<ExperimentResult, VisionError> {
    let key = r.result_key.clone();
    check_result_slot(&ctx.out, &r.spec.name, &key)?;
    ctx.out.remove_stale_temporaries();
    let test = TestSet::new(ctx, r);
    let mut rows = vec![];
    let mut boundary_rms = BTreeMap::new();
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
        for c in &r.cells {
            let clean_cell = Cell { sigma: 0.0, ..(*c).clone() };
            let clean = done.accuracy[&label(&clean_cell, 0)];
            let acc = done.accuracy[&label(c, 0)];
            let scale = c.snr_matched.then(|| rms.clone());
            let mut row = row(job, &meta, c, acc, clean, scale);
            // A width study's rows say their width (its grid has several).
            if let (false, Arch::Resnet18(resnet)) = (r.spec.model.widths.is_empty(), job.config.arch) {
                row.width = Some(resnet.width);
            }
            let k = r.spec.eval.draws_of(c);
            if k > 1 {
                let retained: Vec<f64> = (0..k).map(|i| if clean > 0.0 { 100.0 * done.accuracy[&label(c, i)] / clean } else { 0.0 }).collect();
                row.draws =
                    Some(ecnp_core::results::Draws { count: k, mean: ecnp_core::stats::mean(&retained)?, sd: ecnp_core::stats::sample_std(&retained)? });
            }
            rows.push(row);
        }
    }
    let first = r.models.first().map(|m| &m.config);
    let result = ExperimentResult {
        experiment: r.spec.name.clone(),
        schema: ecnp_core::results::SCHEMA,
        title: r.spec.title.clone(),
        table: r.spec.table,
        init: r.spec.train.init.name().into(),
        preset: r.preset.name().into(),
        preset_changes: r.changes.clone(),
        seeds: r.spec.train.seeds.clone(),
        epochs: first.map(|c| c.epochs).unwrap_or(0),
        train_images: first.map(|c| c.train_per_class.map(|n| n * 10).unwrap_or(ctx.data.train.len())).unwrap_or(0),
        test_images: test.images.size()[0] as usize,
        normalization: (ctx.norm.mean, ctx.norm.std),
        device: format!("{:?}", ctx.device),
        threads: ctx.threads,
        rows,
        paper: r.spec.paper.clone(),
        boundary_rms,
        parameters,
        spec_key: Some(key),
        metric: ecnp_core::results::Metric::Accuracy,
    };
    write_result(&ctx.out, &result)?;
    Ok(result)
}

fn row(job: &ModelJob, meta: &ModelMeta, c: &Cell, acc: f64, clean: f64, snr_scale: Option<Vec<f64>>) -> ResultRow {
    let norm = match job.config.arch {
        Arch::Resnet18(r) => Some(r.norm.name().to_string()),
        Arch::Pipeline(_) | Arch::Downstream(_) => None,
    };
    ResultRow {
        model_key: meta.key.clone(),
        arch: job.config.arch.kind().name().into(),
        depth: job.depth,
        norm,
        width: None,
        condition: job.config.condition.result_name().into(),
        e0: job.config.condition.e0(),
        penalty_reduction: job.config.condition.penalty().map(|(_, r)| r.name().to_string()),
        seed: job.config.seed,
        noise: c.noise.name().into(),
        sigma: c.sigma,
        boundaries: c.boundaries.name().into(),
        snr_matched: c.snr_matched,
        snr_scale,
        accuracy: acc,
        clean_accuracy: clean,
        retained: if clean > 0.0 { 100.0 * acc / clean } else { 0.0 },
        draws: None,
    }
}

/// What a run will do, for the plan printed before it starts.
#[derive(Clone, Debug, PartialEq)]
pub struct Plan {
    /// Distinct models in the run's grids.
    pub models: usize,
    /// Of those, already trained under the output folder.
    pub reused: usize,
    /// The models to train, in the order the run meets them.
    pub to_train: Vec<ToTrain>,
}

impl Plan {
    /// Estimated training time of the models left to train, one at a time, seconds (from
    /// [`step_seconds`] measured here), less the epochs their snapshots already hold.
    pub fn train_seconds(&self) -> f64 {
        // A fold from +0, not `sum`: the sum of no f64 is −0, which a plan prints as "≈ -0 s".
        self.to_train.iter().fold(0.0, |total, t| total + t.remaining_seconds)
    }

    /// Estimated wall time of the training with `jobs` workers of `threads` threads each on
    /// `cores` cores: the models dealt in the run's order to whichever worker is free first, as
    /// the workers take them, each model's time stretched by how far the workers oversubscribe
    /// the cores (jobs × threads / cores, at least 1). Jobs that fit the cores do not slow each
    /// other on the CPU: on the 2-core machine two 1-thread paper-preset models side by side took
    /// 55 s an epoch each, one alone 58 s (`ecnp bench`, 2026-12-17).
    pub fn wall_seconds(&self, jobs: usize, threads: usize, cores: usize) -> f64 {
        let jobs = jobs.max(1);
        let stretch = ((jobs * threads.max(1)) as f64 / cores.max(1) as f64).max(1.0);
        let mut free_at = vec![0.0f64; jobs];
        for t in &self.to_train {
            let first = free_at.iter_mut().min_by(|a, b| a.total_cmp(b)).expect("at least one job");
            *first += t.remaining_seconds * stretch;
        }
        free_at.into_iter().fold(0.0, f64::max)
    }

    /// The models to train that resume from a snapshot, and the epochs those snapshots hold.
    pub fn resumed(&self) -> (usize, usize) {
        let from: Vec<usize> = self.to_train.iter().map(|t| t.epochs_done).filter(|e| *e > 0).collect();
        (from.len(), from.iter().sum())
    }
}

/// One model a run has to train.
#[derive(Clone, Debug, PartialEq)]
pub struct ToTrain {
    /// The model's key.
    pub key: String,
    /// Estimated seconds to train it from the start (what a scheduler's time limit must allow,
    /// should its snapshot turn out unusable).
    pub seconds: f64,
    /// Epochs its latest snapshot holds (0: it starts from scratch).
    pub epochs_done: usize,
    /// Estimated seconds of the epochs still to train.
    pub remaining_seconds: f64,
}

/// Seconds per training step of `config`'s model on `device`: the median of five timed steps,
/// after three warm-up steps, on random data of its batch size. A short calibration, not a
/// benchmark. The first steps of a process are slow while libtorch's allocator maps its memory:
/// one warm-up and three timed steps gave 0.40 s a step for the depth-2 pipeline at 1 thread,
/// 1.35× the 0.296 s of `ecnp bench` and of the paper preset's epochs (2026-12-17).
pub fn step_seconds(config: &crate::train::TrainConfig, device: Device) -> Result<f64, VisionError> {
    const WARM_UP: usize = 3;
    const TIMED: usize = 5;
    use tch::nn::OptimizerConfig;
    let b = config.batch_size as i64;
    // Drawn under the global generator's lock, so that a model initialised beside it in this
    // process (another thread) keeps the weights its seed gives.
    let rng = crate::model::init::lock_global_generator();
    let vs = tch::nn::VarStore::new(device);
    let net = config.arch.init(&vs.root(), config.init);
    let x = Tensor::randn([b, 3, 32, 32], (tch::Kind::Float, device));
    let y = Tensor::randint(10, [b], (tch::Kind::Int64, device));
    drop(rng);
    let mut opt = tch::nn::Adam::default().build(&vs, config.lr)?;
    let mut times = vec![];
    for i in 0..WARM_UP + TIMED {
        let t0 = Instant::now();
        let (loss, _) = train::loss(net.as_ref(), &config.condition, &x, &y)?;
        opt.zero_grad();
        loss.backward();
        opt.step();
        if i >= WARM_UP {
            times.push(t0.elapsed().as_secs_f64());
        }
    }
    times.sort_by(f64::total_cmp);
    Ok(times[TIMED / 2])
}

/// The plan of training `jobs` (every model of a run's experiments, in the order the run meets
/// them; repeats counted once) under `ctx.out`: how many models there are, how many are already
/// trained, which resume from a snapshot, and how long the rest should take, from one calibration per architecture and batch
/// size. Experiment 6's downstream modules, which train on cached features in seconds, are left to
/// the caller to leave out.
pub fn plan<'a>(ctx: &Context<'_>, jobs: impl IntoIterator<Item = &'a ModelJob>) -> Result<Plan, VisionError> {
    let mut seen = std::collections::BTreeSet::new();
    let (mut models, mut reused, mut to_train) = (0, 0, vec![]);
    let mut calibrated: BTreeMap<String, f64> = BTreeMap::new();
    for job in jobs {
        let key = job.config.key();
        if !seen.insert(key.clone()) {
            continue;
        }
        models += 1;
        if checkpoint::exists(&ctx.out, &key) {
            reused += 1;
            continue;
        }
        let what = format!("{}/{}", job.config.arch.describe(), job.config.batch_size);
        let per_step = match calibrated.get(&what) {
            Some(s) => *s,
            None => {
                let s = step_seconds(&job.config, ctx.device)?;
                calibrated.insert(what, s);
                s
            }
        };
        let images = job.config.train_per_class.map_or(ctx.data.train.len(), |n| n * 10);
        let per_epoch = per_step * images.div_ceil(job.config.batch_size) as f64;
        let epochs_done = checkpoint::snapshot_epochs(&ctx.out, &key).min(job.config.epochs);
        let remaining_seconds = per_epoch * (job.config.epochs - epochs_done) as f64;
        to_train.push(ToTrain { key, seconds: per_epoch * job.config.epochs as f64, epochs_done, remaining_seconds });
    }
    Ok(Plan { models, reused, to_train })
}

/// The noise levels the theory is measured at.
pub const THEORY_SIGMAS: [f64; 5] = [0.1, 0.2, 0.5, 1.0, 2.0];

/// Measure the theory (`crate::theory`) on the trained pipeline models of `sources`: Theorem 2.1 on
/// every conservation model, Eq. 1 on every baseline. Trains nothing: models of a source not yet
/// trained under `ctx.out` are left out, and the log says which experiment to run to include them.
/// Writes `results/theory.json`.
pub fn run_theory(ctx: &mut Context<'_>, sources: &[Resolved]) -> Result<TheoryResult, VisionError> {
    let first = sources.first().ok_or_else(|| VisionError::Config("the theory needs at least one source experiment".into()))?;
    let test_split = subset(&ctx.data.test, first.test_per_class);
    let (tx, ty) = ctx.tensors(&test_split);
    let mut seen = std::collections::BTreeSet::new();
    let (mut attenuation, mut compounding) = (vec![], vec![]);
    let mut changes = vec![];
    for r in sources {
        let mut missing = vec![];
        for c in &r.changes {
            if !changes.contains(c) {
                changes.push(c.clone());
            }
        }
        for job in &r.models {
            let key = job.config.key();
            let cond = job.config.condition;
            // Theorem 2.1 on conservation pipelines, Eq. 1 (with the blocks' gains) on baselines.
            let eq1 = match (job.config.arch, cond) {
                (Arch::Pipeline(_), Condition::Conservation { .. }) => false,
                (Arch::Pipeline(_), Condition::Baseline) => true,
                _ => continue,
            };
            if !seen.insert(key.clone()) {
                continue;
            }
            if !checkpoint::exists(&ctx.out, &key) {
                missing.push(key);
                continue;
            }
            let (_meta, _vs, net) = checkpoint::load(&ctx.out, &key, ctx.device)?;
            let front = eval::front(net.as_ref(), &cond, &tx, &ty, 1000);
            // The spectral gains depend on the weights only: once per model, not once per σ.
            let gains = eq1.then(|| net.block_gains().expect("a plain pipeline has block gains"));
            let kind = if eq1 { "compounding" } else { "attenuation" };
            for sigma in THEORY_SIGMAS {
                let seed = theory::seed(job.config.seed, &key, kind, sigma);
                match &gains {
                    Some(gains) => {
                        let row = CompoundingRow {
                            model_key: key.clone(),
                            condition: cond.name().into(),
                            depth: job.depth.unwrap_or(0),
                            seed: job.config.seed,
                            ..Default::default()
                        };
                        compounding.extend(theory::compounding(net.as_ref(), &cond, &front, sigma, seed, gains, &row)?);
                    }
                    None => {
                        let row = AttenuationRow {
                            model_key: key.clone(),
                            condition: cond.name().into(),
                            e0: cond.e0().unwrap_or(0.0),
                            seed: job.config.seed,
                            ..Default::default()
                        };
                        attenuation.push(theory::attenuation(net.as_ref(), &cond, &front, sigma, seed, row)?);
                    }
                }
            }
            ctx.say(&format!("theory: {kind} measured on model {key} ({}, {})", job.config.arch.describe(), cond.name()));
        }
        if !missing.is_empty() {
            ctx.say(&format!(
                "theory: {} model(s) of {} not trained under {} yet, left out (run `ecnp reproduce {}` to include them)",
                missing.len(),
                r.spec.name,
                ctx.out.root().display(),
                r.spec.name
            ));
        }
    }
    let result = TheoryResult {
        experiment: "theory".into(),
        schema: ecnp_core::results::SCHEMA,
        preset: first.preset.name().into(),
        init: first.spec.train.init.name().into(),
        preset_changes: changes,
        test_images: test_split.len(),
        attenuation,
        compounding,
    };
    let json = serde_json::to_vec_pretty(&result).expect("theory serialises");
    write_atomic(&ctx.out.result_json("theory"), &json)?;
    Ok(result)
}

/// Write `results/<exp>.json` and `.csv` atomically.
pub fn write_result(out: &RunDir, result: &ExperimentResult) -> Result<(), VisionError> {
    // A non-finite or out-of-range score is a misfit input or a bug: refused, never written.
    result.check_values()?;
    let json = serde_json::to_vec_pretty(result).expect("result serialises");
    out.write_result(&result.experiment, &json, result.to_csv().as_bytes()).map_err(|(path, e)| VisionError::io(path)(e))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_plan_counts_the_models_resuming_and_the_epochs_their_snapshots_hold() {
        let t = |epochs_done| ToTrain { key: "k".into(), seconds: 30.0, epochs_done, remaining_seconds: (30 - epochs_done) as f64 };
        let plan = Plan { models: 5, reused: 1, to_train: vec![t(13), t(0), t(13), t(0)] };
        assert_eq!(plan.resumed(), (2, 26));
        // The one-at-a-time estimate is what the snapshots leave: 17 + 30 + 17 + 30.
        assert_eq!(plan.train_seconds(), 94.0);
        assert_eq!(Plan { to_train: vec![t(0)], ..plan.clone() }.resumed(), (0, 0));
        // Nothing to train is +0 seconds, not −0.
        let none = Plan { to_train: vec![], ..plan }.train_seconds();
        assert!(none == 0.0 && none.is_sign_positive(), "{none}");
    }

    #[test]
    fn the_wall_time_deals_the_models_to_the_jobs_and_stretches_an_oversubscribed_machine() {
        let t = |remaining_seconds| ToTrain { key: "k".into(), seconds: 30.0, epochs_done: 0, remaining_seconds };
        let plan = Plan { models: 4, reused: 0, to_train: vec![t(30.0), t(10.0), t(10.0), t(30.0)] };
        // One job: the sum, whatever the cores.
        assert_eq!(plan.wall_seconds(1, 1, 2), 80.0);
        assert_eq!(plan.train_seconds(), 80.0);
        // Two 1-thread jobs on 2 cores: 30 | 10 + 10 | then the last 30 goes to the second job, free at 20.
        assert_eq!(plan.wall_seconds(2, 1, 2), 50.0);
        // Two 2-thread jobs on 2 cores share them: every model takes twice as long.
        assert_eq!(plan.wall_seconds(2, 2, 2), 100.0);
        // More jobs than models: the longest model.
        assert_eq!(plan.wall_seconds(8, 1, 8), 30.0);
        assert_eq!(Plan { to_train: vec![], ..plan }.wall_seconds(2, 1, 2), 0.0);
    }

    #[test]
    fn evals_read_back_bit_for_bit() {
        // A resumed run takes its accuracies and boundary RMS from this file, so every f64 must come
        // back exactly as written. serde_json's default float parser can miss by one ULP: this
        // value came back as 0.12499999895691873 before `float_roundtrip` was enabled.
        let dir = tempfile::tempdir().unwrap();
        let run = RunDir::new(dir.path());
        let mut c = EvalCache::default();
        c.boundary_rms.insert("testall".into(), vec![0.12499999895691871_f64, 1.0 / 3.0]);
        c.accuracy.insert("k/gaussian/0.1/first/testall".into(), 52.28);
        c.write(&run, "k").unwrap();
        let back = EvalCache::read(&run, "k");
        assert_eq!(back, c);
        for (a, b) in back.boundary_rms["testall"].iter().zip(&c.boundary_rms["testall"]) {
            assert_eq!(a.to_bits(), b.to_bits());
        }
        // The file is the flat map every earlier run wrote, so their caches are reused as they are.
        let flat: BTreeMap<String, f64> = serde_json::from_slice(&std::fs::read(run.evals("k")).unwrap()).unwrap();
        let keys: Vec<&str> = flat.keys().map(String::as_str).collect();
        assert_eq!(keys, ["boundary_rms/0/testall", "boundary_rms/1/testall", "k/gaussian/0.1/first/testall"]);
        // A list with a gap (a boundary lost) is not trusted: it is measured again.
        let gap: BTreeMap<&str, f64> = [("boundary_rms/0/t", 1.0), ("boundary_rms/2/t", 2.0)].into();
        write_atomic(&run.evals("g"), &serde_json::to_vec(&gap).unwrap()).unwrap();
        assert!(EvalCache::read(&run, "g").boundary_rms.is_empty());
        assert_eq!(EvalCache::read(&run, "missing"), EvalCache::default());
    }
}
