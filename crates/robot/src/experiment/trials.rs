//! The trials of Experiment 5: one job per (run seed, noise, σ, seam, trial), the settings key
//! every record carries, and the append-only trial log a resumed run reads back.

use super::Exp5Spec;
use crate::depth_errors::ErrorSource;
use crate::error::RobotError;
use crate::workspace::{Calibration, CubePose};
use ecnp_core::position::{PositionNoiseKind, SeamMode};
use ecnp_core::rng::derive_seed;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::io::Write;
use std::path::Path;

/// One trial to run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrialJob {
    /// The oracle's noise kind (None = clean, or a camera).
    pub noise: Option<PositionNoiseKind>,
    /// σ, m (the oracle's); a camera source's level, in its unit.
    pub sigma: f64,
    /// A camera's error source (None = the oracle, or the camera's clean cell). Left out of a
    /// record without one, so the oracle's records read and key as before.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub source: Option<ErrorSource>,
    /// `off` or `conservation`.
    pub seam: SeamMode,
    /// How a conservation seam's E0 is calibrated (`scene`, the paper's, for `off` and for every
    /// grid before strategies existed: left out of the record then, so its key stays).
    #[serde(default, skip_serializing_if = "Calibration::is_scene")]
    pub calibration: Calibration,
    /// Run seed.
    pub seed: u64,
    /// Trial index within the cell and run.
    pub trial: u64,
}

impl TrialJob {
    pub(crate) fn noise_name(&self) -> &'static str {
        match (self.noise, self.source) {
            (Some(k), _) => k.name(),
            (None, Some(s)) => s.name(),
            (None, None) => "none",
        }
    }

    /// The seam as a cell names it: `off`, `conservation` (E0 at the scene's cube, the paper's), or
    /// `conservation_<strategy>`.
    pub fn seam_name(&self) -> String {
        match self.seam {
            SeamMode::Off => "off".into(),
            SeamMode::Conservation => self.calibration.cell_name(),
        }
    }

    /// The trial's key in the JSONL file.
    pub fn key(&self) -> String {
        format!(
            "{}/{}/{}/{}/{}",
            self.noise_name(),
            self.sigma,
            self.seam_name(),
            self.seed,
            self.trial
        )
    }

    /// The seed of the trial's perception noise: the same for both seams.
    pub fn noise_seed(&self) -> u64 {
        derive_seed(
            self.seed,
            &format!("exp5/{}/{}/{}", self.noise_name(), self.sigma, self.trial),
        )
    }
}

/// One finished trial, as stored.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrialRecord {
    /// Its key: `<settings key>/<job key>`.
    pub key: String,
    /// The job.
    pub job: TrialJob,
    /// Verified grasp.
    pub success: bool,
    /// Placed.
    pub placed: bool,
    /// Attempts used.
    pub attempts: usize,
    /// Targets the controller received.
    pub targets: Vec<[f64; 3]>,
    /// The attempts whose perception found no cube (a camera's; never the oracle's, whose
    /// records leave it out).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub blind: Vec<usize>,
    /// Where the cube rested when the trial began (a workspace grid's; left out otherwise).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pose: Option<CubePose>,
    /// Wall-clock seconds.
    pub seconds: f64,
}

/// The jobs of the grid for `trials` per cell and run.
pub fn jobs(spec: &Exp5Spec, trials: u64) -> Vec<TrialJob> {
    let mut v = vec![];
    let mut cells: Vec<(Option<PositionNoiseKind>, Option<ErrorSource>, f64)> = vec![];
    if spec.clean_control {
        cells.push((None, None, 0.0));
    }
    for &k in &spec.noise {
        for &s in &spec.sigmas {
            cells.push((Some(k), None, s));
        }
    }
    for sl in spec.camera.iter().flat_map(|c| &c.sources) {
        for &level in &sl.levels {
            cells.push((None, Some(sl.source), level));
        }
    }
    for &seed in &spec.seeds {
        for &(noise, source, sigma) in &cells {
            for &seam in &spec.seams {
                // Seam off once; conservation once per calibration strategy of the grid.
                let strategies: &[Calibration] = if seam == SeamMode::Off {
                    &[Calibration::Scene]
                } else {
                    &spec.calibrations
                };
                for &calibration in strategies {
                    for trial in 0..trials {
                        v.push(TrialJob {
                            noise,
                            sigma,
                            source,
                            seam,
                            calibration,
                            seed,
                            trial,
                        });
                    }
                }
            }
        }
    }
    v
}

/// The key of everything besides the job that shapes a trial's outcome: a stable hash of the
/// scene and sequencer settings (grasp attempts, planner, controller, verification), the camera's
/// (when there is one: its mount, the perception's thresholds, the errors every cell has), the
/// workspace's region (when there is one), the calibrated E0, the model files' digest and this
/// crate's version.
pub fn settings_key(spec: &Exp5Spec, e0: f64, model_digest: &str) -> String {
    let mut settings = serde_json::json!({
        "scene": spec.scene,
        "sequencer": spec.sequencer,
        "e0": e0.to_bits(),
        "model": model_digest,
        "version": env!("CARGO_PKG_VERSION"),
    });
    // Added only where there is one, so that the keys of every run kept stay.
    if let Some(w) = &spec.workspace {
        settings["workspace"] = serde_json::json!(w);
    }
    // Added only with a camera, so that the oracle's keys stay those of every run kept.
    if let Some(c) = &spec.camera {
        settings["camera"] =
            serde_json::json!({ "camera": c.camera, "locate": c.locate, "base": c.base });
    }
    let text = settings.to_string();
    ecnp_core::rng::key_of(text.as_bytes())
}

/// The records of a trial log, by key, and how many lines could not be read (not UTF-8, not a
/// record, or half-written). The first record of a key wins.
pub fn read_log(path: &Path) -> Result<(HashMap<String, TrialRecord>, usize), RobotError> {
    let bytes = match std::fs::read(path) {
        Ok(b) => b,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok((HashMap::new(), 0)),
        Err(source) => {
            return Err(RobotError::Io {
                path: path.to_path_buf(),
                source,
            });
        }
    };
    let (mut done, mut bad) = (HashMap::new(), 0);
    for line in bytes.split(|b| *b == b'\n').filter(|l| !l.is_empty()) {
        match std::str::from_utf8(line)
            .ok()
            .and_then(|l| serde_json::from_str::<TrialRecord>(l).ok())
        {
            Some(r) => {
                done.entry(r.key.clone()).or_insert(r);
            }
            None => bad += 1,
        }
    }
    Ok((done, bad))
}

/// Open a trial log for appending, first ending a half-written last line (so that it stays one bad
/// line instead of spoiling the next record).
pub fn open_log(path: &Path) -> Result<std::fs::File, RobotError> {
    use std::io::{Read, Seek, SeekFrom};
    let io = |source| RobotError::Io {
        path: path.to_path_buf(),
        source,
    };
    let mut f = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .read(true)
        .open(path)
        .map_err(io)?;
    let len = f.metadata().map_err(io)?.len();
    if len > 0 {
        let mut last = [0u8; 1];
        f.seek(SeekFrom::Start(len - 1)).map_err(io)?;
        f.read_exact(&mut last).map_err(io)?;
        if last[0] != b'\n' {
            f.write_all(b"\n").map_err(io)?;
        }
    }
    Ok(f)
}
