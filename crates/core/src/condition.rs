//! The closed set of conditions an experiment trains, by name: what a file's `train.conditions`
//! lists, what a result row's `condition` says, and what the report selects rows by. The operators
//! and settings each condition carries (E0, λ, the penalty's reduction) live with the models.

crate::closed_set! {
    /// A condition, without its settings.
    pub enum ConditionKind: "condition" {
        /// The unconstrained pipeline.
        Baseline => "baseline",
        /// The energy penalty `λ·Σ_k E(x_k)` added to the loss.
        Penalty => "penalty",
        /// Algorithm 1: `B` after module A, `C` after every block and every noise injection.
        Conservation => crate::guard::CONSERVATION,
        /// §5.2's Conservation V2 (learned gates, then `C`).
        ConservationV2 => "conservation_v2",
        /// §5.2's BiggerBaseline (the gated pipeline without operators).
        BiggerBaseline => "bigger_baseline",
        /// Control: per-sample RMS normalisation at the same places as conservation.
        Rmsnorm => crate::guard::RMSNORM,
        /// Control: per-sample layer normalisation without affine parameters.
        Layernorm => crate::guard::LAYERNORM,
        /// Control: a fixed energy `E0` at every boundary.
        L2fixed => crate::guard::L2FIXED,
        /// Control as practitioners use it: RMSNorm with its learnable per-feature gain.
        RmsnormAffine => "rmsnorm_affine",
        /// Control as practitioners use it: LayerNorm with its learnable weight and bias.
        LayernormAffine => "layernorm_affine",
        /// Experiment 8: conservation per token (each token of a transformer's residual stream
        /// at density `E0`, then restored per token after every block and noise): an RMSNorm
        /// without a gain, per token, with the incoming energy passed on.
        ConservationToken => "conservation_token",
    }
}

/// The name result rows give the penalty trained with the batch-sum reduction, kept apart from the
/// batch-mean penalty (`penalty`) that the paper's rows and every default use.
pub const PENALTY_SUM: &str = "penalty_sum";

impl ConditionKind {
    /// The paper's label.
    pub fn label(self) -> &'static str {
        match self {
            ConditionKind::Baseline => "Baseline",
            ConditionKind::Penalty => "Energy Penalty",
            ConditionKind::Conservation => "Conservation",
            ConditionKind::ConservationV2 => "Conservation V2",
            ConditionKind::BiggerBaseline => "BiggerBaseline",
            ConditionKind::Rmsnorm => "RMSNorm",
            ConditionKind::Layernorm => "LayerNorm",
            ConditionKind::L2fixed => "L2-fixed",
            ConditionKind::RmsnormAffine => "RMSNorm (gain)",
            ConditionKind::LayernormAffine => "LayerNorm (affine)",
            ConditionKind::ConservationToken => "Conservation (per token)",
        }
    }

    /// Whether this condition's models are trained once per swept E0.
    pub fn has_e0(self) -> bool {
        matches!(
            self,
            ConditionKind::Conservation
                | ConditionKind::ConservationV2
                | ConditionKind::L2fixed
                | ConditionKind::ConservationToken
        )
    }
}

/// The names as constants, for what selects by name: the claims file, the paper's points, the
/// theory's rows and the plots' colours. Result rows carry `results::RowCondition` instead.
pub mod names {
    use super::ConditionKind;

    /// `baseline`.
    pub const BASELINE: &str = ConditionKind::Baseline.name();
    /// `penalty`.
    pub const PENALTY: &str = ConditionKind::Penalty.name();
    /// `conservation`.
    pub const CONSERVATION: &str = ConditionKind::Conservation.name();
    /// `conservation_v2`.
    pub const CONSERVATION_V2: &str = ConditionKind::ConservationV2.name();
    /// `bigger_baseline`.
    pub const BIGGER_BASELINE: &str = ConditionKind::BiggerBaseline.name();
    /// `rmsnorm`.
    pub const RMSNORM: &str = ConditionKind::Rmsnorm.name();
    /// `layernorm`.
    pub const LAYERNORM: &str = ConditionKind::Layernorm.name();
    /// `l2fixed`.
    pub const L2FIXED: &str = ConditionKind::L2fixed.name();
    /// `rmsnorm_affine`.
    pub const RMSNORM_AFFINE: &str = ConditionKind::RmsnormAffine.name();
    /// `layernorm_affine`.
    pub const LAYERNORM_AFFINE: &str = ConditionKind::LayernormAffine.name();
    /// `conservation_token`.
    pub const CONSERVATION_TOKEN: &str = ConditionKind::ConservationToken.name();
}

crate::closed_set! {
    /// How the penalty's per-sample energies are reduced over a minibatch. The paper writes
    /// `λ·Σ_k E(x_k)` and does not say; the two differ by the batch size (256×).
    #[derive(Default)]
    pub enum PenaltyReduction: "penalty reduction" {
        /// `λ·Σ_k mean_n E(x_{k,n})`: what PyTorch's reductions default to.
        #[default]
        BatchMean => "batch_mean",
        /// `λ·Σ_k Σ_n E(x_{k,n})`: the formula read literally over the batch.
        BatchSum => "batch_sum",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_parse_serialise_and_fail_clearly() {
        for c in ConditionKind::ALL {
            assert_eq!(c.name().parse::<ConditionKind>().unwrap(), c);
            assert_eq!(
                serde_json::to_string(&c).unwrap(),
                format!("\"{}\"", c.name())
            );
        }
        let err = "magic".parse::<ConditionKind>().unwrap_err().to_string();
        // Every name, the affine forms included (the hand-kept list this replaced had lost them).
        assert!(
            err.starts_with(
                "unknown condition 'magic' (expected one of: baseline, penalty, conservation,"
            ),
            "{err}"
        );
        assert!(
            err.ends_with("layernorm_affine, conservation_token)"),
            "{err}"
        );
        assert!(ConditionKind::L2fixed.has_e0() && !ConditionKind::Penalty.has_e0());
    }
}
