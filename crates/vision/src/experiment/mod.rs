//! Experiments as data: a TOML file names the model grid, the training protocol, the evaluation grid,
//! the presets and the paper's reported values. [`ExperimentSpec::resolve`] turns it, under a preset,
//! into the exact list of models to train and cells to evaluate.
//!
//! A preset scales a grid without changing its shape: it may shorten training, train on a per-class
//! subset, evaluate on a test subset or narrow a ResNet, never drop a condition, seed, depth or σ.
//! What it changed is spelled out in every result ([`Resolved::changes`]).

mod grid;

pub use grid::{EvalGrid, ModelGrid, PresetSpec, TrainGrid, TrainOverride};

use crate::error::VisionError;
use crate::eval::{Boundaries, Cell};
use crate::model::{Arch, ArchKind, Condition, Norm, PenaltyReduction, PipelineConfig, ResnetConfig};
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

/// One point of the model grid: a pipeline depth or a ResNet normalisation.
#[derive(Clone, Copy, Debug, PartialEq)]
enum GridPoint {
    Depth(usize),
    /// A ResNet normalisation at a width.
    Norm(Norm, f64),
}

/// An experiment under a preset: exactly what will run.
#[derive(Clone, Debug, PartialEq)]
pub struct Resolved {
    /// The spec.
    pub spec: ExperimentSpec,
    /// The preset.
    pub preset: Preset,
    /// What the preset changed, one human line each.
    pub changes: Vec<String>,
    /// Models to train (or reuse).
    pub models: Vec<ModelJob>,
    /// Cells to evaluate on every model.
    pub cells: Vec<Cell>,
    /// Test images per class (None = all 1,000).
    pub test_per_class: Option<usize>,
    /// What its result file is keyed by ([`crate::reproduce::spec_key`], with the request's
    /// overrides where they changed anything): a result slot never takes the result of another
    /// spec, nor of the same spec run at another width.
    pub result_key: String,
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
        let mut spec: ExperimentSpec = toml::from_str(text).map_err(|e| VisionError::ExperimentFile { origin: origin.to_string(), why: e.to_string() })?;
        // −0.0 is the clean level too (and must key, label and seed exactly as 0).
        for s in &mut spec.eval.sigmas {
            *s += 0.0;
        }
        spec.check(origin)?;
        Ok(spec)
    }

    /// Read and parse a spec file.
    pub fn from_file(path: &Path) -> Result<ExperimentSpec, VisionError> {
        let text = std::fs::read_to_string(path).map_err(VisionError::io(path))?;
        ExperimentSpec::from_toml(&text, &path.display().to_string())
    }

    fn check(&self, origin: &str) -> Result<(), VisionError> {
        let bad = |why: String| Err(VisionError::ExperimentFile { origin: origin.to_string(), why });
        ecnp_core::io::check_name("name", &self.name).or_else(|e| bad(e.to_string()))?;
        let count = |key: &str, v: Option<usize>| match v {
            Some(0) => bad(format!("{key} must be at least 1, got 0")),
            _ => Ok(()),
        };
        if !self.model.widths.is_empty() {
            if self.model.arch != ArchKind::Resnet18 || self.model.widths.iter().any(|w| !(w.is_finite() && *w > 0.0)) {
                return bad("model.widths: a ResNet-18 grid's channel multipliers, each finite and > 0".into());
            }
            if self.presets.values().any(|p| p.width.is_some()) {
                return bad("model.widths sets the widths: a preset may not set width too".into());
            }
        }
        if let Some(k) = self.eval.noise.iter().find(|k| k.is_attack())
            && (self.eval.boundaries != Boundaries::First || self.eval.snr_matched.contains(&true))
        {
            return bad(format!("eval.noise {k} is an attack at boundary 0 at raw σ: set eval.boundaries = \"first\" and leave eval.snr_matched out"));
        }
        if let Some(k) = self.eval.bias_draws {
            if k < 2 {
                return bad(format!("eval.bias_draws must be at least 2 (draw 0 is the cell's own), got {k}"));
            }
            if !self.eval.noise.contains(&NoiseKind::SystematicBias) {
                return bad("eval.bias_draws is set, but eval.noise has no systematic_bias cell to draw again".into());
            }
        }
        for (name, p) in &self.presets {
            count(&format!("presets.{name}.epochs"), p.epochs)?;
            count(&format!("presets.{name}.train_per_class"), p.train_per_class)?;
            count(&format!("presets.{name}.test_per_class"), p.test_per_class)?;
            for (norm, e) in &p.epochs_by_norm {
                count(&format!("presets.{name}.epochs_by_norm.{}", norm.name()), Some(*e))?;
            }
            if p.width.is_some_and(|w| !(w.is_finite() && w > 0.0)) {
                return bad(format!("presets.{name}.width must be finite and > 0, got {:?}", p.width));
            }
        }
        if self.eval.batch < 1 {
            return bad(format!("eval.batch must be at least 1, got {}", self.eval.batch));
        }
        if self.eval.sigmas.iter().any(|s| !(s.is_finite() && *s >= 0.0)) {
            return bad(format!("eval.sigmas must be finite and ≥ 0, got {:?}", self.eval.sigmas));
        }
        if !(self.train.lambda.is_finite() && self.train.lambda >= 0.0) {
            return bad(format!("train.lambda must be finite and ≥ 0, got {}", self.train.lambda));
        }
        for (key, clip) in std::iter::once(("train.grad_clip".to_string(), self.train.grad_clip))
            .chain(self.train.by_norm.iter().map(|(n, o)| (format!("train.by_norm.{}.grad_clip", n.name()), o.grad_clip)))
        {
            if clip.is_some_and(|c| !(c.is_finite() && c > 0.0)) {
                return bad(format!("{key} must be finite and > 0, got {clip:?}"));
            }
        }
        match self.model.arch {
            ArchKind::Pipeline => {
                if self.model.depths.is_empty() || self.model.depths.iter().any(|d| *d < 1) {
                    return bad("model.depths must list depths ≥ 1".into());
                }
            }
            ArchKind::Resnet18 => {
                if self.model.norms.is_empty() {
                    return bad("model.norms must list bn and/or none".into());
                }
            }
            ArchKind::Downstream => {
                return bad("model.arch = \"downstream\" is Experiment 6's module, trained behind an upstream module by a modular experiment file (see exp6.toml), not in a grid".into());
            }
        }
        if self.train.seeds.is_empty() || self.train.conditions.is_empty() || self.train.e0.is_empty() || self.train.penalty_reduction.is_empty() {
            return bad("train.seeds, train.conditions, train.e0 and train.penalty_reduction must not be empty".into());
        }
        if self.train.e0.iter().any(|e| !(e.is_finite() && *e > 0.0)) {
            return bad(format!("train.e0 values must be finite and > 0, got {:?}", self.train.e0));
        }
        if self.eval.sigmas.first() != Some(&0.0) {
            return bad("eval.sigmas must start with 0 (the clean reference of R(σ))".into());
        }
        for k in &self.eval.noise {
            for s in &self.eval.sigmas {
                ecnp_core::Noise::new(*k, *s).map_err(|e| VisionError::ExperimentFile { origin: origin.to_string(), why: format!("eval: {e}") })?;
            }
        }
        Preset::check_defined(&self.presets).or_else(|e| bad(e.to_string()))
    }

    /// The spec under `preset`, for data with `data_fingerprint`.
    pub fn resolve(&self, preset: Preset, data_fingerprint: &str) -> Result<Resolved, VisionError> {
        self.resolve_with(preset, data_fingerprint, Overrides::default())
    }

    /// The spec under `preset` with a request's `overrides` on top, for data with
    /// `data_fingerprint`.
    pub fn resolve_with(&self, preset: Preset, data_fingerprint: &str, overrides: Overrides) -> Result<Resolved, VisionError> {
        if overrides.width.is_some_and(|w| !(w.is_finite() && w > 0.0)) {
            return Err(VisionError::Flag { flag: "--width", why: format!("must be finite and > 0, got {:?}", overrides.width) });
        }
        let picked = preset.pick(&self.presets, &self.name)?;
        let p = &PresetSpec { width: overrides.width.or(picked.width), ..picked.clone() };
        if overrides.width.is_some() && !self.model.widths.is_empty() {
            return Err(VisionError::Flag { flag: "--width", why: format!("experiment {} is a width study (model.widths sets its widths)", self.name) });
        }
        let width_overridden = overrides.width.is_some() && self.model.arch == ArchKind::Resnet18;
        let t = &self.train;
        let mut changes = vec![];
        let width = p.width.unwrap_or(self.model.width);
        if width != self.model.width {
            changes.push(format!("ResNet width ×{} → ×{width} (channels {:?})", self.model.width, ResnetConfig { norm: Norm::Bn, width }.widths()));
        }
        let widths = if self.model.widths.is_empty() { vec![width] } else { self.model.widths.clone() };
        let points: Vec<GridPoint> = match self.model.arch {
            ArchKind::Resnet18 => self.model.norms.iter().flat_map(|n| widths.iter().map(move |w| GridPoint::Norm(*n, *w))).collect(),
            // Refused by `check`: no spec of this kind exists.
            ArchKind::Downstream => vec![],
            ArchKind::Pipeline => self.model.depths.iter().map(|d| GridPoint::Depth(*d)).collect(),
        };
        let mut models = vec![];
        for &point in &points {
            let norm = match point {
                GridPoint::Norm(n, _) => Some(n),
                GridPoint::Depth(_) => None,
            };
            let over = norm.and_then(|k| t.by_norm.get(&k)).cloned().unwrap_or_default();
            let proto_epochs = over.epochs.unwrap_or(t.epochs);
            let epochs = norm.and_then(|k| p.epochs_by_norm.get(&k).copied()).or(p.epochs).unwrap_or(proto_epochs);
            if epochs != proto_epochs {
                let what = norm.map(|k| format!(" ({})", k.name())).unwrap_or_default();
                let line = format!("epochs{what} {proto_epochs} → {epochs}");
                if !changes.contains(&line) {
                    changes.push(line);
                }
            }
            let (arch, depth) = match point {
                GridPoint::Depth(depth) => (Arch::Pipeline(PipelineConfig { depth, d: self.model.d, gate_hidden: None }), Some(depth)),
                GridPoint::Norm(norm, width) => (Arch::Resnet18(ResnetConfig { norm, width }), None),
            };
            for &kind in &t.conditions {
                // Conditions without E0 are trained once, not once per swept E0; likewise only the
                // penalty is trained once per batch reduction.
                // The condition itself says which settings it has (no list of names to keep in step).
                let example = Condition::new(kind, t.e0[0], t.lambda);
                let e0s: Vec<f64> = if example.e0().is_some() { t.e0.clone() } else { vec![t.e0[0]] };
                let reductions = if example.penalty().is_some() { t.penalty_reduction.clone() } else { vec![PenaltyReduction::default()] };
                for e0 in e0s {
                    for &reduction in &reductions {
                        for &seed in &t.seeds {
                            let condition = Condition::new(kind, e0, t.lambda).with_penalty_reduction(reduction);
                            let arch = match arch {
                                Arch::Pipeline(p) if condition.gated() => Arch::Pipeline(PipelineConfig { gate_hidden: self.model.gate_hidden, ..p }),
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
                                augment: t.augment,
                                train_per_class: p.train_per_class,
                                data_fingerprint: data_fingerprint.to_string(),
                                start_from: None,
                            };
                            config.validate().map_err(|e| VisionError::ExperimentFile { origin: format!("experiment {}", self.name), why: e.to_string() })?;
                            models.push(ModelJob { config, depth });
                        }
                    }
                }
            }
        }
        if let Some(n) = p.train_per_class {
            changes.push(format!("training images 50,000 → {} (first {n} per class)", n * 10));
        }
        if let Some(n) = p.test_per_class {
            changes.push(format!("test images 10,000 → {} (first {n} per class)", n * 10));
        }
        let mut cells = vec![];
        for &snr in &self.eval.snr_matched {
            for &noise in &self.eval.noise {
                for &sigma in &self.eval.sigmas {
                    // The scale itself is per model, measured before the model's cells are run.
                    cells.push(Cell { noise, sigma, boundaries: self.eval.boundaries, snr_matched: snr });
                }
            }
        }
        let key = crate::reproduce::spec_key(self);
        let result_key = match overrides.width {
            // The same spec at another width is another result: its key says so.
            Some(w) if width_overridden => format!("{:016x}", ecnp_core::rng::stable_hash(format!("{key}/width={w}").as_bytes())),
            _ => key,
        };
        Ok(Resolved { spec: self.clone(), preset, changes, models, cells, test_per_class: p.test_per_class, result_key })
    }
}

/// Load the registry's vision experiment `id`: its file under `dir` (default `./experiments`) if
/// present there, else the built-in copy.
pub fn load(id: &str, dir: Option<&Path>) -> Result<ExperimentSpec, VisionError> {
    use ecnp_core::registry::{self, Engine};
    let file = registry::spec_text(id, dir, |e| matches!(e, Engine::Vision), "vision", "")?;
    let mut spec = ExperimentSpec::from_toml(&file.text, &file.origin)?;
    registry::check_spec_name(id, &spec.name, &file.origin)?;
    if let Some(from) = spec.paper_from.clone() {
        if from == id {
            return Err(VisionError::ExperimentFile { origin: file.origin, why: "paper_from names the experiment itself".into() });
        }
        let cited = load(&from, dir)?;
        let names: Vec<&str> = spec.train.conditions.iter().map(|c| c.name()).collect();
        spec.paper.extend(cited.paper.into_iter().filter(|p| names.contains(&p.condition.as_str())));
    }
    Ok(spec)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::InitScheme;

    #[test]
    fn shipped_grids_are_the_papers() {
        let e1 = load("exp1", None).unwrap().resolve(Preset::Paper, "fp").unwrap();
        assert_eq!(e1.models.len(), 15); // 3 conditions × 5 seeds at depth 2
        assert_eq!(e1.cells.len(), 6);
        assert!(e1.changes.is_empty());
        assert!(e1.models.iter().all(|m| m.config.epochs == 30 && m.config.train_per_class.is_none()));
        let e2 = load("exp2", None).unwrap().resolve(Preset::Paper, "fp").unwrap();
        assert_eq!(e2.models.len(), 8); // 2 conditions × depths 2–5
        assert!(e2.cells.iter().all(|c| c.boundaries == Boundaries::Every));
        let e3 = load("exp3", None).unwrap().resolve(Preset::Paper, "fp").unwrap();
        assert_eq!(e3.models.len(), 2);
        assert_eq!(e3.cells.len(), 20); // 4 noise types × 5 σ
        // Exp 3's models are Exp 2's depth-3 models: same keys, trained once.
        for m in &e3.models {
            assert!(e2.models.iter().any(|n| n.config.key() == m.config.key()));
        }
    }

    #[test]
    fn exp4_grid_and_per_norm_protocols() {
        let e4 = load("exp4", None).unwrap().resolve(Preset::Paper, "fp").unwrap();
        assert_eq!(e4.models.len(), 6); // 2 norms × 3 conditions
        assert_eq!(e4.cells.len(), 6);
        for m in &e4.models {
            let Arch::Resnet18(r) = m.config.arch else { panic!() };
            assert_eq!(r.width, 1.0);
            assert!(m.config.augment);
            match r.norm {
                Norm::Bn => assert!(m.config.epochs == 30 && m.config.lr == 1e-3 && m.config.grad_clip.is_none()),
                Norm::None => assert!(m.config.epochs == 40 && m.config.lr == 3e-4 && m.config.grad_clip == Some(1.0)),
            }
        }
        let q = load("exp4", None).unwrap().resolve(Preset::Quick, "fp").unwrap();
        assert_eq!(q.models.len(), 6);
        assert!(q.changes.iter().any(|c| c.starts_with("ResNet width ×1 → ×")), "{:?}", q.changes);
    }

    #[test]
    fn the_width_study_is_a_grid_of_widths_that_nothing_else_changes() {
        let spec = load("exp4_width", None).unwrap();
        let q = spec.resolve(Preset::Quick, "fp").unwrap();
        let widths: Vec<f64> = q
            .models
            .iter()
            .map(|m| match m.config.arch {
                Arch::Resnet18(r) => r.width,
                _ => unreachable!(),
            })
            .collect();
        assert_eq!(q.models.len(), 2 * 3 * 2, "two norms × three widths × baseline and conservation");
        assert_eq!(widths.iter().filter(|w| **w == 0.5).count(), 4);
        assert!(!q.changes.iter().any(|c| c.starts_with("ResNet width")), "its widths are its own, not a preset's change: {:?}", q.changes);
        let err = spec.resolve_with(Preset::Quick, "fp", Overrides { width: Some(0.25) }).unwrap_err().to_string();
        assert_eq!(err, "--width: experiment exp4_width is a width study (model.widths sets its widths)");
        let text = ecnp_core::registry::find("exp4_width").unwrap().builtin.unwrap().replace("[presets.quick]", "[presets.quick]\nwidth = 0.5");
        let err = ExperimentSpec::from_toml(&text, "w.toml").unwrap_err().to_string();
        assert!(err.contains("model.widths sets the widths: a preset may not set width too"), "{err}");
        // --width on Exp 4 itself is a preset change, and keys the result apart from Exp 4's own.
        let e4 = load("exp4", None).unwrap();
        let (plain, wide) = (e4.resolve(Preset::Paper, "fp").unwrap(), e4.resolve_with(Preset::Paper, "fp", Overrides { width: Some(0.25) }).unwrap());
        assert!(wide.changes.iter().any(|c| c.starts_with("ResNet width ×1 → ×0.25")), "{:?}", wide.changes);
        assert_ne!(plain.result_key, wide.result_key);
        assert_eq!(plain.result_key, crate::reproduce::spec_key(&e4), "without an override the key is the spec's, as before");
    }

    #[test]
    fn fidelity_studies_share_their_reference_models() {
        // Each fidelity study adds only the models that differ from the experiment it varies.
        let keys =
            |name: &str| -> Vec<String> { load(name, None).unwrap().resolve(Preset::Quick, "fp").unwrap().models.iter().map(|m| m.config.key()).collect() };
        let (e1, e4) = (keys("exp1"), keys("exp4"));
        let new = |study: &str, reference: &[String]| keys(study).iter().filter(|k| !reference.contains(k)).count();
        assert_eq!(new("penalty", &e1), 5, "five batch-sum penalty models");
        assert_eq!(new("penalty_resnet", &e4), 2, "one batch-sum penalty per norm");
        assert_eq!(new("schedule", &e1), 3, "three per-step models at seed 42");
        assert_eq!(new("init_tch", &e1), 15, "every model again under tch's init");
        assert_eq!(new("v2", &e1), 10, "V2 and BiggerBaseline × 5 seeds");
        assert_eq!(new("exp4_width", &e4), 8, "the two pairs at widths 0.125 and 0.5; at 0.25 they are Exp 4's");
        // The studies cite the paper's values of the experiment they vary, for their conditions.
        let (penalty, exp1) = (load("penalty", None).unwrap(), load("exp1", None).unwrap());
        assert_eq!(penalty.paper.len(), 2 * 6 + 2, "Table 2's baseline and penalty rows, Table 1's two counts");
        assert!(penalty.paper.iter().all(|p| exp1.paper.contains(p) && p.condition != "conservation"));
        assert_eq!(load("penalty_resnet", None).unwrap().paper.len(), 28);
        let v2 = load("v2", None).unwrap().resolve(Preset::Paper, "fp").unwrap();
        for m in &v2.models {
            let Arch::Pipeline(p) = m.config.arch else { panic!() };
            assert_eq!(p.gate_hidden.is_some(), m.config.condition.gated(), "{:?}", m.config.condition);
            if p.gate_hidden.is_some() {
                assert_eq!(m.config.arch.parameters(), 98_698);
            }
        }
        let tch = load("init_tch", None).unwrap().resolve(Preset::Paper, "fp").unwrap();
        assert!(tch.models.iter().all(|m| m.config.init == InitScheme::Tch));
        let e1 = load("exp1", None).unwrap().resolve(Preset::Paper, "fp").unwrap();
        assert!(e1.models.iter().all(|m| m.config.init == InitScheme::Pytorch), "PyTorch's init is the default");
    }

    #[test]
    fn presets_keep_the_shape_and_say_what_changed() {
        let spec = load("exp1", None).unwrap();
        let paper = spec.resolve(Preset::Paper, "fp").unwrap();
        for preset in [Preset::Quick, Preset::Smoke] {
            let r = spec.resolve(preset, "fp").unwrap();
            assert_eq!(r.models.len(), paper.models.len());
            assert_eq!(r.cells, paper.cells);
            assert!(!r.changes.is_empty());
            assert!(r.changes.iter().any(|c| c.starts_with("epochs 30 → ")), "{:?}", r.changes);
        }
        let mut lacking = spec.clone();
        lacking.presets.remove(&Preset::Smoke);
        let err = lacking.resolve(Preset::Smoke, "fp").unwrap_err().to_string();
        assert!(err.contains("experiment exp1 defines no 'smoke' preset"), "{err}");
        assert!(load("exp5", None).unwrap_err().to_string().contains("not a vision experiment"));
        assert!(load("exp9", None).unwrap_err().to_string().contains("unknown experiment 'exp9'"));
    }

    #[test]
    fn experiment_7_attacks_experiment_1s_own_models_at_boundary_0_only() {
        let spec = |id: &str| ExperimentSpec::from_toml(ecnp_core::registry::find(id).unwrap().builtin.unwrap(), id).unwrap();
        for preset in [Preset::Smoke, Preset::Quick, Preset::Paper] {
            let keys = |id: &str| spec(id).resolve(preset, "fp").unwrap().models.iter().map(|m| m.config.key()).collect::<Vec<_>>();
            assert_eq!(keys("exp7"), keys("exp1"), "exp7 trains nothing at {preset:?}: its models are exp1's");
            // The controls' seed-42 models, in the controls' order (seed-major there, one seed here).
            let controls: Vec<_> =
                spec("controls").resolve(preset, "fp").unwrap().models.iter().filter(|m| m.config.seed == 42).map(|m| m.config.key()).collect();
            assert_eq!(keys("exp7_controls"), controls, "exp7_controls trains nothing at {preset:?}: its models are the controls' seed-42 ones");
        }
        let exp7 = ecnp_core::registry::find("exp7").unwrap().builtin.unwrap();
        for (what, text) in [
            ("every boundary", exp7.replace("boundaries = \"first\"", "boundaries = \"every\"")),
            ("SNR matching", exp7.replace("boundaries = \"first\"", "boundaries = \"first\"\nsnr_matched = [false, true]")),
        ] {
            let err = ExperimentSpec::from_toml(&text, "x.toml").unwrap_err().to_string();
            assert!(err.starts_with("x.toml: eval.noise pgd is an attack at boundary 0 at raw σ"), "{what}: {err}");
        }
    }

    #[test]
    fn bad_specs_are_named() {
        let builtin = ecnp_core::registry::find("exp1").unwrap().builtin.unwrap();
        let text = builtin.replace("sigmas = [0.0,", "sigmas = [0.3,");
        let err = ExperimentSpec::from_toml(&text, "x.toml").unwrap_err().to_string();
        assert!(err.starts_with("x.toml: eval.sigmas must start with 0"), "{err}");
        let text = builtin.replace("\"penalty\"", "\"magic\"");
        let err = ExperimentSpec::from_toml(&text, "x.toml").unwrap_err().to_string();
        assert!(err.starts_with("x.toml: ") && err.contains("unknown variant `magic`, expected one of `baseline`"), "{err}");
        let text = builtin.replace("[presets.quick]", "[presets.paper]");
        let err = ExperimentSpec::from_toml(&text, "x.toml").unwrap_err().to_string();
        assert!(err.contains("paper is the protocol itself"), "{err}");
        let text = builtin.replace("batch_size = 256", "batch_size = 256\nbogus = 1");
        let err = ExperimentSpec::from_toml(&text, "x.toml").unwrap_err().to_string();
        assert!(err.contains("unknown field `bogus`"), "{err}");
        // Bias draws need a systematic-bias cell and at least two draws.
        let text = builtin.replace("boundaries = \"first\"", "boundaries = \"first\"\nbias_draws = 30");
        let err = ExperimentSpec::from_toml(&text, "x.toml").unwrap_err().to_string();
        assert!(err.contains("eval.bias_draws is set, but eval.noise has no systematic_bias cell"), "{err}");
        let exp3 = ecnp_core::registry::find("exp3").unwrap().builtin.unwrap();
        let err = ExperimentSpec::from_toml(&exp3.replace("bias_draws = 30", "bias_draws = 1"), "x.toml").unwrap_err().to_string();
        assert!(err.contains("eval.bias_draws must be at least 2"), "{err}");
    }

    #[test]
    fn only_systematic_bias_cells_are_drawn_again() {
        let spec = ExperimentSpec::from_toml(ecnp_core::registry::find("exp3").unwrap().builtin.unwrap(), "exp3").unwrap();
        let cell = |noise, sigma| Cell { noise, sigma, boundaries: Boundaries::First, snr_matched: false };
        assert_eq!(spec.eval.draws_of(&cell(NoiseKind::SystematicBias, 0.2)), 30);
        assert_eq!(spec.eval.draws_of(&cell(NoiseKind::SystematicBias, 0.0)), 1, "σ = 0 draws nothing");
        assert_eq!(spec.eval.draws_of(&cell(NoiseKind::Gaussian, 0.2)), 1);
        // Draw 0 is the cell itself (its label and seed unchanged); the others are new labels.
        let c = cell(NoiseKind::SystematicBias, 0.2);
        assert_eq!(c.draw_label("k", 0), c.label("k"));
        assert_eq!(c.draw_label("k", 7), format!("{}/draw7", c.label("k")));
        assert_eq!(crate::eval::draw_seed(42, "k", &c, 0), crate::eval::cell_seed(42, "k", &c));
        let seeds: std::collections::BTreeSet<u64> = (0..30).map(|k| crate::eval::draw_seed(42, "k", &c, k)).collect();
        assert_eq!(seeds.len(), 30);
    }
}
