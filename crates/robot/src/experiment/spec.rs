//! Experiment 5's file as data: the grid (noise kinds, σ, seams and their calibrations, trials,
//! seeds), the scene and the region its cube is placed in, the sequencer's settings, the presets
//! and the paper's counts.

use crate::camera::CameraConfig;
use crate::coverage::CoverageSpec;
use crate::depth_errors::{DepthErrors, ErrorSource};
use crate::depth_perception::LocateConfig;
use crate::error::RobotError;
use crate::scene::SceneConfig;
use crate::sequencer::SequencerConfig;
use crate::workspace::{Calibration, WorkspaceSpec};
use ecnp_core::Preset;
use ecnp_core::position::{PositionNoiseKind, SeamMode};
use ecnp_core::results::RobotPaperPoint;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

/// What a preset may change.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Exp5Preset {
    /// Trials per cell per run.
    pub trials: Option<u64>,
    /// The coverage map's grid and yaws.
    pub coverage: Option<CoverageSpec>,
}

/// One error source of the camera and the levels it is swept over.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SourceLevels {
    /// The source.
    pub source: ErrorSource,
    /// Its levels, in its own unit ([`ErrorSource::unit`]).
    pub levels: Vec<f64>,
}

/// Perception through a depth camera instead of the oracle (`exp5_camera`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraSpec {
    /// The camera's mount and intrinsics.
    #[serde(default)]
    pub camera: CameraConfig,
    /// The perception module's thresholds.
    #[serde(default)]
    pub locate: LocateConfig,
    /// The errors every cell has (the arm's occlusion, by default), the clean cell included.
    #[serde(default)]
    pub base: DepthErrors,
    /// The grid: each source alone at each of its levels, on top of `base`.
    pub sources: Vec<SourceLevels>,
}

/// The experiment file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Exp5Spec {
    /// `exp5`.
    pub name: String,
    /// Title.
    pub title: String,
    /// Noise kinds of the oracle (none with a camera).
    #[serde(default)]
    pub noise: Vec<PositionNoiseKind>,
    /// σ levels, m.
    #[serde(default)]
    pub sigmas: Vec<f64>,
    /// A depth camera as the perception module; without it, the oracle.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub camera: Option<CameraSpec>,
    /// Seams: `off`, `conservation`.
    pub seams: Vec<SeamMode>,
    /// How the conservation seam's E0 is calibrated: one cell per strategy (default: `scene`, the
    /// paper's, alone).
    #[serde(default = "scene_only", skip_serializing_if = "is_scene_only")]
    pub calibrations: Vec<Calibration>,
    /// The region the cube is placed in, per trial (without it, the scene's one position).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub workspace: Option<WorkspaceSpec>,
    /// A camera's coverage map over the workspace's region, kept in the result (a workspace grid
    /// through a camera only). Not part of the trials' settings: it changes no trial.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub coverage: Option<CoverageSpec>,
    /// Trials per cell per run.
    pub trials: u64,
    /// One seed per run.
    pub seeds: Vec<u64>,
    /// Run the clean σ = 0 control cell.
    pub clean_control: bool,
    /// Sequencer settings (attempts, planner, control, verification).
    #[serde(default)]
    pub sequencer: SequencerConfig,
    /// Scene settings.
    #[serde(default)]
    pub scene: SceneConfig,
    /// Presets (`quick`, `smoke`; `paper` is the file's own settings).
    #[serde(default)]
    pub presets: BTreeMap<Preset, Exp5Preset>,
    /// The paper's Table 7.
    #[serde(default)]
    pub paper: Vec<RobotPaperPoint>,
    /// Also the paper's points of this registry experiment's file: a variant of Exp 5 cites its
    /// numbers instead of copying them.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub paper_from: Option<String>,
}

fn scene_only() -> Vec<Calibration> {
    vec![Calibration::Scene]
}

fn is_scene_only(c: &[Calibration]) -> bool {
    c == [Calibration::Scene]
}

impl Exp5Spec {
    /// Parse and check a spec; `origin` names it in errors.
    pub fn from_toml(text: &str, origin: &str) -> Result<Exp5Spec, RobotError> {
        let spec = |why: String| RobotError::Spec {
            origin: origin.into(),
            why,
        };
        let s: Exp5Spec = toml::from_str(text).map_err(|e| spec(e.to_string()))?;
        let bad = |m: String| Err(spec(m));
        ecnp_core::io::check_name("name", &s.name).map_err(|e| spec(e.to_string()))?;
        if let Some((path, v)) = ecnp_core::io::first_non_finite(&s) {
            return bad(format!(
                "{path} = {v}: every number of an experiment file must be finite"
            ));
        }
        let positive = |x: f64| x.is_finite() && x > 0.0;
        let sc = &s.scene;
        if let Some((name, v)) = [
            ("scene.cube_mass", sc.cube_mass),
            ("scene.friction", sc.friction),
            ("scene.table_half[0]", sc.table_half[0]),
            ("scene.table_half[1]", sc.table_half[1]),
        ]
        .into_iter()
        .find(|(_, v)| !positive(*v))
        {
            return bad(format!("{name} = {v}: must be > 0"));
        }
        let ctl = &s.sequencer.control;
        if !positive(ctl.speed)
            || [ctl.min_duration, ctl.settle, ctl.settle_tol, ctl.grip_time]
                .iter()
                .any(|v| *v < 0.0)
        {
            return bad(format!(
                "sequencer.control: speed must be > 0 and min_duration, settle, settle_tol, grip_time ≥ 0, got {} and {}, {}, {}, {}",
                ctl.speed, ctl.min_duration, ctl.settle, ctl.settle_tol, ctl.grip_time
            ));
        }
        if let Some(c) = &s.camera {
            c.locate
                .check()
                .map_err(|why| spec(format!("camera.locate: {why}")))?;
        }
        if !(positive(s.scene.timestep) && positive(s.scene.cube_size)) {
            return bad(format!(
                "scene.timestep and scene.cube_size must be finite and > 0, got {} and {}",
                s.scene.timestep, s.scene.cube_size
            ));
        }
        if s.sigmas.iter().any(|x| !(x.is_finite() && *x > 0.0)) {
            return bad("sigmas must be finite and > 0 (the clean cell is clean_control)".into());
        }
        if s.trials == 0 || s.seeds.is_empty() || s.sequencer.max_attempts == 0 {
            return bad("trials, seeds and sequencer.max_attempts must be at least 1".into());
        }
        if let Some(c) = &s.camera {
            // In a workspace grid the oracle's kinds are added to what the camera sees (the paper's
            // errors, through a real perception); at one position the camera's own sources are the
            // grid, and noise and sigmas stay the oracle's.
            if s.workspace.is_none() && (!s.noise.is_empty() || !s.sigmas.is_empty()) {
                return bad(
                    "a camera experiment's cells are camera.sources; noise and sigmas are the oracle's, leave them out (or give a [workspace], where they are added to the camera's estimate)"
                        .into(),
                );
            }
            c.camera
                .check()
                .map_err(|why| spec(format!("camera.camera: {why}")))?;
            c.base
                .check()
                .map_err(|why| spec(format!("camera.base: {why}")))?;
            for sl in &c.sources {
                if let Some(l) = sl.levels.iter().find(|l| !sl.source.valid(**l)) {
                    return bad(format!(
                        "camera.sources: {} cannot take level {l} (> 0, and < 1 for a dropout probability)",
                        sl.source
                    ));
                }
            }
        }
        let mut strategies = s.calibrations.clone();
        strategies.sort();
        strategies.dedup();
        if strategies.len() != s.calibrations.len() || strategies.is_empty() {
            return bad("calibrations must list at least one strategy, each once".into());
        }
        match &s.workspace {
            Some(w) => {
                let pc = &s.sequencer.planner;
                w.check(
                    sc.table_center,
                    sc.table_half,
                    sc.cube_size,
                    pc.place_offset,
                )
                .map_err(|why| spec(format!("workspace: {why}")))?;
            }
            None if s.calibrations.contains(&Calibration::Workspace) => {
                return bad(
                    "the workspace calibration needs a [workspace] region to calibrate on".into(),
                );
            }
            None => {}
        }
        for (at, c) in s
            .coverage
            .iter()
            .map(|c| ("coverage".to_string(), c))
            .chain(s.presets.iter().filter_map(|(p, v)| {
                v.coverage
                    .as_ref()
                    .map(|c| (format!("presets.{p}.coverage"), c))
            }))
        {
            if s.camera.is_none() || s.workspace.is_none() {
                return bad(format!(
                    "{at}: a coverage map is a camera's over a [workspace] region; this experiment lacks the [camera] or the [workspace]"
                ));
            }
            c.check().map_err(|why| spec(format!("{at}: {why}")))?;
        }
        Preset::check_defined(&s.presets).map_err(|e| spec(e.to_string()))?;
        Ok(s)
    }

    /// Load the registry's robot experiment `id`'s file from `dir` (default `./experiments`) if
    /// present there, else the built-in copy.
    pub fn load(id: &str, dir: Option<&Path>) -> Result<Exp5Spec, RobotError> {
        let (mut spec, origin) = ecnp_core::registry::load_spec::<Exp5Spec>(id, dir)?;
        if let Some(from) = spec.paper_from.clone() {
            if from == id {
                return Err(RobotError::Spec {
                    origin,
                    why: "paper_from names the experiment itself".into(),
                });
            }
            spec.paper.extend(Exp5Spec::load(&from, dir)?.paper);
        }
        Ok(spec)
    }

    /// The same experiment with up to `max_attempts` grasp attempts per trial: for a value other
    /// than the file's, a sensitivity run of its own, named `<name>_attempts<n>` (its trials and
    /// result files carry that name, so they never mix with the main run's).
    pub fn with_max_attempts(&self, max_attempts: usize) -> Result<Exp5Spec, RobotError> {
        if max_attempts == 0 {
            return Err(RobotError::MaxAttempts {
                given: max_attempts,
            });
        }
        let mut s = self.clone();
        if max_attempts != self.sequencer.max_attempts {
            s.sequencer.max_attempts = max_attempts;
            s.name = ecnp_core::registry::attempts_run_name(&self.name, max_attempts);
            s.title = format!(
                "{} — up to {max_attempts} grasp attempt{} (sensitivity)",
                self.title,
                if max_attempts == 1 { "" } else { "s" }
            );
        }
        Ok(s)
    }

    /// Trials per cell per run under `preset`, and what that changes.
    pub fn resolve(&self, preset: Preset) -> Result<(u64, Vec<String>), RobotError> {
        let p = preset.pick(&self.presets, &self.name)?;
        let trials = p.trials.unwrap_or(self.trials);
        let mut changes = vec![];
        if trials != self.trials {
            changes.push(format!(
                "trials per cell per run {} → {trials} ({} → {} per cell)",
                self.trials,
                self.trials * self.seeds.len() as u64,
                trials * self.seeds.len() as u64
            ));
        }
        if let (Some(file), Some(mine)) = (&self.coverage, &p.coverage)
            && file != mine
        {
            // The step to the millimetre, in cm.
            let words = |c: &CoverageSpec| {
                format!(
                    "a {} cm grid at yaw {:?}°",
                    (c.step * 1000.0).round() / 10.0,
                    c.yaw_deg
                )
            };
            changes.push(format!("coverage map {} → {}", words(file), words(mine)));
        }
        Ok((trials, changes))
    }

    /// The coverage map's grid and yaws under `preset` (the preset's own, else the file's), where
    /// the experiment keeps one.
    pub fn coverage_at(&self, preset: Preset) -> Result<Option<CoverageSpec>, RobotError> {
        let p = preset.pick(&self.presets, &self.name)?;
        Ok(self
            .coverage
            .as_ref()
            .map(|c| p.coverage.clone().unwrap_or_else(|| c.clone())))
    }
}

impl ecnp_core::registry::SpecFile for Exp5Spec {
    const ENGINE: &'static str = "robot";
    const HINT: &'static str = " (expected exp5 or a variant of it, such as exp5_noclamp)";
    type Error = RobotError;

    fn is_mine(engine: &ecnp_core::registry::Engine) -> bool {
        matches!(engine, ecnp_core::registry::Engine::Robot { .. })
    }

    fn from_toml(text: &str, origin: &str) -> Result<Exp5Spec, RobotError> {
        Exp5Spec::from_toml(text, origin)
    }

    fn name(&self) -> &str {
        &self.name
    }
}
