//! Experiment 6: separately trained modules composed at inference, the regime the paper's §5.4 names
//! and never tests.
//!
//! Per seed:
//! 1. an upstream module **U** (the pipeline's module A with a linear head of its own: a depth-1
//!    pipeline) is trained on CIFAR-10, then frozen; its output, module A's `[N, d]` features, is the
//!    seam signal;
//! 2. **U′**, U fine-tuned for a few more epochs on augmented data from U's weights (a module update
//!    by its own team);
//! 3. a downstream module **D** (the blocks and head, [`crate::model::downstream`]) is trained on U's
//!    frozen clean outputs behind each seam condition ([`SeamCondition`]);
//! 4. U changes underneath D, which is not retrained ([`SeamCell`]): a gain on U's output, U′ in U's
//!    place, shifted input images (so U's BatchNorm statistics no longer fit), or Gaussian noise on
//!    U's output at raw σ or σ scaled by U's clean per-dimension RMS.
//!
//! Measured: the accuracy of D∘U after the change relative to D∘U before it (retained, %), with the
//! same seam guard in both. Every change acts on the seam signal before D, so all seam conditions
//! of a seed face the same perturbed signal (the noise draws too). The training-free seam is the
//! `none` D with `B(x, E0)` put in front of it at inference, E0 the mean energy of U's clean outputs
//! on the training images ([`crate::seam::Calibration`], kept as `evals/<U>.seam-calibration.json`).
//!
//! Models, evaluations and results live where the other experiments' do ([`crate::reproduce`]):
//! U, U′ and every D are ordinary trained models (D's training data is U's outputs, so its key
//! carries U's), every measured cell is in `evals/<D>.json`, and a run killed at any point goes on.

use std::collections::BTreeMap;
use std::path::Path;
use std::time::Instant;

use ecnp_core::results::{ExperimentResult, ResultRow, TableKind};
use ecnp_core::rng::derive_seed;
use ecnp_core::{Noise, NoiseKind, Preset, SeamChange, SeamCondition};
use serde::{Deserialize, Serialize};
use tch::{Kind, Tensor};

use crate::checkpoint;
use crate::data::Split;
use crate::data::shift::{Shift, ShiftKind};
use crate::error::VisionError;
use crate::experiment::ModelJob;
use crate::model::{Arch, BoundaryNet, Condition, DownstreamConfig, InitScheme, PenaltyReduction, PipelineConfig};
use crate::reproduce::{self, Context, EvalCache, TrainingSet};
use crate::seam::{Calibration, SeamGuard};
use crate::train::{Schedule, TrainConfig};

/// The upstream module's training.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct UpstreamSpec {
    /// Width of module A's output, the seam: d.
    pub d: i64,
    /// Seeds (one U, U′ and set of D per seed).
    pub seeds: Vec<u64>,
    /// Epochs.
    pub epochs: usize,
    /// Minibatch size.
    pub batch_size: usize,
    /// Adam's learning rate.
    pub lr: f64,
    /// Learning-rate schedule.
    pub schedule: Schedule,
    /// Augmentation.
    #[serde(default)]
    pub augment: bool,
    /// Layer initialisation (U's and D's).
    #[serde(default)]
    pub init: InitScheme,
}

/// U's update: more epochs from U's weights.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FinetuneSpec {
    /// Epochs.
    pub epochs: usize,
    /// Adam's learning rate (a fresh optimizer).
    pub lr: f64,
    /// Learning-rate schedule over the fine-tuning epochs.
    pub schedule: Schedule,
    /// Augmentation (random crop and flip).
    pub augment: bool,
}

/// The downstream modules' training.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DownstreamSpec {
    /// Processing blocks.
    pub blocks: usize,
    /// Epochs.
    pub epochs: usize,
    /// Minibatch size.
    pub batch_size: usize,
    /// Adam's learning rate.
    pub lr: f64,
    /// Learning-rate schedule.
    pub schedule: Schedule,
    /// The budget E0 of the D trained behind conservation (and of l2fixed).
    pub e0: f64,
    /// The seam conditions, in table order.
    pub seams: Vec<SeamCondition>,
}

/// What changes underneath D.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ChangesSpec {
    /// Gains g of U's output.
    pub gains: Vec<f64>,
    /// Image shifts.
    pub shifts: Vec<ShiftKind>,
    /// Their severities (1–5).
    pub severities: Vec<u8>,
    /// Gaussian noise levels on U's output.
    pub sigmas: Vec<f64>,
    /// Raw σ and/or σ scaled by U's clean per-dimension RMS.
    pub snr_matched: Vec<bool>,
    /// Evaluation batch size.
    #[serde(default = "default_eval_batch")]
    pub batch: i64,
}

fn default_eval_batch() -> i64 {
    1000
}

/// What a preset may change.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModularPreset {
    /// Epochs of U and of every D.
    pub epochs: Option<usize>,
    /// Fine-tuning epochs.
    pub finetune_epochs: Option<usize>,
    /// Train on the first n images of each class.
    pub train_per_class: Option<usize>,
    /// Evaluate on the first n test images of each class.
    pub test_per_class: Option<usize>,
}

/// A modular experiment file (`experiments/exp6.toml`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModularSpec {
    /// Id.
    pub name: String,
    /// Human title.
    pub title: String,
    /// Table layout (`seam`).
    pub table: TableKind,
    /// U.
    pub upstream: UpstreamSpec,
    /// U′.
    pub finetune: FinetuneSpec,
    /// D.
    pub downstream: DownstreamSpec,
    /// The changes.
    pub changes: ChangesSpec,
    /// Presets (`quick`, `smoke`).
    #[serde(default)]
    pub presets: BTreeMap<Preset, ModularPreset>,
}

/// One measured change: what, how much, raw or SNR-matched.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SeamCell {
    /// What changes.
    pub change: SeamChange,
    /// How much (gain, epochs, severity or σ).
    pub level: f64,
    /// For noise: σ scaled by U's clean per-dimension RMS.
    pub snr_matched: bool,
}

impl SeamCell {
    /// Its label in a D's evaluations (and the seed label of its noise).
    pub fn label(&self) -> String {
        let snr = if self.snr_matched { "/snr" } else { "" };
        format!("{}/{}{snr}", self.change.name(), self.level)
    }
}

/// One seed's models.
#[derive(Clone, Debug, PartialEq)]
pub struct SeedModels {
    /// The seed.
    pub seed: u64,
    /// U.
    pub upstream: ModelJob,
    /// U′ (starts from U's weights).
    pub finetuned: ModelJob,
    /// D behind each seam condition, in the spec's order (the training-free seam's D is the `none` one).
    pub downstream: Vec<(SeamCondition, ModelJob)>,
}

/// A modular experiment under a preset: exactly what will run.
#[derive(Clone, Debug, PartialEq)]
pub struct ModularResolved {
    /// The spec.
    pub spec: ModularSpec,
    /// The preset.
    pub preset: Preset,
    /// What the preset changed, one line each.
    pub changes: Vec<String>,
    /// Per seed, its models.
    pub seeds: Vec<SeedModels>,
    /// The changes measured on every D.
    pub cells: Vec<SeamCell>,
    /// Test images per class (None: all).
    pub test_per_class: Option<usize>,
}

/// How D is trained behind a seam condition, and what stands in front of it at inference.
fn seam_setup(seam: SeamCondition, e0: f64) -> (Condition, bool, bool) {
    // (D's condition, a seam BatchNorm, the calibrated budget put in front at inference)
    match seam {
        SeamCondition::None => (Condition::Baseline, false, false),
        SeamCondition::Conservation => (Condition::Conservation { e0 }, false, false),
        SeamCondition::ConservationInference => (Condition::Baseline, false, true),
        SeamCondition::Rmsnorm => (Condition::Rmsnorm, false, false),
        SeamCondition::Layernorm => (Condition::Layernorm, false, false),
        SeamCondition::L2fixed => (Condition::L2fixed { e0 }, false, false),
        SeamCondition::Batchnorm => (Condition::Baseline, true, false),
    }
}

impl ModularResolved {
    /// The models trained on images (U and U′ of every seed), for a run's plan; the downstream
    /// modules train on cached features in seconds.
    pub fn image_models(&self) -> impl Iterator<Item = &ModelJob> {
        self.seeds.iter().flat_map(|s| [&s.upstream, &s.finetuned])
    }
}

impl ModularSpec {
    /// Parse a spec from TOML text; `origin` names it in errors.
    pub fn from_toml(text: &str, origin: &str) -> Result<ModularSpec, VisionError> {
        let mut spec: ModularSpec = toml::from_str(text).map_err(|e| VisionError::Config(format!("{origin}: {e}")))?;
        for s in &mut spec.changes.sigmas {
            *s += 0.0; // −0.0 keys and seeds as 0
        }
        spec.check(origin)?;
        Ok(spec)
    }

    fn check(&self, origin: &str) -> Result<(), VisionError> {
        let bad = |m: String| Err(VisionError::Config(format!("{origin}: {m}")));
        ecnp_core::io::check_name("name", &self.name).or_else(|e| bad(e.to_string()))?;
        if self.table != TableKind::Seam {
            return bad("table must be \"seam\" for a modular experiment".into());
        }
        let (u, d, c) = (&self.upstream, &self.downstream, &self.changes);
        if u.seeds.is_empty() || d.seams.is_empty() {
            return bad("upstream.seeds and downstream.seams must not be empty".into());
        }
        for (key, n) in [("upstream.epochs", u.epochs), ("finetune.epochs", self.finetune.epochs), ("downstream.epochs", d.epochs)] {
            if n == 0 {
                return bad(format!("{key} must be at least 1, got 0"));
            }
        }
        if d.blocks < 1 {
            return bad("downstream.blocks must be at least 1".into());
        }
        let mut seen = d.seams.clone();
        seen.sort();
        seen.dedup();
        if seen.len() != d.seams.len() {
            return bad(format!("downstream.seams lists a condition twice: {:?}", d.seams.iter().map(|s| s.name()).collect::<Vec<_>>()));
        }
        if c.gains.iter().any(|g| !(g.is_finite() && *g > 0.0)) {
            return bad(format!("changes.gains must be finite and > 0, got {:?}", c.gains));
        }
        if let Some(s) = c.severities.iter().find(|s| !(1..=5).contains(*s)) {
            return bad(format!("changes.severities must be 1 to 5, got {s}"));
        }
        for s in &c.sigmas {
            Noise::new(NoiseKind::Gaussian, *s).map_err(|e| VisionError::Config(format!("{origin}: changes.sigmas: {e}")))?;
        }
        if c.batch < 1 {
            return bad(format!("changes.batch must be at least 1, got {}", c.batch));
        }
        for (name, p) in &self.presets {
            for (key, v) in
                [("epochs", p.epochs), ("finetune_epochs", p.finetune_epochs), ("train_per_class", p.train_per_class), ("test_per_class", p.test_per_class)]
            {
                if v == Some(0) {
                    return bad(format!("presets.{name}.{key} must be at least 1, got 0"));
                }
            }
        }
        Preset::check_defined(&self.presets).or_else(|e| bad(e.to_string()))
    }

    /// The spec under `preset`, for data with `data_fingerprint`.
    pub fn resolve(&self, preset: Preset, data_fingerprint: &str) -> Result<ModularResolved, VisionError> {
        let p = preset.pick(&self.presets, &self.name)?;
        let (u, f, d) = (&self.upstream, &self.finetune, &self.downstream);
        let mut changes = vec![];
        let epochs = p.epochs.unwrap_or(u.epochs);
        if epochs != u.epochs {
            changes.push(format!("epochs of U {} → {epochs}", u.epochs));
        }
        let d_epochs = p.epochs.unwrap_or(d.epochs);
        if d_epochs != d.epochs {
            changes.push(format!("epochs of D {} → {d_epochs}", d.epochs));
        }
        let f_epochs = p.finetune_epochs.unwrap_or(f.epochs);
        if f_epochs != f.epochs {
            changes.push(format!("fine-tuning epochs {} → {f_epochs}", f.epochs));
        }
        if let Some(n) = p.train_per_class {
            changes.push(format!("training images 50,000 → {} (first {n} per class)", n * 10));
        }
        if let Some(n) = p.test_per_class {
            changes.push(format!("test images 10,000 → {} (first {n} per class)", n * 10));
        }
        let mut seeds = vec![];
        for &seed in &u.seeds {
            let upstream = TrainConfig {
                arch: Arch::Pipeline(PipelineConfig { depth: 1, d: u.d, gate_hidden: None }),
                init: u.init,
                condition: Condition::Baseline,
                seed,
                epochs,
                batch_size: u.batch_size,
                lr: u.lr,
                schedule: u.schedule,
                grad_clip: None,
                augment: u.augment,
                train_per_class: p.train_per_class,
                data_fingerprint: data_fingerprint.to_string(),
                start_from: None,
            };
            let finetuned =
                TrainConfig { epochs: f_epochs, lr: f.lr, schedule: f.schedule, augment: f.augment, start_from: Some(upstream.key()), ..upstream.clone() };
            let mut downstream = vec![];
            for &seam in &d.seams {
                let (condition, seam_batchnorm, _) = seam_setup(seam, d.e0);
                let config = TrainConfig {
                    arch: Arch::Downstream(DownstreamConfig { blocks: d.blocks, d: u.d, seam_batchnorm }),
                    init: u.init,
                    condition: condition.with_penalty_reduction(PenaltyReduction::default()),
                    seed,
                    epochs: d_epochs,
                    batch_size: d.batch_size,
                    lr: d.lr,
                    schedule: d.schedule,
                    grad_clip: None,
                    augment: false,
                    train_per_class: p.train_per_class,
                    // D's training data is U's outputs: U's key is part of it.
                    data_fingerprint: format!("{data_fingerprint}/upstream/{}", upstream.key()),
                    start_from: None,
                };
                downstream.push((seam, config));
            }
            for c in std::iter::once(&upstream).chain(std::iter::once(&finetuned)).chain(downstream.iter().map(|(_, c)| c)) {
                c.validate().map_err(|e| VisionError::Config(format!("experiment {}: {e}", self.name)))?;
            }
            let job = |config: TrainConfig, depth| ModelJob { config, depth: Some(depth) };
            seeds.push(SeedModels {
                seed,
                upstream: job(upstream, 1),
                finetuned: job(finetuned, 1),
                downstream: downstream.into_iter().map(|(s, c)| (s, job(c, d.blocks + 1))).collect(),
            });
        }
        let c = &self.changes;
        let mut cells: Vec<SeamCell> = c.gains.iter().map(|g| SeamCell { change: SeamChange::Gain, level: *g, snr_matched: false }).collect();
        cells.push(SeamCell { change: SeamChange::Finetune, level: f_epochs as f64, snr_matched: false });
        for kind in &c.shifts {
            for s in &c.severities {
                cells.push(SeamCell { change: shift_change(*kind), level: f64::from(*s), snr_matched: false });
            }
        }
        for &snr in &c.snr_matched {
            for &sigma in &c.sigmas {
                cells.push(SeamCell { change: SeamChange::Gaussian, level: sigma, snr_matched: snr });
            }
        }
        Ok(ModularResolved { spec: self.clone(), preset, changes, seeds, cells, test_per_class: p.test_per_class })
    }
}

fn shift_change(kind: ShiftKind) -> SeamChange {
    match kind {
        ShiftKind::Brightness => SeamChange::Brightness,
        ShiftKind::Contrast => SeamChange::Contrast,
        ShiftKind::GaussianBlur => SeamChange::GaussianBlur,
    }
}

fn change_shift(change: SeamChange) -> Option<ShiftKind> {
    match change {
        SeamChange::Brightness => Some(ShiftKind::Brightness),
        SeamChange::Contrast => Some(ShiftKind::Contrast),
        SeamChange::GaussianBlur => Some(ShiftKind::GaussianBlur),
        _ => None,
    }
}

/// Load the registry's modular experiment `id`: its file under `dir` (default `./experiments`) if
/// present there, else the built-in copy.
pub fn load(id: &str, dir: Option<&Path>) -> Result<ModularSpec, VisionError> {
    let entry = ecnp_core::registry::find(id)?;
    let (Some(file), Some(builtin), ecnp_core::registry::Engine::Modular) = (entry.file, entry.builtin, entry.engine) else {
        return Err(VisionError::Config(format!("experiment {id} is not a modular experiment")));
    };
    let path = dir.unwrap_or(Path::new("experiments")).join(file);
    let spec = if path.is_file() {
        let text = std::fs::read_to_string(&path).map_err(VisionError::io(&path))?;
        ModularSpec::from_toml(&text, &path.display().to_string())?
    } else {
        ModularSpec::from_toml(builtin, &format!("built-in {file}"))?
    };
    if spec.name != id {
        return Err(VisionError::Config(format!("{}: name = {:?}, but the file is experiment {id}'s (set name = {id:?})", path.display(), spec.name)));
    }
    Ok(spec)
}

/// A stable hash of a modular spec.
pub fn spec_key(spec: &ModularSpec) -> String {
    format!("{:016x}", ecnp_core::rng::stable_hash(serde_json::to_string(spec).expect("spec serialises").as_bytes()))
}

/// U's output (module A's features, evaluation mode) for `images`, in batches.
///
/// # Shapes
/// `images`: `[N, 3, 32, 32]` → `[N, d]`
pub fn seam_signal(upstream: &dyn BoundaryNet, images: &Tensor, batch: i64) -> Tensor {
    let _g = tch::no_grad_guard();
    crate::eval::map_batches(images, batch, |x| Ok(upstream.features(x, &Condition::Baseline, false))).expect("module A's forward pass returns no error")
}

/// The per-dimension RMS of seam signals, averaged over the samples (what an SNR-matched σ is
/// scaled by).
pub fn signal_rms(x: &Tensor) -> f64 {
    (crate::ops::energy(x) / crate::ops::slots(x) as f64).sqrt().mean(Kind::Double).double_value(&[])
}

/// The test images and their tag in evaluation labels.
struct TestImages {
    split: Split,
    images: Tensor,
    labels: Tensor,
    tag: String,
}

impl TestImages {
    fn new(ctx: &Context<'_>, r: &ModularResolved) -> TestImages {
        let split = reproduce::subset(&ctx.data.test, r.test_per_class);
        let (images, labels) = ctx.tensors(&split);
        let tag = r.test_per_class.map_or_else(|| "testall".to_string(), |n| format!("test{n}pc"));
        TestImages { split, images, labels, tag }
    }
}

/// The label of a seam condition's cell `what` (a [`SeamCell::label`], or `clean`) in its D's
/// `evals/<D>.json`.
fn cell_label(seam: SeamCondition, what: &str, tag: &str) -> String {
    let guard = if seam_setup(seam, 0.0).2 { "calibrated" } else { "off" };
    format!("{guard}/{what}/{tag}")
}

/// Every cell label a seed's D behind `seam` must hold: the clean one, then every change's.
fn cell_labels(r: &ModularResolved, seam: SeamCondition, tag: &str) -> Vec<String> {
    std::iter::once("clean".to_string()).chain(r.cells.iter().map(SeamCell::label)).map(|what| cell_label(seam, &what, tag)).collect()
}

/// Whether seed `s` is whole: U, U′ and every D trained, every cell of every D measured.
fn seed_is_whole(ctx: &Context<'_>, r: &ModularResolved, s: &SeedModels, tag: &str) -> bool {
    let trained = |j: &ModelJob| checkpoint::exists(&ctx.out, &j.config.key());
    trained(&s.upstream)
        && trained(&s.finetuned)
        && s.downstream.iter().all(|(seam, j)| {
            let cache = EvalCache::read(&ctx.out, &j.config.key());
            trained(j) && cell_labels(r, *seam, tag).iter().all(|l| cache.accuracy.contains_key(l))
        })
}

/// A worker's pass over a modular experiment (`reproduce --jobs N`): every seed neither whole nor
/// held by another process is claimed (a lock of its own, taken without waiting) and made whole —
/// U, U′, every D and every cell — one seed at a time. A lock dies with its process, so a dead
/// worker's seed is claimed by the next pass. No result is written: the run that started the
/// workers assembles it from what they left (every model and cell is on disk).
pub fn work(ctx: &mut Context<'_>, r: &ModularResolved) -> Result<reproduce::WorkDone, VisionError> {
    let test = TestImages::new(ctx, r);
    let mut done = reproduce::WorkDone::default();
    for (i, s) in r.seeds.iter().enumerate() {
        if seed_is_whole(ctx, r, s, &test.tag) {
            done.whole += 1;
            continue;
        }
        let claim = format!("{}-seed-{}", r.spec.name, s.upstream.config.key());
        let Some(_lock) = ctx.out.try_lock_model(&claim).map_err(VisionError::io(ctx.out.locks()))? else {
            done.busy += 1;
            continue;
        };
        let tag = format!("[{} seed {}/{}]", r.spec.name, i + 1, r.seeds.len());
        seed_rows(ctx, r, s, &test, &tag)?;
        done.made += 1;
    }
    Ok(done)
}

/// Run a resolved modular experiment and write its result files; returns the result.
pub fn run(ctx: &mut Context<'_>, r: &ModularResolved) -> Result<ExperimentResult, VisionError> {
    let key = spec_key(&r.spec);
    reproduce::check_result_slot(&ctx.out, &r.spec.name, &key)?;
    ctx.out.remove_stale_temporaries();
    let test = TestImages::new(ctx, r);
    let (mut rows, mut boundary_rms, mut parameters) = (vec![], BTreeMap::new(), BTreeMap::new());
    for (i, s) in r.seeds.iter().enumerate() {
        let tag = format!("[{} seed {}/{}]", r.spec.name, i + 1, r.seeds.len());
        let seed = seed_rows(ctx, r, s, &test, &tag)?;
        rows.extend(seed.rows);
        boundary_rms.insert(seed.upstream_rms.0, vec![seed.upstream_rms.1]);
        parameters.extend(seed.parameters);
    }
    let u = &r.seeds[0].upstream.config;
    let result = ExperimentResult {
        schema: ecnp_core::results::SCHEMA,
        experiment: r.spec.name.clone(),
        title: r.spec.title.clone(),
        table: r.spec.table,
        init: r.spec.upstream.init.name().into(),
        preset: r.preset.name().into(),
        preset_changes: r.changes.clone(),
        seeds: r.spec.upstream.seeds.clone(),
        epochs: u.epochs,
        train_images: u.train_per_class.map_or(ctx.data.train.len(), |n| n * 10),
        test_images: test.split.len(),
        normalization: (ctx.norm.mean, ctx.norm.std),
        device: format!("{:?}", ctx.device),
        threads: ctx.threads,
        rows,
        paper: vec![],
        boundary_rms,
        parameters,
        spec_key: Some(key),
        metric: ecnp_core::results::Metric::Accuracy,
    };
    reproduce::write_result(&ctx.out, &result)?;
    Ok(result)
}

/// What one seed adds to the result.
struct SeedResult {
    /// Its rows: every seam condition × every change.
    rows: Vec<ResultRow>,
    /// U's key and the per-dimension RMS of its clean test outputs.
    upstream_rms: (String, f64),
    /// Each D's key and trainable parameters.
    parameters: Vec<(String, i64)>,
}

/// One seed: U and U′ trained (or reused), every D trained on U's outputs, every change measured.
fn seed_rows(ctx: &mut Context<'_>, r: &ModularResolved, s: &SeedModels, test: &TestImages, tag: &str) -> Result<SeedResult, VisionError> {
    let preset = r.preset.name();
    let batch = r.spec.changes.batch;
    let made = |ctx: &mut Context<'_>, job: &ModelJob, what: &str| -> Result<Box<dyn BoundaryNet>, VisionError> {
        let key = job.config.key();
        let _lock = reproduce::lock_model(ctx, &key, tag)?;
        ctx.out.remove_temporaries_of(&key);
        ctx.say(&format!("{tag} {what}"));
        Ok(reproduce::ensure_model(ctx, job, preset, (&test.images, &test.labels), tag)?.1)
    };
    let upstream = made(ctx, &s.upstream, "U: module A with its own head")?;
    let finetuned = made(ctx, &s.finetuned, "U′: U fine-tuned on augmented data")?;
    let ukey = s.upstream.config.key();
    let clean = seam_signal(upstream.as_ref(), &test.images, batch);
    let rms = signal_rms(&clean);
    let mut out = SeedResult { rows: vec![], upstream_rms: (ukey.clone(), rms), parameters: vec![] };

    // U's outputs on the training images: D's training data and the calibration's source, made
    // only when something still needs them.
    let cal_path = ctx.out.seam_calibration(&ukey);
    let untrained = s.downstream.iter().any(|(_, j)| !checkpoint::exists(&ctx.out, &j.config.key()));
    let calibration_file = Calibration::load(&cal_path).ok();
    let training = if untrained || calibration_file.is_none() {
        let (xi, yi) = ctx.tensors(&reproduce::subset(&ctx.data.train, s.upstream.config.train_per_class));
        let (mx, my) = ctx.tensors(&ctx.data.test.first_per_class(100));
        Some(TrainingSet {
            images: seam_signal(upstream.as_ref(), &xi, batch),
            labels: yi,
            monitor_images: seam_signal(upstream.as_ref(), &mx, batch),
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
        (None, None) => unreachable!("the training signals are made when the calibration is missing"),
    };
    ctx.say(&format!(
        "{tag} seam: U's clean outputs have mean energy {:.3} (sd {:.3}, {} training images), per-dimension RMS {rms:.4} on the test images",
        calibration.mean_energy, calibration.energy_std, calibration.samples
    ));

    // Every D, trained on U's clean outputs (the training-free seam reuses the `none` D).
    let mut nets: BTreeMap<String, Box<dyn BoundaryNet>> = BTreeMap::new();
    for (seam, job) in &s.downstream {
        let key = job.config.key();
        if nets.contains_key(&key) {
            continue;
        }
        let _lock = reproduce::lock_model(ctx, &key, tag)?;
        ecnp_core::io::remove_temporaries_of(&ctx.out.models(), &key);
        let set = |_: &Context<'_>| {
            let t = training.as_ref().expect("made when a D is untrained");
            Ok(TrainingSet {
                images: t.images.shallow_clone(),
                labels: t.labels.shallow_clone(),
                monitor_images: t.monitor_images.shallow_clone(),
                monitor_labels: t.monitor_labels.shallow_clone(),
            })
        };
        ctx.say(&format!("{tag} D behind seam {}", seam.name()));
        let (_, net) = reproduce::ensure_model_on(ctx, job, preset, (&clean, &test.labels), tag, &set)?;
        nets.insert(key, net);
    }

    // The changed seam signals, made once per seed for every D, only if a cell is missing.
    let guard_of = |seam: SeamCondition| if seam_setup(seam, 0.0).2 { SeamGuard::calibrated(&calibration) } else { SeamGuard::Off };
    let label = |seam: SeamCondition, what: &str| cell_label(seam, what, &test.tag);
    let caches: Vec<EvalCache> = s.downstream.iter().map(|(_, j)| EvalCache::read(&ctx.out, &j.config.key())).collect();
    let missing = s.downstream.iter().zip(&caches).any(|((seam, _), c)| cell_labels(r, *seam, &test.tag).iter().any(|l| !c.accuracy.contains_key(l)));
    let signals = if missing { changed_signals(ctx, r, s, (upstream.as_ref(), finetuned.as_ref()), &clean, rms, test, tag)? } else { BTreeMap::new() };

    for ((seam, job), mut cache) in s.downstream.iter().zip(caches) {
        let key = job.config.key();
        let net = &nets[&key];
        let guard = guard_of(*seam);
        let condition = job.config.condition;
        let mut measured = 0;
        for what in std::iter::once("clean".to_string()).chain(r.cells.iter().map(SeamCell::label)) {
            let l = label(*seam, &what);
            if cache.accuracy.contains_key(&l) {
                continue;
            }
            let x = guard.apply(&signals[&what]);
            let acc = crate::train::accuracy(net.as_ref(), &condition, &x, &test.labels, batch)?;
            cache.accuracy.insert(l, acc);
            measured += 1;
        }
        if measured > 0 {
            let _lock = reproduce::lock_model(ctx, &key, tag)?;
            // Another process may have measured cells meanwhile: keep theirs too.
            let mut on_disk = EvalCache::read(&ctx.out, &key);
            on_disk.accuracy.extend(cache.accuracy.clone());
            on_disk.write(&ctx.out, &key)?;
            cache = on_disk;
        }
        out.parameters.push((key.clone(), job.config.arch.parameters()));
        let clean_acc = cache.accuracy[&label(*seam, "clean")];
        let e0 = match guard {
            SeamGuard::Conservation { e0 } => Some(e0),
            _ => condition.e0(),
        };
        for cell in &r.cells {
            let acc = cache.accuracy[&label(*seam, &cell.label())];
            out.rows.push(ResultRow {
                model_key: key.clone(),
                arch: job.config.arch.kind().name().into(),
                depth: job.depth,
                norm: None,
                width: None,
                condition: seam.name().into(),
                e0,
                penalty_reduction: None,
                seed: s.seed,
                noise: cell.change.name().into(),
                sigma: cell.level,
                boundaries: "seam".into(),
                snr_matched: cell.snr_matched,
                snr_scale: cell.snr_matched.then(|| vec![rms]),
                accuracy: acc,
                clean_accuracy: clean_acc,
                retained: if clean_acc > 0.0 { 100.0 * acc / clean_acc } else { 0.0 },
                draws: None,
            });
        }
        ctx.say(&format!(
            "{tag} seam {:<22} clean D∘U {clean_acc:.2}%{}",
            seam.name(),
            if measured > 0 { format!(" ({measured} cells measured)") } else { String::new() }
        ));
    }
    Ok(out)
}

/// The seam signal after every change of `r` (by cell label, and the clean one as `clean`), for
/// every D of the seed: gains of U's clean test outputs, U′'s outputs, U's outputs on the shifted
/// images, and noise drawn from a seed of U's key and the cell.
#[allow(clippy::too_many_arguments)]
fn changed_signals(
    ctx: &mut Context<'_>,
    r: &ModularResolved,
    s: &SeedModels,
    (upstream, finetuned): (&dyn BoundaryNet, &dyn BoundaryNet),
    clean: &Tensor,
    rms: f64,
    test: &TestImages,
    tag: &str,
) -> Result<BTreeMap<String, Tensor>, VisionError> {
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
                let sigma = if cell.snr_matched { cell.level * rms } else { cell.level };
                let noise = Noise::new(NoiseKind::Gaussian, sigma).map_err(|e| VisionError::Config(e.to_string()))?;
                let mut rng = ecnp_core::rng::seeded(derive_seed(s.seed, &format!("{}/{ukey}/{}", r.spec.name, cell.label())));
                crate::noise::apply(clean, &noise, None, &mut rng)?
            }
            kind => {
                let shift = Shift { kind: change_shift(kind).expect("the other changes are shifts"), severity: cell.level as u8 };
                let key = shift.label();
                if !shifted.contains_key(&key) {
                    let split = shift.apply(&test.split).expect("severities are checked 1–5");
                    let (images, _) = ctx.tensors(&split);
                    shifted.insert(key.clone(), seam_signal(upstream, &images, batch));
                }
                shifted[&key].shallow_clone()
            }
        };
        signals.insert(cell.label(), x);
    }
    signals.insert("clean".into(), clean.shallow_clone());
    ctx.say(&format!("{tag} made {} changed seam signals in {:.1} s", signals.len(), t0.elapsed().as_secs_f64()));
    Ok(signals)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_shipped_grid_and_its_presets() {
        let spec = load("exp6", None).unwrap();
        let paper = spec.resolve(Preset::Paper, "fp").unwrap();
        assert!(paper.changes.is_empty());
        assert_eq!(paper.seeds.len(), 5);
        let quick = spec.resolve(Preset::Quick, "fp").unwrap();
        assert_eq!(quick.cells.len(), paper.cells.len());
        assert!(quick.changes.iter().any(|c| c.starts_with("epochs of U 30 → 3")), "{:?}", quick.changes);
        for s in &quick.seeds {
            let u = &s.upstream.config;
            assert_eq!(u.arch, Arch::Pipeline(PipelineConfig { depth: 1, d: 64, gate_hidden: None }));
            assert_eq!(s.finetuned.config.start_from.as_deref(), Some(u.key().as_str()));
            assert!(s.finetuned.config.augment && !u.augment);
            // Every D's key carries its U's (its training data is U's outputs), and the
            // training-free seam reuses the `none` D.
            for (_, d) in &s.downstream {
                assert!(d.config.data_fingerprint.ends_with(&u.key()));
            }
            let key = |c: SeamCondition| s.downstream.iter().find(|(x, _)| *x == c).unwrap().1.config.key();
            assert_eq!(key(SeamCondition::None), key(SeamCondition::ConservationInference));
            assert_ne!(key(SeamCondition::None), key(SeamCondition::Batchnorm));
        }
        // Another seed, another U, other D.
        assert_ne!(quick.seeds[0].upstream.config.key(), quick.seeds[1].upstream.config.key());
    }

    #[test]
    fn bad_files_are_named() {
        let text = ecnp_core::registry::find("exp6").unwrap().builtin.unwrap();
        for (from, to, want) in [
            ("severities = [1, 2, 3, 4, 5]", "severities = [0, 2]", "changes.severities must be 1 to 5, got 0"),
            ("gains = [0.25, 0.5, 2.0, 4.0]", "gains = [0.0]", "changes.gains must be finite and > 0"),
            ("\"none\", \"conservation\",", "\"none\", \"none\",", "lists a condition twice"),
            ("table = \"seam\"", "table = \"seeds\"", "table must be \"seam\""),
        ] {
            assert!(text.contains(from), "{from}");
            let err = ModularSpec::from_toml(&text.replace(from, to), "x.toml").unwrap_err().to_string();
            assert!(err.starts_with("x.toml: ") && err.contains(want), "{err}");
        }
        assert!(load("exp1", None).unwrap_err().to_string().contains("not a modular experiment"));
    }

    #[test]
    fn noise_cells_are_seeded_by_upstream_and_level_alone() {
        let a = SeamCell { change: SeamChange::Gaussian, level: 0.2, snr_matched: false };
        let b = SeamCell { snr_matched: true, ..a };
        assert_eq!(a.label(), "gaussian/0.2");
        assert_eq!(b.label(), "gaussian/0.2/snr");
        assert_eq!(SeamCell { change: SeamChange::Gain, level: 4.0, snr_matched: false }.label(), "gain/4");
    }
}
