//! Experiment 6's file as data: the upstream, fine-tune, downstream and change sections, its
//! presets, and its resolution into seeds of models and seam cells.

use crate::data::shift::ShiftKind;
use crate::error::VisionError;
use crate::experiment::{ModelJob, ResolvedHead};
use crate::model::vit::{VitConfig, VitShape};
use crate::model::{
    Arch, Condition, DownstreamConfig, InitScheme, Norm, PenaltyReduction, PipelineConfig,
};
use crate::train::{Schedule, TrainConfig, is_zero, is_zero_epochs};
use ecnp_core::results::TableKind;
use ecnp_core::{Noise, NoiseKind, Preset, SeamChange, SeamCondition};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

/// The upstream module: what it is and how it is trained.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct UpstreamSpec {
    /// The CNN's U: width of module A's output, the seam, d. Exactly one of `d` and `vit`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub d: Option<i64>,
    /// A transformer's U instead: the first `depth` blocks of a transformer of this shape with a
    /// head of its own; the seam is the residual stream after them, and each D is the same
    /// shape's next `downstream.blocks` blocks behind it ([`crate::model::vit::VitFront::Seam`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub vit: Option<VitShape>,
    /// The transformer's normalisation, U's and D's alike (`pre_ln` or `none`; with `vit` only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub norm: Option<Norm>,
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
    /// AdamW's decoupled weight decay (0: Adam), U's and U′'s.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub weight_decay: f64,
    /// Epochs of linear learning-rate warm-up (U's).
    #[serde(default, skip_serializing_if = "is_zero_epochs")]
    pub warmup_epochs: usize,
}

impl UpstreamSpec {
    /// U's architecture, and D's with `blocks` blocks (a seam BatchNorm at its input if asked);
    /// `shape` is a transformer's U as resolved (the preset's, else the file's).
    fn architectures(
        &self,
        shape: Option<VitShape>,
        blocks: usize,
        seam_batchnorm: bool,
    ) -> (Arch, Arch) {
        match (self.d, shape) {
            (Some(d), _) => (
                Arch::Pipeline(PipelineConfig::plain(1, d)),
                Arch::Downstream(DownstreamConfig {
                    blocks,
                    d,
                    seam_batchnorm,
                }),
            ),
            (None, Some(shape)) => {
                let u: VitConfig = shape.with_norm(self.norm.unwrap_or(Norm::PreLn));
                (
                    Arch::Vit(u),
                    Arch::Vit(VitConfig { depth: blocks, ..u }.behind_seam()),
                )
            }
            (None, None) => unreachable!("checked: upstream.d or upstream.vit"),
        }
    }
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
    /// The budget E0 of the D trained behind conservation (and of l2fixed); behind a
    /// transformer's seam, the density per slot ρ0 (the transformer's hooks are density forms).
    pub e0: f64,
    /// The seam conditions, in table order.
    pub seams: Vec<SeamCondition>,
    /// AdamW's decoupled weight decay (0: Adam).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub weight_decay: f64,
    /// Epochs of linear learning-rate warm-up.
    #[serde(default, skip_serializing_if = "is_zero_epochs")]
    pub warmup_epochs: usize,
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

pub(crate) fn default_eval_batch() -> i64 {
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
    /// A transformer's U of another shape (a smaller one, for the test suite); D takes its width,
    /// heads and MLP ratio with `downstream.blocks` blocks. Left out of the spec's key when
    /// absent, so that Experiment 6's key stays the one measured/ keeps.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub vit: Option<VitShape>,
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
    /// Its preset, changes, test images and result key ([`spec_key`]).
    pub head: ResolvedHead,
    /// Per seed, its models.
    pub seeds: Vec<SeedModels>,
    /// The changes measured on every D.
    pub cells: Vec<SeamCell>,
}

/// How D is trained behind a seam condition, and what stands in front of it at inference.
pub(crate) fn seam_setup(seam: SeamCondition, e0: f64) -> (Condition, bool, bool) {
    // (D's condition, a seam BatchNorm, the calibrated budget put in front at inference)
    match seam {
        SeamCondition::None => (Condition::Baseline, false, false),
        SeamCondition::Conservation => (Condition::Conservation { e0 }, false, false),
        SeamCondition::ConservationToken => (Condition::ConservationToken { e0 }, false, false),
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
        let mut spec: ModularSpec = crate::experiment::parse_toml(text, origin)?;
        crate::experiment::clean_zeros(&mut spec.changes.sigmas);
        spec.check(origin)?;
        Ok(spec)
    }

    fn check(&self, origin: &str) -> Result<(), VisionError> {
        if let Some((path, v)) = ecnp_core::io::first_non_finite(self) {
            return Err(VisionError::ExperimentFile {
                origin: origin.to_string(),
                why: format!("{path} = {v}: every number of an experiment file must be finite"),
            });
        }
        let bad = |why: String| {
            Err(VisionError::ExperimentFile {
                origin: origin.to_string(),
                why,
            })
        };
        ecnp_core::io::check_name("name", &self.name).or_else(|e| bad(e.to_string()))?;
        if self.table != TableKind::Seam {
            return bad("table must be \"seam\" for a modular experiment".into());
        }
        let (u, d, c) = (&self.upstream, &self.downstream, &self.changes);
        if u.seeds.is_empty() || d.seams.is_empty() {
            return bad("upstream.seeds and downstream.seams must not be empty".into());
        }
        for (key, n) in [
            ("upstream.epochs", u.epochs),
            ("finetune.epochs", self.finetune.epochs),
            ("downstream.epochs", d.epochs),
        ] {
            if n == 0 {
                return bad(format!("{key} must be at least 1, got 0"));
            }
        }
        if d.blocks < 1 {
            return bad("downstream.blocks must be at least 1".into());
        }
        match (u.d, u.vit, u.norm) {
            (Some(_), None, None) => {}
            (None, Some(_), Some(Norm::PreLn | Norm::None)) => {
                if d.seams.contains(&SeamCondition::Batchnorm) {
                    return bad("downstream.seams: seam_batchnorm is the CNN's seam (a BatchNorm over d features); a transformer's seam is a token tensor: leave it out".into());
                }
            }
            (None, Some(_), Some(Norm::Bn)) => {
                return bad("upstream.norm is pre_ln or none for a transformer".into());
            }
            (None, Some(_), None) => {
                return bad("upstream.vit needs upstream.norm (pre_ln or none)".into());
            }
            (Some(_), _, _) | (None, None, _) => {
                return bad("upstream needs exactly one of d (the CNN's module A) and [upstream.vit] (a transformer's first blocks, with norm)".into());
            }
        }
        if d.seams.contains(&SeamCondition::ConservationToken) && u.vit.is_none() {
            return bad("downstream.seams: conservation_token is a transformer's seam (per token); the CNN's seam is one vector per sample: leave it out".into());
        }
        let mut seen = d.seams.clone();
        seen.sort();
        seen.dedup();
        if seen.len() != d.seams.len() {
            return bad(format!(
                "downstream.seams lists a condition twice: {:?}",
                d.seams.iter().map(|s| s.name()).collect::<Vec<_>>()
            ));
        }
        if c.gains.iter().any(|g| !(g.is_finite() && *g > 0.0)) {
            return bad(format!(
                "changes.gains must be finite and > 0, got {:?}",
                c.gains
            ));
        }
        if let Some(s) = c.severities.iter().find(|s| !(1..=5).contains(*s)) {
            return bad(format!("changes.severities must be 1 to 5, got {s}"));
        }
        for s in &c.sigmas {
            Noise::new(NoiseKind::Gaussian, *s).map_err(|e| VisionError::ExperimentFile {
                origin: origin.to_string(),
                why: format!("changes.sigmas: {e}"),
            })?;
        }
        if c.batch < 1 {
            return bad(format!("changes.batch must be at least 1, got {}", c.batch));
        }
        // A transformer's shape, U's and any preset's, must build (D's differs only in depth).
        let buildable = |whose: String, shape: Option<VitShape>| match shape {
            Some(v) => v
                .with_norm(u.norm.unwrap_or(Norm::PreLn))
                .check()
                .or_else(|e| bad(format!("{whose}: {e}"))),
            None => Ok(()),
        };
        buildable("upstream.vit".into(), u.vit)?;
        for (name, p) in &self.presets {
            if p.vit.is_some() && u.vit.is_none() {
                return bad(format!(
                    "presets.{name}.vit narrows a transformer's U; this U is the CNN's (upstream.d)"
                ));
            }
            buildable(format!("presets.{name}.vit"), p.vit)?;
            for (key, v) in [
                ("epochs", p.epochs),
                ("finetune_epochs", p.finetune_epochs),
                ("train_per_class", p.train_per_class),
                ("test_per_class", p.test_per_class),
            ] {
                if v == Some(0) {
                    return bad(format!("presets.{name}.{key} must be at least 1, got 0"));
                }
            }
        }
        Preset::check_defined(&self.presets).or_else(|e| bad(e.to_string()))
    }

    /// The spec under `preset`, for data with `data_fingerprint`.
    pub fn resolve(
        &self,
        preset: Preset,
        data_fingerprint: &str,
    ) -> Result<ModularResolved, VisionError> {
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
            changes.push(format!(
                "training images 50,000 → {} (first {n} per class)",
                n * 10
            ));
        }
        if let Some(n) = p.test_per_class {
            changes.push(format!(
                "test images 10,000 → {} (first {n} per class)",
                n * 10
            ));
        }
        if let (Some(shape), Some(small)) = (u.vit, p.vit) {
            changes.extend(shape.change_to(&small));
        }
        let epochs = Epochs {
            upstream: epochs,
            finetune: f_epochs,
            downstream: d_epochs,
            train_per_class: p.train_per_class,
            vit: p.vit.or(u.vit),
        };
        let seeds = u
            .seeds
            .iter()
            .map(|&seed| self.seed_models(seed, &epochs, data_fingerprint))
            .collect::<Result<Vec<_>, _>>()?;
        let c = &self.changes;
        let mut cells: Vec<SeamCell> = c
            .gains
            .iter()
            .map(|g| SeamCell {
                change: SeamChange::Gain,
                level: *g,
                snr_matched: false,
            })
            .collect();
        cells.push(SeamCell {
            change: SeamChange::Finetune,
            level: f_epochs as f64,
            snr_matched: false,
        });
        for kind in &c.shifts {
            for s in &c.severities {
                cells.push(SeamCell {
                    change: shift_change(*kind),
                    level: f64::from(*s),
                    snr_matched: false,
                });
            }
        }
        for &snr in &c.snr_matched {
            for &sigma in &c.sigmas {
                cells.push(SeamCell {
                    change: SeamChange::Gaussian,
                    level: sigma,
                    snr_matched: snr,
                });
            }
        }
        Ok(ModularResolved {
            spec: self.clone(),
            head: ResolvedHead {
                experiment: self.name.clone(),
                title: self.title.clone(),
                table: self.table,
                init: self.upstream.init,
                seeds: self.upstream.seeds.clone(),
                preset,
                changes,
                test_per_class: p.test_per_class,
                result_key: spec_key(self),
            },
            seeds,
            cells,
        })
    }

    /// Seed `seed`'s models: U, U′ (U fine-tuned from U's weights) and a D behind each seam
    /// condition, trained for `e`'s epochs.
    fn seed_models(
        &self,
        seed: u64,
        e: &Epochs,
        data_fingerprint: &str,
    ) -> Result<SeedModels, VisionError> {
        let (u, f, d) = (&self.upstream, &self.finetune, &self.downstream);
        let (u_arch, _) = u.architectures(e.vit, d.blocks, false);
        let upstream = TrainConfig {
            arch: u_arch,
            init: u.init,
            condition: Condition::Baseline,
            seed,
            epochs: e.upstream,
            batch_size: u.batch_size,
            lr: u.lr,
            schedule: u.schedule,
            grad_clip: None,
            weight_decay: u.weight_decay,
            warmup_epochs: u.warmup_epochs,
            augment: u.augment,
            train_per_class: e.train_per_class,
            data_fingerprint: data_fingerprint.to_string(),
            start_from: None,
        };
        let finetuned = TrainConfig {
            epochs: e.finetune,
            lr: f.lr,
            schedule: f.schedule,
            augment: f.augment,
            warmup_epochs: 0,
            start_from: Some(upstream.key()),
            ..upstream.clone()
        };
        let mut downstream = vec![];
        for &seam in &d.seams {
            let (condition, seam_batchnorm, _) = seam_setup(seam, d.e0);
            let config = TrainConfig {
                arch: u.architectures(e.vit, d.blocks, seam_batchnorm).1,
                init: u.init,
                condition: condition.with_penalty_reduction(PenaltyReduction::default()),
                seed,
                epochs: e.downstream,
                batch_size: d.batch_size,
                lr: d.lr,
                schedule: d.schedule,
                grad_clip: None,
                weight_decay: d.weight_decay,
                warmup_epochs: d.warmup_epochs,
                augment: false,
                train_per_class: e.train_per_class,
                // D's training data is U's outputs: U's key is part of it.
                data_fingerprint: format!("{data_fingerprint}/upstream/{}", upstream.key()),
                start_from: None,
            };
            downstream.push((seam, config));
        }
        for c in std::iter::once(&upstream)
            .chain(std::iter::once(&finetuned))
            .chain(downstream.iter().map(|(_, c)| c))
        {
            c.validate().map_err(|e| VisionError::ExperimentFile {
                origin: format!("experiment {}", self.name),
                why: e.to_string(),
            })?;
        }
        let job = |config: TrainConfig, depth| ModelJob {
            config,
            depth: Some(depth),
        };
        // The pipeline's depth counts module A; a transformer's, its blocks.
        let (u_depth, d_depth) = match e.vit {
            Some(v) => (v.depth, d.blocks),
            None => (1, d.blocks + 1),
        };
        Ok(SeedModels {
            seed,
            upstream: job(upstream, u_depth),
            finetuned: job(finetuned, u_depth),
            downstream: downstream
                .into_iter()
                .map(|(s, c)| (s, job(c, d_depth)))
                .collect(),
        })
    }
}

/// The epochs of a modular experiment's three kinds of module under a preset, and its training
/// images per class.
struct Epochs {
    upstream: usize,
    finetune: usize,
    downstream: usize,
    train_per_class: Option<usize>,
    /// A transformer's U: the preset's shape, else the file's (resolved once, here).
    vit: Option<VitShape>,
}

pub(crate) fn shift_change(kind: ShiftKind) -> SeamChange {
    match kind {
        ShiftKind::Brightness => SeamChange::Brightness,
        ShiftKind::Contrast => SeamChange::Contrast,
        ShiftKind::GaussianBlur => SeamChange::GaussianBlur,
    }
}

pub(crate) fn change_shift(change: SeamChange) -> Option<ShiftKind> {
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
    Ok(ecnp_core::registry::load_spec::<ModularSpec>(id, dir)?.0)
}

impl ecnp_core::registry::SpecFile for ModularSpec {
    const ENGINE: &'static str = "modular";
    type Error = VisionError;

    fn is_mine(engine: &ecnp_core::registry::Engine) -> bool {
        matches!(engine, ecnp_core::registry::Engine::Modular)
    }

    fn from_toml(text: &str, origin: &str) -> Result<ModularSpec, VisionError> {
        ModularSpec::from_toml(text, origin)
    }

    fn name(&self) -> &str {
        &self.name
    }
}

/// A stable hash of a modular spec.
pub fn spec_key(spec: &ModularSpec) -> String {
    ecnp_core::rng::json_key(spec)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_shipped_grid_and_its_presets() {
        let spec = load("exp6", None).unwrap();
        let paper = spec.resolve(Preset::Paper, "fp").unwrap();
        assert!(paper.head.changes.is_empty());
        assert_eq!(paper.seeds.len(), 5);
        let quick = spec.resolve(Preset::Quick, "fp").unwrap();
        assert_eq!(quick.cells.len(), paper.cells.len());
        assert!(
            quick
                .head
                .changes
                .iter()
                .any(|c| c.starts_with("epochs of U 30 → 3")),
            "{:?}",
            quick.head.changes
        );
        for s in &quick.seeds {
            let u = &s.upstream.config;
            assert_eq!(u.arch, Arch::Pipeline(PipelineConfig::plain(1, 64)));
            assert_eq!(
                s.finetuned.config.start_from.as_deref(),
                Some(u.key().as_str())
            );
            assert!(s.finetuned.config.augment && !u.augment);
            // Every D's key carries its U's (its training data is U's outputs), and the
            // training-free seam reuses the `none` D.
            for (_, d) in &s.downstream {
                assert!(d.config.data_fingerprint.ends_with(&u.key()));
            }
            let key = |c: SeamCondition| {
                s.downstream
                    .iter()
                    .find(|(x, _)| *x == c)
                    .unwrap()
                    .1
                    .config
                    .key()
            };
            assert_eq!(
                key(SeamCondition::None),
                key(SeamCondition::ConservationInference)
            );
            assert_ne!(key(SeamCondition::None), key(SeamCondition::Batchnorm));
        }
        // Another seed, another U, other D.
        assert_ne!(
            quick.seeds[0].upstream.config.key(),
            quick.seeds[1].upstream.config.key()
        );
    }

    #[test]
    fn bad_files_are_named() {
        let text = ecnp_core::registry::find("exp6").unwrap().builtin.unwrap();
        for (from, to, want) in [
            (
                "severities = [1, 2, 3, 4, 5]",
                "severities = [0, 2]",
                "changes.severities must be 1 to 5, got 0",
            ),
            (
                "gains = [0.25, 0.5, 2.0, 4.0]",
                "gains = [0.0]",
                "changes.gains must be finite and > 0",
            ),
            (
                "\"none\", \"conservation\",",
                "\"none\", \"none\",",
                "lists a condition twice",
            ),
            (
                "table = \"seam\"",
                "table = \"seeds\"",
                "table must be \"seam\"",
            ),
        ] {
            assert!(text.contains(from), "{from}");
            let err = ModularSpec::from_toml(&text.replace(from, to), "x.toml")
                .unwrap_err()
                .to_string();
            assert!(err.starts_with("x.toml: ") && err.contains(want), "{err}");
        }
        assert!(
            load("exp1", None)
                .unwrap_err()
                .to_string()
                .contains("not a modular experiment")
        );
    }

    /// The transformer's modular file: U a whole transformer of the first three blocks, U′ from
    /// its weights, every D the next three behind the seam with the same norm and optimiser; the
    /// smoke preset narrows both halves and says so; Experiment 6's key stays the one measured/
    /// keeps (the new settings are left out of a CNN spec's key).
    #[test]
    fn the_transformer_split_and_exp6_key() {
        let spec = load("exp8_modular", None).unwrap();
        let quick = spec.resolve(Preset::Quick, "fp").unwrap();
        assert_eq!(quick.cells.len(), 30);
        let s = &quick.seeds[0];
        let Arch::Vit(u) = s.upstream.config.arch else {
            panic!("{:?}", s.upstream.config.arch)
        };
        assert_eq!((u.depth, u.width, u.norm), (3, 128, Norm::PreLn));
        assert_eq!(u.front, crate::model::vit::VitFront::Images);
        assert_eq!(
            (
                s.upstream.config.weight_decay,
                s.upstream.config.warmup_epochs
            ),
            (0.05, 5)
        );
        // U′: a fresh optimiser at a lower rate, no second warm-up, five epochs at both presets.
        assert_eq!(
            (s.finetuned.config.epochs, s.finetuned.config.warmup_epochs),
            (5, 0)
        );
        assert_eq!(s.downstream.len(), 5);
        for (_, d) in &s.downstream {
            assert_eq!(
                d.config.arch,
                Arch::Vit(VitConfig { depth: 3, ..u }.behind_seam())
            );
            assert_eq!(
                d.config.arch.kind(),
                ecnp_core::arch::ArchKind::VitDownstream
            );
            assert!(!d.config.augment && d.depth == Some(3));
        }
        let smoke = spec.resolve(Preset::Smoke, "fp").unwrap();
        assert!(
            smoke
                .head
                .changes
                .contains(&"transformer width 128 → 32, depth 3 → 2, heads 4 → 2".to_string()),
            "{:?}",
            smoke.head.changes
        );
        let Arch::Vit(d) = smoke.seeds[0].downstream[0].1.config.arch else {
            panic!()
        };
        assert_eq!((d.width, d.depth, d.heads), (32, 3, 2));
        assert_eq!(spec_key(&load("exp6", None).unwrap()), "a6182cbb830459d2");
    }

    #[test]
    fn a_transformer_spec_refuses_what_its_seam_cannot_hold() {
        let vit = ecnp_core::registry::find("exp8_modular")
            .unwrap()
            .builtin
            .unwrap();
        let cnn = ecnp_core::registry::find("exp6").unwrap().builtin.unwrap();
        for (text, from, to, want) in [
            (
                vit,
                "\"layernorm\"]",
                "\"layernorm\", \"seam_batchnorm\"]",
                "seam_batchnorm is the CNN's seam",
            ),
            (
                vit,
                "norm = \"pre_ln\"\n",
                "",
                "upstream.vit needs upstream.norm",
            ),
            (
                vit,
                "norm = \"pre_ln\"\n",
                "norm = \"bn\"\n",
                "pre_ln or none",
            ),
            (
                vit,
                "augment = true\nnorm",
                "d = 64\nnorm",
                "exactly one of d",
            ),
            (
                vit,
                "heads = 4",
                "heads = 3",
                "upstream.vit: vit: width 128 must divide into 3 heads",
            ),
            (
                cnn,
                "\"none\", \"conservation\",",
                "\"none\", \"conservation_token\",",
                "conservation_token is a transformer's seam",
            ),
            (
                cnn,
                "[presets.smoke]\n",
                "[presets.smoke]\nvit = { patch = 4, width = 32, depth = 2, heads = 2, mlp_ratio = 2 }\n",
                "presets.smoke.vit narrows a transformer's U",
            ),
        ] {
            assert!(text.contains(from), "{from}");
            let err = ModularSpec::from_toml(&text.replacen(from, to, 1), "x.toml")
                .unwrap_err()
                .to_string();
            assert!(
                err.starts_with("x.toml: ") && err.contains(want),
                "{want}: {err}"
            );
        }
    }

    #[test]
    fn noise_cells_are_seeded_by_upstream_and_level_alone() {
        let a = SeamCell {
            change: SeamChange::Gaussian,
            level: 0.2,
            snr_matched: false,
        };
        let b = SeamCell {
            snr_matched: true,
            ..a
        };
        assert_eq!(a.label(), "gaussian/0.2");
        assert_eq!(b.label(), "gaussian/0.2/snr");
        assert_eq!(
            SeamCell {
                change: SeamChange::Gain,
                level: 4.0,
                snr_matched: false
            }
            .label(),
            "gain/4"
        );
    }
}
