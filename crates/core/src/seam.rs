//! Experiment 6's closed sets: what stands at the seam between two separately trained modules
//! ([`SeamCondition`]), and what changes underneath the downstream module ([`SeamChange`]). Result
//! rows carry their names (`condition`, `noise`), and the report selects and labels rows by them.

crate::closed_set! {
    /// What stands at the seam, and how the downstream module D was trained behind it.
    pub enum SeamCondition: "seam condition" {
        /// Nothing: D trained on U's raw outputs and sees them as they are.
        None => "none",
        /// D trained behind `B(x, E0)` (conservation's entry and `C` after its blocks).
        Conservation => crate::guard::CONSERVATION,
        /// The `None` D with `B(x, E0)` inserted at inference only, `E0` calibrated on U's clean
        /// outputs: training-free.
        ConservationInference => "conservation_inference",
        /// D trained behind the per-token budget and per-token conservation (a transformer's
        /// seam: every token at energy `E0` per slot).
        ConservationToken => crate::condition::names::CONSERVATION_TOKEN,
        /// D trained behind per-sample RMSNorm (no gain).
        Rmsnorm => crate::guard::RMSNORM,
        /// D trained behind per-sample LayerNorm (no affine).
        Layernorm => crate::guard::LAYERNORM,
        /// D trained behind a fixed energy `E0`.
        L2fixed => crate::guard::L2FIXED,
        /// D trained with a BatchNorm at its input, whose running statistics come from U's original
        /// outputs.
        Batchnorm => "seam_batchnorm",
    }
}

impl SeamCondition {
    /// The label in tables.
    pub fn label(self) -> &'static str {
        match self {
            SeamCondition::None => "None",
            SeamCondition::Conservation => "Conservation (trained behind B)",
            SeamCondition::ConservationInference => "Conservation at inference only",
            SeamCondition::ConservationToken => "Conservation per token (trained behind it)",
            SeamCondition::Rmsnorm => "RMSNorm",
            SeamCondition::Layernorm => "LayerNorm",
            SeamCondition::L2fixed => "L2-fixed",
            SeamCondition::Batchnorm => "BatchNorm (U's statistics)",
        }
    }
}

crate::closed_set! {
    /// What changes underneath D (a row's `noise`; its level is the row's `level`).
    pub enum SeamChange: "seam change" {
        /// U's output multiplied by a gain g (level: g).
        Gain => "gain",
        /// U replaced by U fine-tuned on augmented data (level: the fine-tuning epochs).
        Finetune => "finetune",
        /// The input images brightened (level: severity 1–5).
        Brightness => "brightness",
        /// The input images' contrast lowered (level: severity 1–5).
        Contrast => "contrast",
        /// The input images blurred (level: severity 1–5).
        GaussianBlur => "gaussian_blur",
        /// Gaussian noise added to U's output (level: σ, raw or SNR-matched).
        Gaussian => "gaussian",
    }
}

impl SeamChange {
    /// The column label for level `level`.
    pub fn column(self, level: f64) -> String {
        match self {
            SeamChange::Gain => format!("gain ×{level}"),
            SeamChange::Finetune => format!("U′ {level} ep"),
            SeamChange::Brightness => format!("bright {level}"),
            SeamChange::Contrast => format!("contrast {level}"),
            SeamChange::GaussianBlur => format!("blur {level}"),
            SeamChange::Gaussian => format!("σ = {level}"),
        }
    }
}

crate::closed_set! {
    /// The guards `ecnp seam eval` sweeps on someone's two modules, by name (a row's `condition` there).
    pub enum GuardKind: "seam guard" {
        /// Nothing at the seam.
        Off => "off",
        /// The training-free conservation seam `B(x, E0)`, E0 calibrated.
        Conservation => crate::guard::CONSERVATION,
        /// Per-sample RMSNorm.
        Rmsnorm => crate::guard::RMSNORM,
        /// Per-sample LayerNorm.
        Layernorm => crate::guard::LAYERNORM,
    }
}

crate::closed_set! {
    /// What `ecnp seam eval` does with a sample whose module output holds NaN or ±inf: such an
    /// output has no prediction, so it is never scored as if it had one.
    pub enum NonFinite: "non-finite policy" {
        /// Stop with an error naming the module, the cell and how many samples.
        Error => "error",
        /// Count those samples as wrong, and record how many beside the score.
        Wrong => "wrong",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_non_finite_policy_parses_and_a_bad_one_is_named() {
        assert_eq!("wrong".parse::<NonFinite>().unwrap(), NonFinite::Wrong);
        assert_eq!(
            "skip".parse::<NonFinite>().unwrap_err().to_string(),
            "unknown non-finite policy 'skip' (expected one of: error, wrong)"
        );
    }

    #[test]
    fn names_round_trip_and_bad_names_are_named() {
        for c in SeamCondition::ALL {
            assert_eq!(c.name().parse::<SeamCondition>().unwrap(), c);
            // Files and rows spell it the same.
            assert_eq!(
                serde_json::to_string(&c).unwrap(),
                format!("\"{}\"", c.name())
            );
        }
        for c in SeamChange::ALL {
            assert_eq!(c.name().parse::<SeamChange>().unwrap(), c);
        }
        let err = "batchnorm"
            .parse::<SeamCondition>()
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("batchnorm") && err.contains("seam_batchnorm"),
            "{err}"
        );
        assert!("tilt".parse::<SeamChange>().is_err());
    }
}
