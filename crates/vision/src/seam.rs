//! A seam between two separately trained modules, and what can stand at it.
//!
//! The paper's conclusion names the regime where conservation should matter most: modules trained
//! apart and composed at inference, with no running statistics spanning the seam. This module holds
//! the pieces Experiment 6 (and anyone's own pipeline) needs there:
//! * [`Calibration`]: the per-sample energy of clean upstream outputs (mean, spread, count), from
//!   which a training-free conservation seam takes its budget `E0` (the mean), saved and loaded as
//!   JSON beside a model;
//! * [`SeamGuard`]: what stands at the seam — nothing, the budget `B(x, E0)`, the density budget
//!   `B_ρ(x, ρ0)`, RMSNorm, LayerNorm or a fixed L2 norm — applied per sample;
//! * [`conserve`] and [`conserve_density`]: `C(x_in, y)` and `C_ρ(x_in, y)`, for a seam that must
//!   pass its input's energy (or density) on to what the downstream module makes of it;
//! * [`drift`]: a gain drift of the upstream output (a miscalibrated sensor), exact.
//!
//! ```no_run
//! # use ecnp_vision::seam::{Calibration, SeamGuard};
//! # fn demo(clean: &tch::Tensor, live: &tch::Tensor) -> Result<(), ecnp_vision::VisionError> {
//! let c = Calibration::measure(clean)?; // once, on clean upstream outputs
//! c.save(std::path::Path::new("seam.json"))?; // kept beside the model
//! let guard = SeamGuard::calibrated(&Calibration::load(std::path::Path::new("seam.json"))?);
//! let into_downstream = guard.apply(live); // every sample at energy E0, whatever its gain
//! # Ok(()) }
//! ```
//!
//! # Shapes
//! Seam tensors are `[N, …]`: `[N, D]` vectors or `[N, C, H, W]` maps; every operation is per
//! sample and keeps the shape.

use std::path::Path;

use ecnp_core::guard::GuardName;
use ecnp_core::seam::GuardKind;
use serde::{Deserialize, Serialize};
use tch::{Kind, Tensor};

use crate::error::VisionError;
use crate::ops;

/// The seam a calibration was measured at (`ecnp seam eval`): what it may be used for again.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct SeamIdentity {
    /// One sample's shape at the seam (the upstream output without its batch dimension).
    pub shape: Vec<i64>,
    /// SHA-256 of the upstream module's file, whose outputs' energy the calibration is.
    pub upstream_sha256: String,
}

/// The energy of clean upstream outputs, per sample.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Calibration {
    /// Mean per-sample energy `E(x)`: the budget `E0` of a training-free conservation seam.
    pub mean_energy: f64,
    /// Standard deviation of the per-sample energies (population).
    pub energy_std: f64,
    /// Samples it was measured on.
    pub samples: usize,
    /// Slots (values) per sample, for the density budget; 0 in files written before it was kept.
    #[serde(default)]
    pub slots: usize,
    /// The seam it was measured at, where one is named (`ecnp seam eval`'s calibrations; Exp 6
    /// keeps its calibrations beside the model they belong to instead).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seam: Option<SeamIdentity>,
}

impl Calibration {
    /// Measure `outputs` (clean upstream outputs, `[N, …]`, N ≥ 1). An empty or non-finite batch is
    /// an error naming what was wrong.
    pub fn measure(outputs: &Tensor) -> Result<Calibration, VisionError> {
        let n = outputs.size().first().copied().unwrap_or(0);
        if n < 1 {
            return Err(VisionError::Calibration {
                why: "needs at least one upstream output".into(),
            });
        }
        let e = tch::no_grad(|| ops::energy(outputs).to_kind(Kind::Double));
        let mean_energy = e.mean(Kind::Double).double_value(&[]);
        let energy_std = e.std(false).double_value(&[]);
        if !(mean_energy.is_finite() && energy_std.is_finite()) || mean_energy <= 0.0 {
            return Err(VisionError::Calibration {
                why: format!(
                    "needs the upstream outputs' mean energy finite and > 0, got {mean_energy} (std {energy_std})"
                ),
            });
        }
        Ok(Calibration {
            mean_energy,
            energy_std,
            samples: n as usize,
            slots: ops::slots(outputs) as usize,
            seam: None,
        })
    }

    /// This calibration, used at `seam` (from `file`): refused unless it was measured at that seam,
    /// the same per-sample shape behind the same upstream module.
    pub fn check_seam(&self, seam: &SeamIdentity, file: &Path) -> Result<(), VisionError> {
        let bad = |why: String| {
            Err(VisionError::SeamInput {
                file: file.display().to_string(),
                why,
            })
        };
        let Some(own) = &self.seam else {
            return bad("names no seam it was measured at (an Experiment 6 calibration, or one written before calibrations named their seam); calibrate this seam again: run without --calibration".into());
        };
        if own.shape != seam.shape {
            return bad(format!(
                "was measured at a seam of {:?} per sample; this seam's upstream outputs are {:?}",
                own.shape, seam.shape
            ));
        }
        if own.upstream_sha256 != seam.upstream_sha256 {
            let short = |h: &str| h.chars().take(12).collect::<String>();
            return bad(format!(
                "was measured on the outputs of another upstream module (SHA-256 {}…; this one's is {}…): its energy is that module's; calibrate this seam again",
                short(&own.upstream_sha256),
                short(&seam.upstream_sha256)
            ));
        }
        Ok(())
    }

    /// Write it as JSON, atomically.
    pub fn save(&self, path: &Path) -> Result<(), VisionError> {
        let json = serde_json::to_vec_pretty(self).expect("a calibration serialises");
        ecnp_core::io::write_atomic(path, &json).map_err(VisionError::io(path))
    }

    /// Read one written by [`Calibration::save`].
    pub fn load(path: &Path) -> Result<Calibration, VisionError> {
        let bytes = std::fs::read(path).map_err(VisionError::io(path))?;
        let c: Calibration =
            serde_json::from_slice(&bytes).map_err(|e| VisionError::SeamInput {
                file: path.display().to_string(),
                why: format!("not a seam calibration ({e}); calibrate again"),
            })?;
        if !(c.mean_energy.is_finite() && c.mean_energy > 0.0) {
            return Err(VisionError::SeamInput {
                file: path.display().to_string(),
                why: format!("mean_energy {} must be finite and > 0", c.mean_energy),
            });
        }
        if !(c.energy_std.is_finite() && c.energy_std >= 0.0) || c.samples == 0 {
            return Err(VisionError::SeamInput {
                file: path.display().to_string(),
                why: format!(
                    "energy_std {} must be finite and ≥ 0 and samples ≥ 1 (got {}): not a measured calibration",
                    c.energy_std, c.samples
                ),
            });
        }
        Ok(c)
    }
}

/// What stands at the seam at inference.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum SeamGuard {
    /// Nothing: the downstream module sees the upstream output as it is.
    Off,
    /// The budget `B(x, E0)`: every sample rescaled to energy `e0`.
    Conservation {
        /// The budget (a [`Calibration`]'s mean energy for a training-free seam).
        e0: f64,
    },
    /// The density budget `B_ρ(x, ρ0)`: every sample rescaled to energy `ρ0` per slot, so that
    /// seams of different widths share one setting.
    Density {
        /// The budget per slot.
        rho0: f64,
    },
    /// `x / rms(x)` per sample (no learned gain).
    Rmsnorm,
    /// `(x − mean(x)) / std(x)` per sample (no learned affine).
    Layernorm,
    /// Every sample rescaled to L2 norm `norm`.
    L2fixed {
        /// The norm.
        norm: f64,
    },
}

impl SeamGuard {
    /// A training-free conservation seam with the budget `calibration` measured.
    pub fn calibrated(calibration: &Calibration) -> SeamGuard {
        SeamGuard::Conservation {
            e0: calibration.mean_energy,
        }
    }

    /// A training-free density seam `B_ρ(x, ρ0)` with ρ0 the calibrated mean energy per slot; an
    /// error for a calibration that did not keep its slots.
    pub fn calibrated_density(calibration: &Calibration) -> Result<SeamGuard, VisionError> {
        if calibration.slots == 0 {
            return Err(VisionError::Calibration {
                why: "predates per-slot densities: calibrate again".into(),
            });
        }
        Ok(SeamGuard::Density {
            rho0: calibration.mean_energy / calibration.slots as f64,
        })
    }

    /// Its name in results and messages: `ecnp seam eval`'s guard of that name, or the shared
    /// guard vocabulary's (`ecnp_core::guard`); the density form is this layer's own.
    pub fn name(&self) -> &'static str {
        match self {
            SeamGuard::Off => GuardKind::Off.name(),
            SeamGuard::Conservation { .. } => GuardName::Conservation.name(),
            SeamGuard::Density { .. } => "density",
            SeamGuard::Rmsnorm => GuardName::Rmsnorm.name(),
            SeamGuard::Layernorm => GuardName::Layernorm.name(),
            SeamGuard::L2fixed { .. } => GuardName::L2fixed.name(),
        }
    }

    /// Apply it to a batch of seam tensors.
    pub fn apply(&self, x: &Tensor) -> Tensor {
        self.guard().apply(x, x)
    }

    /// The boundary operator it is: the trained controls' own (`ops::Guard`), so that a guard and
    /// a trained model of the same name compute the same function.
    pub fn guard(&self) -> ops::Guard {
        match *self {
            SeamGuard::Off => ops::Guard::Identity,
            SeamGuard::Conservation { e0 } => ops::Guard::Budget(e0),
            SeamGuard::L2fixed { norm } => ops::Guard::Budget(norm * norm),
            SeamGuard::Density { rho0 } => ops::Guard::BudgetDensity(rho0),
            SeamGuard::Rmsnorm => ops::Guard::Rmsnorm,
            SeamGuard::Layernorm => ops::Guard::Layernorm,
        }
    }
}

/// Conservation `C(x_in, y)`: each sample of `y` rescaled to the energy of the same sample of
/// `x_in` (the seam's input passes its energy on).
pub fn conserve(x_in: &Tensor, y: &Tensor) -> Tensor {
    ops::conserve(x_in, y)
}

/// Density conservation `C_ρ(x_in, y)`: each sample of `y` rescaled to the per-slot density of the
/// same sample of `x_in` (for seams whose two sides differ in width).
pub fn conserve_density(x_in: &Tensor, y: &Tensor) -> Tensor {
    ops::conserve_density(x_in, y)
}

/// A gain drift of the upstream output: `g·x`, exactly (a miscalibrated sensor).
pub fn drift(x: &Tensor, gain: f64) -> Tensor {
    x * gain
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A guard's kind in a seam file is the name results give it (serde spells the kind from
    /// the variant, `name` from the shared vocabulary: this keeps the two one).
    #[test]
    fn a_guard_is_written_under_its_name() {
        for guard in [
            SeamGuard::Off,
            SeamGuard::Conservation { e0: 1.0 },
            SeamGuard::Density { rho0: 1.0 },
            SeamGuard::Rmsnorm,
            SeamGuard::Layernorm,
            SeamGuard::L2fixed { norm: 1.0 },
        ] {
            let file = serde_json::to_value(guard).unwrap();
            assert_eq!(file["kind"], guard.name(), "{guard:?}");
        }
    }
    use tch::Device;

    fn batch() -> Tensor {
        let _rng = crate::model::init::seed_global_generator(21);
        Tensor::randn([64, 16], (Kind::Float, Device::Cpu)) * 3.0 + 0.5
    }

    #[test]
    fn calibration_is_the_mean_energy_and_round_trips() {
        let x = batch();
        let c = Calibration::measure(&x).unwrap();
        let e = Vec::<f64>::try_from(ops::energy(&x).to_kind(Kind::Double)).unwrap();
        let mean = e.iter().sum::<f64>() / e.len() as f64;
        let std = (e.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / e.len() as f64).sqrt();
        assert!(
            (c.mean_energy - mean).abs() < 1e-9 * mean && (c.energy_std - std).abs() < 1e-9 * std
        );
        assert_eq!(c.samples, 64);
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("seam.json");
        c.save(&path).unwrap();
        assert_eq!(Calibration::load(&path).unwrap(), c);
        assert_eq!(c.slots, 16);
        // The density seam: ρ0 = E0 / slots, and every sample leaves at that density.
        let density = SeamGuard::calibrated_density(&c).unwrap();
        assert_eq!(
            density,
            SeamGuard::Density {
                rho0: c.mean_energy / 16.0
            }
        );
        assert!(density.apply(&x).allclose(
            &SeamGuard::calibrated(&c).apply(&x),
            1e-5,
            1e-5,
            false
        ));
        let wide = Tensor::cat(&[&x, &x], 1);
        let e = ops::energy(&density.apply(&wide)).to_kind(Kind::Double);
        assert!((e - 2.0 * c.mean_energy).abs().max().double_value(&[]) < 1e-3 * c.mean_energy);
        // C and C_ρ pass the input's energy (density) on.
        let y = &x * 3.0 + 1.0;
        let ratio = (ops::energy(&conserve(&x, &y)) / ops::energy(&x)).to_kind(Kind::Double);
        assert!((ratio - 1.0).abs().max().double_value(&[]) < 1e-5);
        let ratio = (ops::energy(&conserve_density(&x, &wide)) / (ops::energy(&x) * 2.0))
            .to_kind(Kind::Double);
        assert!((ratio - 1.0).abs().max().double_value(&[]) < 1e-5);
        // A file from before the slots were kept still loads; its density seam is refused.
        std::fs::write(
            &path,
            b"{\"mean_energy\": 2, \"energy_std\": 0, \"samples\": 1}",
        )
        .unwrap();
        let old = Calibration::load(&path).unwrap();
        assert!(
            SeamGuard::calibrated_density(&old)
                .unwrap_err()
                .to_string()
                .contains("calibrate again")
        );
        std::fs::write(
            &path,
            b"{\"mean_energy\": -1, \"energy_std\": 0, \"samples\": 1}",
        )
        .unwrap();
        assert!(
            Calibration::load(&path)
                .unwrap_err()
                .to_string()
                .contains("must be finite and > 0")
        );
        std::fs::write(&path, b"nonsense").unwrap();
        assert!(
            Calibration::load(&path)
                .unwrap_err()
                .to_string()
                .contains("not a seam calibration")
        );
        let empty = Tensor::zeros([0, 16], (Kind::Float, Device::Cpu));
        assert!(Calibration::measure(&empty).is_err());
        assert!(Calibration::measure(&Tensor::zeros([4, 16], (Kind::Float, Device::Cpu))).is_err());
    }

    #[test]
    fn the_training_free_seam_is_the_budget_with_the_calibrated_e0() {
        let x = batch();
        let c = Calibration::measure(&x).unwrap();
        let seam = SeamGuard::calibrated(&c);
        assert!(seam.apply(&x).equal(&ops::budget(&x, c.mean_energy)));
        let e = ops::energy(&seam.apply(&x)).to_kind(Kind::Double);
        assert!((e - c.mean_energy).abs().max().double_value(&[]) < 1e-4 * c.mean_energy);
    }

    #[test]
    fn gain_drift_is_exact_and_the_budget_undoes_it() {
        let x = batch();
        for g in [0.25, 0.5, 2.0, 4.0] {
            let d = drift(&x, g);
            // Powers of two: the drift is exact in floating point.
            assert!(d.equal(&(&x * g)));
            let ratio = (ops::energy(&d) / ops::energy(&x)).to_kind(Kind::Double);
            assert!((ratio - g * g).abs().max().double_value(&[]) < 1e-5 * g * g);
            for guard in [
                SeamGuard::Conservation { e0: 10.0 },
                SeamGuard::Rmsnorm,
                SeamGuard::L2fixed { norm: 2.0 },
            ] {
                let diff = (guard.apply(&d) - guard.apply(&x))
                    .abs()
                    .max()
                    .double_value(&[]);
                assert!(
                    diff < 1e-4,
                    "{} does not undo a gain of {g}: {diff}",
                    guard.name()
                );
            }
            // Without a guard the drift reaches the downstream module whole.
            assert!(SeamGuard::Off.apply(&d).equal(&d));
        }
        let ln = SeamGuard::Layernorm.apply(&x).flatten(1, -1);
        assert!(
            ln.mean_dim([1i64].as_slice(), false, Kind::Float)
                .abs()
                .max()
                .double_value(&[])
                < 1e-5
        );
        // A guard computes exactly what the trained control of the same name does.
        use crate::model::Condition;
        for (guard, trained) in [
            (SeamGuard::Rmsnorm, Condition::Rmsnorm),
            (SeamGuard::Layernorm, Condition::Layernorm),
            (
                SeamGuard::L2fixed { norm: 8.0 },
                Condition::L2fixed { e0: 64.0 },
            ),
        ] {
            assert!(
                guard.apply(&x).equal(&trained.entry(&x)),
                "{}",
                guard.name()
            );
        }
        // RMSNorm: every sample at RMS 1, i.e. energy d.
        let e = ops::energy(&SeamGuard::Rmsnorm.apply(&x)).to_kind(Kind::Double);
        assert!((e - ops::slots(&x) as f64).abs().max().double_value(&[]) < 1e-3);
    }
}
