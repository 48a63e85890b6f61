//! The theory measured on trained models (`results/theory.json`): Theorem 2.1's attenuation and
//! Eq. 1's compounding bound.

use serde::{Deserialize, Serialize};

use super::legacy_schema;

/// Theorem 2.1 measured on one trained conservation pipeline at one σ (Gaussian noise at
/// boundary 0): means over the test images.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct AttenuationRow {
    /// The model.
    pub model_key: String,
    /// Its condition (`conservation`, …).
    pub condition: String,
    /// Its energy budget E0.
    pub e0: f64,
    /// Its seed.
    pub seed: u64,
    /// Noise level.
    pub sigma: f64,
    /// Mean `E(ε)`.
    pub noise_energy: f64,
    /// Mean `E(s·ε)`, the noise left after the budget.
    pub conserved_energy: f64,
    /// Mean of the theorem's `E0·E(ε)/(E0 + E(ε))`.
    pub theorem_energy: f64,
    /// Mean per-sample ratio `E(s·ε)` / theorem.
    pub mean_ratio: f64,
    /// Share of samples with `E(s·ε)` at or below the theorem's value.
    pub share_within: f64,
    /// Share of samples strictly attenuated, `E(s·ε) < E(ε)`.
    pub share_attenuated: f64,
    /// Mean energy of the actual error after the budget, `E(B(x + ε) − x)`.
    pub error_energy: f64,
    /// Test images measured.
    pub samples: usize,
}

/// Eq. 1 measured on one trained baseline pipeline: Gaussian noise at boundary 0, its energy at
/// boundary `boundary` (after that many blocks) against the product of the blocks' squared
/// spectral norms (BatchNorm folded, evaluation mode).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct CompoundingRow {
    /// The model.
    pub model_key: String,
    /// Its condition.
    pub condition: String,
    /// Pipeline depth.
    pub depth: usize,
    /// Its seed.
    pub seed: u64,
    /// Noise level at boundary 0.
    pub sigma: f64,
    /// Boundary index (0 = where the noise enters).
    pub boundary: usize,
    /// Mean noise energy `E(x̃_k − x_k)` there.
    pub noise_energy: f64,
    /// That mean over the mean `E(ε_0)`.
    pub measured_gain: f64,
    /// Eq. 1's factor `Π_{j ≤ k} σ_max(W_j)²`.
    pub bound_gain: f64,
    /// Share of samples whose noise energy is within Eq. 1's bound.
    pub share_within: f64,
}

/// The theory measured on a run's trained models (`results/theory.json`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TheoryResult {
    /// The layout version ([`SCHEMA`]; 1 when absent).
    #[serde(default = "legacy_schema")]
    pub schema: u32,
    /// `theory`.
    pub experiment: String,
    /// Preset of the models.
    pub preset: String,
    /// Their initialisation.
    pub init: String,
    /// What the preset changed (from the source experiments).
    pub preset_changes: Vec<String>,
    /// Test images per measurement.
    pub test_images: usize,
    /// Theorem 2.1 rows.
    pub attenuation: Vec<AttenuationRow>,
    /// Eq. 1 rows.
    pub compounding: Vec<CompoundingRow>,
}
