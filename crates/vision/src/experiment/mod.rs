//! Experiments as data: a TOML file names the model grid, the training protocol, the evaluation grid,
//! the presets and the paper's reported values. [`ExperimentSpec::resolve`] turns it, under a preset,
//! into the exact list of models to train and cells to evaluate.
//!
//! A preset scales a grid without changing its shape: it may shorten training, train on a per-class
//! subset, evaluate on a test subset or narrow a ResNet, never drop a condition, seed, depth or σ.
//! What it changed is spelled out in every result ([`Resolved::changes`]).

mod grid;

pub use grid::{EvalGrid, ModelGrid, PresetSpec, TrainGrid, TrainOverride, WidthOverride};

use crate::error::VisionError;
use crate::eval::{Boundaries, Cell};
use crate::model::{
    Arch, ArchKind, Condition, Norm, PenaltyReduction, PipelineConfig, ResnetConfig,
};
use crate::train::TrainConfig;
use ecnp_core::results::{PaperPoint, TableKind};
use ecnp_core::{NoiseKind, Preset};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

/// One experiment file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExperimentSpec {
    /// Id (`exp1`, …).
    pub name: String,
    /// Human title.
    pub title: String,
    /// Table layout: `seeds` (Table 2), `depth` (Table 3), `noise` (Table 4), `resnet` (Tables 5–6),
    /// `e0` (the budget sweep).
    pub table: TableKind,
    /// Models.
    pub model: ModelGrid,
    /// Training.
    pub train: TrainGrid,
    /// Evaluation.
    pub eval: EvalGrid,
    /// Presets (`quick`, `smoke`); `paper` is always the protocol unchanged.
    #[serde(default)]
    pub presets: BTreeMap<Preset, PresetSpec>,
    /// The paper's reported values.
    #[serde(default)]
    pub paper: Vec<PaperPoint>,
    /// Also the paper's values of this registry experiment's file, for the conditions this grid
    /// trains: a study that re-runs another experiment's grid cites its numbers instead of
    /// copying them.
    #[serde(default)]
    pub paper_from: Option<String>,
}

/// One model to train, with the grid coordinates it came from.
#[derive(Clone, Debug, PartialEq)]
pub struct ModelJob {
    /// Its resolved training config.
    pub config: TrainConfig,
    /// Depth (pipelines).
    pub depth: Option<usize>,
}

/// The training epochs of each ResNet normalisation among `models`, where they differ (Exp 4 trains
/// 30 epochs with BatchNorm and 40 without); empty when every model trains as long.
pub fn epochs_by_norm(models: &[ModelJob]) -> std::collections::BTreeMap<String, usize> {
    let mut by_norm = std::collections::BTreeMap::new();
    for m in models {
        if let Arch::Resnet18(resnet) = m.config.arch {
            by_norm.insert(resnet.norm.name().to_string(), m.config.epochs);
        }
    }
    let distinct: std::collections::BTreeSet<usize> = by_norm.values().copied().collect();
    if distinct.len() < 2 {
        by_norm.clear();
    }
    by_norm
}

/// One point of the model grid: a pipeline depth or a ResNet normalisation.
#[derive(Clone, Copy, Debug, PartialEq)]
enum GridPoint {
    Depth(usize),
    /// A ResNet normalisation at a width.
    Norm(Norm, f64),
    /// A transformer's normalisation.
    Vit(Norm),
}

/// What every resolved vision experiment says of itself, whichever engine runs it (the grid's
/// [`Resolved`], Exp 6's `modular::ModularResolved`): its id, title and table layout, the
/// initialisation and seeds of its models, its preset and what that changed, the test images it
/// scores on, and the key its result slot is held under. Its result's header is made from it.
#[derive(Clone, Debug, PartialEq)]
pub struct ResolvedHead {
    /// The experiment's id.
    pub experiment: String,
    /// Its title.
    pub title: String,
    /// Its table layout.
    pub table: TableKind,
    /// The initialisation its models are built with.
    pub init: crate::model::InitScheme,
    /// Its seeds (the request's, where it set them).
    pub seeds: Vec<u64>,
    /// The preset.
    pub preset: Preset,
    /// What the preset and the request changed, one human line each.
    pub changes: Vec<String>,
    /// Test images per class (None = all 1,000).
    pub test_per_class: Option<usize>,
    /// What its result file is keyed by (the spec's key, with the request's overrides where they
    /// changed anything): a result slot never takes the result of another spec, nor of the same
    /// spec run at another width.
    pub result_key: String,
}

/// An experiment under a preset: exactly what will run.
#[derive(Clone, Debug, PartialEq)]
pub struct Resolved {
    /// The spec.
    pub spec: ExperimentSpec,
    /// Its preset, changes, test images and result key.
    pub head: ResolvedHead,
    /// Models to train (or reuse).
    pub models: Vec<ModelJob>,
    /// Cells to evaluate on every model.
    pub cells: Vec<Cell>,
}

/// Settings a request changes on top of its preset (`ecnp reproduce --width`), each recorded
/// among the preset's changes.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Overrides {
    /// The ResNet-18 channel multiplier instead of the preset's (experiments without a ResNet
    /// ignore it).
    pub width: Option<f64>,
}

impl ExperimentSpec {
    /// Parse a spec from TOML text; `origin` names it in errors.
    pub fn from_toml(text: &str, origin: &str) -> Result<ExperimentSpec, VisionError> {
        let mut spec: ExperimentSpec = parse_toml(text, origin)?;
        clean_zeros(&mut spec.eval.sigmas);
        spec.check(origin)?;
        Ok(spec)
    }

    fn check(&self, origin: &str) -> Result<(), VisionError> {
        ecnp_core::io::check_name("name", &self.name).map_err(|e| VisionError::ExperimentFile {
            origin: origin.to_string(),
            why: e.to_string(),
        })?;
        if let Some((path, v)) = ecnp_core::io::first_non_finite(self) {
            return Err(VisionError::ExperimentFile {
                origin: origin.to_string(),
                why: format!("{path} = {v}: every number of an experiment file must be finite"),
            });
        }
        self.check_model(origin)?;
        self.check_eval(origin)?;
        self.check_train(origin)?;
        self.check_presets(origin)
    }

    /// The model grid: its widths and its architecture's own list.
    fn check_model(&self, origin: &str) -> Result<(), VisionError> {
        let bad = |why: String| {
            Err(VisionError::ExperimentFile {
                origin: origin.to_string(),
                why,
            })
        };
        if !self.model.widths.is_empty() {
            if self.model.arch != ArchKind::Resnet18
                || self
                    .model
                    .widths
                    .iter()
                    .any(|w| !(w.is_finite() && *w > 0.0))
            {
                return bad(
                    "model.widths: a ResNet-18 grid's channel multipliers, each finite and > 0"
                        .into(),
                );
            }
            if self.presets.values().any(|p| p.width.is_some()) {
                return bad("model.widths sets the widths: a preset may not set width too".into());
            }
        }
        if let Some(key) = self.model.by_width.keys().find(|k| {
            !k.parse::<f64>()
                .is_ok_and(|w| self.model.widths.contains(&w))
        }) {
            return bad(format!(
                "model.by_width.\"{key}\": a width of model.widths as written there (widths: {:?})",
                self.model.widths
            ));
        }
        match self.model.arch {
            ArchKind::Pipeline => {
                if self.model.depths.is_empty() || self.model.depths.iter().any(|d| *d < 1) {
                    return bad("model.depths must list depths ≥ 1".into());
                }
            }
            ArchKind::Resnet18 => {
                if self.model.norms.is_empty() || self.model.norms.contains(&Norm::PreLn) {
                    return bad("model.norms must list bn and/or none".into());
                }
            }
            ArchKind::Vit => {
                let Some(shape) = self.model.vit else {
                    return bad("model.arch = \"vit\" needs its shape in [model.vit] (patch, width, depth, heads, mlp_ratio)".into());
                };
                if self.model.norms.is_empty() {
                    return bad("model.norms must list pre_ln and/or none".into());
                }
                let smaller = self
                    .presets
                    .iter()
                    .filter_map(|(k, p)| Some((k.name(), p.vit?)));
                for (whose, shape) in std::iter::once(("model", shape)).chain(smaller) {
                    for &n in &self.model.norms {
                        shape
                            .with_norm(n)
                            .check()
                            .map_err(|e| VisionError::ExperimentFile {
                                origin: origin.to_string(),
                                why: format!("{whose}: {e}"),
                            })?;
                    }
                }
            }
            ArchKind::Downstream | ArchKind::VitDownstream => {
                return bad(format!(
                    "model.arch = \"{}\" is a modular experiment's downstream module, trained behind an upstream module by a modular experiment file (see exp6.toml and exp8_modular.toml), not in a grid",
                    self.model.arch.name()
                ));
            }
        }
        Ok(())
    }

    /// The evaluation grid: attacks at boundary 0, the bias draws, the batch, the σ and the noise
    /// kinds at each σ.
    fn check_eval(&self, origin: &str) -> Result<(), VisionError> {
        let bad = |why: String| {
            Err(VisionError::ExperimentFile {
                origin: origin.to_string(),
                why,
            })
        };
        if let Some(k) = self.eval.noise.iter().find(|k| k.is_attack())
            && (self.eval.boundaries != Boundaries::First || self.eval.snr_matched.contains(&true))
        {
            return bad(format!(
                "eval.noise {k} is an attack at boundary 0 at raw σ: set eval.boundaries = \"first\" and leave eval.snr_matched out"
            ));
        }
        if let Some(k) = self.eval.bias_draws {
            if k < 2 {
                return bad(format!(
                    "eval.bias_draws must be at least 2 (draw 0 is the cell's own), got {k}"
                ));
            }
            if !self.eval.noise.contains(&NoiseKind::SystematicBias) {
                return bad("eval.bias_draws is set, but eval.noise has no systematic_bias cell to draw again".into());
            }
        }
        if self.eval.budgets.is_empty()
            || !self.eval.budgets.contains(&crate::eval::BudgetRef::Signal)
        {
            return bad(
                "eval.budgets must include signal (the paper's reference, and the clean cells')"
                    .into(),
            );
        }
        if self.eval.budgets.iter().any(|b| !b.is_signal())
            && self.eval.boundaries != Boundaries::First
        {
            return bad("eval.budgets beyond signal are measured at boundary 0: set eval.boundaries = \"first\"".into());
        }
        if self.eval.batch < 1 {
            return bad(format!(
                "eval.batch must be at least 1, got {}",
                self.eval.batch
            ));
        }
        if self
            .eval
            .sigmas
            .iter()
            .any(|s| !(s.is_finite() && *s >= 0.0))
        {
            return bad(format!(
                "eval.sigmas must be finite and ≥ 0, got {:?}",
                self.eval.sigmas
            ));
        }
        if self.eval.sigmas.first() != Some(&0.0) {
            return bad("eval.sigmas must start with 0 (the clean reference of R(σ))".into());
        }
        for k in &self.eval.noise {
            for s in &self.eval.sigmas {
                ecnp_core::Noise::new(*k, *s).map_err(|e| VisionError::ExperimentFile {
                    origin: origin.to_string(),
                    why: format!("eval: {e}"),
                })?;
            }
        }
        Ok(())
    }

    /// The training protocol: λ, the gradient clips, the lists, the E0s.
    fn check_train(&self, origin: &str) -> Result<(), VisionError> {
        let bad = |why: String| {
            Err(VisionError::ExperimentFile {
                origin: origin.to_string(),
                why,
            })
        };
        if !(self.train.lambda.is_finite() && self.train.lambda >= 0.0) {
            return bad(format!(
                "train.lambda must be finite and ≥ 0, got {}",
                self.train.lambda
            ));
        }
        for (key, clip) in std::iter::once(("train.grad_clip".to_string(), self.train.grad_clip))
            .chain(
                self.train
                    .by_norm
                    .iter()
                    .map(|(n, o)| (format!("train.by_norm.{}.grad_clip", n.name()), o.grad_clip)),
            )
        {
            if clip.is_some_and(|c| !(c.is_finite() && c > 0.0)) {
                return bad(format!("{key} must be finite and > 0, got {clip:?}"));
            }
        }
        if self.train.seeds.is_empty()
            || self.train.conditions.is_empty()
            || self.train.e0.is_empty()
            || self.train.penalty_reduction.is_empty()
        {
            return bad("train.seeds, train.conditions, train.e0 and train.penalty_reduction must not be empty".into());
        }
        if self.train.e0.iter().any(|e| !(e.is_finite() && *e > 0.0)) {
            return bad(format!(
                "train.e0 values must be finite and > 0, got {:?}",
                self.train.e0
            ));
        }
        Ok(())
    }

    /// The presets: every count at least 1, widths finite and positive, no `paper` section.
    fn check_presets(&self, origin: &str) -> Result<(), VisionError> {
        let bad = |why: String| {
            Err(VisionError::ExperimentFile {
                origin: origin.to_string(),
                why,
            })
        };
        let count = |key: &str, v: Option<usize>| match v {
            Some(0) => bad(format!("{key} must be at least 1, got 0")),
            _ => Ok(()),
        };
        for (name, p) in &self.presets {
            count(&format!("presets.{name}.epochs"), p.epochs)?;
            count(
                &format!("presets.{name}.train_per_class"),
                p.train_per_class,
            )?;
            count(&format!("presets.{name}.test_per_class"), p.test_per_class)?;
            for (norm, e) in &p.epochs_by_norm {
                count(
                    &format!("presets.{name}.epochs_by_norm.{}", norm.name()),
                    Some(*e),
                )?;
            }
            if p.width.is_some_and(|w| !(w.is_finite() && w > 0.0)) {
                return bad(format!(
                    "presets.{name}.width must be finite and > 0, got {:?}",
                    p.width
                ));
            }
        }
        Preset::check_defined(&self.presets).or_else(|e| bad(e.to_string()))
    }

    /// Check a request against the file without resolving it (no data needed): `preset` is
    /// defined and `overrides` fit the spec. Returns the preset's settings with the overrides on
    /// top.
    pub fn check_request(
        &self,
        preset: Preset,
        overrides: Overrides,
    ) -> Result<PresetSpec, VisionError> {
        if overrides.width.is_some_and(|w| !(w.is_finite() && w > 0.0)) {
            return Err(VisionError::Flag {
                flag: "--width",
                why: format!("must be finite and > 0, got {:?}", overrides.width),
            });
        }
        let picked = preset.pick(&self.presets, &self.name)?;
        if overrides.width.is_some() && !self.model.widths.is_empty() {
            return Err(VisionError::Flag {
                flag: "--width",
                why: format!(
                    "experiment {} is a width study (model.widths sets its widths)",
                    self.name
                ),
            });
        }
        Ok(PresetSpec {
            width: overrides.width.or(picked.width),
            ..picked
        })
    }

    /// The spec under `preset`, for data with `data_fingerprint`.
    pub fn resolve(&self, preset: Preset, data_fingerprint: &str) -> Result<Resolved, VisionError> {
        self.resolve_with(preset, data_fingerprint, Overrides::default())
    }

    /// The spec under `preset` with a request's `overrides` on top, for data with
    /// `data_fingerprint`.
    pub fn resolve_with(
        &self,
        preset: Preset,
        data_fingerprint: &str,
        overrides: Overrides,
    ) -> Result<Resolved, VisionError> {
        let p = &self.check_request(preset, overrides)?;
        let width_overridden = overrides.width.is_some() && self.model.arch == ArchKind::Resnet18;
        let mut changes = vec![];
        if let (Some(small), Some(shape)) = (p.vit, self.model.vit) {
            changes.extend(shape.change_to(&small));
        }
        let width = p.width.unwrap_or(self.model.width);
        if width != self.model.width {
            changes.push(format!(
                "ResNet width ×{} → ×{width} (channels {:?})",
                self.model.width,
                ResnetConfig::new(Norm::Bn, width).widths()
            ));
        }
        let widths = if self.model.widths.is_empty() {
            vec![width]
        } else {
            self.model.widths.clone()
        };
        let points: Vec<GridPoint> = match self.model.arch {
            ArchKind::Resnet18 => self
                .model
                .norms
                .iter()
                .flat_map(|n| widths.iter().map(move |w| GridPoint::Norm(*n, *w)))
                .collect(),
            ArchKind::Vit => self
                .model
                .norms
                .iter()
                .map(|n| GridPoint::Vit(*n))
                .collect(),
            // Refused by `check`: no spec of this kind exists.
            ArchKind::Downstream | ArchKind::VitDownstream => vec![],
            ArchKind::Pipeline => self
                .model
                .depths
                .iter()
                .map(|d| GridPoint::Depth(*d))
                .collect(),
        };
        let mut models = vec![];
        for &point in &points {
            models.extend(self.point_models(point, p, data_fingerprint, &mut changes)?);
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
        let cells = self.cells();
        let key = spec_key(self);
        let result_key = match overrides.width {
            // The same spec at another width is another result: its key says so.
            Some(w) if width_overridden => {
                ecnp_core::rng::key_of(format!("{key}/width={w}").as_bytes())
            }
            _ => key,
        };
        Ok(Resolved {
            spec: self.clone(),
            head: ResolvedHead {
                experiment: self.name.clone(),
                title: self.title.clone(),
                table: self.table,
                init: self.train.init,
                seeds: self.train.seeds.clone(),
                preset,
                changes,
                test_per_class: p.test_per_class,
                result_key,
            },
            models,
            cells,
        })
    }

    /// The models of one grid point under preset settings `p`: every condition (once per swept E0
    /// where it has one, once per batch reduction where it is the penalty) × every seed. A changed
    /// epoch count joins `changes`.
    fn point_models(
        &self,
        point: GridPoint,
        p: &PresetSpec,
        data_fingerprint: &str,
        changes: &mut Vec<String>,
    ) -> Result<Vec<ModelJob>, VisionError> {
        let t = &self.train;
        let mut models = vec![];
        let norm = match point {
            GridPoint::Norm(n, _) | GridPoint::Vit(n) => Some(n),
            GridPoint::Depth(_) => None,
        };
        let over = norm
            .and_then(|k| t.by_norm.get(&k))
            .cloned()
            .unwrap_or_default();
        let proto_epochs = over.epochs.unwrap_or(t.epochs);
        let epochs = norm
            .and_then(|k| p.epochs_by_norm.get(&k).copied())
            .or(p.epochs)
            .unwrap_or(proto_epochs);
        if epochs != proto_epochs {
            let what = norm.map(|k| format!(" ({})", k.name())).unwrap_or_default();
            let line = format!("epochs{what} {proto_epochs} → {epochs}");
            if !changes.contains(&line) {
                changes.push(line);
            }
        }
        let (arch, depth) = match point {
            GridPoint::Depth(depth) => (
                Arch::Pipeline(PipelineConfig {
                    memory_format: self.model.memory_format,
                    ..PipelineConfig::plain(depth, self.model.d)
                }),
                Some(depth),
            ),
            GridPoint::Norm(norm, width) => (
                Arch::Resnet18(ResnetConfig {
                    memory_format: self.model.memory_format_at(width),
                    ..ResnetConfig::new(norm, width)
                }),
                None,
            ),
            GridPoint::Vit(norm) => (
                Arch::Vit(
                    p.vit
                        .or(self.model.vit)
                        .expect("checked: a vit grid has its shape")
                        .with_norm(norm),
                ),
                None,
            ),
        };
        for &kind in &t.conditions {
            // Conditions without E0 are trained once, not once per swept E0; likewise only the
            // penalty is trained once per batch reduction.
            // The condition itself says which settings it has (no list of names to keep in step).
            let example = Condition::new(kind, t.e0[0], t.lambda);
            let e0s: Vec<f64> = if example.e0().is_some() {
                t.e0.clone()
            } else {
                vec![t.e0[0]]
            };
            let reductions = if example.penalty().is_some() {
                t.penalty_reduction.clone()
            } else {
                vec![PenaltyReduction::default()]
            };
            for e0 in e0s {
                for &reduction in &reductions {
                    for &seed in &t.seeds {
                        let condition =
                            Condition::new(kind, e0, t.lambda).with_penalty_reduction(reduction);
                        let arch = match arch {
                            Arch::Pipeline(p) => {
                                Arch::Pipeline(p.under(&condition, self.model.gate_hidden))
                            }
                            other => other,
                        };
                        let config = TrainConfig {
                            arch,
                            init: t.init,
                            condition,
                            seed,
                            epochs,
                            batch_size: t.batch_size,
                            lr: over.lr.unwrap_or(t.lr),
                            schedule: t.schedule,
                            grad_clip: over.grad_clip.or(t.grad_clip),
                            weight_decay: t.weight_decay,
                            warmup_epochs: t.warmup_epochs,
                            augment: t.augment,
                            train_per_class: p.train_per_class,
                            data_fingerprint: data_fingerprint.to_string(),
                            start_from: None,
                        };
                        config.validate().map_err(|e| VisionError::ExperimentFile {
                            origin: format!("experiment {}", self.name),
                            why: e.to_string(),
                        })?;
                        models.push(ModelJob { config, depth });
                    }
                }
            }
        }
        Ok(models)
    }

    /// The cells evaluated on every model: each budget × scale × noise kind × σ, a budget beyond
    /// the signal's own only where it applies ([`Cell::budget_applies`]; its clean cell is the
    /// signal's, the same model on the same images).
    fn cells(&self) -> Vec<Cell> {
        let mut cells = vec![];
        for &budget in &self.eval.budgets {
            for &snr in &self.eval.snr_matched {
                for &noise in &self.eval.noise {
                    for &sigma in &self.eval.sigmas {
                        // The scale itself is per model, measured before the model's cells are run.
                        let cell = Cell {
                            noise,
                            sigma,
                            boundaries: self.eval.boundaries,
                            snr_matched: snr,
                            budget,
                        };
                        if cell.budget_applies() && (budget.is_signal() || sigma > 0.0) {
                            cells.push(cell);
                        }
                    }
                }
            }
        }
        cells
    }
}

/// A stable hash of an experiment spec (everything its file says): what its result slot is keyed
/// by.
pub fn spec_key(spec: &ExperimentSpec) -> String {
    ecnp_core::rng::json_key(spec)
}

/// Load the registry's vision experiment `id`: its file under `dir` (default `./experiments`) if
/// present there, else the built-in copy.
///
/// A file whose `models_from` names another vision experiment takes that experiment's `[model]`
/// and `[train]` sections and its presets, each overlaid key by key by what this file writes
/// there (`[train] seeds = [42]`): a grid that evaluates another's models has their keys by
/// construction instead of by a copy kept in step by hand.
pub fn load(id: &str, dir: Option<&Path>) -> Result<ExperimentSpec, VisionError> {
    let file = spec_file(id, dir)?;
    let origin = file.origin.clone();
    let table = toml_table(&file)?;
    let mut spec = if table.contains_key(MODELS_FROM) {
        let merged = with_borrowed(id, table, &origin, dir, &mut vec![])?;
        ExperimentSpec::from_toml(
            &toml::to_string(&merged).expect("a TOML table serialises"),
            &origin,
        )?
    } else {
        // Parsed from its text, so that an error points at the file's own line and column.
        ExperimentSpec::from_toml(&file.text, &origin)?
    };
    ecnp_core::registry::check_spec_name(id, &spec.name, &origin)?;
    if let Some(from) = spec.paper_from.clone() {
        if from == id {
            return Err(VisionError::ExperimentFile {
                origin,
                why: "paper_from names the experiment itself".into(),
            });
        }
        let cited = load(&from, dir)?;
        let names: Vec<&str> = spec.train.conditions.iter().map(|c| c.name()).collect();
        spec.paper.extend(
            cited
                .paper
                .into_iter()
                .filter(|p| names.contains(&p.condition.as_str())),
        );
    }
    Ok(spec)
}

/// A vision experiment file's `text` parsed (of either engine); errors name `origin`.
pub(crate) fn parse_toml<T: serde::de::DeserializeOwned>(
    text: &str,
    origin: &str,
) -> Result<T, VisionError> {
    toml::from_str(text).map_err(|e| VisionError::ExperimentFile {
        origin: origin.to_string(),
        why: e.to_string(),
    })
}

/// Every −0.0 among noise levels made 0: it is the clean level too, and must key, label and seed
/// exactly as 0.
pub(crate) fn clean_zeros(levels: &mut [f64]) {
    for s in levels {
        *s += 0.0;
    }
}

/// The key of a file that borrows another experiment's models ([`load`]).
const MODELS_FROM: &str = "models_from";

/// The sections a file borrows with [`MODELS_FROM`].
const BORROWED: [&str; 3] = ["model", "train", "presets"];

fn spec_file(id: &str, dir: Option<&Path>) -> Result<ecnp_core::registry::SpecText, VisionError> {
    use ecnp_core::registry::SpecFile;
    Ok(ecnp_core::registry::spec_text(
        id,
        dir,
        ExperimentSpec::is_mine,
        ExperimentSpec::ENGINE,
        ExperimentSpec::HINT,
    )?)
}

fn toml_table(file: &ecnp_core::registry::SpecText) -> Result<toml::Table, VisionError> {
    parse_toml(&file.text, &file.origin)
}

/// Experiment `id`'s file, read as `table` from `origin`, with what it borrows in place and
/// `models_from` gone; `chain` is the experiments that borrow from it, so that a cycle is refused.
/// Each file of the chain is read once.
fn with_borrowed(
    id: &str,
    mut table: toml::Table,
    origin: &str,
    dir: Option<&Path>,
    chain: &mut Vec<String>,
) -> Result<toml::Table, VisionError> {
    let Some(from) = table.remove(MODELS_FROM) else {
        return Ok(table);
    };
    let refuse = |why: String| VisionError::ExperimentFile {
        origin: origin.to_string(),
        why,
    };
    let from = from
        .as_str()
        .ok_or_else(|| {
            refuse(format!(
                "{MODELS_FROM} must be an experiment's id (a string)"
            ))
        })?
        .to_string();
    chain.push(id.to_string());
    if chain.contains(&from) {
        return Err(refuse(format!(
            "{MODELS_FROM} borrows in a circle: {} → {from}",
            chain.join(" → ")
        )));
    }
    let cited_file = spec_file(&from, dir)?;
    let mut cited = with_borrowed(
        &from,
        toml_table(&cited_file)?,
        &cited_file.origin,
        dir,
        chain,
    )?;
    for section in BORROWED {
        let Some(toml::Value::Table(theirs)) = cited.remove(section) else {
            continue;
        };
        let mine = match table.remove(section) {
            None => toml::Table::new(),
            Some(toml::Value::Table(t)) => t,
            Some(_) => return Err(refuse(format!("[{section}] must be a table"))),
        };
        // Presets are overlaid one preset at a time, so a file can change one setting of one.
        let merged = if section == "presets" {
            overlay(theirs, mine, |theirs, mine| match (theirs, mine) {
                (toml::Value::Table(t), toml::Value::Table(m)) => {
                    toml::Value::Table(overlay(t, m, |_, m| m))
                }
                (_, m) => m,
            })
        } else {
            overlay(theirs, mine, |_, m| m)
        };
        table.insert(section.into(), toml::Value::Table(merged));
    }
    Ok(table)
}

/// `theirs` with each key of `mine` put over it (`both` decides a key the two share).
fn overlay(
    mut theirs: toml::Table,
    mine: toml::Table,
    both: impl Fn(toml::Value, toml::Value) -> toml::Value,
) -> toml::Table {
    for (k, m) in mine {
        let v = match theirs.remove(&k) {
            Some(t) => both(t, m),
            None => m,
        };
        theirs.insert(k, v);
    }
    theirs
}

impl ecnp_core::registry::SpecFile for ExperimentSpec {
    const ENGINE: &'static str = "vision";
    type Error = VisionError;

    fn is_mine(engine: &ecnp_core::registry::Engine) -> bool {
        matches!(engine, ecnp_core::registry::Engine::Vision)
    }

    fn from_toml(text: &str, origin: &str) -> Result<ExperimentSpec, VisionError> {
        ExperimentSpec::from_toml(text, origin)
    }

    fn name(&self) -> &str {
        &self.name
    }
}

#[cfg(test)]
mod tests;
